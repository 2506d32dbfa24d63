//! The `sparklebake` command line: parses and validates flags, calls the library, prints errors.

use std::process::ExitCode;

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use glam::DVec3;
use sparklebake::bake::{Layer, Light, View};
use sparklebake::config::ParamError;
use sparklebake::job::{self, BakeJob};
use sparklebake::paint;
use sparklebake::sparkle::{AngularRadius, DepthModel, Model, Settings};
use sparklebake::unwrap::UvMode;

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
    /// Bake a sparkle atlas for a mesh (with no flags: the sample panel into out/).
    Bake(BakeArgs),
    /// Evaluate the flake BRDF and the expected sparkle density at one geometry.
    Brdf(BrdfArgs),
}

#[derive(Args)]
struct BakeArgs {
    /// glTF mesh (.gltf or .glb), Y-up, metres.
    #[arg(long, default_value = "meshes/panel.glb")]
    mesh: PathBuf,
    /// Atlas width and height in texels.
    #[arg(long, default_value_t = 1024)]
    resolution: u32,
    /// Paint TOML file or preset name (silver, fine-silver, coarse-silver, gold, pearl).
    #[arg(long, default_value = "silver")]
    paint: String,
    /// Where the UVs come from.
    #[arg(long, value_enum, default_value_t = Uv::Auto)]
    uv: Uv,
    /// Texels of padding between xatlas charts.
    #[arg(long, default_value_t = 4)]
    padding: u32,
    /// Rings of gutter dilation around the charts, texels.
    #[arg(long, default_value_t = 4)]
    gutter: u32,
    /// Direction towards a distant light, world space.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_vec3, conflicts_with = "light_pos")]
    light_dir: Option<DVec3>,
    /// Angular radius of the distant light, degrees (the sun: 0.267).
    #[arg(long, default_value_t = AngularRadius::SUN_DEG, allow_hyphen_values = true)]
    light_radius_deg: f64,
    /// Position of a spherical lamp, world space, m (maps are then per unit illuminance at 1 m).
    #[arg(long, allow_hyphen_values = true, value_parser = parse_point)]
    light_pos: Option<DVec3>,
    /// Radius of the spherical lamp, m.
    #[arg(long, default_value_t = 0.05, allow_hyphen_values = true)]
    light_radius_m: f64,
    /// Direction towards a distant viewer, world space.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_vec3, conflicts_with = "camera")]
    view_dir: Option<DVec3>,
    /// Position of the camera, world space, m.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_point)]
    camera: Option<DVec3>,
    /// Depth model: with masking/shadowing (default) or without.
    #[arg(long, value_enum, default_value_t = ModelArg::Masking)]
    model: ModelArg,
    /// Seed of every random stream.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Flip normals of texels seen from behind (light and viewer both behind the surface).
    #[arg(long)]
    double_sided: bool,
    /// Write 32-bit floats instead of half floats.
    #[arg(long)]
    float: bool,
    /// Output EXR; X.glb, X.png and X.json are written beside it.
    #[arg(long, default_value = "out/panel.exr")]
    out: PathBuf,
    /// Print the time of each stage.
    #[arg(long)]
    perf: bool,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
}

#[derive(Clone, Copy, ValueEnum)]
enum Uv {
    Auto,
    Existing,
    Xatlas,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModelArg {
    Masking,
    NoMasking,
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
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// Parses `X,Y,Z` into a finite, non-zero vector, normalised.
fn parse_vec3(s: &str) -> Result<DVec3, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [x, y, z] = parts.as_slice() else {
        return Err(format!(
            "`{s}` is not three comma-separated numbers like 0.2,1,-0.1"
        ));
    };
    let num = |t: &str| t.parse::<f64>().ok().filter(|v| v.is_finite());
    let (Some(x), Some(y), Some(z)) = (num(x), num(y), num(z)) else {
        return Err(format!("`{s}` has a component that is not a finite number"));
    };
    let v = DVec3::new(x, y, z);
    if v.length_squared() < 1e-24 {
        return Err(format!("`{s}` is a zero vector; give a direction"));
    }
    Ok(v.normalize())
}

/// Parses `X,Y,Z` into a finite point.
fn parse_point(s: &str) -> Result<DVec3, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("`{s}` is not three comma-separated numbers"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok(DVec3::new(*x, *y, *z)),
        _ => Err(format!(
            "`{s}` is not three finite comma-separated numbers like 0,2.5,-1"
        )),
    }
}

