//! The per-mesh stages: load the mesh, give it its atlas (its own UVs or an unwrap), and
//! rasterise the atlas into cells.

use crate::mesh::{self};
use crate::raster::Rasterizer;
use crate::scene::BakeJob;
use crate::sparkle::Model;
use crate::unwrap::{self, UnwrapError, UvMesh, UvMode};

use super::Clock;
use super::summary::{BakeError, Summary};

/// The stages up to the rasteriser, shared by every layer (and by merging).
pub(super) struct Prepared {
    pub(super) model: Model,
    pub(super) uv_mesh: UvMesh,
    pub(super) raster: Rasterizer,
    /// Why these UVs were used, for the summary and the sidecar.
    pub(super) uv_reason: String,
    /// The largest side of the mesh's bounding box, m.
    pub(super) extent_m: f32,
    /// The centre of the mesh's bounding box, world space, m.
    pub(super) centre: glam::DVec3,
}

/// Resolution at which `--uv auto` measures how much a mesh's own UVs overlap.
pub(super) const OVERLAP_PROBE: u32 = 512;

pub(super) fn prepare(job: &BakeJob, summary: &mut Summary, clock: &mut Clock) -> Result<Prepared, BakeError> {
    // The model's tables do not depend on the mesh: they are built while it loads and unwraps.
    let (model, uv) = rayon::join(|| Model::new(&job.paint, job.settings), || load_and_unwrap(job, summary, clock));
    let (model, (uv_mesh, uv_reason, extent_m)) = (model?, uv?);
    let raster = Rasterizer::new(&uv_mesh, job.resolution, job.gutter);
    let raster = if super::layout::writes_coverage(job) { raster } else { raster.without_coverage() };
    let (lo, hi) = uv_mesh
        .positions
        .iter()
        .fold((glam::Vec3::INFINITY, glam::Vec3::NEG_INFINITY), |(lo, hi), &p| (lo.min(p), hi.max(p)));
    let centre = if lo.is_finite() && hi.is_finite() { (0.5 * (lo + hi)).as_dvec3() } else { glam::DVec3::ZERO };
    Ok(Prepared { model, uv_mesh, raster, uv_reason, extent_m, centre })
}

