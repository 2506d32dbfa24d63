//! Finite lights against explicit flakes (docs/MODEL.md section 10). The reference draws
//! millions of flake normals from P, mirrors the refracted view ray in each, refracts the
//! mirrored ray out of the binder and counts it when it lands in the light disc; each hit shines
//! with its own Fresnel and attenuation. It shares no geometry code with the model, and so
//! checks the disc quadrature, its Jacobians, the small-light criterion and coherent flakes'
//! exact disc test together. Against it, both flake modes' mean count and map mean agree within
//! 4 standard errors plus 0.2 %, and each map mean equals its own analytic `mean.*`.

use std::f64::consts::PI;

use glam::DVec3;
use rand_core::{RngCore, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use sparklebake::paint::{self, Orientation, Paint};
use sparklebake::sparkle::{CellGeometry, FlakeGrid, Model, Settings, stream_key, truncated_normal_moments};

mod common;
use common::dir;

/// Flake normals drawn per reference, and texels per baked mean.
const DRAWS: u64 = 4_000_000;
const TEXELS: u64 = 1_000_000;

struct Estimate {
    value: f64,
    se: f64,
}

impl Estimate {
    fn of(sum: f64, sum2: f64, n: u64) -> Self {
        let m = sum / n as f64;
        Estimate { value: m, se: ((sum2 / n as f64 - m * m).max(0.0) / (n - 1) as f64).sqrt() }
    }
}

/// Unpolarised Fresnel reflectance from polar angles (not the model's vector form).
fn fresnel(ti: f64, tt: f64, eta: f64) -> f64 {
    if ti < 1e-9 {
        return ((eta - 1.0) / (eta + 1.0)).powi(2);
    }
    let rs = (ti - tt).sin() / (ti + tt).sin();
    let rp = (ti - tt).tan() / (ti + tt).tan();
    0.5 * (rs * rs + rp * rp)
}

/// `<N>` and the map mean (channel 1) of explicit flakes at one cell, masking model, no cut-off.
fn explicit_flakes(paint: &Paint, model: &Model, g: &CellGeometry, seed: u64) -> (Estimate, Estimate) {
    let (n, eta) = (g.normal, paint.ior);
    // Snell's law on polar angles, then the vectors: the view and the light's centre inside.
    let inside = |d: DVec3| {
        let t = n.dot(d).acos();
        let tp = (t.sin() / eta).asin();
        let tangent = (d - n * n.dot(d)).normalize_or_zero();
        (tangent * tp.sin() + n * tp.cos(), t, tp)
    };
    let (v, tv, tvp) = inside(g.to_view);
    let (lc, tl, _) = inside(g.to_light);
    let h0 = (lc + v).normalize();
    let delta = g.light_radius;
    // A cap around the specular flake normal three times the first-order cone; hits must stay
    // well inside it (asserted), so that it holds the whole admissible set.
    // The image's longer half-axis, taken at the disc's highest point, where it is longest:
    // near the horizon the image is a thin ellipse, far longer than its mean radius.
    let t_top = (tl - delta).max(0.0);
    let tp_top = (t_top.sin() / eta).asin();
    let gamma = delta * (t_top.cos() / tp_top.cos()).max(1.0) / (2.0 * eta * h0.dot(v));
    let cap = (3.0 * gamma).min(0.5 * PI);
    let cap_solid_angle = 2.0 * PI * (1.0 - cap.cos());
    let (a, b) = h0.any_orthonormal_pair();
    let tau = |c: usize, s: f64| {
        paint.absorption_per_m[c] + paint.scattering_per_m[c] + paint.ds_per_m * (1.0 - paint.transmittance[c]) * s
    };
    let view_transmission = 1.0 - fresnel(tv, tvp, eta);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut uniform = || (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    let (mut pr, mut pr2, mut l, mut l2, mut widest) = (0.0, 0.0, 0.0, 0.0, 0.0f64);
    for _ in 0..DRAWS {
        let cos_t = 1.0 - uniform() * (1.0 - cap.cos());
        let phi = 2.0 * PI * uniform();
        let m = h0 * cos_t + (a * phi.cos() + b * phi.sin()) * (1.0 - cos_t * cos_t).sqrt();
        let (cos_beta, cos_alpha) = (m.dot(n), m.dot(v));
        if cos_beta <= 0.0 || cos_alpha <= 0.0 {
            continue;
        }
        let mirrored = m * (2.0 * cos_alpha) - v;
        let cos_in = mirrored.dot(n);
        if cos_in <= 0.0 {
            continue;
        }
        let (t_in, s_out) = (cos_in.acos(), eta * (1.0 - cos_in * cos_in).sqrt());
        if s_out >= 1.0 {
            continue;
        }
        let t_out = s_out.asin();
        let tangent = (mirrored - n * cos_in).normalize_or_zero();
        let out = tangent * t_out.sin() + n * t_out.cos();
        if out.dot(g.to_light) < delta.cos() {
            continue;
        }
        widest = widest.max(cos_t.acos());
        let w = cap_solid_angle * model.tables.p_direct(cos_beta) / (2.0 * PI);
        let c = 1;
        let t = tau(c, model.tables.sigma(cos_in)) / cos_in + tau(c, model.tables.sigma(tvp.cos())) / tvp.cos();
        let depth = (1.0 - (-t * paint.thickness_m).exp()) / t;
        let rp = paint.f0[c] + (1.0 - paint.f0[c]) * (1.0 - cos_alpha).powi(5);
        let energy = paint.ds_per_m * rp * (1.0 - fresnel(t_out, t_in, eta)) * view_transmission * cos_alpha * depth
            / (PI * delta.sin().powi(2) * tvp.cos());
        pr += w;
        pr2 += w * w;
        l += w * energy;
        l2 += (w * energy).powi(2);
    }
    assert!(widest < 0.8 * cap, "hits reach {widest} rad of a {cap} rad cap: widen it");
    let pr = Estimate::of(pr, pr2, DRAWS);
    let (mean_area, _) = truncated_normal_moments(paint.flake_area_m2, paint.flake_area_sd_m2);
    let count = paint.ds_per_m / mean_area * g.area_m2 * paint.thickness_m;
    (Estimate { value: pr.value * count, se: pr.se * count }, Estimate::of(l, l2, DRAWS))
}

/// Whether `x` agrees with `want` within 4 combined standard errors plus 0.2 %.
fn agrees(x: &Estimate, want: &Estimate) -> bool {
    (x.value - want.value).abs() <= 4.0 * x.se.hypot(want.se) + 2e-3 * want.value
}

fn check(name: &str, paint: &Paint, g: CellGeometry) {
    check_modes(name, paint, g, &["independent", "coherent"]);
}

fn check_modes(name: &str, paint: &Paint, mut g: CellGeometry, modes: &[&str]) {
    let model = Model::new(paint, Settings { depth_cutoff: 0.0, ..Settings::default() }).unwrap();
    // One sparkle per texel on average: counts are Poisson, far from the central limit.
    g.area_m2 = 1.0;
    g.area_m2 = 1.0 / model.cell(&g).expect("a sparkling geometry").expected_count;
    let (count, mean) = explicit_flakes(paint, &model, &g, 7);
    let cell = model.cell(&g).unwrap();
    let analytic = |value: f64| Estimate { value, se: 0.0 };
    let mut failures = Vec::new();
    if !agrees(&analytic(cell.expected_count), &count) {
        failures.push(format!("<N> {} vs explicit {} ± {}", cell.expected_count, count.value, count.se));
    }
    if !agrees(&analytic(cell.mean()[1]), &mean) {
        failures.push(format!("mean.G {} vs explicit {} ± {}", cell.mean()[1], mean.value, mean.se));
    }
    let grid = FlakeGrid::for_light(g.light_radius, paint.ior);
    let (cc, cone) = model.coherent_cell(&g).unwrap();
    for &mode in modes {
        let (mut n, mut n2, mut l, mut l2) = (0.0, 0.0, 0.0, 0.0);
        for texel in 0..TEXELS {
            let s = if mode == "independent" {
                model.sample(&cell, stream_key(5, 0, texel))
            } else {
                model.sample_coherent(&cc, &cone, grid, g.area_m2, 5, 0, texel).0
            };
            assert!(s.luminance.iter().all(|x| x.is_finite() && *x >= 0.0));
            n += s.count;
            n2 += s.count * s.count;
            l += s.luminance[1];
            l2 += s.luminance[1] * s.luminance[1];
        }
        let (n, l) = (Estimate::of(n, n2, TEXELS), Estimate::of(l, l2, TEXELS));
        if !agrees(&n, &count) {
            failures.push(format!("{mode}: N {} ± {} vs explicit {} ± {}", n.value, n.se, count.value, count.se));
        }
        if !agrees(&l, &mean) {
            failures.push(format!("{mode}: map mean {} ± {} vs explicit {} ± {}", l.value, l.se, mean.value, mean.se));
        }
        if !agrees(&l, &analytic(cell.mean()[1])) {
            failures.push(format!("{mode}: map mean {} ± {} vs its mean.G {}", l.value, l.se, cell.mean()[1]));
        }
    }
    assert!(failures.is_empty(), "{name}:\n  {}", failures.join("\n  "));
}

fn distant(delta_deg: f64, light: (f64, f64), view: (f64, f64)) -> CellGeometry {
    CellGeometry {
        normal: DVec3::Y,
        to_light: dir(light.0, light.1),
        to_view: dir(view.0, view.1),
        light_radius: delta_deg.to_radians(),
        area_m2: 1.0,
        double_sided: false,
    }
}

fn gaussian(sigma_deg: f64) -> Paint {
    let mut p = paint::preset("gold").unwrap();
    p.orientation = Orientation::Gaussian { sigma_rad: sigma_deg.to_radians() };
    p
}

#[test]
fn area_lights_against_explicit_flakes() {
    for delta in [0.267, 2.0, 8.0, 15.0] {
        check(&format!("Delta {delta} deg, sigma 13 deg"), &gaussian(13.0), distant(delta, (30.0, 0.0), (20.0, 180.0)));
    }
}

#[test]
fn narrow_flakes_under_the_sun_against_explicit_flakes() {
    for sigma in [0.1, 0.3, 1.0] {
        let g = distant(0.267, (30.0, 0.0), (30.0 - sigma, 180.0));
        check(&format!("sigma {sigma} deg under the sun"), &gaussian(sigma), g);
    }
}

#[test]
fn lamp_above_a_plane_against_explicit_flakes() {
    // A lamp of 1 cm radius 5 cm above the plane, seen from a point 2 cm aside: the light
    // subtends 10.7 degrees there.
    let (lamp, radius_m, point) = (DVec3::new(0.0, 0.05, 0.0), 0.01, DVec3::new(0.02, 0.0, 0.0));
    let d = lamp - point;
    let g = CellGeometry {
        normal: DVec3::Y,
        to_light: d.normalize(),
        to_view: dir(30.0, 0.0),
        light_radius: (radius_m / d.length()).asin(),
        area_m2: 1.0,
        double_sided: false,
    };
    check("lamp 5 cm above a plane", &paint::preset("silver").unwrap(), g);
}

#[test]
fn lights_cut_by_the_horizon_against_explicit_flakes() {
    // The sun half set (its centre 0.1 degrees up), and a 3-degree lamp 1 degree up: the
    // horizon runs across the disc, and only the part above it lights the flakes. Coherent
    // flakes plan the grid cells of the cut disc's image, which ends where light at the horizon
    // refracts to the critical angle (they planned a quarter sphere a texel before, and a
    // million texels took minutes).
    for (delta, elevation) in [(0.267, 0.1), (3.0, 1.0)] {
        let g = distant(delta, (90.0 - elevation, 0.0), (80.0, 180.0));
        check_modes(
            &format!("Delta {delta} deg, {elevation} deg above the horizon"),
            &gaussian(13.0),
            g,
            &["independent", "coherent"],
        );
    }
}
