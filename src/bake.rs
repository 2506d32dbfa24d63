//! Baking one layer (one light, one view) over a texel set: each texel is a cell of the model,
//! evaluated in parallel with a random stream keyed by (seed, layer, pixel), so the result does
//! not depend on the thread count.

use glam::DVec3;
use rayon::prelude::*;

use crate::raster::{Texel, TexelSet};
use crate::samples::{HALF_MAX, Samples};
use crate::sparkle::random::{cell_key, key_uniform, tag_key};
use crate::sparkle::{
    AngularRadius, Cell, CellGeometry, CoherentPlan, Cone, FlakeGrid, Interpolated, Model, NormalTable, exp, stream_key,
};

/// The light of one layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Light {
    /// A distant light: `to_light` is the unit world-space direction towards it.
    Directional { to_light: DVec3, radius: AngularRadius },
    /// A spherical lamp at `position` (world, m) of radius `radius_m`: angular size and
    /// inverse-square fall-off per texel; maps are then per unit illuminance at 1 m.
    Sphere { position: DVec3, radius_m: f64 },
}

/// The observer of one layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum View {
    /// A distant viewer: unit world-space direction towards it.
    Distant(DVec3),
    /// A camera at a world-space position, m.
    Camera(DVec3),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layer {
    pub light: Light,
    pub view: View,
}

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
    /// Sum of the counts.
    pub sparkles: f64,
    /// The largest `<N>` of any cell: sparkles per texel at the highlight.
    pub max_expected: f64,
    /// Values above the largest half float, clamped (half output only).
    pub clamped: u64,
    /// Texels whose `<N>` exceeded the normal threshold, drawn from the central limit.
    pub central_limit: u64,
}

impl LayerMaps {
    pub fn get(&self, q: Quantity) -> Option<&Samples> {
        self.planes.iter().find(|(p, _)| *p == q).map(|(_, v)| v)
    }
}

/// How a texel's sparkles are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Flakes {
    /// The paper's draw: fresh sparkles per layer, keyed by (seed, layer, texel).
    Independent,
    /// One flake population per texel for every layer (sparkles stay on the surface).
    Coherent(FlakeGrid),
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

/// Texels per batch of the table's lookup steps (see `NormalTable::coordinates`).
const BATCH: usize = 32;

/// Rows of the atlas per parallel work item.
const BAND_ROWS: usize = 8;

/// Single-float planes of the mean quantities, reused from band to band and layer to layer
/// (cleared each time: only texel and gutter pixels are written).
#[derive(Debug, Default)]
pub struct Scratch(Vec<Vec<f32>>);

/// One layer set up to bake band by band: what does not depend on the texels is made once.
#[derive(Debug)]
pub struct LayerSetup {
    pub layer: Layer,
    /// The layer's number in the bake: its random streams are keyed by it.
    pub index: u64,
    /// For a distant light and viewer, the expectation over normals (`sparkle::NormalTable`).
    table: Option<NormalTable>,
}

impl LayerSetup {
    pub fn new(model: &Model, layer: &Layer, index: u64, quantities: &[Quantity], draw: &Draw) -> Self {
        let want_sparkles = quantities.iter().any(|q| !q.is_mean());
        let table = match (layer.light, layer.view) {
            (Light::Directional { to_light, radius }, View::Distant(to_view))
                if draw.flakes == Flakes::Independent || !want_sparkles =>
            {
                NormalTable::new(model, to_light, to_view, radius.rad(), draw.double_sided)
            }
            _ => None,
        };
        LayerSetup { layer: *layer, index, table }
    }
}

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
    bake_band(model, set, &LayerSetup::new(model, layer, layer_index, quantities, draw), quantities, draw, scratch)
}

