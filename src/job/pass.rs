//! The band pass: bake every layer of a band of rows, encode the band's EXR blocks, and gather
//! the preview, so that memory follows the band and not the atlas.

use std::ops::Range;
use std::sync::Mutex;
use std::time::Instant;

use rayon::prelude::*;

use crate::bake::{self, Quantity};
use crate::output::{EncodeError, EncodedRows, WriteError};
use crate::raster::{Owners, TexelSet};
use crate::samples::Samples;
use crate::scene::BakeJob;

use super::layout::{Content, OutFile, Source, grid_shape};
use super::prepare::{Prepared, check_cells};
use super::summary::{BakeError, Summary};
use super::{Clock, Progress};
use crate::bake::LayerStats;
use crate::output::UvReport;

/// Atlas rows per band of the pass: a multiple of the EXR block height, small enough that a
/// band's texels and planes stay in cache.
pub const PASS_ROWS: u32 = 32;

/// Bands per thread in a window of the pass (see the window loop in [`pass`]).
pub const WINDOW_BANDS_PER_THREAD: usize = 2;

/// The bands of the pass: rows cut every [`PASS_ROWS`] and at the ends of a shard's rows.
pub(super) fn pass_bands(resolution: u32, shard_rows: Option<&Range<u32>>) -> Vec<Range<u32>> {
    let mut cuts: Vec<u32> = (0..resolution).step_by(PASS_ROWS as usize).chain([resolution]).collect();
    if let Some(r) = shard_rows {
        cuts.extend([r.start, r.end]);
    }
    cuts.sort_unstable();
    cuts.dedup();
    cuts.windows(2).map(|w| w[0]..w[1]).collect()
}

/// What one band of the pass produced.
pub(super) struct BandOut {
    pub(super) rows: Range<u32>,
    pub(super) encoded: Vec<(usize, EncodedRows)>,
    pub(super) stats: Vec<LayerStats>,
    pub(super) texels: usize,
    pub(super) gutter: usize,
    pub(super) area_m2: f64,
    pub(super) overlapping: usize,
    /// CPU seconds spent rasterising, baking and compressing.
    pub(super) cpu: [f64; 3],
}

/// What the pass leaves for writing.
pub(super) struct Outcome {
    pub(super) files: Vec<OutFile>,
    pub(super) preview: Option<Preview>,
}

/// The preview image being summed, [`PREVIEW_MAX`] pixels on a side at most.
pub(super) struct Preview {
    /// Atlas texels per preview pixel side.
    pub(super) k: usize,
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) sums: Vec<[f32; 4]>,
}

