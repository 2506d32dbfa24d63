//! The `sparklebake` command line: parses and validates flags, calls the library, prints errors.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use glam::DVec3;
use sparklebake::config::ParamError;
use sparklebake::scene::Options;
use sparklebake::sparkle::{AngularRadius, DepthModel, Model, Settings};
use sparklebake::{diff, job, output, paint};

#[derive(Parser)]
#[command(
    name = "sparklebake",
    version,
    about = "Bakes physically based sparkle maps of metallic and pearlescent paints"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Bake sparkle atlases for a mesh (with no flags: the sample panel into out/).
    Bake(BakeArgs),
    /// Evaluate the flake BRDF and the expected sparkle density at one geometry.
    Brdf(BrdfArgs),
    /// Compare two EXR files channel by channel; exits non-zero beyond the tolerance.
    Diff(DiffArgs),
    /// Join shards baked with --shard I/N into the outputs of the whole bake.
    Merge(MergeArgs),
    /// Measure error against run time for every accuracy knob, and the stiff cases.
    Report(ReportArgs),
    /// Write a self-contained three.js viewer of a bake (open DIR/index.html through a web server).
    Viewer(ViewerArgs),
    /// Render the baked mesh from the bake's view with its sparkles to a PNG.
    Preview(PreviewArgs),
}

#[derive(Args)]
struct PreviewArgs {
    /// The EXR of a bake (any layout), with its .json and .glb beside it.
    exr: PathBuf,
    /// Layer index in the sidecar's list.
    #[arg(long, default_value_t = 0)]
    layer: usize,
    /// Image width and height, pixels.
    #[arg(long, default_value_t = 800)]
    size: u32,
    /// Output PNG [default: X.render.png beside X.exr].
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Args)]
struct ViewerArgs {
    /// The EXR of a bake (any layout), with its .json and .glb beside it.
    exr: PathBuf,
    /// Folder for index.html and what it loads.
    #[arg(long, default_value = "out/viewer")]
    out: PathBuf,
    /// A three.js package folder to copy from instead of the built-in three.js 0.170.0.
    #[arg(long)]
    three: Option<PathBuf>,
}

#[derive(Args)]
struct ReportArgs {
    /// Smaller sweeps that finish in under a minute.
    #[arg(long)]
    quick: bool,
    /// Folder for report.csv, report.md and report.png.
    #[arg(long, default_value = "out/report")]
    out: PathBuf,
}

