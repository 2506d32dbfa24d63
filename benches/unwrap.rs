//! `cargo bench --bench unwrap`: sparklebake's own unwrap on generated props of about 16k, 250k
//! and 1M triangles and on the sample panel, at 1024 and 2048, against xatlas where it finishes
//! in about a minute. Prints the time, the charts, the utilization (texel centres covered, by
//! the bake's own rasteriser) and the density spread. `-- quick` runs the 16k prop only.

use std::time::Instant;

use sparklebake::mesh::Mesh;
use sparklebake::unwrap::{self, UvMesh};

fn mesh(s: sparklebake::shapes::Shape) -> Mesh {
    Mesh { positions: s.positions, normals: s.normals, triangles: s.triangles, ..Default::default() }
}

fn line(name: &str, how: &str, resolution: u32, secs: f64, uv: &UvMesh) {
    let set = sparklebake::raster::rasterize(uv, resolution, 0);
    let charts = uv.source.charts().unwrap_or(0);
    println!(
        "unwrap: {name:<22} {how:<7} at {resolution:>4}: {secs:7.3} s, {charts:>5} charts, utilization {:.3}, density spread {:.3}, overlapping texels {}",
        set.texels.len() as f64 / (resolution as f64).powi(2),
        unwrap::density_spread(uv),
        set.overlapping,
    );
}

/// Best of `runs` for the time; the mesh of the last run.
fn timed(runs: usize, f: impl Fn() -> UvMesh) -> (f64, UvMesh) {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..runs {
        let t = Instant::now();
        let uv = f();
        best = best.min(t.elapsed().as_secs_f64());
        out = Some(uv);
    }
    (best, out.expect("one run"))
}

/// The whole bake of `m` at 2048 (default paint, light and view, `--uv unwrap`), to put the
/// unwrap beside the other stages.
fn whole_bake(name: &str, m: &Mesh) {
    let dir = std::env::temp_dir().join(format!("sparklebake-unwrap-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let glb = dir.join("prop.glb");
    let uv = unwrap::unwrap(m, 1024, 4);
    std::fs::write(&glb, sparklebake::output::encode_glb(&uv, "prop")).expect("write the prop");
    let o = sparklebake::scene::Options {
        mesh: Some(glb),
        resolution: Some(2048),
        uv: Some("unwrap".into()),
        out: Some(dir.join("prop.exr")),
        ..Default::default()
    };
    let job = o.build().expect("valid options");
    let t = Instant::now();
    let s = sparklebake::job::run(&job).expect("the prop bakes");
    let total = t.elapsed().as_secs_f64();
    let unwrap: f64 = s.stages.iter().filter(|(n, _)| *n == "unwrap").map(|(_, t)| t).sum();
    let stages: Vec<String> = s.stages.iter().map(|(n, t)| format!("{n} {:.0} ms", t * 1e3)).collect();
    println!(
        "unwrap: whole bake of the {name} at 2048: {total:.3} s, unwrap {:.0} % of it ({})",
        100.0 * unwrap / total,
        stages.join(", ")
    );
    std::fs::remove_dir_all(&dir).ok();
}

fn main() {
    let quick = std::env::args().skip(1).any(|a| a == "quick");
    let panel = sparklebake::mesh::load(std::path::Path::new("meshes/panel.glb")).expect("the sample panel");
    let mut cases: Vec<(String, Mesh, bool)> = vec![("sample panel".into(), panel, true)];
    for (n, xatlas) in [(31u32, true), (122, false), (244, false)] {
        if quick && n > 31 {
            break;
        }
        let m = mesh(sparklebake::shapes::prop(n));
        cases.push((format!("prop of {} tris", m.triangles.len()), m, xatlas));
    }
    println!("unwrap: {} threads", rayon::current_num_threads());
    for (name, m, _) in cases.iter().skip(1) {
        whole_bake(name, m);
    }
    for (name, m, xatlas) in &cases {
        for resolution in [1024u32, 2048] {
            let runs = if m.triangles.len() > 500_000 { 2 } else { 3 };
            let (secs, uv) = timed(runs, || unwrap::unwrap(m, resolution, 4));
            line(name, "unwrap", resolution, secs, &uv);
            if *xatlas {
                let (secs, uv) = timed(1, || unwrap::xatlas(m, resolution, 4).expect("xatlas unwraps"));
                line(name, "xatlas", resolution, secs, &uv);
            }
        }
    }
}
