//! Coherent sparkles (one flake population per texel for every layer): the identities of
//! docs/MODEL.md section 7 still hold, counts are Poisson with the eq. (5) mean, and nearby layers
//! share their sparkles while distant layers, and independent draws, do not.

use glam::DVec3;
use sparklebake::paint;
use sparklebake::sparkle::{CellGeometry, CoherentPlan, DepthModel, FlakeGrid, Model, Settings, stream_key};

mod common;
use common::dir;

fn geometry(light: DVec3, view: DVec3, delta_deg: f64) -> CellGeometry {
    CellGeometry {
        normal: DVec3::Y,
        to_light: light,
        to_view: view,
        light_radius: delta_deg.to_radians(),
        area_m2: 1.0,
        double_sided: false,
    }
}

/// Mean luminance and counts of `m` texels (ids 0..m) of one geometry in coherent mode.
fn coherent_run(model: &Model, g: &CellGeometry, grid: FlakeGrid, m: u64) -> (Vec<[f64; 3]>, Vec<f64>) {
    let (cell, cone) = model.coherent_cell(g).expect("a sparkling geometry");
    let mut l = Vec::with_capacity(m as usize);
    let mut n = Vec::with_capacity(m as usize);
    for texel in 0..m {
        let (s, clt) = model.sample_coherent(&cell, &cone, grid, g.area_m2, 3, 0, texel);
        assert!(!clt);
        assert!(s.luminance.iter().all(|x| x.is_finite() && *x >= 0.0));
        l.push(s.luminance);
        n.push(s.count);
    }
    (l, n)
}

fn area_for(model: &Model, g: &CellGeometry, target: f64) -> f64 {
    target / model.cell(g).unwrap().expected_count
}

#[test]
fn coherent_mean_is_the_analytic_mean_in_both_depth_models() {
    let mut p = paint::preset("gold").unwrap();
    p.absorption_per_m = [2e4, 5e4, 9e4];
    for (depth_model, (l, v)) in [
        (DepthModel::Masking, ((30.0, 0.0), (35.0, 180.0))),
        (DepthModel::Masking, ((70.0, 20.0), (60.0, 190.0))),
        (DepthModel::NoMasking, ((45.0, 0.0), (40.0, 170.0))),
    ] {
        let model = Model::new(&p, Settings { depth_model, depth_cutoff: 0.0, ..Settings::default() }).unwrap();
        let mut g = geometry(dir(l.0, l.1), dir(v.0, v.1), 0.267);
        g.area_m2 = area_for(&model, &g, 1.5);
        let grid = FlakeGrid::for_light(g.light_radius, p.ior);
        let m = 1_000_000;
        let (lum, counts) = coherent_run(&model, &g, grid, m);
        let cell = model.cell(&g).unwrap();
        for c in 0..3 {
            let mean: f64 = lum.iter().map(|x| x[c]).sum::<f64>() / m as f64;
            let var: f64 = lum.iter().map(|x| (x[c] - mean).powi(2)).sum::<f64>() / (m - 1) as f64;
            let z = (mean - cell.mean()[c]) / (var / m as f64).sqrt();
            assert!(z.abs() < 4.0, "{depth_model:?} {l:?}: channel {c}: {mean} vs {} ({z:.2} se)", cell.mean()[c]);
        }
        // The count is Poisson with the eq. (5)/(6) mean: its mean and its variance agree.
        let mean_n = counts.iter().sum::<f64>() / m as f64;
        let var_n = counts.iter().map(|x| (x - mean_n).powi(2)).sum::<f64>() / (m - 1) as f64;
        let z = (mean_n - cell.expected_count) / (cell.expected_count / m as f64).sqrt();
        assert!(z.abs() < 4.0, "{depth_model:?}: mean count {mean_n} vs {} ({z:.2} se)", cell.expected_count);
        // Var of the sample variance of a Poisson is about (lambda + 2 lambda²) / m.
        let lam = cell.expected_count;
        let z = (var_n - lam) / ((lam + 2.0 * lam * lam) / m as f64).sqrt();
        assert!(z.abs() < 4.0, "count variance {var_n} vs Poisson {lam} ({z:.2} se)");
    }
}

fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum::<f64>();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum::<f64>();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum::<f64>();
    cov / (va * vb).sqrt()
}

