//! Finite lights (`docs/MODEL.md` section 10): where eq. (4)'s small-light limit is good
//! enough, and the exact integral over the light disc where it is not.
//!
//! Eq. (4) takes `P` constant over the admissible set of flake normals and that set as the
//! first-order image of the disc. Its relative error has two parts, both second order:
//! - `P` varies over the set, of angular half-width `gamma` in normal space: the average over a
//!   disc is `P + gamma² Laplacian(P) / 8`;
//! - the smooth factors (refraction's and the microfacet's Jacobians, Fresnel, attenuation, and
//!   the disc's own solid angle against `pi Delta²`) vary over the disc, of angular radius `Delta`.
//!
//! [`Model::needs_disc`] bounds both per cell, and the exact integral runs only where the
//! bound exceeds `Settings::finite_light_tolerance`.

use std::f64::consts::PI;

use glam::DVec3;

use super::cubature::{DiscRule, Rule};
use super::tables::Feature;
use super::{Model, Refracted, depth_integral, fresnel_terms, per_channel, refract, schlick};

/// Boundary points of the disc whose images bound the admissible set in coherent planning.
const RIM: usize = 24;

/// `(sin, cos)` of the rim points' azimuths, `2 pi k / RIM`: computed once, not once a cell.
fn rim() -> &'static [(f64, f64); RIM] {
    static RIM_AZIMUTHS: std::sync::OnceLock<[(f64, f64); RIM]> = std::sync::OnceLock::new();
    RIM_AZIMUTHS.get_or_init(|| std::array::from_fn(|k| (2.0 * PI * k as f64 / RIM as f64).sin_cos()))
}

/// The exact integrals of one cell over its light disc.
#[derive(Debug, Clone, Copy)]
pub(super) struct DiscIntegral {
    /// `Pr`: probability that one flake sparkles.
    pub pr: f64,
    /// `E[L / E_perp]` per channel, 1/sr, over the full binder depth.
    pub mean: [f64; 3],
    /// The `Pr`-weighted mean of `1 / cos theta'_p`: the light's path in the binder, for the
    /// depth distribution of the sparkles drawn.
    pub inv_cos_lp: f64,
}

/// The sums of one quadrature: `Pr`, the mean times `pi sin² Delta`, and `Pr`'s integrand over
/// `cos theta'_p`.
#[derive(Debug, Default)]
struct Sums {
    pr: f64,
    mean: [f64; 3],
    inv_cos_lp: f64,
}

/// The view's share of every light path of a cell: the same for all of them.
#[derive(Debug, Clone, Copy)]
struct ViewPath {
    /// `1 - r_eta(theta)`.
    transmission: f64,
    /// The view's part of `T` per channel, 1/m: `tau(theta_p) / cos theta_p`.
    attenuation: [f64; 3],
}

/// What coherent flakes need to test a flake against the disc exactly: in the frame of the
/// paint normal (`z` up), like the rest of [`super::Cone`].
#[derive(Debug, Clone, Copy)]
pub struct ExactDisc {
    /// Unit vector to the light's centre, outside the paint.
    to_light: DVec3,
    cos_delta: f64,
    /// `1 - r_eta(theta)` of the view.
    view_transmission: f64,
    /// `1 / (pi sin² Delta A cos theta_p)`, 1/(sr m²).
    pub(super) scale: f64,
    /// An angle around the specular flake normal that contains every admissible flake normal, rad.
    pub(super) reach: f64,
}

impl Model {
    /// A bound of the relative error of eq. (4) at this cell: see the module's doc. `p0` is `P`
    /// at the specular flake normal. The bake asks [`Model::needs_disc`], the same bound without
    /// its division; this is the number, for the test of the bound.
    #[cfg(test)]
    fn small_light_error(&self, r: &Refracted, delta: f64, p0: f64) -> f64 {
        let (e_p, smooth, grazing) = self.small_light_terms(r, delta, p0, 1.0 / r.cos_theta_lp, 1.0 / r.cos_alpha);
        e_p + smooth + grazing / (r.cos_theta_l * r.cos_theta_l)
    }

    /// Whether [`Model::small_light_error`] exceeds the tolerance, given `1 / cos theta'_p` and
    /// `1 / cos alpha`, without a division: it runs for every cell evaluated.
    #[inline]
    pub(super) fn needs_disc(&self, r: &Refracted, delta: f64, p0: f64, il: f64, ia: f64) -> bool {
        let (e_p, smooth, grazing) = self.small_light_terms(r, delta, p0, il, ia);
        let room = self.settings.finite_light_tolerance - (e_p + smooth);
        room < 0.0 || grazing > room * r.cos_theta_l * r.cos_theta_l
    }

