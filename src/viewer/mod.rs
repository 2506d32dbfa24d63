//! `sparklebake viewer`: a self-contained folder that renders a bake with three.js, the sparkle
//! map added to a standard PBR material as `E_perp * map`. The three.js files the page imports
//! are committed in `src/viewer/three/` (with three.js's licence) and built into the binary, so
//! an installed binary writes a working viewer anywhere; a test checks them against the version
//! `src/viewer/package-lock.json` pins. Nothing is fetched at run time.

use std::fmt;
use std::path::{Path, PathBuf};

use crate::output::{self, ExrImage, Sidecar, WriteError};
use crate::samples::f16_bits;

/// The page, with its three.js import map and controls.
const INDEX_HTML: &str = include_str!("index.html");

/// The three.js files the page imports, relative to the `three` package, as built in.
pub const THREE_FILES: [(&str, &[u8]); 3] = [
    ("build/three.module.min.js", include_bytes!("three/build/three.module.min.js")),
    ("examples/jsm/loaders/GLTFLoader.js", include_bytes!("three/examples/jsm/loaders/GLTFLoader.js")),
    ("examples/jsm/utils/BufferGeometryUtils.js", include_bytes!("three/examples/jsm/utils/BufferGeometryUtils.js")),
];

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

/// A bake read back for display: its sidecar, mesh bytes, and per layer the RGB sparkle map and
/// coverage, pixel-indexed at the atlas resolution.
struct Bake {
    sidecar: Sidecar,
    glb: Vec<u8>,
    resolution: usize,
    /// Per layer: R, G, B, A planes.
    maps: Vec<[Vec<f32>; 4]>,
}

