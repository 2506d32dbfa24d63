//! Least squares conformal maps (Lévy, Petitjean, Ray and Maillot 2002) for xatlas's charts.
//!
//! xatlas solves the same problem in single floats by conjugate gradients to a relative
//! residual of 1e-6, which single floats rarely reach, so it runs its iteration cap of four
//! times the unknowns: on the 800-triangle sample panel that was most of the unwrap time. Here
//! the normal equations are solved in double floats by CGLS with column scaling (Jacobi), to
//! a residual far below what the texel grid can show: 184 iterations for the panel's 878
//! unknowns, about 2000 for 20000 (the count grows with the square root of the size).
//! Sequential double arithmetic: the map is the same on every machine and thread count.

/// The map of one chart: `uvs` holds an initial parameterisation (xatlas's orthogonal
/// projection) and receives the conformal one. `positions` has three floats per vertex,
/// `indices` three per triangle. Leaves `uvs` as they are when the chart cannot be solved
/// (fewer than two distinct pinned vertices, or no triangle with area).
pub fn conformal_map(positions: &[f32], uvs: &mut [f32], indices: &[u32]) {
    let n = positions.len() / 3;
    if n < 3 || uvs.len() != 2 * n || indices.len() % 3 != 0 || indices.iter().any(|&i| i as usize >= n) {
        return;
    }
    let p = |i: u32| glam::DVec3::from_array([0, 1, 2].map(|k| positions[3 * i as usize + k] as f64));
    let uv = |i: usize| glam::DVec2::new(uvs[2 * i] as f64, uvs[2 * i + 1] as f64);
    // Pinned: two vertices far apart in the initial map (a diameter by two sweeps), kept where
    // they are, which fixes the similarity that LSCM leaves free.
    let farthest = |from: usize| {
        (0..n).max_by(|&a, &b| uv(a).distance_squared(uv(from)).total_cmp(&uv(b).distance_squared(uv(from))))
    };
    let Some(a) = farthest(0) else { return };
    let Some(b) = farthest(a) else { return };
    if uv(a) == uv(b) {
        return;
    }
    // Unknowns: u and v of every free vertex.
    let mut column = vec![usize::MAX; n];
    let mut free = 0;
    for (v, c) in column.iter_mut().enumerate() {
        if v != a && v != b {
            *c = free;
            free += 1;
        }
    }
    let unknowns = 2 * free;
    // Two rows per triangle (real and imaginary part of the conformality condition), six
    // coefficients each; pinned vertices move to the right-hand side.
    let mut rows: Vec<[(usize, f64); 6]> = Vec::with_capacity(2 * indices.len() / 3);
    let mut rhs: Vec<f64> = Vec::with_capacity(rows.capacity());
    for t in indices.chunks_exact(3) {
        let (p0, p1, p2) = (p(t[0]), p(t[1]), p(t[2]));
        let (e1, e2) = (p1 - p0, p2 - p0);
        let twice_area = e1.cross(e2).length();
        if !(twice_area > 0.0) || !twice_area.is_finite() {
            continue;
        }
        // The triangle in its own plane: z0 = 0, z1 = (|e1|, 0), z2 = (e2.x1, e2.y1).
        let x1 = e1.length();
        let (x2, y2) = (e2.dot(e1) / x1, twice_area / x1);
        let z = [glam::DVec2::ZERO, glam::DVec2::new(x1, 0.0), glam::DVec2::new(x2, y2)];
        let s = 1.0 / twice_area.sqrt();
        // W_j = z_{j+2} - z_{j+1}: sum_j W_j (u_j + i v_j) = 0 for a similarity.
        let w = [0, 1, 2].map(|j| (z[(j + 2) % 3] - z[(j + 1) % 3]) * s);
        let mut re = [(usize::MAX, 0.0); 6];
        let mut im = [(usize::MAX, 0.0); 6];
        let (mut re_b, mut im_b) = (0.0, 0.0);
        for j in 0..3 {
            let v = t[j] as usize;
            let (wr, wi) = (w[j].x, w[j].y);
            // Re: wr u - wi v; Im: wi u + wr v.
            if column[v] == usize::MAX {
                let q = uv(v);
                re_b -= wr * q.x - wi * q.y;
                im_b -= wi * q.x + wr * q.y;
            } else {
                let c = column[v];
                re[2 * j] = (2 * c, wr);
                re[2 * j + 1] = (2 * c + 1, -wi);
                im[2 * j] = (2 * c, wi);
                im[2 * j + 1] = (2 * c + 1, wr);
            }
        }
        rows.extend([re, im]);
        rhs.extend([re_b, im_b]);
    }
    if rows.is_empty() || unknowns == 0 {
        return;
    }
    let Some(x) = cgls(&rows, &rhs, unknowns) else { return };
    for v in 0..n {
        if column[v] != usize::MAX {
            let (u, w) = (x[2 * column[v]], x[2 * column[v] + 1]);
            if !(u.is_finite() && w.is_finite()) {
                return; // keep the whole initial map rather than a part of each
            }
        }
    }
    for v in 0..n {
        if column[v] != usize::MAX {
            uvs[2 * v] = x[2 * column[v]] as f32;
            uvs[2 * v + 1] = x[2 * column[v] + 1] as f32;
        }
    }
}

