//! A bounded, seeded mutation fuzz of every parser that input reaches (glTF loader, paint and
//! scene files), run on stable Rust in every test run; `tests/fuzz/` holds the cargo-fuzz targets for
//! longer runs. Any panic fails the test and names the mutated input's seed.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use sparklebake::sparkle::random::mix64;

/// A deterministic mutation of `base`: bit flips, byte changes, insertions, deletions and
/// truncation, chosen by `seed`.
fn mutate(base: &[u8], seed: u64) -> Vec<u8> {
    let mut v = base.to_vec();
    let mut s = seed;
    let mut next = || {
        s = mix64(s);
        s
    };
    for _ in 0..1 + next() % 8 {
        if v.is_empty() {
            break;
        }
        let i = (next() % v.len() as u64) as usize;
        match next() % 6 {
            0 => v[i] ^= 1 << (next() % 8),
            1 => v[i] = next() as u8,
            2 => v.insert(i, next() as u8),
            3 => {
                v.remove(i);
            }
            4 => v.truncate(i),
            _ => {
                // Replace a digit run with an extreme number, where parsers meet their limits.
                let extremes: [&[u8]; 6] = [b"1e308", b"-0", b"4294967295", b"nan", b"-1", b"99999999999"];
                let e = extremes[(next() % 6) as usize];
                v.splice(i..(i + 1).min(v.len()), e.iter().copied());
            }
        }
    }
    v
}

fn no_panic(what: &str, seed: u64, f: impl FnOnce()) {
    let r = catch_unwind(AssertUnwindSafe(f));
    assert!(r.is_ok(), "{what}: mutation seed {seed} panicked");
}

#[test]
fn gltf_loader_survives_mutations() {
    let inputs = [
        "meshes/plane.glb",
        "meshes/sphere.glb",
        "tests/bad_inputs/index_out_of_range.gltf",
        "tests/bad_inputs/nan_position.gltf",
        // Sparse and quantized accessors: mutations reach their data through the base64 buffer.
        "tests/gltf/sparse.gltf",
        "tests/gltf/quantized_short.gltf",
        "tests/gltf/quantized_byte.gltf",
        // Meshopt compression: the codec's parameters in JSON, and gltfpack's own binary output.
        "tests/gltf/meshopt.gltf",
        "tests/gltf/meshopt_quantized.gltf",
        "tests/gltf/gltfpack_cc.glb",
    ];
    for input in inputs {
        let base = std::fs::read(input).unwrap();
        for seed in 0..1500u64 {
            let data = mutate(&base, seed ^ 0x9e37);
            no_panic(input, seed, || {
                let _ = sparklebake::mesh::load_slice(&data, Path::new(input));
            });
        }
    }
}

#[test]
fn paint_and_scene_parsers_survive_mutations() {
    let paint = std::fs::read("tests/bad_inputs/paint_unknown_key.toml").unwrap();
    let presets = b"name = \"x\"\n[flakes]\narea_per_volume_per_mm = 40.0\ndiameter_um = 20.0\narea_spread = 0.3\norientation_sigma_deg = 10.0\nf0 = [0.91, 0.92, 0.92]\ntransmittance = [0.0, 0.0, 0.0]\n[binder]\nior = 1.5\nthickness_um = 20.0\nabsorption_per_mm = [0.0, 0.0, 0.0]\nscattering_per_mm = [0.0, 0.0, 0.0]\n".to_vec();
    let scene = b"mesh = \"meshes/plane.glb\"\nresolution = 64\nseed = 3\nlayout = \"grid\"\nchannels = [\"rgb\", \"A\"]\nshard = \"1/4\"\nmax_memory = \"2G\"\n[light]\ndir = [[0, 1, 0], [0.5, 1, 0]]\nset = \"ring:30:4\"\nradius_deg = 0.5\npos = [1, 2, 3]\n[view]\nset = \"grid:2:3\"\ncamera = [[0, 1, 2]]\n[accuracy]\ntable_size = 512\ndepth_cutoff = 1e-6\n".to_vec();
    for seed in 0..3000u64 {
        for (what, base) in [("paint", &paint), ("preset text", &presets)] {
            let text = String::from_utf8_lossy(&mutate(base, seed)).into_owned();
            no_panic(what, seed, || {
                if let Ok(p) = sparklebake::paint::parse("fuzz.toml", &text, None) {
                    // A paint that parses must also build a model and evaluate cleanly.
                    let _ = sparklebake::sparkle::Model::new(&p, Default::default()).map(|m| {
                        m.brdf(
                            glam::DVec3::Y,
                            glam::DVec3::new(0.3, 1.0, 0.0).normalize(),
                            glam::DVec3::new(-0.3, 1.0, 0.0).normalize(),
                            sparklebake::sparkle::AngularRadius::from_deg(0.267, "x").unwrap(),
                        )
                    });
                }
            });
        }
        let text = String::from_utf8_lossy(&mutate(&scene, seed)).into_owned();
        no_panic("scene", seed, || {
            if let Ok(t) = sparklebake::config::parse_toml("fuzz.toml", &text) {
                if let Ok(o) = sparklebake::scene::Options::from_table("fuzz.toml", &t) {
                    let _ = o.build();
                }
            }
        });
    }
}