    /// The part of the small-light bound that is not `P`'s: how far the disc's smooth factors
    /// (solid angle, cosines, attenuation) take the exact count from eq. (4)'s with `P` fixed.
    pub(super) fn smooth_light_error(&self, r: &Refracted, delta: f64) -> f64 {
        let (il, ia) = (1.0 / r.cos_theta_lp, 1.0 / r.cos_alpha);
        let (_, gamma_eff2) = self.disc_image(r.cos_theta_l, delta, il, ia);
        let (smooth, grazing) = self.smooth_terms(delta, il, ia, gamma_eff2);
        smooth + grazing / (r.cos_theta_l * r.cos_theta_l)
    }

    /// The bound as `e_p + smooth + grazing / cos² theta'`: `P`'s part and the smooth factors'.
    #[inline]
    fn small_light_terms(&self, r: &Refracted, delta: f64, p0: f64, il: f64, ia: f64) -> (f64, f64, f64) {
        let (gamma_max, gamma_eff2) = self.disc_image(r.cos_theta_l, delta, il, ia);
        let e_p = match self.tables.feature() {
            // Half the trace of P's relative Hessian times the second moment of the image; the
            // Hessian of exp(-beta² / 2 sigma²) is bounded by (1 + beta² / sigma²) / sigma². A
            // factor of two covers the terms of fourth order.
            Feature::Gaussian(_) => {
                let beta2 = 2.0 * (1.0 - r.cos_beta) * (1.0 + (1.0 - r.cos_beta) * 0.5);
                0.5 * gamma_eff2 * (1.0 + beta2 * self.inv_width2) * self.inv_width2
            }
            Feature::Table(width) => self.table_curvature(r, p0, gamma_max, width),
        };
        let (smooth, grazing) = self.smooth_terms(delta, il, ia, gamma_eff2);
        (e_p, smooth, grazing)
    }

    /// The light disc's image among flake normals: its largest distance `gamma_max` from the
    /// specular normal and its mean square distance times two, `gamma_eff²`. The disc refracts
    /// into an ellipse of half-axes Delta cos theta' / (eta cos theta'_p) (in the plane of
    /// incidence) and Delta / eta; the half vector halves it, and stretches one direction by
    /// 1 / cos alpha. Over the image, the mean square distance from the specular normal is
    /// gamma_eff² / 2 (gamma² / 2 for a round cone of radius gamma). Given `cos theta'`,
    /// `1 / cos theta'_p` and `1 / cos alpha`.
    #[inline]
    fn disc_image(&self, cos_l: f64, delta: f64, il: f64, ia: f64) -> (f64, f64) {
        let (d_par, d_perp) = (delta * cos_l * il * self.inv_eta, delta * self.inv_eta);
        let axes2 = d_par * d_par + d_perp * d_perp;
        (d_par.max(d_perp) * ia * 0.5, axes2 * (ia * ia) * 0.125)
    }

    /// The smooth factors' part, and the grazing part to be divided by cos² theta': the disc's
    /// solid angle against pi Delta² and the mean's 1 / sin² Delta (Delta² / 4), the cosines'
    /// curvature (1 / cos² of each angle), and the attenuation along the light's path, whose
    /// exponent bends as 1 / cos theta'_p.
    ///
    /// The grazing part is the light's cosine times its transmission: both go to zero linearly
    /// at the horizon, so the mean's integrand goes as the square of the light's elevation
    /// there, and its average over the disc departs from its centre's value by
    /// `Delta² / (4 cos² theta')` to leading order; the bound takes twice that. It holds no
    /// attenuation: the refracted light hardly turns at grazing (`d theta'_p / d theta' =
    /// cos theta' / (eta cos theta'_p)`), so the exponent's bend has no `1 / cos² theta'` and
    /// is in the smooth part. The bound's test, run with 200k cases, passes with the leading
    /// coefficient alone and fails at 0.2. With the attenuation in it (`(1 + T_l H) / 2`, as it
    /// was), the sun on a sphere took the disc integral on three times the texels that needed it.
    #[inline]
    fn smooth_terms(&self, delta: f64, il: f64, ia: f64, gamma_eff2: f64) -> (f64, f64) {
        let delta2 = delta * delta;
        let f = 0.5 * (1.0 + self.tau_max_h * il);
        (delta2 * 0.25 + f * (delta2 * il * il + gamma_eff2 * (ia * ia)), delta2 * 0.5)
    }

    /// A table's part of the bound: it may hide a feature between probes farther apart than
    /// its narrowest interval; closer than that, the mean of P on the circle of radius
    /// `gamma_max` around the specular normal measures its curvature (kinks included).
    #[inline(never)]
    fn table_curvature(&self, r: &Refracted, p0: f64, gamma_max: f64, width: f64) -> f64 {
        if gamma_max >= 0.5 * width {
            return f64::INFINITY;
        }
        let (c0, s0) = (r.cos_beta, (1.0 - r.cos_beta * r.cos_beta).max(0.0).sqrt());
        let (sg, cg) = gamma_max.sin_cos();
        let p = |c: f64| self.tables.p(c);
        let circle = 0.25 * (p(c0 * cg - s0 * sg) + p(c0 * cg + s0 * sg) + 2.0 * p(c0 * cg));
        if p0 > 0.0 {
            (circle - p0).abs() / p0
        } else if circle > 0.0 {
            f64::INFINITY
        } else {
            0.0
        }
    }

