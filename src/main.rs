//! The `sparklebake` command line: parses and validates flags, calls the library, prints errors.

use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use glam::DVec3;
use sparklebake::config::ParamError;
use sparklebake::paint;
use sparklebake::sparkle::{AngularRadius, DepthModel, Model, Settings};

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
    /// Evaluate the flake BRDF and the expected sparkle density at one geometry.
    Brdf(BrdfArgs),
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

fn brdf(args: BrdfArgs) -> Result<(), ParamError> {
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
