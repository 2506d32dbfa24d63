use super::*;
use crate::sparkle::Settings;

fn model(step: f64) -> Model {
    Model::new(&crate::paint::preset("silver").unwrap(), Settings { normal_table_step: step, ..Settings::default() })
        .unwrap()
}

/// Normals scattered over the cone where sparkles happen, from a fixed sequence.
fn normals(n: usize) -> impl Iterator<Item = DVec3> {
    (0..n).map(move |i| {
        let (u, v) = ((i as f64 + 0.5) / n as f64, (i as f64 * 0.618_033_988_75).fract());
        let theta = 0.6 * u.sqrt();
        let phi = 2.0 * std::f64::consts::PI * v;
        DVec3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin())
    })
}

/// One cell of unit area at normal `n` under a distant light `l` of angular radius `radius`
/// (rad) and a distant viewer `v`.
fn distant(n: DVec3, l: DVec3, v: DVec3, radius: f64) -> CellGeometry {
    CellGeometry { normal: n, to_light: l, to_view: v, light_radius: radius, area_m2: 1.0, double_sided: false }
}

/// The largest relative error of the table's mean against the exact cell's, over the channels
/// where the exact mean is not zero.
fn mean_error(exact: &crate::sparkle::Cell, got: &Interpolated) -> f64 {
    let pairs = exact.mean().into_iter().zip(got.mean());
    pairs.filter(|(e, _)| *e > 0.0).map(|(e, g)| (g as f64 / e - 1.0).abs()).fold(0.0, f64::max)
}

/// A ring of flake normals 0.5 degree wide at 5 degrees on a faint pedestal to 30 degrees:
/// narrower than the table's step.
fn ring() -> crate::paint::Orientation {
    let deg = |d: &[f64]| d.iter().map(|x| x.to_radians()).collect::<Vec<_>>();
    crate::paint::Orientation::Table {
        beta_rad: deg(&[0.0, 4.75, 5.0, 5.25, 30.0]),
        density: vec![0.02, 0.02, 1.0, 0.02, 0.02],
    }
}

/// Near the horizon (light or view within `acos(cos_grazing)` of it) the table interpolates
/// the mean over its factors that go to zero there: wherever it answers, the mean is within
/// the stated error of exact evaluation (a Gaussian's `step² / 8`, a table's `step² / 2`),
/// and the count bound holds; and it answers for a quarter of the band or more (silver: three
/// quarters), where it answered only in cells with no corner in the band before.
#[test]
fn near_the_horizon_the_mean_is_within_the_stated_error() {
    use crate::paint::Paint;
    let silver = crate::paint::preset("silver").unwrap();
    let ring = ring();
    let step = Settings::default().normal_table_step;
    let cases = [
        ("silver", silver.clone(), step * step / 8.0),
        ("silver, index 1.2", Paint { ior: 1.2, ..silver.clone() }, step * step / 8.0),
        ("ring", Paint { orientation: ring, ..silver.clone() }, step * step / 2.0),
    ];
    // The light 75 degrees from the half vector's side of the normal, the view 40: the band
    // of grazing light lies well inside the table's cone.
    let (l, v) = (DVec3::new(0.9, 0.35, 0.1).normalize(), DVec3::new(-0.3, 0.9, 0.2).normalize());
    let radius = 0.267f64.to_radians();
    for (case, paint, stated) in &cases {
        let m = Model::new(paint, Settings::default()).unwrap();
        let t = NormalTable::new(&m, l, v, radius, false).unwrap();
        let centre = (l + v).normalize();
        let (t1, t2) = centre.any_orthonormal_pair();
        let (mut band, mut answered, mut worst) = (0, 0, 0.0f64);
        for k in 0..400_000 {
            let (u, w) = ((k as f64 + 0.5) / 400_000.0, (k as f64 * 0.618_033_988_75).fract());
            let (th, ph) = (70f64.to_radians() * u.sqrt(), std::f64::consts::TAU * w);
            let n = centre * th.cos() + (t1 * ph.cos() + t2 * ph.sin()) * th.sin();
            if !(n.dot(l).min(n.dot(v)) > 0.0 && n.dot(l).min(n.dot(v)) < t.cos_grazing) {
                continue;
            }
            let g = distant(n, l, v, radius);
            let Some(exact) = m.cell(&g) else { continue };
            band += 1;
            let Some(got) = t.lookup(&m, n.as_vec3()) else { continue };
            answered += 1;
            assert!(exact.expected_count <= got.bound_per_m2 as f64, "{case}: the bound fails at {n}");
            worst = worst.max(mean_error(&exact, &got));
        }
        assert!(worst < *stated, "{case}: mean error {worst:e} near the horizon against the stated {stated:e}");
        assert!(
            band > 100_000 && answered * 4 > band,
            "{case}: the table answers {answered} of {band} normals near the horizon"
        );
    }
}