    /// `Pr` and the mean over the light disc by quadrature (`docs/MODEL.md` section 10), given the
    /// refracted centre of the disc `r`; `None` when no part of the disc can make a sparkle.
    /// The quadrature runs over the smaller of two domains: the disc, or, when the density of
    /// flake normals is narrower than the disc's image, the flake normals where it is not zero.
    pub(super) fn disc_integral(&self, r: &Refracted, to_light: DVec3, delta: f64) -> Option<DiscIntegral> {
        let eta2 = self.eta * self.eta;
        let (pv, sv) = fresnel_terms(r.cos_theta_v, r.cos_theta_vp, self.eta);
        let view = self.view_path(r.cos_theta_vp, 1.0 - pv / (sv * sv));
        let gamma = delta * (r.cos_theta_l / (4.0 * eta2 * r.cos_theta_lp * r.cos_alpha)).sqrt();
        let Sums { pr, mean, inv_cos_lp } = if self.tables.beta_max() < 0.5 * gamma {
            self.over_flake_normals(r, to_light, delta, &view)
        } else {
            self.over_disc(r, to_light, delta, &view)
        };
        if !(pr > 0.0) {
            return None;
        }
        let e_perp = PI * delta.sin().powi(2);
        Some(DiscIntegral { pr, mean: mean.map(|m| m / e_perp), inv_cos_lp: inv_cos_lp / pr })
    }

    /// The integrals over the light disc, by the rule its geometry needs.
    /// - As many radial nodes as the admissible set has features of `P` across it: by the
    ///   image's longer half-axis at the disc's highest point. The mean radius at the centre
    ///   (which the rule went by before) is far too small for a lamp near the horizon, whose
    ///   image is a thin ellipse, and the rule came out too coarse: errors of tens of percent
    ///   on a 6-degree lamp at grazing light.
    /// - Where the horizon cuts the disc, the integrand ends along a line across it, which a
    ///   polar rule does not see (errors of 1 % at 6 x 12 nodes): the disc is integrated by
    ///   chords parallel to the horizon, from the horizon up: 8 x 4 nodes are within 2.1e-6 of
    ///   the fine rule (6 x 4 are 1.5e-4 off).
    /// - Where `P` is smooth over the image (its half-axis under half of `P`'s width), the
    ///   integrand is smooth over the disc, and a rule of degree 7 in 16 points is within 2.5e-6
    ///   of the fine rule; Radon's rule of degree 5 in 7 points is within 1.1e-5 where the
    ///   disc's radius is also below a fifth of the light's elevation, so that the smooth
    ///   factors vary little over it: a sunlit terminator is mostly such cells.
    fn over_disc(&self, r: &Refracted, to_light: DVec3, delta: f64, view: &ViewPath) -> Sums {
        let image = self.disc_image_over_width(r, delta);
        let order = match image {
            x if x < 0.5 => 0,
            x if x < 2.0 => 1,
            x if x < 4.0 => 2,
            _ => 3,
        };
        // The sine of the centre's elevation.
        let elevation = r.cos_theta_l;
        let rules = &self.disc_rules;
        let rule = if order > 0 {
            &rules.polar[order - 1]
        } else if elevation < delta.sin() {
            return self.over_disc_chords(r, to_light, delta, &rules.chords, view);
        } else if delta < 0.2 * elevation {
            &rules.smooth.1
        } else {
            &rules.smooth.0
        };
        self.over_disc_polar(r, to_light, delta, rule, view)
    }

    /// The admissible set's largest distance from the specular flake normal ([`Model::disc_image`]'s
    /// `gamma_max`), taken at the disc's highest point, against `P`'s width: it sets the rule's
    /// order.
    fn disc_image_over_width(&self, r: &Refracted, delta: f64) -> f64 {
        let width = match self.tables.feature() {
            Feature::Gaussian(w) | Feature::Table(w) => w,
        };
        let cos_top = (r.cos_theta_l.min(1.0).acos() - delta).max(0.0).cos();
        let cos_top_p = (1.0 - (1.0 - cos_top * cos_top) * self.inv_eta * self.inv_eta).max(0.0).sqrt();
        self.disc_image(cos_top, delta, 1.0 / cos_top_p, 1.0 / r.cos_alpha).0 / width
    }

    /// The disc by a cubature rule of the unit disc, mapped onto the cap by `1 - cos rho`.
    fn over_disc_polar(&self, r: &Refracted, to_light: DVec3, delta: f64, rule: &DiscRule, view: &ViewPath) -> Sums {
        // dOmega = d(1 - cos rho) d phi: the cap's solid angle times the map's area fraction.
        let one_minus_cos = 2.0 * (0.5 * delta).sin().powi(2);
        let solid_angle = 2.0 * PI * one_minus_cos;
        let (t1, t2) = to_light.any_orthonormal_pair();
        let mut sums = Sums::default();
        for &(u, sp, cp, w) in &rule.points {
            let cos_rho = 1.0 - u * one_minus_cos;
            let sin_rho = (1.0 - cos_rho * cos_rho).max(0.0).sqrt();
            let l = to_light * cos_rho + (t1 * cp + t2 * sp) * sin_rho;
            self.add_light(&mut sums, r, l, w * solid_angle, view);
        }
        sums
    }

