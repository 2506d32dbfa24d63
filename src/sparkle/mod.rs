//! The per-cell sparkle model of `docs/MODEL.md` sections 2-7. Only [`layer`], which takes the
//! raster stage's texels as one layer's cells, knows of the atlas; the rest knows nothing of meshes.
//!
//! Principal types:
//! - [`Model`]: one paint with its tables and the accuracy settings, built once per bake.
//! - [`CellGeometry`]: what the model needs of one cell (normal, directions, light size, area).
//! - [`Cell`]: the expectation for one cell: `<N>`, the energy scale of one sparkle, the
//!   attenuation, and the analytic mean luminance. [`Model::sample`] draws the sparkles from it.
//!
//! Luminances are per unit illuminance `E_perp` of the light on a plane normal to it, in 1/sr.
//! Lengths are metres, areas m², angles radians; directions are unit vectors in any one frame.

mod brdf;
mod coherent;
mod cubature;
mod disc;
pub mod layer;
mod normals;
pub mod random;
pub mod tables;

use std::f64::consts::PI;

use glam::DVec3;

use crate::config::{Bounds, ParamError};
use crate::paint::Paint;
pub use brdf::Brdf;
pub use coherent::{CoherentPlan, Cone, FlakeGrid};
pub use disc::ExactDisc;
pub use normals::{Interpolated, NormalTable, exp};
use random::normal_cdf;
pub use random::{CellRng, stream_key};
pub use tables::{Evaluation, Feature, FlakeTables};

/// How deeper flakes contribute (`docs/MODEL.md` section 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DepthModel {
    /// Count uniform in depth, light attenuated on its way down and back: eqs. (5), (9).
    #[default]
    Masking,
    /// Fewer visible flakes with depth, energy not attenuated: eqs. (6), (10).
    NoMasking,
}

crate::config::named_choices!(DepthModel { Masking = "masking", NoMasking = "no-masking" });

/// Accuracy knobs of `docs/MODEL.md` section 8.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub depth_model: DepthModel,
    /// How `P` is evaluated per cell.
    pub p_evaluation: Evaluation,
    /// Intervals of the `<sigma>` table over `cos(theta_p)`.
    pub sigma_table: usize,
    /// Below this `<N>`, `N` is Bernoulli (the paper's 0.1).
    pub bernoulli_below: f64,
    /// Above this `<N>`, the cell's sum is drawn from its central-limit normal.
    pub normal_above: f64,
    /// Depths where the attenuation `exp(-T z)` falls below this are not sampled (0: all depths);
    /// the relative bias of the mean is at most this value.
    pub depth_cutoff: f64,
    /// Node spacing of the per-layer table over normals (distant light and viewer), in units of
    /// the width of the flake-normal density; 0 evaluates every texel exactly.
    pub normal_table_step: f64,
    /// Eq. (4), the small-light limit, is used where its relative error is estimated below this
    /// (`docs/MODEL.md` section 10); elsewhere the exact integral over the light disc.
    pub finite_light_tolerance: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            depth_model: DepthModel::Masking,
            p_evaluation: Evaluation::Table(1024),
            sigma_table: 256,
            bernoulli_below: 0.1,
            normal_above: 1000.0,
            depth_cutoff: 1e-6,
            normal_table_step: 0.0625,
            finite_light_tolerance: 1e-3,
        }
    }
}

impl Settings {
    /// Range checks, naming the command-line flag or scene key (`origin`) at fault.
    pub fn validate(&self, origin: &str) -> Result<(), ParamError> {
        let table = |n: usize| n as f64;
        if let Evaluation::Table(n) = self.p_evaluation {
            Bounds::closed(2.0, 16_777_216.0).check(origin, "table-size", table(n))?;
        }
        Bounds::closed(2.0, 16_777_216.0).check(origin, "sigma-table-size", table(self.sigma_table))?;
        Bounds::closed(0.0, 1.0).check(origin, "bernoulli-threshold", self.bernoulli_below)?;
        Bounds::closed(1.0, f64::MAX).check(origin, "normal-threshold", self.normal_above)?;
        Bounds::closed(0.0, 0.5).check(origin, "depth-cutoff", self.depth_cutoff)?;
        Bounds::closed(0.0, 1.0).check(origin, "normal-table-step", self.normal_table_step)?;
        Bounds::closed(0.0, f64::MAX).check(origin, "finite-light-tolerance", self.finite_light_tolerance)?;
        Ok(())
    }
}