/// Where the sun is within a few degrees of a texel's horizon its count and mean come from the
/// integral over its disc, and the table interpolates those over the grazing factor where that
/// is as smooth as the density (no nearer the horizon than the disc's smooth factors allow):
/// the default scene's sun and view, normals whose light is 80 to 89.9 degrees off, within the
/// stated error of exact evaluation, and the table answers for many of those over the disc.
#[test]
fn near_the_horizon_over_the_light_disc_the_mean_is_within_the_stated_error() {
    let m = Model::new(&crate::paint::preset("silver").unwrap(), Settings::default()).unwrap();
    let stated = Settings::default().normal_table_step.powi(2) / 8.0;
    let (l, v) = (DVec3::new(0.35, 0.45, 1.0).normalize(), DVec3::new(-0.3, 0.05, 1.0).normalize());
    let radius = 0.267f64.to_radians();
    let t = NormalTable::new(&m, l, v, radius, false).unwrap();
    let (t1, t2) = l.any_orthonormal_pair();
    let (mut over_disc, mut answered, mut worst) = (0, 0, 0.0f64);
    for k in 0..400_000 {
        let (u, w) = ((k as f64 + 0.5) / 400_000.0, (k as f64 * 0.618_033_988_75).fract());
        let (th, ph) = ((80.0 + 9.9 * u).to_radians(), std::f64::consts::TAU * w);
        let n = l * th.cos() + (t1 * ph.cos() + t2 * ph.sin()) * th.sin();
        let Some(exact) = m.cell(&distant(n, l, v, radius)) else { continue };
        if !exact.finite_light {
            continue;
        }
        over_disc += 1;
        let Some(got) = t.lookup(&m, n.as_vec3()) else { continue };
        answered += 1;
        assert!(exact.expected_count <= got.bound_per_m2 as f64, "the bound fails at {n}");
        worst = worst.max(mean_error(&exact, &got));
    }
    assert!(worst < stated, "mean error {worst:e} over the disc near the horizon against the stated {stated:e}");
    assert!(answered * 4 > over_disc, "the table answers {answered} of {over_disc} normals over the disc");
}

/// A step so fine that the nominal grid passes its largest size cannot hold its stated error in
/// single floats; the layer then has no table (every texel exact), rather than a grid of up to
/// 2^28 nodes that still misses.
#[test]
fn a_grid_that_cannot_hold_the_stated_error_is_not_built() {
    let (l, v) = (DVec3::new(0.3, 1.0, 0.1).normalize(), DVec3::new(-0.2, 1.0, 0.0).normalize());
    let table = |step: f64| NormalTable::new(&model(step), l, v, 0.0047, false);
    assert!(table(1.0 / 16.0).is_some_and(|t| t.cells < 1 << 10), "the default step has a table");
    assert!(table(1e-4).is_none(), "a step of 1e-4 widths has a table");
}

