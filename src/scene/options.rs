//! [`Options`]: raw bake options from flags and scene files, merged and validated into a
//! [`BakeJob`].

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::bake::{Layer, Light, View};
use crate::config::{Bounds, ParamError, Section, parse_toml};
use crate::paint;
use crate::sparkle::{AngularRadius, DepthModel, Evaluation, Settings};
use crate::unwrap::UvMode;

use super::job::{BakeJob, ChannelSet, FlakeMode, Layout, MAX_RESOLUTION, NamedLayer, Shard};

/// Raw options: `None` where neither a flag nor the scene file said anything.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Options {
    pub mesh: Option<PathBuf>,
    pub resolution: Option<u32>,
    pub paint: Option<String>,
    pub uv: Option<String>,
    pub padding: Option<u32>,
    pub uv_set: Option<u32>,
    pub scale: Option<f64>,
    pub gutter: Option<u32>,
    pub seed: Option<u64>,
    pub model: Option<String>,
    pub double_sided: Option<bool>,
    pub float: Option<bool>,
    pub out: Option<PathBuf>,
    pub layout: Option<String>,
    pub channels: Option<Vec<String>>,
    pub pair: Option<bool>,
    pub shard: Option<String>,
    pub flakes: Option<String>,
    /// Memory limit: bytes, or a number with K, M, G or T.
    pub max_memory: Option<String>,
    /// Worker threads (the output does not depend on it).
    pub threads: Option<u32>,
    /// Print the time of each stage.
    pub perf: Option<bool>,
    pub light_dir: Option<Vec<DVec3>>,
    pub light_set: Option<String>,
    pub light_radius_deg: Option<f64>,
    pub light_pos: Option<Vec<DVec3>>,
    pub light_radius_m: Option<f64>,
    pub view_dir: Option<Vec<DVec3>>,
    pub view_set: Option<String>,
    pub camera: Option<Vec<DVec3>>,
    pub table_size: Option<u32>,
    pub bernoulli_threshold: Option<f64>,
    pub normal_threshold: Option<f64>,
    pub depth_cutoff: Option<f64>,
    pub normal_table_step: Option<f64>,
}

/// The default scene: the sample door panel under the sun, seen from the front.
pub const DEFAULT_MESH: &str = "meshes/panel.glb";
pub const DEFAULT_OUT: &str = "out/panel.exr";
const DEFAULT_LIGHT: [f64; 3] = [0.35, 0.45, 1.0];
const DEFAULT_VIEW: [f64; 3] = [-0.3, 0.05, 1.0];

impl Options {
    /// Every option of `over` that is set replaces the one of `self`.
    pub fn overlay(self, over: Options) -> Options {
        macro_rules! pick {
            ($($f:ident),*) => { Options { $($f: over.$f.or(self.$f),)* } };
        }
        pick!(
            mesh,
            resolution,
            paint,
            uv,
            padding,
            uv_set,
            scale,
            gutter,
            seed,
            model,
            double_sided,
            float,
            out,
            layout,
            channels,
            pair,
            shard,
            flakes,
            max_memory,
            threads,
            perf,
            light_dir,
            light_set,
            light_radius_deg,
            light_pos,
            light_radius_m,
            view_dir,
            view_set,
            camera,
            table_size,
            bernoulli_threshold,
            normal_threshold,
            depth_cutoff,
            normal_table_step
        )
    }

