//! What a bake did: per-layer statistics, the summary line's figures, which UVs were used,
//! and why a bake failed.

use std::fmt;
use std::path::PathBuf;

use crate::bake;
use crate::config::ParamError;
use crate::mesh::MeshError;
use crate::output::WriteError;
use crate::unwrap::{self, UnwrapError};

/// Statistics of one layer, as the sidecar reports them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LayerStats {
    pub sparkles: f64,
    pub max_expected: f64,
    pub clamped: u64,
    /// Texels drawn from the central limit (`<N>` above the normal threshold).
    pub central_limit: u64,
}

impl LayerStats {
    /// Adds the statistics of another part of the same layer (a band, a shard).
    pub(super) fn add(&mut self, other: &LayerStats) {
        self.sparkles += other.sparkles;
        self.max_expected = self.max_expected.max(other.max_expected);
        self.clamped += other.clamped;
        self.central_limit += other.central_limit;
    }

    /// As a shard's metadata holds it.
    pub(super) fn to_json(self) -> serde_json::Value {
        serde_json::json!([self.sparkles, self.max_expected, self.clamped, self.central_limit])
    }

    pub(super) fn from_json(v: &serde_json::Value) -> Self {
        LayerStats {
            sparkles: v[0].as_f64().unwrap_or(0.0),
            max_expected: v[1].as_f64().unwrap_or(0.0),
            clamped: v[2].as_u64().unwrap_or(0),
            central_limit: v[3].as_u64().unwrap_or(0),
        }
    }
}

impl From<&bake::LayerMaps> for LayerStats {
    fn from(m: &bake::LayerMaps) -> Self {
        LayerStats {
            sparkles: m.sparkles,
            max_expected: m.max_expected,
            clamped: m.clamped,
            central_limit: m.central_limit,
        }
    }
}

/// What a bake did.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    pub texels: usize,
    pub gutter_texels: usize,
    /// Mean texel side on the surface, mm.
    pub texel_mm: f64,
    pub layers: Vec<LayerStats>,
    pub stages: Vec<(&'static str, f64)>,
    /// Which UVs were used (for a shard, `utilization` counts its rows only).
    pub uv: UvReport,
    pub warnings: Vec<String>,
    pub files: Vec<PathBuf>,
}

impl Summary {
    /// Expected sparkles in the brightest texel of any layer.
    pub fn max_expected(&self) -> f64 {
        self.layers.iter().map(|l| l.max_expected).fold(0.0, f64::max)
    }
    pub fn sparkles(&self) -> f64 {
        self.layers.iter().map(|l| l.sparkles).sum()
    }
}

/// Which UVs a bake used and why, and how well they fill the atlas.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UvReport {
    /// `existing`, `unwrap` or `xatlas`.
    pub source: &'static str,
    /// The `TEXCOORD_n` set used, for existing UVs.
    pub set: Option<u32>,
    pub reason: String,
    /// Charts of an unwrap, islands of existing UVs.
    pub charts: u32,
    /// Fraction of the atlas's texel centres that are cells.
    pub utilization: f64,
    /// Area-weighted standard deviation of log2 of the texel area over the faces.
    pub density_spread: f64,
}

impl UvReport {
    /// For the atlas `m`, chosen for `reason`, of which `texels` of `resolution`² are cells.
    pub(super) fn new(m: &unwrap::UvMesh, reason: &str, texels: usize, resolution: u32) -> Self {
        UvReport {
            source: m.source.name(),
            set: m.source.set(),
            reason: reason.to_string(),
            charts: m.source.charts().unwrap_or_else(|| unwrap::islands(m)),
            utilization: texels as f64 / (resolution as f64).powi(2),
            density_spread: unwrap::density_spread(m),
        }
    }

    pub(super) fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "source": self.source,
            "set": self.set,
            "reason": self.reason,
            "charts": self.charts,
            "utilization": self.utilization,
            "density_spread": self.density_spread,
        })
    }
}

/// A failure at one stage of the bake.
#[derive(Debug)]
pub enum BakeError {
    Param(ParamError),
    Mesh(MeshError),
    Unwrap {
        path: PathBuf,
        error: UnwrapError,
    },
    Write(WriteError),
    /// A shard file that cannot be merged.
    Merge {
        path: PathBuf,
        reason: String,
    },
}

impl fmt::Display for BakeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BakeError::Param(e) => e.fmt(f),
            BakeError::Mesh(e) => e.fmt(f),
            BakeError::Unwrap { path, error } => write!(f, "{}: {error}", path.display()),
            BakeError::Write(e) => e.fmt(f),
            BakeError::Merge { path, reason } => {
                write!(f, "{}: cannot merge: {reason}", path.display())
            }
        }
    }
}

impl std::error::Error for BakeError {}

impl From<ParamError> for BakeError {
    fn from(e: ParamError) -> Self {
        BakeError::Param(e)
    }
}

impl From<MeshError> for BakeError {
    fn from(e: MeshError) -> Self {
        BakeError::Mesh(e)
    }
}

impl From<WriteError> for BakeError {
    fn from(e: WriteError) -> Self {
        BakeError::Write(e)
    }
}