#[test]
fn nearby_layers_share_sparkles_and_far_ones_do_not() {
    let p = paint::preset("silver").unwrap();
    let model = Model::new(&p, Settings::default()).unwrap();
    let delta = 0.5;
    let view = dir(30.0, 180.0);
    let base = geometry(dir(30.0, 0.0), view, delta);
    let area = area_for(&model, &base, 2.0);
    let grid = FlakeGrid::for_light(delta.to_radians(), p.ior);
    let m = 200_000u64;
    let counts = |light: DVec3| {
        let g = CellGeometry { to_light: light, area_m2: area, ..base };
        coherent_run(&model, &g, grid, m).1
    };
    let a = counts(dir(30.0, 0.0));
    // 0.1 degree away: well inside the light's 0.5 degree radius.
    let near = counts(dir(30.1, 0.0));
    // 3 degrees away: the cones of flake normals do not overlap.
    let far = counts(dir(33.0, 0.0));
    let (c_near, c_far) = (correlation(&a, &near), correlation(&a, &far));
    let noise = 4.0 / (m as f64).sqrt();
    assert!(c_near > 0.5, "neighbouring layers: correlation {c_near}");
    assert!(c_far.abs() < noise, "distant layers: correlation {c_far}");
    // Independent draws of the same two nearby layers are uncorrelated.
    let independent = |light: DVec3, layer: u64| -> Vec<f64> {
        let g = CellGeometry { to_light: light, area_m2: area, ..base };
        let cell = model.cell(&g).unwrap();
        (0..m).map(|t| model.sample(&cell, stream_key(3, layer, t)).count).collect()
    };
    let c_ind = correlation(&independent(dir(30.0, 0.0), 0), &independent(dir(30.1, 0.0), 1));
    assert!(c_ind.abs() < noise, "independent mode: correlation {c_ind}");
}

#[test]
fn large_expected_counts_fall_back_to_the_central_limit() {
    let p = paint::preset("silver").unwrap();
    let model = Model::new(&p, Settings { normal_above: 100.0, ..Settings::default() }).unwrap();
    let mut g = geometry(dir(30.0, 0.0), dir(30.0, 180.0), 0.267);
    g.area_m2 = area_for(&model, &g, 500.0);
    let (cell, cone) = model.coherent_cell(&g).unwrap();
    let (s, clt) = model.sample_coherent(&cell, &cone, FlakeGrid::for_light(g.light_radius, p.ior), g.area_m2, 1, 0, 0);
    assert!(clt && s.count > 0.0);
}

/// A texel of coherent flakes that the layer's table serves is first tested for darkness
/// without its cell (`Model::coherent_certainly_none`): the grid cells of its cone and their
/// counts, and the normals of the flakes drawn up to the cone's test. Over normals round the
/// highlight and along the terminator (where the cone reaches as far as the light disc's
/// image), every texel it calls dark draws no sparkle by the exact path, and it calls most of
/// them dark.
#[test]
fn a_texel_called_dark_draws_no_sparkle() {
    let (light, view) = (dir(40.0, 0.0), dir(30.0, 180.0));
    let half = (light + view).normalize();
    let radius = 0.267f64.to_radians();
    for name in ["silver", "coarse-silver", "pearl"] {
        let p = paint::preset(name).unwrap();
        let model = Model::new(&p, Settings::default()).unwrap();
        let grid = FlakeGrid::for_light(radius, p.ior);
        let mut plan = CoherentPlan::default();
        let (mut evaluated, mut dark, mut drawn, mut over_disc) = (0u64, 0u64, 0u64, 0u64);
        let (ta, tb) = half.any_orthonormal_pair();
        let (la, lb) = light.any_orthonormal_pair();
        for k in 0..300_000u64 {
            // A golden-angle spiral of normals within 25 degrees of the half vector, and one
            // of normals 80 to 90 degrees from the light.
            let (axis, (a, b), lo, hi) =
                if k % 2 == 0 { (half, (ta, tb), 0.0, 25.0) } else { (light, (la, lb), 80.0, 90.0) };
            let f = (k / 2) as f64 / 150_000.0;
            let polar = (lo + (hi - lo) * f.sqrt()).to_radians();
            let azimuth = (k / 2) as f64 * 2.399_963_229_728_653;
            let normal = axis * polar.cos() + (a * azimuth.cos() + b * azimuth.sin()) * polar.sin();
            let g = CellGeometry {
                normal,
                to_light: light,
                to_view: view,
                light_radius: radius,
                area_m2: 4e-6,
                double_sided: false,
            };
            let Some((cell, cone)) = model.coherent_cell(&g) else { continue };
            let (s, clt) = model.sample_coherent(&cell, &cone, grid, g.area_m2, 9, 0, k);
            assert!(!clt);
            evaluated += 1;
            drawn += u64::from(s.count > 0.0);
            over_disc += u64::from(cell.finite_light);
            if model.coherent_certainly_none(&g, cell.expected_count, grid, 9, k, &mut plan) {
                dark += 1;
                assert!(s.count == 0.0 && s.luminance == [0.0; 3], "{name}: texel {k} called dark draws {s:?}");
            }
        }
        assert!(drawn >= 200 && over_disc >= 1000, "{name}: {drawn} texels sparkle, {over_disc} over the disc");
        assert!(dark * 10 >= evaluated * 7, "{name}: {dark} of {evaluated} texels called dark");
    }
}
