//! One bake from start to end: load → unwrap → rasterise → bake → write. Each stage hands a
//! plain value to the next; this module sequences them over the layers, times them, lays the
//! layers out in files, and joins shards baked elsewhere.

use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;

use crate::bake::{self, Draw, Flakes, Layer, LayerSetup, Light, Quantity, View};
use crate::config::ParamError;
use crate::mesh::{self, MeshError};
use crate::output::{self, Channel, EncodedRows, ExrWriter, HALF_MAX, Samples, WriteError};
use crate::paint::Paint;
use crate::raster::{self, Rasterizer, TexelSet};
use crate::scene::Options;
use crate::sparkle::{FlakeGrid, Model, Settings};
use crate::unwrap::{self, UnwrapError, UvMesh, UvMode};

/// How the layers of an array are laid out in files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// One EXR with channels `<layer>.R`, `<layer>.G`, ... and one shared `A`.
    Layers,
    /// One RGBA EXR with the layers as tiles of a grid (`X.mean.exr` beside it for the mean).
    Grid,
    /// One EXR per layer, `X.<layer>.exr`.
    Files,
}

impl Layout {
    pub fn name(self) -> &'static str {
        match self {
            Layout::Layers => "layers",
            Layout::Grid => "grid",
            Layout::Files => "files",
        }
    }
}

/// The channels written (and so computed).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelSet {
    pub rgb: [bool; 3],
    pub coverage: bool,
    pub count: bool,
    pub mean: [bool; 3],
}

impl ChannelSet {
    pub const ALL: ChannelSet = ChannelSet { rgb: [true; 3], coverage: true, count: true, mean: [true; 3] };

    /// From names `R G B A N mean.R mean.G mean.B` and the groups `rgb`, `mean`, `all`.
    pub fn parse(list: &[String]) -> Result<Self, ParamError> {
        let mut c = ChannelSet { rgb: [false; 3], coverage: false, count: false, mean: [false; 3] };
        for item in list.iter().flat_map(|s| s.split(',')).map(str::trim) {
            match item {
                "R" => c.rgb[0] = true,
                "G" => c.rgb[1] = true,
                "B" => c.rgb[2] = true,
                "A" => c.coverage = true,
                "N" => c.count = true,
                "mean.R" => c.mean[0] = true,
                "mean.G" => c.mean[1] = true,
                "mean.B" => c.mean[2] = true,
                "rgb" => c.rgb = [true; 3],
                "mean" => c.mean = [true; 3],
                "all" => c = ChannelSet::ALL,
                other => {
                    return Err(ParamError::new(
                        "--channels",
                        "",
                        format!(
                            "`{other}` is not a channel; use R, G, B, A, N, mean.R, mean.G, mean.B, rgb, mean or all"
                        ),
                    ));
                }
            }
        }
        if c == (ChannelSet { rgb: [false; 3], coverage: false, count: false, mean: [false; 3] }) {
            return Err(ParamError::new("--channels", "", "no channel asked for; give at least one"));
        }
        Ok(c)
    }

    /// The per-layer quantities to bake, in channel order.
    pub fn quantities(&self) -> Vec<Quantity> {
        let on = [self.rgb[0], self.rgb[1], self.rgb[2], self.count, self.mean[0], self.mean[1], self.mean[2]];
        Quantity::ALL.into_iter().zip(on).filter(|(_, on)| *on).map(|(q, _)| q).collect()
    }

    fn layer_names(&self) -> Vec<&'static str> {
        self.quantities().into_iter().map(Quantity::name).collect()
    }

    pub fn names(&self) -> Vec<&'static str> {
        let mut v = self.layer_names();
        if self.coverage {
            v.insert(0, "A");
        }
        v
    }
}

/// One layer of an array with its name (used in channel and file names).
#[derive(Debug, Clone, PartialEq)]
pub struct NamedLayer {
    pub name: String,
    pub layer: Layer,
}

/// A deterministic part of a bake: `index` of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

