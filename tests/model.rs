//! The identities of docs/MODEL.md section 7, checked by Monte Carlo over many cells of one geometry
//! against an independent implementation of the analytic flake BRDF written with angles (Snell's
//! law on polar angles) rather than the model's vector code.

use glam::DVec3;
use sparklebake::paint::{self, Orientation, Paint};
use sparklebake::sparkle::{AngularRadius, CellGeometry, DepthModel, Model, Settings, stream_key};

mod common;
use common::{SUN, dir, f_reference};

struct Mc {
    mean: [f64; 3],
    /// Sample standard error of the mean.
    se: [f64; 3],
    count: f64,
    counts: Vec<u64>,
}

/// Samples `m` cells of one geometry with per-cell streams `(seed, 0, i)`.
fn monte_carlo(model: &Model, g: &CellGeometry, m: u64, seed: u64) -> Mc {
    let cell = model.cell(g).expect("a sparkling geometry");
    let (mut s1, mut s2, mut n) = ([0.0; 3], [0.0; 3], 0.0);
    let mut counts = vec![0u64; 64];
    for i in 0..m {
        let s = model.sample(&cell, stream_key(seed, 0, i));
        for c in 0..3 {
            assert!(s.luminance[c].is_finite() && s.luminance[c] >= 0.0);
            s1[c] += s.luminance[c];
            s2[c] += s.luminance[c] * s.luminance[c];
        }
        n += s.count;
        counts[(s.count as usize).min(63)] += 1;
    }
    let mf = m as f64;
    let mean = s1.map(|x| x / mf);
    let se = std::array::from_fn(|c| ((s2[c] / mf - mean[c] * mean[c]).max(0.0) / (mf - 1.0)).sqrt());
    Mc { mean, se, count: n / mf, counts }
}

/// A cell area giving `<N>` = `target` at geometry `g`.
fn area_for(model: &Model, g: &CellGeometry, target: f64) -> f64 {
    let unit = model.cell(&CellGeometry { area_m2: 1.0, ..*g }).unwrap().expected_count;
    target / unit
}

fn geometry(l: (f64, f64), v: (f64, f64)) -> CellGeometry {
    CellGeometry {
        normal: DVec3::Y,
        to_light: dir(l.0, l.1),
        to_view: dir(v.0, v.1),
        light_radius: SUN.to_radians(),
        area_m2: 1.0,
        double_sided: false,
    }
}

/// Checks the identity at one geometry: the map mean equals `f cos theta'` within 4 standard
/// errors, the analytic mean written per cell equals the reference, and the mean count is `<N>`.
fn check_identity(paint: &Paint, settings: Settings, l: (f64, f64), v: (f64, f64), target_n: f64, m: u64) {
    // The identity is that of the small-light limit, eq. (4), which grazing geometries would
    // otherwise leave for the exact disc integral (tests/finite_lights.rs checks that one).
    let settings = Settings { finite_light_tolerance: f64::MAX, ..settings };
    let model = Model::new(paint, settings).unwrap();
    let mut g = geometry(l, v);
    g.area_m2 = area_for(&model, &g, target_n);
    let f = f_reference(paint, &model, l, v).unwrap();
    let cos_l = l.0.to_radians().cos();
    let cell = model.cell(&g).unwrap();
    let mc = monte_carlo(&model, &g, m, 11);
    for c in 0..3 {
        let want = f[c] * cos_l;
        assert!(want > 0.0);
        // The per-cell analytic mean is exact up to the table's interpolation error.
        assert!((cell.mean()[c] / want - 1.0).abs() < 1e-4, "analytic mean {} vs reference {want}", cell.mean()[c]);
        let z = (mc.mean[c] - want) / mc.se[c];
        assert!(
            z.abs() < 4.0,
            "{} light {l:?} view {v:?} channel {c}: mean {} vs {want} ({z:.2} se)",
            paint.name,
            mc.mean[c]
        );
    }
    let var_n = if target_n < settings.bernoulli_below { target_n * (1.0 - target_n) } else { target_n };
    let z = (mc.count - cell.expected_count) / (var_n / m as f64).sqrt();
    assert!(z.abs() < 4.0, "mean count {} vs {} ({z:.2} se)", mc.count, cell.expected_count);
}

const M: u64 = 1_000_000;

#[test]
fn identity_at_normal_incidence() {
    // Light straight above; the viewer 8 degrees off, still inside the 10 degree flake spread.
    check_identity(&paint::preset("silver").unwrap(), Settings::default(), (0.0, 0.0), (8.0, 180.0), 1.0, M);
}

