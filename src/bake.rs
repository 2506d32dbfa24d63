//! Baking one layer (one light, one view) over a texel set: each texel is a cell of the model,
//! evaluated in parallel with a random stream keyed by (seed, layer, pixel), so the result does
//! not depend on the thread count.

use rayon::prelude::*;

use crate::raster::{Texel, TexelSet};
use crate::samples::{HALF_MAX, HALF_MIN, Samples};
use crate::sparkle::Model;
use crate::sparkle::layer::{BATCH, Memo, Value, Wanted};
pub use crate::sparkle::layer::{Flakes, Layer, LayerSetup, Light, View};

/// A per-layer quantity written to a map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// `L / E_perp` per channel, 1/sr.
    R,
    G,
    B,
    /// Sparkles drawn in the texel.
    N,
    /// Analytic mean of `L / E_perp` per channel, 1/sr.
    MeanR,
    MeanG,
    MeanB,
}

impl Quantity {
    pub const ALL: [Quantity; 7] =
        [Quantity::R, Quantity::G, Quantity::B, Quantity::N, Quantity::MeanR, Quantity::MeanG, Quantity::MeanB];

    /// The EXR channel name.
    pub fn name(self) -> &'static str {
        ["R", "G", "B", "N", "mean.R", "mean.G", "mean.B"][self as usize]
    }

    fn is_mean(self) -> bool {
        self as usize >= 4
    }
}

/// The maps of one layer: one pixel plane per asked quantity, gutter pixels repeating their
/// cell, as half floats when the output is half.
#[derive(Debug, Clone, Default)]
pub struct LayerMaps {
    pub planes: Vec<(Quantity, Samples)>,
    pub stats: LayerStats,
}

/// What a layer's bake drew, over a band, a shard or the atlas; the sidecar reports it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LayerStats {
    /// Sum of the counts.
    pub sparkles: f64,
    /// The largest `<N>` of any cell: sparkles per texel at the highlight.
    pub max_expected: f64,
    /// Values above the largest half float, clamped (half output only).
    pub clamped: u64,
    /// Texels whose `<N>` exceeded the normal threshold, drawn from the central limit.
    pub central_limit: u64,
    /// Non-zero values below the smallest half float (`2^-24`), written as 0 or as it (half
    /// output only).
    pub underflow: u64,
    /// The largest value written (half output only): underflow matters only when it is small.
    pub largest: f64,
}

impl LayerStats {
    /// Keeps `expected` if it is the largest `<N>` yet: a comparison where `f64::max` also
    /// orders NaNs, which `<N>` never is, at a few instructions a texel more.
    #[inline(always)]
    fn raise_expected(&mut self, expected: f64) {
        if expected > self.max_expected {
            self.max_expected = expected;
        }
    }

    /// Adds the statistics of another part of the same layer (a run, a band, a shard).
    pub fn add(&mut self, other: &LayerStats) {
        self.sparkles += other.sparkles;
        self.max_expected = self.max_expected.max(other.max_expected);
        self.clamped += other.clamped;
        self.central_limit += other.central_limit;
        self.underflow += other.underflow;
        self.largest = self.largest.max(other.largest);
    }

    /// Whether the values below the smallest half float are not negligible against the layer's
    /// largest: they are lost within four decades of it.
    pub fn underflow_matters(&self) -> bool {
        self.underflow > 0 && self.largest < 1e4 * f64::from(HALF_MIN)
    }

    /// As a shard's record holds it: sparkles, largest `<N>`, clamped, central-limit texels
    /// (the underflow count is recorded beside it).
    pub fn to_tuple(self) -> (f64, f64, u64, u64) {
        (self.sparkles, self.max_expected, self.clamped, self.central_limit)
    }

    pub fn from_tuple(
        (sparkles, max_expected, clamped, central_limit): (f64, f64, u64, u64),
        (underflow, largest): (u64, f64),
    ) -> Self {
        LayerStats { sparkles, max_expected, clamped, central_limit, underflow, largest }
    }
}

impl LayerMaps {
    pub fn get(&self, q: Quantity) -> Option<&Samples> {
        self.planes.iter().find(|(p, _)| *p == q).map(|(_, v)| v)
    }
}

/// How a bake draws: the same for every layer of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draw {
    pub seed: u64,
    pub flakes: Flakes,
    /// Flip normals of texels seen from behind.
    pub double_sided: bool,
    /// Round to half floats (clamped to the largest finite one).
    pub half: bool,
}

