//! Packing charts into the square atlas: conservative footprints on a grid of texels, placed
//! largest first on a skyline that follows each chart's own lower outline, in four rotations,
//! with one search over the global texel density until everything fits.
//!
//! A footprint is, per grid column, the rows that the chart touches, widened by half the
//! padding on every side: two footprints that do not overlap keep their charts `padding`
//! texels apart, and a chart inside its footprint stays inside the atlas. Atlases above
//! [`GRID_MAX`] texels are packed on a grid of blocks of texels, which keeps the packer's time
//! independent of the resolution.

use glam::DVec2;
use rayon::prelude::*;

use super::charts::Chart;

/// Largest packing grid side, cells.
const GRID_MAX: u32 = 1024;

/// Charts of at most this many faces are enlarged until each face can hold a texel centre.
pub const SMALL_CHART: usize = 256;

/// Inscribed radius, texels, that a face of a small chart is given: any disc of radius
/// `sqrt(2) / 2` holds a texel centre.
const MIN_INRADIUS_PX: f64 = 0.75;

/// Where one chart goes: chart-plane metres to atlas texels by `scale`, a quarter turn
/// `rotation` times, then `offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Texels per metre of this chart (the global density, or more for a small chart).
    pub scale: f64,
    pub rotation: u8,
    /// Mirrored in x after the rotation (the rasteriser takes either winding).
    pub mirror: bool,
    /// Texels.
    pub offset: DVec2,
    /// Size of the chart after scaling and rotation, texels.
    pub extent: DVec2,
}

impl Placement {
    /// The atlas position, texels, of a chart-plane point `p` (m, bounding box from 0).
    pub fn apply(&self, p: DVec2, chart_size: DVec2) -> DVec2 {
        let q = p * self.scale;
        let s = chart_size * self.scale;
        let r = match self.rotation {
            0 => q,
            1 => DVec2::new(q.y, s.x - q.x),
            2 => DVec2::new(s.x - q.x, s.y - q.y),
            _ => DVec2::new(s.y - q.y, q.x),
        };
        let r = if self.mirror { DVec2::new(self.extent.x - r.x, r.y) } else { r };
        r + self.offset
    }
}

/// The packed atlas.
#[derive(Debug, Clone)]
pub struct Packing {
    pub placements: Vec<Placement>,
    /// The global density, texels per metre.
    pub texels_per_m: f64,
}

/// Per grid column of a footprint, the rows `lo..hi` it takes (empty: `lo >= hi`).
#[derive(Debug, Clone)]
struct Profile {
    lo: Vec<i32>,
    hi: Vec<i32>,
    height: i32,
}

impl Profile {
    fn width(&self) -> usize {
        self.lo.len()
    }

    /// The rows any column takes.
    fn rows(&self) -> std::ops::Range<i32> {
        let lo = self.lo.iter().zip(&self.hi).filter(|(l, h)| l < h).map(|(l, _)| *l).min().unwrap_or(0);
        let hi = self.hi.iter().zip(&self.lo).filter(|(h, l)| l < h).map(|(h, _)| *h).max().unwrap_or(0);
        lo..hi
    }

    /// The footprint mirrored in x within its own box.
    fn mirrored(&self) -> Profile {
        Profile {
            lo: self.lo.iter().rev().copied().collect(),
            hi: self.hi.iter().rev().copied().collect(),
            height: self.height,
        }
    }

    /// The footprint turned half a turn within its own box.
    fn flipped(&self) -> Profile {
        let (lo, hi) = self
            .lo
            .iter()
            .rev()
            .zip(self.hi.iter().rev())
            .map(|(&l, &h)| if l < h { (self.height - h, self.height - l) } else { (i32::MAX, i32::MIN) })
            .unzip();
        Profile { lo, hi, height: self.height }
    }
}

