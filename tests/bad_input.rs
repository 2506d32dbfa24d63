//! Bad input ends with a non-zero exit, one line naming the problem, no panic, and the previous
//! output untouched. The corpus lives in `tests/bad_inputs/`.

use std::path::Path;

#[path = "common/cli.rs"]
mod cli;
use cli::{bin, scratch};

/// Runs `bake` with `args` and `--out OUT`, with an older bake already at OUT; checks the
/// failure and that every old file is byte-identical afterwards. Returns stderr.
fn fails_cleanly(args: &[&str], out_dir: &Path) -> String {
    let out = out_dir.join("x.exr");
    let old: Vec<(std::path::PathBuf, Vec<u8>)> = ["exr", "glb", "png", "json"]
        .iter()
        .map(|e| (out.with_extension(e), format!("old {e}").into_bytes()))
        .collect();
    for (p, b) in &old {
        std::fs::write(p, b).unwrap();
    }
    let o = bin().arg("bake").args(args).arg("--out").arg(&out).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!o.status.success(), "{args:?} succeeded");
    assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: not one line: {stderr}");
    assert!(stderr.starts_with("error: "), "{args:?}: {stderr}");
    for (p, b) in &old {
        assert_eq!(&std::fs::read(p).unwrap(), b, "{args:?} touched {}", p.display());
    }
    let left: Vec<_> = std::fs::read_dir(out_dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
    stderr
}