/// Angular radius `Delta` of a light seen from the surface, rad; always > 0 and finite.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct AngularRadius(f64);

impl AngularRadius {
    /// The sun: 0.267 degrees.
    pub const SUN_DEG: f64 = 0.267;

    pub fn from_rad(rad: f64, origin: &str) -> Result<Self, ParamError> {
        if rad > 0.0 && rad <= PI / 2.0 {
            Ok(AngularRadius(rad))
        } else {
            Err(ParamError::new(
                origin,
                "",
                format!(
                    "light angular radius {rad} rad is not in (0, pi/2]; a light of radius 0 makes no sparkles \
                     (each would be infinitely bright), so give the size of the real source (sun: 0.267 deg)"
                ),
            ))
        }
    }

    pub fn from_deg(deg: f64, origin: &str) -> Result<Self, ParamError> {
        Self::from_rad(deg.to_radians(), origin)
    }

    pub fn rad(self) -> f64 {
        self.0
    }
}

/// What the model needs of one cell.
#[derive(Debug, Clone, Copy)]
pub struct CellGeometry {
    /// `n`: shading normal, unit.
    pub normal: DVec3,
    /// `V'`: unit vector towards the light, outside the paint.
    pub to_light: DVec3,
    /// `V`: unit vector towards the observer, outside the paint.
    pub to_view: DVec3,
    /// `Delta`: angular radius of the light seen from the cell, rad.
    pub light_radius: f64,
    /// `A`: world-space area of the cell, m².
    pub area_m2: f64,
    /// Flip the normal when both directions are behind the surface (a double-sided material).
    pub double_sided: bool,
}

/// The directions of one geometry refracted into the binder (`docs/MODEL.md` section 2).
#[derive(Debug, Clone, Copy)]
pub struct Refracted {
    /// `cos theta'`, `cos theta`: outside polar cosines of light and view.
    pub cos_theta_l: f64,
    pub cos_theta_v: f64,
    /// `cos theta'_p`, `cos theta_p`: the same inside the binder.
    pub cos_theta_lp: f64,
    pub cos_theta_vp: f64,
    /// `cos beta`: polar cosine of the specular flake normal `n_f`.
    pub cos_beta: f64,
    /// `cos alpha = v . n_f`: incidence on the flake.
    pub cos_alpha: f64,
    /// `(1 - r_eta(theta')) (1 - r_eta(theta))`: transmission through the interface, both ways.
    pub transmission: f64,
    /// The paint normal used (flipped for a double-sided surface seen from behind), unit.
    pub normal: DVec3,
    /// `n_f`: the specular flake normal, unit, same frame as the inputs.
    pub flake_normal: DVec3,
    /// `v`: the view direction refracted into the binder, unit.
    pub view_in: DVec3,
}

/// The expectation of one cell: enough to draw its sparkles and to write its analytic mean.
#[derive(Debug, Clone, Copy)]
pub struct Cell {
    /// `<N>`: expected number of sparkles in the cell.
    pub expected_count: f64,
    /// Luminance per unit `E_perp` of a sparkle of unit area at zero attenuation, 1/(sr m²).
    pub sparkle_scale: [f64; 3],
    /// Depth range sampled, m: `H`, or less when the cut-off removes the deep part.
    pub depth_m: f64,
    /// Exponential rate of the depth density, 1/m: 0 with masking, `T_min` without.
    pub depth_rate: f64,
    /// Attenuation rate of each channel's energy with depth, 1/m.
    pub atten_rate: [f64; 3],
    /// `f_flake cos theta'` without its depth factor `(1 - exp(-T H)) / T`, 1/(sr m).
    pub mean_scale: [f64; 3],
    /// `T` per channel, 1/m.
    pub attenuation: [f64; 3],
    /// `H`, m.
    pub thickness_m: f64,
    /// `<N>` and the mean come from the exact integral over the light disc, not eq. (4).
    pub finite_light: bool,
}