impl Draw {
    /// Layer `index` of the bake set up for the `quantities` asked of it.
    pub fn setup(&self, model: &Model, layer: &Layer, index: u64, quantities: &[Quantity]) -> LayerSetup {
        let wanted =
            Wanted { sparkles: quantities.iter().any(|q| !q.is_mean()), mean: quantities.iter().any(|q| q.is_mean()) };
        LayerSetup::new(model, layer, index, self.seed, self.flakes, self.double_sided, wanted)
    }
}

/// Rows of the atlas per parallel work item of a band.
const RUN_ROWS: usize = 8;

/// Single-float planes of the mean quantities, reused from band to band and layer to layer
/// (cleared each time: only texel and gutter pixels are written).
#[derive(Debug, Default)]
pub struct Scratch(Vec<Vec<f32>>);

/// Bakes one layer over a whole texel set: [`LayerSetup`] and [`bake_band`] in one.
pub fn bake_layer(
    model: &Model,
    set: &TexelSet,
    layer: &Layer,
    layer_index: u64,
    quantities: &[Quantity],
    draw: &Draw,
    scratch: &mut Scratch,
) -> LayerMaps {
    bake_band(model, set, &draw.setup(model, layer, layer_index, quantities), quantities, draw, scratch)
}

/// Bakes one layer into pixel planes of the quantities asked for, covering the rows of `set`
/// (a band or the whole atlas); nothing is computed for the other quantities. In steps: the
/// cells, in parallel by runs of rows ([`Band::bake_runs`]); their few sparkle values gathered
/// into zeroed planes ([`Band::gather`]); the gutter ([`Band::fill_gutter`]); the planes in the
/// output's type ([`Band::finish`]).
pub fn bake_band(
    model: &Model,
    set: &TexelSet,
    setup: &LayerSetup,
    quantities: &[Quantity],
    draw: &Draw,
    scratch: &mut Scratch,
) -> LayerMaps {
    let band = Band::new(model, set, setup, quantities, draw);
    // The means have a value at every texel: they are baked into single-float planes and
    // converted at the end, vectorised. R, G, B and N are zero but where a texel sparkles: their
    // few values are gathered and written into zeroed planes of the output's type.
    let dense = band.slots.dense;
    if scratch.0.len() != dense || scratch.0.first().is_some_and(|p| p.len() != band.size) {
        scratch.0 = (0..dense).map(|_| vec![0.0f32; band.size]).collect();
    } else {
        scratch.0.iter_mut().for_each(|p| p.fill(0.0));
    }
    let planes = &mut scratch.0;
    let runs = band.bake_runs(planes);
    let mut sparse = band.gather(&runs);
    let gutter_over = band.fill_gutter(planes, &mut sparse);
    band.finish(planes, sparse, &runs, gutter_over)
}

/// Where a quantity is baked: the `j`-th single-float plane, or the `j`-th plane of few values.
#[derive(Debug, Clone, Copy)]
enum Slot {
    Dense(usize),
    Sparse(usize),
}

/// The slot of each quantity asked for, in their order.
struct Slots {
    of: Vec<Slot>,
    /// How many dense planes (the means).
    dense: usize,
    /// The dense planes of the mean quantities, and which channel each holds.
    means: Vec<(usize, usize)>,
    /// The three means in planes 0, 1, 2 (most bakes): written by three stores.
    rgb_means: bool,
}

impl Slots {
    fn new(quantities: &[Quantity]) -> Self {
        let of: Vec<Slot> = quantities
            .iter()
            .scan((0, 0), |(dense, sparse), q| {
                let slot = if q.is_mean() { Slot::Dense(*dense) } else { Slot::Sparse(*sparse) };
                *(if q.is_mean() { dense } else { sparse }) += 1;
                Some(slot)
            })
            .collect();
        let means = quantities
            .iter()
            .zip(&of)
            .filter_map(|(q, slot)| match slot {
                Slot::Dense(j) => Some((*j, *q as usize - 4)),
                Slot::Sparse(_) => None,
            })
            .collect();
        let rgb_means = means == [(0, 0), (1, 1), (2, 2)];
        Slots { dense: quantities.iter().filter(|q| q.is_mean()).count(), of, means, rgb_means }
    }
}

/// What a run of rows counts as it bakes, and its sparkle values as (pixel in the band, sparse
/// plane, value).
#[derive(Debug, Default)]
struct Run {
    stats: LayerStats,
    sparse: Vec<(u32, u8, f32)>,
}

/// One layer over one band of rows: what every step of [`bake_band`] shares.
struct Band<'a> {
    model: &'a Model,
    set: &'a TexelSet,
    setup: &'a LayerSetup,
    quantities: &'a [Quantity],
    draw: &'a Draw,
    slots: Slots,
    width: usize,
    /// The band's first pixel, and its pixel count.
    offset: usize,
    size: usize,
}