    /// Reads a scene file; relative paths in it are relative to the file.
    pub fn load(path: &Path) -> Result<Options, ParamError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| {
            ParamError::new(&origin, "", format!("cannot read: {}; check the path", e.to_string().to_lowercase()))
        })?;
        let table = parse_toml(&origin, &text)?;
        let mut o = Options::from_table(&origin, &table)?;
        let dir = path.parent().unwrap_or(Path::new(""));
        let rebase = |p: PathBuf| if p.is_relative() { dir.join(p) } else { p };
        o.mesh = o.mesh.map(rebase);
        o.out = o.out.map(rebase);
        if let Some(p) = o.paint.take() {
            let file = dir.join(&p);
            o.paint = Some(if paint::preset(&p).is_none() && file.is_file() { file.display().to_string() } else { p });
        }
        Ok(o)
    }

    /// Reads options from a TOML table (a scene file, or the record in an EXR's metadata).
    pub fn from_table(origin: &str, table: &toml::Table) -> Result<Options, ParamError> {
        let mut s = Section::root(origin, table);
        let int = |s: &mut Section, key: &'static str, hi: f64| -> Result<Option<u64>, ParamError> {
            if !s.has(key) {
                s.allow(key);
                return Ok(None);
            }
            let x = s.f64(key, Bounds::closed(0.0, hi), None)?;
            if x.fract() != 0.0 {
                return Err(ParamError::new(origin, s.key(key), format!("{x} is not a whole number")));
            }
            Ok(Some(x as u64))
        };
        let num = |s: &mut Section, key: &'static str, b: Bounds| -> Result<Option<f64>, ParamError> {
            if s.has(key) {
                s.f64(key, b, None).map(Some)
            } else {
                s.allow(key);
                Ok(None)
            }
        };
        let mut o = Options {
            mesh: s.string("mesh")?.map(PathBuf::from),
            resolution: int(&mut s, "resolution", MAX_RESOLUTION as f64)?.map(|x| x as u32),
            paint: s.string("paint")?,
            uv: s.string("uv")?,
            padding: int(&mut s, "padding", 256.0)?.map(|x| x as u32),
            uv_set: int(&mut s, "uv_set", 31.0)?.map(|x| x as u32),
            scale: num(&mut s, "scale", Bounds::positive(1e6))?,
            gutter: int(&mut s, "gutter", 256.0)?.map(|x| x as u32),
            seed: int(&mut s, "seed", 9.007_199_254_740_992e15)?,
            model: s.string("model")?,
            double_sided: s.bool("double_sided")?,
            float: s.bool("float")?,
            out: s.string("out")?.map(PathBuf::from),
            layout: s.string("layout")?,
            channels: if s.has("channels") {
                Some(s.strings("channels")?)
            } else {
                s.allow("channels");
                None
            },
            pair: s.bool("pair")?,
            shard: s.string("shard")?,
            flakes: s.string("flakes")?,
            max_memory: s.string("max_memory")?,
            threads: int(&mut s, "threads", 1024.0)?.map(|x| x as u32),
            perf: s.bool("perf")?,
            ..Options::default()
        };
        let mut light = s.section("light")?;
        o.light_dir = vectors(&mut light, "dir")?;
        o.light_set = light.string("set")?;
        o.light_radius_deg = num(&mut light, "radius_deg", Bounds::closed(f64::MIN, f64::MAX))?;
        o.light_pos = vectors(&mut light, "pos")?;
        o.light_radius_m = num(&mut light, "radius_m", Bounds::closed(f64::MIN, f64::MAX))?;
        light.finish()?;
        let mut view = s.section("view")?;
        o.view_dir = vectors(&mut view, "dir")?;
        o.view_set = view.string("set")?;
        o.camera = vectors(&mut view, "camera")?;
        view.finish()?;
        let mut acc = s.section("accuracy")?;
        o.table_size = int(&mut acc, "table_size", 16_777_216.0)?.map(|x| x as u32);
        o.bernoulli_threshold = num(&mut acc, "bernoulli_threshold", Bounds::closed(f64::MIN, f64::MAX))?;
        o.normal_threshold = num(&mut acc, "normal_threshold", Bounds::closed(f64::MIN, f64::MAX))?;
        o.depth_cutoff = num(&mut acc, "depth_cutoff", Bounds::closed(f64::MIN, f64::MAX))?;
        o.normal_table_step = num(&mut acc, "normal_table_step", Bounds::closed(f64::MIN, f64::MAX))?;
        acc.finish()?;
        s.finish()?;
        Ok(o)
    }

    /// The options as a scene-file table (only what is set), for the record in outputs.
    pub fn to_table(&self) -> toml::Table {
        let mut t = toml::Table::new();
        let mut light = toml::Table::new();
        let mut view = toml::Table::new();
        let mut acc = toml::Table::new();
        fn put<V: Into<toml::Value>>(t: &mut toml::Table, k: &str, v: Option<V>) {
            if let Some(v) = v {
                t.insert(k.into(), v.into());
            }
        }
        let vecs = |v: &Option<Vec<DVec3>>| {
            v.as_ref().map(|v| {
                toml::Value::Array(
                    v.iter().map(|d| toml::Value::Array(d.to_array().map(toml::Value::Float).to_vec())).collect(),
                )
            })
        };
        let path = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
        put(&mut t, "mesh", path(&self.mesh));
        put(&mut t, "resolution", self.resolution.map(i64::from));
        put(&mut t, "paint", self.paint.clone());
        put(&mut t, "uv", self.uv.clone());
        put(&mut t, "padding", self.padding.map(i64::from));
        put(&mut t, "uv_set", self.uv_set.map(i64::from));
        put(&mut t, "scale", self.scale);
        put(&mut t, "gutter", self.gutter.map(i64::from));
        put(&mut t, "seed", self.seed.map(|s| s as i64));
        put(&mut t, "model", self.model.clone());
        put(&mut t, "double_sided", self.double_sided);
        put(&mut t, "float", self.float);
        put(&mut t, "out", path(&self.out));
        put(&mut t, "layout", self.layout.clone());
        put(
            &mut t,
            "channels",
            self.channels.as_ref().map(|c| toml::Value::Array(c.iter().cloned().map(toml::Value::String).collect())),
        );
        put(&mut t, "pair", self.pair);
        put(&mut t, "shard", self.shard.clone());
        put(&mut t, "flakes", self.flakes.clone());
        put(&mut t, "max_memory", self.max_memory.clone());
        put(&mut t, "threads", self.threads.map(i64::from));
        put(&mut t, "perf", self.perf);
        put(&mut light, "dir", vecs(&self.light_dir));
        put(&mut light, "set", self.light_set.clone());
        put(&mut light, "radius_deg", self.light_radius_deg);
        put(&mut light, "pos", vecs(&self.light_pos));
        put(&mut light, "radius_m", self.light_radius_m);
        put(&mut view, "dir", vecs(&self.view_dir));
        put(&mut view, "set", self.view_set.clone());
        put(&mut view, "camera", vecs(&self.camera));
        put(&mut acc, "table_size", self.table_size.map(i64::from));
        put(&mut acc, "bernoulli_threshold", self.bernoulli_threshold);
        put(&mut acc, "normal_threshold", self.normal_threshold);
        put(&mut acc, "depth_cutoff", self.depth_cutoff);
        put(&mut acc, "normal_table_step", self.normal_table_step);
        for (k, sub) in [("light", light), ("view", view), ("accuracy", acc)] {
            if !sub.is_empty() {
                t.insert(k.into(), toml::Value::Table(sub));
            }
        }
        t
    }

    /// Validates the options into a job, with the defaults for what is unset.
    pub fn build(&self) -> Result<BakeJob, ParamError> {
        let resolution = self.resolution.unwrap_or(1024);
        Bounds::closed(1.0, MAX_RESOLUTION as f64).check("--resolution", "", resolution as f64)?;
        let paint = paint::resolve(self.paint.as_deref().unwrap_or("silver"))?;
        if let Some(scale) = self.scale {
            Bounds::positive(1e6).check("--scale", "", scale)?;
        }
        if let Some(set) = self.uv_set {
            Bounds::closed(0.0, 31.0).check("--uv-set", "", set as f64)?;
        }
        let uv = match self.uv.as_deref().unwrap_or("auto") {
            "auto" => UvMode::Auto,
            "existing" => UvMode::Existing,
            "unwrap" => UvMode::Unwrap,
            "xatlas" => UvMode::Xatlas,
            other => return Err(choice("--uv", other, &["auto", "existing", "unwrap", "xatlas"])),
        };
        let depth_model = match self.model.as_deref().unwrap_or("masking") {
            "masking" => DepthModel::Masking,
            "no-masking" => DepthModel::NoMasking,
            other => return Err(choice("--model", other, &["masking", "no-masking"])),
        };
        let layout = match self.layout.as_deref().unwrap_or("layers") {
            "layers" => Layout::Layers,
            "grid" => Layout::Grid,
            "files" => Layout::Files,
            other => return Err(choice("--layout", other, &["layers", "grid", "files"])),
        };
        let channels = match &self.channels {
            None => ChannelSet::ALL,
            Some(list) => ChannelSet::parse(list)?,
        };
        let defaults = Settings::default();
        let settings = Settings {
            depth_model,
            // Table size 0 asks for the defining formula (the reference the report measures against).
            p_evaluation: match self.table_size {
                None => defaults.p_evaluation,
                Some(0) => Evaluation::Direct,
                Some(n) => Evaluation::Table(n as usize),
            },
            bernoulli_below: self.bernoulli_threshold.unwrap_or(defaults.bernoulli_below),
            normal_above: self.normal_threshold.unwrap_or(defaults.normal_above),
            depth_cutoff: self.depth_cutoff.unwrap_or(defaults.depth_cutoff),
            normal_table_step: self.normal_table_step.unwrap_or(defaults.normal_table_step),
            ..defaults
        };
        settings.validate("--accuracy")?;

        let mut lights: Vec<Light> = Vec::new();
        let radius =
            AngularRadius::from_deg(self.light_radius_deg.unwrap_or(AngularRadius::SUN_DEG), "--light-radius-deg")?;
        let mut dirs = self.light_dir.clone().unwrap_or_default();
        if let Some(set) = &self.light_set {
            dirs.extend(direction_set(set, "--light-set")?);
        }
        for &d in &dirs {
            lights.push(Light::Directional { to_light: unit(d, "--light-dir (scene key light.dir)")?, radius });
        }
        if let Some(ps) = &self.light_pos {
            let r = self.light_radius_m.unwrap_or(0.05);
            if !(r > 0.0 && r.is_finite()) {
                return Err(ParamError::new(
                    "--light-radius-m",
                    "",
                    format!("{r} is not > 0; give the lamp's radius in metres"),
                ));
            }
            lights.extend(ps.iter().map(|&position| Light::Sphere { position, radius_m: r }));
        }
        if lights.is_empty() {
            lights.push(Light::Directional { to_light: DVec3::from(DEFAULT_LIGHT).normalize(), radius });
        }
        let mut views: Vec<View> = Vec::new();
        let mut vdirs = self.view_dir.clone().unwrap_or_default();
        if let Some(set) = &self.view_set {
            vdirs.extend(direction_set(set, "--view-set")?);
        }
        views.extend(
            vdirs
                .iter()
                .map(|&d| unit(d, "--view-dir (scene key view.dir)").map(View::Distant))
                .collect::<Result<Vec<_>, _>>()?,
        );
        views.extend(self.camera.iter().flatten().map(|&c| View::Camera(c)));
        if views.is_empty() {
            views.push(View::Distant(DVec3::from(DEFAULT_VIEW).normalize()));
        }
        let layers = if self.pair.unwrap_or(false) {
            if lights.len() != views.len() {
                return Err(ParamError::new(
                    "--pair",
                    "",
                    format!(
                        "{} lights and {} views cannot be zipped; give as many of each, or drop --pair",
                        lights.len(),
                        views.len()
                    ),
                ));
            }
            let w = digits(lights.len());
            lights
                .iter()
                .zip(&views)
                .enumerate()
                .map(|(i, (&light, &view))| NamedLayer { name: format!("p{i:0w$}"), layer: Layer { light, view } })
                .collect()
        } else {
            let (wl, wv) = (digits(lights.len()), digits(views.len()));
            let mut v = Vec::new();
            for (i, &light) in lights.iter().enumerate() {
                for (j, &view) in views.iter().enumerate() {
                    v.push(NamedLayer { name: format!("l{i:0wl$}v{j:0wv$}"), layer: Layer { light, view } });
                }
            }
            v
        };
        let shard = self.shard.as_deref().map(Shard::parse).transpose()?;
        let flakes = match self.flakes.as_deref() {
            None if layers.len() > 1 => FlakeMode::Coherent,
            None => FlakeMode::Independent,
            Some("coherent") => FlakeMode::Coherent,
            Some("independent") => FlakeMode::Independent,
            Some(other) => return Err(choice("--flakes", other, &["coherent", "independent"])),
        };
        Ok(BakeJob {
            mesh: self.mesh.clone().unwrap_or_else(|| DEFAULT_MESH.into()),
            resolution,
            uv,
            padding: self.padding.unwrap_or(4),
            uv_set: self.uv_set,
            scale_m: self.scale.unwrap_or(1.0) as f32,
            gutter: self.gutter.unwrap_or(4),
            paint,
            settings,
            layers,
            seed: self.seed.unwrap_or(1),
            double_sided: self.double_sided.unwrap_or(false),
            half: !self.float.unwrap_or(false),
            out: self.out.clone().unwrap_or_else(|| DEFAULT_OUT.into()),
            layout,
            channels,
            shard,
            flakes,
            max_memory: match &self.max_memory {
                None => crate::job::default_memory_limit(),
                Some(m) => parse_bytes(m)?,
            },
            scene: self.to_table(),
        })
    }
}

