//! One bake from start to end: load → unwrap → rasterise → bake → write. Each stage hands a
//! plain value to the next; this module only sequences them, times them, and names the output.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::bake::{self, Layer, Light, View};
use crate::config::ParamError;
use crate::mesh::{self, MeshError};
use crate::output::{self, Channel, HALF_MAX, WriteError};
use crate::paint::Paint;
use crate::raster::{self, TexelSet};
use crate::sparkle::{Model, Settings};
use crate::unwrap::{self, UnwrapError, UvMesh, UvMode, UvSource};

/// Everything a bake needs, validated.
#[derive(Debug, Clone)]
pub struct BakeJob {
    pub mesh: PathBuf,
    /// Atlas width and height in texels.
    pub resolution: u32,
    pub uv: UvMode,
    /// Texels between xatlas charts.
    pub padding: u32,
    /// Rings of gutter dilation around the charts.
    pub gutter: u32,
    pub paint: Paint,
    pub settings: Settings,
    pub layer: Layer,
    pub seed: u64,
    pub double_sided: bool,
    /// Half floats (default) or 32-bit floats in the EXR.
    pub half: bool,
    /// The EXR path; `X.glb`, `X.png` and `X.json` are written beside it.
    pub out: PathBuf,
}

/// Largest atlas side accepted.
pub const MAX_RESOLUTION: u32 = 16384;

/// What a bake did.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    pub texels: usize,
    pub gutter_texels: usize,
    /// Mean texel side on the surface, mm.
    pub texel_mm: f64,
    /// Expected sparkles in the brightest texel (the highlight).
    pub max_expected: f64,
    pub sparkles: f64,
    /// Values above the largest half float, written clamped.
    pub clamped: usize,
    pub uv_source: Option<UvSource>,
    pub stages: Vec<(&'static str, f64)>,
    pub warnings: Vec<String>,
    pub files: Vec<PathBuf>,
}

/// A failure at one stage of the bake.
#[derive(Debug)]
pub enum BakeError {
    Param(ParamError),
    Mesh(MeshError),
    Unwrap { path: PathBuf, error: UnwrapError },
    Write(WriteError),
}