/// Every flag has a scene-file key; flags given here override the scene file.
#[derive(Args)]
struct BakeArgs {
    /// Scene file (TOML) with any of the options below.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// glTF mesh (.gltf or .glb), Y-up, metres [default: meshes/panel.glb].
    #[arg(long)]
    mesh: Option<PathBuf>,
    /// Atlas width and height in texels [default: 1024].
    #[arg(long)]
    resolution: Option<u32>,
    /// Paint TOML file or preset (silver, fine-silver, coarse-silver, gold, pearl) [default: silver].
    #[arg(long)]
    paint: Option<String>,
    /// Where the UVs come from: auto (the mesh's own TEXCOORD_0 when usable, else unwrap),
    /// existing, unwrap (sparklebake's own) or xatlas [default: auto].
    #[arg(long)]
    uv: Option<String>,
    /// Texels of padding between unwrapped charts [default: 4].
    #[arg(long)]
    padding: Option<u32>,
    /// The TEXCOORD_n set to use: with --uv auto the only one tried (else 1, then 0), with
    /// --uv existing the one required [default: 0 for existing].
    #[arg(long)]
    uv_set: Option<u32>,
    /// Metres per unit of the file, e.g. 0.01 for a mesh authored in centimetres [default: 1].
    #[arg(long, allow_negative_numbers = true)]
    scale: Option<f64>,
    /// Rings of gutter dilation around the charts, texels [default: 4].
    #[arg(long)]
    gutter: Option<u32>,
    /// Direction towards a distant light, world space; repeat for an array.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_vec3)]
    light_dir: Vec<DVec3>,
    /// A set of light directions: hemisphere:N, ring:ELEV_DEG:N or grid:NELEV:NAZIM.
    #[arg(long)]
    light_set: Option<String>,
    /// Angular radius of the distant lights, degrees [default: 0.267, the sun].
    #[arg(long, allow_hyphen_values = true)]
    light_radius_deg: Option<f64>,
    /// Position of a spherical lamp, world space, m; repeatable. Maps are then per unit
    /// illuminance at 1 m.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_point)]
    light_pos: Vec<DVec3>,
    /// Radius of the spherical lamps, m [default: 0.05].
    #[arg(long, allow_hyphen_values = true)]
    light_radius_m: Option<f64>,
    /// Direction towards a distant viewer, world space; repeat for an array.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_vec3)]
    view_dir: Vec<DVec3>,
    /// A set of view directions, as for --light-set.
    #[arg(long)]
    view_set: Option<String>,
    /// Position of a camera, world space, m; repeatable.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_point)]
    camera: Vec<DVec3>,
    /// Zip lights and views into layers instead of taking every light with every view.
    #[arg(long)]
    pair: bool,
    /// Depth model: masking or no-masking [default: masking].
    #[arg(long)]
    model: Option<String>,
    /// Seed of every random stream [default: 1].
    #[arg(long)]
    seed: Option<u64>,
    /// Flip normals of texels seen from behind (light and viewer both behind the surface).
    #[arg(long)]
    double_sided: bool,
    /// Write 32-bit floats instead of half floats.
    #[arg(long)]
    float: bool,
    /// Layout of the layers: layers, grid or files [default: layers].
    #[arg(long)]
    layout: Option<String>,
    /// Channels to write (and compute), comma-separated: R,G,B,A,N,mean.R,mean.G,mean.B or the
    /// groups rgb, mean, all [default: all].
    #[arg(long, value_delimiter = ',')]
    channels: Option<Vec<String>>,
    /// Sparkles across layers: coherent (one flake population per texel) or independent (fresh
    /// per layer, as in the paper) [default: coherent for arrays, independent for one layer].
    #[arg(long)]
    flakes: Option<String>,
    /// Refuse a bake estimated to need more memory than this (e.g. 12G, 800M) [default: half the RAM].
    #[arg(long)]
    max_memory: Option<String>,
    /// Bake only part I of N (layers round-robin, or bands of rows of a single layer).
    #[arg(long)]
    shard: Option<String>,
    /// Intervals of the P(beta) table (accuracy knob; 0 evaluates P directly) [default: 1024].
    #[arg(long)]
    table_size: Option<u32>,
    /// Below this expected count per texel, draw Bernoulli instead of Poisson [default: 0.1].
    #[arg(long, allow_hyphen_values = true)]
    bernoulli_threshold: Option<f64>,
    /// Above this expected count per texel, draw the central-limit normal [default: 1000].
    #[arg(long, allow_hyphen_values = true)]
    normal_threshold: Option<f64>,
    /// Skip depths whose attenuation exp(-T z) is below this [default: 1e-6].
    #[arg(long, allow_hyphen_values = true)]
    depth_cutoff: Option<f64>,
    /// Node spacing of the per-layer table over normals, in units of the flake-orientation
    /// width (accuracy knob; 0 evaluates every texel exactly) [default: 0.0625].
    #[arg(long, allow_hyphen_values = true)]
    normal_table_step: Option<f64>,
    /// Output EXR; X.glb, X.png and X.json are written beside it [default: out/panel.exr].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the time of each stage.
    #[arg(long)]
    perf: bool,
    /// No progress bar (it is drawn only on a terminal, for bakes of more than a second).
    #[arg(long)]
    quiet: bool,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
}