/// Bakes one layer into pixel planes of the quantities asked for, covering the rows of `set`
/// (a band or the whole atlas); nothing is computed for the other quantities.
pub fn bake_band(
    model: &Model,
    set: &TexelSet,
    setup: &LayerSetup,
    quantities: &[Quantity],
    draw: &Draw,
    scratch: &mut Scratch,
) -> LayerMaps {
    let w = set.width as usize;
    let offset = set.rows.start as usize * w;
    let size = set.rows.len() * w;
    let want_sparkles = quantities.iter().any(|q| !q.is_mean());
    let want_mean = quantities.iter().any(|q| q.is_mean());
    // The means have a value at every texel: they are baked into single-float planes and
    // converted at the end, vectorised. R, G, B and N are zero but where a texel sparkles: their
    // few values are gathered and written into zeroed planes of the output's type.
    let slots: Vec<Slot> = quantities
        .iter()
        .scan((0, 0), |(dense, sparse), q| {
            let slot = if q.is_mean() { Slot::Dense(*dense) } else { Slot::Sparse(*sparse) };
            *(if q.is_mean() { dense } else { sparse }) += 1;
            Some(slot)
        })
        .collect();
    let dense_count = quantities.iter().filter(|q| q.is_mean()).count();
    if scratch.0.len() != dense_count || scratch.0.first().is_some_and(|p| p.len() != size) {
        scratch.0 = (0..dense_count).map(|_| vec![0.0f32; size]).collect();
    } else {
        scratch.0.iter_mut().for_each(|p| p.fill(0.0));
    }
    let planes = &mut scratch.0;
    let (layer, layer_index, table) = (&setup.layer, setup.index, setup.table.as_ref());
    let layer_key = tag_key(draw.seed, layer_index);
    // Texels are sorted by pixel, so a band of rows owns a contiguous run of texels and a
    // disjoint slice of every plane: bands bake in parallel without sharing anything.
    let band = BAND_ROWS * w;
    let mut bands: Vec<Vec<&mut [f32]>> = (0..size.div_ceil(band)).map(|_| Vec::new()).collect();
    for plane in planes.iter_mut() {
        for (b, chunk) in plane.chunks_mut(band).enumerate() {
            bands[b].push(chunk);
        }
    }
    let cells = set.cells();
    // The dense planes of the mean quantities, and which channel each holds.
    let mean_slots: Vec<(usize, usize)> = quantities
        .iter()
        .zip(&slots)
        .filter_map(|(q, slot)| match slot {
            Slot::Dense(j) => Some((*j, *q as usize - 4)),
            Slot::Sparse(_) => None,
        })
        .collect();
    let results = bands
        .into_par_iter()
        .enumerate()
        .map(|(b, mut slices)| {
            let (lo, hi) = ((offset + b * band) as u32, (offset + (b + 1) * band) as u32);
            let first = cells.partition_point(|t| t.pixel < lo);
            let last = cells.partition_point(|t| t.pixel < hi);
            let mut stats = BandStats::default();
            let mut sparse: Vec<(u32, u8, f32)> = Vec::new();
            let mut memo = Memo::default();
            // Texels in batches, each step a loop of independent work: where each falls in the
            // table, what the table holds there, and the exponential of its logarithm.
            let (mut grid, mut looks, mut reference) = ([None; BATCH], [None; BATCH], [0.0f32; BATCH]);
            for (start, batch) in (first..last).step_by(BATCH).zip(cells[first..last].chunks(BATCH)) {
                if let Some(tb) = table {
                    for (k, (g, t)) in grid.iter_mut().zip(batch).enumerate() {
                        *g = (!on_flat_run(cells, start + k, w)).then(|| tb.coordinates(t.normal)).flatten();
                    }
                    for (look, g) in looks.iter_mut().zip(&grid[..batch.len()]) {
                        *look = g.and_then(|g| tb.at(model, g));
                    }
                    for (r, look) in reference.iter_mut().zip(&looks) {
                        *r = exp(look.map_or(f32::NEG_INFINITY, |l| l.ln_reference));
                    }
                }
                for (k, t) in batch.iter().enumerate() {
                    let at = (t.pixel - lo) as usize;
                    // Set only under a table (and only for this batch's texels).
                    let look = looks[k].map(|l| (l, l.mean_from(reference[k])));
                    let dark = look.and_then(|look| dark(model, t, look, layer_key, want_sparkles));
                    if let Some((mean, expected)) = dark {
                        stats.max_expected = stats.max_expected.max(expected);
                        for &(j, c) in &mean_slots {
                            stats.clamped += u64::from(draw.half && mean[c] > HALF_MAX);
                            slices[j][at] = mean[c];
                        }
                        continue;
                    }
                    let value = texel(model, t, layer, layer_index, draw, want_sparkles, want_mean, &mut memo);
                    let Some((v, expected, clt)) = value else { continue }; // the planes start at zero
                    stats.central += u64::from(clt);
                    stats.sparkles += v[3] as f64;
                    stats.max_expected = stats.max_expected.max(expected);
                    for (slot, q) in slots.iter().zip(quantities) {
                        let x = v[*q as usize];
                        stats.clamped += u64::from(draw.half && x > HALF_MAX);
                        match *slot {
                            Slot::Dense(j) => slices[j][at] = x,
                            Slot::Sparse(j) if x != 0.0 => sparse.push((t.pixel - offset as u32, j as u8, x)),
                            Slot::Sparse(_) => {}
                        }
                    }
                }
            }
            (stats, sparse)
        })
        .collect::<Vec<_>>();
    let mut sparse: Vec<Samples> =
        (0..quantities.len() - dense_count).map(|_| Samples::zeros(size, draw.half)).collect();
    for (_, writes) in &results {
        for &(at, j, x) in writes {
            sparse[j as usize].set(at as usize, x);
        }
    }
    // Gutter pixels repeat their cell; a cell outside the band's rows is evaluated again (its
    // stream is keyed by its pixel, so it draws the same).
    for &(pix, src) in &set.gutter {
        let at = pix as usize - offset;
        let t = &set.texels[src as usize];
        if set.core.contains(&(src as usize)) {
            let from = t.pixel as usize - offset;
            for plane in planes.iter_mut() {
                plane[at] = plane[from];
            }
            for plane in sparse.iter_mut() {
                let x = plane.get(from);
                if x != 0.0 {
                    plane.set(at, x);
                }
            }
        } else {
            let table = table.filter(|_| !on_flat_run(&set.texels, src as usize, w));
            let look = table.and_then(|tb| tb.lookup(model, t.normal)).map(|l| (l, l.mean()));
            let v = match look.and_then(|look| dark(model, t, look, layer_key, want_sparkles)) {
                Some((mean, _)) => [0.0, 0.0, 0.0, 0.0, mean[0], mean[1], mean[2]],
                None => texel(model, t, layer, layer_index, draw, want_sparkles, want_mean, &mut Memo::default())
                    .map_or([0.0; 7], |v| v.0),
            };
            for (slot, q) in slots.iter().zip(quantities) {
                match *slot {
                    Slot::Dense(j) => planes[j][at] = v[*q as usize],
                    Slot::Sparse(j) => sparse[j].set(at, v[*q as usize]),
                }
            }
        }
    }
    let mut sparse = sparse.into_iter();
    let planes = quantities
        .iter()
        .zip(&slots)
        .map(|(q, slot)| {
            let values = match *slot {
                Slot::Dense(j) => Samples::from_f32(&planes[j], draw.half),
                Slot::Sparse(_) => sparse.next().expect("one plane per sparse quantity"),
            };
            (*q, values)
        })
        .collect();
    LayerMaps {
        planes,
        sparkles: results.iter().map(|r| r.0.sparkles).sum(),
        max_expected: results.iter().map(|r| r.0.max_expected).fold(0.0, f64::max),
        clamped: results.iter().map(|r| r.0.clamped).sum(),
        central_limit: results.iter().map(|r| r.0.central).sum(),
    }
}