/// The mesh with the UVs the bake uses, why those, and the mesh's extent (m).
pub(super) fn load_and_unwrap(
    job: &BakeJob,
    summary: &mut Summary,
    clock: &mut Clock,
) -> Result<(UvMesh, String, f32), BakeError> {
    let mut mesh = mesh::load(&job.mesh)?;
    if job.scale_m != 1.0 {
        mesh.positions.iter_mut().for_each(|p| *p *= job.scale_m);
    }
    if mesh.stats.morph_targets > 0 || mesh.stats.skins > 0 {
        summary.warnings.push(format!(
            "baked the rest pose: {} primitives have morph targets and {} nodes a skin, which are not applied",
            mesh.stats.morph_targets, mesh.stats.skins
        ));
    }
    if mesh.stats.degenerate_triangles > 0 {
        summary.warnings.push(format!("skipped {} degenerate triangles", mesh.stats.degenerate_triangles));
    }
    if mesh.stats.computed_normals > 0 {
        summary.warnings.push(format!(
            "computed area-weighted normals for {} primitives without NORMAL",
            mesh.stats.computed_normals
        ));
    }
    if mesh.stats.skipped_primitives > 0 {
        summary.warnings.push(format!("skipped {} point/line primitives", mesh.stats.skipped_primitives));
    }
    clock.lap(summary, "load");
    let unwrap_err = |error| BakeError::Unwrap { path: job.mesh.clone(), error };
    let own = || unwrap::unwrap(&mesh, job.resolution, job.padding);
    let chosen = match job.uv {
        UvMode::Unwrap => (own(), "--uv unwrap".to_string()),
        UvMode::Xatlas => {
            (unwrap::xatlas(&mesh, job.resolution, job.padding).map_err(unwrap_err)?, "--uv xatlas".into())
        }
        UvMode::Existing => {
            let set = job.uv_set.unwrap_or(0);
            let m = unwrap::existing(&mesh, set, job.resolution).map_err(unwrap_err)?;
            (m, format!("--uv existing: TEXCOORD_{set}"))
        }
        UvMode::Auto => {
            // Engines keep unique lightmap UVs in TEXCOORD_1: it is tried first. A set is taken
            // when every primitive has it, it lies in [0, 1] and it does not overlap itself (a
            // fraction of the atlas, which a coarse raster measures well enough).
            let sets = job.uv_set.map_or(vec![1, 0], |s| vec![s]);
            let mut why = Vec::new();
            let mut found = None;
            for set in sets {
                match unwrap::existing(&mesh, set, job.resolution) {
                    Ok(m) => {
                        let (covered, overlapping) = Rasterizer::new(&m, job.resolution.min(OVERLAP_PROBE), 0).claims();
                        if overlapping * 200 > covered {
                            let share = overlapping as f64 / covered.max(1) as f64;
                            why.push(format!("TEXCOORD_{set} overlaps itself ({:.1} % of its texels)", 100.0 * share));
                        } else {
                            let reason = format!("TEXCOORD_{set} lies in [0, 1] and does not overlap");
                            found = Some((m, reason));
                            break;
                        }
                    }
                    Err(UnwrapError::NoUvs { set }) if set > 0 && job.uv_set.is_none() => {} // no lightmap set
                    Err(e) => why.push(e.short()),
                }
            }
            match found {
                Some((m, reason)) if why.is_empty() => (m, reason),
                Some((m, reason)) => (m, format!("{reason} ({})", why.join("; "))),
                None => (own(), format!("{}; unwrapped", why.join("; "))),
            }
        }
    };
    clock.lap(summary, "unwrap");
    Ok((chosen.0, chosen.1, mesh.extent_m()))
}

/// Extents and texel sizes beyond which a mesh is likely not in metres.
pub(super) const MAX_EXTENT_M: f32 = 20.0;

pub(super) const MAX_TEXEL_MM: f64 = 20.0;

/// After the pass over the atlas: refuse an atlas without cells, warn about small texels and
/// overlapping UVs.
pub(super) fn check_cells(
    job: &BakeJob,
    prepared: &Prepared,
    summary: &mut Summary,
    area_m2: f64,
    overlapping: usize,
) -> Result<(), BakeError> {
    if summary.texels == 0 {
        if job.shard.is_some() {
            return Ok(()); // a shard's rows may be empty; the whole bake is checked unsharded
        }
        return Err(BakeError::Unwrap { path: job.mesh.clone(), error: UnwrapError::NoCells });
    }
    summary.texel_mm = (area_m2 / summary.texels as f64).sqrt() * 1e3;
    // glTF is in metres; a file authored in centimetres or inches bakes metre-sized texels.
    if prepared.extent_m > MAX_EXTENT_M || summary.texel_mm > MAX_TEXEL_MM {
        summary.warnings.push(format!(
            "the mesh is {:.1} m across and its texels are {:.1} mm: glTF is in metres; if the file is in centimetres, give --scale 0.01",
            prepared.extent_m, summary.texel_mm
        ));
    }
    if summary.texel_mm * 1e-3 < 10.0 * job.paint.flake_diameter_m {
        summary.warnings.push(format!(
            "texels are {:.3} mm, less than ten flake diameters ({:.3} mm): the model treats a cell as much larger than a flake; lower --resolution",
            summary.texel_mm,
            10.0 * job.paint.flake_diameter_m * 1e3
        ));
    }
    if prepared.uv_mesh.source.set().is_some() && overlapping > 0 {
        summary.warnings.push(format!(
            "{overlapping} texel centres are covered by overlapping UVs (the first triangle wins); use --uv unwrap for a unique atlas"
        ));
    }
    Ok(())
}
