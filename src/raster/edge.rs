//! Edge functions with the top-left rule, and the coverage of a texel by its 4 x 4 subsamples.

use glam::{BVec4A, Vec2, Vec4};

use super::SUB;

pub(super) fn cross(a: Vec2, b: Vec2) -> f32 {
    a.x * b.y - a.y * b.x
}

/// An edge function `e(p) = cross(b - a, p - a)`, positive inside a counter-clockwise triangle.
/// It is evaluated from the edge's lesser endpoint and negated when that is `b`, so the two
/// triangles of a shared edge get exactly opposite values, rounding included: a texel centre
/// next to the edge goes to one of them, never to both or neither. The negation is folded into
/// the direction: float products and a difference of negated terms are the negated result (but
/// for the sign of a zero, which no test tells apart).
#[derive(Default)]
pub(super) struct Edge {
    pub(super) a: Vec2,
    pub(super) d: Vec2,
    /// Top-left rule: points exactly on a top or left edge are inside, on the others outside,
    /// so a texel centre on a shared edge belongs to exactly one triangle.
    pub(super) inclusive: bool,
    /// The lesser endpoint and the direction from it, negated when that endpoint is `b`.
    pub(super) from_lesser: (Vec2, Vec2),
    /// `(|d.x| + |d.y|) / 4`: past this a texel centre's middle subsamples are inside the edge
    /// too ([`centre_claim`]).
    deep: f32,
}

impl Edge {
    pub(super) fn new(a: Vec2, b: Vec2) -> Self {
        let d = b - a;
        // In a y-down raster with counter-clockwise (positive area) order, left edges go down
        // (d.y > 0 in this orientation is "left") and top edges are horizontal going left.
        let inclusive = d.y < 0.0 || (d.y == 0.0 && d.x > 0.0);
        let reversed = (b.x, b.y) < (a.x, a.y);
        let from_lesser = if reversed { (b, -(a - b)) } else { (a, d) };
        Edge { a, d, inclusive, from_lesser, deep: 0.25 * (d.x.abs() + d.y.abs()) }
    }
    #[inline]
    pub(super) fn eval(&self, p: Vec2) -> f32 {
        cross(self.from_lesser.1, p - self.from_lesser.0)
    }
    #[inline]
    pub(super) fn inside(&self, p: Vec2) -> bool {
        let e = self.eval(p);
        e > 0.0 || (e == 0.0 && self.inclusive)
    }
}

/// What [`coverage`] needs of a triangle's edges in one row of texels, `y..y + 1`.
///
/// Each edge's function at subsample (i, j) is `sign (down_j - across_i)`, with
/// `down_j = d.x (y_j - a.y)` and `across_i = d.y (x_i - a.x)`: `Edge::inside` on the same
/// floats. A float difference is positive, zero or negative exactly as its terms compare, so
/// the test is `sign down_j > sign across_i` (or equal on an inclusive edge), the sign being
/// in [`Edge::from_lesser`]'s direction already. `down` depends on the row only, and is made
/// here once.
pub(super) struct RowTerms {
    /// Per edge: `sign d.y`, `a.x` and `sign down_j` in lanes, and the least and largest
    /// `sign down_j`.
    slope: [Vec4; 3],
    ax: [Vec4; 3],
    down: [Vec4; 3],
    least_down: [f32; 3],
    most_down: [f32; 3],
}

/// Subsample offsets in a texel, texels.
const OFFSETS: Vec4 = Vec4::new(0.125, 0.375, 0.625, 0.875);

impl RowTerms {
    #[inline(always)]
    pub(super) fn new(edges: &[Edge; 3], y: f32) -> Self {
        debug_assert_eq!(OFFSETS, Vec4::new(0.5, 1.5, 2.5, 3.5) / SUB as f32);
        let py = Vec4::splat(y) + OFFSETS;
        let down = edges.each_ref().map(|e| {
            let (a, d) = e.from_lesser;
            Vec4::splat(d.x) * (py - Vec4::splat(a.y))
        });
        RowTerms {
            slope: edges.each_ref().map(|e| Vec4::splat(e.from_lesser.1.y)),
            ax: edges.each_ref().map(|e| Vec4::splat(e.from_lesser.0.x)),
            least_down: down.map(|d| d.min_element()),
            most_down: down.map(|d| d.max_element()),
            down,
        }
    }
}

