//! Bake throughput: `cargo bench --bench bake`. Prints time per layer for arrays of 1, 16 and
//! 64 layers on the 1 m plane at 512x512, with the per-mesh stages shown apart, the throughput
//! target (2048x2048, 16 layers) and the 4096x4096 panel against the exr crate's write and
//! the reference OpenEXR library's (`benches/openexr_floor.py`, where Python has it);
//! `-- meshes`: a 16k-triangle closed mesh and the curved panel end to end; `-- raster`: the
//! rasteriser alone on those meshes; `-- peer`: the bake stage against its numpy peer; `-- far`
//! and `-- curved`: coherent flakes under lamps far from the origin and on the sphere;
//! `-- throughput`: the throughput target alone; `-- cycles`: the 16k-triangle mesh end to end
//! against Blender's Cycles baking a flake shader into the same atlas (`benches/cycles_peer.py`).
//! `-- meshes` and `-- throughput` also time the compression alone: the bake's writer encoding
//! the written file's channels again.

use std::time::Instant;

#[path = "../tests/common/peer.rs"]
mod peer;

use sparklebake::job;
use sparklebake::scene::Options;

fn bake(layers: usize, extra: impl FnOnce(&mut Options)) -> (f64, job::Summary) {
    let (secs, summary, ()) = bake_then(layers, extra, |_| ());
    (secs, summary)
}

/// [`bake`], then `after` on the EXR it wrote, before the bench's folder goes.
fn bake_then<T>(
    layers: usize,
    extra: impl FnOnce(&mut Options),
    after: impl FnOnce(&std::path::Path) -> T,
) -> (f64, job::Summary, T) {
    let dir = std::env::temp_dir().join(format!("sparklebake-bench-{}", std::process::id()));
    let mut o = Options {
        mesh: Some("meshes/plane.glb".into()),
        resolution: Some(512),
        light_set: Some(format!("hemisphere:{layers}")),
        view_dir: Some(vec![glam::DVec3::new(0.2, 1.0, -0.1)]),
        out: Some(dir.join("bench.exr")),
        ..Options::default()
    };
    extra(&mut o);
    let job = o.build().expect("valid bench options");
    let t0 = Instant::now();
    let summary = job::run(&job).expect("bench bake");
    let secs = t0.elapsed().as_secs_f64();
    let then = after(&job.out);
    std::fs::remove_dir_all(&dir).ok();
    (secs, summary, then)
}

/// The compression alone, the floor of the pass's compress stage: the EXR at `path` read back
/// and every row encoded again by the bake's writer (each block split, predicted and zlib'd, in
/// parallel), on a fresh writer each run; the fastest of three, s.
fn compression_alone(path: &std::path::Path) -> f64 {
    let image = sparklebake::output::read_exr(path).expect("the bench's own EXR");
    let names: Vec<String> = image.channels.iter().map(|c| c.name.clone()).collect();
    let planes: Vec<&sparklebake::samples::Samples> = image.channels.iter().map(|c| &c.values).collect();
    (0..3)
        .map(|_| {
            let writer = sparklebake::output::ExrWriter::new(image.width, image.height, &names, image.half)
                .expect("the file's own channels");
            let t0 = Instant::now();
            let rows = writer.encode(0, &planes).expect("the whole image");
            let secs = t0.elapsed().as_secs_f64();
            drop(rows);
            secs
        })
        .fold(f64::INFINITY, f64::min)
}

/// The fastest of `runs` whole bakes of `o`, seconds, with its summary.
fn best_of(runs: usize, o: &Options) -> (f64, job::Summary) {
    let job = o.build().expect("valid bench options");
    let mut best: Option<(f64, job::Summary)> = None;
    for _ in 0..runs {
        let t0 = Instant::now();
        let s = job::run(&job).expect("bench bake");
        let secs = t0.elapsed().as_secs_f64();
        if best.as_ref().is_none_or(|b| secs < b.0) {
            best = Some((secs, s));
        }
    }
    best.expect("at least one run")
}

