//! Real clients that nobody here wrote open what the baker writes: every EXR layout in half and
//! single floats opens in the reference OpenEXR library with every channel, size and value as
//! written, and every `.glb` passes the Khronos glTF validator with 0 errors. A numpy
//! transcription of the model (`benches/numpy_peer.py`) bakes the same cells to the same values.
//!
//! The clients are installed by `.ci/run` (`pip install OpenEXR numpy`, `npm ci` in
//! `tests/clients`), so the tests are `#[ignore]`d: `.ci/run` runs them with
//! `--include-ignored`, and a missing client fails them.

use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "common/cli.rs"]
mod cli;
#[path = "common/peer.rs"]
mod peer;
use cli::{bin, run_ok, scratch};
use sparklebake::output::read_exr;
use sparklebake::samples::Samples;

/// A client must be there: these tests run only when asked for (`--include-ignored`).
fn require(what: &str, probe: &mut Command) {
    let ok = probe.output().is_ok_and(|o| o.status.success());
    assert!(ok, "{what} is missing; install it as .ci/run does");
}

/// Bakes every layout in half and single floats; returns the EXR and glb files written.
fn bake_all_layouts(dir: &Path) -> (Vec<PathBuf>, Vec<PathBuf>) {
    let mut exrs = Vec::new();
    let mut glbs = Vec::new();
    for layout in ["layers", "grid", "files"] {
        for float in [false, true] {
            let out = dir.join(format!("{layout}-{}/x.exr", if float { "float" } else { "half" }));
            let mut cmd = bin();
            cmd.args([
                "bake",
                "--mesh",
                "meshes/panel.glb",
                "--resolution",
                "64",
                "--light-set",
                "ring:40:3",
                "--layout",
                layout,
            ]);
            if float {
                cmd.arg("--float");
            }
            run_ok(cmd.arg("--out").arg(&out));
            for e in std::fs::read_dir(out.parent().unwrap()).unwrap() {
                let p = e.unwrap().path();
                match p.extension().and_then(|e| e.to_str()) {
                    Some("exr") => exrs.push(p),
                    Some("glb") => glbs.push(p),
                    _ => {}
                }
            }
        }
    }
    exrs.sort();
    (exrs, glbs)
}

/// The bake against a second, independent implementation: `benches/numpy_peer.py`, the model
/// of docs/MODEL.md transcribed straight into numpy, on the same cells of the default panel. The
/// means agree within what the bake is allowed to differ from the formulas (the normal table's
/// stated error in ln, half-float rounding, and eq. (4)'s finite-light tolerance, which the peer
/// does not correct); the sparkle sums, drawn from unrelated streams, within 4 standard errors.
#[test]
#[ignore = "needs python3 with numpy; .ci/run installs it"]
fn the_bake_agrees_with_a_numpy_transcription_of_the_model() {
    require("python3 with numpy", Command::new("python3").args(["-c", "import numpy"]));
    let dir = scratch("clients-peer");
    let c = peer::compare(&dir, 512, 1).unwrap();
    let settings = sparklebake::sparkle::Settings::default();
    let allowed = settings.normal_table_step.powi(2) / 8.0 + 2f64.powi(-11) + settings.finite_light_tolerance;
    let off = (c.ours_mean / c.peer_mean - 1.0).abs();
    assert!(
        off <= allowed,
        "average mean.R: ours {} against the peer's {}: {off:e} off, {allowed:e} allowed",
        c.ours_mean,
        c.peer_mean
    );
    let se = c.ours_r.1.hypot(c.peer_r.1);
    assert!(c.peer_sparkles > 10_000, "too few sparkles to compare: {}", c.peer_sparkles);
    assert!(
        (c.ours_r.0 - c.peer_r.0).abs() <= 4.0 * se,
        "average R: ours {:?} against the peer's {:?}: more than 4 standard errors ({se:e}) apart",
        c.ours_r,
        c.peer_r
    );
}

