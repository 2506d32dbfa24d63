//! Coherent sparkles: one flake population per texel, the same under every light and view.
//!
//! The flakes of a texel form a Poisson process over (normal, area, depth) with intensity
//! `A nu H P(beta) / (2 pi)` per steradian of normal. Flake normals are indexed by a square grid
//! over the Lambert azimuthal equal-area projection of the hemisphere (`r = 2 sin(beta / 2)`),
//! so every grid cell has the solid angle of its projected area. A grid cell's flakes come from
//! a stream keyed by (seed, texel, cell), drawn by thinning an upper bound of `P` over the cell:
//! the population never depends on the layer. A layer's sparkles are the flakes whose normal
//! lies in the admissible cone of eq. (4) around its specular flake normal; only the few grid
//! cells that the cone touches are ever generated.

use std::f64::consts::PI;

use glam::{DVec2, DVec3};

use super::random::{
    POISSON_INVERSION_BELOW, key_uniform, layer_key_hashed, mix64, pixel_key, poisson_inversion, stream_key,
};
use super::{Cell, CellGeometry, CellRng, DepthModel, ExactDisc, Model, Refracted, Sample, per_channel, schlick};

/// The grid over flake normals: square cells of side `cell` in the equal-area projection
/// (about `cell` radians near the paint normal). Set once per bake from the array's typical
/// cone size; it defines the population, so every layer and shard of a bake must share it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlakeGrid {
    pub cell: f64,
}

impl FlakeGrid {
    /// A grid whose cells are about twice the cone of a light of angular radius `delta` (rad)
    /// seen at normal incidence through a binder of index `eta`.
    pub fn for_light(delta: f64, eta: f64) -> Self {
        let gamma = delta / (2.0 * eta.max(1.0)); // half-angle of the cone of flake normals
        FlakeGrid { cell: (2.0 * gamma).clamp(1e-6, 0.05) }
    }
}

/// Stream tags of grid cells have the top bit set, so they never meet a layer index.
const CELL_TAG: u64 = 1 << 63;
/// Tag of the per-flake streams within a grid cell's stream.
const FLAKE_TAG: u64 = 0x666c_616b_6573; // "flakes"

/// What a layer needs to pick its sparkles from a texel's population.
#[derive(Debug, Clone, Copy)]
pub struct Cone {
    /// `n_f` and `v` in the frame of the paint normal (tangent, bitangent, normal), which is a
    /// function of the normal only, so that the population is attached to the surface.
    flake_normal: DVec3,
    view: DVec3,
    /// Cosine of the half-angle of the admissible cone: its solid angle is `pi Delta'_b² / (4 cos alpha)`.
    cos_gamma: f64,
    /// `(1 - r_eta(theta'))(1 - r_eta(theta)) / (pi Delta² A cos theta_p)`, 1/(sr m²).
    scale: f64,
    /// Where eq. (4) is not good enough (`Cell::finite_light`): each flake is tested against the
    /// light disc exactly and shines with its own Fresnel and attenuation.
    exact: Option<ExactDisc>,
}

impl Model {
    /// The expectation of a cell and the cone that selects its sparkles in coherent mode.
    pub fn coherent_cell(&self, g: &CellGeometry) -> Option<(Cell, Cone)> {
        let (cell, r) = self.evaluate(g)?;
        let local = local_frame(&r);
        let exact = cell.finite_light.then(|| self.exact_disc(&r, g.to_light, g.light_radius, g.area_m2, local));
        let cone = Cone {
            flake_normal: local(r.flake_normal),
            view: local(r.view_in),
            cos_gamma: self.cos_gamma(&r, g.light_radius),
            scale: r.transmission / (PI * (g.light_radius * g.light_radius) * g.area_m2 * r.cos_theta_vp),
            exact,
        };
        Some((cell, cone))
    }

    /// The cosine of the admissible cone's half-angle under eq. (4): `Delta'_b²` of eq. (7)
    /// along the light, then `1 - cos(gamma) = Omega / (2 pi)`.
    #[inline(always)]
    fn cos_gamma(&self, r: &Refracted, light_radius: f64) -> f64 {
        let delta_in2 = light_radius * light_radius * r.cos_theta_l / (self.eta * self.eta * r.cos_theta_lp);
        1.0 - (delta_in2 / (8.0 * r.cos_alpha.max(1e-300))).min(2.0)
    }