/// Where a quantity is baked: the `j`-th single-float plane, or the `j`-th plane of few values.
#[derive(Debug, Clone, Copy)]
enum Slot {
    Dense(usize),
    Sparse(usize),
}

/// What a piece of a band counts as it bakes.
#[derive(Debug, Default)]
struct BandStats {
    sparkles: f64,
    max_expected: f64,
    clamped: u64,
    central: u64,
}

/// Whether texel `i` shares its normal with the texel beside it in its row: it lies on a flat
/// triangle, where one exact evaluation serves the whole run (the memo) and the table over
/// normals is not used. Decided within the row, so that every division of the atlas into bands
/// makes the same choice for every texel (a gutter pixel repeats its cell to the bit).
fn on_flat_run(texels: &[Texel], i: usize, width: usize) -> bool {
    let (t, row) = (&texels[i], texels[i].pixel as usize / width);
    let beside = |n: &Texel| n.normal == t.normal && n.pixel as usize / width == row && n.pixel.abs_diff(t.pixel) == 1;
    (i > 0 && beside(&texels[i - 1])) || texels.get(i + 1).is_some_and(beside)
}

/// The last evaluated cell of a band, for reuse by the next texel with the same geometry.
#[derive(Default)]
struct Memo {
    /// The next texel of this normal and area may reuse what follows.
    valid: bool,
    normal: glam::Vec3,
    area: f32,
    evaluated: Option<(Cell, Option<Cone>)>,
    /// The analytic mean of the cell, when the bake writes it.
    mean: [f64; 3],
    /// The grid cells of the cone, in coherent mode.
    plan: CoherentPlan,
}

