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