/// Least squares `min |A x - b|` for sparse rows of six entries (column `usize::MAX`: none), by
/// CGLS on the column-scaled system. `None` if it produced a non-finite value.
fn cgls(rows: &[[(usize, f64); 6]], b: &[f64], columns: usize) -> Option<Vec<f64>> {
    let mut scale = vec![0.0f64; columns];
    for row in rows {
        for &(c, a) in row.iter().filter(|e| e.0 != usize::MAX) {
            scale[c] += a * a;
        }
    }
    let scale: Vec<f64> = scale.iter().map(|&s| if s > 0.0 { 1.0 / s.sqrt() } else { 0.0 }).collect();
    // y = D^-1 x; A D y = b.
    let mul = |y: &[f64], out: &mut [f64]| {
        for (o, row) in out.iter_mut().zip(rows) {
            *o = row.iter().filter(|e| e.0 != usize::MAX).map(|&(c, a)| a * scale[c] * y[c]).sum();
        }
    };
    let mul_t = |r: &[f64], out: &mut [f64]| {
        out.fill(0.0);
        for (row, &ri) in rows.iter().zip(r) {
            for &(c, a) in row.iter().filter(|e| e.0 != usize::MAX) {
                out[c] += a * scale[c] * ri;
            }
        }
    };
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut y = vec![0.0; columns];
    let mut r = b.to_vec();
    let mut s = vec![0.0; columns];
    mul_t(&r, &mut s);
    let mut p = s.clone();
    let mut q = vec![0.0; rows.len()];
    let mut gamma = dot(&s, &s);
    let stop = gamma * 1e-24;
    for _ in 0..(10 * columns).max(100) {
        if !(gamma > stop) {
            break;
        }
        mul(&p, &mut q);
        let qq = dot(&q, &q);
        if !(qq > 0.0) {
            break;
        }
        let alpha = gamma / qq;
        y.iter_mut().zip(&p).for_each(|(yi, pi)| *yi += alpha * pi);
        r.iter_mut().zip(&q).for_each(|(ri, qi)| *ri -= alpha * qi);
        mul_t(&r, &mut s);
        let next = dot(&s, &s);
        let beta = next / gamma;
        gamma = next;
        p.iter_mut().zip(&s).for_each(|(pi, si)| *pi = si + beta * *pi);
    }
    let x: Vec<f64> = y.iter().zip(&scale).map(|(yi, d)| yi * d).collect();
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid of `k` x `k` squares on a cylinder of radius 1 over a quarter turn: developable,
    /// so a conformal map exists with every angle kept; LSCM finds it.
    fn cylinder(k: usize) -> (Vec<f32>, Vec<u32>) {
        let mut positions = Vec::new();
        for j in 0..=k {
            for i in 0..=k {
                let a = std::f32::consts::FRAC_PI_2 * i as f32 / k as f32;
                positions.extend([a.cos(), a.sin(), 1.5 * j as f32 / k as f32]);
            }
        }
        let mut indices = Vec::new();
        let at = |i: usize, j: usize| (j * (k + 1) + i) as u32;
        for j in 0..k {
            for i in 0..k {
                indices.extend([at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        (positions, indices)
    }

    /// Unrolled onto the plane, every triangle keeps its angles: the ratio of its two legs and
    /// the right angle between them, to 1e-4 (the cylinder's chords are not its arcs, which
    /// bends each strip by a few 1e-4).
    #[test]
    fn a_developable_chart_unrolls_without_angle_distortion() {
        let (positions, indices) = cylinder(12);
        let n = positions.len() / 3;
        // The initial map: the orthogonal projection along x + y, as xatlas would give it.
        let mut uvs: Vec<f32> =
            (0..n).flat_map(|v| [positions[3 * v] - positions[3 * v + 1], positions[3 * v + 2]]).collect();
        let initial = uvs.clone();
        conformal_map(&positions, &mut uvs, &indices);
        assert!(uvs != initial, "solved");
        let at = |v: u32| glam::Vec2::new(uvs[2 * v as usize], uvs[2 * v as usize + 1]);
        let pos = |v: u32| glam::Vec3::from_slice(&positions[3 * v as usize..]);
        let mut worst = 0.0f32;
        for t in indices.chunks_exact(3) {
            let (a, b) = (at(t[1]) - at(t[0]), at(t[2]) - at(t[0]));
            let (ea, eb) = (pos(t[1]) - pos(t[0]), pos(t[2]) - pos(t[0]));
            let angle = |x: glam::Vec2, y: glam::Vec2| x.angle_to(y).abs();
            worst = worst.max((angle(a, b) - ea.angle_between(eb)).abs());
            worst = worst.max((b.length() / a.length() - eb.length() / ea.length()).abs());
        }
        assert!(worst < 1e-4, "{worst}");
    }

    /// Input it cannot solve is left as it is, never made NaN.
    #[test]
    fn degenerate_charts_keep_their_initial_map() {
        let positions = [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0];
        let mut uvs = [0.0f32, 0.0, 1.0, 0.0, 2.0, 0.0];
        conformal_map(&positions, &mut uvs, &[0, 1, 2]);
        assert_eq!(uvs, [0.0, 0.0, 1.0, 0.0, 2.0, 0.0]);
        let mut same = [0.5f32; 6];
        conformal_map(&positions, &mut same, &[0, 1, 2, 0, 2, 1, 5]);
        assert_eq!(same, [0.5; 6]);
    }
}
