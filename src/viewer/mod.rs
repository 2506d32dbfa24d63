//! `sparklebake viewer`: a self-contained folder that renders a bake with three.js, the sparkle
//! map added to a standard PBR material as `E_perp * map`. three.js is installed from the npm
//! registry into `viewer/node_modules` (`npm ci --prefix viewer`) and copied into every folder;
//! nothing is fetched at run time.

use std::fmt;
use std::path::{Path, PathBuf};

use crate::output::{self, ExrImage, WriteError, f16_bits};

/// The page, with its three.js import map and controls.
const INDEX_HTML: &str = include_str!("index.html");

/// The three.js files the page imports, relative to the `three` package.
const THREE_FILES: [&str; 3] =
    ["build/three.module.min.js", "examples/jsm/loaders/GLTFLoader.js", "examples/jsm/utils/BufferGeometryUtils.js"];

/// Where `npm ci --prefix viewer` puts three.js in this source tree.
pub fn default_three_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("viewer/node_modules/three")
}

/// Why a viewer could not be written.
#[derive(Debug)]
pub enum ViewerError {
    /// A bake output that is missing or unreadable, with a hint.
    Input {
        path: PathBuf,
        reason: String,
    },
    Write(WriteError),
}

impl fmt::Display for ViewerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ViewerError::Input { path, reason } => write!(f, "{}: {reason}", path.display()),
            ViewerError::Write(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for ViewerError {}

fn input(path: &Path, reason: impl Into<String>) -> ViewerError {
    ViewerError::Input { path: path.to_path_buf(), reason: reason.into() }
}

fn read(path: &Path) -> Result<ExrImage, ViewerError> {
    output::read_exr(path).map_err(|e| input(path, e))
}

/// Writes the viewer of the bake whose EXR is `exr` (any layout) into `dir`.
pub fn write(exr: &Path, dir: &Path, three: &Path) -> Result<(), ViewerError> {
    let sidecar_path = exr.with_extension("json");
    let sidecar: serde_json::Value =
        std::fs::read(&sidecar_path).ok().and_then(|b| serde_json::from_slice(&b).ok()).ok_or_else(|| {
            input(
                &sidecar_path,
                "cannot read the sidecar; give the .exr of a sparklebake bake, with its .json beside it",
            )
        })?;
    let glb_path = exr.with_extension("glb");
    let glb = std::fs::read(&glb_path).map_err(|e| input(&glb_path, format!("cannot read the baked mesh: {e}")))?;
    let layers = sidecar["layers"]
        .as_array()
        .filter(|l| !l.is_empty())
        .ok_or_else(|| input(&sidecar_path, "lists no layers"))?;
    let res = sidecar["resolution"].as_u64().unwrap_or(0) as usize;
    let layout = sidecar["layout"].as_str().unwrap_or("layers");
    let whole = if layout == "files" { None } else { Some(read(exr)?) };
    let mut bits: Vec<u16> = Vec::with_capacity(layers.len() * res * res * 4);
    for l in layers {
        let name = l["name"].as_str().unwrap_or("");
        let own;
        let (img, prefix, tile) = match layout {
            "files" => {
                own = read(&exr.with_file_name(l["file"].as_str().unwrap_or_default()))?;
                (&own, String::new(), None)
            }
            "grid" => {
                let t: Vec<usize> =
                    l["tile"].as_array().into_iter().flatten().filter_map(|v| v.as_u64()).map(|v| v as usize).collect();
                (whole.as_ref().expect("read above"), String::new(), Some((t[0], t[1])))
            }
            _ => (whole.as_ref().expect("read above"), l["channel_prefix"].as_str().unwrap_or("").to_string(), None),
        };
        let channel = |c: &str| {
            img.channel(&format!("{prefix}{c}")).ok_or_else(|| {
                input(exr, format!("layer {name} has no channel {prefix}{c}; bake with the R, G, B channels"))
            })
        };
        let (r, g, b) = (channel("R")?, channel("G")?, channel("B")?);
        let a = img.channel("A");
        let w = img.width as usize;
        let (x0, y0) = tile.unwrap_or((0, 0));
        for y in 0..res {
            for x in 0..res {
                let i = (y0 + y) * w + x0 + x;
                let alpha = a.as_ref().map_or(1.0, |a| a[i]);
                bits.extend([r[i], g[i], b[i], alpha].map(f16_bits));
            }
        }
    }
    let view = layers[0]["view_dir"].as_array().or_else(|| layers[0]["camera"].as_array()).cloned().unwrap_or_default();
    let meta = serde_json::json!({
        "width": res,
        "height": res,
        "paint": sidecar["paint"],
        "view_dir": view,
        "exposure": 2.5,
        "layers": layers.iter().map(|l| serde_json::json!({
            "name": l["name"],
            "light_dir": l["light_dir"].as_array().or_else(|| l["light_pos"].as_array()).cloned().unwrap_or_default(),
        })).collect::<Vec<_>>(),
    });
    let werr = ViewerError::Write;
    output::write_atomic(&dir.join("index.html"), INDEX_HTML.as_bytes()).map_err(werr)?;
    output::write_atomic(&dir.join("mesh.glb"), &glb).map_err(werr)?;
    output::write_atomic(&dir.join("viewer.json"), meta.to_string().as_bytes()).map_err(werr)?;
    let bytes: Vec<u8> = bits.iter().flat_map(|b| b.to_le_bytes()).collect();
    output::write_atomic(&dir.join("layers.bin"), &bytes).map_err(werr)?;
    for f in THREE_FILES {
        let src = three.join(f);
        let js = std::fs::read(&src).map_err(|_| {
            input(
                &src,
                "three.js is not installed; run `npm ci --prefix viewer` in the source tree, or give --three DIR",
            )
        })?;
        output::write_atomic(&dir.join("three").join(f), &js).map_err(werr)?;
    }
    Ok(())
}
