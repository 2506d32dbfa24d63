//! Paint parameters: the TOML file format, the built-in presets, and their validation.
//!
//! Files give microstructure in micrometres and densities per millimetre (the units paint chemists
//! quote); [`Paint`] holds everything in SI units (metres), converted once here.

use std::f64::consts::PI;
use std::path::Path;

use crate::config::{Bounds, ParamError, Section, parse_toml};

/// Distribution of flake normals around the paint normal.
#[derive(Debug, Clone, PartialEq)]
pub enum Orientation {
    /// Density over `cos(beta)` proportional to `exp(-beta^2 / (2 sigma^2))`; `sigma` in radians.
    Gaussian { sigma_rad: f64 },
    /// Piecewise-linear density over `cos(beta)` at the given polar angles (radians, increasing,
    /// starting at 0), zero past the last one. Normalised by the model.
    Table { beta_rad: Vec<f64>, density: Vec<f64> },
}

/// One paint, validated, in SI units. Names follow `docs/MODEL.md` section 1.
#[derive(Debug, Clone, PartialEq)]
pub struct Paint {
    pub name: String,
    /// `DS`: total flake area per unit binder volume, 1/m.
    pub ds_per_m: f64,
    /// Mean of the (untruncated) normal distribution of one flake's area, m².
    pub flake_area_m2: f64,
    /// Standard deviation of one flake's area, m² (the distribution is truncated to `S > 0`).
    pub flake_area_sd_m2: f64,
    /// Mean flake diameter, m (only used for the cell-size warning).
    pub flake_diameter_m: f64,
    pub orientation: Orientation,
    /// Flake reflectance at normal incidence per channel (Schlick's approximation for `r_p(alpha)`).
    pub f0: [f64; 3],
    /// `t_p`: flake transmittance per channel (0 for metal).
    pub transmittance: [f64; 3],
    /// `eta`: refractive index of the binder relative to the environment.
    pub ior: f64,
    /// `H`: thickness of the flake layer, m.
    pub thickness_m: f64,
    /// `k`: absorption of the binder per unit path and channel, 1/m.
    pub absorption_per_m: [f64; 3],
    /// `c1`: scaled Rayleigh scattering of pigment per unit path and channel, 1/m.
    pub scattering_per_m: [f64; 3],
}

const UM: f64 = 1e-6;
const PER_MM: f64 = 1e3;

/// Names of the built-in paints, usable wherever a paint file is accepted.
pub const PRESETS: [&str; 5] = ["silver", "fine-silver", "coarse-silver", "gold", "pearl"];

/// Reads a paint from `spec`: a TOML file if such a file exists, else a preset name.
pub fn resolve(spec: &str) -> Result<Paint, ParamError> {
    let path = Path::new(spec);
    if path.is_file() {
        return load(path);
    }
    preset(spec).ok_or_else(|| {
        ParamError::new(
            spec,
            "",
            format!("no such paint file and no such preset; give a .toml path or one of: {}", PRESETS.join(", ")),
        )
    })
}

/// Reads and validates a paint TOML file.
pub fn load(path: &Path) -> Result<Paint, ParamError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| {
        ParamError::new(&origin, "", format!("cannot read: {}; check the path", e.to_string().to_lowercase()))
    })?;
    parse(&origin, &text, path.parent())
}