impl Shard {
    /// Parses `I/N` with `0 <= I < N`.
    pub fn parse(s: &str) -> Result<Shard, ParamError> {
        let bad = || {
            ParamError::new(
                "--shard",
                "",
                format!("`{s}` is not I/N with 0 <= I < N, e.g. 3/16 (batch engines give I as their array index)"),
            )
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (i.trim().parse::<u32>().map_err(|_| bad())?, n.trim().parse::<u32>().map_err(|_| bad())?);
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

/// Everything a bake needs, validated.
#[derive(Debug, Clone)]
pub struct BakeJob {
    pub mesh: PathBuf,
    /// Atlas width and height in texels.
    pub resolution: u32,
    pub uv: UvMode,
    /// Texels between xatlas charts.
    pub padding: u32,
    /// The `TEXCOORD_n` set to use (`None`: `--uv auto` tries 1, then 0; `--uv existing` 0).
    pub uv_set: Option<u32>,
    /// Metres per unit of the file (0.01 for a mesh authored in centimetres).
    pub scale_m: f32,
    /// Rings of gutter dilation around the charts.
    pub gutter: u32,
    pub paint: Paint,
    pub settings: Settings,
    pub layers: Vec<NamedLayer>,
    pub seed: u64,
    pub double_sided: bool,
    /// Half floats (default) or 32-bit floats in the EXR.
    pub half: bool,
    /// The EXR path; `X.glb`, `X.png` and `X.json` are written beside it.
    pub out: PathBuf,
    pub layout: Layout,
    pub channels: ChannelSet,
    pub shard: Option<Shard>,
    pub flakes: FlakeMode,
    /// Refuse bakes estimated to need more memory than this, bytes.
    pub max_memory: u64,
    /// The options this job was built from, recorded in the outputs (without the keys that do not
    /// change the maps: `out`, `shard`, `max_memory`, `threads`, `perf`).
    pub scene: toml::Table,
}

/// How sparkles are drawn across the layers of an array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlakeMode {
    /// One flake population per texel for every layer (the default for arrays).
    Coherent,
    /// Fresh sparkles per layer, as in the paper (the default for a single layer).
    Independent,
}

impl FlakeMode {
    pub fn name(self) -> &'static str {
        match self {
            FlakeMode::Coherent => "coherent",
            FlakeMode::Independent => "independent",
        }
    }
}

impl BakeJob {
    /// The draw shared by all layers. The coherent grid follows the median light size of the
    /// array (lamps: as seen from the origin), so it is the same for every shard.
    pub fn draw(&self) -> Draw {
        let flakes = match self.flakes {
            FlakeMode::Independent => Flakes::Independent,
            FlakeMode::Coherent => {
                let mut deltas: Vec<f64> = self
                    .layers
                    .iter()
                    .map(|l| match l.layer.light {
                        Light::Directional { radius, .. } => radius.rad(),
                        Light::Sphere { position, radius_m } => (radius_m / position.length().max(radius_m)).asin(),
                    })
                    .collect();
                deltas.sort_by(f64::total_cmp);
                Flakes::Coherent(FlakeGrid::for_light(deltas[deltas.len() / 2], self.paint.ior))
            }
        };
        Draw { seed: self.seed, flakes, double_sided: self.double_sided, half: self.half }
    }
}

/// Largest atlas side accepted.
pub const MAX_RESOLUTION: u32 = 16384;

/// Statistics of one layer, as the sidecar reports them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LayerStats {
    pub sparkles: f64,
    pub max_expected: f64,
    pub clamped: u64,
    /// Texels drawn from the central limit (`<N>` above the normal threshold).
    pub central_limit: u64,
}

impl LayerStats {
    /// Adds the statistics of another part of the same layer (a band, a shard).
    fn add(&mut self, other: &LayerStats) {
        self.sparkles += other.sparkles;
        self.max_expected = self.max_expected.max(other.max_expected);
        self.clamped += other.clamped;
        self.central_limit += other.central_limit;
    }

    /// As a shard's metadata holds it.
    fn to_json(self) -> serde_json::Value {
        serde_json::json!([self.sparkles, self.max_expected, self.clamped, self.central_limit])
    }

    fn from_json(v: &serde_json::Value) -> Self {
        LayerStats {
            sparkles: v[0].as_f64().unwrap_or(0.0),
            max_expected: v[1].as_f64().unwrap_or(0.0),
            clamped: v[2].as_u64().unwrap_or(0),
            central_limit: v[3].as_u64().unwrap_or(0),
        }
    }
}

impl From<&bake::LayerMaps> for LayerStats {
    fn from(m: &bake::LayerMaps) -> Self {
        LayerStats {
            sparkles: m.sparkles,
            max_expected: m.max_expected,
            clamped: m.clamped,
            central_limit: m.central_limit,
        }
    }
}

/// What a bake did.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    pub texels: usize,
    pub gutter_texels: usize,
    /// Mean texel side on the surface, mm.
    pub texel_mm: f64,
    pub layers: Vec<LayerStats>,
    pub stages: Vec<(&'static str, f64)>,
    /// Which UVs were used (for a shard, `utilization` counts its rows only).
    pub uv: UvReport,
    pub warnings: Vec<String>,
    pub files: Vec<PathBuf>,
}

impl Summary {
    /// Expected sparkles in the brightest texel of any layer.
    pub fn max_expected(&self) -> f64 {
        self.layers.iter().map(|l| l.max_expected).fold(0.0, f64::max)
    }
    pub fn sparkles(&self) -> f64 {
        self.layers.iter().map(|l| l.sparkles).sum()
    }
}

/// A failure at one stage of the bake.
#[derive(Debug)]
pub enum BakeError {
    Param(ParamError),
    Mesh(MeshError),
    Unwrap {
        path: PathBuf,
        error: UnwrapError,
    },
    Write(WriteError),
    /// A shard file that cannot be merged.
    Merge {
        path: PathBuf,
        reason: String,
    },
}

