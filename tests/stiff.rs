//! MODEL.md section 9: stiff and extreme cases stay finite, non-negative, and keep the identity
//! of section 7 wherever it is defined.

use glam::DVec3;
use sparklebake::paint::{self, Orientation, Paint};
use sparklebake::sparkle::{CellGeometry, DepthModel, Model, Settings, stream_key};

mod common;
use common::{SUN, dir, f_reference};

/// One case: a paint, a light size, a cell area (or a target `<N>`), and geometries to try.
struct Case {
    name: String,
    paint: Paint,
    settings: Settings,
    light_radius: f64,
    area: Area,
}

enum Area {
    Fixed(f64),
    Count(f64),
}

/// Mirror geometries (flake normal = paint normal) and off-mirror ones, up to 89.99 degrees.
const GEOMETRIES: [((f64, f64), (f64, f64)); 6] = [
    ((0.0, 0.0), (3.0, 180.0)),
    ((45.0, 0.0), (45.0, 180.0)),
    ((89.99, 0.0), (89.99, 180.0)),
    ((89.99, 0.0), (30.0, 180.0)),
    ((20.0, 0.0), (89.99, 170.0)),
    ((60.0, 30.0), (50.0, 250.0)),
];

fn cases() -> Vec<Case> {
    let silver = paint::preset("silver").unwrap();
    let base = |name: &str, paint: Paint| Case {
        name: name.to_string(),
        paint,
        settings: Settings::default(),
        light_radius: SUN.to_radians(),
        area: Area::Count(1.0),
    };
    let mut v = Vec::new();
    for eta in [1.0, 1.0001, 3.0, 0.7] {
        v.push(base(&format!("eta {eta}"), Paint { ior: eta, ..silver.clone() }));
    }
    for th in [1e-12, 1e-6, 1.0, 1e3, 1e6] {
        // T ~ 2k at normal incidence, so k = T H / (2 H) gives about the wanted optical depth.
        let k = th / (2.0 * silver.thickness_m);
        let mut p = Paint { absorption_per_m: [k, 2.0 * k, 0.5 * k], ..silver.clone() };
        if th < 1e-3 {
            p.ds_per_m = th / silver.thickness_m; // flakes themselves add optical depth
        }
        for depth_model in [DepthModel::Masking, DepthModel::NoMasking] {
            let mut c = base(&format!("TH {th} {}", depth_model.name()), p.clone());
            c.settings.depth_model = depth_model;
            v.push(c);
        }
    }
    for delta in [1e-6, 1e-3, 0.5] {
        let mut c = base(&format!("Delta {delta}"), silver.clone());
        c.light_radius = delta;
        v.push(c);
    }
    for a in [1e-14, 1e-8, 1.0] {
        let mut c = base(&format!("A {a}"), silver.clone());
        c.area = Area::Fixed(a);
        v.push(c);
    }
    for n in [1e-15, 1e-6, 0.0999, 0.1, 999.0, 1001.0, 1e9] {
        let mut c = base(&format!("<N> {n}"), silver.clone());
        c.area = Area::Count(n);
        v.push(c);
    }
    for sigma in [0.1f64, 60.0] {
        let p = Paint { orientation: Orientation::Gaussian { sigma_rad: sigma.to_radians() }, ..silver.clone() };
        v.push(base(&format!("sigma {sigma} deg"), p));
    }
    let wide = Paint { flake_area_sd_m2: 3.0 * silver.flake_area_m2, ..silver.clone() };
    v.push(base("S spread 3x mean", wide));
    v
}

#[test]
fn extreme_cases_are_finite_and_keep_the_identity() {
    let m = 20_000u64;
    let mut checked = 0;
    for case in cases() {
        let model = Model::new(&case.paint, case.settings).unwrap();
        for (gi, &(l, v)) in GEOMETRIES.iter().enumerate() {
            let mut g = CellGeometry {
                normal: DVec3::Y,
                to_light: dir(l.0, l.1),
                to_view: dir(v.0, v.1),
                light_radius: case.light_radius,
                area_m2: 1.0,
                double_sided: false,
            };
            let reference = f_reference(&case.paint, &model, l, v);
            let Some(unit) = model.cell(&g) else {
                // No cell means no sparkle is possible; the analytic BRDF must agree.
                let zero = reference.is_none_or(|f| f.iter().all(|&x| x == 0.0) || case.paint.ior < 1.0);
                assert!(zero, "{}: geometry {gi}: model has no cell, reference {reference:?}", case.name);
                continue;
            };
            g.area_m2 = match case.area {
                Area::Fixed(a) => a,
                Area::Count(n) => n / unit.expected_count,
            };
            let cell = model.cell(&g).unwrap();
            let what = format!("{}: geometry {gi}", case.name);
            assert!(
                cell.expected_count.is_finite() && cell.expected_count >= 0.0,
                "{what}: <N> {}",
                cell.expected_count
            );
            let ratio = model.second_moment_ratio(&cell);
            let cos_l = l.0.to_radians().cos();
            let mut sum = [0.0; 3];
            for i in 0..m {
                let s = model.sample(&cell, stream_key(1, gi as u64, i));
                assert!(s.count.is_finite() && s.count >= 0.0, "{what}: count {}", s.count);
                for c in 0..3 {
                    let x = s.luminance[c];
                    assert!(x.is_finite() && x >= 0.0, "{what}: cell {i} channel {c}: {x}");
                    sum[c] += x;
                }
            }
            for c in 0..3 {
                let mean = cell.mean()[c];
                assert!(mean.is_finite() && mean >= 0.0, "{what}: mean {mean}");
                if let Some(f) = reference {
                    let want = f[c] * cos_l;
                    assert!(
                        (mean - want).abs() <= 1e-3 * want + 1e-300,
                        "{what}: analytic mean {mean} vs reference {want}"
                    );
                }
                // Standard error of the map mean from the compound-Poisson variance <N> E[L_k²]
                // (an upper bound in the Bernoulli regime).
                if mean > 0.0 {
                    let se = mean * (ratio[c] / (cell.expected_count * m as f64)).sqrt();
                    let got = sum[c] / m as f64;
                    // The depth cut-off may remove at most `depth_cutoff` of the mean.
                    let bias = case.settings.depth_cutoff * mean;
                    assert!(
                        (got - mean).abs() < 4.0 * se + bias,
                        "{what}: channel {c}: map mean {got} vs {mean} (se {se})"
                    );
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 300, "only {checked} identity checks ran");
}

/// Regression: a texel of zero world area (a triangle degenerate in space but not in UV) once
/// gave `<N>` = 0 * inf = NaN, and the Poisson draw of NaN never returned.
#[test]
fn zero_area_cell_has_no_sparkle_and_no_nan() {
    let model = Model::new(&paint::preset("silver").unwrap(), Settings::default()).unwrap();
    let g = CellGeometry {
        normal: DVec3::Y,
        to_light: dir(20.0, 0.0),
        to_view: dir(20.0, 180.0),
        light_radius: SUN.to_radians(),
        area_m2: 0.0,
        double_sided: false,
    };
    assert!(model.cell(&g).is_none());
    assert!(model.cell(&CellGeometry { area_m2: 1e-6, ..g }).is_some_and(|c| c.expected_count.is_finite()));
}
