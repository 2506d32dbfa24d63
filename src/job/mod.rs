//! One bake from start to end: load → unwrap → rasterise → bake → write. Each stage hands a
//! plain value to the next; this module sequences them over the layers, times them, lays the
//! layers out in files, and joins shards baked elsewhere.

use std::path::Path;
use std::time::Instant;

use rayon::prelude::*;

use crate::bake::LayerSetup;
use crate::config::ParamError;
use crate::samples::{HALF_MAX, HALF_MIN};
use crate::scene::{BakeJob, Layout};

use finish::finish;
use layout::{Source, grid_shape, plan};
use pass::pass;
pub use pass::{PASS_ROWS, WINDOW_BANDS_PER_THREAD};
use prepare::prepare;
use shard::shard_part;

mod debug;
mod finish;
mod layout;
mod pass;
mod prepare;
mod shard;
mod summary;

pub use debug::{LayerReport, TexelReport, debug_texel};
pub use layout::{layer_file, sibling};
pub use shard::merge;
pub use summary::{BakeError, Summary};

/// Times the stages of a bake.
struct Clock(Instant);

impl Clock {
    fn lap(&mut self, summary: &mut Summary, stage: &'static str) {
        summary.stages.push((stage, self.0.elapsed().as_secs_f64()));
        self.0 = Instant::now();
    }
}

/// Memory a bake needs at its peak, bytes: every output's compressed blocks, kept until the
/// metadata is known (at most the raw size: ZIP grows incompressible data by well under 1 %),
/// and the bands in flight.
pub fn estimate_memory(job: &BakeJob) -> u64 {
    let pixels = job.resolution as u64 * job.resolution as u64;
    let quantities = job.channels.quantities().len() as u64;
    let sample = if job.half { 2 } else { 4 };
    let layers = shard_part(job).0.len() as u64;
    let coverage = u64::from(job.channels.coverage);
    let channel_planes = match (job.layout, job.shard) {
        (Layout::Grid, None) => {
            let (cols, rows) = grid_shape(job.layers.len());
            (cols * rows) as u64 * 4 * 2
        }
        (_, Some(_)) => layers * quantities,
        (Layout::Files, None) => layers * (quantities + coverage),
        (Layout::Layers, None) => layers * quantities + coverage,
    };
    let outputs = pixels * channel_planes * sample * 101 / 100;
    let band_pixels = ((PASS_ROWS + 2 * job.gutter) as u64 * job.resolution as u64).min(pixels);
    let per_band = band_pixels * (std::mem::size_of::<crate::raster::Texel>() as u64 + 5)
        + band_pixels * (quantities * 4 + layers * quantities * sample) * 2;
    // Two windows' first passes of the raster (one in use, the next being made): an owner
    // (4 bytes) and a subsample count per pixel.
    let threads = rayon::current_num_threads() as u64;
    let window_rows = WINDOW_BANDS_PER_THREAD as u64 * threads * PASS_ROWS as u64 + 2 * job.gutter as u64;
    let first_pass = 2 * (window_rows * job.resolution as u64).min(pixels) * 5;
    outputs + 2 * threads * per_band + first_pass
}

/// Runs the whole bake (or the part of it that `job.shard` names).
pub fn run(job: &BakeJob) -> Result<Summary, BakeError> {
    run_observed(job, &mut |_| {})
}

/// Where a bake is, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// The per-mesh stages (load, unwrap) begin.
    Preparing,
    /// The per-mesh stages are done.
    Prepared,
    /// Rows `done` of `of` are baked (every layer of them).
    Rows { done: u32, of: u32 },
}

/// [`run`], telling `observe` as each stage ends.
pub fn run_observed(job: &BakeJob, observe: &mut dyn FnMut(Progress)) -> Result<Summary, BakeError> {
    let need = estimate_memory(job);
    if need > job.max_memory {
        let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
        return Err(ParamError::new(
            "--max-memory",
            "",
            format!(
                "the bake needs about {:.1} GiB, more than the limit of {:.1} GiB; use --shard I/N, fewer --channels, a lower --resolution, or raise --max-memory",
                gib(need),
                gib(job.max_memory)
            ),
        )
        .into());
    }
    // `--out X.exr` writes `X.glb`: baking `X.glb` into `X.exr` in its folder would replace the
    // input with the baked copy.
    let same = |a: &Path, b: &Path| matches!((a.canonicalize(), b.canonicalize()), (Ok(a), Ok(b)) if a == b);
    if job.shard.is_none() && ["glb", "png", "json"].iter().any(|ext| same(&sibling(&job.out, ext), &job.mesh)) {
        return Err(ParamError::new(
            format!("--out {}", job.out.display()),
            "",
            format!(
                "would overwrite the input mesh {} with the baked one; give --out another name or folder",
                job.mesh.display()
            ),
        )
        .into());
    }
    let mut summary = Summary::default();
    let mut clock = Clock(Instant::now());
    observe(Progress::Preparing);
    let prepared = prepare(job, &mut summary, &mut clock)?;
    observe(Progress::Prepared);
    let (layer_ids, rows) = shard_part(job);
    let quantities = job.channels.quantities();
    let draw = job.draw(prepared.centre);
    // Each layer's table over normals is measured against the model as it is made: layers in
    // parallel.
    let setups: Vec<LayerSetup> = layer_ids
        .par_iter()
        .map(|&i| draw.setup(&prepared.model, &job.layers[i].layer, i as u64, &quantities))
        .collect();
    let source = Source::Bake { draw, setups: &setups };
    let files = plan(job, &layer_ids)?;
    let outcome = pass(job, &prepared, &layer_ids, rows.as_ref(), &source, files, &mut summary, &mut clock, observe)?;
    for (l, stats) in summary.layers.iter().enumerate() {
        let name = &job.layers[layer_ids[l]].name;
        if stats.clamped > 0 {
            summary.warnings.push(format!(
                "layer {name}: {} values exceed the half-float range and were clamped to {HALF_MAX}; use --float",
                stats.clamped
            ));
        }
        if stats.underflow_matters() {
            summary.warnings.push(format!(
                "layer {name}: its largest value is {:.3e} and {} non-zero values are below the smallest half \
                 float ({HALF_MIN:.3e}), written as 0 or as it; use --float",
                stats.largest, stats.underflow
            ));
        }
    }
    finish(job, &prepared, &layer_ids, rows, outcome, &mut summary)?;
    clock.lap(&mut summary, "write");
    Ok(summary)
}