#[test]
fn broken_meshes_are_refused_with_their_reason() {
    let dir = scratch("bad-mesh");
    let cases = [
        ("truncated.glb", "cannot load glTF"),
        ("random_bytes.glb", "cannot load glTF"),
        ("not_json.gltf", "cannot load glTF"),
        ("missing_buffer.gltf", "nothere.bin is not beside the .gltf"),
        ("nan_position.gltf", "non-finite position"),
        ("index_out_of_range.gltf", "index 9 is out of range"),
        ("lines_only.gltf", "no triangles to bake"),
        ("degenerate_only.gltf", "2 degenerate triangles"),
        (
            "draco_required.gltf",
            "requires the glTF extension KHR_draco_mesh_compression, which sparklebake cannot decode",
        ),
        ("meshopt_truncated.gltf", "buffer view 0 (EXT_meshopt_compression) does not decode"),
        ("sparse_count_too_large.gltf", "has 30 sparse values for 25 elements"),
        ("accessor_past_buffer.gltf", "needs 4800 bytes"),
        // Regression: found by tests/mutations.rs; the gltf crate's validation panicked on it.
        ("attribute_names_missing_accessor.gltf", "malformed"),
        // Regression: found by cargo fuzz (target gltf); float indices reached unreachable!().
        ("fuzz_float_indices.glb", "which glTF does not allow there"),
        // Regression: found by cargo fuzz in CI; a count of 0 overflowed `count - 1` in the reader.
        ("fuzz_zero_count.gltf", "has count 0"),
        ("stride_below_element.gltf", "less than its 12-byte element"),
    ];
    for (file, says) in cases {
        let path = format!("tests/bad_inputs/{file}");
        let err = fails_cleanly(&["--mesh", &path, "--resolution", "32"], &dir);
        assert!(err.contains(&path) && err.contains(says), "{file}: {err}");
        // One short line: about 200 characters besides the path.
        assert!(err.trim().len() - path.len() <= 210, "{file}: {} characters: {err}", err.trim().len());
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_paint_and_scene_files_name_the_key() {
    let dir = scratch("bad-params");
    let cases: [(&[&str], &str); 7] = [
        (&["--paint", "tests/bad_inputs/paint_negative_density.toml"], "flakes.area_per_volume_per_mm"),
        (&["--paint", "tests/bad_inputs/paint_ior_zero.toml"], "binder.ior"),
        (&["--paint", "tests/bad_inputs/paint_unknown_key.toml"], "did you mean `flakes.orientation_sigma_deg`"),
        (&["--paint", "tests/bad_inputs/paint_nan.toml"], "NaN is out of range"),
        (&["--paint", "tests/bad_inputs/paint_bad_syntax.toml"], "line 1"),
        (&["--scene", "tests/bad_inputs/scene_unknown_key.toml"], "did you mean `light.radius_deg`"),
        (&["--scene", "tests/bad_inputs/scene_zero_direction.toml"], "light.dir"),
    ];
    refused_with(&cases, &dir);
    std::fs::remove_dir_all(&dir).ok();
}

/// Each case's flags, on the plane at 32 texels unless the case gives a resolution, fail
/// cleanly with a message containing the case's text.
fn refused_with(cases: &[(&[&str], &str)], dir: &Path) {
    for (args, says) in cases {
        let mut a = vec!["--mesh", "meshes/plane.glb"];
        if !args.contains(&"--resolution") {
            a.extend(["--resolution", "32"]);
        }
        a.extend_from_slice(args);
        let err = fails_cleanly(&a, dir);
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

#[test]
fn bad_flags_are_refused() {
    let dir = scratch("bad-flags");
    let cases: [(&[&str], &str); 16] = [
        (&["--resolution", "0"], "--resolution"),
        (&["--scale", "0"], "--scale"),
        (&["--scale", "-0.01"], "--scale"),
        (&["--uv-set", "40"], "--uv-set"),
        (&["--uv", "existing", "--uv-set", "1"], "the mesh has no TEXCOORD_1"),
        (&["--resolution", "99999"], "--resolution"),
        (&["--light-radius-deg", "0"], "radius 0 makes no sparkles"),
        (&["--light-radius-deg", "nan"], "--light-radius-deg"),
        (&["--light-dir", "0,0,0"], "zero vector"),
        (&["--light-dir", "nan,1,0"], "finite"),
        (&["--view-dir", "1,2"], "three"),
        (&["--channels", "R,Q"], "`Q` is not a channel"),
        (&["--shard", "3/2"], "--shard"),
        (&["--layout", "mosaic"], "--layout"),
        (&["--max-memory", "1K"], "more than the limit"),
        (&["--paint", "no-such-paint"], "no such paint file and no such preset"),
    ];
    refused_with(&cases, &dir);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn unwritable_output_is_a_clear_error_and_missing_folders_are_made() {
    let o = bin()
        .args(["bake", "--mesh", "meshes/plane.glb", "--resolution", "16", "--out", "/proc/sparklebake/x.exr"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.starts_with("error: /proc/sparklebake") && !stderr.contains("panicked"),
        "{stderr}"
    );
    let dir = scratch("new-folders");
    let out = dir.join("a/b/c/x.exr");
    cli::run_ok(bin().args(["bake", "--mesh", "meshes/plane.glb", "--resolution", "16", "--out"]).arg(&out));
    assert!(out.is_file());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_input_mesh_is_never_overwritten_by_the_baked_one() {
    // `--out X.exr` writes `X.glb`; baking `X.glb` into `X.exr` beside it is refused, and the
    // input stays as it was.
    let dir = scratch("self-overwrite");
    let mesh = dir.join("x.glb");
    let bytes = std::fs::read("meshes/plane.glb").unwrap();
    std::fs::write(&mesh, &bytes).unwrap();
    let o = bin()
        .args(["bake", "--resolution", "32", "--mesh"])
        .arg(&mesh)
        .arg("--out")
        .arg(dir.join("x.exr"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.trim().lines().count() == 1 && err.contains("would overwrite the input mesh"), "{err}");
    assert_eq!(std::fs::read(&mesh).unwrap(), bytes);
    assert!(!dir.join("x.exr").exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// Output into a pipe closed by its reader (`| head`) ends the output, not the program with a
/// panic, for every command that prints more than a line.
#[test]
fn a_closed_pipe_is_not_a_panic() {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let exr = std::fs::read_dir(&golden)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "exr"))
        .expect("a golden EXR");
    let exr = exr.to_str().unwrap();
    let brdf = ["brdf", "--light-dir", "0.3,1,0.2", "--view-dir", "-0.2,1,0.1"];
    for args in [&brdf[..], &["diff", exr, exr]] {
        let mut child =
            bin().args(args).stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
        // Closed before the program has started writing.
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert_eq!(out.status.code(), Some(0), "{args:?}: {stderr}");
    }
}