/// The footprint of segments `segments` (grid units, inside `[pad + 1, pad + 1 + size]`),
/// dilated by `pad` cells, in a box of `width` x `height` cells. A segment touching a cell's
/// border counts for the cells on both sides (a thousandth of a cell of slack), so the footprint of a
/// chart turned or mirrored within its box is the turned or mirrored footprint.
fn profile(segments: impl Iterator<Item = (DVec2, DVec2)>, width: usize, height: i32, pad: i32) -> Profile {
    const SLACK: f64 = 1e-3; // above the rounding of single-float UVs
    let (mut lo, mut hi) = (vec![i32::MAX; width], vec![i32::MIN; width]);
    for (a, b) in segments {
        let (a, b) = if a.x <= b.x { (a, b) } else { (b, a) };
        let (c0, c1) = ((a.x - SLACK).floor().max(0.0) as usize, ((b.x + SLACK).floor() as usize).min(width - 1));
        for c in c0..=c1 {
            // The segment clipped to the column strip [c, c + 1].
            let y_at = |x: f64| if b.x > a.x { a.y + (b.y - a.y) * ((x - a.x) / (b.x - a.x)) } else { a.y };
            let (x0, x1) = ((c as f64).max(a.x).min(b.x), (c as f64 + 1.0).min(b.x).max(a.x));
            let (y0, y1) = (y_at(x0), y_at(x1));
            let (y0, y1) = if b.x > a.x { (y0.min(y1), y0.max(y1)) } else { (a.y.min(b.y), a.y.max(b.y)) };
            lo[c] = lo[c].min((y0 - SLACK).floor() as i32);
            hi[c] = hi[c].max((y1 + SLACK).floor() as i32 + 1);
        }
    }
    // Dilation: every column takes the rows of its neighbours within `pad`, and `pad` more rows.
    let (mut dlo, mut dhi) = (vec![i32::MAX; width], vec![i32::MIN; width]);
    for c in 0..width {
        for d in c.saturating_sub(pad as usize)..(c + pad as usize + 1).min(width) {
            if lo[d] < hi[d] {
                dlo[c] = dlo[c].min((lo[d] - pad).max(0));
                dhi[c] = dhi[c].max((hi[d] + pad).min(height));
            }
        }
    }
    Profile { lo: dlo, hi: dhi, height }
}

/// The four footprints of a chart at `scale` texels per metre, on a grid of `block` texels
/// with `pad` cells of padding, and the chart's offset inside them (texels).
fn footprints(chart: &Chart, scale: f64, block: f64, pad: i32) -> [Profile; 8] {
    let size = chart.size * scale / block;
    // The padding and one cell for the slack of `profile`: nothing is cut off at the box.
    let margin = DVec2::splat(pad as f64 + 1.0);
    let (w, h) = ((size.x + 2.0 * margin.x).floor() as usize + 1, (size.y + 2.0 * margin.y).floor() as i32 + 1);
    let (w1, h1) = ((size.y + 2.0 * margin.y).floor() as usize + 1, (size.x + 2.0 * margin.x).floor() as i32 + 1);
    let at = |i: u32| chart.coords[i as usize] * scale / block;
    let seg0 = chart.boundary.iter().map(|e| (at(e[0]) + margin, at(e[1]) + margin));
    let p0 = profile(seg0, w, h, pad);
    // A quarter turn: (x, y) -> (y, size.x - x).
    let turn = |p: DVec2| DVec2::new(p.y, size.x - p.x) + margin;
    let seg1 = chart.boundary.iter().map(|e| (turn(at(e[0])), turn(at(e[1]))));
    let p1 = profile(seg1, w1, h1, pad);
    let (p2, p3) = (p0.flipped(), p1.flipped());
    let mirrored = [&p0, &p1, &p2, &p3].map(|p| p.mirrored());
    let [m0, m1, m2, m3] = mirrored;
    [p0, p1, p2, p3, m0, m1, m2, m3]
}

/// A skyline of the grid: per column, the first row above which nothing is placed.
struct Skyline {
    height: Vec<i32>,
    /// Prefix sums of `height` (one more entry), for the cells a placement leaves under itself.
    prefix: Vec<i64>,
    /// The highest row used.
    top: i32,
}

impl Skyline {
    fn new(grid: usize) -> Self {
        Skyline { height: vec![0; grid], prefix: vec![0; grid + 1], top: 0 }
    }
}

