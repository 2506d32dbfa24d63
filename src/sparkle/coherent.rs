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
use super::{Cell, CellGeometry, CellRng, DepthModel, ExactDisc, Model, Sample, per_channel, schlick};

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
        let n = r.normal;
        let (t, b) = n.any_orthonormal_pair();
        let local = |d: DVec3| DVec3::new(d.dot(t), d.dot(b), d.dot(n));
        let delta2 = g.light_radius * g.light_radius;
        // Delta'_b² of eq. (7) along the light, then 1 - cos(gamma) = Omega / (2 pi).
        let delta_in2 = delta2 * r.cos_theta_l / (self.eta * self.eta * r.cos_theta_lp);
        let one_minus = (delta_in2 / (8.0 * r.cos_alpha.max(1e-300))).min(2.0);
        let exact = cell.finite_light.then(|| self.exact_disc(&r, g.to_light, g.light_radius, g.area_m2, local));
        let cone = Cone {
            flake_normal: local(r.flake_normal),
            view: local(r.view_in),
            cos_gamma: 1.0 - one_minus,
            scale: r.transmission / (PI * delta2 * g.area_m2 * r.cos_theta_vp),
            exact,
        };
        Some((cell, cone))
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
        plan.cells.clear();
        plan.h = grid.cell;
        plan.cos_cone = cone.exact.map_or(cone.cos_gamma, |e| e.reach.min(PI).cos());
        if self.central_limit(cell) {
            return;
        }
        let h = grid.cell;
        // Projected centre of the cone and a radius that contains its projection: the map
        // stretches lengths by at most 1 / cos(beta / 2) <= sqrt(2) on the hemisphere.
        let flake_normal = cone.flake_normal;
        let sin_half_beta = ((1.0 - flake_normal.z) * 0.5).max(0.0).sqrt();
        let r_c = 2.0 * sin_half_beta;
        let planar = DVec2::new(flake_normal.x, flake_normal.y);
        let len = planar.length();
        let centre = if len > 0.0 { planar * (r_c / len) } else { DVec2::ZERO };
        let gamma = match cone.exact {
            Some(e) => e.reach,
            None => cone.cos_gamma.clamp(-1.0, 1.0).acos(),
        };
        // Lengths on the sphere near n_f map to at most 1 / cos(beta_max / 2) times themselves,
        // beta_max the largest polar angle the cone reaches.
        let beta_max = (2.0 * sin_half_beta.min(1.0).asin() + gamma).min(std::f64::consts::PI);
        let reach = gamma * 1.02 / (0.5 * beta_max).cos().max(0.5) + 1e-12;
        let (i0, i1) = (((centre.x - reach) / h).floor() as i64, ((centre.x + reach) / h).floor() as i64);
        let (j0, j1) = (((centre.y - reach) / h).floor() as i64, ((centre.y + reach) / h).floor() as i64);
        // Flakes per unit projected area at density bound 1: A nu H / (2 pi).
        let density = area_m2 * self.nu_per_m3 * self.thickness_m / (2.0 * PI);
        let seed_hash = mix64(seed);
        for i in i0..=i1 {
            for j in j0..=j1 {
                let (x0, y0) = (i as f64 * h, j as f64 * h);
                // A cell of the box that the disc of radius `reach` misses (a corner, mostly)
                // holds no flake of the cone: none of its flakes would pass the cone's test, so
                // leaving it out draws the same sparkles for less.
                let (dx, dy) =
                    ((x0 - centre.x).max(centre.x - x0 - h).max(0.0), (y0 - centre.y).max(centre.y - y0 - h).max(0.0));
                if dx * dx + dy * dy > reach * reach {
                    continue;
                }
                // The point of the grid cell nearest the pole bounds P over the cell.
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
                let bound = self.tables.p_bound(0.5 * (nx * nx + ny * ny).sqrt());
                if !(bound > 0.0) {
                    continue;
                }
                let tag = CELL_TAG | ((i as u64 & 0x7fff_ffff) << 32) | (j as u64 & 0xffff_ffff);
                // Seed → grid cell key → pixel key, as seed → layer key → pixel key for a layer.
                let cell_key = layer_key_hashed(seed_hash, tag);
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
            // The count comes from a uniform hashed from the key: an empty grid cell, the
            // usual case, costs no generator. Below `1 - mu` the count is 0: the first test of
            // `poisson_inversion`, which a mean of `POISSON_INVERSION_BELOW` or more never passes.
            let u = key_uniform(key);
            if u < 1.0 - mu {
                continue;
            }
            let n = if mu < POISSON_INVERSION_BELOW {
                poisson_inversion(mu, u)
            } else {
                CellRng::from_key(!key).poisson(mu)
            };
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
        let (h, flake_normal) = (plan.h, cone.flake_normal);
        let t_min = cell.attenuation[0].min(cell.attenuation[1]).min(cell.attenuation[2]);
        let cos_cone = plan.cos_cone;
        let PlannedCell { x0, y0, bound, .. } = plan.cells[i];
        let mut rng = CellRng::from_key(key);
        for f in 0..n {
            // A flake's normal comes from the cell's stream, three uniforms each; its area,
            // depth and visibility from a stream of its own, drawn only when it is in the
            // cone. Neither depends on the layer, so the population is the same for all.
            let (x, y) = (x0 + h * rng.uniform(), y0 + h * rng.uniform());
            let accept = rng.uniform() * bound;
            let r2 = x * x + y * y;
            if r2 > 2.0 {
                continue;
            }
            let cos_beta = 1.0 - 0.5 * r2;
            let k = (1.0 - 0.25 * r2).max(0.0).sqrt();
            let m = DVec3::new(x * k, y * k, cos_beta);
            // Outside the cone (or past the reach of the disc's image) first: most flakes of
            // a planned cell are, and the test is one dot product; then the thinning by `P`.
            if m.dot(flake_normal) < cos_cone || accept > self.tables.p(cos_beta) {
                continue;
            }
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
}

/// The grid cells of one cone: [`Model::plan_coherent`].
#[derive(Debug, Clone, Default)]
pub struct CoherentPlan {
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