impl fmt::Display for BakeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BakeError::Param(e) => e.fmt(f),
            BakeError::Mesh(e) => e.fmt(f),
            BakeError::Unwrap { path, error } => write!(f, "{}: {error}", path.display()),
            BakeError::Write(e) => e.fmt(f),
            BakeError::Merge { path, reason } => {
                write!(f, "{}: cannot merge: {reason}", path.display())
            }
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

/// `X.exr` → `X.<ext>` beside it.
pub fn sibling(out: &Path, ext: &str) -> PathBuf {
    out.with_extension(ext)
}

/// Times the stages of a bake.
struct Clock(Instant);

impl Clock {
    fn lap(&mut self, summary: &mut Summary, stage: &'static str) {
        summary.stages.push((stage, self.0.elapsed().as_secs_f64()));
        self.0 = Instant::now();
    }
}

/// The stages up to the rasteriser, shared by every layer (and by merging).
struct Prepared {
    model: Model,
    uv_mesh: UvMesh,
    raster: Rasterizer,
    /// Why these UVs were used, for the summary and the sidecar.
    uv_reason: String,
    /// The largest side of the mesh's bounding box, m.
    extent_m: f32,
}

/// Which UVs a bake used and why, and how well they fill the atlas.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UvReport {
    /// `existing`, `unwrap` or `xatlas`.
    pub source: &'static str,
    /// The `TEXCOORD_n` set used, for existing UVs.
    pub set: Option<u32>,
    pub reason: String,
    /// Charts of an unwrap, islands of existing UVs.
    pub charts: u32,
    /// Fraction of the atlas's texel centres that are cells.
    pub utilization: f64,
    /// Area-weighted standard deviation of log2 of the texel area over the faces.
    pub density_spread: f64,
}

impl UvReport {
    fn new(prepared: &Prepared, texels: usize, resolution: u32) -> Self {
        let m = &prepared.uv_mesh;
        UvReport {
            source: m.source.name(),
            set: m.source.set(),
            reason: prepared.uv_reason.clone(),
            charts: m.source.charts().unwrap_or_else(|| unwrap::islands(m)),
            utilization: texels as f64 / (resolution as f64).powi(2),
            density_spread: unwrap::density_spread(m),
        }
    }

    fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "source": self.source,
            "set": self.set,
            "reason": self.reason,
            "charts": self.charts,
            "utilization": self.utilization,
            "density_spread": self.density_spread,
        })
    }
}

/// Resolution at which `--uv auto` measures how much a mesh's own UVs overlap.
const OVERLAP_PROBE: u32 = 512;

fn prepare(job: &BakeJob, summary: &mut Summary, clock: &mut Clock) -> Result<Prepared, BakeError> {
    // The model's tables do not depend on the mesh: they are built while it loads and unwraps.
    let (model, uv) = rayon::join(|| Model::new(&job.paint, job.settings), || load_and_unwrap(job, summary, clock));
    let (model, (uv_mesh, uv_reason, extent_m)) = (model?, uv?);
    let raster = Rasterizer::new(&uv_mesh, job.resolution, job.gutter);
    Ok(Prepared { model, uv_mesh, raster, uv_reason, extent_m })
}

