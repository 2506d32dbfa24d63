//! UVs for the atlas: the mesh's own `TEXCOORD_0` when usable, else an xatlas unwrap that fits
//! one atlas of the requested resolution.

mod lscm;
mod xatlas;

use std::fmt;

use glam::{Vec2, Vec3};

use crate::mesh::Mesh;

/// Where the atlas UVs come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UvMode {
    /// The mesh's own UVs when present, inside [0, 1] and not overlapping; else unwrap.
    #[default]
    Auto,
    Existing,
    Xatlas,
}

/// A mesh with atlas UVs in [0, 1] (glTF convention: v = 0 is the top row of the image).
#[derive(Debug, Clone)]
pub struct UvMesh {
    /// World-space positions, m.
    pub positions: Vec<Vec3>,
    /// Unit world-space normals.
    pub normals: Vec<Vec3>,
    pub uvs: Vec<Vec2>,
    pub triangles: Vec<[u32; 3]>,
    pub source: UvSource,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UvSource {
    Existing,
    /// Unwrapped by xatlas into `charts` charts at `texels_per_m` texels per metre.
    Xatlas {
        charts: u32,
        texels_per_m: f32,
    },
}

/// Why UVs could not be had.
#[derive(Debug, Clone, PartialEq)]
pub enum UnwrapError {
    /// `--uv existing` on a mesh without `TEXCOORD_0`.
    NoUvs,
    /// Existing UVs that leave [0, 1] or are not finite.
    UvsOutOfRange { vertex: usize, uv: [f32; 2] },
    /// xatlas failed or could not fit the mesh into one atlas.
    Xatlas(String),
}

impl fmt::Display for UnwrapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            UnwrapError::NoUvs => write!(f, "the mesh has no TEXCOORD_0; use --uv auto or --uv xatlas to unwrap it"),
            UnwrapError::UvsOutOfRange { vertex, uv } => write!(
                f,
                "TEXCOORD_0 of vertex {vertex} is {uv:?}, outside [0, 1] (tiling UVs cannot address one atlas); use --uv xatlas"
            ),
            UnwrapError::Xatlas(why) => write!(f, "xatlas unwrap failed: {why}; try another --padding or --resolution"),
        }
    }
}

impl std::error::Error for UnwrapError {}

/// The mesh with its own UVs, checked to lie in [0, 1].
pub fn existing(mesh: &Mesh) -> Result<UvMesh, UnwrapError> {
    let uvs = mesh.uvs.as_ref().ok_or(UnwrapError::NoUvs)?;
    let used = used_vertices(mesh);
    let eps = 1e-4;
    if let Some((vertex, uv)) = uvs.iter().enumerate().find(|(i, uv)| {
        used[*i] && !(uv.is_finite() && uv.cmpge(Vec2::splat(-eps)).all() && uv.cmple(Vec2::splat(1.0 + eps)).all())
    }) {
        return Err(UnwrapError::UvsOutOfRange { vertex, uv: uv.to_array() });
    }
    Ok(UvMesh {
        positions: mesh.positions.clone(),
        normals: mesh.normals.clone(),
        uvs: uvs.iter().map(|uv| uv.clamp(Vec2::ZERO, Vec2::ONE)).collect(),
        triangles: mesh.triangles.clone(),
        source: UvSource::Existing,
    })
}

fn used_vertices(mesh: &Mesh) -> Vec<bool> {
    let mut used = vec![false; mesh.positions.len()];
    for t in &mesh.triangles {
        for &i in t {
            used[i as usize] = true;
        }
    }
    used
}

/// Largest atlas side that xatlas packs at full resolution.
const PACK_MAX: u32 = 1024;

