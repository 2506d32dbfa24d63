//! Arrays of lights and views: per-layer physics, the sidecar, and shards merged byte for byte.

use std::path::Path;

#[path = "common/cli.rs"]
mod cli;
use cli::{bin, run_ok, scratch};
use sparklebake::output::read_exr;
use sparklebake::scene::direction_set;

#[test]
fn hemisphere_array_keeps_the_identity_in_every_layer() {
    let dir = scratch("hemisphere");
    let out = dir.join("plane.exr");
    run_ok(
        bin()
            .args(["bake", "--mesh", "meshes/plane.glb", "--resolution", "256", "--light-set", "hemisphere:8"])
            .args(["--view-dir", "0.2,1,-0.1", "--float", "--out"])
            .arg(&out),
    );
    let exr = read_exr(&out).unwrap();
    let sidecar: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("plane.json")).unwrap()).unwrap();
    let layers = sidecar["layers"].as_array().unwrap();
    assert_eq!(layers.len(), 8);
    let dirs = direction_set("hemisphere:8", "test").unwrap();
    let coverage = exr.channel("A").unwrap();
    let cells: Vec<usize> = (0..coverage.len()).filter(|&i| coverage[i] > 0.0).collect();
    let m = cells.len() as f64;
    let mut sparkling = 0;
    for (layer, want_dir) in layers.iter().zip(&dirs) {
        let name = layer["name"].as_str().unwrap();
        let got: Vec<f64> = layer["light_dir"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert!((glam::DVec3::from_slice(&got) - *want_dir).length() < 1e-12, "{name}: {got:?}");
        for c in ["R", "G", "B"] {
            let l = exr.channel(&format!("{name}.{c}")).unwrap();
            let mean = exr.channel(&format!("{name}.mean.{c}")).unwrap();
            let (mut s1, mut s2, mut analytic) = (0.0, 0.0, 0.0);
            for &i in &cells {
                s1 += l[i] as f64;
                s2 += (l[i] as f64).powi(2);
                analytic += mean[i] as f64;
            }
            let (mean_l, analytic) = (s1 / m, analytic / m);
            if analytic == 0.0 {
                assert_eq!(s1, 0.0, "{name}: sparkles where the mean is zero");
                continue;
            }
            let se = ((s2 / m - mean_l * mean_l) / (m - 1.0)).sqrt();
            let z = (mean_l - analytic) / se;
            assert!(z.abs() < 4.0, "{name}.{c}: map mean {mean_l} vs analytic {analytic} ({z:.2} se)");
            sparkling += 1;
        }
    }
    assert!(sparkling >= 12, "only {sparkling} layer channels sparkle: the test would prove little");
    std::fs::remove_dir_all(&dir).ok();
}

fn assert_same_files(a: &Path, b: &Path) {
    let mut names: Vec<_> = std::fs::read_dir(a).unwrap().map(|e| e.unwrap().file_name()).collect();
    names.sort();
    assert!(names.len() >= 4, "{names:?}");
    for n in names {
        let (x, y) = (std::fs::read(a.join(&n)).unwrap(), std::fs::read(b.join(&n)).unwrap_or_default());
        assert!(x == y, "{n:?} differs between the single bake and the merged shards");
    }
}