impl Cell {
    /// Analytic `E[L / E_perp]` = `f_flake cos theta'`, 1/sr. Computed on demand: a bake that
    /// writes no mean channel does not pay for it.
    #[inline]
    pub fn mean(&self) -> [f64; 3] {
        let d = per_channel(self.attenuation, |t| depth_integral(t, self.thickness_m));
        std::array::from_fn(|c| self.mean_scale[c] * d[c])
    }
}

/// The sparkles drawn in one cell.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    /// `L / E_perp` per channel, 1/sr.
    pub luminance: [f64; 3],
    /// Number of sparkles (approximate when drawn from the central limit).
    pub count: f64,
}

/// One paint ready to evaluate cells.
#[derive(Debug, Clone)]
pub struct Model {
    pub settings: Settings,
    pub tables: FlakeTables,
    f0: [f64; 3],
    eta: f64,
    inv_eta: f64,
    /// `H`, m.
    thickness_m: f64,
    /// `DS`, 1/m.
    ds_per_m: f64,
    /// `nu`: flakes per unit volume, 1/m³.
    nu_per_m3: f64,
    /// `E[S]`, `E[S²]` of the truncated area distribution, m² and m⁴.
    mean_area_m2: f64,
    mean_area_sq_m4: f64,
    area: (f64, f64),
    /// `k + c1` and `DS (1 - t_p)` per channel, 1/m.
    tau_fixed: [f64; 3],
    tau_flakes: [f64; 3],
    /// `-ln(depth_cutoff)`: the optical depth `T z` past which sparkles are not sampled.
    cutoff_depth_t: f64,
    disc_rules: cubature::DiscRules,
    /// `max_c (k + c1 + DS (1 - t_p)) H`: the largest optical depth of the layer's thickness at
    /// normal incidence, for the finite-light bound.
    tau_max_h: f64,
    /// `1 / sigma²` of a Gaussian density of flake normals (0 for a table), 1/rad².
    inv_width2: f64,
}

impl Model {
    pub fn new(paint: &Paint, settings: Settings) -> Result<Self, ParamError> {
        settings.validate("settings")?;
        let (mean, sd) = (paint.flake_area_m2, paint.flake_area_sd_m2);
        let (mean_area, mean_area_sq) = truncated_normal_moments(mean, sd);
        // Refraction into a binder of index above 1 keeps the rays inside within its critical
        // angle: `<sigma>` is needed from `cos theta_p = sqrt(1 - 1 / eta²)` up only.
        let lowest_cos = if paint.ior > 1.0 { (1.0 - 1.0 / (paint.ior * paint.ior)).sqrt() } else { 0.0 };
        let tables = FlakeTables::reaching(&paint.orientation, settings.p_evaluation, settings.sigma_table, lowest_cos);
        let tau_fixed: [f64; 3] = std::array::from_fn(|c| paint.absorption_per_m[c] + paint.scattering_per_m[c]);
        let tau_flakes: [f64; 3] = std::array::from_fn(|c| paint.ds_per_m * (1.0 - paint.transmittance[c]));
        let inv_width2 = match tables.feature() {
            Feature::Gaussian(sigma) => 1.0 / (sigma * sigma),
            Feature::Table(_) => 0.0,
        };
        Ok(Model {
            settings,
            tables,
            f0: paint.f0,
            eta: paint.ior,
            inv_eta: 1.0 / paint.ior,
            thickness_m: paint.thickness_m,
            ds_per_m: paint.ds_per_m,
            nu_per_m3: paint.ds_per_m / mean_area,
            mean_area_m2: mean_area,
            mean_area_sq_m4: mean_area_sq,
            area: (mean, sd),
            tau_fixed,
            tau_flakes,
            cutoff_depth_t: if settings.depth_cutoff > 0.0 { -settings.depth_cutoff.ln() } else { f64::INFINITY },
            disc_rules: cubature::DiscRules::new(),
            tau_max_h: (0..3).map(|c| tau_fixed[c] + tau_flakes[c]).fold(0.0, f64::max) * paint.thickness_m,
            inv_width2,
        })
    }