fn read_bake(exr: &Path) -> Result<Bake, ViewerError> {
    let sidecar_path = exr.with_extension("json");
    let sidecar: Sidecar =
        std::fs::read(&sidecar_path).ok().and_then(|b| serde_json::from_slice(&b).ok()).ok_or_else(|| {
            input(
                &sidecar_path,
                "cannot read the sidecar; give the .exr of a sparklebake bake, with its .json beside it",
            )
        })?;
    let glb_path = exr.with_extension("glb");
    let glb = std::fs::read(&glb_path).map_err(|e| input(&glb_path, format!("cannot read the baked mesh: {e}")))?;
    let layers = &sidecar.layers;
    if layers.is_empty() {
        return Err(input(&sidecar_path, "lists no layers"));
    }
    let res = sidecar.resolution as usize;
    let layout = sidecar.layout.as_str();
    let whole = if layout == "files" { None } else { Some(read(exr)?) };
    let mut maps = Vec::with_capacity(layers.len());
    for l in layers {
        let name = &l.name;
        let own;
        let (img, prefix, tile) = match layout {
            "files" => {
                own = read(&exr.with_file_name(l.file.as_deref().unwrap_or_default()))?;
                (&own, String::new(), None)
            }
            "grid" => {
                let tile = l.tile.map(|t| (t[0] as usize, t[1] as usize));
                (whole.as_ref().expect("read above"), String::new(), tile)
            }
            _ => (whole.as_ref().expect("read above"), l.channel_prefix.clone().unwrap_or_default(), None),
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
        if x0 + res > w || y0 + res > img.height as usize || r.len() < w * img.height as usize {
            return Err(input(
                exr,
                format!("layer {name} does not fit the image; the sidecar does not belong to this EXR"),
            ));
        }
        let mut planes: [Vec<f32>; 4] = std::array::from_fn(|_| Vec::with_capacity(res * res));
        for y in 0..res {
            for x in 0..res {
                let i = (y0 + y) * w + x0 + x;
                planes[0].push(r[i]);
                planes[1].push(g[i]);
                planes[2].push(b[i]);
                planes[3].push(a.as_ref().map_or(1.0, |a| a[i]));
            }
        }
        maps.push(planes);
    }
    Ok(Bake { sidecar, glb, resolution: res, maps })
}

/// Writes the viewer of the bake whose EXR is `exr` (any layout) into `dir`, with the built-in
/// three.js or the one of the `three` package folder given.
pub fn write(exr: &Path, dir: &Path, three: Option<&Path>) -> Result<(), ViewerError> {
    let Bake { sidecar, glb, resolution: res, maps } = read_bake(exr)?;
    let layers = &sidecar.layers;
    let bits: Vec<u16> = maps
        .iter()
        .flat_map(|[r, g, b, a]| (0..r.len()).flat_map(move |i| [r[i], g[i], b[i], a[i]]))
        .map(f16_bits)
        .collect();
    let view = layers[0].view();
    let meta = serde_json::json!({
        "width": res,
        "height": res,
        "paint": sidecar.paint,
        "view_dir": view,
        "exposure": 2.5,
        "layers": layers.iter().map(|l| serde_json::json!({
            "name": l.name,
            "light_dir": l.light(),
        })).collect::<Vec<_>>(),
    });
    let werr = ViewerError::Write;
    output::write_atomic(&dir.join("index.html"), INDEX_HTML.as_bytes()).map_err(werr)?;
    output::write_atomic(&dir.join("mesh.glb"), &glb).map_err(werr)?;
    output::write_atomic(&dir.join("viewer.json"), meta.to_string().as_bytes()).map_err(werr)?;
    let bytes: Vec<u8> = bits.iter().flat_map(|b| b.to_le_bytes()).collect();
    output::write_atomic(&dir.join("layers.bin"), &bytes).map_err(werr)?;
    for (f, built_in) in THREE_FILES {
        let js = match three {
            None => built_in.to_vec(),
            Some(three) => {
                let src = three.join(f);
                std::fs::read(&src).map_err(|_| {
                    input(&src, "not a three.js package folder; leave out --three to use the built-in one")
                })?
            }
        };
        output::write_atomic(&dir.join("three").join(f), &js).map_err(werr)?;
    }
    Ok(())
}

/// Renders the baked mesh from the bake's view, the way the viewer page does (orthographic along
/// the view, a Lambert base lit by the layer's light plus `E_perp * map`), to a PNG of `size`
/// pixels square: for people who would rather look than load an engine.
pub fn preview(exr: &Path, layer: usize, size: u32, png: &Path) -> Result<(), ViewerError> {
    use glam::{DVec2, DVec3};
    let bake = read_bake(exr)?;
    let layers = &bake.sidecar.layers;
    let l =
        layers.get(layer).ok_or_else(|| input(exr, format!("has {} layers; give --layer below that", layers.len())))?;
    let vec = |v: Option<[f64; 3]>| v.map_or(DVec3::Y, |v| DVec3::from(v).normalize_or_zero());
    let (light, view) = (vec(l.light()), vec(l.view()));
    let mesh = crate::mesh::load_slice(&bake.glb, &exr.with_extension("glb")).map_err(|e| input(exr, e.to_string()))?;
    let uvs = mesh.uvs(0).ok_or_else(|| input(exr, "the baked mesh has no UVs"))?.to_vec();
    // Camera frame as in the page: looking along -view, Y up, half-height = half the box diagonal.
    let up = if view.y.abs() > 0.999 { DVec3::NEG_Z } else { DVec3::Y };
    let x_axis = up.cross(view).normalize();
    let y_axis = view.cross(x_axis);
    let (lo, hi) = mesh
        .positions
        .iter()
        .fold((DVec3::splat(f64::MAX), DVec3::splat(f64::MIN)), |(a, b), p| (a.min(p.as_dvec3()), b.max(p.as_dvec3())));
    let (centre, radius) = ((lo + hi) / 2.0, (hi - lo).length() / 2.0);
    let n = size as usize;
    let to_px = |p: DVec3| {
        let q = p - centre;
        DVec2::new((q.dot(x_axis) / radius + 1.0) * 0.5 * n as f64, (1.0 - q.dot(y_axis) / radius) * 0.5 * n as f64)
    };
    let mut depth = vec![f64::MAX; n * n];
    let mut rgb = vec![[0.0f32; 3]; n * n];
    let map = &bake.maps[layer];
    let res = bake.resolution;
    let sample = |uv: glam::Vec2, c: usize| -> f32 {
        let (x, y) = (
            (uv.x * res as f32 - 0.5).clamp(0.0, res as f32 - 1.0),
            (uv.y * res as f32 - 0.5).clamp(0.0, res as f32 - 1.0),
        );
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(res - 1), (y0 + 1).min(res - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let at = |x: usize, y: usize| map[c][y * res + x];
        (at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx) * (1.0 - fy) + (at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx) * fy
    };
    let exposure = 2.5f32;
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| i as usize);
        let (pa, pb, pc) = (
            to_px(mesh.positions[a].as_dvec3()),
            to_px(mesh.positions[b].as_dvec3()),
            to_px(mesh.positions[c].as_dvec3()),
        );
        let area = (pb - pa).perp_dot(pc - pa);
        if area.abs() < 1e-12 {
            continue;
        }
        let (min, max) =
            (pa.min(pb).min(pc).floor().max(DVec2::ZERO), pa.max(pb).max(pc).ceil().min(DVec2::splat(n as f64)));
        for y in min.y as usize..max.y as usize {
            for x in min.x as usize..max.x as usize {
                let p = DVec2::new(x as f64 + 0.5, y as f64 + 0.5);
                let w = [
                    (pc - pb).perp_dot(p - pb) / area,
                    (pa - pc).perp_dot(p - pc) / area,
                    (pb - pa).perp_dot(p - pa) / area,
                ];
                if w.iter().any(|&w| w < 0.0) {
                    continue;
                }
                let pos = mesh.positions[a].as_dvec3() * w[0]
                    + mesh.positions[b].as_dvec3() * w[1]
                    + mesh.positions[c].as_dvec3() * w[2];
                let z = -(pos - centre).dot(view);
                let i = y * n + x;
                if z >= depth[i] {
                    continue;
                }
                depth[i] = z;
                let normal = (mesh.normals[a].as_dvec3() * w[0]
                    + mesh.normals[b].as_dvec3() * w[1]
                    + mesh.normals[c].as_dvec3() * w[2])
                    .normalize_or_zero();
                let uv = uvs[a] * w[0] as f32 + uvs[b] * w[1] as f32 + uvs[c] * w[2] as f32;
                let lambert = (0.43 * normal.dot(light).max(0.0) / std::f64::consts::PI) as f32 + 0.02;
                rgb[i] = std::array::from_fn(|k| exposure * (lambert + sample(uv, k)));
            }
        }
    }
    let bytes =
        output::encode_png(size, size, &rgb, 1.0).map_err(|e| ViewerError::Write(WriteError::encoding(png, e)))?;
    output::write_atomic(png, &bytes).map_err(ViewerError::Write)
}