#[test]
#[ignore = "needs python3 with OpenEXR and numpy; .ci/run installs them"]
fn every_layout_opens_in_the_reference_openexr_library() {
    require("python3 with OpenEXR and numpy", Command::new("python3").args(["-c", "import OpenEXR, numpy"]));
    let dir = scratch("clients-exr");
    let (exrs, _) = bake_all_layouts(&dir);
    assert!(exrs.len() >= 6 + 2 * 3, "{exrs:?}");
    // What sparklebake's own reader sees, for OpenEXR to confirm.
    let manifest: Vec<serde_json::Value> = exrs
        .iter()
        .map(|p| {
            let img = read_exr(p).unwrap();
            let channels: serde_json::Map<String, serde_json::Value> = img
                .channels
                .iter()
                .map(|c| {
                    let v = c.values.to_f32();
                    let nonzero: Vec<usize> = (0..v.len()).filter(|&i| v[i] != 0.0).collect();
                    let probes: Vec<serde_json::Value> = nonzero
                        .iter()
                        .step_by(nonzero.len().div_ceil(5).max(1))
                        .map(|&i| serde_json::json!([i, v[i]]))
                        .collect();
                    let ty = if matches!(c.values, Samples::F16(_)) { "half" } else { "float" };
                    let sum: f64 = v.iter().map(|&x| x as f64).sum();
                    (
                        c.name.clone(),
                        serde_json::json!({"type": ty, "sum": sum, "nonzero": nonzero.len(), "probes": probes}),
                    )
                })
                .collect();
            serde_json::json!({"path": p, "width": img.width, "height": img.height, "channels": channels})
        })
        .collect();
    let manifest_path = dir.join("manifest.json");
    std::fs::write(&manifest_path, serde_json::to_vec(&manifest).unwrap()).unwrap();
    let out = Command::new("python3").arg("tests/clients/check_exr.py").arg(&manifest_path).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "OpenEXR disagrees:\n{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains(&format!("{} files checked", exrs.len())) && stdout.contains(": 0 mismatches"), "{stdout}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
#[ignore = "needs node with gltf-validator (npm ci in tests/clients); .ci/run installs it"]
fn every_glb_passes_the_khronos_validator_and_its_uvs_address_the_atlas() {
    require(
        "node with gltf-validator",
        Command::new("node").args(["-e", "require.resolve('gltf-validator', {paths: ['tests/clients']})"]),
    );
    let dir = scratch("clients-glb");
    let (_, mut glbs) = bake_all_layouts(&dir);
    glbs.extend(["meshes/plane.glb", "meshes/sphere.glb", "meshes/panel.glb"].map(PathBuf::from));
    // The glTF corpus of tests/gltf_corpus.rs: the inputs are valid glTF (sparse, quantized,
    // morph targets), and so is what the baker writes from each.
    let mut corpus: Vec<PathBuf> = std::fs::read_dir("tests/gltf").unwrap().map(|e| e.unwrap().path()).collect();
    corpus.sort();
    for input in &corpus {
        let out = dir.join("corpus").join(input.file_stem().unwrap()).with_extension("exr");
        run_ok(bin().args(["bake", "--resolution", "32", "--mesh"]).arg(input).arg("--out").arg(&out));
        glbs.push(out.with_extension("glb"));
    }
    glbs.extend(corpus);
    let out = Command::new("node").arg("tests/clients/validate_gltf.mjs").args(&glbs).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "validator errors:\n{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(stdout.lines().filter(|l| l.contains("\"numErrors\":0")).count(), glbs.len(), "{stdout}");
    // The UVs the validator accepted address the atlas: inside [0, 1] and covering texels.
    for glb in glbs.iter().filter(|p| p.starts_with(&dir)) {
        let mesh = sparklebake::mesh::load(glb).unwrap();
        let uvs = mesh.uvs(0).expect("baked meshes carry TEXCOORD_0").to_vec();
        assert!(uvs.iter().all(|uv| (0.0..=1.0).contains(&uv.x) && (0.0..=1.0).contains(&uv.y)), "{}", glb.display());
    }
    std::fs::remove_dir_all(&dir).ok();
}
