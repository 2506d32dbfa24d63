//! What a bake is: the validated job, its layers, channels, layout and shard.

use std::path::PathBuf;

use glam::DVec3;

use crate::bake::{Draw, Flakes, Layer, Light, Quantity};
use crate::config::ParamError;
use crate::paint::Paint;
use crate::sparkle::{FlakeGrid, Settings};
use crate::unwrap::UvMode;

/// How the layers of an array are laid out in files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// One EXR with channels `<layer>.R`, `<layer>.G`, ... and one shared `A`.
    Layers,
    /// One RGBA EXR with the layers as tiles of a grid (`X.mean.exr` beside it for the mean).
    Grid,
    /// One EXR per layer, `X.<layer>.exr`.
    Files,
}

crate::config::named_choices!(Layout { Layers = "layers", Grid = "grid", Files = "files" });

/// The channels written (and so computed).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelSet {
    pub rgb: [bool; 3],
    pub coverage: bool,
    pub count: bool,
    pub mean: [bool; 3],
}

impl ChannelSet {
    pub const ALL: ChannelSet = ChannelSet { rgb: [true; 3], coverage: true, count: true, mean: [true; 3] };

    /// From names `R G B A N mean.R mean.G mean.B` and the groups `rgb`, `mean`, `all`.
    pub fn parse(list: &[String]) -> Result<Self, ParamError> {
        let mut c = ChannelSet { rgb: [false; 3], coverage: false, count: false, mean: [false; 3] };
        for item in list.iter().flat_map(|s| s.split(',')).map(str::trim) {
            match item {
                "R" => c.rgb[0] = true,
                "G" => c.rgb[1] = true,
                "B" => c.rgb[2] = true,
                "A" => c.coverage = true,
                "N" => c.count = true,
                "mean.R" => c.mean[0] = true,
                "mean.G" => c.mean[1] = true,
                "mean.B" => c.mean[2] = true,
                "rgb" => c.rgb = [true; 3],
                "mean" => c.mean = [true; 3],
                "all" => c = ChannelSet::ALL,
                other => {
                    return Err(ParamError::new(
                        "--channels",
                        "",
                        format!(
                            "`{other}` is not a channel; use R, G, B, A, N, mean.R, mean.G, mean.B, rgb, mean or all"
                        ),
                    ));
                }
            }
        }
        if c == (ChannelSet { rgb: [false; 3], coverage: false, count: false, mean: [false; 3] }) {
            return Err(ParamError::new("--channels", "", "no channel asked for; give at least one"));
        }
        Ok(c)
    }

    /// The per-layer quantities to bake, in channel order.
    pub fn quantities(&self) -> Vec<Quantity> {
        let on = [self.rgb[0], self.rgb[1], self.rgb[2], self.count, self.mean[0], self.mean[1], self.mean[2]];
        Quantity::ALL.into_iter().zip(on).filter(|(_, on)| *on).map(|(q, _)| q).collect()
    }

    pub(crate) fn layer_names(&self) -> Vec<&'static str> {
        self.quantities().into_iter().map(Quantity::name).collect()
    }

    pub fn names(&self) -> Vec<&'static str> {
        let mut v = self.layer_names();
        if self.coverage {
            v.insert(0, "A");
        }
        v
    }
}

/// One layer of an array with its name (used in channel and file names).
#[derive(Debug, Clone, PartialEq)]
pub struct NamedLayer {
    pub name: String,
    pub layer: Layer,
}

/// A deterministic part of a bake: `index` of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

impl Shard {
    /// Parses `I/N` with `0 <= I < N`.
    pub fn parse(s: &str) -> Result<Shard, ParamError> {
        let bad = || {
            ParamError::new(
                "--shard",
                "",
                format!("`{s}` is not I/N with 0 <= I < N, e.g. 3/16 (batch engines give I as their array index)"),
            )
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (i.trim().parse::<u32>().map_err(|_| bad())?, n.trim().parse::<u32>().map_err(|_| bad())?);
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

/// Everything a bake needs, validated.
#[derive(Debug, Clone)]
pub struct BakeJob {
    pub mesh: PathBuf,
    /// Atlas width and height in texels.
    pub resolution: u32,
    pub uv: UvMode,
    /// Texels between xatlas charts.
    pub padding: u32,
    /// The `TEXCOORD_n` set to use (`None`: `--uv auto` tries 1, then 0; `--uv existing` 0).
    pub uv_set: Option<u32>,
    /// Metres per unit of the file (0.01 for a mesh authored in centimetres).
    pub scale_m: f32,
    /// Rings of gutter dilation around the charts.
    pub gutter: u32,
    pub paint: Paint,
    pub settings: Settings,
    pub layers: Vec<NamedLayer>,
    pub seed: u64,
    pub double_sided: bool,
    /// Half floats (default) or 32-bit floats in the EXR.
    pub half: bool,
    /// The EXR path; `X.glb`, `X.png` and `X.json` are written beside it.
    pub out: PathBuf,
    pub layout: Layout,
    pub channels: ChannelSet,
    pub shard: Option<Shard>,
    pub flakes: FlakeMode,
    /// Refuse bakes estimated to need more memory than this, bytes.
    pub max_memory: u64,
    /// The options this job was built from, recorded in the outputs (without the keys that do not
    /// change the maps: `out`, `shard`, `max_memory`, `threads`, `perf`).
    pub scene: toml::Table,
}

/// How sparkles are drawn across the layers of an array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlakeMode {
    /// One flake population per texel for every layer (the default for arrays).
    Coherent,
    /// Fresh sparkles per layer, as in the paper (the default for a single layer).
    Independent,
}

crate::config::named_choices!(FlakeMode { Coherent = "coherent", Independent = "independent" });

impl BakeJob {
    /// The draw shared by all layers. The coherent grid follows the median light size of the
    /// array, lamps as seen from `centre` (world space, m: the mesh's bounding-box centre), so
    /// that a lamp near a mesh far from the origin gets the grid of its true size, and every
    /// shard of the mesh the same grid.
    pub fn draw(&self, centre: DVec3) -> Draw {
        let flakes = match self.flakes {
            FlakeMode::Independent => Flakes::Independent,
            FlakeMode::Coherent => {
                let mut deltas: Vec<f64> = self
                    .layers
                    .iter()
                    .map(|l| match l.layer.light {
                        Light::Directional { radius, .. } => radius.rad(),
                        Light::Sphere { position, radius_m } => {
                            (radius_m / (position - centre).length().max(radius_m)).asin()
                        }
                    })
                    .collect();
                deltas.sort_by(f64::total_cmp);
                Flakes::Coherent(FlakeGrid::for_light(deltas[deltas.len() / 2], self.paint.ior))
            }
        };
        Draw { seed: self.seed, flakes, double_sided: self.double_sided, half: self.half }
    }
}

/// Largest atlas side accepted.
pub const MAX_RESOLUTION: u32 = 16384;
