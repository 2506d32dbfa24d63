//! The sidecar `X.json` written beside a bake, and into every EXR's header: what each layer is
//! and how the maps were made. One type for the writer, `merge` and the viewer. Fields are in
//! alphabetical order, which is the order of the file.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// What a bake's files hold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sidecar {
    /// The channels of a layer, as written.
    pub channels: Vec<String>,
    /// `coherent` or `independent`.
    pub flakes: String,
    pub generator: String,
    /// Half floats (else 32-bit).
    pub half: bool,
    pub layers: Vec<SidecarLayer>,
    /// `layers`, `grid` or `files`.
    pub layout: String,
    /// The depth model: `masking` or `no-masking`.
    pub model: String,
    pub paint: String,
    /// Atlas width and height, texels.
    pub resolution: u32,
    /// The scene-file table the bake was made from (less the keys that do not change the maps).
    pub scene: toml::Table,
    pub seed: u64,
    /// Mean texel side on the surface, mm.
    pub texel_mm: f64,
    /// Texels that are cells.
    pub texels: usize,
    /// What each channel's values mean, and their unit.
    pub units: BTreeMap<String, String>,
    pub uv: UvReport,
}

/// One layer: its light, its view, where it is in the files, and what its bake drew.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SidecarLayer {
    /// A camera's position, world space, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<[f64; 3]>,
    /// Texels drawn from the central limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub central_limit_texels: Option<u64>,
    /// `layers` layout: the prefix of its channels (empty for a single layer).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel_prefix: Option<String>,
    /// Values above the largest half float, clamped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clamped: Option<u64>,
    /// `files` layout: its file, beside the sidecar.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// A distant light's direction (towards it), world space, unit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub light_dir: Option<[f64; 3]>,
    /// A lamp's position, world space, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub light_pos: Option<[f64; 3]>,
    /// A distant light's angular radius, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub light_radius_deg: Option<f64>,
    /// A lamp's radius, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub light_radius_m: Option<f64>,
    /// The largest `<N>` of any texel.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_expected_per_texel: Option<f64>,
    pub name: String,
    /// Sparkles drawn over the atlas.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sparkles: Option<f64>,
    /// `grid` layout: its tile, `[x, y, width, height]` in pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tile: Option<[u32; 4]>,
    /// Non-zero values below the smallest half float, written as 0 or as it; absent when none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub underflow: Option<u64>,
    /// A distant viewer's direction (towards it), world space, unit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub view_dir: Option<[f64; 3]>,
}

impl SidecarLayer {
    /// Towards the light: its direction, or a lamp's position.
    pub fn light(&self) -> Option<[f64; 3]> {
        self.light_dir.or(self.light_pos)
    }

    /// Towards the viewer: its direction, or a camera's position.
    pub fn view(&self) -> Option<[f64; 3]> {
        self.view_dir.or(self.camera)
    }
}

/// Which UVs a bake used and why, and how well they fill the atlas.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UvReport {
    /// Charts of an unwrap, islands of existing UVs.
    pub charts: u32,
    /// Area-weighted standard deviation of log2 of the texel area over the faces.
    pub density_spread: f64,
    pub reason: String,
    /// The `TEXCOORD_n` set used, for existing UVs.
    pub set: Option<u32>,
    /// `existing`, `unwrap` or `xatlas`.
    pub source: String,
    /// Fraction of the atlas's texel centres that are cells.
    pub utilization: f64,
}

impl Sidecar {
    /// The units of the channels, as every sidecar states them.
    pub fn units() -> BTreeMap<String, String> {
        [
            ("R,G,B", "sparkle luminance per unit illuminance E_perp, 1/sr (per unit illuminance at 1 m for a lamp)"),
            ("A", "texel coverage (0 in the gutter)"),
            ("N", "sparkles in the texel"),
            ("mean.R,mean.G,mean.B", "analytic mean of R,G,B: f_flake cos theta', 1/sr"),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
    }

    /// The file's text: pretty JSON and a newline.
    pub fn to_text(&self) -> String {
        serde_json::to_string_pretty(self).expect("json of plain values") + "\n"
    }
}

/// A shard's record in its EXR header: which part of which bake it holds, for `merge`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardRecord {
    /// Per layer of the shard: sparkles, largest `<N>`, clamped values, central-limit texels.
    pub layer_stats: Vec<(f64, f64, u64, u64)>,
    /// Per layer of the shard: values below the smallest half float and the largest value
    /// (absent when no layer has such values).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub layer_underflow: Vec<(u64, f64)>,
    pub scene: toml::Table,
    pub shard: ShardPart,
}

/// The part of a bake one shard holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardPart {
    pub count: u32,
    pub index: u32,
    /// The layers baked, by index in the scene.
    pub layers: Vec<usize>,
    /// The rows baked, `[start, end)`, when the shard is a band of one layer.
    pub rows: Option<[u32; 2]>,
}
