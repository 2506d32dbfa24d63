//! One bake from start to end: load → unwrap → rasterise → bake → write. Each stage hands a
//! plain value to the next; this module sequences them over the layers, times them, lays the
//! layers out in files, and joins shards baked elsewhere.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::bake::{self, Draw, Flakes, Layer, Light, Quantity, View};
use crate::config::ParamError;
use crate::mesh::{self, MeshError};
use crate::output::{self, Channel, HALF_MAX, Samples, WriteError};
use crate::paint::Paint;
use crate::raster::{self, TexelSet};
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

/// What a bake did.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    pub texels: usize,
    pub gutter_texels: usize,
    /// Mean texel side on the surface, mm.
    pub texel_mm: f64,
    pub layers: Vec<LayerStats>,
    pub stages: Vec<(&'static str, f64)>,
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

/// The stages up to the texel set, shared by every layer (and by merging).
struct Prepared {
    model: Model,
    uv_mesh: UvMesh,
    texels: TexelSet,
}

fn prepare(job: &BakeJob, summary: &mut Summary, clock: &mut Clock) -> Result<Prepared, BakeError> {
    let model = Model::new(&job.paint, job.settings)?;
    let mesh = mesh::load(&job.mesh)?;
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
    let xatlas = |summary: &mut Summary, clock: &mut Clock| -> Result<(UvMesh, TexelSet), BakeError> {
        let m = unwrap::unwrap(&mesh, job.resolution, job.padding).map_err(unwrap_err)?;
        clock.lap(summary, "unwrap");
        let set = raster::rasterize(&m, job.resolution, job.gutter);
        Ok((m, set))
    };
    let (uv_mesh, texels) = match job.uv {
        UvMode::Xatlas => xatlas(summary, clock)?,
        UvMode::Existing | UvMode::Auto => match unwrap::existing(&mesh) {
            Ok(m) => {
                clock.lap(summary, "unwrap");
                let set = raster::rasterize(&m, job.resolution, job.gutter);
                // Overlapping UVs cannot hold one sparkle per surface point.
                if job.uv == UvMode::Auto && set.overlapping * 200 > set.texels.len() {
                    summary.warnings.push("the mesh's UVs overlap; unwrapped with xatlas instead".into());
                    xatlas(summary, clock)?
                } else {
                    if set.overlapping > 0 {
                        summary.warnings.push(format!(
                            "{} texel centres are covered by overlapping UVs (the first triangle wins); use --uv xatlas for a unique atlas",
                            set.overlapping
                        ));
                    }
                    (m, set)
                }
            }
            Err(e) if job.uv == UvMode::Existing => return Err(unwrap_err(e)),
            Err(_) => xatlas(summary, clock)?,
        },
    };
    clock.lap(summary, "raster");
    if texels.texels.is_empty() {
        return Err(unwrap_err(UnwrapError::Xatlas("no texel centre is covered; raise --resolution".into())));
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
    Ok(Prepared { model, uv_mesh, texels })
}

/// Which layers, and which atlas rows, a shard bakes: layers round-robin when there are at
/// least as many layers as shards, else bands of rows of every layer.
fn shard_part(job: &BakeJob) -> (Vec<usize>, Option<(u32, u32)>) {
    let all: Vec<usize> = (0..job.layers.len()).collect();
    match job.shard {
        None => (all, None),
        Some(s) if job.layers.len() >= s.count as usize => {
            (all.into_iter().filter(|i| i % s.count as usize == s.index as usize).collect(), None)
        }
        Some(s) => {
            let h = job.resolution as u64;
            let rows =
                ((s.index as u64 * h / s.count as u64) as u32, ((s.index as u64 + 1) * h / s.count as u64) as u32);
            (all, Some(rows))
        }
    }
}

/// Memory a bake needs at its peak, bytes: the texel set and owner map, the scratch planes, and
/// the layers held until they are written (one with the `files` layout), twice over for the
/// encoded file.
pub fn estimate_memory(job: &BakeJob) -> u64 {
    let pixels = job.resolution as u64 * job.resolution as u64;
    let quantities = job.channels.quantities().len() as u64 + 1;
    let sample = if job.half { 2 } else { 4 };
    let held = match (job.layout, job.shard) {
        (Layout::Files, None) => 1,
        _ => shard_part(job).0.len() as u64,
    };
    let texel_set = pixels * (std::mem::size_of::<crate::raster::Texel>() as u64 + 4 + 17);
    let layers = held * pixels * quantities * sample * 2;
    let grid = if job.layout == Layout::Grid { held * pixels * 4 * sample * 2 } else { 0 };
    texel_set + pixels * quantities * 4 + layers + grid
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
    /// The per-mesh stages (load, unwrap, raster) are done.
    Prepared,
    /// Layer `done` of `of` is baked.
    Layer { done: usize, of: usize },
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
                "the bake needs about {:.1} GiB, more than the limit of {:.1} GiB; use --layout files (one layer in memory at a time), --shard I/N, a lower --resolution, or raise --max-memory",
                gib(need),
                gib(job.max_memory)
            ),
        )
        .into());
    }
    let mut summary = Summary::default();
    let mut clock = Clock(Instant::now());
    let prepared = prepare(job, &mut summary, &mut clock)?;
    let set = &prepared.texels;
    let (layer_ids, rows) = shard_part(job);
    let needed = rows.map(|(a, b)| rows_needed(set, a, b));
    let quantities = job.channels.quantities();
    let draw = job.draw();
    let mut scratch = bake::Scratch::default();
    let streaming = job.layout == Layout::Files && job.shard.is_none();
    let mut planes: Vec<Vec<Channel>> = Vec::new();
    observe(Progress::Prepared);
    for (done, &i) in layer_ids.iter().enumerate() {
        let layer = &job.layers[i].layer;
        let maps = bake::bake_layer(
            &prepared.model,
            set,
            layer,
            i as u64,
            &quantities,
            &draw,
            needed.as_deref(),
            &mut scratch,
        );
        summary.layers.push(LayerStats {
            sparkles: maps.sparkles,
            max_expected: maps.max_expected,
            clamped: maps.clamped,
            central_limit: maps.central_limit,
        });
        let mut p: Vec<Channel> =
            maps.planes.into_iter().map(|(q, values)| Channel { name: q.name().to_string(), values }).collect();
        if let Some((a, b)) = rows {
            keep_rows(&mut p, set.width, a, b);
        }
        if streaming {
            // Each layer goes to its own file as soon as it is baked: memory stays one layer.
            let path = layer_file(&job.out, &job.layers[i].name);
            let keep = planes.is_empty().then(|| p.clone()); // the first layer, for the preview
            let bytes = encode(set, with_coverage(set, job, p), &metadata(job, &summary, Some(i)))?;
            output::write_atomic(&path, &bytes)?;
            summary.files.push(path);
            planes.extend(keep);
        } else {
            planes.push(p);
        }
        observe(Progress::Layer { done: done + 1, of: layer_ids.len() });
    }
    clock.lap(&mut summary, "bake");
    for (l, stats) in summary.layers.iter().enumerate() {
        if stats.clamped > 0 {
            summary.warnings.push(format!(
                "layer {}: {} values exceed the half-float range and were clamped to {HALF_MAX}; use --float",
                job.layers[layer_ids[l]].name, stats.clamped
            ));
        }
    }
    if let Some(shard) = job.shard {
        write_shard(job, &prepared, shard, &layer_ids, rows, planes, &mut summary)?;
    } else {
        write_outputs(job, &prepared, planes, &mut summary)?;
    }
    clock.lap(&mut summary, "write");
    Ok(summary)
}