impl Skyline {
    /// The best place for `p`: `(top, waste, x, y)`, where `top` is the highest row used
    /// after placing it, and `waste` the cells left empty under it. Least `top` first (no
    /// towers), then least waste, then leftmost.
    fn fit(&self, p: &Profile) -> Option<(i32, i64, usize, i32)> {
        let (w, grid) = (p.width(), self.height.len());
        // A footprint's columns are contiguous (a chart is connected; dilation fills any gap).
        let c0 = p.lo.iter().zip(&p.hi).position(|(l, h)| l < h)?;
        let c1 = w - p.lo.iter().zip(&p.hi).rev().position(|(l, h)| l < h)?;
        if w > grid {
            return None;
        }
        let lo = &p.lo[c0..c1];
        let span_lo: i64 = lo.iter().map(|&l| l as i64).sum();
        let top_rel = p.hi[c0..c1].iter().copied().max().unwrap_or(0);
        let prefix = &self.prefix;
        let mut best: Option<(i32, i64, usize, i32)> = None;
        for x in 0..=grid - w {
            let sky = &self.height[x + c0..x + c1];
            // The lowest row the footprint can take here; given up once it would end above the
            // best place's top.
            let limit = best.map_or(i32::MAX, |b| b.0) - top_rel;
            let mut y = 0;
            for (s, l) in sky.chunks(16).zip(lo.chunks(16)) {
                y = s.iter().zip(l).fold(y, |y, (&s, &l)| y.max(s - l));
                if y > limit {
                    break;
                }
            }
            if y > limit {
                continue;
            }
            let waste = (c1 - c0) as i64 * y as i64 + span_lo - (prefix[x + c1] - prefix[x + c0]);
            let cand = ((y + top_rel).max(self.top), waste, x, y);
            if best.is_none_or(|b| (cand.0, cand.1) < (b.0, b.1)) {
                best = Some(cand);
            }
        }
        best
    }

    /// Places `p` at `(x, y)`; returns the empty cells it leaves under itself as rectangles.
    fn place(&mut self, p: &Profile, x: usize, y: i32) -> Vec<Hole> {
        let mut holes = Vec::new();
        // Gaps per column, between the skyline and the footprint, cut into rectangles where
        // their common rows would shrink the rectangle's area.
        let mut open: Option<Hole> = None;
        for c in 0..=p.width() {
            let gap = (c < p.width() && p.lo[c] < p.hi[c]).then(|| (self.height[x + c], y + p.lo[c]));
            let grown = match (open, gap) {
                (Some(h), Some((lo, hi))) => {
                    let (lo, hi) = (lo.max(h.y), hi.min(h.y + h.h));
                    let g = Hole { x: h.x, y: lo, w: h.w + 1, h: hi - lo };
                    (g.h >= HOLE_MIN && g.w * g.h >= h.w * h.h).then_some(g)
                }
                _ => None,
            };
            if grown.is_none() {
                if let Some(h) = open.take().filter(|h| h.w >= HOLE_MIN && h.h >= HOLE_MIN) {
                    holes.push(h);
                }
                open = gap.filter(|(lo, hi)| hi - lo >= HOLE_MIN).map(|(lo, hi)| Hole {
                    x: (x + c) as i32,
                    y: lo,
                    w: 1,
                    h: hi - lo,
                });
            } else {
                open = grown;
            }
        }
        for c in 0..p.width() {
            if p.lo[c] < p.hi[c] {
                self.height[x + c] = self.height[x + c].max(y + p.hi[c]);
                self.top = self.top.max(self.height[x + c]);
            }
        }
        for i in x..self.height.len() {
            self.prefix[i + 1] = self.prefix[i] + self.height[i] as i64;
        }
        holes
    }
}

/// Smallest side, cells, of a hole worth keeping.
const HOLE_MIN: i32 = 3;

/// An empty rectangle of cells under the skyline.
#[derive(Debug, Clone, Copy)]
struct Hole {
    x: i32,
    y: i32,
    w: i32,
    h: i32,
}

impl Hole {
    /// What is left of the hole when a `w` x `h` box takes its lower left corner: the part to
    /// its right and the part above it, cut along the longer leftover.
    fn split(self, w: i32, h: i32) -> impl Iterator<Item = Hole> {
        let (right, above) = if self.w - w > self.h - h {
            (
                Hole { x: self.x + w, y: self.y, w: self.w - w, h: self.h },
                Hole { x: self.x, y: self.y + h, w, h: self.h - h },
            )
        } else {
            (
                Hole { x: self.x + w, y: self.y, w: self.w - w, h },
                Hole { x: self.x, y: self.y + h, w: self.w, h: self.h - h },
            )
        };
        [right, above].into_iter().filter(|r| r.w >= HOLE_MIN && r.h >= HOLE_MIN)
    }
}