impl fmt::Display for BakeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BakeError::Param(e) => e.fmt(f),
            BakeError::Mesh(e) => e.fmt(f),
            BakeError::Unwrap { path, error } => write!(f, "{}: {error}", path.display()),
            BakeError::Write(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for BakeError {}

impl From<ParamError> for BakeError {
    fn from(e: ParamError) -> Self {
        BakeError::Param(e)
    }
}
impl From<MeshError> for BakeError {
    fn from(e: MeshError) -> Self {
        BakeError::Mesh(e)
    }
}
impl From<WriteError> for BakeError {
    fn from(e: WriteError) -> Self {
        BakeError::Write(e)
    }
}

/// Paths of the files written beside the EXR.
pub fn sibling(out: &Path, ext: &str) -> PathBuf {
    out.with_extension(ext)
}

/// Runs the whole bake.
pub fn run(job: &BakeJob) -> Result<Summary, BakeError> {
    let mut summary = Summary::default();
    let mut clock = Instant::now();
    let mut lap = |summary: &mut Summary, stage: &'static str| {
        summary.stages.push((stage, clock.elapsed().as_secs_f64()));
        clock = Instant::now();
    };
    if job.resolution == 0 || job.resolution > MAX_RESOLUTION {
        return Err(ParamError::new(
            "--resolution",
            "",
            format!("{} is not in [1, {MAX_RESOLUTION}]", job.resolution),
        )
        .into());
    }
    let model = Model::new(&job.paint, job.settings)?;
    let mesh = mesh::load(&job.mesh)?;
    if mesh.stats.degenerate_triangles > 0 {
        summary.warnings.push(format!(
            "skipped {} degenerate triangles",
            mesh.stats.degenerate_triangles
        ));
    }
    if mesh.stats.skipped_primitives > 0 {
        summary.warnings.push(format!(
            "skipped {} point/line primitives",
            mesh.stats.skipped_primitives
        ));
    }
    lap(&mut summary, "load");

    let unwrap_err = |error| BakeError::Unwrap {
        path: job.mesh.clone(),
        error,
    };
    let (uv_mesh, texels) = match job.uv {
        UvMode::Existing => {
            let m = unwrap::existing(&mesh).map_err(unwrap_err)?;
            let set = raster::rasterize(&m, job.resolution, job.gutter);
            if set.overlapping > 0 {
                summary.warnings.push(format!("{} texel centres are covered by overlapping UVs (the first triangle wins); use --uv xatlas for a unique atlas", set.overlapping));
            }
            (m, set)
        }
        UvMode::Xatlas => unwrap_and_raster(&mesh, job)?,
        UvMode::Auto => match unwrap::existing(&mesh) {
            Ok(m) => {
                let set = raster::rasterize(&m, job.resolution, job.gutter);
                // Overlapping UVs cannot hold one sparkle per surface point: unwrap instead.
                if set.overlapping * 200 > set.texels.len() {
                    summary
                        .warnings
                        .push("the mesh's UVs overlap; unwrapped with xatlas instead".into());
                    unwrap_and_raster(&mesh, job)?
                } else {
                    (m, set)
                }
            }
            Err(_) => unwrap_and_raster(&mesh, job)?,
        },
    };
    summary.uv_source = Some(uv_mesh.source);
    lap(&mut summary, "unwrap+raster");
    if texels.texels.is_empty() {
        return Err(unwrap_err(UnwrapError::Xatlas(
            "no texel centre is covered; raise --resolution".into(),
        )));
    }
    summary.texels = texels.texels.len();
    summary.gutter_texels = texels.gutter.len();
    summary.texel_mm = (texels.area_m2() / texels.texels.len() as f64).sqrt() * 1e3;
    if summary.texel_mm * 1e-3 < 10.0 * job.paint.flake_diameter_m {
        summary.warnings.push(format!(
            "texels are {:.3} mm, less than ten flake diameters ({:.3} mm): the model treats a cell as much larger than a flake; lower --resolution",
            summary.texel_mm,
            10.0 * job.paint.flake_diameter_m * 1e3
        ));
    }

    let values = bake::bake_layer(&model, &texels, &job.layer, 0, job.seed, job.double_sided);
    summary.sparkles = values.sparkles;
    summary.max_expected = values.max_expected;
    lap(&mut summary, "bake");

    let (channels, clamped) = layer_channels(&texels, &values, job.half);
    summary.clamped = clamped;
    if clamped > 0 {
        summary.warnings.push(format!("{clamped} values exceed the half-float range and were clamped to {HALF_MAX}; use --float"));
    }
    let preview_white = values.mean.iter().map(|m| m[1]).fold(0.0f32, f32::max);
    let preview = {
        let by_name = |n: &str| {
            channels
                .iter()
                .find(|c| c.name == n)
                .map(|c| c.values.as_slice())
                .unwrap_or(&[])
        };
        output::encode_png(
            texels.width,
            texels.height,
            [by_name("R"), by_name("G"), by_name("B")],
            if preview_white > 0.0 {
                preview_white
            } else {
                1.0
            },
        )
        .map_err(|e| WriteError {
            path: sibling(&job.out, "png"),
            reason: e,
        })?
    };
    let exr = output::encode_exr(
        texels.width,
        texels.height,
        channels,
        job.half,
        &sidecar(job, &summary),
    )
    .map_err(|e| WriteError {
        path: job.out.clone(),
        reason: e,
    })?;
    let name = job
        .mesh
        .file_stem()
        .map_or("mesh".into(), |s| s.to_string_lossy().into_owned());
    let files = [
        (
            sibling(&job.out, "glb"),
            output::encode_glb(&uv_mesh, &name),
        ),
        (sibling(&job.out, "png"), preview),
        (
            sibling(&job.out, "json"),
            sidecar(job, &summary).into_bytes(),
        ),
        (job.out.clone(), exr),
    ];
    for (path, bytes) in files {
        output::write_atomic(&path, &bytes)?;
        summary.files.push(path);
    }
    lap(&mut summary, "write");
    Ok(summary)
}

