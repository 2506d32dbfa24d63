//! Rasterising the atlas: every texel whose centre a triangle covers becomes a cell of the model,
//! with world position, shading normal and world-space area; a gutter around the charts points
//! at the nearest cell so that bilinear filtering and mip-maps do not pull in black.

use glam::{Vec2, Vec3};

use crate::unwrap::UvMesh;

/// One cell: a texel covered by the mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Texel {
    /// Pixel index `y * width + x`; also the texel's key in the random streams.
    pub pixel: u32,
    /// World-space position of the texel centre on the surface, m.
    pub position: Vec3,
    /// Unit world-space shading normal.
    pub normal: Vec3,
    /// `A`: world-space area of the texel on the surface, m².
    pub area_m2: f32,
    /// Fraction of the texel covered by triangles (4x4 subsamples).
    pub coverage: f32,
}

/// The cells of an atlas and its gutter.
#[derive(Debug, Clone, Default)]
pub struct TexelSet {
    pub width: u32,
    pub height: u32,
    /// Covered texels in pixel order.
    pub texels: Vec<Texel>,
    /// Gutter pixels and the index (into `texels`) of the cell whose values they repeat.
    pub gutter: Vec<(u32, u32)>,
    /// Texel centres claimed by more than one triangle (overlapping UVs); the first one wins.
    pub overlapping: usize,
}

impl TexelSet {
    /// Total world-space area of the cells, m².
    pub fn area_m2(&self) -> f64 {
        self.texels.iter().map(|t| t.area_m2 as f64).sum()
    }
}

const EMPTY: u32 = u32::MAX;
const SUB: usize = 4;

/// Rasterises `mesh` into a `resolution` x `resolution` atlas with `gutter` rings of dilation.
pub fn rasterize(mesh: &UvMesh, resolution: u32, gutter: u32) -> TexelSet {
    let (w, h) = (resolution as usize, resolution as usize);
    let mut owner = vec![EMPTY; w * h];
    let mut subsamples = vec![0u8; w * h];
    let mut texels: Vec<Texel> = Vec::new();
    let mut overlapping = 0;
    for tri in &mesh.triangles {
        let [ia, ib, ic] = tri.map(|i| i as usize);
        let scale = resolution as f32;
        let mut p = [mesh.uvs[ia] * scale, mesh.uvs[ib] * scale, mesh.uvs[ic] * scale];
        let mut idx = [ia, ib, ic];
        let mut area2 = cross(p[1] - p[0], p[2] - p[0]);
        if area2 < 0.0 {
            p.swap(1, 2);
            idx.swap(1, 2);
            area2 = -area2;
        }
        if !(area2 > 1e-12) {
            continue; // zero UV area: no texel can be attributed to it
        }
        let [wa, wb, wc] = idx.map(|i| mesh.positions[i]);
        let world_area = 0.5 * (wb - wa).cross(wc - wa).length();
        // World area of one texel: the triangle's world/UV area ratio times one texel.
        let texel_area = world_area / (0.5 * area2);
        let lo = p[0].min(p[1]).min(p[2]).floor().max(Vec2::ZERO);
        let hi = p[0].max(p[1]).max(p[2]).ceil().min(Vec2::splat(scale));
        let edges = [Edge::new(p[1], p[2]), Edge::new(p[2], p[0]), Edge::new(p[0], p[1])];
        for y in lo.y as usize..hi.y as usize {
            for x in lo.x as usize..hi.x as usize {
                let pix = y * w + x;
                let corner = Vec2::new(x as f32, y as f32);
                let count = coverage(&edges, corner);
                if count == 0 {
                    continue;
                }
                subsamples[pix] = subsamples[pix].saturating_add(count);
                let centre = corner + Vec2::splat(0.5);
                let Some(b) = barycentric(&edges, centre, area2) else {
                    continue;
                };
                if owner[pix] != EMPTY {
                    overlapping += 1;
                    continue;
                }
                let position = wa * b[0] + wb * b[1] + wc * b[2];
                let [na, nb, nc] = idx.map(|i| mesh.normals[i]);
                let normal = (na * b[0] + nb * b[1] + nc * b[2]).normalize_or_zero();
                let normal = if normal == Vec3::ZERO { (wb - wa).cross(wc - wa).normalize() } else { normal };
                owner[pix] = texels.len() as u32;
                texels.push(Texel { pixel: pix as u32, position, normal, area_m2: texel_area, coverage: 0.0 });
            }
        }
    }
    // Pixel order makes the list independent of triangle order and friendly to the cache.
    texels.sort_unstable_by_key(|t| t.pixel);
    for (i, t) in texels.iter_mut().enumerate() {
        owner[t.pixel as usize] = i as u32;
        t.coverage = (subsamples[t.pixel as usize] as f32 / (SUB * SUB) as f32).min(1.0);
    }
    let gutter = dilate(&mut owner, w, h, gutter);
    TexelSet { width: resolution, height: resolution, texels, gutter, overlapping }
}