/// `12G`, `800M`, `1.5T` or a plain number of bytes.
fn parse_bytes(s: &str) -> Result<u64, ParamError> {
    let t = s.trim();
    let (num, mult) = match t.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => {
            let m = match c.to_ascii_uppercase() {
                'K' => 1u64 << 10,
                'M' => 1 << 20,
                'G' => 1 << 30,
                'T' => 1 << 40,
                _ => 0,
            };
            (&t[..i], m)
        }
        _ => (t, 1),
    };
    match num.trim().parse::<f64>() {
        Ok(x) if mult > 0 && x.is_finite() && x > 0.0 => Ok((x * mult as f64) as u64),
        _ => Err(ParamError::new(
            "--max-memory",
            "",
            format!("`{s}` is not a size; give e.g. 12G, 800M or a number of bytes"),
        )),
    }
}

fn digits(n: usize) -> usize {
    n.saturating_sub(1).max(1).to_string().len().max(2)
}

fn choice(flag: &str, got: &str, allowed: &[&str]) -> ParamError {
    ParamError::new(flag, "", format!("`{got}` is not one of: {}", allowed.join(", ")))
}

fn unit(d: DVec3, flag: &str) -> Result<DVec3, ParamError> {
    if d.is_finite() && d.length_squared() > 1e-24 {
        Ok(d.normalize())
    } else {
        Err(ParamError::new(flag, "", format!("{:?} is not a direction; give a non-zero finite vector", d.to_array())))
    }
}

