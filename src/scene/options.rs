//! [`Options`]: raw bake options from flags and scene files, merged and validated into a
//! [`BakeJob`].

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::bake::{Layer, Light, View};
use crate::config::{Bounds, ParamError, Section, parse_toml};
use crate::paint;
use crate::sparkle::{AngularRadius, DepthModel, Evaluation, Settings};
use crate::unwrap::UvMode;

use super::job::{BakeJob, ChannelSet, FlakeMode, Layout, MAX_RESOLUTION, NamedLayer, Shard};

/// Declares every bake option once: its field (an `Option`, `None` where neither a flag nor the
/// scene file said anything), its doc comment, which is the flag's help, its flag attributes, its
/// scene-file section and key, how it is read from and written to TOML, and its default where the
/// option has one of its own (then the method of the field's name gives the value in effect,
/// and the help shows the default). From that one list come the command-line flags (`clap::Args`),
/// [`Options::overlay`], [`Options::from_table`] and [`Options::to_table`].
macro_rules! options {
    ($( $(#[$attr:meta])* $field:ident : $ty:ty $(= $default:expr)?, $section:ident . $key:literal, $kind:ident $(($arg:expr))?; )*) => {
        /// Raw bake options: `None` where neither a flag nor the scene file said anything.
        #[derive(Debug, Clone, Default, PartialEq, clap::Args)]
        pub struct Options {
            $( $(#[$attr])* pub $field: Option<$ty>, )*
        }

        impl Options {
            /// Every option of `over` that is set replaces the one of `self`.
            pub fn overlay(self, over: Options) -> Options {
                Options { $( $field: over.$field.or(self.$field), )* }
            }

            /// Reads options from a TOML table (a scene file, or the record in an EXR's metadata).
            pub fn from_table(origin: &str, table: &toml::Table) -> Result<Options, ParamError> {
                let mut root = Section::root(origin, table);
                let (light, view, accuracy) = (root.section("light")?, root.section("view")?, root.section("accuracy")?);
                let mut sections = [root, light, view, accuracy];
                let o = Options { $( $field: read_value!(origin, sections[section!($section)], $key, $kind $(($arg))?), )* };
                let [root, light, view, accuracy] = sections;
                light.finish()?;
                view.finish()?;
                accuracy.finish()?;
                root.finish()?;
                Ok(o)
            }

            /// The options as a scene-file table (only what is set), for the record in outputs.
            pub fn to_table(&self) -> toml::Table {
                let mut tables: [toml::Table; 4] = Default::default();
                $( if let Some(v) = write_value!(self.$field, $kind) { tables[section!($section)].insert($key.into(), v); } )*
                let [mut root, light, view, accuracy] = tables;
                for (k, sub) in [("light", light), ("view", view), ("accuracy", accuracy)] {
                    if !sub.is_empty() {
                        root.insert(k.into(), toml::Value::Table(sub));
                    }
                }
                root
            }

            /// `cmd` (a command that has these options as flags) with each default at the end of
            /// its flag's help.
            pub fn show_defaults(mut cmd: clap::Command) -> clap::Command {
                $($(
                    let shown = shown_default($default.to_string());
                    if shown != "false" {
                        cmd = cmd.mut_arg(stringify!($field), |a| {
                            let help = a.get_help().map(|h| h.to_string()).unwrap_or_default();
                            a.help(format!("{help} [default: {shown}]"))
                        });
                    }
                )?)*
                cmd
            }

            $($(
                #[doc = concat!("`", stringify!($field), "` in effect: as given, else ", stringify!($default), ".")]
                pub fn $field(&self) -> $ty {
                    self.$field.clone().unwrap_or_else(|| ($default).into())
                }
            )?)*
        }
    };
}

/// The index of a scene-file section in `from_table` and `to_table`.
macro_rules! section {
    (root) => {
        0
    };
    (light) => {
        1
    };
    (view) => {
        2
    };
    (accuracy) => {
        3
    };
}

/// Reads one option's TOML value, by how it is written.
macro_rules! read_value {
    ($o:expr, $s:expr, $key:literal, path) => {
        $s.string($key)?.map(PathBuf::from)
    };
    ($o:expr, $s:expr, $key:literal, string) => {
        $s.string($key)?
    };
    ($o:expr, $s:expr, $key:literal, bool) => {
        $s.bool($key)?
    };
    ($o:expr, $s:expr, $key:literal, strings) => {
        if $s.has($key) {
            Some($s.strings($key)?)
        } else {
            $s.allow($key);
            None
        }
    };
    ($o:expr, $s:expr, $key:literal, vectors) => {
        vectors(&mut $s, $key)?
    };
    ($o:expr, $s:expr, $key:literal, int($hi:expr)) => {
        int($o, &mut $s, $key, $hi)?.map(|x| x as _)
    };
    ($o:expr, $s:expr, $key:literal, num) => {
        num(&mut $s, $key, Bounds::closed(f64::MIN, f64::MAX))?
    };
    ($o:expr, $s:expr, $key:literal, num($b:expr)) => {
        num(&mut $s, $key, $b)?
    };
}

/// Writes one option's TOML value, by how it is written.
macro_rules! write_value {
    ($v:expr, path) => {
        $v.as_ref().map(|p| toml::Value::String(p.display().to_string()))
    };
    ($v:expr, string) => {
        $v.clone().map(toml::Value::String)
    };
    ($v:expr, bool) => {
        $v.map(toml::Value::Boolean)
    };
    ($v:expr, strings) => {
        $v.as_ref().map(|c| toml::Value::Array(c.iter().cloned().map(toml::Value::String).collect()))
    };
    ($v:expr, vectors) => {
        $v.as_ref().map(|v| {
            toml::Value::Array(
                v.iter().map(|d| toml::Value::Array(d.to_array().map(toml::Value::Float).to_vec())).collect(),
            )
        })
    };
    ($v:expr, int) => {
        $v.map(|x| toml::Value::Integer(x as i64))
    };
    ($v:expr, num) => {
        $v.map(toml::Value::Float)
    };
}

options! {
    /// glTF mesh (.gltf or .glb), Y-up, metres.
    #[arg(long)]
    mesh: PathBuf = DEFAULT_MESH, root."mesh", path;
    /// Atlas width and height in texels.
    #[arg(long)]
    resolution: u32 = 1024u32, root."resolution", int(MAX_RESOLUTION as f64);
    /// Paint TOML file or preset (silver, fine-silver, coarse-silver, gold, pearl).
    #[arg(long)]
    paint: String = "silver", root."paint", string;
    /// Where the UVs come from: auto (the mesh's own TEXCOORD_n when usable, else unwrap),
    /// existing, unwrap (sparklebake's own) or xatlas.
    #[arg(long)]
    uv: String = "auto", root."uv", string;
    /// Texels of padding between unwrapped charts.
    #[arg(long)]
    padding: u32 = 4u32, root."padding", int(256.0);
    /// The TEXCOORD_n set to use: with --uv auto the only one tried (else 1, then 0), with
    /// --uv existing the one required [default: 0 for existing].
    #[arg(long)]
    uv_set: u32, root."uv_set", int(31.0);
    /// Metres per unit of the file, e.g. 0.01 for a mesh authored in centimetres.
    #[arg(long, allow_negative_numbers = true)]
    scale: f64 = 1.0, root."scale", num(Bounds::positive(1e6));
    /// Rings of gutter dilation around the charts, texels.
    #[arg(long)]
    gutter: u32 = 4u32, root."gutter", int(256.0);
    /// Direction towards a distant light, world space; repeat for an array.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_vec3)]
    light_dir: Vec<DVec3>, light."dir", vectors;
    /// A set of light directions: hemisphere:N, ring:ELEV_DEG:N or grid:NELEV:NAZIM.
    #[arg(long)]
    light_set: String, light."set", string;
    /// Angular radius of the distant lights, degrees (the sun's).
    #[arg(long, allow_hyphen_values = true)]
    light_radius_deg: f64 = AngularRadius::SUN_DEG, light."radius_deg", num;
    /// Position of a spherical lamp, world space, m; repeatable. Maps are then per unit
    /// illuminance at 1 m.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_point)]
    light_pos: Vec<DVec3>, light."pos", vectors;
    /// Radius of the spherical lamps, m.
    #[arg(long, allow_hyphen_values = true)]
    light_radius_m: f64 = 0.05, light."radius_m", num;
    /// Direction towards a distant viewer, world space; repeat for an array.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_vec3)]
    view_dir: Vec<DVec3>, view."dir", vectors;
    /// A set of view directions, as for --light-set.
    #[arg(long)]
    view_set: String, view."set", string;
    /// Position of a camera, world space, m; repeatable.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_point)]
    camera: Vec<DVec3>, view."camera", vectors;
    /// Zip lights and views into layers instead of taking every light with every view.
    #[arg(long, num_args = 0, default_missing_value = "true")]
    pair: bool = false, root."pair", bool;
    /// Depth model: masking or no-masking.
    #[arg(long)]
    model: String = "masking", root."model", string;
    /// Seed of every random stream.
    #[arg(long)]
    seed: u64 = 1u64, root."seed", int(9.007_199_254_740_992e15);
    /// Flip normals of texels seen from behind (light and viewer both behind the surface).
    #[arg(long, num_args = 0, default_missing_value = "true")]
    double_sided: bool = false, root."double_sided", bool;
    /// Write 32-bit floats instead of half floats.
    #[arg(long, num_args = 0, default_missing_value = "true")]
    float: bool = false, root."float", bool;
    /// Layout of the layers: layers, grid or files.
    #[arg(long)]
    layout: String = "layers", root."layout", string;
    /// Channels to write (and compute), comma-separated: R,G,B,A,N,mean.R,mean.G,mean.B or the
    /// groups rgb, mean, all [default: all].
    #[arg(long, value_delimiter = ',')]
    channels: Vec<String>, root."channels", strings;
    /// Sparkles across layers: coherent (one flake population per texel) or independent (fresh
    /// per layer, as in the paper) [default: coherent for arrays, independent for one layer].
    #[arg(long)]
    flakes: String, root."flakes", string;
    /// Refuse a bake estimated to need more memory than this (e.g. 12G, 800M); the default is
    /// half of this machine's RAM.
    #[arg(long)]
    max_memory: String = default_memory_limit(), root."max_memory", string;
    /// Bake only part I of N (layers round-robin, or bands of rows of a single layer).
    #[arg(long)]
    shard: String, root."shard", string;
    /// Intervals of the P(beta) table (accuracy knob; 0 evaluates P directly).
    #[arg(long)]
    table_size: u32 = Settings::default().p_evaluation.intervals(), accuracy."table_size", int(16_777_216.0);
    /// Below this expected count per texel, draw Bernoulli instead of Poisson.
    #[arg(long, allow_hyphen_values = true)]
    bernoulli_threshold: f64 = Settings::default().bernoulli_below, accuracy."bernoulli_threshold", num;
    /// Above this expected count per texel, draw the central-limit normal.
    #[arg(long, allow_hyphen_values = true)]
    normal_threshold: f64 = Settings::default().normal_above, accuracy."normal_threshold", num;
    /// Skip depths whose attenuation exp(-T z) is below this.
    #[arg(long, allow_hyphen_values = true)]
    depth_cutoff: f64 = Settings::default().depth_cutoff, accuracy."depth_cutoff", num;
    /// Node spacing of the per-layer table over normals, in units of the flake-orientation
    /// width (accuracy knob; 0 evaluates every texel exactly).
    #[arg(long, allow_hyphen_values = true)]
    normal_table_step: f64 = Settings::default().normal_table_step, accuracy."normal_table_step", num;
    /// Relative error of the small-light limit, eq. (4), below which it is used; elsewhere
    /// sparkles are counted exactly over the light disc (accuracy knob; 0 is always exact).
    #[arg(long, allow_hyphen_values = true)]
    finite_light_tolerance: f64 = Settings::default().finite_light_tolerance, accuracy."finite_light_tolerance", num;
    /// Output EXR; X.glb, X.png and X.json are written beside it.
    #[arg(long)]
    out: PathBuf = DEFAULT_OUT, root."out", path;
    /// Print the time of each stage.
    #[arg(long, num_args = 0, default_missing_value = "true")]
    perf: bool = false, root."perf", bool;
    /// Worker threads [default: all cores]. The output does not depend on it.
    #[arg(long)]
    threads: u32, root."threads", int(1024.0);
}

/// A default as `--help` shows it: small numbers in exponent form (`1e-6`, not `0.000001`).
fn shown_default(s: String) -> String {
    match s.parse::<f64>() {
        Ok(x) if x != 0.0 && x.abs() < 1e-3 => format!("{x:e}"),
        _ => s,
    }
}

/// A whole number in `[0, hi]` under `key`, if given.
fn int(origin: &str, s: &mut Section, key: &'static str, hi: f64) -> Result<Option<u64>, ParamError> {
    if !s.has(key) {
        s.allow(key);
        return Ok(None);
    }
    let x = s.f64(key, Bounds::closed(0.0, hi), None)?;
    if x.fract() != 0.0 {
        return Err(ParamError::new(origin, s.key(key), format!("{x} is not a whole number")));
    }
    Ok(Some(x as u64))
}

/// A number in `bounds` under `key`, if given (most ranges are checked when the job is built,
/// under the flag's name; the scale's here, under the scene file's key, as before).
fn num(s: &mut Section, key: &'static str, bounds: Bounds) -> Result<Option<f64>, ParamError> {
    if s.has(key) {
        s.f64(key, bounds, None).map(Some)
    } else {
        s.allow(key);
        Ok(None)
    }
}

/// The default scene: the sample door panel under the sun, seen from the front.
pub const DEFAULT_MESH: &str = "meshes/panel.glb";
pub const DEFAULT_OUT: &str = "out/panel.exr";
const DEFAULT_LIGHT: [f64; 3] = [0.35, 0.45, 1.0];
const DEFAULT_VIEW: [f64; 3] = [-0.3, 0.05, 1.0];

/// Parses `X,Y,Z` into a finite, non-zero vector. It is kept as given (and recorded so in the
/// outputs); the job normalises it.
pub fn parse_vec3(s: &str) -> Result<DVec3, String> {
    let v = parse_point(s)?;
    if v.length_squared() < 1e-24 {
        return Err(format!("`{s}` is a zero vector; give a direction"));
    }
    Ok(v)
}

/// Parses `X,Y,Z` into a finite point.
pub fn parse_point(s: &str) -> Result<DVec3, String> {
    let parts: Vec<Option<f64>> =
        s.split(',').map(|t| t.trim().parse::<f64>().ok().filter(|v| v.is_finite())).collect();
    match parts.as_slice() {
        [Some(x), Some(y), Some(z)] => Ok(DVec3::new(*x, *y, *z)),
        _ => Err(format!("`{s}` is not three finite comma-separated numbers like 0.2,1,-0.1")),
    }
}

impl Options {
    /// These options (flags) over those of the scene file at `scene`, if any.
    pub fn over_scene(self, scene: Option<&Path>) -> Result<Options, ParamError> {
        match scene {
            Some(path) => Ok(Options::load(path)?.overlay(self)),
            None => Ok(self),
        }
    }

    /// Reads a scene file; relative paths in it are relative to the file.
    pub fn load(path: &Path) -> Result<Options, ParamError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| {
            ParamError::new(&origin, "", format!("cannot read: {}; check the path", e.to_string().to_lowercase()))
        })?;
        let table = parse_toml(&origin, &text)?;
        let mut o = Options::from_table(&origin, &table)?;
        let dir = path.parent().unwrap_or(Path::new(""));
        let rebase = |p: PathBuf| if p.is_relative() { dir.join(p) } else { p };
        o.mesh = o.mesh.map(rebase);
        o.out = o.out.map(rebase);
        if let Some(p) = o.paint.take() {
            let file = dir.join(&p);
            o.paint = Some(if paint::preset(&p).is_none() && file.is_file() { file.display().to_string() } else { p });
        }
        Ok(o)
    }

    /// Validates the options into a job, with the defaults for what is unset.
    pub fn build(&self) -> Result<BakeJob, ParamError> {
        let resolution = self.resolution();
        Bounds::closed(1.0, MAX_RESOLUTION as f64).check("--resolution", "", resolution as f64)?;
        let paint = paint::resolve(&self.paint())?;
        if let Some(scale) = self.scale {
            Bounds::positive(1e6).check("--scale", "", scale)?;
        }
        if let Some(set) = self.uv_set {
            Bounds::closed(0.0, 31.0).check("--uv-set", "", set as f64)?;
        }
        let uv: UvMode = self.uv().parse().map_err(|e| ParamError::new("--uv", "", e))?;
        let depth_model: DepthModel = self.model().parse().map_err(|e| ParamError::new("--model", "", e))?;
        let layout: Layout = self.layout().parse().map_err(|e| ParamError::new("--layout", "", e))?;
        let channels = match &self.channels {
            None => ChannelSet::ALL,
            Some(list) => ChannelSet::parse(list)?,
        };
        let defaults = Settings::default();
        let settings = Settings {
            depth_model,
            // Table size 0 asks for the defining formula (the reference the report measures against).
            p_evaluation: match self.table_size() {
                0 => Evaluation::Direct,
                n => Evaluation::Table(n as usize),
            },
            bernoulli_below: self.bernoulli_threshold(),
            normal_above: self.normal_threshold(),
            depth_cutoff: self.depth_cutoff(),
            normal_table_step: self.normal_table_step(),
            finite_light_tolerance: self.finite_light_tolerance(),
            ..defaults
        };
        settings.validate("--accuracy")?;

        let mut lights: Vec<Light> = Vec::new();
        let radius = AngularRadius::from_deg(self.light_radius_deg(), "--light-radius-deg")?;
        let mut dirs = self.light_dir.clone().unwrap_or_default();
        if let Some(set) = &self.light_set {
            dirs.extend(direction_set(set, "--light-set")?);
        }
        for &d in &dirs {
            lights.push(Light::Directional { to_light: unit(d, "--light-dir (scene key light.dir)")?, radius });
        }
        if let Some(ps) = &self.light_pos {
            let r = self.light_radius_m();
            if !(r > 0.0 && r.is_finite()) {
                return Err(ParamError::new(
                    "--light-radius-m",
                    "",
                    format!("{r} is not > 0; give the lamp's radius in metres"),
                ));
            }
            lights.extend(ps.iter().map(|&position| Light::Sphere { position, radius_m: r }));
        }
        if lights.is_empty() {
            lights.push(Light::Directional { to_light: DVec3::from(DEFAULT_LIGHT).normalize(), radius });
        }
        let mut views: Vec<View> = Vec::new();
        let mut vdirs = self.view_dir.clone().unwrap_or_default();
        if let Some(set) = &self.view_set {
            vdirs.extend(direction_set(set, "--view-set")?);
        }
        views.extend(
            vdirs
                .iter()
                .map(|&d| unit(d, "--view-dir (scene key view.dir)").map(View::Distant))
                .collect::<Result<Vec<_>, _>>()?,
        );
        views.extend(self.camera.iter().flatten().map(|&c| View::Camera(c)));
        if views.is_empty() {
            views.push(View::Distant(DVec3::from(DEFAULT_VIEW).normalize()));
        }
        let layers = if self.pair() {
            if lights.len() != views.len() {
                return Err(ParamError::new(
                    "--pair",
                    "",
                    format!(
                        "{} lights and {} views cannot be zipped; give as many of each, or drop --pair",
                        lights.len(),
                        views.len()
                    ),
                ));
            }
            let w = digits(lights.len());
            lights
                .iter()
                .zip(&views)
                .enumerate()
                .map(|(i, (&light, &view))| NamedLayer { name: format!("p{i:0w$}"), layer: Layer { light, view } })
                .collect()
        } else {
            let (wl, wv) = (digits(lights.len()), digits(views.len()));
            let mut v = Vec::new();
            for (i, &light) in lights.iter().enumerate() {
                for (j, &view) in views.iter().enumerate() {
                    v.push(NamedLayer { name: format!("l{i:0wl$}v{j:0wv$}"), layer: Layer { light, view } });
                }
            }
            v
        };
        let shard = self.shard.as_deref().map(Shard::parse).transpose()?;
        let flakes = match &self.flakes {
            None if layers.len() > 1 => FlakeMode::Coherent,
            None => FlakeMode::Independent,
            Some(f) => f.parse().map_err(|e| ParamError::new("--flakes", "", e))?,
        };
        Ok(BakeJob {
            mesh: self.mesh(),
            resolution,
            uv,
            padding: self.padding(),
            uv_set: self.uv_set,
            scale_m: self.scale() as f32,
            gutter: self.gutter(),
            paint,
            settings,
            layers,
            seed: self.seed(),
            double_sided: self.double_sided(),
            half: !self.float(),
            out: self.out(),
            layout,
            channels,
            shard,
            flakes,
            max_memory: parse_bytes(&self.max_memory())?,
            scene: self.to_table(),
        })
    }
}

/// Half of the physical memory (from /proc/meminfo), or 8 GiB where that cannot be read, in
/// whole KiB as `--max-memory` takes it.
fn default_memory_limit() -> String {
    let total_kib = std::fs::read_to_string("/proc/meminfo").ok().and_then(|m| {
        m.lines().find(|l| l.starts_with("MemTotal:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
    });
    format!("{}K", total_kib.map_or(8 << 20, |k| k / 2))
}

/// `12G`, `800M`, `1.5T` or a plain number of bytes.
fn parse_bytes(s: &str) -> Result<u64, ParamError> {
    let t = s.trim();
    let (num, mult) = match t.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => {
            let m = match c.to_ascii_uppercase() {
                'K' => 1u64 << 10,
                'M' => 1 << 20,
                'G' => 1 << 30,
                'T' => 1 << 40,
                _ => 0,
            };
            (&t[..i], m)
        }
        _ => (t, 1),
    };
    match num.trim().parse::<f64>() {
        Ok(x) if mult > 0 && x.is_finite() && x > 0.0 => Ok((x * mult as f64) as u64),
        _ => Err(ParamError::new(
            "--max-memory",
            "",
            format!("`{s}` is not a size; give e.g. 12G, 800M or a number of bytes"),
        )),
    }
}

fn digits(n: usize) -> usize {
    n.saturating_sub(1).max(1).to_string().len().max(2)
}

fn unit(d: DVec3, flag: &str) -> Result<DVec3, ParamError> {
    if d.is_finite() && d.length_squared() > 1e-24 {
        Ok(d.normalize())
    } else {
        Err(ParamError::new(flag, "", format!("{:?} is not a direction; give a non-zero finite vector", d.to_array())))
    }
}

fn vectors(s: &mut Section, key: &'static str) -> Result<Option<Vec<DVec3>>, ParamError> {
    let (origin, full) = (s.origin(), s.key(key));
    let bad = || ParamError::new(origin, &full, "must be [x, y, z] or a list of them, finite numbers");
    let Some(v) = s.raw(key) else { return Ok(None) };
    let num = |v: &toml::Value| match v {
        toml::Value::Float(x) if x.is_finite() => Some(*x),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    };
    let one = |v: &toml::Value| -> Option<DVec3> {
        let a = v.as_array()?;
        match a.as_slice() {
            [x, y, z] => Some(DVec3::new(num(x)?, num(y)?, num(z)?)),
            _ => None,
        }
    };
    let a = v.as_array().ok_or_else(bad)?;
    if a.iter().all(|x| !x.is_array()) {
        return one(v).map(|d| Some(vec![d])).ok_or_else(bad);
    }
    a.iter().map(|x| one(x).ok_or_else(bad)).collect::<Result<Vec<_>, _>>().map(Some)
}

/// A set of unit directions around +Y (glTF up): `hemisphere:N` (Fibonacci spiral, even
/// spread), `ring:ELEV_DEG:N` (N azimuths at one elevation), `grid:NELEV:NAZIM`.
pub fn direction_set(spec: &str, flag: &str) -> Result<Vec<DVec3>, ParamError> {
    let bad = |why: &str| {
        ParamError::new(flag, "", format!("`{spec}` {why}; use hemisphere:N, ring:ELEV_DEG:N or grid:NELEV:NAZIM"))
    };
    let parts: Vec<&str> = spec.split(':').collect();
    let count = |s: &str| {
        s.parse::<usize>().ok().filter(|&n| (1..=4096).contains(&n)).ok_or_else(|| bad("needs a count in [1, 4096]"))
    };
    let dir = |elev: f64, azim: f64| DVec3::new(elev.cos() * azim.cos(), elev.sin(), elev.cos() * azim.sin());
    match parts.as_slice() {
        ["hemisphere", n] => {
            let n = count(n)?;
            let golden = PI * (3.0 - 5f64.sqrt());
            // Equal-area rings: cos(theta) uniform in (0, 1], never exactly grazing.
            Ok((0..n)
                .map(|i| {
                    let y = 1.0 - (i as f64 + 0.5) / n as f64;
                    dir(y.asin(), golden * i as f64)
                })
                .collect())
        }
        ["ring", elev, n] => {
            let n = count(n)?;
            let e = elev
                .parse::<f64>()
                .ok()
                .filter(|e| *e > 0.0 && *e <= 90.0)
                .ok_or_else(|| bad("needs an elevation in (0, 90] degrees"))?;
            Ok((0..n).map(|j| dir(e.to_radians(), 2.0 * PI * j as f64 / n as f64)).collect())
        }
        ["grid", ne, na] => {
            let (ne, na) = (count(ne)?, count(na)?);
            let mut v = Vec::with_capacity(ne * na);
            for i in 0..ne {
                let e = 0.5 * PI * (i as f64 + 0.5) / ne as f64;
                for j in 0..na {
                    v.push(dir(e, 2.0 * PI * j as f64 / na as f64));
                }
            }
            Ok(v)
        }
        _ => Err(bad("is not a direction set")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direction_sets_are_unit_and_above_the_horizon() {
        for spec in ["hemisphere:8", "ring:30:5", "grid:3:4"] {
            let v = direction_set(spec, "x").unwrap();
            assert!(v.iter().all(|d| (d.length() - 1.0).abs() < 1e-12 && d.y > 0.0), "{spec}");
        }
        assert_eq!(direction_set("grid:3:4", "x").unwrap().len(), 12);
        let ring = direction_set("ring:30:4", "x").unwrap();
        assert!(ring.iter().all(|d| (d.y - 0.5).abs() < 1e-12));
        // An even spread: the mean of a Fibonacci hemisphere points up.
        let h = direction_set("hemisphere:64", "x").unwrap();
        let m: DVec3 = h.iter().sum::<DVec3>() / 64.0;
        assert!(m.x.abs() < 0.05 && m.z.abs() < 0.05 && (m.y - 0.5).abs() < 0.01, "{m:?}");
        assert!(direction_set("cone:3", "--light-set").unwrap_err().to_string().contains("hemisphere:N"));
    }

    #[test]
    fn scene_file_keys_round_trip_through_the_record() {
        let text = r#"
            mesh = "m.glb"
            resolution = 64
            seed = 9
            layout = "grid"
            channels = ["rgb", "A"]
            [light]
            dir = [[0, 1, 0], [0.5, 1, 0]]
            radius_deg = 0.5
            [view]
            set = "ring:40:3"
            [accuracy]
            table_size = 512
        "#;
        let t = parse_toml("s.toml", text).unwrap();
        let o = Options::from_table("s.toml", &t).unwrap();
        assert_eq!(o.light_dir.as_ref().unwrap().len(), 2);
        let again = Options::from_table("record", &o.to_table()).unwrap();
        assert_eq!(o, again);
        let job = o.build().unwrap();
        assert_eq!(job.layers.len(), 6);
        assert_eq!(job.layers[4].name, "l01v01");
        assert_eq!(job.layout, Layout::Grid);
    }

    #[test]
    fn flags_override_the_scene_file() {
        let file = Options { resolution: Some(64), seed: Some(3), ..Options::default() };
        let flags = Options { seed: Some(5), ..Options::default() };
        let o = file.overlay(flags);
        assert_eq!((o.resolution, o.seed), (Some(64), Some(5)));
    }

    #[test]
    fn unknown_scene_key_names_the_nearest() {
        let t = parse_toml("s.toml", "[light]\nradius_degs = 1\n").unwrap();
        let e = Options::from_table("s.toml", &t).unwrap_err();
        assert!(e.to_string().contains("did you mean `light.radius_deg`"), "{e}");
    }

    #[test]
    fn pair_needs_equal_counts() {
        let o = Options {
            light_set: Some("ring:30:3".into()),
            view_set: Some("ring:30:2".into()),
            pair: Some(true),
            ..Options::default()
        };
        assert!(o.build().unwrap_err().to_string().contains("cannot be zipped"));
        let o = Options { view_set: Some("ring:30:3".into()), ..o };
        assert_eq!(o.build().unwrap().layers.len(), 3);
    }
}