#[test]
fn interpolation_error_falls_with_the_square_of_the_step() {
    let (l, v) = (DVec3::new(0.3, 1.0, 0.1).normalize(), DVec3::new(-0.2, 1.0, 0.0).normalize());
    let err = |step: f64| {
        let m = model(step);
        let t = NormalTable::new(&m, l, v, 0.0047, false).unwrap();
        let mut worst = 0.0f64;
        for n in normals(4000) {
            let g = distant(n, l, v, 0.0047);
            let (Some(exact), Some(got)) = (m.cell(&g), t.lookup(&m, n.as_vec3())) else { continue };
            for (e, g) in exact.mean().iter().zip(got.mean()) {
                worst = worst.max((g as f64 / e - 1.0).abs());
            }
            // The count only decides "certainly none": it must be within a factor of two.
            let ratio = got.count_per_m2 as f64 / exact.expected_count;
            assert!(ratio > 0.5 && ratio < 2.0, "count off by {ratio} at {n}");
        }
        worst
    };
    let (coarse, fine) = (err(1.0 / 8.0), err(1.0 / 16.0));
    // (step / sigma)^2 / 8 bounds the error of the logarithm: 2e-3 at 1/8, 5e-4 at 1/16.
    assert!(coarse < 2e-3, "{coarse}");
    assert!(fine < coarse / 3.0, "halving the step must cut the error about 4x: {coarse} -> {fine}");
}

/// Within 2 ulp of the exact exponential from the smallest normal float to the largest,
/// and 0 below (NaN included).
#[test]
fn exp_is_within_two_ulp() {
    let mut worst = 0.0f64;
    for i in 1..=2_000_000 {
        let x = -87.0 + 175.0 * i as f32 / 2e6;
        let want = (x as f64).exp();
        worst = worst.max((exp(x) as f64 - want).abs() / want);
    }
    assert!(worst < 2.0 * f32::EPSILON as f64, "{worst:e}");
    assert_eq!((exp(-87.5), exp(f32::NEG_INFINITY), exp(f32::NAN)), (0.0, 0.0, 0.0));
    assert_eq!(exp(0.0), 1.0);
}

#[test]
fn no_table_when_asked_for_exact_or_light_opposite_view() {
    let m = model(0.0);
    assert!(NormalTable::new(&m, DVec3::Y, DVec3::Y, 0.0047, false).is_none());
    let m = model(1.0 / 16.0);
    assert!(NormalTable::new(&m, DVec3::Y, -DVec3::Y, 0.0047, false).is_none());
    let t = NormalTable::new(&m, DVec3::Y, DVec3::Y, 0.0047, false).unwrap();
    assert!(t.lookup(&m, -glam::Vec3::Y).is_none(), "a normal facing away is evaluated exactly");
    assert_eq!(t.nodes_built(), 0);
}

/// The bound that decides "certainly none" bounds the exact `<N>` at every normal the table
/// answers for, for a Gaussian, a ring narrower than the table's step, a narrow core on a
/// pedestal, a binder of index 0.85 (its critical angle at 58 degrees), and a light of 3 degrees,
/// at the default step and at a step of a whole width (where the widening by how fast `beta`
/// turns matters most). The interpolated count itself undershoots between nodes and fails.
#[test]
fn the_bound_holds_for_any_table_index_and_light() {
    use crate::paint::{Orientation, Paint};
    let deg = |d: &[f64]| d.iter().map(|x| x.to_radians()).collect::<Vec<_>>();
    let silver = crate::paint::preset("silver").unwrap();
    let ring = ring();
    let core = Orientation::Table {
        beta_rad: deg(&[0.0, 0.5, 1.0, 2.0, 10.0, 20.0, 30.0]),
        density: vec![40.0, 30.0, 1.0, 0.8, 0.5, 0.1, 0.0],
    };
    // A spike at beta = 0 narrower than a grid cell's range of beta.
    let spike = Orientation::Table { beta_rad: deg(&[0.0, 0.1, 0.3, 30.0]), density: vec![50.0, 50.0, 0.5, 0.5] };
    let step = Settings::default().normal_table_step;
    let cases = [
        (Paint { ..silver.clone() }, 0.267, step),
        (Paint { orientation: spike, ..silver.clone() }, 0.267, step),
        (Paint { orientation: ring, ..silver.clone() }, 0.267, step),
        (Paint { ..silver.clone() }, 0.267, 1.0),
        (Paint { orientation: core, ..silver.clone() }, 0.267, step),
        (Paint { ior: 0.85, ..silver.clone() }, 0.267, step),
        (Paint { ..silver.clone() }, 3.0, step),
    ];
    let (l, v) = (DVec3::new(0.6, 0.8, 0.2).normalize(), DVec3::new(-0.3, 0.5, 0.8).normalize());
    for (i, (paint, radius_deg, step)) in cases.iter().enumerate() {
        let m = Model::new(paint, Settings { normal_table_step: *step, ..Settings::default() }).unwrap();
        let radius = f64::to_radians(*radius_deg);
        let t = NormalTable::new(&m, l, v, radius, false).unwrap();
        let centre = (l + v).normalize();
        let t1 = centre.any_orthonormal_vector();
        let t2 = centre.cross(t1);
        let (mut answered, mut positive) = (0, 0);
        for k in 0..200_000 {
            // Normals within 50 degrees of the half vector, and half of them within 1 degree
            // (where beta passes 0), from a fixed sequence.
            let (u, w) = ((k as f64 + 0.5) / 200_000.0, (k as f64 * 0.618_033_988_75).fract());
            let cap = if k % 2 == 0 { 50f64 } else { 1.0 };
            let (th, ph) = (cap.to_radians() * u.sqrt(), std::f64::consts::TAU * w);
            let n = centre * th.cos() + (t1 * ph.cos() + t2 * ph.sin()) * th.sin();
            let g = distant(n, l, v, radius);
            let Some(got) = t.lookup(&m, n.as_vec3()) else { continue };
            answered += 1;
            let exact = m.cell(&g).map_or(0.0, |c| c.expected_count);
            positive += usize::from(exact > 0.0);
            assert!(
                got.bound_per_m2 as f64 >= exact,
                "case {i}: bound {} below <N> / A {exact} at {n}",
                got.bound_per_m2
            );
        }
        assert!(
            positive > 2_000,
            "case {i}: the table answered for only {positive} normals with sparkles of {answered}"
        );
    }
}

