//! One layer's cells, which are the raster stage's texels: the layer's light and observer, how
//! its sparkles are drawn, and the whole decision for a cell, from the layer's table over normals
//! to the exact draw, behind one call ([`LayerSetup::decide`]). The bake calls it for each batch
//! of texels and knows none of its steps. The rest of [`crate::sparkle`] knows nothing of texels.
//!
//! The random streams have one vocabulary: the bake's seed, then a key per stream family, then
//! the pixel's key ([`random::pixel_key`]). Independent flakes draw a cell from seed → layer key
//! ([`random::layer_key`] of the layer's number) → pixel key, fresh in every layer. Coherent flakes
//! draw the flakes of the grid cells a cell's cone touches from seed → grid-cell key → pixel key,
//! the same in every layer; the layer key serves them only for the central-limit draw.

use glam::{DVec3, Vec3};

use super::normals::{Interpolated, NormalTable, exp};
use super::{AngularRadius, Cell, CellGeometry, CoherentPlan, Cone, FlakeGrid, Model, facing, random};
use crate::raster::Texel;

/// Cells per call of [`LayerSetup::decide`]: the table's look-up runs in steps over a batch, each
/// step a loop of independent work (see [`NormalTable::coordinates4`]).
pub const BATCH: usize = 32;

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

/// How a cell's sparkles are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Flakes {
    /// The paper's draw: fresh sparkles per layer, keyed by (seed, layer, texel).
    Independent,
    /// One flake population per texel for every layer (sparkles stay on the surface).
    Coherent(FlakeGrid),
}

/// What a bake asks of a layer's cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wanted {
    /// The sparkles drawn (luminance and count).
    pub sparkles: bool,
    /// The analytic mean luminance.
    pub mean: bool,
}

/// What one cell of a layer is.
pub enum Value {
    /// The layer's table says it certainly draws no sparkle: its interpolated mean and `<N>`.
    Dark { mean: [f32; 3], expected: f64 },
    /// Evaluated exactly: luminance R, G, B (1/sr), the count drawn and the mean R, G, B, in
    /// that order; `<N>`; and whether it was drawn from the central limit.
    Exact([f32; 7], f64, bool),
    /// It cannot sparkle and has no mean (light and view on opposite sides, inside a lamp...).
    Nothing,
}

/// One layer set up for its cells: what does not depend on them is made once.
#[derive(Debug)]
pub struct LayerSetup {
    layer: Layer,
    seed: u64,
    /// seed → layer key (of the layer's number in the bake): with the pixel it names every
    /// cell's stream.
    layer_key: u64,
    flakes: Flakes,
    /// Flip normals of cells seen from behind.
    double_sided: bool,
    wanted: Wanted,
    /// Towards a distant light and a distant viewer, when the layer has both.
    distant: Option<(DVec3, DVec3)>,
    /// For a distant light and viewer, the expectation over normals ([`NormalTable`]).
    table: Option<NormalTable>,
}

impl LayerSetup {
    pub fn new(
        model: &Model,
        layer: &Layer,
        index: u64,
        seed: u64,
        flakes: Flakes,
        double_sided: bool,
        wanted: Wanted,
    ) -> Self {
        let distant = match (layer.light, layer.view) {
            (Light::Directional { to_light, .. }, View::Distant(to_view)) => Some((to_light, to_view)),
            _ => None,
        };
        let table = match (layer.light, layer.view) {
            (Light::Directional { to_light, radius }, View::Distant(to_view)) => {
                NormalTable::new(model, to_light, to_view, radius.rad(), double_sided)
            }
            _ => None,
        };
        let layer_key = random::layer_key(seed, index);
        LayerSetup { layer: *layer, seed, layer_key, flakes, double_sided, wanted, distant, table }
    }