    /// Whether the texel of geometry `g` (pixel `pixel`) certainly draws no flake, decided
    /// without evaluating its cell: a dark texel then takes its mean from the layer's table, as
    /// with independent flakes. `count_bound` bounds its `<N>` (the table's bound). The grid
    /// cells are those that [`Model::coherent_cell`]'s cone plans, on the same floats, and every
    /// count is tested on the uniform that [`Model::sample_planned`] draws it from, so a texel
    /// said to be dark draws nothing there either; where the cell would be counted over the
    /// light disc, the cone reaches as far as the disc's image, as the draw's does. Where the
    /// cell could be drawn from the central limit, or where `P` is zero at its specular flake
    /// normal, the answer is no, and the cell is evaluated.
    #[allow(clippy::too_many_arguments)]
    pub fn coherent_certainly_none(
        &self,
        g: &CellGeometry,
        count_bound: f64,
        grid: FlakeGrid,
        seed: u64,
        pixel: u64,
        plan: &mut CoherentPlan,
    ) -> bool {
        if !(count_bound <= self.settings.normal_above) {
            return false;
        }
        let Some(r) = self.refract(g.normal, g.to_light, g.to_view, g.double_sided) else { return false };
        let p = self.tables.p(r.cos_beta);
        if !(Model::has_cell(&r, g) && p > 0.0) {
            return false;
        }
        let local = local_frame(&r);
        // Where eq. (4) is not good enough, the cone reaches as far as the disc's image.
        let (.., disc) = self.reciprocals(&r, g, p);
        let exact = disc.then(|| self.exact_disc(&r, g.to_light, g.light_radius, g.area_m2, local));
        let axis = local(r.flake_normal);
        self.plan_cells(axis, self.cos_gamma(&r, g.light_radius), exact, grid, g.area_m2, seed, plan);
        // No flake of the cone in any grid cell: the draw's counts and flake normals, up to
        // the cone's test.
        plan.cells.iter().all(|c| {
            let key = pixel_key(c.cell_key, pixel);
            let n = planned_count(c.mu, key);
            n == 0 || {
                let mut rng = CellRng::from_key(key);
                (0..n).all(|_| self.cone_flake(&mut rng, plan, c, axis).is_none())
            }
        })
    }

    /// The sparkles of one texel in coherent mode: the flakes of its population inside the cone.
    /// Returns the sample and whether it fell back to the central-limit draw (keyed by
    /// `(seed, layer, texel)`) because `<N>` exceeded the normal threshold.
    #[allow(clippy::too_many_arguments)]
    pub fn sample_coherent(
        &self,
        cell: &Cell,
        cone: &Cone,
        grid: FlakeGrid,
        area_m2: f64,
        seed: u64,
        layer: u64,
        texel: u64,
    ) -> (Sample, bool) {
        let mut plan = CoherentPlan::default();
        self.plan_coherent(cell, cone, grid, area_m2, seed, &mut plan);
        self.sample_planned(cell, cone, &plan, super::random::layer_key(seed, layer), texel)
    }

    /// The grid cells a cone touches, their flake counts' means and their streams' keys under
    /// `seed`: a function of the cell's geometry and area only, so texels of one flat triangle
    /// share it. `plan` is overwritten (its allocation reused).
    pub fn plan_coherent(
        &self,
        cell: &Cell,
        cone: &Cone,
        grid: FlakeGrid,
        area_m2: f64,
        seed: u64,
        plan: &mut CoherentPlan,
    ) {
        // The central limit draws without grid cells (`sample_planned`'s first test).
        if self.central_limit(cell) {
            plan.cells.clear();
            return;
        }
        self.plan_cells(cone.flake_normal, cone.cos_gamma, cone.exact, grid, area_m2, seed, plan);
    }