/// Texels whose values a band of rows shows: its cells and the cells its gutter repeats.
fn rows_needed(set: &TexelSet, a: u32, b: u32) -> Vec<bool> {
    let in_rows = |pix: u32| (a..b).contains(&(pix / set.width));
    let mut needed: Vec<bool> = set.texels.iter().map(|t| in_rows(t.pixel)).collect();
    for &(pix, src) in &set.gutter {
        if in_rows(pix) {
            needed[src as usize] = true;
        }
    }
    needed
}

fn keep_rows(planes: &mut [Channel], width: u32, a: u32, b: u32) {
    for p in planes {
        p.values.zero_outside((a * width) as usize..(b * width) as usize);
    }
}

fn coverage_plane(set: &TexelSet, half: bool) -> Channel {
    let mut values = vec![0.0f32; (set.width * set.height) as usize];
    for t in &set.texels {
        values[t.pixel as usize] = t.coverage;
    }
    Channel { name: "A".into(), values: Samples::from_f32(&values, half) }
}

fn with_coverage(set: &TexelSet, job: &BakeJob, mut planes: Vec<Channel>) -> Vec<Channel> {
    if job.channels.coverage {
        planes.push(coverage_plane(set, job.half));
    }
    planes
}

fn encode(set: &TexelSet, channels: Vec<Channel>, metadata: &str) -> Result<Vec<u8>, WriteError> {
    encode_sized(set.width, set.height, channels, metadata, Path::new("exr"))
}