impl<'a> Band<'a> {
    fn new(
        model: &'a Model,
        set: &'a TexelSet,
        setup: &'a LayerSetup,
        quantities: &'a [Quantity],
        draw: &'a Draw,
    ) -> Self {
        let width = set.width as usize;
        Band {
            model,
            set,
            setup,
            quantities,
            draw,
            slots: Slots::new(quantities),
            width,
            offset: set.rows.start as usize * width,
            size: set.rows.len() * width,
        }
    }

    /// Bakes every cell into the dense `planes` and the runs' sparse lists. Texels are sorted by
    /// pixel, so a run of rows owns a contiguous run of texels and a disjoint slice of every
    /// plane: runs bake in parallel without sharing anything.
    fn bake_runs(&self, planes: &mut [Vec<f32>]) -> Vec<Run> {
        let run = RUN_ROWS * self.width;
        let mut runs: Vec<Vec<&mut [f32]>> = (0..self.size.div_ceil(run)).map(|_| Vec::new()).collect();
        for plane in planes.iter_mut() {
            for (b, chunk) in plane.chunks_mut(run).enumerate() {
                runs[b].push(chunk);
            }
        }
        runs.into_par_iter()
            .enumerate()
            .map(|(b, slices)| {
                let (lo, hi) = ((self.offset + b * run) as u32, (self.offset + (b + 1) * run) as u32);
                self.bake_run(lo..hi, slices)
            })
            .collect()
    }

    /// The cells of pixels `pixels`, into `slices` (the run's part of each dense plane).
    fn bake_run(&self, pixels: std::ops::Range<u32>, mut slices: Vec<&mut [f32]>) -> Run {
        let cells = self.set.cells();
        let flat_run = &self.set.flat_run[self.set.core.clone()];
        let first = cells.partition_point(|t| t.pixel < pixels.start);
        let last = cells.partition_point(|t| t.pixel < pixels.end);
        let (half, offset) = (self.draw.half, self.offset as u32);
        let mut out = Run::default();
        let mut memo = Memo::default();
        for (start, batch) in (first..last).step_by(BATCH).zip(cells[first..last].chunks(BATCH)) {
            let write = |t: &Texel, value: Value| {
                let at = (t.pixel - pixels.start) as usize;
                match value {
                    Value::Dark { mean, expected } => {
                        out.stats.raise_expected(expected);
                        write_means(&mut slices, at, mean, &self.slots);
                    }
                    // No sparkle: only the means, as for a dark texel (zeros are not listed).
                    Value::Exact(v, expected, clt) if v[0] == 0.0 && v[1] == 0.0 && v[2] == 0.0 && v[3] == 0.0 => {
                        out.stats.central_limit += u64::from(clt);
                        out.stats.raise_expected(expected);
                        write_means(&mut slices, at, [v[4], v[5], v[6]], &self.slots);
                    }
                    Value::Exact(v, expected, clt) => {
                        out.stats.central_limit += u64::from(clt);
                        out.stats.sparkles += v[3] as f64;
                        out.stats.raise_expected(expected);
                        for (slot, q) in self.slots.of.iter().zip(self.quantities) {
                            let x = v[*q as usize];
                            match *slot {
                                Slot::Dense(j) => slices[j][at] = x,
                                Slot::Sparse(j) if x != 0.0 => {
                                    out.stats.clamped += u64::from(half && x > HALF_MAX);
                                    out.sparse.push((t.pixel - offset, j as u8, x));
                                }
                                Slot::Sparse(_) => {}
                            }
                        }
                    }
                    Value::Nothing => {} // the planes start at zero
                }
            };
            self.setup.decide(self.model, batch, &flat_run[start..start + batch.len()], &mut memo, write);
        }
        out
    }

    /// The sparse planes, zeroed, with the runs' sparkle values written in.
    fn gather(&self, runs: &[Run]) -> Vec<Samples> {
        let mut sparse: Vec<Samples> =
            (0..self.quantities.len() - self.slots.dense).map(|_| Samples::zeros(self.size, self.draw.half)).collect();
        for run in runs {
            for &(at, j, x) in &run.sparse {
                sparse[j as usize].set(at as usize, x);
            }
        }
        sparse
    }

