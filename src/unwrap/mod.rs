//! UVs for the atlas: the mesh's own `TEXCOORD_n` when usable, else sparklebake's own unwrap
//! (`charts`: segmentation and projection, `pack`: packing), or xatlas for comparison.

mod charts;
mod lscm;
mod pack;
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
    /// The mesh's own UVs, or an error.
    Existing,
    /// sparklebake's own unwrap, whatever UVs the mesh has.
    Unwrap,
    /// The xatlas library's unwrap (for comparison: its chart growing is quadratic).
    Xatlas,
}

crate::config::named_choices!(UvMode { Auto = "auto", Existing = "existing", Unwrap = "unwrap", Xatlas = "xatlas" });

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
    /// The mesh's own `TEXCOORD_set`.
    Existing { set: u32 },
    /// Unwrapped by sparklebake into `charts` charts at `texels_per_m` texels per metre (small
    /// charts enlarged beyond it so that each face holds a texel).
    Unwrap { charts: u32, texels_per_m: f32 },
    /// Unwrapped by xatlas into `charts` charts at `texels_per_m` texels per metre.
    Xatlas { charts: u32, texels_per_m: f32 },
}

impl UvSource {
    /// The sidecar's name of the source.
    pub fn name(self) -> &'static str {
        match self {
            UvSource::Existing { .. } => "existing",
            UvSource::Unwrap { .. } => "unwrap",
            UvSource::Xatlas { .. } => "xatlas",
        }
    }

    /// The `TEXCOORD_n` set of the mesh's own UVs.
    pub fn set(self) -> Option<u32> {
        match self {
            UvSource::Existing { set } => Some(set),
            _ => None,
        }
    }

    /// Charts of an unwrap (`None` for the mesh's own UVs).
    pub fn charts(self) -> Option<u32> {
        match self {
            UvSource::Existing { .. } => None,
            UvSource::Unwrap { charts, .. } | UvSource::Xatlas { charts, .. } => Some(charts),
        }
    }
}

/// Why UVs could not be had.
#[derive(Debug, Clone, PartialEq)]
pub enum UnwrapError {
    /// `--uv existing` on a mesh without `TEXCOORD_set`.
    NoUvs { set: u32 },
    /// `TEXCOORD_set` on some primitives only; `missing` names the others.
    PartialUvs { set: u32, missing: Vec<String> },
    /// Existing UVs that leave [0, 1] by more than half a texel, or are not finite.
    UvsOutOfRange { set: u32, vertex: usize, uv: [f32; 2] },
    /// xatlas failed or could not fit the mesh into one atlas.
    Xatlas(String),
    /// The atlas holds no texel centre of the mesh.
    NoCells,
}

impl UnwrapError {
    /// Why existing UVs were not used, without the hint (`--uv auto` unwraps instead).
    pub fn short(&self) -> String {
        match self {
            UnwrapError::NoUvs { set } => format!("the mesh has no TEXCOORD_{set}"),
            UnwrapError::PartialUvs { set, missing } => {
                let names: Vec<&str> = missing.iter().take(3).map(String::as_str).collect();
                let more = if missing.len() > 3 { format!(" and {} more", missing.len() - 3) } else { String::new() };
                format!("TEXCOORD_{set} is missing from {}{more}", names.join(", "))
            }
            UnwrapError::UvsOutOfRange { set, vertex, uv } => {
                format!("TEXCOORD_{set} of vertex {vertex} is {uv:?}, outside [0, 1]")
            }
            other => other.to_string(),
        }
    }
}

impl fmt::Display for UnwrapError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            UnwrapError::NoUvs { .. } | UnwrapError::PartialUvs { .. } => {
                write!(f, "{}; use --uv auto or --uv unwrap to unwrap it, or --uv-set for another set", self.short())
            }
            UnwrapError::UvsOutOfRange { .. } => write!(
                f,
                "{} (tiling UVs cannot address one atlas); use --uv unwrap, or --uv-set for another set",
                self.short()
            ),
            UnwrapError::Xatlas(why) => write!(f, "xatlas unwrap failed: {why}; use --uv unwrap"),
            UnwrapError::NoCells => {
                write!(f, "no texel centre of the atlas is covered by the mesh; raise --resolution")
            }
        }
    }
}