/// What docs/MODEL.md states of the table's mean for a Gaussian, at binder indices from 0.9 up:
/// within the one-dimensional `step² / 8` wherever eq. (4) holds, and within that plus the
/// finite-light tolerance where the texel's exact value is the integral over the light disc
/// (its rule steps between neighbouring normals by up to that tolerance). Near index 1 the
/// specular flake normal turns nearly as fast as the paint normal and a square cell of the
/// nominal step misses twice the figure (1.5e-3 at index 1 before the grid was refined by its
/// probe): the grid must be finer there. Every normal within 70 degrees of the half vector that
/// the table answers for, under the sun, four light and view pairs (the default scene's among
/// them).
#[test]
fn the_mean_error_by_binder_index_is_as_stated() {
    let silver = crate::paint::preset("silver").unwrap();
    let settings = Settings::default();
    let stated = settings.normal_table_step.powi(2) / 8.0;
    let over_disc = stated + settings.finite_light_tolerance;
    let radius = 0.267f64.to_radians();
    let geometries = [
        (DVec3::new(0.9, 0.35, 0.1), DVec3::new(-0.3, 0.9, 0.2)),
        (DVec3::new(0.6, 0.8, 0.2), DVec3::new(-0.3, 0.5, 0.8)),
        (DVec3::new(0.35, 0.45, 1.0), DVec3::new(-0.3, 0.05, 1.0)),
        (DVec3::new(0.0, 0.2, 1.0), DVec3::new(0.0, -0.2, 1.0)),
    ]
    .map(|(l, v)| (l.normalize(), v.normalize()));
    let mut disc_texels = 0;
    for ior in [0.9, 0.99, 1.0, 1.02, 1.1, 1.2, 1.33, 1.5, 2.0, 3.0] {
        let m = Model::new(&crate::paint::Paint { ior, ..silver.clone() }, settings).unwrap();
        for (l, v) in geometries {
            let t = NormalTable::new(&m, l, v, radius, false).unwrap();
            let centre = (l + v).normalize();
            let (t1, t2) = centre.any_orthonormal_pair();
            let (mut answered, mut worst, mut worst_disc) = (0, 0.0f64, 0.0f64);
            for k in 0..100_000 {
                let (u, w) = ((k as f64 + 0.5) / 100_000.0, (k as f64 * 0.618_033_988_75).fract());
                let (th, ph) = (70f64.to_radians() * u.sqrt(), std::f64::consts::TAU * w);
                let n = centre * th.cos() + (t1 * ph.cos() + t2 * ph.sin()) * th.sin();
                let (Some(exact), Some(got)) = (m.cell(&distant(n, l, v, radius)), t.lookup(&m, n.as_vec3())) else {
                    continue;
                };
                answered += 1;
                disc_texels += usize::from(exact.finite_light);
                let error = mean_error(&exact, &got);
                if exact.finite_light {
                    worst_disc = worst_disc.max(error);
                } else {
                    worst = worst.max(error);
                }
            }
            assert!(answered > 5_000, "index {ior}: the table answers for {answered} normals");
            assert!(worst < stated, "index {ior}, light {l}: mean error {worst:e} against the stated {stated:e}");
            assert!(
                worst_disc < over_disc,
                "index {ior}, light {l}: over the disc, mean error {worst_disc:e} against {over_disc:e}"
            );
        }
    }
    assert!(disc_texels > 1_000, "only {disc_texels} texels over the disc: that bound is not tested");
}