    /// Refraction and the specular flake normal; `None` when no flake can mirror the light into
    /// the viewer (opposite sides, grazing, or total internal reflection).
    #[inline]
    pub fn refract(&self, normal: DVec3, to_light: DVec3, to_view: DVec3, double_sided: bool) -> Option<Refracted> {
        let (n, cl, cv) = facing(normal, to_light, to_view, double_sided)?;
        let inv_eta = self.inv_eta;
        let (vl, clp) = refract(to_light, n, cl, inv_eta)?;
        let (vv, cvp) = refract(to_view, n, cv, inv_eta)?;
        let h = vl + vv;
        let inv_len = 1.0 / h.length();
        let cos_beta = h.dot(n) * inv_len;
        let cos_alpha = (vv.dot(h) * inv_len).clamp(0.0, 1.0);
        let transmission = self.transmission(cl, clp, cv, cvp);
        Some(Refracted {
            cos_theta_l: cl,
            cos_theta_v: cv,
            cos_theta_lp: clp,
            cos_theta_vp: cvp,
            cos_beta,
            cos_alpha,
            transmission,
            normal: n,
            flake_normal: h * inv_len,
            view_in: vv,
        })
    }

    /// `(1 - r_eta(theta')) (1 - r_eta(theta))` from the cosines outside and inside of the
    /// light's and the view's paths, both reflectances over one division.
    #[inline(always)]
    fn transmission(&self, cl: f64, clp: f64, cv: f64, cvp: f64) -> f64 {
        let ((pl, sl), (pv, sv)) = (fresnel_terms(cl, clp, self.eta), fresnel_terms(cv, cvp, self.eta));
        let (sl2, sv2) = (sl * sl, sv * sv);
        let inv = 1.0 / (sl2 * sv2);
        (1.0 - pl * sv2 * inv) * (1.0 - pv * sl2 * inv)
    }

    /// [`Refracted::cos_theta_l`] times [`Refracted::transmission`] of [`Model::refract`]'s
    /// geometry, the same floats, without the flake normal and the angles that it needs: the
    /// factors of the mean that go to zero at the horizon, for a table's lookup there.
    pub(super) fn grazing(&self, normal: DVec3, to_light: DVec3, to_view: DVec3, double_sided: bool) -> Option<f64> {
        let (n, cl, cv) = facing(normal, to_light, to_view, double_sided)?;
        let (_, clp) = refract(to_light, n, cl, self.inv_eta)?;
        let (_, cvp) = refract(to_view, n, cv, self.inv_eta)?;
        Some(cl * self.transmission(cl, clp, cv, cvp))
    }

    /// `T` per channel, the attenuation exponent per unit depth down and back (1/m), given
    /// `1 / cos theta'_p` and `1 / cos theta_p`.
    #[inline]
    fn attenuation_with(&self, r: &Refracted, il: f64, iv: f64) -> [f64; 3] {
        self.attenuation_between(r.cos_theta_lp, r.cos_theta_vp, il, iv)
    }

    /// `T` per channel, 1/m, for a light path at `cos theta'_p` and a view at `cos theta_p`.
    #[inline]
    fn attenuation_at(&self, cos_lp: f64, cos_vp: f64) -> [f64; 3] {
        self.attenuation_between(cos_lp, cos_vp, 1.0 / cos_lp, 1.0 / cos_vp)
    }

    #[inline]
    fn attenuation_between(&self, cos_lp: f64, cos_vp: f64, il: f64, iv: f64) -> [f64; 3] {
        let (sl, sv) = (self.tables.sigma(cos_lp), self.tables.sigma(cos_vp));
        std::array::from_fn(|c| {
            (self.tau_fixed[c] + self.tau_flakes[c] * sl) * il + (self.tau_fixed[c] + self.tau_flakes[c] * sv) * iv
        })
    }

    /// The expectation of one cell; `None` when it can have no sparkle.
    #[inline]
    pub fn cell(&self, g: &CellGeometry) -> Option<Cell> {
        self.evaluate(g).map(|(cell, _)| cell)
    }