    /// The disc by chords parallel to the paint's horizon: Gauss-Legendre across the chords in
    /// `psi` (`a = sin Delta sin psi` towards the normal, from the horizon or the disc's edge,
    /// whichever is higher), and along each chord.
    fn over_disc_chords(
        &self,
        r: &Refracted,
        to_light: DVec3,
        delta: f64,
        (across, along): &(Rule, Rule),
        view: &ViewPath,
    ) -> Sums {
        let n = r.normal;
        let cos_c = n.dot(to_light);
        let up = n - to_light * cos_c;
        let e1 = up.try_normalize().unwrap_or_else(|| to_light.any_orthonormal_vector());
        let e2 = to_light.cross(e1);
        let s = delta.sin();
        // At b = 0 the horizon is at a = -cos_c; elsewhere on the chord it is higher, and the
        // nodes below it are skipped.
        let a_lo = (-cos_c).max(-s);
        let psi_lo = (a_lo / s).clamp(-1.0, 1.0).asin();
        let span = 0.5 * PI - psi_lo;
        let mut sums = Sums::default();
        for (&u, &wu) in across.nodes.iter().zip(&across.weights) {
            let psi = psi_lo + u * span;
            let (sp, cp) = psi.sin_cos();
            let (a, half) = (s * sp, s * cp);
            for (&t, &wt) in along.nodes.iter().zip(&along.weights) {
                let b = half * (2.0 * t - 1.0);
                let c2 = 1.0 - a * a - b * b;
                let c = c2.max(0.0).sqrt();
                let l = to_light * c + e1 * a + e2 * b;
                let w = wu * span * wt * 2.0 * half * half / c;
                self.add_light(&mut sums, r, l, w, view);
            }
        }
        sums
    }

    /// Adds the light direction `l` of the disc, of solid angle `w`, to the sums.
    #[inline(always)]
    fn add_light(&self, sums: &mut Sums, r: &Refracted, l: DVec3, w: f64, view: &ViewPath) {
        let n = r.normal;
        let (vv, cvp) = (r.view_in, r.cos_theta_vp);
        let eta2 = self.eta * self.eta;
        let cl = n.dot(l);
        if !(cl > 0.0) {
            return;
        }
        let Some((vl, clp)) = refract(l, n, cl, self.inv_eta) else { return };
        let h = vl + vv;
        let inv_len = 1.0 / h.length();
        let (cb, ca) = (h.dot(n) * inv_len, vv.dot(h) * inv_len);
        let p = self.tables.p(cb);
        if !(p > 0.0 && ca > 0.0) {
            return;
        }
        let wp = w * p * cl / (8.0 * PI * eta2 * clp * ca);
        self.add_path(sums, wp, (cl, clp, ca), view, |transmission| {
            w * self.ds_per_m * p * transmission * cl / (8.0 * PI * eta2 * cvp * clp)
        });
    }

    /// [`Model::over_disc`] as an integral over flake normals, within `beta_max` of the paint
    /// normal, each tested against the disc exactly.
    fn over_flake_normals(&self, r: &Refracted, to_light: DVec3, delta: f64, view: &ViewPath) -> Sums {
        let n = r.normal;
        let (vv, cvp) = (r.view_in, r.cos_theta_vp);
        let rule = &self.disc_rules.flake_normals;
        let one_minus_cos = 1.0 - self.tables.beta_max().cos();
        let (t1, t2) = n.any_orthonormal_pair();
        let d_phi = 2.0 * PI / rule.azimuths.len() as f64;
        let cos_delta = delta.cos();
        let mut sums = Sums::default();
        for (&u, &w) in rule.nodes.iter().zip(&rule.weights) {
            let cos_beta = 1.0 - u * one_minus_cos;
            let sin_beta = (1.0 - cos_beta * cos_beta).max(0.0).sqrt();
            let p = self.tables.p(cos_beta);
            if !(p > 0.0) {
                continue;
            }
            // dOmega / (2 pi) of the node, times P.
            let wp = w * one_minus_cos * d_phi * p / (2.0 * PI);
            for &(sp, cp) in &rule.azimuths {
                let m = n * cos_beta + (t1 * cp + t2 * sp) * sin_beta;
                let Some((out, clp, cl)) = mirrored_light(self.eta, m, vv, n) else { continue };
                if out.dot(to_light) < cos_delta {
                    continue;
                }
                let ca = m.dot(vv);
                self.add_path(&mut sums, wp, (cl, clp, ca), view, |transmission| {
                    wp * self.ds_per_m * transmission * ca / cvp
                });
            }
        }
        sums
    }