impl std::error::Error for UnwrapError {}

/// The mesh with its own `TEXCOORD_set`, checked to lie in [0, 1] within half a texel of a
/// `resolution` atlas (and clamped to it).
pub fn existing(mesh: &Mesh, set: u32, resolution: u32) -> Result<UvMesh, UnwrapError> {
    let Some(uv_set) = mesh.uv_sets.get(set as usize) else {
        return Err(UnwrapError::NoUvs { set });
    };
    if !uv_set.missing.is_empty() {
        return Err(UnwrapError::PartialUvs { set, missing: uv_set.missing.clone() });
    }
    let uvs = &uv_set.uvs;
    let used = used_vertices(mesh);
    let eps = 0.5 / resolution as f32;
    if let Some((vertex, uv)) = uvs.iter().enumerate().find(|(i, uv)| {
        used[*i] && !(uv.is_finite() && uv.cmpge(Vec2::splat(-eps)).all() && uv.cmple(Vec2::splat(1.0 + eps)).all())
    }) {
        return Err(UnwrapError::UvsOutOfRange { set, vertex, uv: uv.to_array() });
    }
    Ok(UvMesh {
        positions: mesh.positions.clone(),
        normals: mesh.normals.clone(),
        uvs: uvs.iter().map(|uv| uv.clamp(Vec2::ZERO, Vec2::ONE)).collect(),
        triangles: mesh.triangles.clone(),
        source: UvSource::Existing { set },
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

/// Fill of the atlas the first density guess aims at.
const FIRST_FILL: f64 = 0.7;

/// Sample points of the search for folding charts over the whole surface.
const FOLD_SAMPLES: f64 = 2.0e6;

/// The mesh's world-space area, m².
fn surface_area(mesh: &Mesh) -> f64 {
    mesh.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize].as_dvec3());
            0.5 * (b - a).cross(c - a).length()
        })
        .sum()
}

/// sparklebake's own unwrap into one atlas of `resolution` texels square with `padding` texels
/// between charts: every face gets UVs (small pieces at least a texel per face), none overlaps,
/// and the result is the same for any thread count. It cannot fail.
pub fn unwrap(mesh: &Mesh, resolution: u32, padding: u32) -> UvMesh {
    let area = surface_area(mesh);
    let r = resolution as f64;
    let guess = (FIRST_FILL * r * r / area.max(1e-30)).sqrt();
    // Folds are looked for at about the atlas's density, on at most FOLD_SAMPLES points: a fold
    // smaller than that is rare, and the rasteriser counts any texel it makes overlap.
    let fold_px_per_m = guess.min((FOLD_SAMPLES / area.max(1e-30)).sqrt());
    let mut charts = charts::segment(&mesh.positions, &mesh.triangles, fold_px_per_m);
    if let [chart] = &mut charts[..] {
        // A lone chart fills the square: stretched to a square box, area kept. Its texels stay
        // cells of equal area (each carries its own), only longer one way on the surface.
        let k = (chart.size.x / chart.size.y.max(1e-300)).sqrt();
        if k.is_finite() && k > 0.0 {
            let stretch = glam::DVec2::new(1.0 / k, k);
            chart.coords.iter_mut().for_each(|p| *p *= stretch);
            chart.size *= stretch;
            chart.min_inradius_m *= k.min(1.0 / k);
        }
    }
    let packing = pack::pack(&charts, resolution, padding);
    let mut out = UvMesh {
        positions: Vec::new(),
        normals: Vec::new(),
        uvs: Vec::new(),
        triangles: vec![[0; 3]; mesh.triangles.len()],
        source: UvSource::Unwrap { charts: charts.len() as u32, texels_per_m: packing.texels_per_m as f32 },
    };
    for (chart, place) in charts.iter().zip(&packing.placements) {
        let base = out.positions.len() as u32;
        for (&v, &p) in chart.vertices.iter().zip(&chart.coords) {
            out.positions.push(mesh.positions[v as usize]);
            out.normals.push(mesh.normals[v as usize]);
            let uv = (place.apply(p, chart.size) / r).as_vec2();
            out.uvs.push(uv.clamp(Vec2::ZERO, Vec2::ONE));
        }
        for (&f, k) in chart.faces.iter().zip(&chart.corners) {
            out.triangles[f as usize] = k.map(|i| base + i);
        }
    }
    out
}