/// Covered subsamples (of 16) of the texel at column `x` of the row of `row`.
#[inline(always)]
pub(super) fn coverage(edges: &[Edge; 3], row: &RowTerms, x: f32) -> u8 {
    // The least `down` against the largest `across` says that all sixteen are inside an edge,
    // the largest against the least that none are, and only the edges that cut the texel are
    // tested lane by lane, a row of four at a time. `across` is monotone along the row (a float
    // sum, difference and product by one factor are monotone), so its extremes are its end
    // lanes. (The coordinates are finite: the mesh's UVs are checked when they are read.)
    let px = Vec4::splat(x) + OFFSETS;
    let mut inside = [BVec4A::splat(true); SUB];
    let mut cut = false;
    for (k, e) in edges.iter().enumerate() {
        let across = row.slope[k] * (px - row.ax[k]);
        let (first, last) = (across.x, across.w);
        let (least_across, most_across) = if first <= last { (first, last) } else { (last, first) };
        let (least_down, most_down) = (row.least_down[k], row.most_down[k]);
        if least_down > most_across || (e.inclusive && least_down == most_across) {
            continue;
        }
        if most_down < least_across || (!e.inclusive && most_down == least_across) {
            return 0;
        }
        cut = true;
        let inclusive = BVec4A::splat(e.inclusive);
        let down = row.down[k];
        for (j, inside) in inside.iter_mut().enumerate() {
            let down = Vec4::splat(down[j]);
            *inside &= down.cmpgt(across) | (down.cmpeq(across) & inclusive);
        }
    }
    if !cut {
        return (SUB * SUB) as u8;
    }
    // One population count of the sixteen bits (a sequence of a dozen instructions where the
    // baseline x86-64 has no popcnt).
    let bits = inside.iter().enumerate().fold(0u32, |bits, (j, m)| bits | m.bitmask() << (SUB * j));
    bits.count_ones() as u8
}

/// Whether the centre of the texel with top-left corner `corner` is inside, and if so whether
/// a subsample is covered too ([`covered`]): what a claim needs. A centre deep inside every
/// edge takes its middle subsamples with it, and needs no subsample tested.
///
/// Deep is `e > (|d.x| + |d.y|) / 4`: moving to a middle subsample (an eighth of a texel each
/// way) changes `e` by `(|d.x| + |d.y|) / 8` at most, and the rounding of `e` at either point
/// is far below the other eighth (a few ulps of the largest coordinate, 2^-9 at 16384, times
/// `|d.x| + |d.y|`), so the subsample's `e` is positive, and it is inside whatever the rule for
/// points on the edge.
#[inline]
pub(super) fn centre_claim(edges: &[Edge; 3], corner: Vec2) -> (bool, bool) {
    let centre = corner + Vec2::splat(0.5);
    let mut deep = true;
    for e in edges {
        let v = e.eval(centre);
        if !(v > 0.0 || (v == 0.0 && e.inclusive)) {
            return (false, false);
        }
        deep &= v > e.deep;
    }
    (true, deep || covered(edges, corner))
}

/// Whether any subsample of the texel with top-left corner `corner` is covered: `coverage > 0`,
/// testing the four around the centre first and stopping at the first covered one.
pub(super) fn covered(edges: &[Edge; 3], corner: Vec2) -> bool {
    const ORDER: [(usize, usize); SUB * SUB] = {
        let mut order = [(0, 0); SUB * SUB];
        let (mut k, mut ring) = (0, 0);
        // Rings by distance from the centre: the middle 2 x 2, then the rest.
        while ring < 2 {
            let mut j = 0;
            while j < SUB {
                let mut i = 0;
                while i < SUB {
                    let middle = (i == 1 || i == 2) && (j == 1 || j == 2);
                    if middle == (ring == 0) {
                        order[k] = (i, j);
                        k += 1;
                    }
                    i += 1;
                }
                j += 1;
            }
            ring += 1;
        }
        order
    };
    ORDER.iter().any(|&(i, j)| {
        let p = corner + (Vec2::new(i as f32, j as f32) + 0.5) / SUB as f32;
        edges.iter().all(|e| e.inside(p))
    })
}

/// The texels that the charts' borders reach, row by row: those that an edge not shared in
/// both directions touches, or passes within [`BORDER_MARGIN`] of. An edge is shared when
/// triangles on both of its sides have it (then they run along it in opposite directions).
///
/// The region that the triangles cover is bounded by the other edges alone: a shared edge has
/// triangles on both sides, and round a vertex all of whose edges are shared every direction
/// lies in some triangle. So a texel that no border reaches lies wholly inside the region or
/// wholly outside it. Inside, each of its subsamples is covered at least once: a subsample on a
/// shared edge goes to one side or the other, which evaluate it with exactly opposite values
/// ([`Edge::eval`]). Its count, clamped, is then sixteen, and the first pass takes it whole from
/// the triangle that holds its centre, without testing any subsample.
pub(super) struct Borders {
    /// Per row, where its spans start in `spans` (one entry more than rows).
    starts: Vec<u32>,
    /// Column ranges `start..end` of texels reached, sorted and disjoint within a row.
    spans: Vec<(u32, u32)>,
}

