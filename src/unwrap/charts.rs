//! Charts for sparklebake's own unwrapper: the mesh welded by position, cut into regions whose
//! face normals stay within a cone, and each region projected onto the plane of its mean normal.
//!
//! A sparkle atlas needs no conformal map (every texel carries its own world-space area), only
//! injectivity, totality and an even density: a projection of a region whose normals stay
//! within [`CONE_DEG`] of its mean has every triangle the right way up and stretches no area
//! by more than `1 / cos`, and a chart that still folds over itself (a spiral, an overhang) is
//! cut in two until none does. Region growing takes each face off a priority queue at most once
//! per neighbour, so the whole segmentation is `O(n log n)` in the triangle count.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

use glam::{DVec2, DVec3};
use rayon::prelude::*;

/// Half-angle of the cone the face normals of a chart keep around its seed face's normal and
/// around the chart's running mean normal, degrees.
pub const CONE_DEG: f64 = 44.0;

const NONE: u32 = u32::MAX;

/// One chart: its faces, its own vertices and their 2-D coordinates, metres of surface (each
/// chart is scaled so that its 2-D area equals its world area: every chart has the same mean
/// texel density).
#[derive(Debug, Clone)]
pub struct Chart {
    /// Input triangles of the chart.
    pub faces: Vec<u32>,
    /// Per chart vertex: the input vertex it copies.
    pub vertices: Vec<u32>,
    /// Per chart vertex: its coordinate in the chart plane, m; the bounding box starts at 0.
    pub coords: Vec<DVec2>,
    /// Per face of `faces`: its three chart vertices.
    pub corners: Vec<[u32; 3]>,
    /// Edges (pairs of chart vertices) with no face of the chart across: the extremes of the
    /// chart in any direction lie on them.
    pub boundary: Vec<[u32; 2]>,
    /// Bounding box size of `coords`, m.
    pub size: DVec2,
    /// World-space area of the chart's faces, m².
    pub area_m2: f64,
    /// Smallest inscribed-circle radius of a face of non-zero area in the chart plane, m
    /// (infinite when there is none).
    pub min_inradius_m: f64,
}

/// An `f64` ordered totally, for the priority queue.
#[derive(Clone, Copy, PartialEq)]
struct Key(f64);
impl Eq for Key {}
impl PartialOrd for Key {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Key {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// The mesh as segmentation sees it: welded corners, unit face normals and areas, and the face
/// across each edge.
struct Topology {
    /// Three welded vertex ids per face.
    welded: Vec<[u32; 3]>,
    normals: Vec<DVec3>,
    areas: Vec<f64>,
    /// Per face, the face across edge `k` (corners `k`, `k + 1`), or [`NONE`].
    adjacent: Vec<[u32; 3]>,
}

fn topology(positions: &[glam::Vec3], triangles: &[[u32; 3]]) -> Topology {
    // Weld by exact position (exporters split vertices at normal and UV seams, bit for bit at
    // the same place); ids follow the first use, so the map's hashing order never shows.
    let mut ids: HashMap<[u32; 3], u32> = HashMap::with_capacity(positions.len());
    let weld: Vec<u32> = positions
        .iter()
        .map(|p| {
            let key = (*p + glam::Vec3::ZERO).to_array().map(f32::to_bits); // -0 and 0 alike
            let next = ids.len() as u32;
            *ids.entry(key).or_insert(next)
        })
        .collect();
    let welded: Vec<[u32; 3]> = triangles.iter().map(|t| t.map(|i| weld[i as usize])).collect();
    let (normals, areas): (Vec<DVec3>, Vec<f64>) = triangles
        .par_iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| positions[i as usize].as_dvec3());
            let cross = (b - a).cross(c - a);
            let len = cross.length();
            if len > 0.0 && len.is_finite() { (cross / len, 0.5 * len) } else { (DVec3::ZERO, 0.0) }
        })
        .unzip();
    // Directed edges sorted by their undirected key: a group of exactly two of opposite
    // direction joins two faces; anything else (a border, a non-manifold or a flipped edge) is a
    // cut. Sorting keeps it deterministic and O(n log n).
    let mut edges: Vec<(u64, u32)> = Vec::with_capacity(3 * triangles.len());
    for (f, w) in welded.iter().enumerate() {
        if w[0] == w[1] || w[1] == w[2] || w[0] == w[2] {
            continue;
        }
        for k in 0..3 {
            let (a, b) = (w[k], w[(k + 1) % 3]);
            edges.push((((a.min(b) as u64) << 32) | a.max(b) as u64, (f as u32) * 3 + k as u32));
        }
    }
    edges.par_sort_unstable();
    let mut adjacent = vec![[NONE; 3]; triangles.len()];
    let mut i = 0;
    while i < edges.len() {
        let mut j = i + 1;
        while j < edges.len() && edges[j].0 == edges[i].0 {
            j += 1;
        }
        if j - i == 2 {
            let (e, g) = (edges[i].1, edges[i + 1].1);
            let (f, k, h, l) = ((e / 3) as usize, (e % 3) as usize, (g / 3) as usize, (g % 3) as usize);
            if welded[f][k] == welded[h][(l + 1) % 3] {
                adjacent[f][k] = h as u32;
                adjacent[h][l] = f as u32;
            }
        }
        i = j;
    }
    Topology { welded, normals, areas, adjacent }
}