/// Area-weighted standard deviation of `log2` of each face's texel area (world area per atlas
/// area) around its mean: 0 for an even density, 1 when faces differ by a factor of two.
pub fn density_spread(mesh: &UvMesh) -> f64 {
    let (mut w, mut s1, mut s2) = (0.0, 0.0, 0.0);
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| mesh.positions[i as usize].as_dvec3());
        let [p, q, r] = t.map(|i| mesh.uvs[i as usize].as_dvec2());
        let world = 0.5 * (b - a).cross(c - a).length();
        let uv = 0.5 * (q - p).perp_dot(r - p).abs();
        if world > 0.0 && uv > 0.0 {
            let l = (world / uv).log2();
            (w, s1, s2) = (w + world, s1 + world * l, s2 + world * l * l);
        }
    }
    if w > 0.0 { (s2 / w - (s1 / w).powi(2)).max(0.0).sqrt() } else { 0.0 }
}

/// Islands of the UVs: groups of triangles joined by shared vertices, or by vertices with the
/// same position and UV to the bit (glTF splits vertices at normal seams inside an island).
pub fn islands(mesh: &UvMesh) -> u32 {
    let mut roots = island_of_triangles(mesh);
    roots.sort_unstable();
    roots.dedup();
    roots.len() as u32
}

/// Per triangle, an id of its island (see [`islands`]).
pub fn island_of_triangles(mesh: &UvMesh) -> Vec<u32> {
    let mut parent: Vec<u32> = (0..mesh.uvs.len() as u32).collect();
    fn root(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            parent[i as usize] = parent[parent[i as usize] as usize];
            i = parent[i as usize];
        }
        i
    }
    let join = |parent: &mut [u32], a: u32, b: u32| {
        let (ra, rb) = (root(parent, a), root(parent, b));
        parent[rb as usize] = ra;
    };
    for t in &mesh.triangles {
        join(&mut parent, t[0], t[1]);
        join(&mut parent, t[0], t[2]);
    }
    let mut first: std::collections::HashMap<([u32; 3], [u32; 2]), u32> = std::collections::HashMap::new();
    for v in 0..mesh.uvs.len() {
        let key = (mesh.positions[v].to_array().map(f32::to_bits), mesh.uvs[v].to_array().map(f32::to_bits));
        let f = *first.entry(key).or_insert(v as u32);
        join(&mut parent, f, v as u32);
    }
    mesh.triangles.iter().map(|t| root(&mut parent, t[0])).collect()
}

/// Largest atlas side that xatlas packs at full resolution.
const PACK_MAX: u32 = 1024;

