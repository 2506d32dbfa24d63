//! `sparklebake report`: error against run time for every accuracy knob of docs/MODEL.md section 8,
//! and the stiff and extreme cases of section 9. Writes `report.csv`, `report.md` and
//! `report.png` (error against time, log axes, one curve per knob).

mod plot;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::DVec3;

use crate::job::{self, BakeError};
use crate::output::{self, WriteError};
use crate::paint::{self, Orientation, Paint};
use crate::scene::Options;
use crate::sparkle::{CellGeometry, DepthModel, Evaluation, FlakeTables, Model, Settings, stream_key};

/// One measurement: a knob at one setting, its run time and the error it causes.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub knob: &'static str,
    pub setting: String,
    pub seconds: f64,
    pub error: f64,
    pub error_kind: &'static str,
    /// Non-finite values seen (stiff cases; must be 0).
    pub non_finite: u64,
}

/// How a stiff case sizes its cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CellArea {
    /// This area, m².
    Fixed(f64),
    /// The area that makes `<N>` this at each geometry.
    Count(f64),
}

/// One case of docs/MODEL.md section 9.
#[derive(Debug, Clone)]
pub struct StiffCase {
    pub name: String,
    pub paint: Paint,
    pub settings: Settings,
    /// `Delta`, rad.
    pub light_radius: f64,
    pub area: CellArea,
}

/// Light and view (polar, azimuth in degrees from +Y) of the stiff sweep: mirror geometries and
/// off-mirror ones, up to 89.99 degrees.
pub const STIFF_GEOMETRIES: [((f64, f64), (f64, f64)); 6] = [
    ((0.0, 0.0), (3.0, 180.0)),
    ((45.0, 0.0), (45.0, 180.0)),
    ((89.99, 0.0), (89.99, 180.0)),
    ((89.99, 0.0), (30.0, 180.0)),
    ((20.0, 0.0), (89.99, 170.0)),
    ((60.0, 30.0), (50.0, 250.0)),
];

/// Unit vector at polar angle `theta` from +Y and azimuth `phi`, degrees.
pub fn polar(theta_deg: f64, phi_deg: f64) -> DVec3 {
    let (t, p) = (theta_deg.to_radians(), phi_deg.to_radians());
    DVec3::new(t.sin() * p.cos(), t.cos(), t.sin() * p.sin())
}

/// Every stiff and extreme case of docs/MODEL.md section 9, each a variation of the silver preset.
pub fn stiff_cases() -> Vec<StiffCase> {
    let silver = paint::preset("silver").expect("preset");
    let base = |name: String, paint: Paint| StiffCase {
        name,
        paint,
        settings: Settings::default(),
        light_radius: 0.267f64.to_radians(),
        area: CellArea::Count(1.0),
    };
    let mut v = Vec::new();
    for eta in [1.0, 1.0001, 3.0, 0.7] {
        v.push(base(format!("eta {eta}"), Paint { ior: eta, ..silver.clone() }));
    }
    for th in [1e-12, 1e-6, 1.0, 1e3, 1e6] {
        // T ~ 2k at normal incidence, so k = T H / (2 H) gives about the wanted optical depth.
        let k = th / (2.0 * silver.thickness_m);
        let mut p = Paint { absorption_per_m: [k, 2.0 * k, 0.5 * k], ..silver.clone() };
        if th < 1e-3 {
            p.ds_per_m = th / silver.thickness_m; // flakes themselves add optical depth
        }
        for depth_model in [DepthModel::Masking, DepthModel::NoMasking] {
            let mut c = base(format!("TH {th:e} {}", depth_model.name()), p.clone());
            c.settings.depth_model = depth_model;
            v.push(c);
        }
    }
    for delta in [1e-6, 1e-3, 0.5] {
        v.push(StiffCase { light_radius: delta, ..base(format!("Delta {delta:e} rad"), silver.clone()) });
    }
    for a in [1e-14, 1e-8, 1.0] {
        v.push(StiffCase { area: CellArea::Fixed(a), ..base(format!("A {a:e} m2"), silver.clone()) });
    }
    for n in [1e-15, 1e-6, 0.0999, 0.1, 999.0, 1001.0, 1e9] {
        v.push(StiffCase { area: CellArea::Count(n), ..base(format!("<N> {n:e}"), silver.clone()) });
    }
    for sigma in [0.1f64, 60.0] {
        let p = Paint { orientation: Orientation::Gaussian { sigma_rad: sigma.to_radians() }, ..silver.clone() };
        v.push(base(format!("sigma {sigma} deg"), p));
    }
    v.push(base("S spread 3x mean".into(), Paint { flake_area_sd_m2: 3.0 * silver.flake_area_m2, ..silver.clone() }));
    v
}