fn bake(args: BakeArgs) -> Result<(), Box<dyn std::error::Error>> {
    let paint = paint::resolve(&args.paint)?;
    let light = match args.light_pos {
        Some(position) => {
            if !(args.light_radius_m > 0.0 && args.light_radius_m.is_finite()) {
                return Err(Box::new(ParamError::new(
                    "--light-radius-m",
                    "",
                    format!(
                        "{} is not > 0; give the lamp's radius in metres",
                        args.light_radius_m
                    ),
                )));
            }
            Light::Sphere {
                position,
                radius_m: args.light_radius_m,
            }
        }
        None => Light::Directional {
            to_light: args
                .light_dir
                .unwrap_or_else(|| DVec3::new(0.35, 0.45, 1.0).normalize()),
            radius: AngularRadius::from_deg(args.light_radius_deg, "--light-radius-deg")?,
        },
    };
    let view = match args.camera {
        Some(c) => View::Camera(c),
        None => View::Distant(
            args.view_dir
                .unwrap_or_else(|| DVec3::new(-0.3, 0.05, 1.0).normalize()),
        ),
    };
    let depth_model = match args.model {
        ModelArg::Masking => DepthModel::Masking,
        ModelArg::NoMasking => DepthModel::NoMasking,
    };
    let job = BakeJob {
        mesh: args.mesh,
        resolution: args.resolution,
        uv: match args.uv {
            Uv::Auto => UvMode::Auto,
            Uv::Existing => UvMode::Existing,
            Uv::Xatlas => UvMode::Xatlas,
        },
        padding: args.padding,
        gutter: args.gutter,
        paint,
        settings: Settings {
            depth_model,
            ..Settings::default()
        },
        layer: Layer { light, view },
        seed: args.seed,
        double_sided: args.double_sided,
        half: !args.float,
        out: args.out,
    };
    if let Some(n) = args.threads {
        if n == 0 {
            return Err(Box::new(ParamError::new(
                "--threads",
                "",
                "0 threads; give at least 1",
            )));
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()?;
    }
    let summary = job::run(&job)?;
    for w in &summary.warnings {
        eprintln!("warning: {w}");
    }
    if args.perf {
        for (stage, secs) in &summary.stages {
            eprintln!("perf: {stage:<14} {:>9.3} ms", secs * 1e3);
        }
    }
    let total: f64 = summary.stages.iter().map(|s| s.1).sum();
    println!(
        "baked {} texels ({:.3} mm each, {} gutter) of {}: {:.3e} sparkles per texel at the highlight, {} sparkles drawn, {:.2} s; wrote {}",
        summary.texels,
        summary.texel_mm,
        summary.gutter_texels,
        job.mesh.display(),
        summary.max_expected,
        summary.sparkles,
        total,
        job.out.display()
    );
    Ok(())
}

fn brdf(args: BrdfArgs) -> Result<(), Box<dyn std::error::Error>> {
    let paint = paint::resolve(&args.paint)?;
    let light = AngularRadius::from_deg(args.light_radius_deg, "--light-radius-deg")?;
    let model = Model::new(
        &paint,
        Settings {
            depth_model: DepthModel::Masking,
            ..Settings::default()
        },
    )?;
    let b = model.brdf(args.normal, args.light_dir, args.view_dir, light);
    let deg = |c: f64| c.clamp(-1.0, 1.0).acos().to_degrees();
    if args.json {
        let r = b.refracted;
        let json = serde_json::json!({
            "paint": paint.name,
            "f": b.f,
            "mean": b.mean,
            "count_per_m2": b.count_per_m2,
            "light_dir": args.light_dir.to_array(),
            "view_dir": args.view_dir.to_array(),
            "normal": args.normal.to_array(),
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
            println!(
                "theta' / theta   {:.3} / {:.3} deg (outside)",
                deg(r.cos_theta_l),
                deg(r.cos_theta_v)
            );
            println!(
                "inside binder    {:.3} / {:.3} deg",
                deg(r.cos_theta_lp),
                deg(r.cos_theta_vp)
            );
            println!(
                "flake normal     beta {:.3} deg, incidence alpha {:.3} deg",
                deg(r.cos_beta),
                deg(r.cos_alpha)
            );
        }
        None => println!(
            "geometry         no sparkle possible (opposite sides, grazing, or total internal reflection)"
        ),
    }
    println!(
        "f_flake          {:.6e} {:.6e} {:.6e} 1/sr",
        b.f[0], b.f[1], b.f[2]
    );
    println!(
        "f cos theta'     {:.6e} {:.6e} {:.6e} 1/sr (mean L / E_perp)",
        b.mean[0], b.mean[1], b.mean[2]
    );
    println!(
        "sparkles         {:.6e} per m^2 ({:.4} per mm^2)",
        b.count_per_m2,
        b.count_per_m2 * 1e-6
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Bake(args) => bake(args),
        Command::Brdf(args) => brdf(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