    /// Decides a batch of cells (at most [`BATCH`]) and hands each value to `each` with its
    /// texel. A cell that faces away from a distant light or viewer is [`Value::Nothing`] before
    /// any evaluation. The others are dark by the layer's table, or evaluated exactly. `flat[k]`
    /// says that the `k`-th texel lies on a flat run of the atlas, where the memo serves it and
    /// the table is not used; it is asked only where the layer has a table. A cell's value
    /// depends on nothing but its texel: the dark test comes before the memo, and the memo's
    /// reuse is bit for bit.
    #[inline(always)]
    pub fn decide(
        &self,
        model: &Model,
        texels: &[Texel],
        flat: &[bool],
        memo: &mut Memo,
        mut each: impl FnMut(&Texel, Value),
    ) {
        assert!(texels.len() <= BATCH, "a batch holds at most {BATCH} texels");
        let n = texels.len();
        let mut away = [false; BATCH];
        for (a, t) in away.iter_mut().zip(&texels[..n]) {
            *a = self.faces_away(t.normal);
        }
        // What the table holds at each cell, where `found` has its bit.
        let mut looks = [Interpolated::default(); BATCH];
        let mut found = 0u32;
        let mut reference = [0.0f32; BATCH];
        // A batch wholly on flat runs (a plane, a flat-shaded face) skips the table at once.
        let all_flat = flat[..n].iter().all(|&f| f);
        if let Some(tb) = self.table.as_ref().filter(|_| !all_flat) {
            // Where each cell falls in the table, what the table holds there, and the exponential
            // of its logarithm: three loops, each of independent work.
            let mut grid = [None; BATCH];
            let mut any = false;
            for (q, chunk) in texels.chunks(4).enumerate() {
                let k0 = 4 * q;
                // Runs of cells that face away (the far side of a closed mesh) or lie on flat runs
                // (which the memo serves) look nothing up.
                if (k0..k0 + chunk.len()).all(|k| away[k] || flat[k]) {
                    continue;
                }
                // A short last chunk is padded, and its padding not read.
                let normals = std::array::from_fn(|i| chunk.get(i).map_or(Vec3::ZERO, |t| t.normal));
                for (i, g) in tb.coordinates4(normals).into_iter().enumerate().take(chunk.len()) {
                    let k = k0 + i;
                    grid[k] = g.filter(|_| !away[k] && !flat[k]);
                    any |= grid[k].is_some();
                }
            }
            // A batch of a flat run looks nothing up.
            if any {
                for (k, ((look, g), r)) in looks.iter_mut().zip(&grid[..n]).zip(reference.iter_mut()).enumerate() {
                    *r = f32::NEG_INFINITY;
                    if let Some(l) = g.and_then(|g| tb.at(model, g, texels[k].normal)) {
                        (*look, *r) = (l, l.ln_reference);
                        found |= 1 << k;
                    }
                }
                for r in reference.iter_mut() {
                    *r = exp(*r);
                }
            }
        }
        for (k, t) in texels[..n].iter().enumerate() {
            // One call of `each`, so that it is inlined here.
            let value = if away[k] {
                Value::Nothing
            } else {
                let look = (found & (1 << k) != 0).then(|| (&looks[k], looks[k].mean_from(reference[k])));
                self.value(model, t, look, memo)
            };
            each(t, value);
        }
    }

    /// Whether a cell of `normal` faces away from the distant light or viewer: [`Model::refract`]'s
    /// first test ([`facing`]) on the same numbers, so it decides as the evaluation would, before
    /// any of it.
    #[inline(always)]
    fn faces_away(&self, normal: Vec3) -> bool {
        let Some((to_light, to_view)) = self.distant else { return false };
        facing(normal.as_dvec3(), to_light, to_view, self.double_sided).is_none()
    }

    /// One cell that does not face away: dark by the table, or evaluated exactly. `look` is what
    /// the table holds at its normal, with its mean, where it was looked up. The dark test comes
    /// before the memo, so that a cell's values never depend on which cell came before it.
    #[inline(always)]
    fn value(&self, model: &Model, t: &Texel, look: Option<(&Interpolated, [f32; 3])>, memo: &mut Memo) -> Value {
        if let Some((look, mean)) = look {
            // Independent flakes: the table's bound of `<N>` over the grid cell decides (see
            // `NormalTable`), on the first uniform of the pixel's stream, the one `Model::sample`
            // draws the count from. Coherent flakes: the counts and flake normals of the grid
            // cells the texel's cone touches, planned without its cell.
            let expected = look.count_per_m2 as f64 * t.area_m2 as f64;
            let bound = look.bound_per_m2 as f64 * t.area_m2 as f64;
            let dark = !self.wanted.sparkles
                || match self.flakes {
                    Flakes::Independent => {
                        model.certainly_none(bound, random::pixel_key(self.layer_key, t.pixel as u64))
                    }
                    Flakes::Coherent(grid) => geometry(t, &self.layer, self.double_sided).is_some_and(|(g, _)| {
                        model.coherent_certainly_none(&g, bound, grid, self.seed, t.pixel as u64, &mut memo.dark_plan)
                    }),
                };
            if dark {
                return Value::Dark { mean, expected };
            }
        }
        match self.exact(model, t, memo) {
            Some((v, expected, clt)) => Value::Exact(v, expected, clt),
            None => Value::Nothing,
        }
    }

