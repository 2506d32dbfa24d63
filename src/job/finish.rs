//! The end of a bake: the sidecar and EXR metadata that say what each layer is, and the files
//! written, each under a temporary name and renamed.

use std::ops::Range;
use std::path::PathBuf;

use rayon::prelude::*;

use crate::bake::{Light, View};
use crate::output::{self, ShardPart, ShardRecord, Sidecar, SidecarLayer, WriteError};
use crate::scene::{BakeJob, Layout};

use super::layout::{OutFile, grid_shape, layer_file, sibling};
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
    // Every file is encoded, then written, on its own task: the EXRs' headers and blocks, the
    // mesh and the preview are independent, and each write waits on the disk (`sync_all`) more
    // than it computes.
    let encode = |f: OutFile, meta: &str| -> Result<(PathBuf, Vec<u8>), BakeError> {
        let bytes = f.writer.finish(meta).map_err(|e| WriteError::encoding(&f.path, e))?;
        Ok((f.path, bytes))
    };
    let out: Vec<Result<(PathBuf, Vec<u8>), BakeError>> = if let Some(shard) = job.shard {
        let record = ShardRecord {
            layer_stats: summary.layers.iter().map(|s| s.to_tuple()).collect(),
            layer_underflow: if summary.layers.iter().any(|s| s.underflow > 0) {
                summary.layers.iter().map(|s| (s.underflow, s.largest)).collect()
            } else {
                Vec::new()
            },
            scene: record(job),
            shard: ShardPart {
                count: shard.count,
                index: shard.index,
                layers: layer_ids.to_vec(),
                rows: rows.map(|r| [r.start, r.end]),
            },
        };
        let meta = serde_json::to_string(&record).expect("json of plain values");
        outcome.files.into_par_iter().map(|f| encode(f, &meta)).collect()
    } else {
        let Outcome { files, preview } = outcome;
        let meta = metadata(job, summary, None);
        let metas: Vec<String> = files
            .iter()
            .map(|f| match f.layer {
                Some(i) => metadata(job, summary, Some(i)),
                None => meta.clone(),
            })
            .collect();
        let sidecar = sibling(&job.out, "json");
        let name = job.mesh.file_stem().map_or("mesh".into(), |s| s.to_string_lossy().into_owned());
        let glb = || Ok((sibling(&job.out, "glb"), output::encode_glb(&prepared.uv_mesh, &name)));
        let png = || {
            preview.map(|p| {
                // R, G, B and mean.G interleaved, read in place: copies of the channels would
                // cost more in fresh pages than the tone mapping.
                let white = p.sums.iter().map(|s| s[3]).fold(0.0f32, f32::max);
                let path = sibling(&job.out, "png");
                match output::encode_png(p.w as u32, p.h as u32, &p.sums, if white > 0.0 { white } else { 1.0 }) {
                    Ok(png) => Ok((path, png)),
                    Err(e) => Err(WriteError::encoding(&path, e).into()),
                }
            })
        };
        let ((glb, png), exrs) = rayon::join(
            || rayon::join(glb, png),
            || files.into_par_iter().zip(metas).map(|(f, meta)| encode(f, &meta)).collect::<Vec<_>>(),
        );
        let mut out: Vec<_> = std::iter::once(glb).chain(png).collect();
        out.push(Ok((sidecar, meta.into_bytes())));
        out.extend(exrs);
        out
    };
    // Nothing is written unless every file encoded. A failed write names the first file in the
    // list that failed; the others stay whole, written under a temporary name and renamed.
    let out = out.into_iter().collect::<Result<Vec<_>, _>>()?;
    let written: Vec<Result<PathBuf, WriteError>> =
        out.into_par_iter().map(|(path, bytes)| output::write_atomic(&path, &bytes).map(|()| path)).collect();
    for path in written {
        summary.files.push(path?);
    }
    Ok(())
}

/// The sidecar and EXR metadata: what each layer is and how the maps were made. `only`
/// restricts the layer list to one (a file of the `files` layout).
pub(super) fn metadata(job: &BakeJob, summary: &Summary, only: Option<usize>) -> String {
    let (cols, _) = grid_shape(job.layers.len());
    let layers = job
        .layers
        .iter()
        .enumerate()
        .filter(|(i, _)| only.is_none_or(|o| o == *i))
        .map(|(i, l)| {
            let mut o = SidecarLayer { name: l.name.clone(), ..SidecarLayer::default() };
            match l.layer.light {
                Light::Directional { to_light, radius } => {
                    o.light_dir = Some(to_light.to_array());
                    o.light_radius_deg = Some(radius.rad().to_degrees());
                }
                Light::Sphere { position, radius_m } => {
                    o.light_pos = Some(position.to_array());
                    o.light_radius_m = Some(radius_m);
                }
            }
            match l.layer.view {
                View::Distant(d) => o.view_dir = Some(d.to_array()),
                View::Camera(c) => o.camera = Some(c.to_array()),
            }
            match job.layout {
                Layout::Grid => {
                    let (w, h) = (job.resolution, job.resolution);
                    o.tile = Some([(i % cols) as u32 * w, (i / cols) as u32 * h, w, h]);
                }
                Layout::Files => {
                    o.file = layer_file(&job.out, &l.name).file_name().map(|f| f.to_string_lossy().into_owned())
                }
                Layout::Layers => {
                    o.channel_prefix = Some(if job.layers.len() == 1 { String::new() } else { format!("{}.", l.name) })
                }
            }
            if let Some(s) = summary.layers.get(i) {
                o.sparkles = Some(s.sparkles);
                o.max_expected_per_texel = Some(s.max_expected);
                o.clamped = Some(s.clamped);
                o.central_limit_texels = Some(s.central_limit);
                o.underflow = s.underflow_matters().then_some(s.underflow);
            }
            o
        })
        .collect();
    Sidecar {
        channels: job.channels.names().iter().map(|c| c.to_string()).collect(),
        flakes: job.flakes.name().into(),
        generator: concat!("sparklebake ", env!("CARGO_PKG_VERSION")).into(),
        half: job.half,
        layers,
        layout: job.layout.name().into(),
        model: job.settings.depth_model.name().into(),
        paint: job.paint.name.clone(),
        resolution: job.resolution,
        scene: record(job),
        seed: job.seed,
        texel_mm: summary.texel_mm,
        texels: summary.texels,
        units: Sidecar::units(),
        uv: summary.uv.clone(),
    }
    .to_text()
}

/// The options a job was built from, as its outputs record them: without the keys that do not
/// change the maps.
pub(super) fn record(job: &BakeJob) -> toml::Table {
    let mut t = job.scene.clone();
    for key in ["out", "shard", "max_memory", "threads", "perf"] {
        t.remove(key);
    }
    t
}