/// The hole and orientation that fit a chart's box with the least area to spare.
fn fit_hole(holes: &[Hole], prints: &[Profile; 8]) -> Option<(usize, usize)> {
    let mut best: Option<(i64, usize, usize)> = None;
    for (o, p) in prints.iter().enumerate() {
        let (w, rows) = (p.width() as i32, p.rows());
        let h = rows.end - rows.start;
        for (i, hole) in holes.iter().enumerate() {
            if w <= hole.w && h <= hole.h {
                let spare = hole.w as i64 * hole.h as i64 - w as i64 * h as i64;
                if best.is_none_or(|b| spare < b.0) {
                    best = Some((spare, i, o));
                }
            }
        }
    }
    best.map(|(_, i, o)| (i, o))
}

/// One packing at `texels_per_m`: the placements and the highest row used (cells), or `None`
/// when a chart is wider than the grid in every rotation.
fn attempt(
    charts: &[Chart],
    order: &[usize],
    texels_per_m: f64,
    boost: &[f64],
    grid: u32,
    block: f64,
    pad: i32,
) -> Option<(Vec<Placement>, i32)> {
    let prints: Vec<[Profile; 8]> =
        order.par_iter().map(|&c| footprints(&charts[c], texels_per_m * boost[c], block, pad)).collect();
    let mut sky = Skyline::new(grid as usize);
    let mut holes: Vec<Hole> = Vec::new();
    let mut placements = vec![None; charts.len()];
    for (&c, prints) in order.iter().zip(&prints) {
        // A chart that fits a hole under the skyline goes there; else onto the skyline, where
        // the cells it leaves empty under itself become holes.
        let (o, x, y) = match fit_hole(&holes, prints) {
            Some((h, o)) => {
                let hole = holes.swap_remove(h);
                let p = &prints[o];
                let (w, rows) = (p.width() as i32, p.rows());
                holes.extend(hole.split(w, rows.end - rows.start));
                (o, hole.x as usize, hole.y - rows.start)
            }
            None => {
                let fits: Vec<Option<(i32, i64, usize, i32)>> = prints.par_iter().map(|p| sky.fit(p)).collect();
                let (o, (_, _, x, y)) = fits
                    .iter()
                    .enumerate()
                    .filter_map(|(r, f)| f.map(|f| (r, f)))
                    .min_by_key(|&(o, f)| (f.0, f.1, o))?;
                holes.extend(sky.place(&prints[o], x, y));
                (o, x, y)
            }
        };
        let (r, mirror) = (o % 4, o >= 4);
        let scale = texels_per_m * boost[c];
        let s = charts[c].size * scale;
        let extent = if r % 2 == 0 { s } else { DVec2::new(s.y, s.x) };
        // The chart sits `pad + 1` cells into its footprint box; a flipped or mirrored box keeps
        // that margin on the near side (its size rounds up: the far side has at least as much).
        let box_size = DVec2::new(prints[o].width() as f64, prints[o].height as f64) * block;
        let margin = DVec2::splat((pad as f64 + 1.0) * block);
        let (near, far) = (margin, box_size - margin - extent);
        let mut inner = if r < 2 { near } else { far };
        if mirror {
            inner.x = if r < 2 { far.x } else { near.x };
        }
        placements[c] = Some(Placement {
            scale,
            rotation: r as u8,
            mirror,
            offset: DVec2::new(x as f64, y as f64) * block + inner,
            extent,
        });
    }
    let top = sky.height.iter().copied().max().unwrap_or(0);
    Some((placements.into_iter().map(|p| p.expect("every chart placed")).collect(), top))
}