/// Grows the owned region by `rings` 8-connected rings; returns the new pixels and their owners.
fn dilate(owner: &mut [u32], w: usize, h: usize, rings: u32) -> Vec<(u32, u32)> {
    let mut gutter = Vec::new();
    for _ in 0..rings {
        let mut ring = Vec::new();
        for y in 0..h {
            for x in 0..w {
                if owner[y * w + x] != EMPTY {
                    continue;
                }
                // The first owned neighbour in a fixed order: deterministic, nearest-first.
                let found = [(-1i32, 0i32), (1, 0), (0, -1), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1)]
                    .iter()
                    .find_map(|(dx, dy)| {
                        let (nx, ny) = (x as i32 + dx, y as i32 + dy);
                        if nx < 0 || ny < 0 || nx >= w as i32 || ny >= h as i32 {
                            return None;
                        }
                        let o = owner[ny as usize * w + nx as usize];
                        (o != EMPTY).then_some(o)
                    });
                if let Some(o) = found {
                    ring.push(((y * w + x) as u32, o));
                }
            }
        }
        if ring.is_empty() {
            break;
        }
        for &(pix, o) in &ring {
            owner[pix as usize] = o;
        }
        gutter.extend(ring);
    }
    gutter.sort_unstable();
    gutter
}

fn cross(a: Vec2, b: Vec2) -> f32 {
    a.x * b.y - a.y * b.x
}

/// An edge function `e(p) = cross(b - a, p - a)`, positive inside a counter-clockwise triangle.
struct Edge {
    a: Vec2,
    d: Vec2,
    /// Top-left rule: points exactly on a top or left edge are inside, on the others outside,
    /// so a texel centre on a shared edge belongs to exactly one triangle.
    inclusive: bool,
}

impl Edge {
    fn new(a: Vec2, b: Vec2) -> Self {
        let d = b - a;
        // In a y-down raster with counter-clockwise (positive area) order, left edges go down
        // (d.y > 0 in this orientation is "left") and top edges are horizontal going left.
        let inclusive = d.y < 0.0 || (d.y == 0.0 && d.x > 0.0);
        Edge { a, d, inclusive }
    }
    #[inline]
    fn eval(&self, p: Vec2) -> f32 {
        cross(self.d, p - self.a)
    }
    #[inline]
    fn inside(&self, p: Vec2) -> bool {
        let e = self.eval(p);
        e > 0.0 || (e == 0.0 && self.inclusive)
    }
}

/// Covered subsamples (of 16) of the texel with top-left corner `corner`.
fn coverage(edges: &[Edge; 3], corner: Vec2) -> u8 {
    let corners = [Vec2::ZERO, Vec2::X, Vec2::Y, Vec2::ONE].map(|o| corner + o);
    if corners.iter().all(|&c| edges.iter().all(|e| e.eval(c) >= 0.0)) {
        return (SUB * SUB) as u8;
    }
    let mut n = 0;
    for j in 0..SUB {
        for i in 0..SUB {
            let p = corner + (Vec2::new(i as f32, j as f32) + 0.5) / SUB as f32;
            n += u8::from(edges.iter().all(|e| e.inside(p)));
        }
    }
    n
}