/// Unwraps with xatlas into one atlas of `resolution` texels square with `padding` texels
/// between charts. The texel density is searched so that every chart fits, none is dropped.
pub fn unwrap(mesh: &Mesh, resolution: u32, padding: u32) -> Result<UvMesh, UnwrapError> {
    let positions: Vec<[f32; 3]> = mesh.positions.iter().map(|p| p.to_array()).collect();
    let normals: Vec<[f32; 3]> = mesh.normals.iter().map(|n| n.to_array()).collect();
    let indices: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
    let area: f64 = mesh
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize].as_dvec3());
            0.5 * (b - a).cross(c - a).length()
        })
        .sum();
    // xatlas packs on a raster of the atlas, so its time grows with the resolution squared.
    // Large atlases are packed at PACK_MAX texels and scaled up: the layout is the same, and the
    // padding, rounded up at the small scale, is at least the one asked for at the large.
    let pack_res = resolution.min(PACK_MAX);
    let up = resolution as f64 / pack_res as f64;
    let padding = if padding == 0 { 0 } else { (padding as f64 / up).ceil() as u32 };
    let r = pack_res as f64;
    // Packing fills about half the square on typical meshes: start there, then rescale by the
    // size xatlas reports until the atlas fits with little room to spare.
    let mut tpu = (0.5 * r * r / area).sqrt();
    let charts = xatlas::Charts::new(&positions, &normals, &indices).map_err(UnwrapError::Xatlas)?;
    let mut best: Option<(xatlas::Packed, f64)> = None;
    for _ in 0..8 {
        let packed = charts.pack(tpu as f32, padding, pack_res).map_err(UnwrapError::Xatlas)?;
        let side = packed.width.max(packed.height) as f64;
        if side <= r {
            let fill = side / r;
            if best.as_ref().is_none_or(|(b, _)| b.width.max(b.height) < packed.width.max(packed.height)) {
                best = Some((packed, tpu));
            }
            if fill > 0.93 {
                break;
            }
        }
        tpu *= 0.97 * r / side.max(1.0);
    }
    let Some((packed, tpu)) = best else {
        return Err(UnwrapError::Xatlas(format!("the charts do not fit a {resolution}x{resolution} atlas")));
    };
    // xatlas leaves out faces it deems degenerate (UV (0, 0)); they must not hide real surface.
    let dropped: f64 = packed
        .indices
        .chunks_exact(3)
        .filter(|t| t.iter().any(|&i| !packed.placed[i as usize]))
        .map(|t| {
            let [a, b, c] = [0, 1, 2].map(|k| mesh.positions[packed.xref[t[k] as usize] as usize].as_dvec3());
            0.5 * (b - a).cross(c - a).length()
        })
        .sum();
    if dropped > 1e-6 * area {
        return Err(UnwrapError::Xatlas(format!(
            "xatlas left out faces of {:.3e} m² ({:.2e} of the surface)",
            dropped,
            dropped / area
        )));
    }
    let scale = 1.0 / pack_res as f32;
    let triangles = packed.indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
    Ok(UvMesh {
        positions: packed.xref.iter().map(|&i| mesh.positions[i as usize]).collect(),
        normals: packed.xref.iter().map(|&i| mesh.normals[i as usize]).collect(),
        uvs: packed.uv.iter().map(|uv| Vec2::new(uv[0], uv[1]) * scale).collect(),
        triangles,
        source: UvSource::Xatlas { charts: packed.charts, texels_per_m: (tpu * up) as f32 },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sample panel, curved and unwrapped as one chart, keeps its angles in the atlas: the
    /// conformal map is wired into xatlas, solved, and consistently oriented.
    #[test]
    fn the_curved_panel_unwraps_conformally() {
        let mesh = crate::mesh::load(std::path::Path::new("meshes/panel.glb")).unwrap();
        let uv = unwrap(&mesh, 1024, 4).unwrap();
        let (mut worst, mut sum, mut signs) = (0.0f32, 0.0f32, [0usize; 2]);
        for t in &uv.triangles {
            let [a, b, c] = t.map(|i| i as usize);
            let (e1, e2) = (uv.positions[b] - uv.positions[a], uv.positions[c] - uv.positions[a]);
            let (f1, f2) = (uv.uvs[b] - uv.uvs[a], uv.uvs[c] - uv.uvs[a]);
            let d = (f1.angle_to(f2).abs() - e1.angle_between(e2)).abs();
            (worst, sum) = (worst.max(d), sum + d);
            signs[usize::from(f1.perp_dot(f2) > 0.0)] += 1;
        }
        let mean = sum / uv.triangles.len() as f32;
        assert!(signs[0] == 0 || signs[1] == 0, "flipped triangles: {signs:?}");
        assert!(mean < 1e-3 && worst < 1e-2, "mean {mean}, worst {worst}");
    }
}