    /// The view's share of the light paths of a cell seen at `cos theta_p`, with `1 - r_eta(theta)`.
    fn view_path(&self, cos_vp: f64, transmission: f64) -> ViewPath {
        let (sv, iv) = (self.tables.sigma(cos_vp), 1.0 / cos_vp);
        ViewPath {
            transmission,
            attenuation: std::array::from_fn(|c| (self.tau_fixed[c] + self.tau_flakes[c] * sv) * iv),
        }
    }

    /// Adds one light path of `Pr` weight `wp` at `(cos theta', cos theta'_p, cos alpha)` to
    /// `sums`; `weight(transmission)` is its share of the mean before the flake's reflectance
    /// and the depth factor.
    #[inline]
    fn add_path(
        &self,
        sums: &mut Sums,
        wp: f64,
        (cl, clp, ca): (f64, f64, f64),
        view: &ViewPath,
        weight: impl FnOnce(f64) -> f64,
    ) {
        sums.pr += wp;
        sums.inv_cos_lp += wp / clp;
        let (pl, sl) = fresnel_terms(cl, clp, self.eta);
        let m = weight((1.0 - pl / (sl * sl)) * view.transmission);
        // T as Model::attenuation_between sums it: the light's part, then the view's.
        let (s_l, il) = (self.tables.sigma(clp), 1.0 / clp);
        let rp = schlick(self.f0, ca);
        let t: [f64; 3] =
            std::array::from_fn(|c| (self.tau_fixed[c] + self.tau_flakes[c] * s_l) * il + view.attenuation[c]);
        let d = per_channel(t, |t| depth_integral(t, self.thickness_m));
        for c in 0..3 {
            sums.mean[c] += m * rp[c] * d[c];
        }
    }

    /// The exact disc test of coherent flakes for one cell, in the local frame `local`.
    pub(super) fn exact_disc(
        &self,
        r: &Refracted,
        to_light: DVec3,
        delta: f64,
        area_m2: f64,
        local: impl Fn(DVec3) -> DVec3,
    ) -> ExactDisc {
        let n = r.normal;
        let (pv, sv) = fresnel_terms(r.cos_theta_v, r.cos_theta_vp, self.eta);
        // The admissible set is the image of the disc: its farthest point from the specular
        // flake normal lies on the image of its boundary. Where the disc is cut, by the horizon
        // or (index below 1) by the critical angle past which light cannot enter, the boundary
        // is the rim inside and the cut's arc across the disc, which the rim outside projects
        // onto along the meridians (to within the disc's width). Light at the cut refracts to
        // a bounded direction (the critical angle inside, or grazing the surface from inside),
        // so the set stays as small as the disc.
        let (t1, t2) = to_light.any_orthonormal_pair();
        let (sd, cd) = delta.sin_cos();
        // Sine of the largest angle from the normal at which light enters, and the refracted
        // ray there: `sin theta' = s_cut / eta` along the tangent.
        let s_cut = self.eta.min(1.0);
        let (s_in, c_in) = (s_cut * self.inv_eta, (1.0 - (s_cut * self.inv_eta).powi(2)).max(0.0).sqrt());
        // The farthest image is the one of least cosine to the specular flake normal (one
        // `acos` for the rim, not one a point).
        let mut cos_reach: f64 = 1.0;
        for &(sp, cp) in rim() {
            let l = to_light * cd + (t1 * cp + t2 * sp) * sd;
            let cl = n.dot(l);
            let image = match (cl > 0.0).then(|| refract(l, n, cl, self.inv_eta)).flatten() {
                Some((vl, _)) => Some(vl),
                None => (l - n * cl).try_normalize().map(|t| t * s_in + n * c_in),
            };
            match image {
                Some(vl) => cos_reach = cos_reach.min((vl + r.view_in).normalize().dot(r.flake_normal)),
                None => {
                    cos_reach = 0.0;
                    break;
                }
            }
        }
        let reach = cos_reach.clamp(-1.0, 1.0).acos();
        ExactDisc {
            to_light: local(to_light),
            cos_delta: cd,
            view_transmission: 1.0 - pv / (sv * sv),
            scale: 1.0 / (PI * sd * sd * area_m2 * r.cos_theta_vp),
            // The rim is sampled: a margin for the arcs between its points.
            reach: reach * 1.1 + 1e-9,
        }
    }
}

impl ExactDisc {
    /// Whether a flake of normal `m` mirrors the view `v` (refracted, local frame) into the disc:
    /// `(cos theta'_p, transmission both ways)` of the light direction it mirrors if so.
    #[inline]
    pub(super) fn admits(&self, m: DVec3, v: DVec3, model: &Model) -> Option<(f64, f64)> {
        let (out, clp, cl) = mirrored_light(model.eta, m, v, DVec3::Z)?;
        if out.dot(self.to_light) < self.cos_delta {
            return None;
        }
        let (pl, sl) = fresnel_terms(cl, clp, model.eta);
        Some((clp, (1.0 - pl / (sl * sl)) * self.view_transmission))
    }
}

