//! Procedural meshes for the samples in `meshes/` (written by `UPDATE_MESHES=1 cargo test
//! --release --test meshes`) and for tests: a plane, a UV sphere and a
//! doubly curved panel like a car door. Y is up, units are metres.

use std::f32::consts::PI;

use glam::{Vec2, Vec3};

/// Triangles with per-vertex normals and optional UVs.
#[derive(Debug, Clone)]
pub struct Shape {
    pub positions: Vec<Vec3>,
    pub normals: Vec<Vec3>,
    pub uvs: Option<Vec<Vec2>>,
    pub triangles: Vec<[u32; 3]>,
}

/// A grid of `(n + 1)^2` vertices over `f(u, v)`, `u, v` in [0, 1], two triangles per quad,
/// wound counter-clockwise seen from the side the normals point to.
fn grid(n: u32, f: impl Fn(f32, f32) -> (Vec3, Vec3)) -> Shape {
    let mut s = Shape { positions: Vec::new(), normals: Vec::new(), uvs: Some(Vec::new()), triangles: Vec::new() };
    for j in 0..=n {
        for i in 0..=n {
            let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
            let (p, nrm) = f(u, v);
            s.positions.push(p);
            s.normals.push(nrm);
            s.uvs.as_mut().unwrap().push(Vec2::new(u, v));
        }
    }
    let row = n + 1;
    for j in 0..n {
        for i in 0..n {
            let a = j * row + i;
            s.triangles.push([a, a + row, a + 1]);
            s.triangles.push([a + 1, a + row, a + row + 1]);
        }
    }
    s
}

/// A square of side `size` m in the XZ plane facing +Y, centred at the origin, UVs over [0, 1].
pub fn plane(size: f32) -> Shape {
    grid(1, |u, v| (Vec3::new((u - 0.5) * size, 0.0, (v - 0.5) * size), Vec3::Y))
}

/// A sphere of radius `r` m with latitude-longitude UVs (`n` segments both ways).
pub fn sphere(r: f32, n: u32) -> Shape {
    grid(n, |u, v| {
        let (phi, theta) = (-2.0 * PI * u, PI * v);
        let d = Vec3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin());
        (d * r, d)
    })
}

/// A door-like panel, `w` x `h` m, facing +Z, curved with radius `rx` across and `ry` up;
/// without UVs, so that baking it exercises the unwrap.
pub fn panel(w: f32, h: f32, rx: f32, ry: f32, n: u32) -> Shape {
    let mut s = grid(n, |u, v| {
        let (x, y) = ((u - 0.5) * w, (0.5 - v) * h);
        let z = -x * x / (2.0 * rx) - y * y / (2.0 * ry);
        let normal = Vec3::new(x / rx, y / ry, 1.0).normalize();
        (Vec3::new(x, y, z), normal)
    });
    s.uvs = None;
    s
}

/// A prop for unwrap tests and benchmarks, about `24 n^2` triangles without UVs: a lumpy closed
/// body (a subdivided cube-sphere) with three round holes cut into it, six separate small
/// shells around it, and a thin rod through it.
pub fn prop(n: u32) -> Shape {
    let mut s = Shape { positions: Vec::new(), normals: Vec::new(), uvs: None, triangles: Vec::new() };
    let lumpy = |d: Vec3| d * 0.5 * (1.0 + 0.12 * (3.0 * d.x).sin() * (2.0 * d.y).cos() + 0.05 * (5.0 * d.z).sin());
    let holes = [Vec3::new(0.3, 0.9, 0.2), Vec3::new(-0.8, -0.1, 0.5), Vec3::new(0.1, -0.4, -0.9)].map(Vec3::normalize);
    cube_sphere(&mut s, n, |d| lumpy(d), |d| holes.iter().all(|h| d.dot(*h) < 0.97));
    let m = (n / 4).max(2);
    for k in 0..6 {
        let a = k as f32 * std::f32::consts::TAU / 6.0;
        let centre = Vec3::new(0.85 * a.cos(), 0.25 * (k as f32 - 2.5) / 2.5, 0.85 * a.sin());
        let r = 0.04 + 0.02 * k as f32;
        cube_sphere(&mut s, m, |d| centre + d * r, |_| true);
    }
    // The rod: radius 8 mm, 1.4 m long, 12 sides, closed by fans at both ends.
    let (sides, rings) = (12u32, (4 * n).max(4));
    let base = s.positions.len() as u32;
    for j in 0..=rings {
        for i in 0..sides {
            let a = i as f32 * std::f32::consts::TAU / sides as f32;
            s.positions.push(Vec3::new(0.008 * a.cos(), -0.7 + 1.4 * j as f32 / rings as f32, 0.008 * a.sin()));
        }
    }
    for j in 0..rings {
        for i in 0..sides {
            let (a, b) = (base + j * sides + i, base + j * sides + (i + 1) % sides);
            s.triangles.push([a, b + sides, b]);
            s.triangles.push([a, a + sides, b + sides]);
        }
    }
    for (ring, up) in [(0u32, false), (rings, true)] {
        for i in 1..sides - 1 {
            let (a, b, c) = (base + ring * sides, base + ring * sides + i, base + ring * sides + i + 1);
            s.triangles.push(if up { [a, c, b] } else { [a, b, c] });
        }
    }
    s.normals = area_weighted_normals(&s.positions, &s.triangles);
    s
}

/// Adds a cube-sphere of `6 * 2 * n^2` triangles, the unit direction `d` of every vertex moved
/// to `place(d)`, keeping the faces whose centroid direction passes `keep`. Vertices on the
/// cube's edges come from the same integer lattice point on both faces, so they coincide to
/// the bit (and weld).
fn cube_sphere(s: &mut Shape, n: u32, place: impl Fn(Vec3) -> Vec3, keep: impl Fn(Vec3) -> bool) {
    let lattice = |i: i32, j: i32, k: i32| {
        let c = |t: i32| 2.0 * t as f32 / n as f32 - 1.0;
        Vec3::new(c(i), c(j), c(k)).normalize()
    };
    let n = n as i32;
    for axis in 0..3 {
        for side in [0, n] {
            let base = s.positions.len() as u32;
            for b in 0..=n {
                for a in 0..=n {
                    let mut p = [0; 3];
                    p[axis] = side;
                    p[(axis + 1) % 3] = a;
                    p[(axis + 2) % 3] = b;
                    s.positions.push(place(lattice(p[0], p[1], p[2])));
                }
            }
            let row = (n + 1) as u32;
            for b in 0..n as u32 {
                for a in 0..n as u32 {
                    let q = base + b * row + a;
                    let quad = [q, q + 1, q + row + 1, q + row];
                    let mid: Vec3 = quad.iter().map(|&v| s.positions[v as usize]).sum::<Vec3>();
                    if !keep((mid - place(Vec3::ZERO)).normalize()) {
                        continue;
                    }
                    // Outward winding: the cube face's normal is +axis at side n, -axis at 0.
                    let tris = [[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]];
                    for t in tris {
                        s.triangles.push(if side == n { t } else { [t[0], t[2], t[1]] });
                    }
                }
            }
        }
    }
}

/// Area-weighted vertex normals of a mesh whose coincident vertices are shared by index.
fn area_weighted_normals(positions: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let mut acc = vec![Vec3::ZERO; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let w = (b - a).cross(c - a);
        for &i in t {
            acc[i as usize] += w;
        }
    }
    acc.into_iter().map(|n| n.normalize_or(Vec3::Y)).collect()
}