/// The largest deviation of one stiff case from the identity over its geometries: the map
/// mean of `m` cells against the analytic mean, in units of its standard error and relative;
/// and the non-finite values drawn.
pub fn stiff_case(case: &StiffCase, m: u64) -> (f64, f64, u64) {
    let model = Model::new(&case.paint, case.settings).expect("stiff cases are valid");
    let (mut max_z, mut max_rel, mut non_finite) = (0.0f64, 0.0f64, 0u64);
    for (gi, &(l, v)) in STIFF_GEOMETRIES.iter().enumerate() {
        let mut g = CellGeometry {
            normal: DVec3::Y,
            to_light: polar(l.0, l.1),
            to_view: polar(v.0, v.1),
            light_radius: case.light_radius,
            area_m2: 1.0,
            double_sided: false,
        };
        let Some(unit) = model.cell(&g) else { continue };
        g.area_m2 = match case.area {
            CellArea::Fixed(a) => a,
            CellArea::Count(n) => n / unit.expected_count,
        };
        let Some(cell) = model.cell(&g) else { continue };
        let mean = cell.mean();
        non_finite += mean.iter().filter(|x| !x.is_finite()).count() as u64;
        let ratio = model.second_moment_ratio(&cell);
        let mut sum = [0.0; 3];
        for i in 0..m {
            let s = model.sample(&cell, stream_key(1, gi as u64, i));
            for c in 0..3 {
                if s.luminance[c].is_finite() && s.luminance[c] >= 0.0 {
                    sum[c] += s.luminance[c];
                } else {
                    non_finite += 1;
                }
            }
        }
        for c in 0..3 {
            if mean[c] > 0.0 {
                let got = sum[c] / m as f64;
                let se = mean[c] * (ratio[c] / (cell.expected_count * m as f64)).sqrt();
                let bias = case.settings.depth_cutoff * mean[c];
                max_z = max_z.max(((got - mean[c]).abs() - bias).max(0.0) / se);
                max_rel = max_rel.max((got - mean[c]).abs() / mean[c]);
            }
        }
    }
    (max_z, max_rel, non_finite)
}

/// Why a report could not be made.
#[derive(Debug)]
pub enum ReportError {
    Bake(BakeError),
    Write(WriteError),
}