    /// [`Model::plan_coherent`]'s grid cells for a cone about `flake_normal` (the paint normal's
    /// frame) of half-angle cosine `cos_gamma`, or reaching as far as the disc's image of
    /// `exact`.
    #[allow(clippy::too_many_arguments)]
    fn plan_cells(
        &self,
        flake_normal: DVec3,
        cos_gamma: f64,
        exact: Option<ExactDisc>,
        grid: FlakeGrid,
        area_m2: f64,
        seed: u64,
        plan: &mut CoherentPlan,
    ) {
        plan.cells.clear();
        plan.h = grid.cell;
        plan.cos_cone = exact.map_or(cos_gamma, |e| e.reach.min(PI).cos());
        let h = grid.cell;
        // Projected centre of the cone and a radius that contains its projection: the map
        // stretches lengths by at most 1 / cos(beta / 2) <= sqrt(2) on the hemisphere.
        let sin_half_beta = ((1.0 - flake_normal.z) * 0.5).max(0.0).sqrt();
        let r_c = 2.0 * sin_half_beta;
        let planar = DVec2::new(flake_normal.x, flake_normal.y);
        let len = planar.length();
        let centre = if len > 0.0 { planar * (r_c / len) } else { DVec2::ZERO };
        // The cone's half-angle `gamma` and the sine and cosine of half of it. Eq. (4)'s cone
        // takes them by square roots from its cosine (every texel plans one): `gamma` as its
        // bound `2 tan(gamma / 2)`, within `gamma³ / 12` of it, which only widens the reach.
        let (gamma, sin_half, cos_half) = match exact {
            Some(e) => {
                let (s, c) = (0.5 * e.reach.min(PI)).sin_cos();
                (e.reach, s, c)
            }
            None => {
                let c = cos_gamma.clamp(-1.0, 1.0);
                let (s, ch) = (((1.0 - c) * 0.5).sqrt(), ((1.0 + c) * 0.5).sqrt());
                (if ch > 0.5 { 2.0 * s / ch } else { c.acos() }, s, ch)
            }
        };
        // Lengths on the sphere near n_f map to at most 1 / cos(beta_max / 2) times themselves,
        // beta_max the largest polar angle the cone reaches: cos(beta_c / 2 + gamma / 2) by the
        // rule for a sum of angles, and at most 1 / 0.5 (the hemisphere's bound).
        let s_b = sin_half_beta.min(1.0);
        let cos_half_max = (1.0 - s_b * s_b).max(0.0).sqrt() * cos_half - s_b * sin_half;
        let reach = gamma * 1.02 / cos_half_max.max(0.5) + 1e-12;
        let (i0, i1) = (floor_i64((centre.x - reach) / h), floor_i64((centre.x + reach) / h));
        let (j0, j1) = (floor_i64((centre.y - reach) / h), floor_i64((centre.y + reach) / h));
        // Flakes per unit projected area at density bound 1: A nu H / (2 pi).
        let density = area_m2 * self.nu_per_m3 * self.thickness_m / (2.0 * PI);
        if plan.known_for != Some((seed, h.to_bits())) {
            plan.known.clear();
            plan.known.resize(64, KnownCell::default());
            plan.known_for = Some((seed, h.to_bits()));
        }
        for i in i0..i1 + 1 {
            for j in j0..j1 + 1 {
                let (x0, y0) = (i as f64 * h, j as f64 * h);
                // A cell of the box that the disc of radius `reach` misses (a corner, mostly)
                // holds no flake of the cone: none of its flakes would pass the cone's test, so
                // leaving it out draws the same sparkles for less.
                let (dx, dy) =
                    ((x0 - centre.x).max(centre.x - x0 - h).max(0.0), (y0 - centre.y).max(centre.y - y0 - h).max(0.0));
                if dx * dx + dy * dy > reach * reach {
                    continue;
                }
                // Neighbouring texels' cones touch the same grid cells: a cell's key and bound
                // are kept in a slot of its position modulo 8 x 8.
                let slot = &mut plan.known[((i & 7) << 3 | (j & 7)) as usize];
                if slot.i != i || slot.j != j {
                    *slot = KnownCell { i, j, cell_key: self.cell_key(seed, i, j), bound: self.cell_bound(x0, y0, h) };
                }
                let KnownCell { cell_key, bound, .. } = *slot;
                if !(bound > 0.0) {
                    continue;
                }
                plan.cells.push(PlannedCell { cell_key, mu: density * bound * h * h, x0, y0, bound });
            }
        }
    }