fn stage(s: &job::Summary, name: &str) -> f64 {
    s.stages.iter().filter(|(n, _)| *n == name).map(|(_, t)| t).sum()
}

/// Coherent against independent flakes: 16 layers, a ring of lights 2 degrees apart.
fn coherence() {
    for flakes in ["independent", "coherent"] {
        let (_, s) = bake(16, |o| {
            o.light_set = None;
            o.light_dir = Some((0..16).map(|i| glam::DVec3::new(-0.35 + 0.035 * i as f64, 1.0, 0.05)).collect());
            o.flakes = Some(flakes.into());
        });
        let b = stage(&s, "bake");
        println!(
            "bake: {flakes:>11} flakes, 16 layers: {:6.1} ms per layer ({:.1} M texel-layers/s), {} sparkles",
            b / 16.0 * 1e3,
            (s.texels * 16) as f64 / b / 1e6,
            s.sparkles()
        );
    }
}

/// Coherent against independent flakes on a curved mesh, the sample sphere at 512x512 under a
/// ring of four lights 30 degrees up: every layer has a terminator, where the horizon cuts the
/// light disc (a texel there planned a million grid cells when its reach was the hemisphere).
fn curved_coherence() {
    let mut per_layer = Vec::new();
    for flakes in ["independent", "coherent"] {
        let (_, s) = bake(4, |o| {
            o.mesh = Some("meshes/sphere.glb".into());
            o.light_set = Some("ring:30:4".into());
            o.view_dir = None;
            o.flakes = Some(flakes.into());
        });
        let b = stage(&s, "bake");
        per_layer.push(b / 4.0);
        println!(
            "bake: sphere 512x512, ring of 4 lights at 30 degrees, {flakes:>11} flakes: {:6.1} ms per layer ({:.1} M texel-layers/s), {} sparkles",
            b / 4.0 * 1e3,
            (s.texels * 4) as f64 / b / 1e6,
            s.sparkles()
        );
    }
    println!("bake: sphere under a ring: coherent / independent = {:.2}", per_layer[1] / per_layer[0]);
}