/// The pass over the atlas: band by band (bands in parallel), rasterise, bake every layer,
/// and compress the files' blocks; nothing of the whole atlas is held but compressed blocks.
#[allow(clippy::too_many_arguments)]
pub(super) fn pass(
    job: &BakeJob,
    prepared: &Prepared,
    layers: &[usize],
    shard_rows: Option<&Range<u32>>,
    source: &Source,
    mut files: Vec<OutFile>,
    summary: &mut Summary,
    clock: &mut Clock,
    observe: &mut dyn FnMut(Progress),
) -> Result<Outcome, BakeError> {
    let started = Instant::now();
    let quantities = job.channels.quantities();
    let (w, h) = (job.resolution as usize, job.resolution as usize);
    let has = |q: Quantity| quantities.contains(&q);
    let preview_on =
        job.shard.is_none() && [Quantity::R, Quantity::G, Quantity::B, Quantity::MeanG].into_iter().all(has);
    let mut preview = preview_on.then(|| {
        let k = w.div_ceil(PREVIEW_MAX).max(1);
        // Zeroed on every thread before the pass: the bands' sums into it would otherwise take
        // the page faults of an image of up to 1024² (16 MB) under its lock.
        let mut sums = vec![[0.0; 4]; (w / k) * (h / k)];
        sums.par_chunks_mut(4096).for_each(|c| c.fill([0.0; 4]));
        Preview { k, w: w / k, h: h / k, sums }
    });
    let preview_k = preview.as_ref().map(|p| (p.k, p.w, p.h));
    // Bands add their box sums into the preview as they finish, in any order: a preview row
    // spans at most two bands (k <= 16 < PASS_ROWS), so each pixel is 0 + a (+ b), the same
    // float whichever band comes first.
    let shared = preview.as_mut().map(|p| Mutex::new(&mut p.sums[..]));
    let mut cpu = [0.0f64; 3];
    let (mut area_m2, mut overlapping) = (0.0f64, 0usize);
    summary.layers = vec![LayerStats::default(); layers.len()];
    let bands = pass_bands(job.resolution, shard_rows);
    let needs_coverage = files.iter().any(|f| match f.content {
        Content::Channels { coverage, .. } => coverage,
        Content::Grid { .. } => true,
    });
    debug_assert!(
        !needs_coverage || super::layout::writes_coverage(job),
        "the raster counts coverage where a file writes it"
    );
    let active = |rows: &Range<u32>| shard_rows.is_none_or(|r| r.start <= rows.start && rows.end <= r.end);
    // A band's scratch space and cells are kept for the next band, which reuses their space
    // (fresh cells would first be filled with defaults: a tenth of the raster's time). A pool,
    // not one per job: rayon makes a job per split of each window's bands.
    let task = |rows: &Range<u32>,
                (scratch, cells): &mut (bake::Scratch, TexelSet),
                files: &[OutFile],
                owners: Option<&Owners>|
     -> Result<BandOut, BakeError> {
        let t0 = Instant::now();
        let empty;
        let set = if let (true, Some(owners)) = (active(rows), owners) {
            prepared.raster.band_into(owners, rows.clone(), cells);
            &*cells
        } else {
            empty =
                TexelSet { width: job.resolution, height: job.resolution, rows: rows.clone(), ..TexelSet::default() };
            &empty
        };
        let t1 = Instant::now();
        let mut stats = Vec::with_capacity(layers.len());
        let maps: Vec<Vec<(Quantity, Samples)>> = match source {
            Source::Bake { draw, setups } => setups
                .iter()
                .map(|setup| {
                    let m = bake::bake_band(&prepared.model, set, setup, &quantities, draw, scratch);
                    stats.push(m.stats);
                    m.planes
                })
                .collect(),
            Source::Shards(planes) => {
                let range = rows.start as usize * w..rows.end as usize * w;
                layers
                    .iter()
                    .map(|&i| {
                        quantities.iter().zip(&planes[i]).map(|(&q, c)| (q, c.values.slice(range.clone()))).collect()
                    })
                    .collect()
            }
        };
        let t2 = Instant::now();
        let coverage = needs_coverage.then(|| {
            let mut v = vec![0.0f32; rows.len() * w];
            let offset = rows.start as usize * w;
            for t in set.cells() {
                v[t.pixel as usize - offset] = t.coverage;
            }
            Samples::from_f32(&v, job.half)
        });
        let encoded = encode_band(job, files, layers.len(), rows, &maps, coverage.as_ref())?;
        if let (Some((k, pw, ph)), Some(shared)) = (preview_k, shared.as_ref()) {
            add_preview(&maps[0], rows, w, (k, pw, ph), shared);
        }
        let t3 = Instant::now();
        Ok(BandOut {
            rows: rows.clone(),
            encoded,
            stats,
            texels: set.cells().len(),
            gutter: set.gutter.len(),
            area_m2: set.area_m2(),
            overlapping: set.overlapping,
            cpu: [(t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64(), (t3 - t2).as_secs_f64()],
        })
    };
    // A window of bands at a time, for progress and so that the first pass of the raster
    // (which triangle owns each texel centre) is held for a window's rows only. One first pass
    // serves a window's bands and the rows their gutters reach into: each band's own would
    // rasterise the gutter rows of its neighbours again. The next window's first pass runs
    // beside this window's bands, so that a thread that runs out of bands has work and neither
    // waits at the window's end; the window can then be small. Two bands a thread against
    // eight: the same wall time (16k-triangle sphere at 2048², 1.00 over 16 paired runs) and
    // 6 MB less at the peak.
    let window = WINDOW_BANDS_PER_THREAD * rayon::current_num_threads();
    let spaces: Mutex<Vec<(bake::Scratch, TexelSet)>> = Mutex::new(Vec::new());
    let groups: Vec<&[Range<u32>]> = bands.chunks(window).collect();
    let first_pass =
        |group: Option<&[Range<u32>]>| group.and_then(|g| prepared.raster.owners_for(g.iter().filter(|r| active(r))));
    let mut next = first_pass(groups.first().copied());
    for (i, group) in groups.iter().enumerate() {
        let owners = next.take();
        let outs: Vec<Result<BandOut, BakeError>>;
        (outs, next) = rayon::join(
            || {
                group
                    .par_iter()
                    .map(|rows| {
                        let mut space =
                            spaces.lock().expect("no band panics while it holds the pool").pop().unwrap_or_default();
                        let out = task(rows, &mut space, &files, owners.as_ref());
                        spaces.lock().expect("no band panics while it holds the pool").push(space);
                        out
                    })
                    .collect()
            },
            || first_pass(groups.get(i + 1).copied()),
        );
        cpu[0] += owners.as_ref().map_or(0.0, Owners::cpu_seconds);
        drop(owners);
        for out in outs {
            let out = out?;
            for (f, rows) in out.encoded {
                let file = &mut files[f];
                file.writer.add(rows).map_err(|e| WriteError::encoding(&file.path, e))?;
            }
            for (total, s) in summary.layers.iter_mut().zip(&out.stats) {
                total.add(s);
            }
            summary.texels += out.texels;
            summary.gutter_texels += out.gutter;
            area_m2 += out.area_m2;
            overlapping += out.overlapping;
            for c in 0..3 {
                cpu[c] += out.cpu[c];
            }
            observe(Progress::Rows { done: out.rows.end, of: job.resolution });
        }
    }
    check_cells(job, prepared, summary, area_m2, overlapping)?;
    summary.uv = UvReport::new(&prepared.uv_mesh, &prepared.uv_reason, summary.texels, job.resolution);
    // The three stages run fused on every thread: their wall time is split in proportion to
    // the CPU time each took.
    let wall = started.elapsed().as_secs_f64();
    let total: f64 = cpu.iter().sum::<f64>().max(1e-12);
    for (name, c) in ["raster", "bake", "compress"].into_iter().zip(cpu) {
        summary.stages.push((name, wall * c / total));
    }
    clock.0 = Instant::now();
    Ok(Outcome { files, preview })
}

/// The compressed blocks (and straddling lines) of one band for every output file.
pub(super) fn encode_band(
    job: &BakeJob,
    files: &[OutFile],
    layer_count: usize,
    rows: &Range<u32>,
    maps: &[Vec<(Quantity, Samples)>],
    coverage: Option<&Samples>,
) -> Result<Vec<(usize, EncodedRows)>, BakeError> {
    let coverage = || coverage.expect("the coverage plane is made when a file writes it");
    let (w, h) = (job.resolution as usize, job.resolution as usize);
    let mut encoded = Vec::new();
    for (f, file) in files.iter().enumerate() {
        let err = |e: EncodeError| BakeError::Write(WriteError::encoding(&file.path, e));
        match &file.content {
            Content::Channels { coverage: with_coverage, layers: ks } => {
                let mut planes: Vec<&Samples> = Vec::new();
                if *with_coverage {
                    planes.push(coverage());
                }
                for &k in ks {
                    planes.extend(maps[k].iter().map(|(_, s)| s));
                }
                encoded.push((f, file.writer.encode(rows.start as usize, &planes).map_err(err)?));
            }
            Content::Grid { quantities: group } => {
                // The band's rows of every tile row of the grid, tiles side by side.
                let (cols, grid_rows) = grid_shape(layer_count);
                let n = rows.len();
                for ty in 0..grid_rows {
                    let mut tiles: Vec<Samples> = (0..4).map(|_| Samples::zeros(cols * w * n, job.half)).collect();
                    for tx in 0..cols {
                        let Some(m) = maps.get(ty * cols + tx) else { continue };
                        let sources = group.map(|g| m.iter().find(|(q, _)| *q == g).map(|(_, s)| s));
                        for (tile, src) in tiles.iter_mut().zip(sources.into_iter().chain([Some(coverage())])) {
                            let Some(src) = src else { continue };
                            for y in 0..n {
                                tile.copy_from(y * cols * w + tx * w, src, y * w, w)
                                    .map_err(|e| err(EncodeError::Shape(e)))?;
                            }
                        }
                    }
                    let planes: Vec<&Samples> = tiles.iter().collect();
                    encoded.push((f, file.writer.encode(ty * h + rows.start as usize, &planes).map_err(err)?));
                }
            }
        }
    }
    Ok(encoded)
}

/// Adds the box sums (R, G, B, mean.G) of atlas `rows` into the preview rows they touch, `k`
/// texels per preview pixel side: each preview row summed apart, then added under the lock.
fn add_preview(
    maps: &[(Quantity, Samples)],
    rows: &Range<u32>,
    w: usize,
    (k, pw, ph): (usize, usize, usize),
    preview: &Mutex<&mut [[f32; 4]]>,
) {
    let get = |q: Quantity| maps.iter().find(|(p, _)| *p == q).map(|(_, s)| s).expect("preview quantities baked");
    let planes = [get(Quantity::R), get(Quantity::G), get(Quantity::B), get(Quantity::MeanG)];
    let scale = 1.0 / (k * k) as f32;
    // A plane's sums apart from the others', so that the loops over a row vectorise.
    let (mut line, mut sums) = (vec![0.0f32; pw * k], [(); 4].map(|_| vec![0.0f32; pw]));
    let (first, last) = (rows.start as usize, (rows.end as usize).min(ph * k));
    for py in first / k..last.div_ceil(k) {
        sums.iter_mut().for_each(|s| s.fill(0.0));
        for y in (py * k).max(first)..((py + 1) * k).min(last) {
            let row = (y - first) * w;
            for (plane, sums) in planes.iter().zip(&mut sums) {
                plane.read_into(row, &mut line);
                // The common widths (atlases up to 1024², 2048² and 4096²) as constants.
                match k {
                    1 => add_box_rows(sums, &line, 1, scale),
                    2 => add_box_rows(sums, &line, 2, scale),
                    4 => add_box_rows(sums, &line, 4, scale),
                    _ => add_box_rows(sums, &line, k, scale),
                }
            }
        }
        let mut image = preview.lock().expect("no band panics while it holds the preview");
        for (x, dst) in image[py * pw..(py + 1) * pw].iter_mut().enumerate() {
            for c in 0..4 {
                dst[c] += sums[c][x];
            }
        }
    }
}

/// Adds each box row of `k` values of `line`, times `scale`, into `sums`. Inlined, so that a
/// caller's constant width makes a loop that vectorises across boxes.
#[inline(always)]
fn add_box_rows(sums: &mut [f32], line: &[f32], k: usize, scale: f32) {
    for (s, box_row) in sums.iter_mut().zip(line.chunks_exact(k)) {
        *s += box_row[1..].iter().fold(box_row[0], |sum, &x| sum + x) * scale;
    }
}

/// Largest side of the preview PNG, pixels.
pub(super) const PREVIEW_MAX: usize = 1024;