/// For a texel under the layer's table that certainly draws nothing (its hashed uniform `u`
/// is at least twice the interpolated `<N>`: see `sparkle::NormalTable`), its interpolated mean
/// per channel and `<N>`; `None` when it must be evaluated exactly. `look` is what the table
/// holds at its normal, with its mean; `layer_key` is the layer's [`tag_key`], so that the
/// texel's key is one mix away. Decided before the memo, so that a texel's values never depend
/// on which texel came before it.
#[inline(always)]
fn dark(
    model: &Model,
    t: &Texel,
    (look, mean): (Interpolated, [f32; 3]),
    layer_key: u64,
    want_sparkles: bool,
) -> Option<([f32; 3], f64)> {
    let expected = look.count_per_m2 as f64 * t.area_m2 as f64;
    let none = !want_sparkles
        || (2.0 * expected < model.settings.bernoulli_below
            && key_uniform(cell_key(layer_key, t.pixel as u64)) >= 2.0 * expected);
    none.then_some((mean, expected))
}

/// The values of one texel in `Quantity` order, its `<N>`, and whether it was drawn from the
/// central limit; `None` when it cannot sparkle.
#[inline]
#[allow(clippy::too_many_arguments)]
fn texel(
    model: &Model,
    t: &Texel,
    layer: &Layer,
    layer_index: u64,
    draw: &Draw,
    want_sparkles: bool,
    want_mean: bool,
    memo: &mut Memo,
) -> Option<([f32; 7], f64, bool)> {
    let p = t.position.as_dvec3();
    let (to_light, light_radius, scale) = match layer.light {
        Light::Directional { to_light, radius } => (to_light, radius.rad(), 1.0),
        Light::Sphere { position, radius_m } => {
            let d = position - p;
            let dist = d.length();
            if !(dist > radius_m) {
                return None; // inside the lamp
            }
            (d / dist, (radius_m / dist).asin(), 1.0 / (dist * dist))
        }
    };
    let to_view = match layer.view {
        View::Distant(v) => v,
        View::Camera(c) => (c - p).normalize_or_zero(),
    };
    let area_m2 = t.area_m2 as f64;
    let (seed, key) = (draw.seed, t.pixel as u64);
    // Under a distant light and viewer a cell's expectation is a pure function of its normal
    // and area: neighbouring texels of a flat triangle share it bit for bit, so it is reused.
    let position_free = matches!((layer.light, layer.view), (Light::Directional { .. }, View::Distant(_)));
    let normal = t.normal.as_dvec3();
    if !(memo.valid && memo.normal == t.normal && memo.area == t.area_m2) {
        let g = CellGeometry { normal, to_light, to_view, light_radius, area_m2, double_sided: draw.double_sided };
        let evaluated = match draw.flakes {
            Flakes::Coherent(_) if want_sparkles => model.coherent_cell(&g).map(|(c, cone)| (c, Some(cone))),
            _ => model.cell(&g).map(|c| (c, None)),
        };
        let mean = match evaluated {
            Some((c, _)) if want_mean => c.mean(),
            _ => [0.0; 3],
        };
        if let (Flakes::Coherent(grid), Some((c, Some(cone)))) = (draw.flakes, evaluated) {
            model.plan_coherent(&c, &cone, grid, area_m2, &mut memo.plan);
        }
        (memo.valid, memo.normal, memo.area, memo.evaluated, memo.mean) =
            (position_free, t.normal, t.area_m2, evaluated, mean);
    }
    let (cell, cone) = memo.evaluated?;
    let mean = memo.mean;
    let mut v = [0.0f32; 7];
    let mut clt = false;
    if want_sparkles {
        let s = match (draw.flakes, cone) {
            (Flakes::Coherent(_), Some(cone)) => {
                let (s, normal) = model.sample_planned(&cell, &cone, &memo.plan, seed, layer_index, key);
                clt = normal;
                s
            }
            _ => {
                clt = cell.expected_count > model.settings.normal_above;
                model.sample(&cell, stream_key(seed, layer_index, key))
            }
        };
        for c in 0..3 {
            v[c] = (s.luminance[c] * scale) as f32;
        }
        v[3] = s.count as f32;
    }
    if want_mean {
        for c in 0..3 {
            v[4 + c] = (mean[c] * scale) as f32;
        }
    }
    Some((v, cell.expected_count, clt))
}