/// Coherent against independent flakes under two lamps 10 cm above a 1 m plane 50 m from the
/// origin: the coherent grid is sized from the lamps as the mesh sees them (issue 14 measured
/// 50 to 400 times when it was sized from the origin).
fn far_lamp() {
    let dir = std::env::temp_dir().join(format!("sparklebake-far-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let mut gltf: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string("tests/gltf/plain.gltf").expect("corpus plane")).expect("json");
    gltf["nodes"][0]["translation"] = serde_json::json!([50.0, 0.0, 0.0]);
    let mesh = dir.join("far.gltf");
    std::fs::write(&mesh, gltf.to_string()).expect("write mesh");
    let mut times = Vec::new();
    for flakes in ["independent", "coherent"] {
        let (_, s) = bake(2, |o| {
            o.mesh = Some(mesh.clone());
            o.light_set = None;
            o.light_pos = Some(vec![glam::DVec3::new(50.0, 0.1, 0.0), glam::DVec3::new(50.1, 0.1, 0.0)]);
            o.light_radius_m = Some(0.02);
            o.flakes = Some(flakes.into());
        });
        let b = stage(&s, "bake");
        times.push(b);
        println!(
            "bake: lamps 10 cm above a plane 50 m from the origin, 512x512, 2 layers, {flakes:>11} flakes: {:7.1} ms per layer",
            b / 2.0 * 1e3
        );
    }
    println!("bake: lamps far from the origin: coherent / independent = {:.2}", times[1] / times[0]);
    std::fs::remove_dir_all(&dir).ok();
}

/// A 4096² single-layer bake of the sample panel end to end, against the exr crate alone
/// writing an EXR of the same size, channels, compression and content from memory (its own
/// high-level writer, as an application would use it): the floor of this job. Best of three.
fn floor() {
    use exr::prelude::*;
    let dir = std::env::temp_dir().join(format!("sparklebake-floor-{}", std::process::id()));
    let out = dir.join("panel.exr");
    let o = Options { resolution: Some(4096), out: Some(out.clone()), ..Options::default() };
    let (bake, s) = best_of(3, &o);
    let image = sparklebake::output::read_exr(&out).expect("read back");
    let channels: Vec<AnyChannel<FlatSamples>> = image
        .channels
        .iter()
        .map(|c| {
            let samples = match &c.values {
                sparklebake::samples::Samples::F16(v) => FlatSamples::F16(v.clone()),
                sparklebake::samples::Samples::F32(v) => FlatSamples::F32(v.clone()),
            };
            AnyChannel::new(c.name.as_str(), samples)
        })
        .collect();
    let encoding =
        Encoding { compression: Compression::ZIP16, blocks: Blocks::ScanLines, line_order: LineOrder::Increasing };
    let size = (image.width as usize, image.height as usize);
    let layer = Layer::new(size, LayerAttributes::default(), encoding, AnyChannels::sort(SmallVec::from_vec(channels)));
    let image = Image::from_layer(layer);
    let floor = (0..3)
        .map(|_| {
            let t1 = Instant::now();
            image.write().to_file(dir.join("floor.exr")).expect("write");
            t1.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min);
    let stages: Vec<String> = s.stages.iter().map(|(n, t)| format!("{n} {:.0} ms", t * 1e3)).collect();
    println!(
        "bake: panel 4096x4096, 1 layer, 8 half channels: end to end {bake:.3} s; exr crate alone writing the same EXR {floor:.3} s; ratio {:.2} ({})",
        bake / floor,
        stages.join(", ")
    );
    // The reference library, OpenEXR's C++ core through its Python bindings (CI installs them
    // for the client tests), with as many threads as the bake.
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/openexr_floor.py");
    let threads = rayon::current_num_threads().to_string();
    let reference = dir.join("openexr.exr");
    let run = std::process::Command::new("python3").arg(script).arg(&out).arg(&reference).arg(&threads).output();
    match run {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            let fields: Vec<&str> = text.split_whitespace().collect();
            let (secs, bytes, version) = (fields[0].parse::<f64>().unwrap_or(f64::NAN), fields[1], fields[2]);
            let ours = std::fs::metadata(&out).map_or(0, |m| m.len());
            println!(
                "bake: panel 4096x4096: OpenEXR {version} writing the same channels from memory, {threads} threads: {secs:.3} s ({bytes} bytes; ours {ours}); end to end / OpenEXR = {:.2}",
                bake / secs
            );
        }
        Ok(o) => println!(
            "bake: OpenEXR comparison skipped: {}",
            String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or("")
        ),
        Err(e) => println!("bake: OpenEXR comparison skipped: python3: {e}"),
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The throughput target: the 1 m plane at 2048x2048 with 16 layers, both flake modes; and
/// the same array on the generated 16k-triangle sphere, whose texels each have their own normal.
fn throughput() {
    let dir = std::env::temp_dir().join(format!("sparklebake-throughput-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("bench folder");
    let (sphere, triangles) = sphere_glb(&dir);
    let meshes = [("plane".to_string(), None), (format!("closed sphere of {triangles} triangles"), Some(sphere))];
    for (name, mesh) in &meshes {
        for flakes in ["independent", "coherent"] {
            let (_, s, alone) = bake_then(
                16,
                |o| {
                    o.resolution = Some(2048);
                    o.flakes = Some(flakes.into());
                    if let Some(m) = mesh {
                        o.mesh = Some(m.clone());
                    }
                },
                compression_alone,
            );
            let b = stage(&s, "bake");
            // Rasterising, baking and compressing run fused band by band; the pass is all three.
            let pass = b + stage(&s, "raster") + stage(&s, "compress");
            println!(
                "bake: {name} 2048x2048, 16 layers, {flakes} flakes: bake stage {b:.3} s = {:.1} M texel-layers/s on {} threads; whole pass with raster and compression {pass:.3} s = {:.1} M/s; compression alone {alone:.3} s",
                (s.texels * 16) as f64 / b / 1e6,
                rayon::current_num_threads(),
                (s.texels * 16) as f64 / pass / 1e6,
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The generated closed mesh of the floor (a UV sphere of 90 x 90 quads, 16k triangles, its own
/// UVs) written into `dir`: its path and its number of triangles.
fn sphere_glb(dir: &std::path::Path) -> (std::path::PathBuf, usize) {
    let s = sparklebake::shapes::sphere(0.5, 90);
    let glb =
        sparklebake::output::encode_triangles_glb(&s.positions, &s.normals, s.uvs.as_deref(), &s.triangles, "sphere");
    let sphere = dir.join("sphere16k.glb");
    sparklebake::output::write_atomic(&sphere, &glb).expect("bench mesh");
    (sphere, s.triangles.len())
}

/// The meshes of the floor: a generated closed mesh of 16k triangles with its own UVs (a UV
/// sphere, 90 x 90 quads) at 2048², and the curved panel (unwrapped) at 1024² and 2048², end to
/// end with the stage split (`cargo bench --bench bake -- meshes`).
fn meshes() {
    let dir = std::env::temp_dir().join(format!("sparklebake-meshes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("bench folder");
    let (sphere, triangles) = sphere_glb(&dir);
    let cases = [
        (format!("closed sphere of {triangles} triangles, own UVs"), sphere.clone(), 2048),
        ("curved panel, unwrapped".to_string(), "meshes/panel.glb".into(), 1024),
        ("curved panel, unwrapped".to_string(), "meshes/panel.glb".into(), 2048),
    ];
    for (name, mesh, res) in cases {
        let o =
            Options { mesh: Some(mesh), resolution: Some(res), out: Some(dir.join("bench.exr")), ..Options::default() };
        let (secs, s) = best_of(5, &o);
        let alone = compression_alone(&dir.join("bench.exr"));
        let stages: Vec<String> = s.stages.iter().map(|(n, t)| format!("{n} {:.0} ms", t * 1e3)).collect();
        let raster = stage(&s, "raster");
        println!(
            "bake: {name}, {res}x{res}, 1 layer: end to end {:.3} s (best of 5; {}); raster {:.0} M texels/s, bake stage {:.0} M texels/s; compression alone {:.0} ms",
            secs,
            stages.join(", "),
            s.texels as f64 / raster / 1e6,
            s.texels as f64 / stage(&s, "bake") / 1e6,
            alone * 1e3,
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The 16k-triangle sphere of `-- meshes` at 2048², end to end, against Blender's Cycles baking
/// a flake shader into the same atlas at one sample a texel (`benches/cycles_peer.py`), in one
/// sitting so that the ratio does not carry the machine's speed of the day
/// (`cargo bench --bench bake -- cycles`; skipped where Python lacks bpy).
fn cycles() {
    let dir = std::env::temp_dir().join(format!("sparklebake-cycles-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("bench folder");
    let (sphere, triangles) = sphere_glb(&dir);
    let res = 2048u32;
    let o = Options {
        mesh: Some(sphere.clone()),
        resolution: Some(res),
        out: Some(dir.join("bench.exr")),
        ..Options::default()
    };
    let (ours, _) = best_of(5, &o);
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/cycles_peer.py");
    let threads = rayon::current_num_threads().to_string();
    let run =
        std::process::Command::new("python3").arg(script).arg(&sphere).arg(res.to_string()).arg(&threads).output();
    match run {
        Ok(out) if out.status.success() => {
            let text = String::from_utf8_lossy(&out.stdout);
            let fields: Vec<&str> = text.lines().last().unwrap_or("").split_whitespace().collect();
            let secs = fields.first().and_then(|f| f.parse::<f64>().ok()).unwrap_or(f64::NAN);
            let version = fields.get(2).copied().unwrap_or("?");
            println!(
                "cycles: closed sphere of {} triangles, own UVs, {res}x{res}, {threads} threads: sparklebake end to end {ours:.3} s (best of 5); Blender {version} Cycles baking a flake shader, 1 sample a texel, the bake call alone {secs:.3} s (best of 3); Cycles / sparklebake = {:.1} (goal 20)",
                triangles,
                secs / ours,
            );
        }
        Ok(out) => println!(
            "cycles: comparison skipped: {}",
            String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("")
        ),
        Err(e) => println!("cycles: comparison skipped: python3: {e}"),
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The rasteriser alone, band by band as the pass runs it (windows of `WINDOW_BANDS_PER_THREAD`
/// bands of 32 rows a thread: the window's bands in parallel, each with its gutter, beside the
/// next window's first pass), on the 16k-triangle sphere and the unwrapped panel at 2048²:
/// covered texels per second of wall time.
fn raster() {
    use rayon::prelude::*;
    let res = 2048;
    let s = sparklebake::shapes::sphere(0.5, 90);
    let sphere = sparklebake::unwrap::UvMesh {
        positions: s.positions,
        normals: s.normals,
        uvs: s.uvs.expect("the sphere has UVs"),
        triangles: s.triangles,
        source: sparklebake::unwrap::UvSource::Existing { set: 0 },
    };
    let panel = sparklebake::mesh::load("meshes/panel.glb".as_ref()).expect("the sample panel");
    let panel = sparklebake::unwrap::unwrap(&panel, res, 4);
    for (name, mesh) in [("closed sphere, own UVs", &sphere), ("curved panel, unwrapped", &panel)] {
        let r = sparklebake::raster::Rasterizer::new(mesh, res, 4);
        let rows = job::PASS_ROWS;
        let bands: Vec<std::ops::Range<u32>> =
            (0..res).step_by(rows as usize).map(|y| y..(y + rows).min(res)).collect();
        let (mut best, mut texels) = (f64::INFINITY, 0);
        let spaces = std::sync::Mutex::new(Vec::<sparklebake::raster::TexelSet>::new());
        for _ in 0..7 {
            let t0 = std::time::Instant::now();
            let groups: Vec<_> = bands.chunks(job::WINDOW_BANDS_PER_THREAD * rayon::current_num_threads()).collect();
            let mut next = r.owners_for(groups[0]);
            texels = 0;
            for i in 0..groups.len() {
                let owners = next.take().expect("a window has bands");
                let count;
                (count, next) = rayon::join(
                    || {
                        // As the pass does: each band's cells reuse the space of a band before.
                        groups[i]
                            .par_iter()
                            .map(|b| {
                                let mut set = spaces.lock().unwrap().pop().unwrap_or_default();
                                r.band_into(&owners, b.clone(), &mut set);
                                let n = set.cells().len();
                                spaces.lock().unwrap().push(set);
                                n
                            })
                            .sum::<usize>()
                    },
                    || groups.get(i + 1).and_then(|g| r.owners_for(*g)),
                );
                texels += count;
            }
            best = best.min(t0.elapsed().as_secs_f64());
        }
        println!(
            "raster: {name}, {} triangles, {res}x{res}: {:.1} ms (best of 7) for {texels} texels = {:.0} M texels/s on {} threads",
            mesh.triangles.len(),
            best * 1e3,
            texels as f64 / best / 1e6,
            rayon::current_num_threads()
        );
    }
}

/// The bake stage against its numpy peer (`benches/numpy_peer.py`: the model transcribed straight
/// into numpy, on one thread) on the same cells of the curved panel at 1024² and 2048², under the
/// default sun and view: texels per second of each, and how far their means agree
/// (`cargo bench --bench bake -- peer`; skipped where Python lacks numpy).
fn peer() {
    let dir = std::env::temp_dir().join(format!("sparklebake-peer-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("bench folder");
    for res in [1024u32, 2048] {
        let c = match peer::compare(&dir, res, 5) {
            Ok(c) => c,
            Err(why) => return println!("peer: numpy comparison skipped: {why}"),
        };
        let (ours, theirs) = (c.cells as f64 / c.bake_s / 1e6, c.cells as f64 / c.peer_s / 1e6);
        println!(
            "peer: curved panel {res}x{res}, {} cells: bake stage alone {:.0} ms (best of 5) = {ours:.1} M texels/s on {} threads; numpy peer {:.0} ms = {theirs:.2} M texels/s on 1 thread; ratio {:.1}",
            c.cells,
            c.bake_s * 1e3,
            c.threads,
            c.peer_s * 1e3,
            ours / theirs,
        );
        println!(
            "peer:   the bake's share of a whole bake by its stage split: {:.0} ms = {:.1} M texels/s, ratio {:.1}",
            c.split_bake_s * 1e3,
            c.cells as f64 / c.split_bake_s / 1e6,
            c.cells as f64 / c.split_bake_s / 1e6 / theirs,
        );
        println!(
            "peer:   average over the cells of mean.R: ours {:.5e}, the peer's {:.5e} ({:+.1e} relative); of R: ours {:.4e} +- {:.1e}, the peer's {:.4e} +- {:.1e} ({} sparkles)",
            c.ours_mean,
            c.peer_mean,
            c.ours_mean / c.peer_mean - 1.0,
            c.ours_r.0,
            c.ours_r.1,
            c.peer_r.0,
            c.peer_r.1,
            c.peer_sparkles,
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

fn main() {
    if std::env::args().skip(1).any(|a| a == "raster") {
        raster();
        return;
    }
    if std::env::args().skip(1).any(|a| a == "meshes") {
        meshes();
        return;
    }
    // `cargo bench --bench bake -- panel` runs only the end-to-end panel against the floor (the
    // unwrap has a bench of its own: `cargo bench --bench unwrap`).
    if std::env::args().skip(1).any(|a| a == "panel") {
        floor();
        return;
    }
    if std::env::args().skip(1).any(|a| a == "cycles") {
        cycles();
        return;
    }
    if std::env::args().skip(1).any(|a| a == "peer") {
        peer();
        return;
    }
    if std::env::args().skip(1).any(|a| a == "far") {
        far_lamp();
        return;
    }
    if std::env::args().skip(1).any(|a| a == "curved") {
        curved_coherence();
        return;
    }
    if std::env::args().skip(1).any(|a| a == "throughput") {
        throughput();
        return;
    }
    let threads = rayon::current_num_threads();
    println!("bake: plane 512x512, all channels, half floats, layout layers, independent flakes, {threads} threads");
    for layers in [1usize, 16, 64] {
        // One flake mode for all three, so that only the number of layers changes.
        let (secs, s) = bake(layers, |o| o.flakes = Some("independent".into()));
        let per_mesh = stage(&s, "load") + stage(&s, "unwrap");
        // The raster runs once per band for every layer, fused with the bake and compression.
        let (bake, write) = (stage(&s, "bake"), stage(&s, "raster") + stage(&s, "compress") + stage(&s, "write"));
        println!(
            "bake: {layers:>3} layers: {secs:7.3} s total, per-mesh {:6.1} ms once, per layer {:6.1} ms bake + {:6.1} ms raster, compress, write ({:.1} M texel-layers/s baking)",
            per_mesh * 1e3,
            bake / layers as f64 * 1e3,
            write / layers as f64 * 1e3,
            (s.texels * layers) as f64 / bake / 1e6,
        );
    }
    coherence();
    curved_coherence();
    far_lamp();
    throughput();
    floor();
}