/// Parses paint TOML text. `dir` resolves a relative `orientation_table` path.
pub fn parse(origin: &str, text: &str, dir: Option<&Path>) -> Result<Paint, ParamError> {
    let table = parse_toml(origin, text)?;
    let mut root = Section::root(origin, &table);
    let name = root
        .string("name")?
        .unwrap_or_else(|| Path::new(origin).file_stem().map_or("paint".into(), |s| s.to_string_lossy().into_owned()));
    let mut flakes = root.section("flakes")?;
    let ds = flakes.f64("area_per_volume_per_mm", Bounds::closed(0.0, 1e5), None)?;
    let diameter = flakes.f64("diameter_um", Bounds::closed(0.1, 1e4), None)?;
    let spread = flakes.f64("area_spread", Bounds::closed(0.0, 10.0), Some(0.3))?;
    let orientation = match (flakes.has("orientation_sigma_deg"), flakes.has("orientation_table")) {
        (true, true) => {
            return Err(ParamError::new(
                origin,
                flakes.key("orientation_table"),
                "conflicts with orientation_sigma_deg; give only one of the two",
            ));
        }
        (_, false) => {
            let sigma = flakes.f64("orientation_sigma_deg", Bounds::closed(0.01, 90.0), Some(10.0))?;
            flakes.allow("orientation_table");
            Orientation::Gaussian { sigma_rad: sigma.to_radians() }
        }
        (false, true) => {
            let file = flakes.string("orientation_table")?.unwrap_or_default();
            flakes.allow("orientation_sigma_deg");
            let csv = dir.map_or_else(|| Path::new(&file).to_path_buf(), |d| d.join(&file));
            read_orientation_csv(&csv, &flakes.key("orientation_table"), origin)?
        }
    };
    let f0 = flakes.rgb("f0", Bounds::closed(0.0, 1.0), Some([0.91, 0.92, 0.92]))?;
    let transmittance = flakes.rgb("transmittance", Bounds::closed(0.0, 1.0), Some([0.0; 3]))?;
    flakes.finish()?;

    let mut binder = root.section("binder")?;
    let ior = binder.f64("ior", Bounds::closed(0.1, 10.0), Some(1.5))?;
    let thickness = binder.f64("thickness_um", Bounds::positive(1e5), Some(20.0))?;
    let k = binder.rgb("absorption_per_mm", Bounds::closed(0.0, 1e6), Some([0.0; 3]))?;
    let c1 = binder.rgb("scattering_per_mm", Bounds::closed(0.0, 1e6), Some([0.0; 3]))?;
    binder.finish()?;
    root.finish()?;

    let area = PI * (diameter * UM).powi(2) / 4.0;
    Ok(Paint {
        name,
        ds_per_m: ds * PER_MM,
        flake_area_m2: area,
        flake_area_sd_m2: spread * area,
        flake_diameter_m: diameter * UM,
        orientation,
        f0,
        transmittance,
        ior,
        thickness_m: thickness * UM,
        absorption_per_m: k.map(|x| x * PER_MM),
        scattering_per_m: c1.map(|x| x * PER_MM),
    })
}

fn read_orientation_csv(path: &Path, key: &str, origin: &str) -> Result<Orientation, ParamError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| {
        ParamError::new(
            origin,
            key,
            format!(
                "cannot read {shown}: {}; check the path (relative to the paint file)",
                e.to_string().to_lowercase()
            ),
        )
    })?;
    let mut beta_rad = Vec::new();
    let mut density = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |what: &str| {
            ParamError::new(&shown, format!("line {}", i + 1), format!("{what}; each line is `beta_deg,density`"))
        };
        let mut cols = line.split(',').map(str::trim);
        let (Some(b), Some(d), None) = (cols.next(), cols.next(), cols.next()) else {
            return Err(bad("expected two columns"));
        };
        let (Ok(b), Ok(d)) = (b.parse::<f64>(), d.parse::<f64>()) else {
            if beta_rad.is_empty() {
                continue; // a header line
            }
            return Err(bad("expected two numbers"));
        };
        if !(0.0..=90.0).contains(&b) || beta_rad.last().is_some_and(|&p: &f64| b.to_radians() <= p) {
            return Err(bad("beta_deg must increase within [0, 90]"));
        }
        if !(d.is_finite() && d >= 0.0) {
            return Err(bad("density must be finite and >= 0"));
        }
        beta_rad.push(b.to_radians());
        density.push(d);
    }
    if beta_rad.len() < 2 || beta_rad[0] != 0.0 || density.iter().all(|&d| d == 0.0) {
        return Err(ParamError::new(
            &shown,
            "",
            "needs at least two rows starting at beta_deg = 0 and some density > 0",
        ));
    }
    Ok(Orientation::Table { beta_rad, density })
}

/// A built-in paint by name.
pub fn preset(name: &str) -> Option<Paint> {
    let text = match name {
        "silver" => SILVER,
        "fine-silver" => FINE_SILVER,
        "coarse-silver" => COARSE_SILVER,
        "gold" => GOLD,
        "pearl" => PEARL,
        _ => return None,
    };
    Some(parse(&format!("preset {name}"), text, None).expect("built-in presets are valid"))
}

const SILVER: &str = r#"
name = "silver"
[flakes]
area_per_volume_per_mm = 40.0
diameter_um = 20.0
area_spread = 0.3
orientation_sigma_deg = 10.0
f0 = [0.91, 0.92, 0.92]
transmittance = [0.0, 0.0, 0.0]
[binder]
ior = 1.5
thickness_um = 20.0
absorption_per_mm = [0.0, 0.0, 0.0]
scattering_per_mm = [0.0, 0.0, 0.0]
"#;

