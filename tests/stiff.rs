//! docs/MODEL.md section 9: stiff and extreme cases stay finite, non-negative, and keep the identity
//! of section 7 wherever it is defined.

use glam::DVec3;
use sparklebake::paint;
use sparklebake::report::{CellArea, STIFF_GEOMETRIES, stiff_cases};
use sparklebake::sparkle::{CellGeometry, Model, Settings, stream_key};

mod common;
use common::{SUN, dir, f_reference};

#[test]
fn extreme_cases_are_finite_and_keep_the_identity() {
    let m = 20_000u64;
    let mut checked = 0;
    for case in stiff_cases() {
        let model = Model::new(&case.paint, case.settings).unwrap();
        for (gi, &(l, v)) in STIFF_GEOMETRIES.iter().enumerate() {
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
                CellArea::Fixed(a) => a,
                CellArea::Count(n) => n / unit.expected_count,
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
                // The point-light identity is that of eq. (4); a cell counted over its light
                // disc (a grazing sun, half below the horizon) keeps only its own mean below.
                if let Some(f) = reference.filter(|_| !cell.finite_light) {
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