/// The direction outside the paint that a flake of normal `m` mirrors the refracted view `v`
/// into, with `cos theta'_p` and `cos theta'` of that light path; `None` when the mirrored ray
/// goes down, or cannot leave the binder (total internal reflection). `n` is the paint normal.
#[inline]
fn mirrored_light(eta: f64, m: DVec3, v: DVec3, n: DVec3) -> Option<(DVec3, f64, f64)> {
    let mv = m.dot(v);
    let inside = m * (2.0 * mv) - v;
    let clp = inside.dot(n);
    if !(mv > 0.0 && clp > 0.0) {
        return None;
    }
    let sin2_out = eta * eta * (1.0 - clp * clp);
    if sin2_out >= 1.0 {
        return None;
    }
    let cl = (1.0 - sin2_out).sqrt();
    Some(((inside - n * clp) * eta + n * cl, clp, cl))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paint::{self, Orientation};
    use crate::sparkle::{Cell, CellGeometry, Settings};

    /// How far eq. (4)'s cell `a` misses the exact cell `b`: the largest relative error of the
    /// count and of each channel's mean.
    fn largest_miss(a: &Cell, b: &Cell) -> f64 {
        let rel = |x: f64, y: f64| (x / y - 1.0).abs();
        (0..3).map(|c| rel(a.mean()[c], b.mean()[c])).fold(rel(a.expected_count, b.expected_count), f64::max)
    }

    /// Wherever the bound lets eq. (4) stand, eq. (4) is within the tolerance of the exact
    /// integral, in count and in every channel's mean: over random geometries, light sizes,
    /// spreads and paints (thick coloured binders, eta below 1).
    #[test]
    fn the_small_light_bound_holds_wherever_it_keeps_eq_4() {
        let tol = 1e-3;
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut uniform = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut kept, mut checked) = (0, 0);
        // Models for each paint variant, built once: (cheap, exact).
        let mut models = std::collections::HashMap::new();
        for i in 0..20_000 {
            let variant = (i % 4, (i / 4) % 5, i % 7 == 0, i % 5 == 0);
            let sigma_deg: f64 = [0.1, 0.3, 1.0, 3.0, 13.0][variant.1];
            let (cheap, exact) = models.entry(variant).or_insert_with(|| {
                let mut p = paint::preset(["silver", "gold", "pearl", "fine-silver"][variant.0]).unwrap();
                p.orientation = Orientation::Gaussian { sigma_rad: sigma_deg.to_radians() };
                if variant.2 {
                    p.ior = 0.7;
                }
                if variant.3 {
                    p.absorption_per_m = [3e4, 6e4, 1.2e5];
                }
                let model = |tol: f64| Model::new(&p, Settings { finite_light_tolerance: tol, ..Settings::default() });
                (model(f64::MAX).unwrap(), model(0.0).unwrap())
            });
            let angle = |max_deg: f64, u: f64| (max_deg * u).to_radians();
            // A third of the lights within 10 degrees of the horizon, where the bound bends.
            let tl = if i % 3 == 0 { angle(10.0, uniform()) + 80f64.to_radians() } else { angle(88.0, uniform()) };
            let (tl, pl) = (tl.min(89.95f64.to_radians()), angle(360.0, uniform()));
            let light = DVec3::new(tl.sin() * pl.cos(), tl.sin() * pl.sin(), tl.cos());
            // The view near the mirror direction, within a few spreads, so that P matters.
            let off = angle(4.0 * sigma_deg, uniform());
            let (tv, pv) = ((tl + off * (uniform() - 0.5)).clamp(0.0, 1.55), pl + PI + off * (uniform() - 0.5));
            let view = DVec3::new(tv.sin() * pv.cos(), tv.sin() * pv.sin(), tv.cos());
            let delta = (0.05 + 20.0 * uniform().powi(3)).to_radians();
            let g = CellGeometry {
                normal: DVec3::Z,
                to_light: light,
                to_view: view,
                light_radius: delta,
                area_m2: 1.0,
                double_sided: false,
            };
            let Some(r) = cheap.refract(g.normal, g.to_light, g.to_view, false) else { continue };
            let p0 = cheap.tables.p(r.cos_beta);
            // Cells whose mean is negligible against the paint's peak do not carry the bound.
            if p0 < 1e-6 * cheap.tables.p(1.0) {
                continue;
            }
            let sun_on_broad_flakes = delta < 0.3f64.to_radians() && sigma_deg >= 3.0 && tl < 1.2;
            checked += usize::from(sun_on_broad_flakes);
            if cheap.small_light_error(&r, delta, p0) > tol {
                continue;
            }
            kept += usize::from(sun_on_broad_flakes);
            let (Some(a), Some(b)) = (cheap.cell(&g), exact.cell(&g)) else { continue };
            let worst = largest_miss(&a, &b);
            assert!(worst <= tol, "case {i}: {g:?} variant {variant:?}: eq. (4) off by {worst}");
        }
        // And it is not needlessly strict: the sun on ordinary flakes keeps the cheap path.
        assert!(kept * 10 >= checked * 9, "the sun on broad flakes keeps eq. (4) in only {kept} of {checked} cases");
    }

    /// The rules the disc integral picks for a disc on which `P` is smooth (the sun, lamps of a
    /// few degrees) are within a quarter of the default finite-light tolerance of a fine rule
    /// (96 x 48 chords), in `Pr`, each channel's mean and the light's mean path, wherever the
    /// light stands: the horizon cutting the disc included. A polar rule there is off by 1 %.
    #[test]
    fn the_disc_rules_agree_with_a_fine_rule() {
        let fine = (Rule::new(96), Rule::new(48));
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut models = std::collections::HashMap::new();
        let (mut checked, mut cut, mut worst) = (0, 0, 0.0f64);
        for i in 0..20_000 {
            let variant = (i % 4, (i / 4) % 4, i % 3 == 0);
            let sigma_deg = [0.5, 1.0, 3.0, 13.0][variant.1];
            let m = models.entry(variant).or_insert_with(|| {
                let mut p = paint::preset(["silver", "gold", "pearl", "fine-silver"][variant.0]).unwrap();
                p.orientation = Orientation::Gaussian { sigma_rad: f64::to_radians(sigma_deg) };
                if variant.2 {
                    p.ior = 1.35;
                }
                Model::new(&p, Settings::default()).unwrap()
            });
            let angle = |max_deg: f64, u: f64| (max_deg * u).to_radians();
            // Half of the lights within 8 degrees of the horizon.
            let tl = if i % 2 == 0 { angle(8.0, uniform()) + 82f64.to_radians() } else { angle(90.0, uniform()) };
            let (tl, pl) = (tl.min(89.99f64.to_radians()), angle(360.0, uniform()));
            let light = DVec3::new(tl.sin() * pl.cos(), tl.sin() * pl.sin(), tl.cos());
            let off = angle(3.0 * sigma_deg, uniform());
            let (tv, pv) = ((tl + off * (uniform() - 0.5)).clamp(0.0, 1.5), pl + PI + off * (uniform() - 0.5));
            let view = DVec3::new(tv.sin() * pv.cos(), tv.sin() * pv.sin(), tv.cos());
            let delta =
                if i % 2 == 0 { 0.2666f64.to_radians() } else { angle(5.0, uniform()).max(0.5f64.to_radians()) };
            let Some(r) = m.refract(DVec3::Z, light, view, false) else { continue };
            let gamma = delta * (r.cos_theta_l / (4.0 * m.eta * m.eta * r.cos_theta_lp * r.cos_alpha)).sqrt();
            if m.disc_image_over_width(&r, delta) >= 0.5 || m.tables.beta_max() < 0.5 * gamma {
                continue;
            }
            let (pv, sv) = fresnel_terms(r.cos_theta_v, r.cos_theta_vp, m.eta);
            let reference =
                m.over_disc_chords(&r, light, delta, &fine, &m.view_path(r.cos_theta_vp, 1.0 - pv / (sv * sv)));
            // Cells whose count is negligible against the paint's peak do not carry the rule.
            if !(reference.pr > 1e-6 * m.tables.p(1.0) * delta * delta) {
                continue;
            }
            let got = m.disc_integral(&r, light, delta).expect("a disc that the fine rule sees");
            let e_perp = PI * delta.sin().powi(2);
            let rel = |x: f64, y: f64| (x / y - 1.0).abs();
            let error = (0..3)
                .map(|c| rel(got.mean[c] * e_perp, reference.mean[c]))
                .fold(rel(got.pr, reference.pr), f64::max)
                .max(rel(got.inv_cos_lp, reference.inv_cos_lp / reference.pr));
            assert!(
                error <= 2.5e-4,
                "case {i}: light {light} view {view} delta {delta} variant {variant:?}: off by {error}"
            );
            worst = worst.max(error);
            checked += 1;
            cut += usize::from(light.z < delta.sin());
        }
        assert!(checked > 5_000 && cut > 300, "{checked} discs checked, {cut} of them cut by the horizon");
        eprintln!("{checked} discs ({cut} cut by the horizon): worst relative error {worst:.2e}");
    }

    /// The exact disc test's reach (coherent flakes plan the grid cells within it) contains
    /// every flake normal that mirrors a point of the disc into the view, and stays within
    /// twice the farthest of them where the horizon, or below index 1 the critical angle, cuts
    /// the disc: light at the cut refracts to a bounded direction, so the set is as small as
    /// the disc (the hemisphere's reach there made a texel near the terminator plan a million
    /// grid cells).
    #[test]
    fn the_reach_contains_the_disc_image_and_is_tight_where_the_horizon_cuts_it() {
        let model = |ior: f64| {
            Model::new(&paint::Paint { ior, ..paint::preset("silver").unwrap() }, Settings::default()).unwrap()
        };
        let mut cut = 0;
        for ior in [0.8, 0.95, 1.2, 1.5, 2.0] {
            let m = model(ior);
            // Light enters up to the horizon, or below index 1 up to the critical angle.
            let edge = if ior < 1.0 { f64::asin(ior) } else { PI / 2.0 };
            for delta_deg in [0.267, 2.0, 8.0] {
                let delta = f64::to_radians(delta_deg);
                for (k, elevation) in [0.1, 0.5, 0.9, 1.5, 3.0].into_iter().enumerate() {
                    let (e, az) = (PI / 2.0 - edge + elevation * delta, k as f64 * 1.3);
                    let to_light = DVec3::new(e.cos() * az.cos(), e.cos() * az.sin(), e.sin());
                    let view = DVec3::new(-0.5 * az.cos(), -0.5 * az.sin() + 0.2, 0.8).normalize();
                    let Some(r) = m.refract(DVec3::Z, to_light, view, false) else { continue };
                    let disc = m.exact_disc(&r, to_light, delta, 1.0, |d| d);
                    let (t1, t2) = to_light.any_orthonormal_pair();
                    let mut farthest = 0.0f64;
                    for i in 0..20_000 {
                        let (u, w) = ((i as f64 + 0.5) / 20_000.0, (i as f64 * 0.618_033_988_75).fract());
                        let (a, phi) = (delta * u.sqrt(), 2.0 * PI * w);
                        let l = to_light * a.cos() + (t1 * phi.cos() + t2 * phi.sin()) * a.sin();
                        let Some((vl, _)) = (l.z > 0.0).then(|| refract(l, DVec3::Z, l.z, m.inv_eta)).flatten() else {
                            continue;
                        };
                        let flake = (vl + r.view_in).normalize();
                        if disc.admits(flake, r.view_in, &m).is_none() {
                            // Past the critical angle on the way out (index below 1): no path.
                            assert!(ior < 1.0, "index {ior}: {l} is on the disc");
                            continue;
                        }
                        let angle = flake.dot(r.flake_normal).clamp(-1.0, 1.0).acos();
                        assert!(
                            angle <= disc.reach,
                            "index {ior}, disc {delta_deg} deg at {elevation} radii: {angle} past the reach {}",
                            disc.reach
                        );
                        farthest = farthest.max(angle);
                    }
                    cut += usize::from(elevation < 1.0);
                    assert!(
                        disc.reach <= 2.0 * farthest + 1e-6,
                        "index {ior}, disc {delta_deg} deg at {elevation} radii: reach {} against {farthest}",
                        disc.reach
                    );
                }
            }
        }
        assert!(cut >= 20, "only {cut} discs cut by the horizon");
    }

    /// The horizon's term of the bound is not needlessly strict: under the sun, on the default
    /// paint, light and view, over normals all round a sphere, the cells sent to the disc
    /// integral are at most 2.5 times those where eq. (4) truly misses the tolerance (2.1 here;
    /// with the attenuation in the horizon's term, as the bound had it before, 3.1), and eq. (4)
    /// stays within the tolerance everywhere else.
    #[test]
    fn the_horizon_term_sends_few_cells_to_the_disc_needlessly() {
        let tol = Settings::default().finite_light_tolerance;
        let p = paint::preset("silver").unwrap();
        let model = |tol: f64| Model::new(&p, Settings { finite_light_tolerance: tol, ..Settings::default() }).unwrap();
        let (bound, cheap, exact) = (model(tol), model(f64::MAX), model(0.0));
        let (to_light, to_view) = (DVec3::new(0.35, 0.45, 1.0).normalize(), DVec3::new(-0.3, 0.05, 1.0).normalize());
        let delta = crate::sparkle::AngularRadius::SUN_DEG.to_radians();
        let n = 400_000;
        let (mut sent, mut needed) = (0, 0);
        for i in 0..n {
            // A Fibonacci sphere: normals of even density.
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let (s, phi) = ((1.0 - z * z).sqrt(), i as f64 * 2.399_963_229_728_653);
            let normal = DVec3::new(s * phi.cos(), s * phi.sin(), z);
            let g = CellGeometry { normal, to_light, to_view, light_radius: delta, area_m2: 1e-6, double_sided: false };
            let Some(r) = bound.refract(normal, to_light, to_view, false) else { continue };
            let (Some(a), Some(b)) = (cheap.cell(&g), exact.cell(&g)) else { continue };
            let off = largest_miss(&a, &b);
            let to_disc = bound.small_light_error(&r, delta, bound.tables.p(r.cos_beta)) > tol;
            assert!(to_disc || off <= tol, "normal {normal}: eq. (4) kept, off by {off}");
            sent += usize::from(to_disc);
            needed += usize::from(off > tol);
        }
        assert!(needed > 1000, "only {needed} cells need the disc: the test sees no horizon");
        assert!(sent as f64 <= 2.5 * needed as f64, "{sent} cells sent to the disc integral where {needed} need it");
    }
}