const FINE_SILVER: &str = r#"
name = "fine-silver"
[flakes]
area_per_volume_per_mm = 60.0
diameter_um = 10.0
area_spread = 0.35
orientation_sigma_deg = 12.0
f0 = [0.90, 0.91, 0.91]
[binder]
ior = 1.5
thickness_um = 18.0
absorption_per_mm = [2.0, 2.0, 2.0]
"#;

const COARSE_SILVER: &str = r#"
name = "coarse-silver"
[flakes]
area_per_volume_per_mm = 25.0
diameter_um = 45.0
area_spread = 0.4
orientation_sigma_deg = 6.0
f0 = [0.92, 0.93, 0.93]
[binder]
ior = 1.5
thickness_um = 30.0
absorption_per_mm = [1.0, 1.0, 1.0]
"#;

const GOLD: &str = r#"
name = "gold"
[flakes]
area_per_volume_per_mm = 35.0
diameter_um = 25.0
area_spread = 0.3
orientation_sigma_deg = 9.0
f0 = [1.0, 0.78, 0.34]
[binder]
ior = 1.52
thickness_um = 22.0
absorption_per_mm = [1.0, 3.0, 8.0]
"#;

const PEARL: &str = r#"
name = "pearl"
[flakes]
area_per_volume_per_mm = 30.0
diameter_um = 18.0
area_spread = 0.5
orientation_sigma_deg = 8.0
f0 = [0.30, 0.32, 0.36]
transmittance = [0.65, 0.62, 0.58]
[binder]
ior = 1.5
thickness_um = 25.0
absorption_per_mm = [0.5, 0.5, 0.5]
scattering_per_mm = [1.0, 1.5, 2.5]
"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_parses_in_si_units() {
        for name in PRESETS {
            let p = preset(name).unwrap();
            assert_eq!(p.name, name);
            assert!(p.flake_area_m2 > 1e-12 && p.flake_area_m2 < 1e-8, "{name}: {}", p.flake_area_m2);
        }
        let s = preset("silver").unwrap();
        assert_eq!(s.ds_per_m, 40_000.0);
        assert!((s.thickness_m - 20e-6).abs() < 1e-18);
        assert!((s.flake_area_m2 - PI * 1e-10).abs() < 1e-22);
        assert!(preset("pearl").unwrap().transmittance.iter().all(|&t| t > 0.0));
    }

    #[test]
    fn out_of_range_value_names_file_key_and_range() {
        let e = parse("x.toml", "[flakes]\narea_per_volume_per_mm = -3\ndiameter_um = 20\n", None).unwrap_err();
        assert_eq!(e.origin, "x.toml");
        assert_eq!(e.key, "flakes.area_per_volume_per_mm");
        assert!(e.message.contains("[0, 100000]"), "{e}");
    }

    #[test]
    fn misspelt_key_is_reported_with_the_right_one() {
        let e =
            parse("x.toml", "[flakes]\narea_per_volume_per_mm = 3\ndiameter_um = 20\nf_0 = 0.5\n", None).unwrap_err();
        assert_eq!(e.key, "flakes.f_0");
        assert!(e.message.contains("`flakes.f0`"), "{e}");
    }

    #[test]
    fn both_orientation_keys_conflict() {
        let t = "[flakes]\narea_per_volume_per_mm = 3\ndiameter_um = 20\norientation_sigma_deg = 4\norientation_table = \"p.csv\"\n";
        assert!(parse("x.toml", t, None).unwrap_err().message.contains("only one"));
    }

    #[test]
    fn orientation_table_reads_relative_to_the_paint_file() {
        let dir = std::env::temp_dir().join(format!("sparklebake-paint-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("p.csv"), "beta_deg,density\n0,1\n5,0.5\n10,0\n").unwrap();
        let t = "[flakes]\narea_per_volume_per_mm = 3\ndiameter_um = 20\norientation_table = \"p.csv\"\n";
        let p = parse("x.toml", t, Some(&dir)).unwrap();
        let Orientation::Table { beta_rad, density } = p.orientation else { panic!("not a table") };
        assert_eq!(density, vec![1.0, 0.5, 0.0]);
        assert!((beta_rad[2] - 10f64.to_radians()).abs() < 1e-15);
        std::fs::write(dir.join("p.csv"), "0,1\n5,-1\n").unwrap();
        assert!(parse("x.toml", t, Some(&dir)).unwrap_err().to_string().contains("line 2"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn unknown_preset_lists_the_presets() {
        let e = resolve("chrome-no-such").unwrap_err();
        assert!(e.message.contains("fine-silver"), "{e}");
    }
}