/// How far past a border's exact segment [`Borders`] reaches, texels: far more than the edge
/// functions' rounding (about 0.01 texels at the largest resolution).
const BORDER_MARGIN: f64 = 1.0 / 16.0;

impl Borders {
    /// The borders of triangles of vertex indices `triangles` in a `resolution`² atlas; `uvs(i)` gives the `i`-th one's pixel-space UVs. Both go
    /// counter-clockwise.
    ///
    /// Triangles have the same edge when they have its two vertices; an edge whose vertices are
    /// split (the same UVs under other indices) is taken for a border, as is anything else (a
    /// chart's edge, a fold, a T-junction, a triangle left out of the raster): a border costs
    /// only the exact count. The edges are grouped by their lesser vertex with a counting sort,
    /// in time linear in the mesh.
    pub(super) fn new(triangles: &[[u32; 3]], uvs: impl Fn(usize) -> [Vec2; 3], resolution: u32) -> Self {
        // Per lesser vertex, its directed edges: the other vertex, and the triangle's edge
        // (`3 i + k`, from corner `k` to `k + 1`) with a bit for whether it runs from the lesser.
        // (`3 i + k` fits in 31 bits: a mesh of 700 million triangles would not fit in memory.)
        let vertices = triangles.iter().flatten().max().map_or(0, |&v| v as usize + 1);
        let mut offsets = vec![0u32; vertices + 1];
        for v in triangles {
            for k in 0..3 {
                offsets[v[k].min(v[(k + 1) % 3]) as usize + 1] += 1;
            }
        }
        for i in 0..vertices {
            offsets[i + 1] += offsets[i];
        }
        let mut at = offsets.clone();
        let mut edges = vec![(0u32, 0u32); 3 * triangles.len()];
        for (i, v) in triangles.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (v[k], v[(k + 1) % 3]);
                let slot = &mut at[a.min(b) as usize];
                edges[*slot as usize] = (a.max(b), ((3 * i + k) as u32) << 1 | u32::from(a < b));
                *slot += 1;
            }
        }
        let mut reached: Vec<(u32, u32, u32)> = Vec::new();
        for v in 0..vertices {
            let around = &mut edges[offsets[v] as usize..offsets[v + 1] as usize];
            around.sort_unstable();
            for group in around.chunk_by(|x, y| x.0 == y.0) {
                let forward = group.iter().filter(|e| e.1 & 1 == 1).count();
                let shared = forward > 0 && forward < group.len();
                if !shared {
                    let (i, k) = ((group[0].1 >> 1) as usize / 3, (group[0].1 >> 1) as usize % 3);
                    let p = uvs(i);
                    reach(p[k], p[(k + 1) % 3], resolution, &mut reached);
                }
            }
        }
        reached.sort_unstable();
        let mut starts = Vec::with_capacity(resolution as usize + 1);
        let mut spans: Vec<(u32, u32)> = Vec::new();
        let mut next = reached.iter().peekable();
        for y in 0..resolution {
            starts.push(spans.len() as u32);
            let first = spans.len();
            while let Some(&(_, x0, x1)) = next.next_if(|r| r.0 == y) {
                match spans[first..].last_mut() {
                    Some(last) if x0 <= last.1 => last.1 = last.1.max(x1),
                    _ => spans.push((x0, x1)),
                }
            }
        }
        starts.push(spans.len() as u32);
        Borders { starts, spans }
    }

    /// The spans of row `y` (columns reached by a border).
    #[inline]
    pub(super) fn row(&self, y: usize) -> &[(u32, u32)] {
        &self.spans[self.starts[y] as usize..self.starts[y + 1] as usize]
    }
}

/// Whether a border reaches column `x` of a row whose spans are `spans`.
#[inline]
pub(super) fn reached(spans: &[(u32, u32)], x: usize) -> bool {
    let k = spans.partition_point(|&(_, end)| end as usize <= x);
    k < spans.len() && spans[k].0 as usize <= x
}