    /// The expectation of one cell with the refracted geometry it came from.
    #[inline]
    fn evaluate(&self, g: &CellGeometry) -> Option<(Cell, Refracted)> {
        let r = self.refract(g.normal, g.to_light, g.to_view, g.double_sided)?;
        let p = self.tables.p(r.cos_beta);
        if !Self::has_cell(&r, g) {
            return None;
        }
        // Zero P at the specular flake normal ends a Gaussian here; a table may still have
        // density within the admissible set, which the error bound sees.
        let gaussian = matches!(self.tables.feature(), Feature::Gaussian(_));
        if !(p > 0.0) && gaussian {
            return None;
        }
        let (clp, cvp, ca) = (r.cos_theta_lp, r.cos_theta_vp, r.cos_alpha);
        let delta2_area = g.light_radius * g.light_radius * g.area_m2;
        let (q, inv_clp_cvp, il, iv, disc) = self.reciprocals(&r, g, p);
        if disc {
            return self.evaluate_disc(g, r).map(|cell| (cell, r));
        }
        if !(p > 0.0) {
            return None;
        }
        let t = self.attenuation_with(&r, il, iv);
        let t_min = t[0].min(t[1]).min(t[2]);
        let h = self.thickness_m;
        let eta2 = self.eta * self.eta;
        // Eq. (4) times A, with the light's size inside the binder from eq. (7):
        // A Pr = A P Delta² cos theta' / (8 eta² cos theta'_p cos alpha).
        let area_pr = p * delta2_area * r.cos_theta_l * (cvp * delta2_area * q) / (8.0 * eta2);
        let depth_m = if t_min * h > self.cutoff_depth_t { self.cutoff_depth_t / t_min } else { h };
        let (depth_rate, expected_count) = match self.settings.depth_model {
            DepthModel::Masking => (0.0, area_pr * self.nu_per_m3 * depth_m), // eq. (5)
            DepthModel::NoMasking => (t_min, area_pr * self.nu_per_m3 * depth_integral(t_min, depth_m)), // eq. (6)
        };
        let fresnel_flake = schlick(self.f0, ca);
        // Section 6: L = sum_k r_p T_eta S_k cos(alpha) exp(-T z_k) / (pi Delta² A cos theta_p).
        let k = r.transmission * ca * (clp * ca * q) / PI;
        // Section 7: f cos theta' = DS P r_p T_eta cos theta' (1 - exp(-T H)) / T / (8 pi eta² cos theta_p cos theta'_p).
        let m = self.ds_per_m * p * r.transmission * r.cos_theta_l * inv_clp_cvp / (8.0 * PI * eta2);
        let cell = Cell {
            expected_count,
            sparkle_scale: fresnel_flake.map(|f| f * k),
            depth_m,
            depth_rate,
            atten_rate: t.map(|tc| tc - depth_rate),
            mean_scale: fresnel_flake.map(|f| m * f),
            attenuation: t,
            thickness_m: h,
            finite_light: false,
        };
        Some((cell, r))
    }

    /// Whether refraction `r` of geometry `g` can make a cell at all. A cell of no area (a texel
    /// of a triangle degenerate in world space) or a light of no size has no sparkle; the
    /// reciprocals of [`Model::reciprocals`] would make 0 * inf = NaN of it. Coherent flakes'
    /// dark test asks the same, so that it never calls dark a texel that has no cell.
    #[inline(always)]
    fn has_cell(r: &Refracted, g: &CellGeometry) -> bool {
        r.transmission > 0.0 && r.cos_alpha > 0.0 && g.area_m2 > 0.0 && g.light_radius > 0.0
    }

    /// The reciprocals [`Model::evaluate`] needs, by one division (the per-cell cost is
    /// dominated by divisions): `1 / (cos theta'_p cos theta_p cos alpha Delta² A)`,
    /// `1 / (cos theta'_p cos theta_p)`, `1 / cos theta'_p`, `1 / cos theta_p`; and whether eq.
    /// (4) misses the disc's integral by more than the tolerance ([`Model::needs_disc`]). One
    /// function for the evaluation and for coherent flakes' test of a dark texel, so that both
    /// decide on the same floats.
    #[inline(always)]
    fn reciprocals(&self, r: &Refracted, g: &CellGeometry, p: f64) -> (f64, f64, f64, f64, bool) {
        let (clp, cvp, ca) = (r.cos_theta_lp, r.cos_theta_vp, r.cos_alpha);
        let delta2_area = g.light_radius * g.light_radius * g.area_m2;
        let q = 1.0 / (clp * cvp * ca * delta2_area);
        let inv_clp_cvp = ca * delta2_area * q;
        let (il, iv) = (cvp * inv_clp_cvp, clp * inv_clp_cvp);
        let disc = self.needs_disc(r, g.light_radius, p, il, clp * cvp * delta2_area * q);
        (q, inv_clp_cvp, il, iv, disc)
    }