fn encode_sized(w: u32, h: u32, channels: Vec<Channel>, metadata: &str, path: &Path) -> Result<Vec<u8>, WriteError> {
    output::encode_exr(w, h, channels, metadata).map_err(|reason| WriteError { path: path.to_path_buf(), reason })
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

/// Writes the final layout, the mesh, the preview and the sidecar.
fn write_outputs(
    job: &BakeJob,
    prepared: &Prepared,
    planes: Vec<Vec<Channel>>,
    summary: &mut Summary,
) -> Result<(), BakeError> {
    let set = &prepared.texels;
    let mut files: Vec<(PathBuf, Vec<u8>)> = Vec::new();
    let name = job.mesh.file_stem().map_or("mesh".into(), |s| s.to_string_lossy().into_owned());
    files.push((sibling(&job.out, "glb"), output::encode_glb(&prepared.uv_mesh, &name)));
    if let Some(png) = preview(set, planes.first().map(Vec::as_slice).unwrap_or(&[]), &job.out)? {
        files.push((sibling(&job.out, "png"), png));
    }
    files.push((sibling(&job.out, "json"), metadata(job, summary, None).into_bytes()));
    let meta = metadata(job, summary, None);
    match job.layout {
        Layout::Files => {} // written while baking
        Layout::Layers => {
            let single = job.layers.len() == 1;
            let mut channels: Vec<Channel> = Vec::new();
            for (l, p) in job.layers.iter().zip(planes) {
                channels.extend(p.into_iter().map(|c| Channel {
                    name: if single { c.name } else { format!("{}.{}", l.name, c.name) },
                    values: c.values,
                }));
            }
            files.push((job.out.clone(), encode(set, with_coverage(set, job, channels), &meta)?));
        }
        Layout::Grid => {
            let (cols, rows) = grid_shape(job.layers.len());
            let (w, h) = (set.width as usize, set.height as usize);
            let coverage = coverage_plane(set, job.half);
            let tile = |group: [&str; 3]| -> Option<Vec<Channel>> {
                let mut out: Vec<Channel> = ["R", "G", "B", "A"]
                    .iter()
                    .map(|n| Channel { name: n.to_string(), values: Samples::zeros(cols * w * rows * h, job.half) })
                    .collect();
                let mut any = false;
                for (l, p) in planes.iter().enumerate() {
                    let (tx, ty) = (l % cols, l / cols);
                    let sources: Vec<Option<&Channel>> =
                        group.iter().map(|g| p.iter().find(|c| c.name == *g)).chain([Some(&coverage)]).collect();
                    for (k, src) in sources.into_iter().enumerate() {
                        let Some(src) = src else { continue };
                        any |= k < 3;
                        for y in 0..h {
                            let dst = (ty * h + y) * cols * w + tx * w;
                            out[k]
                                .values
                                .copy_from(dst, &src.values, y * w, w)
                                .expect("planes of one bake share a type");
                        }
                    }
                }
                any.then_some(out)
            };
            let (gw, gh) = ((cols * w) as u32, (rows * h) as u32);
            if let Some(c) = tile(["R", "G", "B"]) {
                files.push((job.out.clone(), encode_sized(gw, gh, c, &meta, &job.out)?));
            }
            if let Some(c) = tile(["mean.R", "mean.G", "mean.B"]) {
                let path = sibling(&job.out, "mean.exr");
                files.push((path.clone(), encode_sized(gw, gh, c, &meta, &path)?));
            }
        }
    }
    for (path, bytes) in files {
        output::write_atomic(&path, &bytes)?;
        summary.files.push(path);
    }
    Ok(())
}

/// The preview PNG of the first layer, when its colour and mean channels were baked.
/// The preview PNG of the first layer, when its colour and mean channels were baked; at most
/// [`PREVIEW_MAX`] pixels wide, box-filtered (the mean of a luminance map is exact under it).
fn preview(set: &TexelSet, planes: &[Channel], out: &Path) -> Result<Option<Vec<u8>>, WriteError> {
    let k = (set.width as usize).div_ceil(PREVIEW_MAX).max(1);
    let (w, h) = (set.width as usize / k, set.height as usize / k);
    let find = |n: &str| {
        planes.iter().find(|c| c.name == n).map(|c| {
            let mut small = vec![0.0f32; w * h];
            for (i, v) in small.iter_mut().enumerate() {
                let (x, y) = (i % w * k, i / w * k);
                let sum: f32 = (0..k * k).map(|j| c.values.get((y + j / k) * set.width as usize + x + j % k)).sum();
                *v = sum / (k * k) as f32;
            }
            small
        })
    };
    let (Some(r), Some(g), Some(b), Some(mean)) = (find("R"), find("G"), find("B"), find("mean.G")) else {
        return Ok(None);
    };
    let white = mean.iter().copied().fold(0.0f32, f32::max);
    let png = output::encode_png(w as u32, h as u32, [&r, &g, &b], if white > 0.0 { white } else { 1.0 })
        .map_err(|reason| WriteError { path: sibling(out, "png"), reason })?;
    Ok(Some(png))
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
            if let Some(s) = summary.layers.get(if only.is_some() { summary.layers.len() - 1 } else { i }) {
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

fn write_shard(
    job: &BakeJob,
    prepared: &Prepared,
    shard: Shard,
    layer_ids: &[usize],
    rows: Option<(u32, u32)>,
    planes: Vec<Vec<Channel>>,
    summary: &mut Summary,
) -> Result<(), BakeError> {
    let set = &prepared.texels;
    let mut channels = Vec::new();
    for (&i, p) in layer_ids.iter().zip(planes) {
        channels.extend(
            p.into_iter().map(|c| Channel { name: format!("{}.{}", job.layers[i].name, c.name), values: c.values }),
        );
    }
    let stats: Vec<serde_json::Value> = summary
        .layers
        .iter()
        .map(|s| serde_json::json!([s.sparkles, s.max_expected, s.clamped, s.central_limit]))
        .collect();
    let meta = serde_json::json!({
        "scene": record(job),
        "shard": {"index": shard.index, "count": shard.count, "layers": layer_ids, "rows": rows.map(|(a, b)| [a, b])},
        "layer_stats": stats,
    });
    let bytes = encode(set, channels, &meta.to_string())?;
    output::write_atomic(&job.out, &bytes)?;
    summary.files.push(job.out.clone());
    Ok(())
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
    let set = &prepared.texels;
    let names = job.channels.layer_names();
    let size = (set.width * set.height) as usize;
    let mut planes: Vec<Vec<Channel>> = job
        .layers
        .iter()
        .map(|_| {
            names.iter().map(|n| Channel { name: n.to_string(), values: Samples::zeros(size, job.half) }).collect()
        })
        .collect();
    summary.layers = vec![LayerStats::default(); job.layers.len()];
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
        let (lo, hi) = rows.map_or((0, size), |(a, b)| (a * set.width as usize, b * set.width as usize));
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
            let s = &meta["layer_stats"][k];
            let stats = &mut summary.layers[i];
            stats.sparkles += s[0].as_f64().unwrap_or(0.0);
            stats.max_expected = stats.max_expected.max(s[1].as_f64().unwrap_or(0.0));
            stats.clamped += s[2].as_u64().unwrap_or(0);
            stats.central_limit += s[3].as_u64().unwrap_or(0);
        }
    }
    if job.layout == Layout::Files {
        for (i, p) in planes.iter().enumerate() {
            let path = layer_file(&job.out, &job.layers[i].name);
            let bytes = encode(set, with_coverage(set, &job, p.clone()), &metadata_one(&job, &summary, i))?;
            output::write_atomic(&path, &bytes)?;
            summary.files.push(path);
        }
        planes.truncate(1); // only the preview needs them now
    }
    write_outputs(&job, &prepared, planes, &mut summary)?;
    clock.lap(&mut summary, "write");
    Ok(summary)
}

/// The metadata of the file of layer `i` in the `files` layout, as the streaming bake wrote it
/// (with the statistics of the layers up to `i`).
fn metadata_one(job: &BakeJob, summary: &Summary, i: usize) -> String {
    let partial = Summary { layers: summary.layers[..=i].to_vec(), ..summary.clone() };
    metadata(job, &partial, Some(i))
}