#[test]
fn identity_at_60_degree_light() {
    check_identity(&paint::preset("silver").unwrap(), Settings::default(), (60.0, 0.0), (50.0, 170.0), 1.0, M);
}

#[test]
fn identity_at_85_degree_light() {
    check_identity(&paint::preset("silver").unwrap(), Settings::default(), (85.0, 10.0), (80.0, 180.0), 1.0, M);
}

#[test]
fn identity_at_89_degree_view() {
    check_identity(&paint::preset("silver").unwrap(), Settings::default(), (70.0, 0.0), (89.0, 175.0), 1.0, M);
}

#[test]
fn identity_without_interface() {
    let mut p = paint::preset("silver").unwrap();
    p.ior = 1.0;
    check_identity(&p, Settings::default(), (30.0, 0.0), (35.0, 180.0), 1.0, M);
}

#[test]
fn identity_below_total_internal_reflection() {
    let mut p = paint::preset("silver").unwrap();
    p.ior = 0.7;
    // asin(0.7) = 44.4 degrees: below it rays enter, and the identity holds there ...
    check_identity(&p, Settings::default(), (30.0, 0.0), (40.0, 180.0), 1.0, M);
    // ... above it the light is totally reflected: no sparkle and no mean.
    let model = Model::new(&p, Settings::default()).unwrap();
    assert!(model.cell(&geometry((50.0, 0.0), (30.0, 180.0))).is_none());
    assert!(f_reference(&p, &model, (50.0, 0.0), (30.0, 180.0)).is_none());
}

#[test]
fn identity_in_the_bernoulli_regime() {
    check_identity(&paint::preset("silver").unwrap(), Settings::default(), (40.0, 0.0), (40.0, 180.0), 0.05, 4 * M);
}

#[test]
fn identity_in_the_central_limit_regime() {
    let s = Settings { normal_above: 50.0, ..Settings::default() };
    check_identity(&paint::preset("silver").unwrap(), s, (40.0, 0.0), (40.0, 180.0), 200.0, 200_000);
}

/// The central-limit draw is clamped at zero; at the lowest threshold allowed (1), and with a
/// strongly attenuating binder that makes one sparkle's energy spread widely, the map mean
/// stays unbiased, because cells whose normal would reach below zero are drawn one by one.
#[test]
fn central_limit_is_unbiased_at_every_allowed_threshold() {
    let s = Settings { normal_above: 1.0, depth_cutoff: 0.0, ..Settings::default() };
    let mut thick = paint::preset("gold").unwrap();
    thick.absorption_per_m = [2e5, 6e5, 1.2e6];
    for (p, n) in [(paint::preset("silver").unwrap(), 1.5), (paint::preset("silver").unwrap(), 6.0), (thick, 40.0)] {
        check_identity(&p, s, (40.0, 0.0), (40.0, 180.0), n, 400_000);
    }
}

#[test]
fn depth_attenuation_with_coloured_binder_in_both_models() {
    // Strong, colour-dependent attenuation (T H from about 0.5 to 6): the exp(-T z) depth factor
    // and the T_min scheme of section 4 carry the whole difference between channels.
    let mut p = paint::preset("gold").unwrap();
    p.absorption_per_m = [2e4, 6e4, 1.2e5];
    p.transmittance = [0.5, 0.2, 0.0];
    for depth_model in [DepthModel::Masking, DepthModel::NoMasking] {
        let s = Settings { depth_model, depth_cutoff: 0.0, ..Settings::default() };
        check_identity(&p, s, (45.0, 0.0), (45.0, 180.0), 2.0, M);
    }
}

#[test]
fn pearl_with_scattering_and_user_orientation_table() {
    let mut p = paint::preset("pearl").unwrap();
    p.orientation = Orientation::Table {
        beta_rad: [0.0f64, 5.0, 12.0, 20.0].map(f64::to_radians).to_vec(),
        density: vec![1.0, 0.8, 0.2, 0.0],
    };
    check_identity(&p, Settings::default(), (20.0, 30.0), (25.0, 200.0), 1.5, M);
}