    /// [`Model::evaluate`] by the exact integral over the light disc. The sparkles drawn are
    /// Poisson in the exact `<N>`; each takes the disc's mean energy (the depth distribution of
    /// the disc's mean light path), so that the mean drawn is the exact mean.
    #[cold]
    #[inline(never)]
    fn evaluate_disc(&self, g: &CellGeometry, r: Refracted) -> Option<Cell> {
        let d = self.disc_integral(&r, g.to_light, g.light_radius)?;
        let cvp = r.cos_theta_vp;
        let t = self.attenuation_between(1.0 / d.inv_cos_lp, cvp, d.inv_cos_lp, 1.0 / cvp);
        let t_min = t[0].min(t[1]).min(t[2]);
        let h = self.thickness_m;
        let area_pr = d.pr * g.area_m2;
        let depth_m = if t_min * h > self.cutoff_depth_t { self.cutoff_depth_t / t_min } else { h };
        let (depth_rate, expected_count) = match self.settings.depth_model {
            DepthModel::Masking => (0.0, area_pr * self.nu_per_m3 * depth_m),
            DepthModel::NoMasking => (t_min, area_pr * self.nu_per_m3 * depth_integral(t_min, depth_m)),
        };
        // mean = <N> E[S] E[exp(-T z)] sparkle_scale over the full depth: with nu E[S] = DS,
        // both depth models give the same scale.
        let depth = per_channel(t, |t| depth_integral(t, h));
        let mean_scale: [f64; 3] = std::array::from_fn(|c| d.mean[c] / depth[c]);
        Some(Cell {
            expected_count,
            sparkle_scale: mean_scale.map(|m| m / (area_pr * self.ds_per_m)),
            depth_m,
            depth_rate,
            atten_rate: t.map(|tc| tc - depth_rate),
            mean_scale,
            attenuation: t,
            thickness_m: h,
            finite_light: true,
        })
    }

    /// Whether a cell whose `<N>` is at most `bound` certainly draws no sparkle from the stream
    /// `key`. It shares its uniform with [`Model::sample`]: the first draw of a stream is
    /// `key_uniform(key)`, and below the Bernoulli threshold a cell sparkles only when that
    /// uniform is below `<N>`. So this decides without evaluating the cell, and decides as the
    /// draw would, for any `bound` that truly bounds `<N>`.
    #[inline(always)]
    pub fn certainly_none(&self, bound: f64, key: u64) -> bool {
        bound < self.settings.bernoulli_below && random::key_uniform(key) >= bound
    }

    /// Draws the sparkles of `cell` (`docs/MODEL.md` section 5) from the stream `key`, made by
    /// [`stream_key`] from (seed, layer, pixel). Inlined to the count: most cells draw none, and
    /// the sparkles of the others are drawn out of line (`Model::sparkles`).
    #[inline(always)]
    pub fn sample(&self, cell: &Cell, key: u64) -> Sample {
        let mean_n = cell.expected_count;
        if self.central_limit(cell) {
            return self.sample_normal(cell, &mut CellRng::from_key(key));
        }
        // The count comes from one uniform hashed from the key; most cells draw none and never
        // pay for seeding a generator.
        let u = random::key_uniform(key);
        let n = if mean_n < self.settings.bernoulli_below {
            u64::from(u < mean_n)
        } else if mean_n < random::POISSON_INVERSION_BELOW {
            random::poisson_inversion(mean_n, u)
        } else {
            CellRng::from_key(!key).poisson(mean_n)
        };
        if n == 0 {
            return Sample::default();
        }
        self.sparkles(cell, key, n)
    }