fn vectors(s: &mut Section, key: &'static str) -> Result<Option<Vec<DVec3>>, ParamError> {
    let (origin, full) = (s.origin(), s.key(key));
    let bad = || ParamError::new(origin, &full, "must be [x, y, z] or a list of them, finite numbers");
    let Some(v) = s.raw(key) else { return Ok(None) };
    let num = |v: &toml::Value| match v {
        toml::Value::Float(x) if x.is_finite() => Some(*x),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    };
    let one = |v: &toml::Value| -> Option<DVec3> {
        let a = v.as_array()?;
        match a.as_slice() {
            [x, y, z] => Some(DVec3::new(num(x)?, num(y)?, num(z)?)),
            _ => None,
        }
    };
    let a = v.as_array().ok_or_else(bad)?;
    if a.iter().all(|x| !x.is_array()) {
        return one(v).map(|d| Some(vec![d])).ok_or_else(bad);
    }
    a.iter().map(|x| one(x).ok_or_else(bad)).collect::<Result<Vec<_>, _>>().map(Some)
}

/// A set of unit directions around +Y (glTF up): `hemisphere:N` (Fibonacci spiral, even
/// spread), `ring:ELEV_DEG:N` (N azimuths at one elevation), `grid:NELEV:NAZIM`.
pub fn direction_set(spec: &str, flag: &str) -> Result<Vec<DVec3>, ParamError> {
    let bad = |why: &str| {
        ParamError::new(flag, "", format!("`{spec}` {why}; use hemisphere:N, ring:ELEV_DEG:N or grid:NELEV:NAZIM"))
    };
    let parts: Vec<&str> = spec.split(':').collect();
    let count = |s: &str| {
        s.parse::<usize>().ok().filter(|&n| (1..=4096).contains(&n)).ok_or_else(|| bad("needs a count in [1, 4096]"))
    };
    let dir = |elev: f64, azim: f64| DVec3::new(elev.cos() * azim.cos(), elev.sin(), elev.cos() * azim.sin());
    match parts.as_slice() {
        ["hemisphere", n] => {
            let n = count(n)?;
            let golden = PI * (3.0 - 5f64.sqrt());
            // Equal-area rings: cos(theta) uniform in (0, 1], never exactly grazing.
            Ok((0..n)
                .map(|i| {
                    let y = 1.0 - (i as f64 + 0.5) / n as f64;
                    dir(y.asin(), golden * i as f64)
                })
                .collect())
        }
        ["ring", elev, n] => {
            let n = count(n)?;
            let e = elev
                .parse::<f64>()
                .ok()
                .filter(|e| *e > 0.0 && *e <= 90.0)
                .ok_or_else(|| bad("needs an elevation in (0, 90] degrees"))?;
            Ok((0..n).map(|j| dir(e.to_radians(), 2.0 * PI * j as f64 / n as f64)).collect())
        }
        ["grid", ne, na] => {
            let (ne, na) = (count(ne)?, count(na)?);
            let mut v = Vec::with_capacity(ne * na);
            for i in 0..ne {
                let e = 0.5 * PI * (i as f64 + 0.5) / ne as f64;
                for j in 0..na {
                    v.push(dir(e, 2.0 * PI * j as f64 / na as f64));
                }
            }
            Ok(v)
        }
        _ => Err(bad("is not a direction set")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direction_sets_are_unit_and_above_the_horizon() {
        for spec in ["hemisphere:8", "ring:30:5", "grid:3:4"] {
            let v = direction_set(spec, "x").unwrap();
            assert!(v.iter().all(|d| (d.length() - 1.0).abs() < 1e-12 && d.y > 0.0), "{spec}");
        }
        assert_eq!(direction_set("grid:3:4", "x").unwrap().len(), 12);
        let ring = direction_set("ring:30:4", "x").unwrap();
        assert!(ring.iter().all(|d| (d.y - 0.5).abs() < 1e-12));
        // An even spread: the mean of a Fibonacci hemisphere points up.
        let h = direction_set("hemisphere:64", "x").unwrap();
        let m: DVec3 = h.iter().sum::<DVec3>() / 64.0;
        assert!(m.x.abs() < 0.05 && m.z.abs() < 0.05 && (m.y - 0.5).abs() < 0.01, "{m:?}");
        assert!(direction_set("cone:3", "--light-set").unwrap_err().to_string().contains("hemisphere:N"));
    }

    #[test]
    fn scene_file_keys_round_trip_through_the_record() {
        let text = r#"
            mesh = "m.glb"
            resolution = 64
            seed = 9
            layout = "grid"
            channels = ["rgb", "A"]
            [light]
            dir = [[0, 1, 0], [0.5, 1, 0]]
            radius_deg = 0.5
            [view]
            set = "ring:40:3"
            [accuracy]
            table_size = 512
        "#;
        let t = parse_toml("s.toml", text).unwrap();
        let o = Options::from_table("s.toml", &t).unwrap();
        assert_eq!(o.light_dir.as_ref().unwrap().len(), 2);
        let again = Options::from_table("record", &o.to_table()).unwrap();
        assert_eq!(o, again);
        let job = o.build().unwrap();
        assert_eq!(job.layers.len(), 6);
        assert_eq!(job.layers[4].name, "l01v01");
        assert_eq!(job.layout, Layout::Grid);
    }

    #[test]
    fn flags_override_the_scene_file() {
        let file = Options { resolution: Some(64), seed: Some(3), ..Options::default() };
        let flags = Options { seed: Some(5), ..Options::default() };
        let o = file.overlay(flags);
        assert_eq!((o.resolution, o.seed), (Some(64), Some(5)));
    }

    #[test]
    fn unknown_scene_key_names_the_nearest() {
        let t = parse_toml("s.toml", "[light]\nradius_degs = 1\n").unwrap();
        let e = Options::from_table("s.toml", &t).unwrap_err();
        assert!(e.to_string().contains("did you mean `light.radius_deg`"), "{e}");
    }

    #[test]
    fn pair_needs_equal_counts() {
        let o = Options {
            light_set: Some("ring:30:3".into()),
            view_set: Some("ring:30:2".into()),
            pair: Some(true),
            ..Options::default()
        };
        assert!(o.build().unwrap_err().to_string().contains("cannot be zipped"));
        let o = Options { view_set: Some("ring:30:3".into()), ..o };
        assert_eq!(o.build().unwrap().layers.len(), 3);
    }
}
