//! What a bake is, and how options become one. Flags and scene files are read into
//! [`Options`] (flags win), and [`Options::build`] validates them into a [`BakeJob`]: the mesh,
//! the paint, the layers of lights and views, the channels and how they are laid out in files.
//! Every flag has a scene-file key of the same name with `_` for `-`; light and view options
//! sit in `[light]` and `[view]`, accuracy knobs in `[accuracy]`.

mod job;
mod options;

pub use job::{BakeJob, ChannelSet, FlakeMode, Layout, MAX_RESOLUTION, NamedLayer, Shard};
pub use options::{DEFAULT_MESH, DEFAULT_OUT, Options, direction_set, parse_point, parse_vec3};