    /// Gutter pixels repeat their cell; a cell outside the band's rows is evaluated again (its
    /// stream is keyed by its pixel, so it draws the same). Returns how many values it wrote into
    /// the dense planes beyond the half-float range, which [`Band::finish`] does not count.
    fn fill_gutter(&self, planes: &mut [Vec<f32>], sparse: &mut [Samples]) -> u64 {
        let (set, offset) = (self.set, self.offset);
        let mut over = 0;
        for &(pix, src) in &set.gutter {
            let at = pix as usize - offset;
            let t = &set.texels[src as usize];
            if set.core.contains(&(src as usize)) {
                let from = t.pixel as usize - offset;
                for plane in planes.iter_mut() {
                    plane[at] = plane[from];
                    over += u64::from(plane[at] > HALF_MAX);
                }
                for plane in sparse.iter_mut() {
                    let x = plane.get(from);
                    if x != 0.0 {
                        plane.set(at, x);
                    }
                }
                continue;
            }
            let mut v = [0.0; 7];
            self.setup.decide(
                self.model,
                std::slice::from_ref(t),
                std::slice::from_ref(&set.flat_run[src as usize]),
                &mut Memo::default(),
                |_, value| match value {
                    Value::Dark { mean, .. } => v = [0.0, 0.0, 0.0, 0.0, mean[0], mean[1], mean[2]],
                    Value::Exact(exact, ..) => v = exact,
                    Value::Nothing => {}
                },
            );
            for (slot, q) in self.slots.of.iter().zip(self.quantities) {
                match *slot {
                    Slot::Dense(j) => {
                        planes[j][at] = v[*q as usize];
                        over += u64::from(planes[j][at] > HALF_MAX);
                    }
                    Slot::Sparse(j) => sparse[j].set(at, v[*q as usize]),
                }
            }
        }
        over
    }

    /// The planes in the output's type, in the order asked, and the layer's statistics (the
    /// cells' means beyond the half-float range are counted here, less the `gutter_over` that
    /// the gutter repeats).
    fn finish(&self, dense: &[Vec<f32>], sparse: Vec<Samples>, runs: &[Run], gutter_over: u64) -> LayerMaps {
        let mut stats = LayerStats::default();
        for run in runs {
            stats.add(&run.stats);
        }
        if self.draw.half {
            // In a pass of its own over the single-float planes rather than a test per value in
            // the texel loop, in eight lanes so that it vectorises (a fold through `f32::max`,
            // whose NaN rule the vector max does not have, and a 64-bit count did not). The
            // values are finite, so the largest is the same.
            let mut over_all = 0u64;
            for plane in dense {
                let (mut largest, mut underflow, mut over) = ([0.0f32; 8], [0u32; 8], [0u32; 8]);
                let chunks = plane.chunks_exact(8);
                let rest = chunks.remainder();
                for chunk in chunks {
                    for k in 0..8 {
                        let x = chunk[k];
                        largest[k] = if x > largest[k] { x } else { largest[k] };
                        underflow[k] += u32::from(x > 0.0 && x < HALF_MIN);
                        over[k] += u32::from(x > HALF_MAX);
                    }
                }
                for &x in rest {
                    largest[0] = if x > largest[0] { x } else { largest[0] };
                    underflow[0] += u32::from(x > 0.0 && x < HALF_MIN);
                    over[0] += u32::from(x > HALF_MAX);
                }
                stats.largest = largest.iter().fold(stats.largest, |m, &x| m.max(f64::from(x)));
                stats.underflow += underflow.iter().map(|&u| u64::from(u)).sum::<u64>();
                over_all += over.iter().map(|&u| u64::from(u)).sum::<u64>();
            }
            stats.clamped += over_all - gutter_over;
            for run in runs {
                for &(_, _, x) in &run.sparse {
                    stats.largest = stats.largest.max(f64::from(x));
                    stats.underflow += u64::from(x > 0.0 && x < HALF_MIN);
                }
            }
        }
        let mut sparse = sparse.into_iter();
        let planes = self
            .quantities
            .iter()
            .zip(&self.slots.of)
            .map(|(q, slot)| {
                let values = match *slot {
                    Slot::Dense(j) => Samples::from_f32(&dense[j], self.draw.half),
                    Slot::Sparse(_) => sparse.next().expect("one plane per sparse quantity"),
                };
                (*q, values)
            })
            .collect();
        LayerMaps { planes, stats }
    }
}

/// Writes a texel's means at `at` of the dense planes `slices` (the planes of `slots.means`).
/// Most texels are dark or draw nothing, and most bakes write all three means in order: for
/// those, three stores instead of the general loop. Values beyond the half-float range are
/// counted over the whole planes in [`Band::finish`], vectorised.
#[inline(always)]
fn write_means(slices: &mut [&mut [f32]], at: usize, mean: [f32; 3], slots: &Slots) {
    if let (true, [p0, p1, p2]) = (slots.rgb_means, &mut *slices) {
        (p0[at], p1[at], p2[at]) = (mean[0], mean[1], mean[2]);
    } else {
        for &(j, c) in &slots.means {
            slices[j][at] = mean[c];
        }
    }
}