/// Region growing: from each face not yet in a chart, in face order, take neighbours closest to
/// the seed's normal first, while they stay within the cone of the seed and of the chart's
/// running mean. Returns each chart's faces.
fn grow(topo: &Topology, cos_cone: f64) -> Vec<Vec<u32>> {
    let n = topo.welded.len();
    let mut chart_of = vec![NONE; n];
    let mut charts = Vec::new();
    let mut heap: BinaryHeap<(Key, std::cmp::Reverse<u32>)> = BinaryHeap::new();
    for seed in 0..n {
        if chart_of[seed] != NONE {
            continue;
        }
        let id = charts.len() as u32;
        let mut faces = vec![seed as u32];
        chart_of[seed] = id;
        let n_seed = topo.normals[seed];
        let mut sum = n_seed * topo.areas[seed].max(1e-300);
        // A face without a normal (zero area) is a chart of its own.
        if n_seed != DVec3::ZERO {
            heap.clear();
            let push = |heap: &mut BinaryHeap<_>, f: usize, chart_of: &[u32]| {
                for &g in &topo.adjacent[f] {
                    if g != NONE && chart_of[g as usize] == NONE {
                        heap.push((Key(topo.normals[g as usize].dot(n_seed)), std::cmp::Reverse(g)));
                    }
                }
            };
            push(&mut heap, seed, &chart_of);
            while let Some((Key(d), std::cmp::Reverse(g))) = heap.pop() {
                let g = g as usize;
                if chart_of[g] != NONE || d < cos_cone {
                    continue;
                }
                let mean = sum.normalize_or_zero();
                if topo.normals[g].dot(mean) < cos_cone {
                    continue;
                }
                chart_of[g] = id;
                faces.push(g as u32);
                sum += topo.normals[g] * topo.areas[g];
                push(&mut heap, g, &chart_of);
            }
        }
        charts.push(faces);
    }
    smooth(topo, &mut chart_of, cos_cone);
    // Smoothing can leave a chart in pieces. A piece that is not its chart's largest joins the
    // neighbouring chart it borders most when it fits that chart's cone; whatever stays apart
    // is a chart of its own (the packer keeps its padding between charts only).
    let pieces = components(topo, &chart_of);
    let mut largest: HashMap<u32, usize> = HashMap::new();
    for (i, p) in pieces.iter().enumerate() {
        let label = chart_of[p[0] as usize];
        let e = largest.entry(label).or_insert(i);
        if pieces[*e].len() < p.len() {
            *e = i;
        }
    }
    let mut sums: HashMap<u32, DVec3> = HashMap::new();
    for (f, &c) in chart_of.iter().enumerate() {
        *sums.entry(c).or_default() += topo.normals[f] * topo.areas[f];
    }
    for (i, piece) in pieces.iter().enumerate() {
        let label = chart_of[piece[0] as usize];
        if largest[&label] == i {
            continue;
        }
        let mut borders: Vec<u32> = piece
            .iter()
            .flat_map(|&f| topo.adjacent[f as usize])
            .filter(|&g| g != NONE && chart_of[g as usize] != label)
            .map(|g| chart_of[g as usize])
            .collect();
        borders.sort_unstable();
        let mut best: Option<(usize, u32)> = None;
        for run in borders.chunk_by(|a, b| a == b) {
            if best.is_none_or(|b| run.len() > b.0) {
                best = Some((run.len(), run[0]));
            }
        }
        if let Some((_, to)) = best {
            let mean = sums[&to].normalize_or_zero();
            if piece.iter().all(|&f| topo.normals[f as usize].dot(mean) >= cos_cone) {
                for &f in piece {
                    chart_of[f as usize] = to;
                }
            }
        }
    }
    components(topo, &chart_of)
}

