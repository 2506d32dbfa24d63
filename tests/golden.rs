//! Golden images: small half-float references under `tests/golden/`, one test per scene.
//! `UPDATE_GOLDEN=1 cargo test --release --test golden` rewrites them and fails that run, so a
//! reference never changes silently. A mismatch writes `tests/golden/diff/<case>.png`.

use std::path::{Path, PathBuf};

#[path = "common/cli.rs"]
mod cli;
use cli::{bin, run_ok, scratch};
use sparklebake::diff::{compare, diff_image};
use sparklebake::output::{read_exr, write_atomic};
use sparklebake::samples::Samples;

/// Half floats hold 11 significant bits: values written by the same code on another machine
/// may round differently in the last bit when libm differs in the last ulp.
const RTOL: f64 = 2e-3;
const ATOL: f64 = 1e-6;

fn reference(case: &str) -> PathBuf {
    Path::new("tests/golden").join(format!("{case}.exr"))
}

fn check(case: &str, args: &[&str]) {
    let dir = scratch(&format!("golden-{case}"));
    let out = dir.join(format!("{case}.exr"));
    run_ok(bin().arg("bake").args(args).arg("--out").arg(&out));
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::create_dir_all("tests/golden").unwrap();
        std::fs::copy(&out, reference(case)).unwrap();
        panic!("UPDATE_GOLDEN: rewrote {}; run again without it", reference(case).display());
    }
    let got = read_exr(&out).unwrap();
    let want = read_exr(&reference(case)).unwrap_or_else(|e| panic!("{e}; create it with UPDATE_GOLDEN=1"));
    assert!(want.half && want.width <= 128 * 4 && want.height <= 128 * 4, "references stay small and half-float");
    let report = compare(&got, &want, ATOL, RTOL);
    if !report.passed() {
        let png = diff_image(&got, &want, &report).unwrap();
        write_atomic(&Path::new("tests/golden/diff").join(format!("{case}.png")), &png).unwrap();
    }
    assert!(
        report.passed(),
        "{case} differs from its reference: {report:?}",
        report = (&report.channels, &report.missing)
    );
    std::fs::remove_dir_all(&dir).ok();
}

macro_rules! golden {
    ($($name:ident: [$($arg:expr),*];)*) => {
        $(#[test] fn $name() { check(stringify!($name), &[$($arg),*]); })*
    };
}

golden! {
    plane: ["--mesh", "meshes/plane.glb", "--resolution", "64", "--light-dir", "-0.4,1,0.1", "--view-dir", "0.45,1,-0.05"];
    sphere: ["--mesh", "meshes/sphere.glb", "--resolution", "96", "--light-dir", "0.5,0.8,0.3", "--view-dir", "-0.2,0.6,0.8"];
    panel_unwrapped: ["--mesh", "meshes/panel.glb", "--resolution", "96"];
    array_of_four: ["--mesh", "meshes/plane.glb", "--resolution", "48", "--light-set", "ring:45:4", "--view-dir", "0,1,0.3"];
    array_independent: ["--mesh", "meshes/plane.glb", "--resolution", "48", "--light-set", "ring:45:2", "--flakes", "independent", "--channels", "rgb,N"];
    array_on_a_sphere: ["--mesh", "meshes/sphere.glb", "--resolution", "64", "--light-set", "ring:30:3", "--view-dir", "0.2,1,0.4"];
}

/// The check must notice one texel off by more than the tolerance.
#[test]
fn golden_check_catches_one_perturbed_texel() {
    let want = read_exr(&reference("plane")).unwrap();
    let mut got = want.clone();
    let r = got.channels.iter_mut().find(|c| c.name == "R").unwrap();
    let mut values = r.values.to_f32();
    let i = values.iter().position(|&v| v > 0.0).expect("the plane reference has sparkles");
    values[i] *= 1.01;
    r.values = Samples::from_f32(&values, true);
    let report = compare(&got, &want, ATOL, RTOL);
    assert!(!report.passed());
    assert_eq!(report.channels.iter().map(|c| c.beyond).sum::<usize>(), 1);
    // And the binary's diff exits non-zero on the same pair.
    let dir = scratch("golden-perturbed");
    let channels = got.channels.clone();
    let bytes = sparklebake::output::encode_exr(got.width, got.height, channels, "{}").unwrap();
    write_atomic(&dir.join("p.exr"), &bytes).unwrap();
    let out =
        bin().arg("diff").arg(dir.join("p.exr")).arg(reference("plane")).args(["--rtol", "2e-3"]).output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stdout));
    let out = bin().arg("diff").arg(reference("plane")).arg(reference("plane")).output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    std::fs::remove_dir_all(&dir).ok();
}