/// Barycentric weights of `p` (for vertices a, b, c) when inside, by the top-left rule.
fn barycentric(edges: &[Edge; 3], p: Vec2, area2: f32) -> Option<[f32; 3]> {
    if !edges.iter().all(|e| e.inside(p)) {
        return None;
    }
    Some([edges[0].eval(p) / area2, edges[1].eval(p) / area2, edges[2].eval(p) / area2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::unwrap::UvSource;

    /// A square of side `side` metres in the XZ plane, UVs covering `uv_lo..uv_hi`, two triangles.
    fn square(side: f32, uv_lo: f32, uv_hi: f32) -> UvMesh {
        let s = side;
        UvMesh {
            positions: vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(s, 0.0, 0.0),
                Vec3::new(s, 0.0, s),
                Vec3::new(0.0, 0.0, s),
            ],
            normals: vec![Vec3::Y; 4],
            uvs: vec![
                Vec2::new(uv_lo, uv_lo),
                Vec2::new(uv_hi, uv_lo),
                Vec2::new(uv_hi, uv_hi),
                Vec2::new(uv_lo, uv_hi),
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            source: UvSource::Existing,
        }
    }

    #[test]
    fn full_square_gives_every_texel_once_with_the_right_area() {
        let set = rasterize(&square(2.0, 0.0, 1.0), 64, 0);
        assert_eq!(set.texels.len(), 64 * 64, "shared diagonal must not double or drop texels");
        assert_eq!(set.overlapping, 0);
        assert!((set.area_m2() - 4.0).abs() < 1e-3);
        for t in &set.texels {
            assert!((t.area_m2 - 4.0 / 4096.0).abs() < 1e-7);
            assert_eq!(t.coverage, 1.0);
            assert_eq!(t.normal, Vec3::Y);
        }
        // The texel at pixel (x, y) has its centre at uv ((x + 0.5) / 64, (y + 0.5) / 64).
        let t = set.texels[(10 * 64 + 3) as usize];
        assert!((t.position - Vec3::new(3.5 / 32.0, 0.0, 10.5 / 32.0)).length() < 1e-5);
    }

    #[test]
    fn gutter_repeats_the_nearest_cell_and_stops_after_its_rings() {
        let set = rasterize(&square(1.0, 0.25, 0.75), 32, 2);
        assert_eq!(set.texels.len(), 16 * 16);
        // Two rings around a 16x16 block: 20^2 - 16^2 pixels.
        assert_eq!(set.gutter.len(), 20 * 20 - 16 * 16);
        for &(pix, src) in &set.gutter {
            let (x, y) = ((pix % 32) as i32, (pix / 32) as i32);
            let s = set.texels[src as usize].pixel;
            let (sx, sy) = ((s % 32) as i32, (s / 32) as i32);
            assert!((x - sx).abs() <= 2 && (y - sy).abs() <= 2);
        }
    }

    #[test]
    fn overlapping_uvs_are_counted() {
        let mut m = square(1.0, 0.0, 1.0);
        m.triangles.push([0, 1, 2]);
        let set = rasterize(&m, 16, 0);
        assert_eq!(set.texels.len(), 256);
        assert!(set.overlapping > 100, "{}", set.overlapping);
    }

    #[test]
    fn partial_texels_have_fractional_coverage() {
        // A square covering uv 0.25..0.75 of a 10-texel atlas: its border runs through texel middles.
        let set = rasterize(&square(1.0, 0.25, 0.75), 10, 0);
        let total: f32 = set.texels.iter().map(|t| t.coverage).sum();
        assert!(set.texels.iter().any(|t| t.coverage < 1.0));
        // The border runs through texel centres 2.5 and 7.5: the top-left rule makes cells of one
        // side's half texels (coverage 1/2) and not the other's, so 4.5 x 4.5 texels are counted.
        assert_eq!(set.texels.len(), 25);
        assert_eq!(total, 20.25);
    }
}
