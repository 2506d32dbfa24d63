//! The `sparklebake` command line: parses and validates flags, calls the library, prints errors.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use glam::DVec3;
use sparklebake::config::ParamError;
use sparklebake::scene::{Options, parse_vec3};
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
    #[arg(long, default_value_t = 800, value_parser = clap::value_parser!(u32).range(16..=8192))]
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
    #[command(flatten)]
    options: Options,
    /// No progress bar (it is drawn only on a terminal, for bakes of more than a second).
    #[arg(long)]
    quiet: bool,
    /// Bake only pixel X,Y of every layer, on the bake's own code path, and print its cell:
    /// geometry, <N>, the sparkles drawn and the mean. Writes nothing.
    #[arg(long, value_parser = parse_pixel)]
    debug_texel: Option<(u32, u32)>,
}

/// Parses `X,Y` into a pixel.
fn parse_pixel(s: &str) -> Result<(u32, u32), String> {
    match s.split_once(',').map(|(x, y)| (x.trim().parse(), y.trim().parse())) {
        Some((Ok(x), Ok(y))) => Ok((x, y)),
        _ => Err(format!("`{s}` is not a pixel X,Y of two whole numbers, like 10,20")),
    }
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
    model: DepthModel,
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

fn bake(args: BakeArgs) -> Result<(), Box<dyn std::error::Error>> {
    let options = args.options.over_scene(args.scene.as_deref())?;
    let job = options.build()?;
    set_threads(options.threads.map(|t| t as usize))?;
    if let Some((x, y)) = args.debug_texel {
        let report = job::debug_texel(&job, x, y)?;
        print(&report.to_string());
        return Ok(());
    }
    let perf = options.perf();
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
    println!("{}", summary.line(&job.mesh, &job.out));
    Ok(())
}

/// Writes `text` to standard output; a closed pipe (`| head`) ends the output, not the program
/// with a panic.
fn print(text: &str) {
    let _ = std::io::Write::write_all(&mut std::io::stdout(), text.as_bytes());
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
    if let (Some(path), None) = (&args.diff_image, r.size_mismatch) {
        let png = diff::diff_image(&a, &b, &r)?;
        output::write_atomic(path, &png)?;
    }
    print(&r.to_string());
    Ok(r.passed())
}

fn brdf(args: BrdfArgs) -> Result<(), Box<dyn std::error::Error>> {
    let paint = paint::resolve(&args.paint)?;
    let light = AngularRadius::from_deg(args.light_radius_deg, "--light-radius-deg")?;
    let model = Model::new(&paint, Settings { depth_model: args.model, ..Settings::default() })?;
    let b = model.brdf(args.normal.normalize(), args.light_dir.normalize(), args.view_dir.normalize(), light);
    match args.json {
        true => print(&format!("{}\n", b.to_json(&paint.name, args.light_radius_deg))),
        false => print(&b.table(&paint.name)),
    }
    Ok(())
}

fn main() -> ExitCode {
    use clap::error::ErrorKind;
    use clap::{CommandFactory, FromArgMatches};
    let command = Cli::command().mut_subcommand("bake", Options::show_defaults);
    let cli = match command.try_get_matches().and_then(|m| Cli::from_arg_matches(&m)) {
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