/// The connected pieces of faces of equal `chart_of`, each sorted, in order of their first face.
fn components(topo: &Topology, chart_of: &[u32]) -> Vec<Vec<u32>> {
    let n = chart_of.len();
    let mut out: Vec<Vec<u32>> = Vec::new();
    let mut done = vec![false; n];
    for seed in 0..n {
        if done[seed] {
            continue;
        }
        done[seed] = true;
        let (mut faces, mut stack) = (vec![seed as u32], vec![seed as u32]);
        while let Some(f) = stack.pop() {
            for &g in &topo.adjacent[f as usize] {
                if g != NONE && !done[g as usize] && chart_of[g as usize] == chart_of[seed] {
                    done[g as usize] = true;
                    faces.push(g);
                    stack.push(g);
                }
            }
        }
        faces.sort_unstable();
        out.push(faces);
    }
    out
}

/// Rounds off the saw-tooth borders that growing leaves on grid-like meshes (they waste atlas
/// space around every chart): a face with two or three neighbours in another chart moves
/// there when it stays within that chart's cone. A few passes over a snapshot each, so the
/// result does not depend on the order of the faces.
fn smooth(topo: &Topology, chart_of: &mut [u32], cos_cone: f64) {
    let charts = chart_of.iter().map(|&c| c as usize + 1).max().unwrap_or(0);
    for _ in 0..3 {
        let mut sums = vec![DVec3::ZERO; charts];
        for (f, &c) in chart_of.iter().enumerate() {
            sums[c as usize] += topo.normals[f] * topo.areas[f];
        }
        let means: Vec<DVec3> = sums.iter().map(|s| s.normalize_or_zero()).collect();
        let moves: Vec<(usize, u32)> = (0..chart_of.len())
            .into_par_iter()
            .filter_map(|f| {
                let [a, b, c] = topo.adjacent[f].map(|g| if g == NONE { NONE } else { chart_of[g as usize] });
                let other = if a != NONE && (a == b || a == c) {
                    a
                } else if b != NONE && b == c {
                    b
                } else {
                    NONE
                };
                (other != NONE && other != chart_of[f] && topo.normals[f].dot(means[other as usize]) >= cos_cone)
                    .then_some((f, other))
            })
            .collect();
        if moves.is_empty() {
            break;
        }
        for (f, c) in moves {
            chart_of[f] = c;
        }
    }
}

/// An orthonormal basis of the plane perpendicular to the unit vector `d`.
fn plane_basis(d: DVec3) -> (DVec3, DVec3) {
    let helper = if d.x.abs() < 0.6 { DVec3::X } else { DVec3::Y };
    let t = helper.cross(d).normalize();
    (t, d.cross(t))
}