impl std::fmt::Display for ReportError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReportError::Bake(e) => write!(f, "report scene: {e}"),
            ReportError::Write(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for ReportError {}

/// Runs every sweep and writes the three report files into `dir`.
pub fn run(quick: bool, dir: &Path) -> Result<Vec<Row>, ReportError> {
    let scratch = dir.join("scenes");
    let mut rows = Vec::new();
    table_sweep(quick, &scratch, &mut rows)?;
    bernoulli_sweep(quick, &scratch, &mut rows)?;
    normal_table_sweep(quick, &scratch, &mut rows)?;
    normal_sweep(quick, &mut rows);
    finite_light_sweep(quick, &mut rows);
    cutoff_sweep(quick, &mut rows);
    resolution_sweep(quick, &scratch, &mut rows)?;
    float_sweep(quick, &scratch, &mut rows)?;
    let m = if quick { 2_000 } else { 20_000 };
    for case in stiff_cases() {
        let t0 = Instant::now();
        let (max_z, _max_rel, non_finite) = stiff_case(&case, m);
        rows.push(Row {
            knob: "stiff",
            setting: case.name.clone(),
            seconds: t0.elapsed().as_secs_f64(),
            error: max_z,
            error_kind: "max |map mean - analytic| in standard errors",
            non_finite,
        });
    }
    let _ = std::fs::remove_dir_all(&scratch);
    write_files(dir, &rows, quick).map_err(ReportError::Write)?;
    Ok(rows)
}

/// Where [`scene`] writes its EXR.
fn scene_path(scratch: &Path) -> PathBuf {
    scratch.join("scene.exr")
}

/// The EXR the last [`scene`] wrote.
fn read_scene(scratch: &Path) -> Result<output::ExrImage, ReportError> {
    let path = scene_path(scratch);
    output::read_exr(&path).map_err(|reason| ReportError::Write(WriteError { path, reason }))
}

/// The standard scene: the sample sphere under a sun, seen from the front, one layer.
fn scene(scratch: &Path, resolution: u32, tweak: impl FnOnce(&mut Options)) -> Result<job::Summary, ReportError> {
    let mut o = Options {
        mesh: Some("meshes/sphere.glb".into()),
        resolution: Some(resolution),
        light_dir: Some(vec![DVec3::new(0.5, 0.8, 0.3)]),
        view_dir: Some(vec![DVec3::new(-0.2, 0.6, 0.8)]),
        out: Some(scene_path(scratch)),
        ..Options::default()
    };
    tweak(&mut o);
    let job = o.build().map_err(|e| ReportError::Bake(BakeError::Param(e)))?;
    job::run(&job).map_err(ReportError::Bake)
}

fn stage(s: &job::Summary, name: &str) -> f64 {
    s.stages.iter().filter(|(n, _)| *n == name).map(|(_, t)| t).sum()
}

fn table_sweep(quick: bool, scratch: &Path, rows: &mut Vec<Row>) -> Result<(), ReportError> {
    let res = if quick { 256 } else { 1024 };
    for n in [16usize, 64, 256, 1024, 4096, 0] {
        let eval = if n == 0 { Evaluation::Direct } else { Evaluation::Table(n) };
        // Max error of P against the formula, relative to its peak, on a grid of its own.
        let mut error = 0.0f64;
        for deg in [0.5, 10.0, 40.0] {
            let o = Orientation::Gaussian { sigma_rad: f64::to_radians(deg) };
            let t = FlakeTables::new(&o, eval, 64);
            let peak = t.p_direct(1.0);
            for i in 0..5000 {
                let c = (t.beta_max() * (i as f64 + 0.37) / 5000.0).cos();
                error = error.max((t.p(c) - t.p_direct(c)).abs() / peak);
            }
        }
        let s = scene(scratch, res, |o| o.table_size = Some(n as u32))?;
        rows.push(Row {
            knob: "table size",
            setting: if n == 0 { "direct".into() } else { n.to_string() },
            seconds: stage(&s, "bake"),
            error,
            error_kind: "max |P_table - P| / P(0), sigma 0.5, 10, 40 deg",
            non_finite: 0,
        });
    }
    Ok(())
}

fn bernoulli_sweep(quick: bool, scratch: &Path, rows: &mut Vec<Row>) -> Result<(), ReportError> {
    let res = if quick { 256 } else { 1024 };
    for b in [0.0, 0.01, 0.03, 0.1, 0.3, 1.0] {
        let s = scene(scratch, res, |o| o.bernoulli_threshold = Some(b))?;
        rows.push(Row {
            knob: "bernoulli threshold",
            setting: b.to_string(),
            seconds: stage(&s, "bake"),
            // Below the threshold the variance is <N>(1 - <N>) instead of <N>.
            error: b,
            error_kind: "max relative variance error per texel (exact)",
            non_finite: 0,
        });
    }
    Ok(())
}

/// The table over normals against exact evaluation per texel, on the curved standard scene in
/// single floats: the sparkles must be identical, the mean within the interpolation error.
fn normal_table_sweep(quick: bool, scratch: &Path, rows: &mut Vec<Row>) -> Result<(), ReportError> {
    let res = if quick { 256 } else { 1024 };
    let bake = |step: f64| -> Result<(f64, output::ExrImage), ReportError> {
        let s = scene(scratch, res, |o| {
            o.normal_table_step = Some(step);
            o.float = Some(true);
        })?;
        Ok((stage(&s, "bake"), read_scene(scratch)?))
    };
    let (exact_seconds, exact) = bake(0.0)?;
    for step in [0.25, 0.125, 0.0625, 0.03125] {
        let (seconds, got) = bake(step)?;
        let error = table_error(&exact, &got);
        rows.push(Row {
            knob: "normal table step",
            setting: format!("{step}"),
            seconds,
            error,
            error_kind: "max |mean_table / mean - 1| where mean > 1e-3 peak, sphere (sparkles identical)",
            non_finite: 0,
        });
    }
    rows.push(Row {
        knob: "normal table step",
        setting: "exact".into(),
        seconds: exact_seconds,
        error: 0.0,
        error_kind: "max |mean_table / mean - 1| where mean > 1e-3 peak, sphere (sparkles identical)",
        non_finite: 0,
    });
    normal_table_paints(res, scratch, rows)
}

/// The table over normals at its default step for paints whose density is not a Gaussian, or
/// whose binder has an index below 1: a ring narrower than the step, a narrow core on a
/// pedestal, and index 0.7 (the critical angle on the sphere).
fn normal_table_paints(res: u32, scratch: &Path, rows: &mut Vec<Row>) -> Result<(), ReportError> {
    let flakes = "[flakes]\narea_per_volume_per_mm = 40.0\ndiameter_um = 20.0\nf0 = 0.92\n";
    let cases = [
        ("ring 0.5 deg at 5 deg", "0,0.02\n4.75,0.02\n5,1\n5.25,0.02\n30,0.02\n", 1.5),
        ("core on a pedestal", "0,40\n0.5,30\n1,1\n2,0.8\n10,0.5\n20,0.1\n30,0\n", 1.5),
        ("index 0.7", "", 0.7),
    ];
    for (name, table, ior) in cases {
        let paint = scratch.join("paint.toml");
        let orientation = if table.is_empty() {
            "orientation_sigma_deg = 10.0\n".to_string()
        } else {
            output::write_atomic(&scratch.join("p.csv"), format!("beta_deg,density\n{table}").as_bytes())
                .map_err(ReportError::Write)?;
            "orientation_table = \"p.csv\"\n".to_string()
        };
        output::write_atomic(
            &paint,
            format!("name = \"report\"\n{flakes}{orientation}[binder]\nior = {ior}\n").as_bytes(),
        )
        .map_err(ReportError::Write)?;
        let bake = |step: f64| -> Result<(f64, output::ExrImage), ReportError> {
            let s = scene(scratch, res, |o| {
                o.normal_table_step = Some(step);
                o.float = Some(true);
                o.paint = Some(paint.display().to_string());
            })?;
            Ok((stage(&s, "bake"), read_scene(scratch)?))
        };
        let (_, exact) = bake(0.0)?;
        let (seconds, got) = bake(Settings::default().normal_table_step)?;
        rows.push(Row {
            knob: "normal table paints",
            setting: name.into(),
            seconds,
            error: table_error(&exact, &got),
            error_kind: "max |mean_table / mean - 1| where mean > 1e-3 peak, sphere (sparkles identical)",
            non_finite: 0,
        });
    }
    Ok(())
}

/// The largest relative error of the mean where it is above 1e-3 of its peak; infinite where any
/// other channel differs (the table changed a sparkle).
fn table_error(exact: &output::ExrImage, got: &output::ExrImage) -> f64 {
    let peak =
        ["mean.R", "mean.G", "mean.B"].iter().filter_map(|c| exact.channel(c)).flatten().fold(0.0f32, f32::max) as f64;
    let mut error = 0.0f64;
    for c in &exact.channels {
        let (want, have) = (c.values.to_f32(), got.channel(&c.name).unwrap_or_default());
        for (&w, &h) in want.iter().zip(&have) {
            let (w, h) = (w as f64, h as f64);
            let e = match c.name.starts_with("mean.") {
                true if w >= 1e-3 * peak => (h / w - 1.0).abs(),
                true => 0.0,
                false if h != w => f64::INFINITY,
                false => 0.0,
            };
            error = error.max(e);
        }
    }
    error
}

/// Two-sample Kolmogorov-Smirnov distance.
fn ks_distance(mut a: Vec<f64>, mut b: Vec<f64>) -> f64 {
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    let (mut i, mut j, mut d) = (0usize, 0usize, 0.0f64);
    while i < a.len() && j < b.len() {
        let x = a[i].min(b[j]);
        while i < a.len() && a[i] <= x {
            i += 1;
        }
        while j < b.len() && b[j] <= x {
            j += 1;
        }
        d = d.max((i as f64 / a.len() as f64 - j as f64 / b.len() as f64).abs());
    }
    d
}

fn normal_sweep(quick: bool, rows: &mut Vec<Row>) {
    let k = if quick { 4_000 } else { 40_000 };
    let silver = paint::preset("silver").expect("preset");
    let g = CellGeometry {
        normal: DVec3::Y,
        to_light: polar(30.0, 0.0),
        to_view: polar(30.0, 180.0),
        light_radius: 0.267f64.to_radians(),
        area_m2: 1.0,
        double_sided: false,
    };
    let exact = Model::new(&silver, Settings { normal_above: f64::MAX, ..Settings::default() }).expect("valid");
    let unit = exact.cell(&g).expect("sparkles").expected_count;
    for threshold in [10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0] {
        let model = Model::new(&silver, Settings { normal_above: threshold, ..Settings::default() }).expect("valid");
        // The worst case: just above the threshold, where the normal approximation begins.
        let cell = model.cell(&CellGeometry { area_m2: 1.01 * threshold / unit, ..g }).expect("sparkles");
        let t0 = Instant::now();
        let approx: Vec<f64> = (0..k).map(|i| model.sample(&cell, stream_key(7, 0, i)).luminance[1]).collect();
        let seconds = t0.elapsed().as_secs_f64();
        let reference: Vec<f64> = (0..k).map(|i| exact.sample(&cell, stream_key(8, 0, i)).luminance[1]).collect();
        rows.push(Row {
            knob: "central-limit threshold",
            setting: threshold.to_string(),
            seconds,
            error: ks_distance(approx, reference),
            error_kind: "KS distance of the texel sum at <N> = 1.01 threshold, two samples (noise floor 1.36 sqrt(2/K))",
            non_finite: 0,
        });
    }
}

/// Eq. (4) against the exact integral over the light disc (docs/MODEL.md section 10), over
/// suns and area lights on broad and narrow spreads, by the tolerance that chooses between them.
fn finite_light_sweep(quick: bool, rows: &mut Vec<Row>) {
    let repeat = if quick { 20 } else { 200 };
    let mut cells = Vec::new();
    for sigma in [0.3f64, 13.0] {
        for delta in [0.267f64, 2.0, 8.0, 15.0] {
            for (l, v) in [((0.0, 0.0), (0.5, 180.0)), ((30.0, 0.0), (29.0, 180.0)), ((60.0, 0.0), (58.0, 170.0))] {
                let v = (l.0 + (v.0 - l.0) * sigma.min(2.0), v.1);
                cells.push((
                    sigma,
                    CellGeometry {
                        normal: DVec3::Y,
                        to_light: polar(l.0, l.1),
                        to_view: polar(v.0, v.1),
                        light_radius: delta.to_radians(),
                        area_m2: 1.0,
                        double_sided: false,
                    },
                ));
            }
        }
    }
    let model = |sigma: f64, tolerance: f64| {
        let mut p = paint::preset("silver").expect("preset");
        p.orientation = Orientation::Gaussian { sigma_rad: sigma.to_radians() };
        Model::new(&p, Settings { finite_light_tolerance: tolerance, ..Settings::default() }).expect("valid")
    };
    let exact = [model(0.3, 0.0), model(13.0, 0.0)];
    for (setting, tolerance) in [("eq. (4)", f64::MAX), ("1e-2", 1e-2), ("1e-3", 1e-3), ("1e-4", 1e-4), ("exact", 0.0)]
    {
        let models = [model(0.3, tolerance), model(13.0, tolerance)];
        let (mut error, mut seconds) = (0.0f64, 0.0);
        for (sigma, g) in &cells {
            let k = usize::from(*sigma > 1.0);
            let (Some(want), Some(got)) = (exact[k].cell(g), models[k].cell(g)) else { continue };
            let t0 = Instant::now();
            for _ in 0..repeat {
                std::hint::black_box(models[k].cell(std::hint::black_box(g)));
            }
            seconds += t0.elapsed().as_secs_f64();
            let rel = |a: f64, b: f64| (a / b - 1.0).abs();
            error = error.max(rel(got.expected_count, want.expected_count)).max(rel(got.mean()[1], want.mean()[1]));
        }
        rows.push(Row {
            knob: "finite-light tolerance",
            setting: setting.into(),
            seconds,
            error,
            error_kind: "max relative error of <N> and mean.G against the disc integral, Delta 0.267-15 deg, sigma 0.3 and 13 deg",
            non_finite: 0,
        });
    }
}

fn cutoff_sweep(quick: bool, rows: &mut Vec<Row>) {
    let m = if quick { 200_000 } else { 2_000_000 };
    // An absorbing binder, T H about 16: the deep half of the layer contributes below 1e-3.
    let mut p = paint::preset("silver").expect("preset");
    p.absorption_per_m = [4e5; 3];
    let g = CellGeometry {
        normal: DVec3::Y,
        to_light: polar(20.0, 0.0),
        to_view: polar(20.0, 180.0),
        light_radius: 0.267f64.to_radians(),
        area_m2: 1.0,
        double_sided: false,
    };
    // One cell size for all settings: two sparkles per cell without a cut-off.
    let full = Model::new(&p, Settings { depth_cutoff: 0.0, ..Settings::default() }).expect("valid");
    let area_m2 = 2.0 / full.cell(&g).expect("sparkles").expected_count;
    for eps in [0.0, 1e-8, 1e-6, 1e-4, 1e-2, 1e-1] {
        let model = Model::new(&p, Settings { depth_cutoff: eps, ..Settings::default() }).expect("valid");
        let cell = model.cell(&CellGeometry { area_m2, ..g }).expect("sparkles");
        let t0 = Instant::now();
        let sum: f64 = (0..m).map(|i| model.sample(&cell, stream_key(3, 0, i)).luminance[1]).sum();
        let seconds = t0.elapsed().as_secs_f64();
        // The cut-off keeps depths [0, z_d] of [0, H]: the mean loses the tail's share exactly.
        let (t, h, zd) = (cell.attenuation[1], p.thickness_m, cell.depth_m);
        let bias = ((-t * zd).exp() - (-t * h).exp()) / (1.0 - (-t * h).exp());
        let mean = cell.mean()[1];
        let se = mean * (model.second_moment_ratio(&cell)[1] / (cell.expected_count * m as f64)).sqrt();
        rows.push(Row {
            knob: "depth cut-off",
            setting: format!("{eps:e} (measured {:+.1} se)", (sum / m as f64 - mean * (1.0 - bias)) / se),
            seconds,
            error: bias,
            error_kind: "relative bias of the mean, exact (bound: the cut-off); sampled mean checked against it",
            non_finite: 0,
        });
    }
}

fn resolution_sweep(quick: bool, scratch: &Path, rows: &mut Vec<Row>) -> Result<(), ReportError> {
    let sizes: &[u32] = if quick { &[32, 64, 128, 256] } else { &[64, 128, 256, 512, 1024, 2048] };
    for &r in sizes {
        let t0 = Instant::now();
        scene(scratch, r, |o| {
            o.mesh = Some("meshes/plane.glb".into());
            o.light_dir = Some(vec![DVec3::new(-0.4, 1.0, 0.1)]);
            o.view_dir = Some(vec![DVec3::new(0.45, 1.0, -0.05)]);
            o.float = Some(true);
        })?;
        let seconds = t0.elapsed().as_secs_f64();
        let img = read_scene(scratch)?;
        let (l, mean, a) = (
            img.channel("G").unwrap_or_default(),
            img.channel("mean.G").unwrap_or_default(),
            img.channel("A").unwrap_or_default(),
        );
        let (mut s, mut sm) = (0.0, 0.0);
        for i in 0..a.len() {
            if a[i] > 0.0 {
                s += l[i] as f64;
                sm += mean[i] as f64;
            }
        }
        rows.push(Row {
            knob: "atlas resolution",
            setting: r.to_string(),
            seconds,
            error: ((s - sm) / sm).abs(),
            error_kind: "|map mean / analytic mean - 1| on the 1 m plane (statistical)",
            non_finite: 0,
        });
    }
    Ok(())
}

fn float_sweep(quick: bool, scratch: &Path, rows: &mut Vec<Row>) -> Result<(), ReportError> {
    let res = if quick { 256 } else { 1024 };
    let mut values: Vec<Vec<f32>> = Vec::new();
    for float in [true, false] {
        let s = scene(scratch, res, |o| o.float = Some(float))?;
        let size = std::fs::metadata(scene_path(scratch)).map(|m| m.len()).unwrap_or(0);
        let img = read_scene(scratch)?;
        let g = img.channel("G").unwrap_or_default();
        let error = match values.first() {
            None => 0.0,
            Some(f) => f
                .iter()
                .zip(&g)
                .filter(|(x, _)| **x > 1e-6)
                .map(|(x, y)| ((y - x) / x).abs() as f64)
                .fold(0.0, f64::max),
        };
        values.push(g);
        rows.push(Row {
            knob: "float",
            setting: format!("{} ({:.1} MB)", if float { "single" } else { "half" }, size as f64 / 1e6),
            seconds: stage(&s, "write"),
            error,
            error_kind: "max relative quantisation error of R,G,B against single floats",
            non_finite: 0,
        });
    }
    Ok(())
}

fn write_files(dir: &Path, rows: &[Row], quick: bool) -> Result<(), WriteError> {
    let mut csv = String::from("knob,setting,seconds,error,error_kind,non_finite\n");
    for r in rows {
        let _ = writeln!(
            csv,
            "{},\"{}\",{:.6},{:.6e},\"{}\",{}",
            r.knob, r.setting, r.seconds, r.error, r.error_kind, r.non_finite
        );
    }
    output::write_atomic(&dir.join("report.csv"), csv.as_bytes())?;
    let mut md = format!(
        "# sparklebake accuracy report{}\n\nError against run time for each accuracy knob (docs/MODEL.md section 8), then the stiff cases (section 9).\n\n| knob | setting | seconds | error | error kind |\n| --- | --- | ---: | ---: | --- |\n",
        if quick { " (quick)" } else { "" }
    );
    for r in rows.iter().filter(|r| r.knob != "stiff") {
        let kind = r.error_kind.replace('|', "\\|");
        let _ = writeln!(md, "| {} | {} | {:.4} | {:.3e} | {kind} |", r.knob, r.setting, r.seconds, r.error);
    }
    md.push_str("\n## Stiff and extreme cases\n\n| case | max deviation (standard errors) | non-finite values |\n| --- | ---: | ---: |\n");
    for r in rows.iter().filter(|r| r.knob == "stiff") {
        let _ = writeln!(md, "| {} | {:.2} | {} |", r.setting, r.error, r.non_finite);
    }
    output::write_atomic(&dir.join("report.md"), md.as_bytes())?;
    let mut series: Vec<plot::Series> = Vec::new();
    for r in rows.iter().filter(|r| r.knob != "stiff" && r.error > 0.0) {
        match series.iter_mut().find(|s| s.name == r.knob) {
            Some(s) => s.points.push((r.seconds, r.error)),
            None => series.push(plot::Series { name: r.knob.to_string(), points: vec![(r.seconds, r.error)] }),
        }
    }
    let (w, h, rgb) = plot::render("error against run time", "seconds", "error", &series);
    let mut png = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut png),
        &rgb,
        w,
        h,
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| WriteError { path: dir.join("report.png"), reason: e.to_string() })?;
    output::write_atomic(&dir.join("report.png"), &png)
}