    /// The `n` sparkles of `cell` that [`Model::sample`] counted, from the stream `key`.
    #[inline(never)]
    fn sparkles(&self, cell: &Cell, key: u64, n: u64) -> Sample {
        let mut rng = CellRng::from_key(key);
        let mut l = [0.0; 3];
        for _ in 0..n {
            let s = rng.positive_normal(self.area.0, self.area.1);
            let z = self.draw_depth(cell, rng.uniform());
            let e = per_channel(cell.atten_rate, |rate| (-rate * z).exp());
            for c in 0..3 {
                l[c] += cell.sparkle_scale[c] * s * e[c];
            }
        }
        Sample { luminance: l, count: n as f64 }
    }

    /// Depth of one sparkle from the density `~ exp(-depth_rate z)` on `[0, depth_m]`, by inversion.
    #[inline]
    fn draw_depth(&self, cell: &Cell, u: f64) -> f64 {
        let x = cell.depth_rate * cell.depth_m;
        let z = if x < 1e-9 { u * cell.depth_m } else { -(u * (-x).exp_m1()).ln_1p() / cell.depth_rate };
        z.clamp(0.0, cell.depth_m)
    }

    /// The central-limit draw: count and per-channel sums from a joint normal with the exact
    /// compound-Poisson mean and covariance, clamped at 0.
    pub(crate) fn sample_normal(&self, cell: &Cell, rng: &mut CellRng) -> Sample {
        let mean_n = cell.expected_count;
        let (z1, z2) = (rng.normal(), rng.normal());
        let g0 = depth_integral(cell.depth_rate, cell.depth_m);
        let mut l = [0.0; 3];
        for c in 0..3 {
            let a = cell.atten_rate[c];
            let e1 = cell.sparkle_scale[c] * self.mean_area_m2 * depth_integral(cell.depth_rate + a, cell.depth_m) / g0;
            let e2 = cell.sparkle_scale[c].powi(2)
                * self.mean_area_sq_m4
                * depth_integral(cell.depth_rate + 2.0 * a, cell.depth_m)
                / g0;
            if e2 <= 0.0 {
                continue;
            }
            // Cov(N, sum) = <N> E[L_k]: the correlation of count and sum is E[L_k] / sqrt(E[L_k²]).
            let rho = (e1 / e2.sqrt()).min(1.0);
            let sd = (mean_n * e2).sqrt();
            l[c] = (mean_n * e1 + sd * (rho * z1 + (1.0 - rho * rho).max(0.0).sqrt() * z2)).max(0.0);
        }
        Sample { luminance: l, count: (mean_n + mean_n.sqrt() * z1).round().max(0.0) }
    }

    /// `E[L_k²] / E[L_k]²` of one sparkle: the factor by which the variance of the cell's sum
    /// exceeds `<N> E[L_k]²`, per channel. Tests and reports use it for standard errors.
    pub fn second_moment_ratio(&self, cell: &Cell) -> [f64; 3] {
        let g0 = depth_integral(cell.depth_rate, cell.depth_m);
        std::array::from_fn(|c| {
            let a = cell.atten_rate[c];
            let m1 = self.mean_area_m2 * depth_integral(cell.depth_rate + a, cell.depth_m) / g0;
            let m2 = self.mean_area_sq_m4 * depth_integral(cell.depth_rate + 2.0 * a, cell.depth_m) / g0;
            m2 / (m1 * m1)
        })
    }

    /// Whether the cell's sum is drawn from its central limit: above the threshold, and only
    /// where the normal stays 5 standard deviations above zero in every channel, so that the
    /// clamp at zero biases nothing; elsewhere the sparkles are drawn one by one.
    #[inline]
    pub fn central_limit(&self, cell: &Cell) -> bool {
        cell.expected_count > self.settings.normal_above && self.central_limit_is_positive(cell)
    }

    #[cold]
    #[inline(never)]
    fn central_limit_is_positive(&self, cell: &Cell) -> bool {
        let n = cell.expected_count;
        self.second_moment_ratio(cell).iter().all(|&r| n >= 25.0 * r)
    }
}