    /// [`Model::sample_coherent`] with the grid cells planned; `layer_key` is the layer's
    /// [`super::random::layer_key`], for the central-limit fallback. Inlined: it runs for every
    /// texel of every layer, and a call, its sample passed back through memory, cost about 45
    /// instructions.
    #[inline(always)]
    pub fn sample_planned(
        &self,
        cell: &Cell,
        cone: &Cone,
        plan: &CoherentPlan,
        layer_key: u64,
        pixel: u64,
    ) -> (Sample, bool) {
        if self.central_limit(cell) {
            return (self.sample_normal(cell, &mut CellRng::from_key(pixel_key(layer_key, pixel))), true);
        }
        let mut l = [0.0; 3];
        let mut count = 0u64;
        // The hot loop: one key and one uniform per planned grid cell; most draw no flake.
        for (i, &PlannedCell { cell_key, mu, .. }) in plan.cells.iter().enumerate() {
            let key = pixel_key(cell_key, pixel);
            let n = planned_count(mu, key);
            if n > 0 {
                self.shine_planned(cell, cone, plan, i, key, n, &mut l, &mut count);
            }
        }
        (Sample { luminance: l, count: count as f64 }, false)
    }

    /// The `n` flakes of planned grid cell `i` of a texel, whose stream is `key`: those in the
    /// cone and through the thinning by `P` shine, added to `l` and `count`. Out of the hot loop
    /// of [`Model::sample_planned`], which calls it for the few grid cells that hold a flake.
    #[allow(clippy::too_many_arguments)]
    #[inline(never)]
    fn shine_planned(
        &self,
        cell: &Cell,
        cone: &Cone,
        plan: &CoherentPlan,
        i: usize,
        key: u64,
        n: u64,
        l: &mut [f64; 3],
        count: &mut u64,
    ) {
        let t_min = cell.attenuation[0].min(cell.attenuation[1]).min(cell.attenuation[2]);
        let (planned, mut rng) = (&plan.cells[i], CellRng::from_key(key));
        for f in 0..n {
            let Some(m) = self.cone_flake(&mut rng, plan, planned, cone.flake_normal) else { continue };
            // The light path this flake mirrors: the cell's, or its own on a finite light.
            let own_path = match cone.exact {
                None => None,
                Some(e) => match e.admits(m, cone.view, self) {
                    Some(path) => Some((e, path)),
                    None => continue,
                },
            };
            let mut own = CellRng::from_key(stream_key(key, FLAKE_TAG, f));
            let s = own.positive_normal(self.area.0, self.area.1);
            let z = own.uniform() * self.thickness_m;
            let visible = own.uniform();
            if z > cell.depth_m {
                continue;
            }
            let (attenuation, t_min, scale) = match own_path {
                None => (cell.attenuation, t_min, cone.scale),
                Some((e, (cos_lp, transmission))) => {
                    let t = self.attenuation_at(cos_lp, cone.view.z);
                    (t, t[0].min(t[1]).min(t[2]), e.scale * transmission)
                }
            };
            let atten_base = match self.settings.depth_model {
                DepthModel::Masking => 0.0,
                DepthModel::NoMasking => {
                    if visible >= (-t_min * z).exp() {
                        continue; // masked or shadowed by the flakes above
                    }
                    t_min
                }
            };
            let cos_alpha = m.dot(cone.view).clamp(0.0, 1.0);
            let rp = schlick(self.f0, cos_alpha);
            let e = scale * s * cos_alpha;
            let decay = per_channel(attenuation.map(|t| t - atten_base), |rate| (-rate * z).exp());
            for c in 0..3 {
                l[c] += rp[c] * e * decay[c];
            }
            *count += 1;
        }
    }

    /// The next flake of a planned grid cell from its stream `rng`: its normal if it lies in
    /// the cone about `flake_normal` (or within the reach of the disc's image) and passes the
    /// thinning by `P`. A flake's normal comes from the cell's stream, three uniforms each; its
    /// area, depth and visibility from a stream of its own, drawn only when it is in the cone.
    /// Neither depends on the layer, so the population is the same for all. The draw and the
    /// dark test both take the flakes from here, so they agree.
    #[inline(always)]
    fn cone_flake(
        &self,
        rng: &mut CellRng,
        plan: &CoherentPlan,
        cell: &PlannedCell,
        flake_normal: DVec3,
    ) -> Option<DVec3> {
        let h = plan.h;
        let (x, y) = (cell.x0 + h * rng.uniform(), cell.y0 + h * rng.uniform());
        let accept = rng.uniform() * cell.bound;
        let r2 = x * x + y * y;
        if r2 > 2.0 {
            return None;
        }
        let cos_beta = 1.0 - 0.5 * r2;
        let k = (1.0 - 0.25 * r2).max(0.0).sqrt();
        let m = DVec3::new(x * k, y * k, cos_beta);
        // Outside the cone (or past the reach of the disc's image) first: most flakes of a
        // planned cell are, and the test is one dot product; then the thinning by `P`.
        if m.dot(flake_normal) < plan.cos_cone || accept > self.tables.p(cos_beta) {
            return None;
        }
        Some(m)
    }
}