/// Packs `charts` into a `resolution` square with `padding` texels between charts, at the
/// largest density the search finds that fits. Charts too small to hold a texel centre per
/// face are enlarged (only those of few faces: their area is bounded).
pub fn pack(charts: &[Chart], resolution: u32, padding: u32) -> Packing {
    let block_texels = resolution.div_ceil(GRID_MAX).max(1);
    let grid = resolution / block_texels;
    let block = block_texels as f64;
    let pad = padding.div_ceil(2 * block_texels) as i32;
    let area: f64 = charts.iter().map(|c| c.area_m2).sum::<f64>().max(1e-30);
    let side = (grid as f64) * block;
    // Largest first, by the area of their boxes; ties by index.
    // Two orders, each packing tried in both, the lower kept: largest box first, and tallest
    // first (charts lie with their long side along x).
    let by = |key: &dyn Fn(usize) -> f64| {
        let mut order: Vec<usize> = (0..charts.len()).collect();
        order.sort_by(|&a, &b| key(b).total_cmp(&key(a)).then(a.cmp(&b)));
        order
    };
    let orders = [by(&|c| charts[c].size.x * charts[c].size.y), by(&|c| charts[c].size.y)];
    let boost_at = |texels_per_m: f64, min_inradius_px: f64| -> Vec<f64> {
        charts
            .iter()
            .map(|c| {
                if c.faces.len() > SMALL_CHART || !c.min_inradius_m.is_finite() || min_inradius_px == 0.0 {
                    return 1.0;
                }
                let need = min_inradius_px / (texels_per_m * c.min_inradius_m);
                // Never beyond a quarter of the atlas: a sliver stays a sliver.
                let cap = 0.25 * side / (texels_per_m * c.size.max_element().max(1e-30));
                need.min(cap).max(1.0)
            })
            .collect()
    };
    let mut texels_per_m = (0.7 * side * side / area).sqrt();
    let mut best: Option<(Vec<Placement>, f64)> = None;
    let (mut fits_at, mut fails_at) = (0.0f64, f64::INFINITY);
    let mut min_inradius_px = MIN_INRADIUS_PX;
    for round in 0..40 {
        let boost = boost_at(texels_per_m, min_inradius_px);
        let (a, b) = rayon::join(
            || attempt(charts, &orders[0], texels_per_m, &boost, grid, block, pad),
            || attempt(charts, &orders[1], texels_per_m, &boost, grid, block, pad),
        );
        let outcome = match (a, b) {
            (Some(a), Some(b)) => Some(if b.1 < a.1 { b } else { a }),
            (a, b) => a.or(b),
        };
        let top = outcome.as_ref().map_or(i32::MAX, |o| o.1);
        if let Some((placements, top)) = outcome.filter(|o| o.1 <= grid as i32) {
            if texels_per_m > fits_at {
                fits_at = texels_per_m;
                best = Some((placements, texels_per_m));
            }
            if top as f64 > 0.985 * grid as f64 {
                break;
            }
        } else {
            fails_at = fails_at.min(texels_per_m);
        }
        if best.is_some() && fails_at / fits_at < 1.01 {
            break;
        }
        // Enlarged charts do not shrink with the density: when nothing fits even far below
        // the first guess, give up their minimum size step by step.
        if best.is_none() && round >= 12 {
            min_inradius_px *= 0.5;
            if round >= 24 {
                min_inradius_px = 0.0;
            }
        }
        let ratio = (grid as f64 / top.max(1) as f64).sqrt();
        let next = texels_per_m * ratio.clamp(0.5, 1.5) * if top > grid as i32 { 0.995 } else { 1.0 };
        texels_per_m = if best.is_some() && fails_at.is_finite() {
            // Between the densest fit and the sparsest failure: bisect in the log.
            let mid = (fits_at * fails_at).sqrt();
            if next > fits_at && next < fails_at { next.min(mid * 1.02).max(mid * 0.98) } else { mid }
        } else {
            next
        };
    }
    let (placements, texels_per_m) = best.unwrap_or_else(|| {
        // Nothing fitted: every chart at one texel, in a row-major grid of cells (more charts
        // than the atlas has cells can only share them).
        let per_row = grid.max(1) as usize;
        let placements = (0..charts.len())
            .map(|c| Placement {
                scale: 0.0,
                rotation: 0,
                mirror: false,
                offset: DVec2::new((c % per_row) as f64 + 0.5, ((c / per_row) % per_row) as f64 + 0.5) * block,
                extent: DVec2::ZERO,
            })
            .collect();
        (placements, 0.0)
    });
    Packing { placements, texels_per_m }
}