/// The chart of `faces`: projected along their area-weighted mean normal, turned so that its
/// principal axis is horizontal, scaled to its world area and moved to the origin.
fn project(faces: Vec<u32>, topo: &Topology, positions: &[glam::Vec3], triangles: &[[u32; 3]]) -> Chart {
    let mut sum = DVec3::ZERO;
    for &f in &faces {
        sum += topo.normals[f as usize] * topo.areas[f as usize];
    }
    let d = if sum.length() > 0.0 {
        sum.normalize()
    } else {
        faces.iter().map(|&f| topo.normals[f as usize]).find(|n| *n != DVec3::ZERO).unwrap_or(DVec3::Z)
    };
    let (t, b) = plane_basis(d);
    // Chart vertices: one per input vertex the chart uses, in order of first use.
    let mut local: HashMap<u32, u32> = HashMap::with_capacity(faces.len());
    let mut vertices = Vec::new();
    let corners: Vec<[u32; 3]> = faces
        .iter()
        .map(|&f| {
            triangles[f as usize].map(|v| {
                *local.entry(v).or_insert_with(|| {
                    vertices.push(v);
                    vertices.len() as u32 - 1
                })
            })
        })
        .collect();
    let member: std::collections::HashSet<u32> = faces.iter().copied().collect();
    let mut boundary = Vec::new();
    for (&f, k) in faces.iter().zip(&corners) {
        for e in 0..3 {
            let g = topo.adjacent[f as usize][e];
            if g == NONE || !member.contains(&g) {
                boundary.push([k[e], k[(e + 1) % 3]]);
            }
        }
    }
    let mut coords: Vec<DVec2> = vertices
        .iter()
        .map(|&v| {
            let p = positions[v as usize].as_dvec3();
            DVec2::new(p.dot(t), p.dot(b))
        })
        .collect();
    // Turned to the bounding box of least area (its side lies along an edge of the convex
    // hull), so that the packer's boxes hold as much chart as they can.
    let points: Vec<DVec2> = boundary.iter().flatten().map(|&i| coords[i as usize]).collect();
    let angle = least_box_angle(&points);
    let rot = DVec2::from_angle(-angle);
    for p in &mut coords {
        *p = rot.rotate(*p);
    }
    let uv_area: f64 = corners
        .iter()
        .map(|k| {
            let [p, q, r] = k.map(|i| coords[i as usize]);
            0.5 * (q - p).perp_dot(r - p).abs()
        })
        .sum();
    let area_m2: f64 = faces.iter().map(|&f| topo.areas[f as usize]).sum();
    let scale = if uv_area > 0.0 && area_m2 > 0.0 { (area_m2 / uv_area).sqrt() } else { 1.0 };
    let lo = coords.iter().fold(DVec2::splat(f64::INFINITY), |a, &p| a.min(p));
    for p in &mut coords {
        *p = (*p - lo) * scale;
    }
    let size = coords.iter().fold(DVec2::ZERO, |a, &p| a.max(p));
    let min_inradius_m = corners
        .iter()
        .map(|k| {
            let [p, q, r] = k.map(|i| coords[i as usize]);
            let area = 0.5 * (q - p).perp_dot(r - p).abs();
            let perimeter = p.distance(q) + q.distance(r) + r.distance(p);
            if area > 0.0 { 2.0 * area / perimeter } else { f64::INFINITY }
        })
        .fold(f64::INFINITY, f64::min);
    Chart { faces, vertices, coords, corners, boundary, size, area_m2, min_inradius_m }
}

