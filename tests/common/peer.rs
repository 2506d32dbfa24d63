//! The numpy peer (`benches/numpy_peer.py`, docs/MODEL.md transcribed straight into numpy) on the
//! cells of the curved panel under the default sun and view: shared by the bench that times the
//! bake stage against it and by the test that holds the bake's values to it.
#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

use glam::DVec3;
use rayon::prelude::*;
use sparklebake::scene::Options;

/// One bake of the panel and the peer's on the same cells.
pub struct Comparison {
    pub cells: usize,
    /// The bake stage alone, the fastest of the runs, s, and the threads it had: the layer set
    /// up and every band of the pass baked, in parallel, from cells rasterised beforehand.
    pub bake_s: f64,
    pub threads: usize,
    /// The bake's share of a whole bake's pass as its stage split tells it, s: the pass's wall
    /// time in proportion to the CPU time each stage took.
    pub split_bake_s: f64,
    /// The peer's fastest of three, s, on one thread.
    pub peer_s: f64,
    pub peer_sparkles: u64,
    /// Averages over the cells of mean.R and of R, 1/sr, with the standard error of R's.
    pub ours_mean: f64,
    pub peer_mean: f64,
    pub ours_r: (f64, f64),
    pub peer_r: (f64, f64),
}

/// Bakes the panel at `res` (the fastest of `runs`) into `dir` and runs the peer on its cells;
/// `Err` when Python lacks numpy (or the peer fails), with its last line.
pub fn compare(dir: &Path, res: u32, runs: usize) -> Result<Comparison, String> {
    let (light, view) = (DVec3::new(0.35, 0.45, 1.0).normalize(), DVec3::new(-0.3, 0.05, 1.0).normalize());
    let out = dir.join("panel.exr");
    let o = Options {
        resolution: Some(res),
        light_dir: Some(vec![light]),
        view_dir: Some(vec![view]),
        out: Some(out.clone()),
        ..Options::default()
    };
    let job = o.build().map_err(|e| e.to_string())?;
    let summary = sparklebake::job::run(&job).map_err(|e| e.to_string())?;
    let split_bake_s = summary.stages.iter().filter(|(n, _)| *n == "bake").map(|(_, t)| t).sum();
    // The same cells as the bake's: the panel unwrapped and rasterised as the pass does it.
    let panel = sparklebake::mesh::load(&job.mesh).map_err(|e| e.to_string())?;
    let mesh = sparklebake::unwrap::unwrap(&panel, res, job.padding);
    let raster = sparklebake::raster::Rasterizer::new(&mesh, res, job.gutter);
    let set = raster.band(0..res);
    // The bake stage timed alone over the pass's bands. A fresh setup each run: the layer's
    // table is made and its tiles built as the bake first meets them, as in a bake.
    let rows = sparklebake::job::PASS_ROWS;
    let bands: Vec<_> = (0..res).step_by(rows as usize).map(|y| raster.band(y..(y + rows).min(res))).collect();
    let model = sparklebake::sparkle::Model::new(&job.paint, job.settings).map_err(|e| e.to_string())?;
    let draw = job.draw(DVec3::ZERO); // one distant light and view: the centre places lamps only
    let quantities = job.channels.quantities();
    let mut bake_s = f64::INFINITY;
    for _ in 0..runs {
        let started = std::time::Instant::now();
        let setup = draw.setup(&model, &job.layers[0].layer, 0, &quantities);
        let planes: usize = bands
            .par_iter()
            .map_init(sparklebake::bake::Scratch::default, |scratch, band| {
                sparklebake::bake::bake_band(&model, band, &setup, &quantities, &draw, scratch).planes.len()
            })
            .sum();
        bake_s = bake_s.min(started.elapsed().as_secs_f64());
        assert_eq!(planes, bands.len() * quantities.len(), "every band baked every quantity");
    }
    let cells = set.cells();
    let mut bytes = Vec::with_capacity(cells.len() * 32);
    for t in cells {
        for v in [t.normal.x, t.normal.y, t.normal.z, t.area_m2] {
            bytes.extend_from_slice(&(v as f64).to_le_bytes());
        }
    }
    let file = dir.join("cells.f64");
    std::fs::write(&file, &bytes).map_err(|e| e.to_string())?;
    let image = sparklebake::output::read_exr(&out)?;
    let average = |name: &str| {
        let c = image.channels.iter().find(|c| c.name == name).expect("every channel is written");
        let v: Vec<f64> = cells
            .iter()
            .map(|t| match &c.values {
                sparklebake::samples::Samples::F16(v) => v[t.pixel as usize].to_f64(),
                sparklebake::samples::Samples::F32(v) => v[t.pixel as usize] as f64,
            })
            .collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64;
        (m, (var / v.len() as f64).sqrt())
    };
    let paint = &job.paint;
    let sigma_rad = match paint.orientation {
        sparklebake::paint::Orientation::Gaussian { sigma_rad } => sigma_rad,
        _ => return Err(format!("paint {}: the peer transcribes a Gaussian density only", paint.name)),
    };
    let (area_mean, _) = sparklebake::sparkle::truncated_normal_moments(paint.flake_area_m2, paint.flake_area_sd_m2);
    let params = serde_json::json!({
        "light": light.to_array(), "view": view.to_array(),
        "light_radius_rad": sparklebake::sparkle::AngularRadius::SUN_DEG.to_radians(), "seed": 1,
        "ior": paint.ior, "thickness_m": paint.thickness_m, "sigma_rad": sigma_rad,
        "ds_per_m": paint.ds_per_m, "nu_per_m3": paint.ds_per_m / area_mean,
        "area_mean_m2": paint.flake_area_m2, "area_sd_m2": paint.flake_area_sd_m2,
        "f0": paint.f0, "tp": paint.transmittance, "k": paint.absorption_per_m, "c1": paint.scattering_per_m,
        "bernoulli_below": job.settings.bernoulli_below, "cutoff_t": -job.settings.depth_cutoff.ln(),
    });
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/numpy_peer.py");
    let run = Command::new("python3").arg(script).arg(&file).arg(params.to_string()).output();
    let text = match run {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).into_owned(),
        Ok(o) => return Err(String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or("").to_string()),
        Err(e) => return Err(format!("python3: {e}")),
    };
    let f: Vec<f64> = text.split_whitespace().map(|w| w.parse().unwrap_or(f64::NAN)).collect();
    let [peer_s, n, sparkles, peer_r, peer_mean, peer_se] = f[..] else {
        return Err(format!("the peer printed `{}`", text.trim()));
    };
    if n as usize != cells.len() {
        return Err(format!("the peer read {n} cells of {}", cells.len()));
    }
    let (ours_mean, _) = average("mean.R");
    Ok(Comparison {
        cells: cells.len(),
        bake_s,
        threads: rayon::current_num_threads(),
        split_bake_s,
        peer_s,
        peer_sparkles: sparkles as u64,
        ours_mean,
        peer_mean,
        ours_r: average("R"),
        peer_r: (peer_r, peer_se),
    })
}