/// The mesh with the UVs the bake uses, why those, and the mesh's extent (m).
fn load_and_unwrap(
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
                        let p = raster::rasterize(&m, job.resolution.min(OVERLAP_PROBE), 0);
                        if p.overlapping * 200 > p.texels.len() {
                            let share = p.overlapping as f64 / p.texels.len().max(1) as f64;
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
const MAX_EXTENT_M: f32 = 20.0;
const MAX_TEXEL_MM: f64 = 20.0;

/// After the pass over the atlas: refuse an atlas without cells, warn about small texels and
/// overlapping UVs.
fn check_cells(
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

/// Which layers, and which atlas rows, a shard bakes: layers round-robin when there are at
/// least as many layers as shards, else bands of rows of every layer.
fn shard_part(job: &BakeJob) -> (Vec<usize>, Option<Range<u32>>) {
    let all: Vec<usize> = (0..job.layers.len()).collect();
    match job.shard {
        None => (all, None),
        Some(s) if job.layers.len() >= s.count as usize => {
            (all.into_iter().filter(|i| i % s.count as usize == s.index as usize).collect(), None)
        }
        Some(s) => {
            let h = job.resolution as u64;
            let rows = (s.index as u64 * h / s.count as u64) as u32..((s.index as u64 + 1) * h / s.count as u64) as u32;
            (all, Some(rows))
        }
    }
}

/// Atlas rows per band of the pass: a multiple of the EXR block height, small enough that a
/// band's texels and planes stay in cache.
const PASS_ROWS: u32 = 32;

/// The bands of the pass: rows cut every [`PASS_ROWS`] and at the ends of a shard's rows.
fn pass_bands(resolution: u32, shard_rows: Option<&Range<u32>>) -> Vec<Range<u32>> {
    let mut cuts: Vec<u32> = (0..resolution).step_by(PASS_ROWS as usize).chain([resolution]).collect();
    if let Some(r) = shard_rows {
        cuts.extend([r.start, r.end]);
    }
    cuts.sort_unstable();
    cuts.dedup();
    cuts.windows(2).map(|w| w[0]..w[1]).collect()
}

/// Memory a bake needs at its peak, bytes: every output's compressed blocks, kept until the
/// metadata is known (at most the raw size: ZIP grows incompressible data by well under 1 %),
/// and the bands in flight.
pub fn estimate_memory(job: &BakeJob) -> u64 {
    let pixels = job.resolution as u64 * job.resolution as u64;
    let quantities = job.channels.quantities().len() as u64;
    let sample = if job.half { 2 } else { 4 };
    let layers = shard_part(job).0.len() as u64;
    let coverage = u64::from(job.channels.coverage);
    let channel_planes = match (job.layout, job.shard) {
        (Layout::Grid, None) => {
            let (cols, rows) = grid_shape(job.layers.len());
            (cols * rows) as u64 * 4 * 2
        }
        (_, Some(_)) => layers * quantities,
        (Layout::Files, None) => layers * (quantities + coverage),
        (Layout::Layers, None) => layers * quantities + coverage,
    };
    let outputs = pixels * channel_planes * sample * 101 / 100;
    let band_pixels = ((PASS_ROWS + 2 * job.gutter) as u64 * job.resolution as u64).min(pixels);
    let per_band = band_pixels * (std::mem::size_of::<crate::raster::Texel>() as u64 + 5)
        + band_pixels * (quantities * 4 + layers * quantities * sample) * 2;
    outputs + 2 * rayon::current_num_threads() as u64 * per_band
}

/// Half of the physical memory (from /proc/meminfo), or 8 GiB where that cannot be read.
pub fn default_memory_limit() -> u64 {
    let total_kib = std::fs::read_to_string("/proc/meminfo").ok().and_then(|m| {
        m.lines().find(|l| l.starts_with("MemTotal:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
    });
    total_kib.map_or(8 << 30, |k| k * 1024 / 2)
}

/// Runs the whole bake (or the part of it that `job.shard` names).
pub fn run(job: &BakeJob) -> Result<Summary, BakeError> {
    run_observed(job, &mut |_| {})
}

/// Where a bake is, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// The per-mesh stages (load, unwrap) begin.
    Preparing,
    /// The per-mesh stages are done.
    Prepared,
    /// Rows `done` of `of` are baked (every layer of them).
    Rows { done: u32, of: u32 },
}

/// [`run`], telling `observe` as each stage ends.
pub fn run_observed(job: &BakeJob, observe: &mut dyn FnMut(Progress)) -> Result<Summary, BakeError> {
    let need = estimate_memory(job);
    if need > job.max_memory {
        let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
        return Err(ParamError::new(
            "--max-memory",
            "",
            format!(
                "the bake needs about {:.1} GiB, more than the limit of {:.1} GiB; use --shard I/N, fewer --channels, a lower --resolution, or raise --max-memory",
                gib(need),
                gib(job.max_memory)
            ),
        )
        .into());
    }
    // `--out X.exr` writes `X.glb`: baking `X.glb` into `X.exr` in its folder would replace the
    // input with the baked copy.
    let same = |a: &Path, b: &Path| matches!((a.canonicalize(), b.canonicalize()), (Ok(a), Ok(b)) if a == b);
    if job.shard.is_none() && ["glb", "png", "json"].iter().any(|ext| same(&sibling(&job.out, ext), &job.mesh)) {
        return Err(ParamError::new(
            format!("--out {}", job.out.display()),
            "",
            format!(
                "would overwrite the input mesh {} with the baked one; give --out another name or folder",
                job.mesh.display()
            ),
        )
        .into());
    }
    let mut summary = Summary::default();
    let mut clock = Clock(Instant::now());
    observe(Progress::Preparing);
    let prepared = prepare(job, &mut summary, &mut clock)?;
    observe(Progress::Prepared);
    let (layer_ids, rows) = shard_part(job);
    let quantities = job.channels.quantities();
    let draw = job.draw();
    let setups: Vec<LayerSetup> = layer_ids
        .iter()
        .map(|&i| LayerSetup::new(&prepared.model, &job.layers[i].layer, i as u64, &quantities, &draw))
        .collect();
    let source = Source::Bake { draw, setups: &setups };
    let files = plan(job, &layer_ids)?;
    let outcome = pass(job, &prepared, &layer_ids, rows.as_ref(), &source, files, &mut summary, &mut clock, observe)?;
    for (l, stats) in summary.layers.iter().enumerate() {
        if stats.clamped > 0 {
            summary.warnings.push(format!(
                "layer {}: {} values exceed the half-float range and were clamped to {HALF_MAX}; use --float",
                job.layers[layer_ids[l]].name, stats.clamped
            ));
        }
    }
    finish(job, &prepared, &layer_ids, rows, outcome, &mut summary)?;
    clock.lap(&mut summary, "write");
    Ok(summary)
}

/// Where the values of a band's layers come from.
enum Source<'a> {
    /// Baked here.
    Bake { draw: Draw, setups: &'a [LayerSetup] },
    /// Read from shards: every layer of the job, its planes in quantity order.
    Shards(&'a [Vec<Channel>]),
}

/// One output EXR of the pass.
struct OutFile {
    path: PathBuf,
    writer: ExrWriter,
    content: Content,
    /// The layer whose file this is (the `files` layout): its metadata names only it.
    layer: Option<usize>,
}

enum Content {
    /// The coverage channel when asked for, then the quantities of the pass layers listed.
    Channels { coverage: bool, layers: Vec<usize> },
    /// The pass layers as tiles of a grid: three quantities as R, G, B, and the coverage as A.
    Grid { quantities: [Quantity; 3] },
}

/// The EXR files of a bake of `layers` (job layer ids), with their channels.
fn plan(job: &BakeJob, layers: &[usize]) -> Result<Vec<OutFile>, BakeError> {
    let quantities = job.channels.quantities();
    let (w, h) = (job.resolution, job.resolution);
    let names = |coverage: bool, ks: &[usize], prefixed: bool| -> Vec<String> {
        let mut v: Vec<String> = Vec::new();
        if coverage {
            v.push("A".into());
        }
        for &k in ks {
            let prefix = if prefixed { format!("{}.", job.layers[layers[k]].name) } else { String::new() };
            v.extend(quantities.iter().map(|q| format!("{prefix}{}", q.name())));
        }
        v
    };
    let file = |path: PathBuf, width: u32, height: u32, names: Vec<String>, content: Content, layer: Option<usize>| {
        let writer = ExrWriter::new(width, height, &names, job.half)
            .map_err(|reason| BakeError::Write(WriteError { path: path.clone(), reason }))?;
        Ok(OutFile { path, writer, content, layer })
    };
    let all: Vec<usize> = (0..layers.len()).collect();
    if job.shard.is_some() {
        let n = names(false, &all, true);
        return Ok(vec![file(job.out.clone(), w, h, n, Content::Channels { coverage: false, layers: all }, None)?]);
    }
    match job.layout {
        Layout::Layers => {
            let n = names(job.channels.coverage, &all, layers.len() > 1);
            let content = Content::Channels { coverage: job.channels.coverage, layers: all };
            Ok(vec![file(job.out.clone(), w, h, n, content, None)?])
        }
        Layout::Files => all
            .iter()
            .map(|&k| {
                let path = layer_file(&job.out, &job.layers[layers[k]].name);
                let content = Content::Channels { coverage: job.channels.coverage, layers: vec![k] };
                file(path, w, h, names(job.channels.coverage, &[k], false), content, Some(layers[k]))
            })
            .collect(),
        Layout::Grid => {
            let (cols, rows) = grid_shape(layers.len());
            let (gw, gh) = (cols as u32 * w, rows as u32 * h);
            let rgba: Vec<String> = ["R", "G", "B", "A"].map(String::from).to_vec();
            let mut files = Vec::new();
            if job.channels.rgb.iter().any(|&c| c) {
                let content = Content::Grid { quantities: [Quantity::R, Quantity::G, Quantity::B] };
                files.push(file(job.out.clone(), gw, gh, rgba.clone(), content, None)?);
            }
            if job.channels.mean.iter().any(|&c| c) {
                let content = Content::Grid { quantities: [Quantity::MeanR, Quantity::MeanG, Quantity::MeanB] };
                files.push(file(sibling(&job.out, "mean.exr"), gw, gh, rgba, content, None)?);
            }
            Ok(files)
        }
    }
}

/// What one band of the pass produced.
struct BandOut {
    rows: Range<u32>,
    encoded: Vec<(usize, EncodedRows)>,
    stats: Vec<LayerStats>,
    texels: usize,
    gutter: usize,
    area_m2: f64,
    overlapping: usize,
    /// Box sums of the preview rows the band touches (R, G, B, mean.G), from preview row `.0`.
    preview: Option<(usize, Vec<[f32; 4]>)>,
    /// CPU seconds spent rasterising, baking and compressing.
    cpu: [f64; 3],
}

/// What the pass leaves for writing.
struct Outcome {
    files: Vec<OutFile>,
    preview: Option<Preview>,
}

/// The preview image being summed, [`PREVIEW_MAX`] pixels on a side at most.
struct Preview {
    /// Atlas texels per preview pixel side.
    k: usize,
    w: usize,
    h: usize,
    sums: Vec<[f32; 4]>,
}

/// The pass over the atlas: band by band (bands in parallel), rasterise, bake every layer,
/// and compress the files' blocks; nothing of the whole atlas is held but compressed blocks.
#[allow(clippy::too_many_arguments)]
fn pass(
    job: &BakeJob,
    prepared: &Prepared,
    layers: &[usize],
    shard_rows: Option<&Range<u32>>,
    source: &Source,
    mut files: Vec<OutFile>,
    summary: &mut Summary,
    clock: &mut Clock,
    observe: &mut dyn FnMut(Progress),
) -> Result<Outcome, BakeError> {
    let started = Instant::now();
    let quantities = job.channels.quantities();
    let (w, h) = (job.resolution as usize, job.resolution as usize);
    let has = |q: Quantity| quantities.contains(&q);
    let preview_on =
        job.shard.is_none() && [Quantity::R, Quantity::G, Quantity::B, Quantity::MeanG].into_iter().all(has);
    let mut preview = preview_on.then(|| {
        let k = w.div_ceil(PREVIEW_MAX).max(1);
        Preview { k, w: w / k, h: h / k, sums: vec![[0.0; 4]; (w / k) * (h / k)] }
    });
    let preview_k = preview.as_ref().map(|p| (p.k, p.w, p.h));
    let mut cpu = [0.0f64; 3];
    let (mut area_m2, mut overlapping) = (0.0f64, 0usize);
    summary.layers = vec![LayerStats::default(); layers.len()];
    let bands = pass_bands(job.resolution, shard_rows);
    let needs_coverage = files.iter().any(|f| match f.content {
        Content::Channels { coverage, .. } => coverage,
        Content::Grid { .. } => true,
    });
    let task = |rows: &Range<u32>, scratch: &mut bake::Scratch, files: &[OutFile]| -> Result<BandOut, BakeError> {
        let t0 = Instant::now();
        let active = shard_rows.is_none_or(|r| r.start <= rows.start && rows.end <= r.end);
        let set = if active {
            prepared.raster.band(rows.clone())
        } else {
            TexelSet { width: job.resolution, height: job.resolution, rows: rows.clone(), ..TexelSet::default() }
        };
        let t1 = Instant::now();
        let mut stats = Vec::with_capacity(layers.len());
        let maps: Vec<Vec<(Quantity, Samples)>> = match source {
            Source::Bake { draw, setups } => setups
                .iter()
                .map(|setup| {
                    let m = bake::bake_band(&prepared.model, &set, setup, &quantities, draw, scratch);
                    stats.push(LayerStats::from(&m));
                    m.planes
                })
                .collect(),
            Source::Shards(planes) => {
                let range = rows.start as usize * w..rows.end as usize * w;
                layers
                    .iter()
                    .map(|&i| {
                        quantities.iter().zip(&planes[i]).map(|(&q, c)| (q, c.values.slice(range.clone()))).collect()
                    })
                    .collect()
            }
        };
        let t2 = Instant::now();
        let coverage = needs_coverage.then(|| {
            let mut v = vec![0.0f32; rows.len() * w];
            let offset = rows.start as usize * w;
            for t in set.cells() {
                v[t.pixel as usize - offset] = t.coverage;
            }
            Samples::from_f32(&v, job.half)
        });
        let encoded = encode_band(job, files, layers.len(), rows, &maps, coverage.as_ref())?;
        let preview = preview_k.map(|(k, pw, ph)| preview_sums(&maps[0], rows, w, k, pw, ph));
        let t3 = Instant::now();
        Ok(BandOut {
            rows: rows.clone(),
            encoded,
            stats,
            texels: set.cells().len(),
            gutter: set.gutter.len(),
            area_m2: set.area_m2(),
            overlapping: set.overlapping,
            preview,
            cpu: [(t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64(), (t3 - t2).as_secs_f64()],
        })
    };
    // A window of bands at a time, for progress. Every window ends waiting for its slowest
    // band; eight bands a thread keep that wait small (4096² panel: 2 a thread took 4 % longer
    // than 8 or 32), and memory grows little with the window, since a thread works on a band
    // at a time but for what it steals while it waits (peak 78, 83 and 90 MB for 2, 8 and 32).
    let window = 8 * rayon::current_num_threads();
    for group in bands.chunks(window) {
        let outs: Vec<Result<BandOut, BakeError>> =
            group.par_iter().map_init(bake::Scratch::default, |scratch, rows| task(rows, scratch, &files)).collect();
        for out in outs {
            let out = out?;
            for (f, rows) in out.encoded {
                let file = &mut files[f];
                file.writer.add(rows).map_err(|reason| WriteError { path: file.path.clone(), reason })?;
            }
            for (total, s) in summary.layers.iter_mut().zip(&out.stats) {
                total.add(s);
            }
            summary.texels += out.texels;
            summary.gutter_texels += out.gutter;
            area_m2 += out.area_m2;
            overlapping += out.overlapping;
            if let (Some(p), Some((p0, sums))) = (preview.as_mut(), out.preview) {
                for (dst, src) in p.sums[p0 * p.w..].iter_mut().zip(sums) {
                    for c in 0..4 {
                        dst[c] += src[c];
                    }
                }
            }
            for c in 0..3 {
                cpu[c] += out.cpu[c];
            }
            observe(Progress::Rows { done: out.rows.end, of: job.resolution });
        }
    }
    check_cells(job, prepared, summary, area_m2, overlapping)?;
    summary.uv = UvReport::new(prepared, summary.texels, job.resolution);
    // The three stages run fused on every thread: their wall time is split in proportion to
    // the CPU time each took.
    let wall = started.elapsed().as_secs_f64();
    let total: f64 = cpu.iter().sum::<f64>().max(1e-12);
    for (name, c) in ["raster", "bake", "compress"].into_iter().zip(cpu) {
        summary.stages.push((name, wall * c / total));
    }
    clock.0 = Instant::now();
    Ok(Outcome { files, preview })
}

/// The compressed blocks (and straddling lines) of one band for every output file.
fn encode_band(
    job: &BakeJob,
    files: &[OutFile],
    layer_count: usize,
    rows: &Range<u32>,
    maps: &[Vec<(Quantity, Samples)>],
    coverage: Option<&Samples>,
) -> Result<Vec<(usize, EncodedRows)>, BakeError> {
    let coverage = || coverage.expect("the coverage plane is made when a file writes it");
    let (w, h) = (job.resolution as usize, job.resolution as usize);
    let mut encoded = Vec::new();
    for (f, file) in files.iter().enumerate() {
        let err = |reason| BakeError::Write(WriteError { path: file.path.clone(), reason });
        match &file.content {
            Content::Channels { coverage: with_coverage, layers: ks } => {
                let mut planes: Vec<&Samples> = Vec::new();
                if *with_coverage {
                    planes.push(coverage());
                }
                for &k in ks {
                    planes.extend(maps[k].iter().map(|(_, s)| s));
                }
                encoded.push((f, file.writer.encode(rows.start as usize, &planes).map_err(err)?));
            }
            Content::Grid { quantities: group } => {
                // The band's rows of every tile row of the grid, tiles side by side.
                let (cols, grid_rows) = grid_shape(layer_count);
                let n = rows.len();
                for ty in 0..grid_rows {
                    let mut tiles: Vec<Samples> = (0..4).map(|_| Samples::zeros(cols * w * n, job.half)).collect();
                    for tx in 0..cols {
                        let Some(m) = maps.get(ty * cols + tx) else { continue };
                        let sources = group.map(|g| m.iter().find(|(q, _)| *q == g).map(|(_, s)| s));
                        for (tile, src) in tiles.iter_mut().zip(sources.into_iter().chain([Some(coverage())])) {
                            let Some(src) = src else { continue };
                            for y in 0..n {
                                tile.copy_from(y * cols * w + tx * w, src, y * w, w).map_err(err)?;
                            }
                        }
                    }
                    let planes: Vec<&Samples> = tiles.iter().collect();
                    encoded.push((f, file.writer.encode(ty * h + rows.start as usize, &planes).map_err(err)?));
                }
            }
        }
    }
    Ok(encoded)
}

/// Box sums (R, G, B, mean.G) of the preview rows that atlas `rows` touch, `k` texels per
/// preview pixel side, from preview row `.0` on.
fn preview_sums(
    maps: &[(Quantity, Samples)],
    rows: &Range<u32>,
    w: usize,
    k: usize,
    pw: usize,
    ph: usize,
) -> (usize, Vec<[f32; 4]>) {
    let get = |q: Quantity| maps.iter().find(|(p, _)| *p == q).map(|(_, s)| s).expect("preview quantities baked");
    let planes = [get(Quantity::R), get(Quantity::G), get(Quantity::B), get(Quantity::MeanG)];
    let p0 = rows.start as usize / k;
    let p1 = ((rows.end as usize).div_ceil(k)).min(ph).max(p0);
    let mut sums = vec![[0.0f32; 4]; (p1 - p0) * pw];
    let scale = 1.0 / (k * k) as f32;
    let mut line = vec![0.0f32; pw * k];
    for y in rows.start as usize..rows.end as usize {
        let py = y / k;
        if py >= ph {
            break;
        }
        let row = (y - rows.start as usize) * w;
        for (c, plane) in planes.iter().enumerate() {
            plane.read_into(row, &mut line);
            for (s, box_row) in sums[(py - p0) * pw..(py - p0 + 1) * pw].iter_mut().zip(line.chunks_exact(k)) {
                s[c] += box_row.iter().sum::<f32>() * scale;
            }
        }
    }
    (p0, sums)
}

/// Writes the EXRs with their metadata, and (for a whole bake) the mesh, the preview and the
/// sidecar.
fn finish(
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

/// `X.exr` → `X.<layer>.exr`.
pub fn layer_file(out: &Path, layer: &str) -> PathBuf {
    let stem = out.file_stem().map_or("out".into(), |s| s.to_string_lossy().into_owned());
    out.with_file_name(format!("{stem}.{layer}.exr"))
}

/// Grid of tiles for `n` layers: columns, rows.
fn grid_shape(n: usize) -> (usize, usize) {
    let cols = (n as f64).sqrt().ceil() as usize;
    (cols, n.div_ceil(cols))
}

/// Largest side of the preview PNG, pixels.
const PREVIEW_MAX: usize = 1024;

fn vec_json(v: glam::DVec3) -> serde_json::Value {
    serde_json::json!(v.to_array())
}

/// The sidecar and EXR metadata: what each layer is and how the maps were made. `layer`
/// restricts the layer list to one (a file of the `files` layout).
fn metadata(job: &BakeJob, summary: &Summary, only: Option<usize>) -> String {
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
fn record(job: &BakeJob) -> serde_json::Value {
    let mut t = job.scene.clone();
    t.remove("out");
    t.remove("shard");
    t.remove("max_memory");
    t.remove("threads");
    t.remove("perf");
    serde_json::to_value(&t).expect("toml converts to json")
}

/// Joins shard files into the outputs of the whole bake, byte-identical to baking on one
/// machine. The scene is read from the shards' metadata; `out` names the result.
pub fn merge(out: &Path, shards: &[PathBuf]) -> Result<Summary, BakeError> {
    let merge_err = |path: &Path, reason: String| BakeError::Merge { path: path.to_path_buf(), reason };
    let mut parts = Vec::new();
    for path in shards {
        let image = output::read_exr(path).map_err(|r| merge_err(path, r))?;
        let meta: serde_json::Value = image
            .metadata
            .as_deref()
            .and_then(|m| serde_json::from_str(m).ok())
            .filter(|m: &serde_json::Value| m.get("shard").is_some())
            .ok_or_else(|| merge_err(path, "not a shard (bake it with --shard I/N)".into()))?;
        parts.push((path.clone(), image, meta));
    }
    let Some((first_path, _, first)) = parts.first() else {
        return Err(merge_err(out, "no shard files given".into()));
    };
    let scene = first["scene"].clone();
    let count = first["shard"]["count"].as_u64().unwrap_or(0);
    let mut seen = vec![false; count as usize];
    for (path, _, meta) in &parts {
        if meta["scene"] != scene {
            return Err(merge_err(path, format!("baked from another scene than {}", first_path.display())));
        }
        let i = meta["shard"]["index"].as_u64().unwrap_or(u64::MAX) as usize;
        if meta["shard"]["count"].as_u64() != Some(count) || i >= seen.len() || std::mem::replace(&mut seen[i], true) {
            return Err(merge_err(path, "shard index repeated or out of range".into()));
        }
    }
    if let Some(missing) = seen.iter().position(|s| !s) {
        return Err(merge_err(out, format!("shard {missing}/{count} is missing; give every shard")));
    }
    let table: toml::Table = toml::Table::try_from(&scene).map_err(|e| merge_err(first_path, e.to_string()))?;
    let mut options = Options::from_table(&first_path.display().to_string(), &table)?;
    options.out = Some(out.to_path_buf());
    let job = options.build()?;

    let mut summary = Summary::default();
    let mut clock = Clock(Instant::now());
    let prepared = prepare(&job, &mut summary, &mut clock)?;
    let names = job.channels.layer_names();
    let size = (job.resolution as usize).pow(2);
    let mut planes: Vec<Vec<Channel>> = job
        .layers
        .iter()
        .map(|_| {
            names.iter().map(|n| Channel { name: n.to_string(), values: Samples::zeros(size, job.half) }).collect()
        })
        .collect();
    let mut stats = vec![LayerStats::default(); job.layers.len()];
    for (path, image, meta) in &parts {
        let ids: Vec<usize> = meta["shard"]["layers"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|v| v.as_u64())
            .map(|v| v as usize)
            .collect();
        let rows = meta["shard"]["rows"]
            .as_array()
            .map(|r| (r[0].as_u64().unwrap_or(0) as usize, r[1].as_u64().unwrap_or(0) as usize));
        let w = job.resolution as usize;
        let (lo, hi) = rows.map_or((0, size), |(a, b)| (a * w, b * w));
        if lo > hi || hi > size {
            return Err(merge_err(path, "rows out of the atlas".into()));
        }
        for (k, &i) in ids.iter().enumerate() {
            let layer = job.layers.get(i).ok_or_else(|| merge_err(path, format!("layer {i} is not in the scene")))?;
            for plane in &mut planes[i] {
                let src = image
                    .samples(&format!("{}.{}", layer.name, plane.name))
                    .ok_or_else(|| merge_err(path, format!("channel {}.{} missing", layer.name, plane.name)))?;
                if src.len() != size {
                    return Err(merge_err(path, "atlas size differs from the scene's".into()));
                }
                plane.values.copy_from(lo, src, lo, hi - lo).map_err(|e| merge_err(path, e))?;
            }
            stats[i].add(&LayerStats::from_json(&meta["layer_stats"][k]));
        }
    }
    let layer_ids: Vec<usize> = (0..job.layers.len()).collect();
    let files = plan(&job, &layer_ids)?;
    let outcome = pass(
        &job,
        &prepared,
        &layer_ids,
        None,
        &Source::Shards(&planes),
        files,
        &mut summary,
        &mut clock,
        &mut |_| {},
    )?;
    summary.layers = stats;
    finish(&job, &prepared, &layer_ids, None, outcome, &mut summary)?;
    clock.lap(&mut summary, "write");
    Ok(summary)
}
