//! How layers are laid out in files: one EXR of layers, a grid of tiles, or a file per layer.

use std::path::{Path, PathBuf};

use crate::bake::{Draw, LayerSetup, Quantity};
use crate::output::{Channel, ExrWriter, WriteError};
use crate::scene::{BakeJob, Layout};

use super::summary::BakeError;

/// Where the values of a band's layers come from.
pub(super) enum Source<'a> {
    /// Baked here.
    Bake { draw: Draw, setups: &'a [LayerSetup] },
    /// Read from shards: every layer of the job, its planes in quantity order.
    Shards(&'a [Vec<Channel>]),
}

/// One output EXR of the pass.
pub(super) struct OutFile {
    pub(super) path: PathBuf,
    pub(super) writer: ExrWriter,
    pub(super) content: Content,
    /// The layer whose file this is (the `files` layout): its metadata names only it.
    pub(super) layer: Option<usize>,
}

pub(super) enum Content {
    /// The coverage channel when asked for, then the quantities of the pass layers listed.
    Channels { coverage: bool, layers: Vec<usize> },
    /// The pass layers as tiles of a grid: three quantities as R, G, B, and the coverage as A.
    Grid { quantities: [Quantity; 3] },
}

/// The EXR files of a bake of `layers` (job layer ids), with their channels.
pub(super) fn plan(job: &BakeJob, layers: &[usize]) -> Result<Vec<OutFile>, BakeError> {
    let quantities = job.channels.quantities();
    let (w, h) = (job.resolution, job.resolution);
    let names = |coverage: bool, ks: &[usize], prefixed: bool| -> Vec<String> {
        let mut v: Vec<String> = Vec::new();
        if coverage {
            v.push("A".into());
        }
        for &k in ks {
            let prefix = if prefixed { format!("{}.", job.layers[layers[k]].name) } else { String::new() };
            v.extend(quantities.iter().map(|q| format!("{prefix}{}", q.name())));
        }
        v
    };
    let file = |path: PathBuf, width: u32, height: u32, names: Vec<String>, content: Content, layer: Option<usize>| {
        let writer = ExrWriter::new(width, height, &names, job.half)
            .map_err(|e| BakeError::Write(WriteError::encoding(&path, e)))?;
        Ok(OutFile { path, writer, content, layer })
    };
    let all: Vec<usize> = (0..layers.len()).collect();
    if job.shard.is_some() {
        let n = names(false, &all, true);
        return Ok(vec![file(job.out.clone(), w, h, n, Content::Channels { coverage: false, layers: all }, None)?]);
    }
    match job.layout {
        Layout::Layers => {
            let n = names(job.channels.coverage, &all, layers.len() > 1);
            let content = Content::Channels { coverage: job.channels.coverage, layers: all };
            Ok(vec![file(job.out.clone(), w, h, n, content, None)?])
        }
        Layout::Files => all
            .iter()
            .map(|&k| {
                let path = layer_file(&job.out, &job.layers[layers[k]].name);
                let content = Content::Channels { coverage: job.channels.coverage, layers: vec![k] };
                file(path, w, h, names(job.channels.coverage, &[k], false), content, Some(layers[k]))
            })
            .collect(),
        Layout::Grid => {
            let (cols, rows) = grid_shape(layers.len());
            let (gw, gh) = (cols as u32 * w, rows as u32 * h);
            let rgba: Vec<String> = ["R", "G", "B", "A"].map(String::from).to_vec();
            let mut files = Vec::new();
            if job.channels.rgb.iter().any(|&c| c) {
                let content = Content::Grid { quantities: [Quantity::R, Quantity::G, Quantity::B] };
                files.push(file(job.out.clone(), gw, gh, rgba.clone(), content, None)?);
            }
            if job.channels.mean.iter().any(|&c| c) {
                let content = Content::Grid { quantities: [Quantity::MeanR, Quantity::MeanG, Quantity::MeanB] };
                files.push(file(sibling(&job.out, "mean.exr"), gw, gh, rgba, content, None)?);
            }
            Ok(files)
        }
    }
}

/// Whether a file of the bake writes the coverage channel (`A`; always in the grid layout, never
/// in a shard, whose merge rasterises again): the raster counts subsamples only then.
pub(super) fn writes_coverage(job: &BakeJob) -> bool {
    job.shard.is_none() && (job.channels.coverage || job.layout == Layout::Grid)
}

/// `X.exr` → `X.<layer>.exr`.
pub fn layer_file(out: &Path, layer: &str) -> PathBuf {
    let stem = out.file_stem().map_or("out".into(), |s| s.to_string_lossy().into_owned());
    out.with_file_name(format!("{stem}.{layer}.exr"))
}

/// Grid of tiles for `n` layers: columns, rows.
pub(super) fn grid_shape(n: usize) -> (usize, usize) {
    let cols = (n as f64).sqrt().ceil() as usize;
    (cols, n.div_ceil(cols))
}

/// `X.exr` → `X.<ext>` beside it.
pub fn sibling(out: &Path, ext: &str) -> PathBuf {
    out.with_extension(ext)
}