/// Chi-square of the per-cell counts against Poisson(<N>) (or Bernoulli), pooled bins with
/// expectation below 5, failing past the statistic's mean plus 4 standard deviations.
#[test]
fn count_per_cell_is_poisson_and_bernoulli_below_the_threshold() {
    let p = paint::preset("silver").unwrap();
    let model = Model::new(&p, Settings::default()).unwrap();
    let mut g = geometry((30.0, 0.0), (30.0, 180.0));
    for target in [0.05, 0.5, 2.5, 7.0] {
        g.area_m2 = area_for(&model, &g, target);
        let m = 400_000u64;
        let mc = monte_carlo(&model, &g, m, 5);
        let lambda = model.cell(&g).unwrap().expected_count;
        let pmf: Vec<f64> = if lambda < 0.1 {
            assert_eq!(mc.counts[2..].iter().sum::<u64>(), 0, "bernoulli regime drew 2 or more");
            vec![1.0 - lambda, lambda]
        } else {
            let mut p = vec![(-lambda).exp()];
            for k in 1..64 {
                p.push(p[k - 1] * lambda / k as f64);
            }
            p
        };
        let (mut chi2, mut bins, mut obs, mut exp) = (0.0, 0usize, 0.0, 0.0);
        for k in 0..pmf.len() {
            obs += mc.counts[k] as f64;
            exp += pmf[k] * m as f64;
            if exp >= 5.0 {
                chi2 += (obs - exp) * (obs - exp) / exp;
                bins += 1;
                obs = 0.0;
                exp = 0.0;
            }
        }
        let dof = (bins - 1) as f64;
        assert!(dof >= 1.0);
        assert!(chi2 < dof + 4.0 * (2.0 * dof).sqrt(), "<N> {lambda}: chi2 {chi2} on {dof} dof");
    }
}

#[test]
fn brdf_is_symmetric_in_light_and_view() {
    for name in paint::PRESETS {
        let p = paint::preset(name).unwrap();
        let model = Model::new(&p, Settings::default()).unwrap();
        let sun = AngularRadius::from_deg(SUN, "test").unwrap();
        for (l, v) in [((10.0, 0.0), (20.0, 170.0)), ((60.0, 40.0), (45.0, 200.0)), ((80.0, 0.0), (75.0, 190.0))] {
            let a = model.brdf(DVec3::Y, dir(l.0, l.1), dir(v.0, v.1), sun).f;
            let b = model.brdf(DVec3::Y, dir(v.0, v.1), dir(l.0, l.1), sun).f;
            for c in 0..3 {
                assert!(a[c] > 0.0 && (a[c] / b[c] - 1.0).abs() < 1e-9, "{name}: {a:?} vs {b:?}");
            }
        }
    }
}

#[test]
fn halving_the_light_makes_sparkles_four_times_rarer_and_brighter() {
    let p = paint::preset("silver").unwrap();
    let model = Model::new(&p, Settings::default()).unwrap();
    let g = geometry((30.0, 0.0), (32.0, 180.0));
    let half = CellGeometry { light_radius: g.light_radius / 2.0, ..g };
    let (a, b) = (model.cell(&g).unwrap(), model.cell(&half).unwrap());
    assert!((a.expected_count / b.expected_count - 4.0).abs() < 1e-12);
    for c in 0..3 {
        assert!((b.sparkle_scale[c] / a.sparkle_scale[c] - 4.0).abs() < 1e-12);
        assert!((b.mean()[c] / a.mean()[c] - 1.0).abs() < 1e-12);
    }
}

#[test]
fn zero_light_radius_is_rejected() {
    let e = AngularRadius::from_deg(0.0, "--light-radius-deg").unwrap_err();
    assert!(e.to_string().starts_with("--light-radius-deg: light angular radius 0 rad"), "{e}");
    assert!(AngularRadius::from_deg(-1.0, "x").is_err());
    assert!(AngularRadius::from_deg(f64::NAN, "x").is_err());
}

#[test]
fn cells_give_identical_bits_in_any_order() {
    let p = paint::preset("coarse-silver").unwrap();
    let model = Model::new(&p, Settings::default()).unwrap();
    let mut g = geometry((30.0, 0.0), (30.0, 180.0));
    g.area_m2 = area_for(&model, &g, 3.0);
    let cell = model.cell(&g).unwrap();
    let eval = |i: u64| model.sample(&cell, stream_key(99, 4, i)).luminance.map(f64::to_bits);
    let forward: Vec<_> = (0..5000).map(eval).collect();
    // A fixed permutation (multiplication by a unit modulo 5000) instead of the identity order.
    let mut shuffled = vec![[0u64; 3]; 5000];
    for j in 0..5000u64 {
        let i = (j * 3229) % 5000;
        shuffled[i as usize] = eval(i);
    }
    assert_eq!(forward, shuffled);
    assert!(forward.iter().any(|l| l[0] != 0));
}