/// Shards baked in separate processes and merged give the single bake's bytes, for layer
/// shards in every layout and for row shards of a single layer.
#[test]
fn merged_shards_equal_the_single_bake_byte_for_byte() {
    let cases: [(&str, &[&str], u32); 4] = [
        ("layers", &["--mesh", "meshes/plane.glb", "--light-set", "ring:40:5", "--view-set", "ring:60:2"], 3),
        ("grid", &["--mesh", "meshes/plane.glb", "--light-set", "ring:40:3", "--layout", "grid"], 2),
        ("files", &["--mesh", "meshes/plane.glb", "--light-set", "ring:40:3", "--layout", "files"], 3),
        ("rows", &["--mesh", "meshes/sphere.glb"], 4),
    ];
    for (name, args, n) in cases {
        let dir = scratch(&format!("shards-{name}"));
        let common = |cmd: &mut std::process::Command| {
            cmd.arg("bake").args(args).args(["--resolution", "96"]);
        };
        let mut single = bin();
        common(&mut single);
        run_ok(single.arg("--out").arg(dir.join("one/x.exr")));
        let mut shards = Vec::new();
        for i in 0..n {
            let path = dir.join(format!("shards/s{i}.exr"));
            let mut cmd = bin();
            common(&mut cmd);
            run_ok(cmd.args(["--shard", &format!("{i}/{n}"), "--out"]).arg(&path));
            shards.push(path);
        }
        shards.reverse(); // the order of the shard files does not matter
        run_ok(bin().arg("merge").arg("--out").arg(dir.join("merged/x.exr")).args(&shards));
        assert_same_files(&dir.join("one"), &dir.join("merged"));
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn merge_refuses_a_missing_or_foreign_shard() {
    let dir = scratch("merge-bad");
    let args = ["bake", "--mesh", "meshes/plane.glb", "--resolution", "32", "--light-set", "ring:30:4"];
    for i in 0..2 {
        run_ok(bin().args(args).args(["--shard", &format!("{i}/2"), "--out"]).arg(dir.join(format!("s{i}.exr"))));
    }
    run_ok(bin().args(args).args(["--seed", "2", "--shard", "1/2", "--out"]).arg(dir.join("other.exr")));
    let out = cli::run_fails(bin().args(["merge", "--out"]).arg(dir.join("m.exr")).arg(dir.join("s0.exr")));
    assert!(String::from_utf8_lossy(&out.stderr).contains("shard 1/2 is missing"));
    let out = cli::run_fails(
        bin().args(["merge", "--out"]).arg(dir.join("m.exr")).arg(dir.join("s0.exr")).arg(dir.join("other.exr")),
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("another scene"));
    assert!(!dir.join("m.exr").exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn scene_file_says_what_the_flags_say() {
    let dir = scratch("scene");
    let mesh = std::fs::canonicalize("meshes/plane.glb").unwrap();
    // The paint path in a scene file is relative to the scene file.
    std::fs::write(dir.join("p.toml"), "[flakes]\narea_per_volume_per_mm = 20\ndiameter_um = 30\n").unwrap();
    let scene = format!(
        "mesh = {:?}\npaint = \"p.toml\"\nresolution = 48\nseed = 4\n[light]\nset = \"ring:35:2\"\n[view]\ndir = [0.1, 1, 0]\n",
        mesh.display().to_string()
    );
    std::fs::write(dir.join("scene.toml"), scene).unwrap();
    run_ok(bin().args(["bake", "--scene"]).arg(dir.join("scene.toml")).arg("--out").arg(dir.join("a/x.exr")));
    run_ok(
        bin()
            .args(["bake", "--mesh"])
            .arg(&mesh)
            .args(["--paint"])
            .arg(dir.join("p.toml"))
            .args(["--resolution", "48", "--seed", "4", "--light-set", "ring:35:2", "--view-dir", "0.1,1,0", "--out"])
            .arg(dir.join("b/x.exr")),
    );
    let (a, b) = (read_exr(&dir.join("a/x.exr")).unwrap(), read_exr(&dir.join("b/x.exr")).unwrap());
    assert_eq!(a.channels, b.channels);
    assert!(a.channel("l01v00.R").is_some(), "two lights and one view make layers l00v00 and l01v00");
    // A flag overrides the file.
    run_ok(
        bin()
            .args(["bake", "--scene"])
            .arg(dir.join("scene.toml"))
            .args(["--seed", "5", "--out"])
            .arg(dir.join("c/x.exr")),
    );
    assert_ne!(read_exr(&dir.join("c/x.exr")).unwrap().channels, a.channels);
    std::fs::remove_dir_all(&dir).ok();
}

/// The grid layout holds each layer's maps in its tile, also when the tile height is not a
/// multiple of the EXR block height (blocks then straddle two rows of tiles, assembled from two
/// bands).
#[test]
fn grid_tiles_hold_the_layers_at_any_resolution() {
    let dir = scratch("grid-tiles");
    let (res, layers) = (40usize, 5usize);
    let bake = |layout: &str| {
        let out = dir.join(format!("{layout}/x.exr"));
        run_ok(
            bin()
                .args(["bake", "--mesh", "meshes/sphere.glb", "--resolution", "40", "--light-set", "ring:40:5"])
                .args(["--layout", layout, "--out"])
                .arg(&out),
        );
        out
    };
    let (grid, flat) = (read_exr(&bake("grid")).unwrap(), read_exr(&bake("layers")).unwrap());
    let mean = read_exr(&dir.join("grid/x.mean.exr")).unwrap();
    let (cols, rows) = (3usize, 2usize); // ceil(sqrt(5)) columns
    assert_eq!((grid.width as usize, grid.height as usize), (cols * res, rows * res));
    let names: Vec<String> = (0..layers).map(|i| format!("l{i:02}v00")).collect();
    let coverage = flat.channel("A").unwrap();
    let mut lit = 0;
    for (l, name) in names.iter().enumerate() {
        let (tx, ty) = (l % cols, l / cols);
        for (image, grid_channel, layer_channel) in
            [(&grid, "R", "R"), (&grid, "G", "G"), (&grid, "B", "B"), (&grid, "A", ""), (&mean, "G", "mean.G")]
        {
            let tile = image.channel(grid_channel).unwrap();
            let want = if layer_channel.is_empty() {
                coverage.clone()
            } else {
                flat.channel(&format!("{name}.{layer_channel}")).unwrap()
            };
            for y in 0..res {
                for x in 0..res {
                    let got = tile[(ty * res + y) * cols * res + tx * res + x];
                    assert_eq!(got, want[y * res + x], "layer {name} {grid_channel} at {x},{y}");
                    lit += usize::from(got > 0.0);
                }
            }
        }
    }
    assert!(lit > 1000, "the maps are empty");
    // The sixth tile has no layer: zero.
    let r = grid.channel("R").unwrap();
    assert!((0..res).all(|y| (0..res).all(|x| r[(res + y) * cols * res + 2 * res + x] == 0.0)));
    std::fs::remove_dir_all(&dir).ok();
}