/// The angle of the edge direction of the convex hull of `points` whose bounding box has the
/// least area (at most 64 evenly spread hull edges are tried). 0 for fewer than three points.
fn least_box_angle(points: &[DVec2]) -> f64 {
    let mut p: Vec<DVec2> = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p.get(1).map_or(0.0, |q| (*q - p[0]).to_angle());
    }
    // Andrew's monotone chain.
    let mut hull: Vec<DVec2> = Vec::with_capacity(p.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &DVec2>> =
            if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for &q in iter {
            while hull.len() >= start + 2
                && (hull[hull.len() - 1] - hull[hull.len() - 2]).perp_dot(q - hull[hull.len() - 2]) <= 0.0
            {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    let n = hull.len();
    if n < 2 {
        return 0.0;
    }
    let step = n.div_ceil(64);
    let mut best = (f64::INFINITY, 0.0);
    for i in (0..n).step_by(step) {
        let d = hull[(i + 1) % n] - hull[i];
        if d == DVec2::ZERO {
            continue;
        }
        let (u, v) = (d.normalize(), d.normalize().perp());
        let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        for &q in &hull {
            let r = DVec2::new(q.dot(u), q.dot(v));
            lo = lo.min(r);
            hi = hi.max(r);
        }
        // Least area, and of equal areas the squarer box (a right triangle on its leg).
        let side = hi - lo;
        let box_area = side.x * side.y * (1.0 + 1e-9 * side.max_element() / side.min_element().max(1e-300));
        if box_area < best.0 {
            // The longer side along x: charts lie flat.
            let angle = d.to_angle();
            best = (box_area, if side.x >= side.y { angle } else { angle + std::f64::consts::FRAC_PI_2 });
        }
    }
    best.1
}

/// Whether the chart's map folds: a face of the other winding than the chart's, or a sample
/// point claimed by two faces when rasterised at `px_per_m` (top-left rule, so shared edges
/// claim nothing twice).
fn folds(chart: &Chart, px_per_m: f64) -> bool {
    let tri = |k: &[u32; 3]| k.map(|i| chart.coords[i as usize]);
    let signed = |p: [DVec2; 3]| (p[1] - p[0]).perp_dot(p[2] - p[0]);
    let positive: f64 = chart.corners.iter().map(|k| signed(tri(k)).max(0.0)).sum();
    let negative: f64 = chart.corners.iter().map(|k| (-signed(tri(k))).max(0.0)).sum();
    let sign = if positive >= negative { 1.0 } else { -1.0 };
    if chart.corners.iter().any(|k| signed(tri(k)) * sign < 0.0) {
        return true;
    }
    if chart.faces.len() < 2 {
        return false;
    }
    // Samples of a grid over the chart, at most about 4M.
    let mut s = px_per_m;
    let cells = (chart.size.x * s + 2.0) * (chart.size.y * s + 2.0);
    if cells > 4.0e6 {
        s *= (4.0e6 / cells).sqrt();
    }
    let (w, h) = ((chart.size.x * s).ceil() as usize + 1, (chart.size.y * s).ceil() as usize + 1);
    // The faces' edges and sample ranges, made once.
    let faces: Vec<([FoldEdge; 3], (usize, usize), (usize, usize))> = chart
        .corners
        .iter()
        .filter_map(|k| {
            let mut p = tri(k).map(|q| q * s);
            if signed(p) < 0.0 {
                p.swap(1, 2); // counter-clockwise for the edge functions
            }
            if !(signed(p) > 0.0) {
                return None;
            }
            let lo = p[0].min(p[1]).min(p[2]);
            let hi = p[0].max(p[1]).max(p[2]);
            let edges = [(p[1], p[2]), (p[2], p[0]), (p[0], p[1])].map(|(a, b)| {
                let d = b - a;
                (a, d, d.y < 0.0 || (d.y == 0.0 && d.x > 0.0))
            });
            let xs = ((lo.x - 0.5).ceil().max(0.0) as usize, ((hi.x - 0.5).floor() as usize).min(w - 1));
            let ys = ((lo.y - 0.5).ceil().max(0.0) as usize, ((hi.y - 0.5).floor() as usize).min(h - 1));
            (ys.0 <= ys.1).then_some((edges, xs, ys))
        })
        .collect();
    // Bands of rows in parallel: every claim of a sample comes from a face over its row, so a
    // band finds the folds of its rows alone (one chart can be the whole mesh).
    const BAND: usize = 64;
    let mut bins: Vec<Vec<u32>> = vec![Vec::new(); h.div_ceil(BAND)];
    for (i, (_, _, (y0, y1))) in faces.iter().enumerate() {
        for bin in &mut bins[y0 / BAND..=y1 / BAND] {
            bin.push(i as u32);
        }
    }
    bins.par_iter().enumerate().any(|(b, members)| {
        let rows = b * BAND..((b + 1) * BAND).min(h);
        let mut taken = vec![false; rows.len() * w];
        for &i in members {
            let (edges, (x0, x1), (y0, y1)) = &faces[i as usize];
            for y in (*y0).max(rows.start)..=(*y1).min(rows.end - 1) {
                let Some(((x0, x1), sure)) = row_span(edges, y as f64 + 0.5, *x0, *x1) else { continue };
                for x in x0..=x1 {
                    if (sure.contains(&x) || inside(edges, DVec2::new(x as f64 + 0.5, y as f64 + 0.5)))
                        && std::mem::replace(&mut taken[(y - rows.start) * w + x], true)
                    {
                        return true;
                    }
                }
            }
        }
        false
    })
}

/// An edge `(a, d, inclusive)` of a counter-clockwise triangle: its function `d x (p - a)`, and
/// whether a point on it counts as inside (the top-left rule).
type FoldEdge = (DVec2, DVec2, bool);

/// Whether the sample at `c` is inside the triangle of `edges`.
fn inside(edges: &[FoldEdge; 3], c: DVec2) -> bool {
    edges.iter().all(|(a, d, inclusive)| {
        let e = d.perp_dot(c - *a);
        e > 0.0 || (e == 0.0 && *inclusive)
    })
}

/// The columns `x0..=x1` of the samples of the row at `cy` that can be [`inside`] the triangle
/// of `edges`, within `x0..=x1` (`None` for none), and those of them that certainly are. Each
/// edge bounds them on one side, the first widened and the second narrowed by far more than the
/// rounding of its function (relative to its terms' size, so a nearly horizontal edge, whose
/// crossing is ill-conditioned, widens much): the samples left out are outside by the exact
/// test too, and those kept as certain inside, so a fold is found as testing the whole bounding
/// box finds it, for half the samples and few tests.
fn row_span(
    edges: &[FoldEdge; 3],
    cy: f64,
    x0: usize,
    x1: usize,
) -> Option<((usize, usize), std::ops::RangeInclusive<usize>)> {
    let (mut lo, mut hi) = (x0 as f64, x1 as f64);
    let (mut sure_lo, mut sure_hi) = (lo, hi);
    for (a, d, inclusive) in edges {
        let across = d.x * (cy - a.y);
        if d.y == 0.0 {
            // The function is `across` all along the row.
            if across < 0.0 || (across == 0.0 && !*inclusive) {
                return None;
            }
            continue;
        }
        // `e = across - d.y (c.x - a.x)` is zero at `c.x = a.x + across / d.y`.
        let at = a.x + across / d.y;
        // `|c.x| <= x1 + 1` over the row's samples bounds the second term's size.
        let slack = 1e-9 * (across.abs() + d.y.abs() * (a.x.abs() + x1 as f64 + 1.0)) / d.y.abs() + 1e-6;
        // Sample `x` sits at `c.x = x + 0.5`.
        if d.y > 0.0 {
            hi = hi.min(at + slack - 0.5);
            sure_hi = sure_hi.min(at - slack - 0.5);
        } else {
            lo = lo.max(at - slack - 0.5);
            sure_lo = sure_lo.max(at + slack - 0.5);
        }
    }
    let (first, last) = (lo.ceil().max(x0 as f64), hi.floor().min(x1 as f64));
    // An empty range where nothing is certain (`1..=0`, which clippy takes for a reversed one).
    let (sure_first, sure_last) = (sure_lo.ceil().max(x0 as f64), sure_hi.floor().min(x1 as f64));
    #[allow(clippy::reversed_empty_ranges)]
    let sure = if sure_first <= sure_last { sure_first as usize..=sure_last as usize } else { 1..=0 };
    (first <= last).then_some(((first as usize, last as usize), sure))
}

/// The faces of `faces` cut by the median of their centroids along the chart's long axis, each
/// half split further into its connected pieces.
fn bisect(chart: &Chart, topo: &Topology) -> Vec<Vec<u32>> {
    let axis = if chart.size.x >= chart.size.y { 0 } else { 1 };
    let mut order: Vec<(f64, u32)> = chart
        .corners
        .iter()
        .zip(&chart.faces)
        .map(|(k, &f)| (k.iter().map(|&i| chart.coords[i as usize][axis]).sum::<f64>(), f))
        .collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let half = order.len() / 2;
    let mut pieces = Vec::new();
    for part in [&order[..half], &order[half..]] {
        let mut member: HashMap<u32, bool> = part.iter().map(|&(_, f)| (f, false)).collect();
        let mut faces: Vec<u32> = part.iter().map(|&(_, f)| f).collect();
        faces.sort_unstable();
        for &seed in &faces {
            if member[&seed] {
                continue;
            }
            member.insert(seed, true);
            let (mut piece, mut stack) = (vec![seed], vec![seed]);
            while let Some(f) = stack.pop() {
                for &g in &topo.adjacent[f as usize] {
                    if let Some(seen) = member.get_mut(&g) {
                        if !*seen {
                            *seen = true;
                            piece.push(g);
                            stack.push(g);
                        }
                    }
                }
            }
            piece.sort_unstable();
            pieces.push(piece);
        }
    }
    pieces
}

/// Segments and projects the mesh; folds are looked for on a grid of `px_per_m` samples per
/// metre. The result is the same for any thread count (charts are
/// found sequentially, projected in parallel and collected in order).
pub fn segment(positions: &[glam::Vec3], triangles: &[[u32; 3]], px_per_m: f64) -> Vec<Chart> {
    let topo = topology(positions, triangles);
    let faces = grow(&topo, CONE_DEG.to_radians().cos());
    let mut charts: Vec<Chart> = faces.into_par_iter().map(|f| project(f, &topo, positions, triangles)).collect();
    // Cut folding charts until none folds; a single face never does.
    let mut pending: Vec<usize> = (0..charts.len()).collect();
    while !pending.is_empty() {
        let folding: Vec<usize> = pending.par_iter().copied().filter(|&c| folds(&charts[c], px_per_m)).collect();
        pending.clear();
        for c in folding {
            let mut parts = bisect(&charts[c], &topo).into_iter().map(|f| project(f, &topo, positions, triangles));
            charts[c] = parts.next().expect("a folding chart has two faces or more");
            pending.push(c);
            for p in parts {
                pending.push(charts.len());
                charts.push(p);
            }
        }
    }
    charts
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// A sphere of radius 1 from the shapes module: its charts each keep their normals within
    /// twice the cone of their mean, cover every face once, and none folds.
    #[test]
    fn a_sphere_is_cut_into_caps_that_cover_every_face_once() {
        let s = crate::shapes::sphere(1.0, 48);
        let charts = segment(&s.positions, &s.triangles, 200.0);
        let mut seen = vec![0u32; s.triangles.len()];
        for c in &charts {
            for &f in &c.faces {
                seen[f as usize] += 1;
            }
            assert!(!folds(c, 400.0));
        }
        // The sphere's poles have zero-area triangles of the grid: they are charts of their own.
        assert!(seen.iter().all(|&k| k == 1));
        let big: Vec<&Chart> = charts.iter().filter(|c| c.area_m2 > 0.01).collect();
        // A cap of half-angle 44 degrees holds 1 - cos 44 of the half sphere: at least 7 caps.
        assert!((7..=40).contains(&big.len()), "{} charts", big.len());
        let total: f64 = charts.iter().map(|c| c.area_m2).sum();
        assert!((total / (4.0 * std::f64::consts::PI) - 1.0).abs() < 0.01, "{total}");
    }

    /// A flat spiral ramp of two turns projects onto itself; the chart is cut until no part folds.
    #[test]
    fn a_ramp_that_overlaps_itself_in_projection_is_cut() {
        let (mut positions, mut triangles) = (Vec::new(), Vec::new());
        let steps = 200;
        for i in 0..=steps {
            let a = 4.0 * std::f32::consts::PI * i as f32 / steps as f32;
            let (c, s) = (a.cos(), a.sin());
            let z = 0.02 * a;
            positions.extend([Vec3::new(c, s, z), Vec3::new(2.0 * c, 2.0 * s, z)]);
        }
        for i in 0..steps as u32 {
            let (a, b, c, d) = (2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3);
            triangles.extend([[a, b, d], [a, d, c]]);
        }
        let topo = topology(&positions, &triangles);
        let whole = project((0..triangles.len() as u32).collect(), &topo, &positions, &triangles);
        assert!(folds(&whole, 50.0), "two turns over one another fold");
        let charts = segment(&positions, &triangles, 50.0);
        assert!(charts.len() > 1);
        assert!(charts.iter().all(|c| !folds(c, 100.0)));
        assert_eq!(charts.iter().map(|c| c.faces.len()).sum::<usize>(), triangles.len());
    }

    /// A row's span holds every sample of the row that the exact test puts inside, and its
    /// certain part none that it puts outside, for triangles of every shape: slivers at every
    /// angle, nearly horizontal and vertical edges, edges through sample centres, far from the
    /// origin.
    #[test]
    fn a_row_span_leaves_out_no_sample_inside() {
        let mut uniform = crate::sparkle::random::key_uniforms(0x3c6e_f372_fe94_f82b);
        let (mut inside_samples, mut skipped, mut certain) = (0usize, 0usize, 0usize);
        for k in 0..20_000 {
            let origin = DVec2::new(3000.0 * uniform(), 3000.0 * uniform());
            let size = [0.5, 3.0, 20.0, 200.0][k % 4];
            let mut p = [origin, origin + DVec2::new(size * uniform(), size * uniform()), origin];
            p[2] = match k % 5 {
                // Nearly horizontal, on sample centres, and a sliver.
                0 => p[1] + DVec2::new(-size, 1e-9 * uniform()),
                1 => (p[1] * 2.0).round() / 2.0 + DVec2::new(0.5, -size * uniform()),
                2 => origin + (p[1] - origin) * 0.5 + DVec2::new(1e-7, -1e-7),
                // Every vertex on a sample centre, so that the edges run through centres.
                3 => {
                    let centre = |q: DVec2| q.floor() + 0.5;
                    (p[0], p[1]) = (centre(origin), centre(origin) + (DVec2::new(uniform(), uniform()) * size).floor());
                    centre(origin) + (DVec2::new(uniform() - 0.5, uniform()) * size).floor()
                }
                _ => origin + DVec2::new(size * (uniform() - 0.5), size * uniform()),
            };
            if k % 5 == 1 {
                p[0] = (p[0] * 2.0).round() / 2.0;
            }
            let signed = (p[1] - p[0]).perp_dot(p[2] - p[0]);
            if signed < 0.0 {
                p.swap(1, 2);
            }
            if !((p[1] - p[0]).perp_dot(p[2] - p[0]) > 0.0) {
                continue;
            }
            let edges = [(p[1], p[2]), (p[2], p[0]), (p[0], p[1])].map(|(a, b)| {
                let d = b - a;
                (a, d, d.y < 0.0 || (d.y == 0.0 && d.x > 0.0))
            });
            let (lo, hi) = (p[0].min(p[1]).min(p[2]), p[0].max(p[1]).max(p[2]));
            let (x0, x1) = ((lo.x - 0.5).ceil().max(0.0) as usize, (hi.x - 0.5).floor().max(0.0) as usize);
            for y in (lo.y - 0.5).ceil().max(0.0) as usize..=(hi.y - 0.5).floor().max(0.0) as usize {
                let span = row_span(&edges, y as f64 + 0.5, x0, x1);
                for x in x0..=x1 {
                    let within = span.as_ref().is_some_and(|&((a, b), _)| a <= x && x <= b);
                    let sure = span.as_ref().is_some_and(|(_, sure)| sure.contains(&x));
                    if inside(&edges, DVec2::new(x as f64 + 0.5, y as f64 + 0.5)) {
                        inside_samples += 1;
                        certain += usize::from(sure);
                        assert!(within, "{p:?}: sample {x},{y} outside {span:?}");
                    } else {
                        assert!(!sure, "{p:?}: sample {x},{y} outside, but certain in {span:?}");
                        skipped += usize::from(!within);
                    }
                }
            }
        }
        assert!(
            inside_samples > 1_000_000 && skipped > 1_000_000 && certain * 10 > inside_samples * 8,
            "{inside_samples} inside ({certain} certain), {skipped} skipped"
        );
    }

    /// Two faces on one edge with a third face on it too: the edge is cut, none is lost.
    #[test]
    fn non_manifold_and_flipped_edges_are_cut() {
        let positions = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(0.5, 0.0, 1.0),
        ];
        let joined = |t: &Topology| t.adjacent.iter().flatten().filter(|&&g| g != NONE).count();
        let topo = topology(&positions, &[[0, 1, 2], [1, 0, 3], [0, 1, 4]]);
        assert_eq!(joined(&topo), 0, "three faces on one edge");
        let topo = topology(&positions, &[[0, 1, 2], [0, 1, 3]]);
        assert_eq!(joined(&topo), 0, "the same direction twice: one face is flipped");
        let topo = topology(&positions, &[[0, 1, 2], [1, 0, 3]]);
        assert_eq!((joined(&topo), topo.adjacent[0][0], topo.adjacent[1][0]), (2, 1, 0));
    }
}
