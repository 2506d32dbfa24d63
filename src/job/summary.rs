//! What a bake did: per-layer statistics, the summary line's figures, which UVs were used,
//! and why a bake failed.

use std::fmt;
use std::path::{Path, PathBuf};

use crate::bake::LayerStats;
use crate::config::ParamError;
use crate::mesh::MeshError;
use crate::output::{UvReport, WriteError};
use crate::unwrap::{self, UnwrapError};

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

    /// The one line a bake prints when it is done: what was baked from `mesh`, how, and into `out`.
    pub fn line(&self, mesh: &Path, out: &Path) -> String {
        let stages: Vec<String> = self.stages.iter().map(|(n, t)| format!("{n} {:.0} ms", t * 1e3)).collect();
        format!(
            "baked {} layer(s) of {} texels ({:.3} mm each, {} gutter) of {}: uv {} ({}; {} charts, {:.0} % of the atlas); up to {:.3e} sparkles per texel, {} drawn; {}; wrote {}",
            self.layers.len(),
            self.texels,
            self.texel_mm,
            self.gutter_texels,
            mesh.display(),
            self.uv.source,
            self.uv.reason,
            self.uv.charts,
            100.0 * self.uv.utilization,
            self.max_expected(),
            self.sparkles(),
            stages.join(", "),
            out.display()
        )
    }
}

impl UvReport {
    /// For the atlas `m`, chosen for `reason`, of which `texels` of `resolution`² are cells.
    pub(super) fn new(m: &unwrap::UvMesh, reason: &str, texels: usize, resolution: u32) -> Self {
        UvReport {
            source: m.source.name().into(),
            set: m.source.set(),
            reason: reason.to_string(),
            charts: m.source.charts().unwrap_or_else(|| unwrap::islands(m)),
            utilization: texels as f64 / (resolution as f64).powi(2),
            density_spread: unwrap::density_spread(m),
        }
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