/// The normal that faces the light and the viewer (flipped when both are behind a double-sided
/// surface) and its cosines to them; `None` when it does not face both. The first test of
/// [`Model::refract`], and the bake's test of the texels it can skip.
#[inline(always)]
pub fn facing(normal: DVec3, to_light: DVec3, to_view: DVec3, double_sided: bool) -> Option<(DVec3, f64, f64)> {
    let (cl, cv) = (normal.dot(to_light), normal.dot(to_view));
    let (n, cl, cv) = if cl < 0.0 && cv < 0.0 && double_sided { (-normal, -cl, -cv) } else { (normal, cl, cv) };
    (cl > 0.0 && cv > 0.0).then_some((n, cl, cv))
}

/// Refracts the unit vector `d` (outside, `n . d = cos_theta > 0`) into a medium of relative
/// index `1 / inv_eta` (eq. 8); `None` under total internal reflection.
#[inline]
fn refract(d: DVec3, n: DVec3, cos_theta: f64, inv_eta: f64) -> Option<(DVec3, f64)> {
    let par = d - n * cos_theta;
    let sin2 = par.length_squared() * inv_eta * inv_eta;
    if sin2 >= 1.0 {
        return None;
    }
    let cos_p = (1.0 - sin2).sqrt();
    Some((par * inv_eta + n * cos_p, cos_p))
}

/// Unpolarised Fresnel reflectance of the interface for incidence `cos_i` outside and
/// refraction `cos_t` inside, relative index `eta`.
#[inline]
pub fn fresnel(cos_i: f64, cos_t: f64, eta: f64) -> f64 {
    let (num, den) = fresnel_terms(cos_i, cos_t, eta);
    num / (den * den)
}

/// The reflectance as `num / den²`: rs = (a - b) / (a + b), rp = (c - d) / (c + d) over one
/// common denominator, so callers can share one division.
#[inline]
fn fresnel_terms(cos_i: f64, cos_t: f64, eta: f64) -> (f64, f64) {
    let (a, b, c, d) = (cos_i, eta * cos_t, eta * cos_i, cos_t);
    let (s, p) = ((a + b) * (c + d), (a - b) * (c + d));
    let q = (c - d) * (a + b);
    (0.5 * (p * p + q * q), s)
}

/// `r_p(alpha)` by Schlick's approximation, per channel.
#[inline]
pub(crate) fn schlick(f0: [f64; 3], cos_alpha: f64) -> [f64; 3] {
    let m = 1.0 - cos_alpha;
    let m5 = (m * m) * (m * m) * m;
    f0.map(|f| f + (1.0 - f) * m5)
}

/// `f` of each channel's attenuation rate, evaluated once when the three are equal (a grey
/// binder attenuates every channel alike): the same numbers for a third of the calls.
#[inline(always)]
pub(super) fn per_channel(rate: [f64; 3], f: impl Fn(f64) -> f64) -> [f64; 3] {
    if rate[0] == rate[1] && rate[1] == rate[2] { [f(rate[0]); 3] } else { rate.map(f) }
}

/// `integral_0^h exp(-t z) dz = (1 - exp(-t h)) / t`, without cancellation at small `t h` and
/// without overflow at large.
#[inline]
pub fn depth_integral(t: f64, h: f64) -> f64 {
    let x = t * h;
    if x > 0.03 {
        // No cancellation here: the relative error stays below 4e-15.
        h * (1.0 - (-x).exp()) / x
    } else if x >= 0.0 {
        // Taylor series of (1 - exp(-x)) / x; the first term left out is below 2e-13.
        h * (1.0 - x * (1.0 / 2.0 - x * (1.0 / 6.0 - x * (1.0 / 24.0 - x * (1.0 / 120.0 - x / 720.0)))))
    } else {
        h * (-(-x).exp_m1() / x)
    }
}

/// `E[S]` and `E[S²]` of a normal of mean `mean > 0` and deviation `sd`, truncated to `S > 0`.
pub fn truncated_normal_moments(mean: f64, sd: f64) -> (f64, f64) {
    if sd == 0.0 {
        return (mean, mean * mean);
    }
    let a = -mean / sd;
    let phi = (-0.5 * a * a).exp() / (2.0 * PI).sqrt();
    let lambda = phi / (1.0 - normal_cdf(a));
    let m1 = mean + sd * lambda;
    let var = sd * sd * (1.0 + a * lambda - lambda * lambda);
    (m1, var + m1 * m1)
}
