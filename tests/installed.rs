//! The binary away from the source tree, as `cargo install --path .` leaves it: run from an
//! empty folder, the commands of the README find their sample meshes and three.js built in.

#[path = "common/cli.rs"]
mod cli;
use cli::{bin, run_ok, scratch};

#[test]
fn the_readme_commands_work_from_an_empty_folder() {
    let dir = scratch("installed");
    let here = |cmd: &mut std::process::Command| run_ok(cmd.current_dir(&dir));
    // `sparklebake bake`: the built-in sample panel into out/panel.exr.
    let said = here(bin().args(["bake", "--resolution", "128"]));
    assert!(said.contains("wrote out/panel.exr"), "{said}");
    for f in ["panel.exr", "panel.glb", "panel.png", "panel.json"] {
        assert!(dir.join("out").join(f).is_file(), "out/{f} missing");
    }
    // A mesh of one's own, a preset paint and a ring of lights.
    std::fs::copy("tests/gltf/plain.gltf", dir.join("grid.gltf")).unwrap();
    here(bin().args([
        "bake",
        "--mesh",
        "grid.gltf",
        "--paint",
        "gold",
        "--light-set",
        "ring:40:4",
        "--resolution",
        "64",
        "--out",
        "ring/grid.exr",
    ]));
    let sidecar: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("ring/grid.json")).unwrap()).unwrap();
    assert_eq!((sidecar["paint"].as_str(), sidecar["layers"].as_array().map(Vec::len)), (Some("gold"), Some(4)));
    // The viewer with the built-in three.js, and the preview.
    here(bin().args(["viewer", "ring/grid.exr", "--out", "view"]));
    for f in ["index.html", "mesh.glb", "layers.bin", "viewer.json", "three/build/three.module.min.js"] {
        assert!(dir.join("view").join(f).is_file(), "view/{f} missing");
    }
    here(bin().args(["preview", "out/panel.exr", "--size", "200"]));
    assert!(dir.join("out/panel.render.png").is_file());
    // The report's quick sweep, on its built-in meshes.
    let said = here(bin().args(["report", "--quick", "--out", "report"]));
    assert!(said.contains("non-finite values: 0"), "{said}");
    for f in ["report.csv", "report.md", "report.png"] {
        assert!(dir.join("report").join(f).is_file(), "report/{f} missing");
    }
    std::fs::remove_dir_all(&dir).ok();
}