fn unwrap_and_raster(mesh: &mesh::Mesh, job: &BakeJob) -> Result<(UvMesh, TexelSet), BakeError> {
    let m =
        unwrap::unwrap(mesh, job.resolution, job.padding).map_err(|error| BakeError::Unwrap {
            path: job.mesh.clone(),
            error,
        })?;
    let set = raster::rasterize(&m, job.resolution, job.gutter);
    Ok((m, set))
}

/// The EXR channels of one layer, pixel-indexed, with gutter pixels repeating their cell.
/// Returns the number of values that a half float cannot hold.
fn layer_channels(set: &TexelSet, v: &bake::LayerValues, half: bool) -> (Vec<Channel>, usize) {
    let size = (set.width * set.height) as usize;
    let names = ["R", "G", "B", "A", "N", "mean.R", "mean.G", "mean.B"];
    let mut planes: Vec<Vec<f32>> = vec![vec![0.0; size]; names.len()];
    let put = |planes: &mut Vec<Vec<f32>>, pix: usize, i: usize, coverage: f32| {
        let vals = [
            v.luminance[i][0],
            v.luminance[i][1],
            v.luminance[i][2],
            coverage,
            v.count[i],
            v.mean[i][0],
            v.mean[i][1],
            v.mean[i][2],
        ];
        for (plane, x) in planes.iter_mut().zip(vals) {
            plane[pix] = x;
        }
    };
    for (i, t) in set.texels.iter().enumerate() {
        put(&mut planes, t.pixel as usize, i, t.coverage);
    }
    for &(pix, i) in &set.gutter {
        put(&mut planes, pix as usize, i as usize, 0.0);
    }
    let clamped = if half {
        planes.iter().flatten().filter(|&&x| x > HALF_MAX).count()
    } else {
        0
    };
    let channels = names
        .iter()
        .zip(planes)
        .map(|(n, values)| Channel {
            name: n.to_string(),
            values,
        })
        .collect();
    (channels, clamped)
}

fn sidecar(job: &BakeJob, summary: &Summary) -> String {
    let (light_dir, light_radius_deg, light_pos) = match job.layer.light {
        Light::Directional { to_light, radius } => (
            Some(to_light.to_array()),
            Some(radius.rad().to_degrees()),
            None,
        ),
        Light::Sphere { position, .. } => (None, None, Some(position.to_array())),
    };
    let (view_dir, camera) = match job.layer.view {
        View::Distant(d) => (Some(d.to_array()), None),
        View::Camera(p) => (None, Some(p.to_array())),
    };
    let json = serde_json::json!({
        "generator": concat!("sparklebake ", env!("CARGO_PKG_VERSION")),
        "paint": job.paint.name,
        "seed": job.seed,
        "model": job.settings.depth_model.name(),
        "resolution": job.resolution,
        "half": job.half,
        "channels": {
            "R,G,B": "sparkle luminance per unit illuminance E_perp, 1/sr",
            "A": "texel coverage (0 in the gutter)",
            "N": "sparkles in the texel",
            "mean.R,mean.G,mean.B": "analytic mean luminance per unit illuminance (f_flake cos theta'), 1/sr",
        },
        "layers": [{
            "name": "0",
            "light_dir": light_dir,
            "light_radius_deg": light_radius_deg,
            "light_pos": light_pos,
            "view_dir": view_dir,
            "camera": camera,
            "sparkles": summary.sparkles,
            "max_expected_per_texel": summary.max_expected,
        }],
        "texels": summary.texels,
        "texel_mm": summary.texel_mm,
    });
    serde_json::to_string_pretty(&json).expect("json of plain values") + "\n"
}