    /// The values of one cell in [`Value::Exact`]'s order, its `<N>`, and whether it was drawn
    /// from the central limit; `None` when it cannot sparkle.
    #[inline(always)]
    fn exact(&self, model: &Model, t: &Texel, memo: &mut Memo) -> Option<([f32; 7], f64, bool)> {
        let Wanted { sparkles: want_sparkles, mean: want_mean } = self.wanted;
        let pixel = t.pixel as u64;
        // Under a distant light and viewer a cell's expectation is a pure function of its normal
        // and area: neighbouring texels of a flat triangle share it bit for bit, so it is reused,
        // and so is its geometry, whose fall-off factor is then 1.
        let position_free = self.distant.is_some();
        let mut scale = 1.0;
        if !(memo.valid && memo.normal == t.normal && memo.area == t.area_m2) {
            let g;
            (g, scale) = geometry(t, &self.layer, self.double_sided)?;
            let evaluated = match self.flakes {
                Flakes::Coherent(_) if want_sparkles => model.coherent_cell(&g).map(|(c, cone)| (c, Some(cone))),
                _ => model.cell(&g).map(|c| (c, None)),
            };
            // In the output's single floats with the fall-off applied: a texel the memo serves
            // has the same factor, 1.
            let mean = match evaluated {
                Some((c, _)) if want_mean => c.mean().map(|m| (m * scale) as f32),
                _ => [0.0; 3],
            };
            if let (Flakes::Coherent(grid), Some((c, Some(cone)))) = (self.flakes, evaluated) {
                model.plan_coherent(&c, &cone, grid, g.area_m2, self.seed, &mut memo.plan);
            }
            (memo.valid, memo.normal, memo.area, memo.evaluated, memo.mean) =
                (position_free, t.normal, t.area_m2, evaluated, mean);
        }
        // By reference: the cell and its cone are large, and most texels only read a little.
        let (cell, cone) = memo.evaluated.as_ref()?;
        let mut v = [0.0f32; 7];
        let mut clt = false;
        if want_sparkles {
            let s = match (self.flakes, cone) {
                (Flakes::Coherent(_), Some(cone)) => {
                    let (s, normal) = model.sample_planned(cell, cone, &memo.plan, self.layer_key, pixel);
                    clt = normal;
                    s
                }
                _ => {
                    clt = model.central_limit(cell);
                    model.sample(cell, random::pixel_key(self.layer_key, pixel))
                }
            };
            for c in 0..3 {
                v[c] = (s.luminance[c] * scale) as f32;
            }
            v[3] = s.count as f32;
        }
        if want_mean {
            v[4..].copy_from_slice(&memo.mean);
        }
        Some((v, cell.expected_count, clt))
    }
}

/// The last evaluated cell, for reuse by the next cell with the same geometry. One per run of
/// cells baked in order; a fresh one gives the same values.
#[derive(Default)]
pub struct Memo {
    /// The next cell of this normal and area may reuse what follows.
    valid: bool,
    normal: Vec3,
    area: f32,
    evaluated: Option<(Cell, Option<Cone>)>,
    /// The analytic mean of the cell with its fall-off, 1/sr, when the bake writes it.
    mean: [f32; 3],
    /// The grid cells of the cone, in coherent mode.
    plan: CoherentPlan,
    /// The plan of the last texel tested dark in coherent mode, kept for its allocation and for
    /// the grid cells it knows (their keys and bounds, pure functions of the cell).
    dark_plan: CoherentPlan,
}

/// The geometry of the cell of texel `t` under `layer`, and the factor its values take from a
/// lamp's inverse-square fall-off (1 for a distant light); `None` inside a lamp.
pub fn geometry(t: &Texel, layer: &Layer, double_sided: bool) -> Option<(CellGeometry, f64)> {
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
    let g = CellGeometry {
        normal: t.normal.as_dvec3(),
        to_light,
        to_view,
        light_radius,
        area_m2: t.area_m2 as f64,
        double_sided,
    };
    Some((g, scale))
}