/// Unwraps with xatlas into one atlas of `resolution` texels square with `padding` texels
/// between charts. The texel density is searched so that every chart fits, none is dropped.
pub fn xatlas(mesh: &Mesh, resolution: u32, padding: u32) -> Result<UvMesh, UnwrapError> {
    let positions: Vec<[f32; 3]> = mesh.positions.iter().map(|p| p.to_array()).collect();
    let normals: Vec<[f32; 3]> = mesh.normals.iter().map(|n| n.to_array()).collect();
    let indices: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
    let area = surface_area(mesh);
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
    use glam::Vec3;

    fn mesh_of(s: crate::shapes::Shape) -> Mesh {
        Mesh { positions: s.positions, normals: s.normals, triangles: s.triangles, ..Mesh::default() }
    }

    /// Appends `other`, moved by `offset` and scaled by `scale`.
    fn add(m: &mut Mesh, other: &Mesh, offset: Vec3, scale: f32) {
        let base = m.positions.len() as u32;
        m.positions.extend(other.positions.iter().map(|&p| p * scale + offset));
        m.normals.extend(&other.normals);
        m.triangles.extend(other.triangles.iter().map(|t| t.map(|i| i + base)));
    }

    /// Texel centres, per triangle, that the triangle covers by the rasteriser's rule (top-left,
    /// edges from their lesser endpoint), in double floats.
    fn centres_per_triangle(uv: &UvMesh, resolution: u32) -> Vec<Vec<u32>> {
        let r = resolution as f64;
        uv.triangles
            .iter()
            .map(|t| {
                let mut p = t.map(|i| uv.uvs[i as usize].as_dvec2() * r);
                let area2 = (p[1] - p[0]).perp_dot(p[2] - p[0]);
                if area2 < 0.0 {
                    p.swap(1, 2);
                }
                if area2 == 0.0 {
                    return Vec::new();
                }
                let lo = p[0].min(p[1]).min(p[2]);
                let hi = p[0].max(p[1]).max(p[2]);
                let mut out = Vec::new();
                for y in
                    (lo.y - 0.5).ceil().max(0.0) as u32..=((hi.y - 0.5).floor().max(0.0) as u32).min(resolution - 1)
                {
                    for x in
                        (lo.x - 0.5).ceil().max(0.0) as u32..=((hi.x - 0.5).floor().max(0.0) as u32).min(resolution - 1)
                    {
                        let c = glam::DVec2::new(x as f64 + 0.5, y as f64 + 0.5);
                        let inside = (0..3).all(|k| {
                            let (a, b) = (p[(k + 1) % 3], p[(k + 2) % 3]);
                            let d = b - a;
                            let e = d.perp_dot(c - a);
                            e > 0.0 || (e == 0.0 && (d.y < 0.0 || (d.y == 0.0 && d.x > 0.0)))
                        });
                        if inside {
                            out.push(y * resolution + x);
                        }
                    }
                }
                out
            })
            .collect()
    }

    /// Which faces must own a texel centre.
    #[derive(Clone, Copy, PartialEq)]
    enum Owning {
        /// Every face of non-zero area.
        Every,
        /// Every face of non-zero area in a chart of at most [`pack::SMALL_CHART`] faces (in
        /// larger charts a face narrower than a texel shares its neighbours' texels).
        SmallCharts,
        None,
    }

    /// The properties every unwrap must have, at `resolution` with `padding`: UVs in [0, 1];
    /// faces own texel centres as `owning` says, and no centre has two owners (by the
    /// rasteriser's own count as well); charts at least `padding` texels apart.
    fn check(mesh: &Mesh, resolution: u32, padding: u32, owning: Owning) -> UvMesh {
        let uv = unwrap(mesh, resolution, padding);
        assert_eq!(uv.triangles.len(), mesh.triangles.len());
        assert!(uv.uvs.iter().all(|p| p.is_finite() && p.cmpge(Vec2::ZERO).all() && p.cmple(Vec2::ONE).all()));
        for (t, o) in mesh.triangles.iter().zip(&uv.triangles) {
            for k in 0..3 {
                assert_eq!(mesh.positions[t[k] as usize], uv.positions[o[k] as usize], "a face keeps its corners");
            }
        }
        // Charts are the islands of the output (each chart has vertices of its own).
        let island = island_of_triangles(&uv);
        let mut island_faces = vec![0usize; uv.uvs.len()];
        for &i in &island {
            island_faces[i as usize] += 1;
        }
        let owned = centres_per_triangle(&uv, resolution);
        let mut owner = vec![u32::MAX; (resolution * resolution) as usize];
        for (f, centres) in owned.iter().enumerate() {
            let [a, b, c] = mesh.triangles[f].map(|i| mesh.positions[i as usize]);
            let small = island_faces[island[f] as usize] <= pack::SMALL_CHART;
            let must = owning == Owning::Every || (owning == Owning::SmallCharts && small);
            if must && (b - a).cross(c - a).length() > 0.0 {
                assert!(!centres.is_empty(), "face {f} of non-zero area owns no texel at {resolution}");
            }
            for &pix in centres {
                assert_eq!(
                    owner[pix as usize],
                    u32::MAX,
                    "texel {pix} claimed by faces {} and {f}",
                    owner[pix as usize]
                );
                owner[pix as usize] = f as u32;
            }
        }
        let set = crate::raster::rasterize(&uv, resolution, 0);
        assert_eq!(set.overlapping, 0);
        // Padding: texels touched by a chart (sampled 8 x 8 per texel) are more than `padding`
        // apart, in both axes, from those of any other chart.
        let r = resolution as f32;
        let mut touched = vec![u32::MAX; (resolution * resolution) as usize];
        for (f, t) in uv.triangles.iter().enumerate() {
            let [a, b, c] = t.map(|i| uv.uvs[i as usize] * r);
            let n = 8 * ((b - a).length().max((c - a).length()).ceil() as usize + 1);
            for i in 0..=n {
                for j in 0..=n - i {
                    let p = a + (b - a) * (i as f32 / n as f32) + (c - a) * (j as f32 / n as f32);
                    let (x, y) = ((p.x as u32).min(resolution - 1), (p.y as u32).min(resolution - 1));
                    touched[(y * resolution + x) as usize] = island[f];
                }
            }
        }
        let p = padding as i64;
        for y in 0..resolution as i64 {
            for x in 0..resolution as i64 {
                let me = touched[(y * resolution as i64 + x) as usize];
                if me == u32::MAX {
                    continue;
                }
                for yy in (y - p).max(0)..=(y + p).min(resolution as i64 - 1) {
                    for xx in (x - p).max(0)..=(x + p).min(resolution as i64 - 1) {
                        let other = touched[(yy * resolution as i64 + xx) as usize];
                        assert!(
                            other == u32::MAX || other == me,
                            "charts within {padding} texels at ({x}, {y}) and ({xx}, {yy})"
                        );
                    }
                }
            }
        }
        uv
    }

    #[test]
    fn the_prop_unwraps_without_overlap_and_with_padding() {
        let m = mesh_of(crate::shapes::prop(8));
        for (resolution, owning) in [(64, Owning::None), (256, Owning::None), (1024, Owning::SmallCharts)] {
            let uv = check(&m, resolution, 4, owning);
            assert!(matches!(uv.source, UvSource::Unwrap { charts, .. } if charts > 20));
        }
        let uv = unwrap(&m, 512, 4);
        let set = crate::raster::rasterize(&uv, 512, 0);
        let utilization = set.texels.len() as f64 / (512.0 * 512.0);
        assert!(utilization > 0.5, "utilization {utilization}");
        assert!(density_spread(&uv) < 0.25, "density spread {}", density_spread(&uv));
    }

    #[test]
    fn the_same_uvs_for_one_and_two_threads() {
        let m = mesh_of(crate::shapes::prop(12));
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| unwrap(&m, 512, 4))
        };
        let (a, b) = (run(1), run(2));
        let bits = |uv: &UvMesh| uv.uvs.iter().flat_map(|p| [p.x.to_bits(), p.y.to_bits()]).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(a.triangles, b.triangles);
        assert_eq!(a.positions, b.positions);
    }

    /// A single triangle fills at least 40 % of the atlas at every resolution from 64 up.
    #[test]
    fn a_single_triangle_fills_the_atlas() {
        for corners in
            [[Vec3::ZERO, Vec3::X, Vec3::Z], [Vec3::ZERO, Vec3::new(2.0, 0.0, 0.3), Vec3::new(0.7, 0.0, 1.1)]]
        {
            let m = Mesh {
                positions: corners.to_vec(),
                normals: vec![Vec3::Y; 3],
                triangles: vec![[0, 2, 1]],
                ..Mesh::default()
            };
            for resolution in [64, 128, 256, 1024, 2048] {
                let uv = check(&m, resolution, 4, Owning::Every);
                let set = crate::raster::rasterize(&uv, resolution, 0);
                let share = set.texels.len() as f64 / (resolution as f64).powi(2);
                assert!(share >= 0.4, "{share} of the atlas at {resolution}");
            }
        }
    }

    /// Tiny separate pieces (1 mm triangles and a 3 mm closed shell) beside a 1 m surface: every face
    /// still owns texels, at low resolution too.
    #[test]
    fn tiny_pieces_beside_a_large_surface_each_get_texels() {
        let mut m = mesh_of(crate::shapes::panel(1.0, 1.0, 3.0, 3.0, 8));
        for k in 0..20 {
            let o = Vec3::new(0.6 + 0.01 * k as f32, 0.2, 0.1 * (k % 7) as f32);
            let base = m.positions.len() as u32;
            m.positions.extend([o, o + Vec3::new(0.001, 0.0, 0.0), o + Vec3::new(0.0, 0.001, 0.0)]);
            m.normals.extend([Vec3::Z; 3]);
            m.triangles.push([base, base + 1, base + 2]);
        }
        // A closed 3 mm tetrahedron.
        let tet = Mesh {
            positions: vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z],
            normals: vec![Vec3::Y; 4],
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            ..Mesh::default()
        };
        add(&mut m, &tet, Vec3::new(-0.8, 0.0, 0.0), 0.003);
        for resolution in [256, 1024] {
            check(&m, resolution, 4, Owning::Every);
        }
    }

    /// Primitives of 10 m and of 1 cm in one mesh.
    #[test]
    fn primitives_of_wildly_different_sizes() {
        let mut m = mesh_of(crate::shapes::panel(10.0, 10.0, 30.0, 30.0, 6));
        add(&mut m, &mesh_of(crate::shapes::prop(2)), Vec3::new(7.0, 0.0, 0.0), 0.02);
        let small = m.triangles.len() - mesh_of(crate::shapes::prop(2)).triangles.len();
        for resolution in [64, 512] {
            let uv = check(&m, resolution, 2, Owning::None);
            let owned = centres_per_triangle(&uv, resolution);
            assert!(owned[small..].iter().any(|c| !c.is_empty()), "the 2 cm prop has no texel at {resolution}");
        }
    }

    /// Duplicated faces and zero-area faces beside good ones: the duplicates get texels of their
    /// own, the zero-area ones none, and nothing overlaps.
    #[test]
    fn degenerate_and_duplicate_triangles() {
        let mut m = mesh_of(crate::shapes::panel(1.0, 0.6, 2.0, 2.0, 6));
        let dup: Vec<[u32; 3]> = m.triangles.iter().step_by(5).copied().collect();
        m.triangles.extend(dup);
        let t0 = m.triangles[0];
        m.triangles.push([t0[0], t0[0], t0[1]]);
        let base = m.positions.len() as u32;
        m.positions.extend([Vec3::ZERO, Vec3::X, Vec3::X * 2.0]); // collinear
        m.normals.extend([Vec3::Z; 3]);
        m.triangles.push([base, base + 1, base + 2]);
        for resolution in [64, 256] {
            check(&m, resolution, 4, Owning::Every);
        }
    }

    /// Three sheets on one edge, and a sheet whose winding flips across an edge.
    #[test]
    fn non_manifold_edges() {
        let mut m = Mesh::default();
        for k in 0..3 {
            let a = k as f32 * 2.0;
            let far = Vec3::new(0.0, a.cos(), a.sin());
            let base = m.positions.len() as u32;
            m.positions.extend([Vec3::ZERO, Vec3::X, Vec3::X + far, far]);
            m.normals.extend([Vec3::Y; 4]);
            m.triangles.extend([[base, base + 1, base + 2], [base, base + 2, base + 3]]);
        }
        // A flipped quad beside the first sheet, sharing its far edge.
        let base = m.positions.len() as u32;
        let far = Vec3::new(0.0, 1.0, 0.0);
        m.positions.extend([far, Vec3::X + far, Vec3::X + far * 2.0, far * 2.0]);
        m.normals.extend([Vec3::Y; 4]);
        m.triangles.extend([[base, base + 2, base + 1], [base, base + 3, base + 2]]);
        for resolution in [64, 256] {
            check(&m, resolution, 4, Owning::Every);
        }
    }

    /// The sample panel, curved and unwrapped as one chart, keeps its angles in the atlas: the
    /// conformal map is wired into xatlas, solved, and consistently oriented.
    #[test]
    fn the_curved_panel_unwraps_conformally() {
        let mesh = crate::mesh::load(std::path::Path::new("meshes/panel.glb")).unwrap();
        let uv = xatlas(&mesh, 1024, 4).unwrap();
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