/// The grazing factor a lookup takes from `Model::grazing` is `grazing_factor` of the whole
/// refracted geometry bit for bit, and `None` exactly where the geometry is, over normals on
/// both sides of the horizon, one and two sided, at indices above and below 1.
#[test]
fn grazing_is_the_factor_of_the_whole_geometry() {
    let silver = crate::paint::preset("silver").unwrap();
    let (l, v) = (DVec3::new(0.8, 0.3, 0.1).normalize(), DVec3::new(-0.2, 1.0, 0.3).normalize());
    let (mut some, mut none) = (0, 0);
    for ior in [1.5, 0.8] {
        let m = Model::new(&crate::paint::Paint { ior, ..silver.clone() }, Settings::default()).unwrap();
        for double_sided in [false, true] {
            for k in 0..20_000 {
                let (u, w) = ((k as f64 + 0.5) / 20_000.0, (k as f64 * 0.618_033_988_75).fract());
                let (c, phi) = (1.0 - 2.0 * u, std::f64::consts::TAU * w);
                let s = (1.0 - c * c).sqrt();
                let n = DVec3::new(s * phi.cos(), c, s * phi.sin());
                let whole = m.refract(n, l, v, double_sided).map(|r| grazing_factor(&r).to_bits());
                assert_eq!(m.grazing(n, l, v, double_sided).map(f64::to_bits), whole, "normal {n}, ior {ior}");
                (some, none) = if whole.is_some() { (some + 1, none) } else { (some, none + 1) };
            }
        }
    }
    assert!(some > 10_000 && none > 10_000, "{some} normals with a factor, {none} without");
}

/// Four normals at once give each one the grid coordinates it has alone, bit for bit, and
/// `None` exactly where it has none alone: no lane reads another's, over the whole sphere of
/// normals, inside and outside the table's cone.
#[test]
fn four_normals_at_once_are_one_at_a_time() {
    let m = model(Settings::default().normal_table_step);
    let (l, v) = (DVec3::new(0.35, 0.45, 1.0).normalize(), DVec3::new(-0.3, 0.05, 1.0).normalize());
    let table = NormalTable::new(&m, l, v, 0.0047, false).expect("a table for a sun and a distant view");
    let (mut inside, mut outside) = (0, 0);
    let n = 40_000;
    let sphere: Vec<glam::Vec3> = (0..n)
        .map(|k| {
            let (u, w) = ((k as f64 + 0.5) / n as f64, (k as f64 * 0.618_033_988_75).fract());
            let (c, phi) = (1.0 - 2.0 * u, std::f64::consts::TAU * w);
            let s = (1.0 - c * c).sqrt();
            DVec3::new(s * phi.cos(), c, s * phi.sin()).as_vec3()
        })
        .collect();
    for four in sphere.chunks_exact(4) {
        let got = table.coordinates4([four[0], four[1], four[2], four[3]]);
        for (normal, got) in four.iter().zip(got) {
            let one = table.coordinates(*normal);
            let bits = |c: Option<(f32, f32)>| c.map(|(x, y)| (x.to_bits(), y.to_bits()));
            assert_eq!(bits(got), bits(one), "normal {normal}");
            (inside, outside) = if one.is_some() { (inside + 1, outside) } else { (inside, outside + 1) };
        }
    }
    assert!(inside > 5_000 && outside > 5_000, "{inside} normals inside the table, {outside} outside");
}