/// Adds to `out` (row, first column, end column) the texels whose squares, widened by
/// [`BORDER_MARGIN`], the segment from `a` to `b` meets: in each row, the columns of the part of
/// the segment within the row's widened height.
fn reach(a: Vec2, b: Vec2, resolution: u32, out: &mut Vec<(u32, u32, u32)>) {
    let (a, b) = (a.as_dvec2(), b.as_dvec2());
    let (m, last) = (BORDER_MARGIN, f64::from(resolution) - 1.0);
    let (lo, hi) = (a.y.min(b.y) - m, a.y.max(b.y) + m);
    if hi < 0.0 || lo > last + 1.0 {
        return;
    }
    let d = b - a;
    for y in lo.floor().max(0.0) as u32..=hi.floor().min(last) as u32 {
        let (y0, y1) = (f64::from(y) - m, f64::from(y) + 1.0 + m);
        // The segment's parameters within the row's height.
        let (t0, t1) = if d.y == 0.0 {
            (0.0, 1.0)
        } else {
            let (p, q) = ((y0 - a.y) / d.y, (y1 - a.y) / d.y);
            (p.min(q).max(0.0), p.max(q).min(1.0))
        };
        if t0 > t1 {
            continue;
        }
        let (xa, xb) = (a.x + t0 * d.x, a.x + t1 * d.x);
        let (x0, x1) = ((xa.min(xb) - m).floor(), (xa.max(xb) + m).floor());
        if x1 < 0.0 || x0 > last {
            continue;
        }
        out.push((y, x0.max(0.0) as u32, x1.min(last) as u32 + 1));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The corners' shortcuts (no subsample where one edge leaves every corner outside, all
    /// sixteen where every corner is inside) count what testing all sixteen against all three
    /// edges counts, `covered` says whether that count is above zero, and a texel of sixteen has
    /// its centre inside (which the first pass takes without a test), on every texel near every
    /// triangle of a sphere's atlas and of slivers at every angle.
    #[test]
    fn coverage_counts_as_every_subsample_against_every_edge() {
        let all = |edges: &[Edge; 3], corner: Vec2| -> u8 {
            let mut n = 0;
            for j in 0..SUB {
                for i in 0..SUB {
                    let p = corner + (Vec2::new(i as f32, j as f32) + 0.5) / SUB as f32;
                    n += u8::from(edges.iter().all(|e| e.inside(p)));
                }
            }
            n
        };
        let s = crate::shapes::sphere(0.5, 90);
        let mut uv_tris: Vec<[Vec2; 3]> = {
            let uvs = s.uvs.as_ref().unwrap();
            s.triangles.iter().map(|t| t.map(|i| uvs[i as usize] * 2048.0)).collect()
        };
        for k in 0..2000 {
            let (angle, at) =
                (k as f32 * 0.0137, Vec2::new(100.0 + (k % 50) as f32 * 7.3, 50.0 + (k / 50) as f32 * 9.1));
            let (dir, across) =
                (Vec2::from_angle(angle), Vec2::from_angle(angle).perp() * (0.05 + (k % 7) as f32 * 0.4));
            uv_tris.push([at, at + dir * 6.0, at + dir * 3.0 + across]);
            // A thinner, longer sliver: centres inside it with no subsample covered.
            let thin = Vec2::from_angle(angle).perp() * (0.01 + (k % 5) as f32 * 0.03);
            uv_tris.push([at + across, at + across + dir * 12.0, at + across + dir * 6.0 + thin]);
        }
        // `bare`: centres inside with no subsample covered, which a claim must refuse.
        let (mut partial, mut cases, mut full, mut bare) = (0usize, 0usize, 0usize, 0usize);
        for p in uv_tris {
            let p = if cross(p[1] - p[0], p[2] - p[0]) < 0.0 { [p[0], p[2], p[1]] } else { p };
            let edges = [Edge::new(p[1], p[2]), Edge::new(p[2], p[0]), Edge::new(p[0], p[1])];
            let (lo, hi) = (p[0].min(p[1]).min(p[2]).floor() - 1.0, p[0].max(p[1]).max(p[2]).ceil() + 1.0);
            for y in lo.y as i32..hi.y as i32 {
                for x in lo.x as i32..hi.x as i32 {
                    let corner = Vec2::new(x as f32, y as f32);
                    let want = all(&edges, corner);
                    let row = RowTerms::new(&edges, corner.y);
                    assert_eq!(coverage(&edges, &row, corner.x), want, "triangle {p:?}, texel {x},{y}");
                    if want == 16 {
                        let centre = corner + Vec2::splat(0.5);
                        assert!(edges.iter().all(|e| e.inside(centre)), "triangle {p:?}, centre of {x},{y}");
                        full += 1;
                    }
                    assert_eq!(covered(&edges, corner), want > 0, "triangle {p:?}, texel {x},{y}");
                    let centre = edges.iter().all(|e| e.inside(corner + Vec2::splat(0.5)));
                    let claim = centre_claim(&edges, corner);
                    assert_eq!(claim, (centre, centre && want > 0), "triangle {p:?}, claim of {x},{y}");
                    bare += usize::from(centre && want == 0);
                    partial += usize::from(want > 0 && want < 16);
                    cases += 1;
                }
            }
        }
        assert!(
            partial > 100_000 && cases > 1_000_000 && full > 100_000 && bare > 200,
            "{partial} partial, {full} full and {bare} bare centres of {cases}"
        );
    }
}