/// The frame of the paint normal (tangent, bitangent, normal) that flake normals are given in:
/// a function of the normal only, so that the population is attached to the surface. The
/// draw and the dark test both take it from here.
#[inline(always)]
fn local_frame(r: &Refracted) -> impl Fn(DVec3) -> DVec3 + Copy {
    let n = r.normal;
    let (t, b) = n.any_orthonormal_pair();
    move |d: DVec3| DVec3::new(d.dot(t), d.dot(b), d.dot(n))
}

/// The flake count of a planned grid cell of mean `mu` whose stream is `key`. It comes from a
/// uniform hashed from the key: an empty grid cell, the usual case, costs no generator. Below
/// `1 - mu` the count is 0: the first test of `poisson_inversion`, which a mean of
/// `POISSON_INVERSION_BELOW` or more never passes.
#[inline(always)]
fn planned_count(mu: f64, key: u64) -> u64 {
    let u = key_uniform(key);
    if u < 1.0 - mu {
        return 0;
    }
    if mu < POISSON_INVERSION_BELOW { poisson_inversion(mu, u) } else { CellRng::from_key(!key).poisson(mu) }
}

/// `x.floor() as i64` without the library's `floor` (a call on baseline x86-64), for `|x|`
/// below 2^62: the truncation, one less for a negative `x` with a fraction.
#[inline(always)]
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    t.saturating_sub(i64::from((t as f64) > x))
}

impl Model {
    /// The key of grid cell `(i, j)`'s streams under `seed`: seed → grid cell key → pixel key,
    /// as seed → layer key → pixel key for a layer.
    fn cell_key(&self, seed: u64, i: i64, j: i64) -> u64 {
        let tag = CELL_TAG | ((i as u64 & 0x7fff_ffff) << 32) | (j as u64 & 0xffff_ffff);
        layer_key_hashed(mix64(seed), tag)
    }

    /// An upper bound of `P` over the grid cell of corner `(x0, y0)` and side `h`: at its point
    /// nearest the pole.
    fn cell_bound(&self, x0: f64, y0: f64, h: f64) -> f64 {
        let nearest = |a: f64| {
            if a > 0.0 {
                a
            } else if a + h < 0.0 {
                a + h
            } else {
                0.0
            }
        };
        let (nx, ny) = (nearest(x0), nearest(y0));
        self.tables.p_bound(0.5 * (nx * nx + ny * ny).sqrt())
    }
}

/// A grid cell's key and bound of `P`, kept for the next texel's plan.
#[derive(Debug, Clone, Copy)]
struct KnownCell {
    i: i64,
    j: i64,
    cell_key: u64,
    bound: f64,
}

impl Default for KnownCell {
    fn default() -> Self {
        KnownCell { i: i64::MIN, j: i64::MIN, cell_key: 0, bound: 0.0 }
    }
}

/// The grid cells of one cone: [`Model::plan_coherent`].
#[derive(Debug, Clone, Default)]
pub struct CoherentPlan {
    /// Grid cells met by the plans before, by position modulo 8 x 8, for the seed and cell
    /// size of `known_for`: pure functions of the cell, so the plans are the same without them.
    known: Vec<KnownCell>,
    known_for: Option<(u64, u64)>,
    h: f64,
    /// The cosine of the cone's reach around the specular flake normal (of the disc's image on
    /// a finite light): made once a plan, not once for every grid cell of every texel.
    cos_cone: f64,
    cells: Vec<PlannedCell>,
}

#[derive(Debug, Clone, Copy)]
struct PlannedCell {
    /// The grid cell's part of its streams' keys: `stream_key(seed, tag, pixel)` is
    /// `pixel_key(cell_key, pixel)`.
    cell_key: u64,
    /// The mean count at the bound of `P`.
    mu: f64,
    x0: f64,
    y0: f64,
    /// Upper bound of `P` over the cell.
    bound: f64,
}