#[derive(Args)]
struct BrdfArgs {
    /// Paint TOML file or preset name (silver, fine-silver, coarse-silver, gold, pearl).
    #[arg(long, default_value = "silver")]
    paint: String,
    /// Direction towards the light, world space (normalised by the program).
    #[arg(long, allow_hyphen_values = true, value_parser = parse_vec3)]
    light_dir: DVec3,
    /// Direction towards the viewer, world space (normalised by the program).
    #[arg(long, allow_hyphen_values = true, value_parser = parse_vec3)]
    view_dir: DVec3,
    /// Paint normal, world space (glTF is Y-up).
    #[arg(long, allow_hyphen_values = true, value_parser = parse_vec3, default_value = "0,1,0")]
    normal: DVec3,
    /// Angular radius of the light, degrees (the sun: 0.267).
    #[arg(long, default_value_t = AngularRadius::SUN_DEG, allow_hyphen_values = true)]
    light_radius_deg: f64,
    /// Depth model: masking or no-masking.
    #[arg(long, default_value = "masking")]
    model: String,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct DiffArgs {
    /// The image under test.
    a: PathBuf,
    /// The reference image.
    b: PathBuf,
    /// Absolute tolerance.
    #[arg(long, default_value_t = 0.0)]
    atol: f64,
    /// Relative tolerance (of the reference value).
    #[arg(long, default_value_t = 0.0)]
    rtol: f64,
    /// Write a PNG of where the images differ (red: beyond tolerance).
    #[arg(long)]
    diff_image: Option<PathBuf>,
}

#[derive(Args)]
struct MergeArgs {
    /// The merged EXR (its siblings are written as by bake).
    #[arg(long)]
    out: PathBuf,
    /// Every shard file of the bake.
    #[arg(required = true)]
    shards: Vec<PathBuf>,
}

/// Parses `X,Y,Z` into a finite, non-zero vector. It is kept as given (and recorded so in the
/// outputs); the library normalises it.
fn parse_vec3(s: &str) -> Result<DVec3, String> {
    let v = parse_point(s)?;
    if v.length_squared() < 1e-24 {
        return Err(format!("`{s}` is a zero vector; give a direction"));
    }
    Ok(v)
}

/// Parses `X,Y,Z` into a finite point.
fn parse_point(s: &str) -> Result<DVec3, String> {
    let parts: Vec<Option<f64>> =
        s.split(',').map(|t| t.trim().parse::<f64>().ok().filter(|v| v.is_finite())).collect();
    match parts.as_slice() {
        [Some(x), Some(y), Some(z)] => Ok(DVec3::new(*x, *y, *z)),
        _ => Err(format!("`{s}` is not three finite comma-separated numbers like 0.2,1,-0.1")),
    }
}

fn some_vec(v: Vec<DVec3>) -> Option<Vec<DVec3>> {
    (!v.is_empty()).then_some(v)
}

fn bake(args: BakeArgs) -> Result<(), Box<dyn std::error::Error>> {
    let flags = Options {
        mesh: args.mesh,
        resolution: args.resolution,
        paint: args.paint,
        uv: args.uv,
        padding: args.padding,
        uv_set: args.uv_set,
        scale: args.scale,
        gutter: args.gutter,
        seed: args.seed,
        model: args.model,
        double_sided: args.double_sided.then_some(true),
        float: args.float.then_some(true),
        out: args.out,
        layout: args.layout,
        channels: args.channels,
        pair: args.pair.then_some(true),
        shard: args.shard,
        flakes: args.flakes,
        max_memory: args.max_memory,
        threads: args.threads.map(|t| t.min(u32::MAX as usize) as u32),
        perf: args.perf.then_some(true),
        light_dir: some_vec(args.light_dir),
        light_set: args.light_set,
        light_radius_deg: args.light_radius_deg,
        light_pos: some_vec(args.light_pos),
        light_radius_m: args.light_radius_m,
        view_dir: some_vec(args.view_dir),
        view_set: args.view_set,
        camera: some_vec(args.camera),
        table_size: args.table_size,
        bernoulli_threshold: args.bernoulli_threshold,
        normal_threshold: args.normal_threshold,
        depth_cutoff: args.depth_cutoff,
        normal_table_step: args.normal_table_step,
    };
    let options = match &args.scene {
        Some(path) => Options::load(path)?.overlay(flags),
        None => flags,
    };
    let job = options.build()?;
    set_threads(options.threads.map(|t| t as usize))?;
    let perf = options.perf.unwrap_or(false);
    let mut bar = sparklebake::progress::Reporter::stderr(args.quiet);
    let mut progress = |p: job::Progress| match p {
        job::Progress::Preparing => bar.stage("unwrap", None),
        job::Progress::Prepared => bar.stage("bake", Some(job.resolution as u64)),
        job::Progress::Rows { done, .. } => bar.set(done as u64),
    };
    let result = job::run_observed(&job, &mut progress);
    bar.finish();
    let summary = result?;
    report(&summary, perf);
    let stages: Vec<String> = summary.stages.iter().map(|(n, t)| format!("{n} {:.0} ms", t * 1e3)).collect();
    println!(
        "baked {} layer(s) of {} texels ({:.3} mm each, {} gutter) of {}: uv {} ({}; {} charts, {:.0} % of the atlas); up to {:.3e} sparkles per texel, {} drawn; {}; wrote {}",
        summary.layers.len(),
        summary.texels,
        summary.texel_mm,
        summary.gutter_texels,
        job.mesh.display(),
        summary.uv.source,
        summary.uv.reason,
        summary.uv.charts,
        100.0 * summary.uv.utilization,
        summary.max_expected(),
        summary.sparkles(),
        stages.join(", "),
        job.out.display()
    );
    Ok(())
}

fn set_threads(threads: Option<usize>) -> Result<(), Box<dyn std::error::Error>> {
    match threads {
        Some(0) => Err(Box::new(ParamError::new("--threads", "", "0 threads; give at least 1"))),
        Some(n) => Ok(rayon::ThreadPoolBuilder::new().num_threads(n).build_global()?),
        None => Ok(()),
    }
}

fn report(summary: &job::Summary, perf: bool) {
    for w in &summary.warnings {
        eprintln!("warning: {w}");
    }
    if perf {
        for (stage, secs) in &summary.stages {
            eprintln!("perf: {stage:<8} {:>10.3} ms", secs * 1e3);
        }
    }
}

fn report_cmd(args: ReportArgs) -> Result<(), Box<dyn std::error::Error>> {
    let mut bar = sparklebake::progress::Reporter::stderr(false);
    bar.stage("report", None);
    let rows = sparklebake::report::run(args.quick, &args.out);
    bar.finish();
    let rows = rows?;
    let non_finite: u64 = rows.iter().map(|r| r.non_finite).sum();
    println!(
        "wrote {} rows to {}/report.{{csv,md,png}}; non-finite values: {non_finite}",
        rows.len(),
        args.out.display()
    );
    Ok(())
}

fn merge(args: MergeArgs) -> Result<(), Box<dyn std::error::Error>> {
    let mut bar = sparklebake::progress::Reporter::stderr(false);
    bar.stage("merge", None);
    let summary = job::merge(&args.out, &args.shards);
    bar.finish();
    let summary = summary?;
    report(&summary, false);
    println!("merged {} shard(s) into {}", args.shards.len(), args.out.display());
    Ok(())
}

fn diff(args: DiffArgs) -> Result<bool, Box<dyn std::error::Error>> {
    for (flag, v) in [("--atol", args.atol), ("--rtol", args.rtol)] {
        if !(v >= 0.0 && v.is_finite()) {
            return Err(Box::new(ParamError::new(flag, "", format!("{v} is not a finite tolerance >= 0"))));
        }
    }
    let a = output::read_exr(&args.a)?;
    let b = output::read_exr(&args.b)?;
    let r = diff::compare(&a, &b, args.atol, args.rtol);
    if let Some((sa, sb)) = r.size_mismatch {
        println!("size differs: {}x{} vs {}x{}", sa.0, sa.1, sb.0, sb.1);
        return Ok(false);
    }
    for m in &r.missing {
        println!("{m:<16} present in only one image");
    }
    for c in &r.channels {
        println!("{:<16} max abs error {:.6e}, {} texel(s) beyond tolerance", c.name, c.max_abs, c.beyond);
    }
    if let Some(path) = &args.diff_image {
        let red: Vec<f32> = r.excess.iter().map(|&e| if e > 1.0 { 1.0 } else { 0.0 }).collect();
        let grey: Vec<f32> = r.excess.iter().map(|&e| (e.min(1.0)) * 0.5).collect();
        let png = output::encode_png(a.width, a.height, [&red, &grey, &grey], 0.5)?;
        output::write_atomic(path, &png)?;
    }
    println!("{}", if r.passed() { "same within tolerance" } else { "DIFFERENT beyond tolerance" });
    Ok(r.passed())
}

fn brdf(args: BrdfArgs) -> Result<(), Box<dyn std::error::Error>> {
    let paint = paint::resolve(&args.paint)?;
    let light = AngularRadius::from_deg(args.light_radius_deg, "--light-radius-deg")?;
    let depth_model = match args.model.as_str() {
        "masking" => DepthModel::Masking,
        "no-masking" => DepthModel::NoMasking,
        other => {
            return Err(Box::new(ParamError::new("--model", "", format!("`{other}` is not masking or no-masking"))));
        }
    };
    let model = Model::new(&paint, Settings { depth_model, ..Settings::default() })?;
    let (normal, light_dir, view_dir) =
        (args.normal.normalize(), args.light_dir.normalize(), args.view_dir.normalize());
    let b = model.brdf(normal, light_dir, view_dir, light);
    let deg = |c: f64| c.clamp(-1.0, 1.0).acos().to_degrees();
    if args.json {
        let r = b.refracted;
        let json = serde_json::json!({
            "paint": paint.name,
            "f": b.f,
            "mean": b.mean,
            "count_per_m2": b.count_per_m2,
            "light_dir": light_dir.to_array(),
            "view_dir": view_dir.to_array(),
            "normal": normal.to_array(),
            "light_radius_deg": args.light_radius_deg,
            "theta_light_deg": r.map(|r| deg(r.cos_theta_l)),
            "theta_view_deg": r.map(|r| deg(r.cos_theta_v)),
            "beta_deg": r.map(|r| deg(r.cos_beta)),
            "alpha_deg": r.map(|r| deg(r.cos_alpha)),
        });
        println!("{json}");
        return Ok(());
    }
    println!("paint            {}", paint.name);
    match b.refracted {
        Some(r) => {
            println!("theta' / theta   {:.3} / {:.3} deg (outside)", deg(r.cos_theta_l), deg(r.cos_theta_v));
            println!("inside binder    {:.3} / {:.3} deg", deg(r.cos_theta_lp), deg(r.cos_theta_vp));
            println!("flake normal     beta {:.3} deg, incidence alpha {:.3} deg", deg(r.cos_beta), deg(r.cos_alpha));
        }
        None => {
            println!("geometry         no sparkle possible (opposite sides, grazing, or total internal reflection)")
        }
    }
    println!("f_flake          {:.6e} {:.6e} {:.6e} 1/sr", b.f[0], b.f[1], b.f[2]);
    println!("f cos theta'     {:.6e} {:.6e} {:.6e} 1/sr (mean L / E_perp)", b.mean[0], b.mean[1], b.mean[2]);
    println!("sparkles         {:.6e} per m^2 ({:.4} per mm^2, with masking)", b.count_per_m2, b.count_per_m2 * 1e-6);
    Ok(())
}

fn main() -> ExitCode {
    use clap::error::ErrorKind;
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e)
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) =>
        {
            e.exit()
        }
        Err(e) => {
            // One line, as for every other bad input: clap's first line, without its usage block.
            let text = e.to_string();
            let line = text.lines().next().unwrap_or("invalid arguments").trim_start_matches("error: ");
            eprintln!("error: {line}; see sparklebake --help");
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Bake(args) => bake(args).map(|()| true),
        Command::Brdf(args) => brdf(args).map(|()| true),
        Command::Diff(args) => diff(args),
        Command::Merge(args) => merge(args).map(|()| true),
        Command::Report(args) => report_cmd(args).map(|()| true),
        Command::Preview(args) => {
            let out = args.out.unwrap_or_else(|| args.exr.with_extension("render.png"));
            if !(16..=8192).contains(&args.size) {
                eprintln!("error: --size: {} is not in [16, 8192]", args.size);
                return ExitCode::from(2);
            }
            sparklebake::viewer::preview(&args.exr, args.layer, args.size, &out)
                .map(|()| {
                    println!("wrote {}", out.display());
                    true
                })
                .map_err(Into::into)
        }
        Command::Viewer(args) => sparklebake::viewer::write(&args.exr, &args.out, args.three.as_deref())
            .map(|()| {
                println!(
                    "wrote {}/index.html; serve the folder (e.g. python3 -m http.server -d {}) and open it",
                    args.out.display(),
                    args.out.display()
                );
                true
            })
            .map_err(Into::into),
    };
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
