//! The end of a bake: the sidecar and EXR metadata that say what each layer is, and the files
//! written, each under a temporary name and renamed.

use std::ops::Range;
use std::path::PathBuf;

use crate::bake::{Light, View};
use crate::output::{self, WriteError};
use crate::scene::{BakeJob, Layout};

use super::layout::{grid_shape, layer_file, sibling};
use super::pass::Outcome;
use super::prepare::Prepared;
use super::summary::{BakeError, Summary};

/// Writes the EXRs with their metadata, and (for a whole bake) the mesh, the preview and the
/// sidecar.
pub(super) fn finish(
    job: &BakeJob,
    prepared: &Prepared,
    layer_ids: &[usize],
    rows: Option<Range<u32>>,
    outcome: Outcome,
    summary: &mut Summary,
) -> Result<(), BakeError> {
    let mut out: Vec<(PathBuf, Vec<u8>)> = Vec::new();
    if let Some(shard) = job.shard {
        let stats: Vec<serde_json::Value> = summary.layers.iter().map(|s| s.to_json()).collect();
        let meta = serde_json::json!({
            "scene": record(job),
            "shard": {"index": shard.index, "count": shard.count, "layers": layer_ids, "rows": rows.map(|r| [r.start, r.end])},
            "layer_stats": stats,
        })
        .to_string();
        for f in outcome.files {
            let bytes = f.writer.finish(&meta).map_err(|reason| WriteError { path: f.path.clone(), reason })?;
            out.push((f.path, bytes));
        }
    } else {
        let name = job.mesh.file_stem().map_or("mesh".into(), |s| s.to_string_lossy().into_owned());
        out.push((sibling(&job.out, "glb"), output::encode_glb(&prepared.uv_mesh, &name)));
        if let Some(p) = outcome.preview {
            let channel = |c: usize| p.sums.iter().map(|s| s[c]).collect::<Vec<f32>>();
            let (r, g, b, mean) = (channel(0), channel(1), channel(2), channel(3));
            let white = mean.iter().copied().fold(0.0f32, f32::max);
            let png = output::encode_png(p.w as u32, p.h as u32, [&r, &g, &b], if white > 0.0 { white } else { 1.0 })
                .map_err(|reason| WriteError { path: sibling(&job.out, "png"), reason })?;
            out.push((sibling(&job.out, "png"), png));
        }
        let meta = metadata(job, summary, None);
        out.push((sibling(&job.out, "json"), meta.clone().into_bytes()));
        for f in outcome.files {
            let meta = match f.layer {
                Some(i) => metadata(job, summary, Some(i)),
                None => meta.clone(),
            };
            let bytes = f.writer.finish(&meta).map_err(|reason| WriteError { path: f.path.clone(), reason })?;
            out.push((f.path, bytes));
        }
    }
    for (path, bytes) in out {
        output::write_atomic(&path, &bytes)?;
        summary.files.push(path);
    }
    Ok(())
}

pub(super) fn vec_json(v: glam::DVec3) -> serde_json::Value {
    serde_json::json!(v.to_array())
}

/// The sidecar and EXR metadata: what each layer is and how the maps were made. `layer`
/// restricts the layer list to one (a file of the `files` layout).
pub(super) fn metadata(job: &BakeJob, summary: &Summary, only: Option<usize>) -> String {
    let (cols, _) = grid_shape(job.layers.len());
    let layers: Vec<serde_json::Value> = job
        .layers
        .iter()
        .enumerate()
        .filter(|(i, _)| only.is_none_or(|o| o == *i))
        .map(|(i, l)| {
            let mut o = serde_json::json!({"name": l.name});
            match l.layer.light {
                Light::Directional { to_light, radius } => {
                    o["light_dir"] = vec_json(to_light);
                    o["light_radius_deg"] = radius.rad().to_degrees().into();
                }
                Light::Sphere { position, radius_m } => {
                    o["light_pos"] = vec_json(position);
                    o["light_radius_m"] = radius_m.into();
                }
            }
            match l.layer.view {
                View::Distant(d) => o["view_dir"] = vec_json(d),
                View::Camera(c) => o["camera"] = vec_json(c),
            }
            match job.layout {
                Layout::Grid => {
                    let (w, h) = (job.resolution, job.resolution);
                    o["tile"] = serde_json::json!([(i % cols) as u32 * w, (i / cols) as u32 * h, w, h]);
                }
                Layout::Files => {
                    o["file"] =
                        layer_file(&job.out, &l.name).file_name().map(|f| f.to_string_lossy().into_owned()).into()
                }
                Layout::Layers => {
                    o["channel_prefix"] =
                        if job.layers.len() == 1 { String::new() } else { format!("{}.", l.name) }.into()
                }
            }
            if let Some(s) = summary.layers.get(i) {
                o["sparkles"] = s.sparkles.into();
                o["max_expected_per_texel"] = s.max_expected.into();
                o["clamped"] = s.clamped.into();
                o["central_limit_texels"] = s.central_limit.into();
            }
            o
        })
        .collect();
    let json = serde_json::json!({
        "generator": concat!("sparklebake ", env!("CARGO_PKG_VERSION")),
        "paint": job.paint.name,
        "seed": job.seed,
        "model": job.settings.depth_model.name(),
        "flakes": job.flakes.name(),
        "resolution": job.resolution,
        "layout": job.layout.name(),
        "half": job.half,
        "channels": job.channels.names(),
        "units": {
            "R,G,B": "sparkle luminance per unit illuminance E_perp, 1/sr (per unit illuminance at 1 m for a lamp)",
            "A": "texel coverage (0 in the gutter)",
            "N": "sparkles in the texel",
            "mean.R,mean.G,mean.B": "analytic mean of R,G,B: f_flake cos theta', 1/sr",
        },
        "texels": summary.texels,
        "texel_mm": summary.texel_mm,
        "uv": summary.uv.to_json(),
        "layers": layers,
        "scene": record(job),
    });
    serde_json::to_string_pretty(&json).expect("json of plain values") + "\n"
}

/// The scene record without the keys that do not change the maps.
pub(super) fn record(job: &BakeJob) -> serde_json::Value {
    let mut t = job.scene.clone();
    t.remove("out");
    t.remove("shard");
    t.remove("max_memory");
    t.remove("threads");
    t.remove("perf");
    serde_json::to_value(&t).expect("toml converts to json")
}
