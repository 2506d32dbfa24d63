//! A layer's cell expectation tabulated over shading normals, for a distant light and viewer.
//!
//! Under a distant light and viewer a cell's `<N>` is its area `A` times a function of its
//! normal alone, and its analytic mean is a function of its normal alone. A curved mesh gives
//! every texel its own normal, so evaluating refraction, Fresnel and the tables per texel is the
//! whole cost of a bake, while almost every texel draws no sparkle. This table evaluates the
//! model at nodes of a grid over normals and interpolates. The grid is the Lambert azimuthal
//! equal-area projection around the half vector of light and view, where the density of flake
//! normals peaks: smooth, without seams, and with nearly even spacing out to the horizon.
//! The table interpolates:
//! - an upper bound of `<N> / A` over each grid cell. It only decides that a texel draws
//!   nothing: the count is Bernoulli with `u < <N>` on the texel's hashed uniform `u`, and a
//!   texel is skipped only when `u >= bound`. Every other texel is evaluated exactly, so the
//!   sparkles drawn are those of the exact model. The bound is `P`'s largest value over every
//!   `beta` the cell's normals can reach (from the corners, widened by how fast `beta` turns
//!   with the normal and by the light disc's image) times the rest of the count at its largest
//!   corner and its spread over the corners; see [`NormalTable::bound`]. Near the critical
//!   angle (index below 1) it is left unbounded: those texels are exact.
//! - `ln` of the analytic mean, bilinearly (of the channel with the largest `f0`; the others as
//!   their ratio to it, linearly): the density of flake normals is close to
//!   a Gaussian in the angle, whose logarithm is smooth to second order, so the relative error is
//!   about `(step / sigma)^2 / 8` everywhere, tails included. The report measures it. A table
//!   of `P` is interpolated only over cells where `ln P` is no rougher (kinks and curvature
//!   between its nodes) than a Gaussian of half its width, so its error is `(step / width)^2 / 2`
//!   at most; cells across a sharp feature (a ring's edge, a narrow core) are exact. Under a
//!   binder of index below 1 the grid is finer by how much faster `beta` moves than the normal
//!   (no table past twice), and each cell's centre is checked against the exact value. Over a
//!   square cell the density's part alone is twice that figure times `(d beta / d n)²`, which
//!   nears 1 at an index near 1: each table first measures its grid's miss at a spread of
//!   normals ([`NormalTable::largest_miss`]) and is made finer where the figure needs it.
//!
//! Near the horizon (light or view more grazing than `cos theta = 2 width`) the logarithm of
//! the mean bends fast: `cos theta'` and the transmissions go to zero. A cell with a corner there
//! interpolates the mean over those factors ([`grazing_factor`]), which a lookup multiplies back
//! at its own normal, exactly. Corners counted over the light disc there are kept where the
//! disc's mean over that factor is as smooth as the density ([`NormalTable::disc_is_smooth`]);
//! nearer the horizon, and where it cuts the disc, texels are evaluated exactly.
//!
//! Nodes are built on first use, a tile at a time, so a mesh whose normals span a small cone
//! pays only for that cone. Values depend on nothing but the node, so the result does not
//! depend on which thread built a tile.

use std::sync::OnceLock;

use glam::DVec3;

use super::{CellGeometry, Model};

/// Cells per side of a tile; a tile stores `TILE + 1` nodes per side so that every cell's four
/// corners are in one tile.
const TILE: usize = 16;

/// Largest angle from the half vector covered by the table, rad; past it texels are exact.
const MAX_ANGLE: f64 = 80.0 * std::f64::consts::PI / 180.0;

#[derive(Debug, Clone, Copy)]
struct Node {
    /// `<N> / A`, 1/m²; negative where the model gives no cell (beyond the horizon, TIR).
    count_per_m2: f32,
    /// `ln` of the analytic mean of the reference channel; `-inf` where it is zero.
    ln_mean: f32,
    /// `ln` of that mean over [`grazing_factor`] at the node: what a cell near the horizon
    /// interpolates.
    ln_rest: f32,
    /// The light or the view is more grazing than `cos_grazing` here.
    grazing: bool,
    /// The mean of each channel over the reference channel's: smooth (Fresnel and attenuation
    /// ratios), so it is interpolated linearly and one exponential serves all three channels.
    ratio: [f32; 3],
}

/// What a node contributes to the bound of `<N>` over the cells it is a corner of.
#[derive(Debug, Clone, Copy)]
struct Reach {
    /// `beta` of the specular flake normal, rad.
    beta: f64,
    /// `<N> / (A P)`, 1/m²: the count without the density of flake normals (over the light disc,
    /// eq. (4)'s with a margin); infinite where it cannot be had (`P` zero at the node).
    count_per_p: f64,
    /// `|d beta / d n|`: how fast `beta` moves as the paint normal turns (1 for the normal
    /// itself plus the specular flake normal's turn through both refractions).
    spread: f64,
    /// Half-width of the light disc's image among flake normals, rad.
    image: f64,
    /// Too near the critical angle for a cell to be smooth.
    stiff: bool,
    /// Counted over the light disc, not by eq. (4).
    over_disc: bool,
}

/// One cell of the grid: its four corner nodes as bilinear coefficients `a + b fx + c fy + d fx fy`
/// of `<N> / A`, `ln` of the reference mean and the three ratios, so that a lookup reads one
/// struct and checks one flag. Stored by coefficient, the five fields in lanes (three unused), so
/// that a lookup evaluates all five in a few vector operations.
#[derive(Debug, Clone, Copy)]
struct GridCell {
    coef: [[glam::Vec4; 2]; 4],
    /// An upper bound of `<N> / A` over every normal of the cell, 1/m².
    bound_per_m2: f32,
    /// All four corners have a cell and a mean, and the density of flake normals is as smooth
    /// over the cell's flake normals as the stated error assumes: the values are smooth across it.
    smooth: bool,
    /// A corner is near the horizon: the coefficients are of `ln_rest`, and a lookup multiplies
    /// by [`grazing_factor`] at its own normal.
    factored: bool,
}

impl Node {
    /// The logarithm that a cell interpolates: of the mean, or near the horizon (`factored`) of
    /// the mean over [`grazing_factor`].
    fn ln(&self, factored: bool) -> f32 {
        if factored { self.ln_rest } else { self.ln_mean }
    }
}

impl GridCell {
    /// `factored`: a corner is near the horizon.
    fn new(corners: [&Node; 4], bound_per_m2: f32, rough: bool, factored: bool) -> Self {
        let [n00, n10, n01, n11] = corners;
        let valid = |n: &Node| n.count_per_m2 >= 0.0 && n.ln(factored) > f32::NEG_INFINITY;
        let smooth = valid(n00) && valid(n10) && valid(n01) && valid(n11) && !rough;
        let field = |n: &Node, q: usize| {
            if q == 0 {
                n.count_per_m2
            } else if q == 1 {
                n.ln(factored)
            } else {
                n.ratio[q - 2]
            }
        };
        let mut coef = [[0.0f32; 8]; 4];
        if smooth {
            for q in 0..5 {
                let (a, b, c, d) = (field(n00, q), field(n10, q), field(n01, q), field(n11, q));
                [coef[0][q], coef[1][q], coef[2][q], coef[3][q]] = [a, b - a, c - a, d - b - c + a];
            }
        }
        let coef = coef.map(|k| [glam::Vec4::from_slice(&k[..4]), glam::Vec4::from_slice(&k[4..])]);
        GridCell { coef, bound_per_m2, smooth, factored }
    }

    /// The five fields at `(fx, fy)` in the cell (fractions of a step from its first corner).
    #[inline(always)]
    fn interpolate(&self, fx: f32, fy: f32) -> [f32; 8] {
        let [a, b, c, d] = &self.coef;
        // Each lane the operations of one field, in their order.
        let half = |h: usize| (a[h] + b[h] * fx + fy * (c[h] + d[h] * fx)).to_array();
        let (lo, hi) = (half(0), half(1));
        [lo[0], lo[1], lo[2], lo[3], hi[0], hi[1], hi[2], hi[3]]
    }
}

/// What the table says of one normal.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Interpolated {
    /// `<N> / A`, 1/m².
    pub count_per_m2: f32,
    /// An upper bound of the exact `<N> / A` at this normal, 1/m²: what decides that a texel
    /// certainly draws nothing.
    pub bound_per_m2: f32,
    /// `ln` of the analytic mean of the reference channel, ln(1/sr).
    pub ln_reference: f32,
    /// The mean of each channel over the reference channel's.
    pub ratio: [f32; 3],
    /// What the interpolated mean is multiplied by: [`grazing_factor`] at the texel's normal
    /// in a cell near the horizon, else 1.
    pub factor: f32,
}

impl Interpolated {
    /// Analytic mean of `L / E_perp` per channel, 1/sr.
    #[inline]
    pub fn mean(&self) -> [f32; 3] {
        self.mean_from(exp(self.ln_reference))
    }

    /// [`Interpolated::mean`] given `exp(ln_reference)`, for a caller that takes the
    /// exponentials of a batch of texels in one loop.
    #[inline]
    pub fn mean_from(&self, reference: f32) -> [f32; 3] {
        let reference = reference * self.factor;
        self.ratio.map(|r| reference * r)
    }
}

/// The table of one layer's distant light and viewer.
#[derive(Debug)]
pub struct NormalTable {
    to_light: DVec3,
    to_view: DVec3,
    light_radius: f64,
    double_sided: bool,
    /// Unit half vector of light and view, and two unit tangents: the projection's frame.
    centre: DVec3,
    t1: DVec3,
    t2: DVec3,
    /// Projected coordinates `sqrt(2 / (1 + n.centre)) (n.t1, n.t2)` span `[-extent, extent]`.
    extent: f64,
    /// Nodes whose light or view is more grazing than this cosine are not interpolated.
    cos_grazing: f64,
    /// The channel whose mean is interpolated in the log: the one of largest `f0`.
    reference: usize,
    /// Cells per unit of projected coordinate.
    inv_step: f64,
    /// Width of the density of flake normals, rad (the unit of the step).
    width: f64,
    /// Cells per side.
    cells: usize,
    tiles_per_side: usize,
    tiles: Vec<OnceLock<Box<[GridCell; TILE * TILE]>>>,
    /// The frame (centre, t1, t2), the offset `extent * inv_step`, the cells per side, `cos` of
    /// the largest angle from the centre covered, and `inv_step`, in single floats as a lookup
    /// uses them.
    frame32: [glam::Vec3; 3],
    offset32: f32,
    cells32: f32,
    cos_max32: f32,
    inv_step32: f32,
}

impl NormalTable {
    /// A table with node spacing `step` (a fraction of the width of the flake-normal density),
    /// or `None` when `step` is 0 (exact evaluation asked for), light and view are opposite, or
    /// the stated error would need a grid of more than four times the nodes per side.
    pub fn new(model: &Model, to_light: DVec3, to_view: DVec3, light_radius: f64, double_sided: bool) -> Option<Self> {
        let width = model.tables.width();
        let step = model.settings.normal_table_step * width;
        let centre = (to_light + to_view).try_normalize()?;
        if !(step > 0.0) {
            return None;
        }
        // Refraction narrows the cone of normals that can sparkle by about the index; past
        // `beta_max` (inside) the density is zero, so no node is needed there.
        let angle = (model.tables.beta_max() * model.eta.max(1.0) * 1.25).min(MAX_ANGLE);
        let extent = 2.0 * (angle / 2.0).sin();
        // The step is meant among flake normals; a binder of index below 1 turns the specular
        // flake normal against the paint normal, so beta moves faster than the normal and the
        // grid over normals is made finer by as much (never coarser: above 1 the step stands).
        // Past twice, the table would need four times the nodes and more: every texel is
        // evaluated exactly instead.
        let rate = beta_rate(model, centre, to_light, to_view, width);
        if rate > 2.0 {
            return None;
        }
        let step = step / rate.max(1.0);
        let grid = |cells: usize| {
            let cells = cells.clamp(TILE, 1 << 14).next_multiple_of(TILE);
            let tiles_per_side = cells / TILE;
            let t1 = centre.any_orthonormal_vector();
            let t2 = centre.cross(t1);
            let inv_step = cells as f64 / (2.0 * extent);
            NormalTable {
                to_light,
                to_view,
                light_radius,
                double_sided,
                centre,
                t1,
                t2,
                extent,
                // `d² ln(cos theta) / d theta² = -1 / cos² theta`: past `cos theta = 2 width` it
                // bends more than a quarter of the density's `1 / width²`.
                cos_grazing: (2.0 * width).clamp(0.1, 0.5),
                reference: (0..3).fold(0, |best, c| if model.f0[c] > model.f0[best] { c } else { best }),
                inv_step,
                width,
                cells,
                tiles_per_side,
                tiles: (0..tiles_per_side * tiles_per_side).map(|_| OnceLock::new()).collect(),
                frame32: [centre.as_vec3(), t1.as_vec3(), t2.as_vec3()],
                offset32: (extent * inv_step) as f32,
                cells32: cells as f32,
                cos_max32: angle.cos() as f32,
                inv_step32: inv_step as f32,
            }
        };
        let mut table = grid((2.0 * extent / step).ceil() as usize);
        // The step's figure is a Gaussian's along one line; over the grid's square cells the
        // density adds twice that times `rate²`, and the other factors (the cosines, Fresnel,
        // attenuation) add their own curvature. Where cells in the table's cone miss by more
        // than the figure allows, the grid is made finer by the root of how much: bilinear
        // interpolation misses by the square of the spacing.
        // A grid that would need more than four times the nodes per side (sixteen times the
        // memory and build) is not made: every texel is evaluated exactly instead.
        let allowed = 0.9 * model.settings.normal_table_step.powi(2) / 8.0;
        let most = (4 * table.cells).min(1 << 14);
        for refinements in 0..=3 {
            let missed = table.largest_miss(model, angle);
            if !(missed > allowed) {
                return Some(table);
            }
            let cells = table.cells as f64 * (missed / allowed).sqrt();
            if refinements == 3 || !(cells <= most as f64) {
                break;
            }
            table = grid(cells.ceil() as usize);
        }
        None
    }

    /// The largest relative error of the mean, any channel, at the centres of cells of this
    /// grid laid at `PROBES` normals spread evenly over the cone within `angle` of the centre,
    /// over cells the table would interpolate: where bilinear interpolation of a smooth function
    /// misses most.
    fn largest_miss(&self, model: &Model, angle: f64) -> f64 {
        const PROBES: usize = 128;
        let mut largest = 0.0f64;
        for k in 0..PROBES {
            // A golden-angle spiral, even in solid angle.
            let (u, w) = ((k as f64 + 0.5) / PROBES as f64, (k as f64 * 0.618_033_988_75).fract());
            let c = 1.0 - u * (1.0 - angle.cos());
            let phi = std::f64::consts::TAU * w;
            let s = (1.0 - c * c).sqrt();
            let k = (2.0 / (1.0 + c)).sqrt() * self.inv_step;
            let (gx, gy) =
                (s * phi.cos() * k + self.extent * self.inv_step, s * phi.sin() * k + self.extent * self.inv_step);
            let corners = [(gx - 0.5, gy - 0.5), (gx + 0.5, gy - 0.5), (gx - 0.5, gy + 0.5), (gx + 0.5, gy + 0.5)]
                .map(|(x, y)| self.node(model, x, y));
            if corners.iter().any(|(_, reach)| reach.is_some_and(|r| r.over_disc)) {
                continue;
            }
            let (bound, rough) = self.bound(model, corners.map(|(_, reach)| reach));
            let nodes = corners.each_ref().map(|(node, _)| node);
            let factored = nodes.iter().any(|n| n.grazing);
            let cell = GridCell::new(nodes, bound, rough, factored);
            let (exact, _) = self.node(model, gx, gy);
            if !cell.smooth || !(exact.ln(factored) > f32::NEG_INFINITY) {
                continue;
            }
            let v = cell.interpolate(0.5, 0.5).map(f64::from);
            for ch in 0..3 {
                if exact.ratio[ch] > 0.0 {
                    let got = (v[1] - exact.ln(factored) as f64).exp() * v[2 + ch] / exact.ratio[ch] as f64;
                    largest = largest.max((got - 1.0).abs());
                }
            }
        }
        largest
    }

    /// The interpolated expectation at a unit normal, or `None` where the texel must be evaluated
    /// exactly (outside the table, or next to a node where the model gives no cell), in single
    /// floats: the steps a bake runs over a batch of texels ([`NormalTable::coordinates4`],
    /// [`NormalTable::at`], [`Interpolated::mean`]), for one normal.
    #[inline(always)]
    pub fn lookup(&self, model: &Model, normal: glam::Vec3) -> Option<Interpolated> {
        self.at(model, self.coordinates(normal)?, normal)
    }

    /// The first step of [`NormalTable::lookup`]: where a normal falls in the grid, in cells, or
    /// `None` outside it: [`NormalTable::coordinates4`] on one normal.
    #[inline(always)]
    pub fn coordinates(&self, normal: glam::Vec3) -> Option<(f32, f32)> {
        self.coordinates4([normal; 4])[0]
    }

    /// Where four normals fall in the grid, in cells (`None` outside it), in vector lanes: a
    /// lookup is one long chain of dependent operations, and a caller runs each step over a
    /// batch of texels, whose chains are independent and overlap.
    #[inline(always)]
    pub fn coordinates4(&self, normals: [glam::Vec3; 4]) -> [Option<(f32, f32)>; 4] {
        use glam::Vec4;
        let [centre, t1, t2] = self.frame32;
        let (nx, ny, nz) = (
            Vec4::from_array(normals.map(|n| n.x)),
            Vec4::from_array(normals.map(|n| n.y)),
            Vec4::from_array(normals.map(|n| n.z)),
        );
        // `Vec3::dot`'s order: (x a.x + y a.y) + z a.z.
        let dot = |a: glam::Vec3| nx * a.x + ny * a.y + nz * a.z;
        let c = dot(centre);
        let k = Vec4::from_array((Vec4::splat(2.0) / (Vec4::ONE + c)).to_array().map(f32::sqrt)) * self.inv_step32;
        let x = dot(t1) * k + Vec4::splat(self.offset32);
        let y = dot(t2) * k + Vec4::splat(self.offset32);
        let cells = Vec4::splat(self.cells32);
        let inside = c.cmpgt(Vec4::splat(self.cos_max32))
            & x.cmpge(Vec4::ZERO)
            & y.cmpge(Vec4::ZERO)
            & x.cmplt(cells)
            & y.cmplt(cells);
        let (x, y, inside) = (x.to_array(), y.to_array(), inside.bitmask());
        std::array::from_fn(|i| (inside & (1 << i) != 0).then_some((x[i], y[i])))
    }

    /// The second step of [`NormalTable::lookup`], at grid coordinates from
    /// [`NormalTable::coordinates`] of `normal`; the third is [`Interpolated::mean`].
    #[inline(always)]
    pub fn at(&self, model: &Model, (x, y): (f32, f32), normal: glam::Vec3) -> Option<Interpolated> {
        // Both are in [0, cells) with cells <= 2^14: the conversions through 32-bit signed
        // integers are exact, and one instruction each where those of `usize` are branchy
        // sequences (every texel pays them).
        let last = self.cells as i32 - 1;
        let (cx, cy) = ((x as i32).min(last), (y as i32).min(last));
        let (fx, fy) = (x - cx as f32, y - cy as f32);
        let (cx, cy) = (cx as usize, cy as usize);
        let (tx, ty) = (cx / TILE, cy / TILE);
        let tile = self.tiles[ty * self.tiles_per_side + tx].get_or_init(|| self.build(model, tx, ty));
        let cell = &tile[(cy % TILE) * TILE + cx % TILE];
        // No cell at a corner, or the edge of the region with a mean (not smooth): exact.
        if !cell.smooth {
            return None;
        }
        let factor = if cell.factored { self.grazing_factor_at(model, normal)? } else { 1.0 };
        let v = cell.interpolate(fx, fy);
        Some(Interpolated {
            count_per_m2: v[0],
            bound_per_m2: cell.bound_per_m2,
            ln_reference: v[1],
            ratio: [v[2], v[3], v[4]],
            factor,
        })
    }

    /// [`grazing_factor`] at a texel's normal, exactly; `None` where the texel cannot sparkle.
    /// Out of line: the lookup runs for every texel, this only near the horizon.
    #[inline(never)]
    fn grazing_factor_at(&self, model: &Model, normal: glam::Vec3) -> Option<f32> {
        let factor = model.grazing(normal.as_dvec3(), self.to_light, self.to_view, self.double_sided)? as f32;
        (factor > 0.0 && factor.is_finite()).then_some(factor)
    }

    fn build(&self, model: &Model, tx: usize, ty: usize) -> Box<[GridCell; TILE * TILE]> {
        let side = TILE + 1;
        let nodes: Vec<(Node, Option<Reach>)> = (0..side * side)
            .map(|i| self.node(model, (tx * TILE + i % side) as f64, (ty * TILE + i / side) as f64))
            .collect();
        // Under an index below 1 the map from paint normals to beta bends (the flake normal turns
        // against the normal), so the mean's curvature is checked at each cell's centre, where
        // bilinear interpolation misses a quadratic most.
        let check_centre = model.eta < 1.0;
        let stated = model.settings.normal_table_step.powi(2) / 8.0;
        (0..TILE * TILE)
            .map(|i| {
                let at = (i / TILE) * side + i % TILE;
                let corners = [at, at + 1, at + side, at + side + 1].map(|k| &nodes[k]);
                let (bound, mut rough) = self.bound(model, corners.map(|(_, reach)| *reach));
                let nodes = corners.map(|(node, _)| node);
                let factored = nodes.iter().any(|n| n.grazing);
                if check_centre && !rough {
                    let (cx, cy) = ((tx * TILE + i % TILE) as f64 + 0.5, (ty * TILE + i / TILE) as f64 + 0.5);
                    let centre = self.node(model, cx, cy).0.ln(factored) as f64;
                    let interpolated = 0.25 * nodes.iter().map(|n| n.ln(factored)).sum::<f32>() as f64;
                    rough = !((centre - interpolated).abs() <= stated);
                }
                GridCell::new(nodes, bound, rough, factored)
            })
            .collect::<Box<[GridCell]>>()
            .try_into()
            .expect("a tile holds TILE² cells")
    }

    /// The node at grid coordinates `(gx, gy)` (in cells; whole numbers for the grid's nodes).
    fn node(&self, model: &Model, gx: f64, gy: f64) -> (Node, Option<Reach>) {
        let a = gx / self.inv_step - self.extent;
        let b = gy / self.inv_step - self.extent;
        // The inverse projection; corners of the square past the sphere's antipode are
        // clamped to it (never looked up: texels there fail `cos_max`).
        let r2 = (a * a + b * b).min(4.0);
        let normal =
            ((1.0 - 0.5 * r2) * self.centre + (1.0 - 0.25 * r2).sqrt() * (a * self.t1 + b * self.t2)).normalize();
        let g = CellGeometry {
            normal,
            to_light: self.to_light,
            to_view: self.to_view,
            light_radius: self.light_radius,
            area_m2: 1.0,
            double_sided: self.double_sided,
        };
        // Towards the horizon the cosine of the light and the transmission go to zero and their
        // logarithms bend faster than the density's: there the mean is interpolated over them
        // (`ln_rest`), which a lookup evaluates at its own normal. Over the light disc the mean
        // is that product only to within the disc's smooth factors, which bend fast nearest
        // the horizon: there such texels are evaluated exactly.
        let grazing = normal.dot(self.to_light).abs().min(normal.dot(self.to_view).abs()) < self.cos_grazing;
        match model.evaluate(&g) {
            Some((cell, r)) if !(grazing && cell.finite_light && !self.disc_is_smooth(model, &r)) => {
                let mean = cell.mean();
                let reference = mean[self.reference];
                let factor = grazing_factor(&r);
                let node = Node {
                    count_per_m2: cell.expected_count as f32,
                    ln_mean: if reference > 0.0 { reference.ln() as f32 } else { f32::NEG_INFINITY },
                    ln_rest: if reference > 0.0 && factor > 0.0 {
                        (reference / factor).ln() as f32
                    } else {
                        f32::NEG_INFINITY
                    },
                    ratio: mean.map(|m| if reference > 0.0 { (m / reference) as f32 } else { 0.0 }),
                    grazing,
                };
                (node, Some(self.reach(model, &cell, &r)))
            }
            _ => {
                let nothing = Node {
                    count_per_m2: -1.0,
                    ln_mean: f32::NEG_INFINITY,
                    ln_rest: f32::NEG_INFINITY,
                    ratio: [0.0; 3],
                    grazing,
                };
                (nothing, None)
            }
        }
    }

    /// Whether the mean over the light disc, over [`grazing_factor`] at the disc's centre, is
    /// as smooth near the horizon as the density: eq. (4)'s error there is about
    /// `s = s_0 / cos² theta'` (the disc's smooth factors, [`Model::smooth_light_error`]), and
    /// `ln(1 + s)` bends as `6 s / cos² theta'`, which must stay within a quarter of the
    /// density's `1 / width²`. Below it, and where the horizon cuts the disc, texels are exact.
    fn disc_is_smooth(&self, model: &Model, r: &super::Refracted) -> bool {
        let s = model.smooth_light_error(r, self.light_radius);
        24.0 * s * self.width * self.width < r.cos_theta_l * r.cos_theta_l && r.cos_theta_l > 2.0 * self.light_radius
    }

    /// A node's part of the bound (`docs/MODEL.md` section 10, the normal table).
    fn reach(&self, model: &Model, cell: &super::Cell, r: &super::Refracted) -> Reach {
        let p = model.tables.p(r.cos_beta);
        // The refracted light turns by (1 + a) times the normal's turn, a the larger of
        // d theta'_p / d theta' = cos theta' / (eta cos theta'_p) and the azimuth's 1 / eta;
        // the half vector of the two refracted rays turns by their sum over 2 cos alpha.
        let a = |c: f64, cp: f64| (c * model.inv_eta / cp).max(model.inv_eta);
        let (al, av) = (a(r.cos_theta_l, r.cos_theta_lp), a(r.cos_theta_v, r.cos_theta_vp));
        // Near the critical angle (eta < 1) ln cos theta'_p, and the transmission with it, bend
        // as (d theta'_p / d theta')² / cos² theta'_p = (a / cos theta'_p)². Where that passes
        // the density's own 1 / width², neither the mean nor the count is smooth across a cell,
        // and those cells are evaluated exactly. For eta >= 1 this never happens.
        let limit = 1.0 / self.width;
        let stiff = al / r.cos_theta_lp > limit || av / r.cos_theta_vp > limit;
        let count_per_p = if !cell.finite_light {
            cell.expected_count / p
        } else {
            // Over the disc: eq. (4)'s count with P = 1 (at the depth the disc's mean light path
            // reaches), times four times what the disc's smooth factors can add to it.
            let smooth = model.smooth_light_error(r, self.light_radius);
            let delta2 = self.light_radius * self.light_radius;
            let eq4 = delta2 * r.cos_theta_l / (8.0 * model.eta * model.eta * r.cos_theta_lp * r.cos_alpha)
                * model.nu_per_m3
                * super::depth_integral(cell.depth_rate, cell.depth_m);
            if smooth < 0.25 { eq4 * (1.0 + 4.0 * smooth) } else { f64::INFINITY }
        };
        Reach {
            beta: r.cos_beta.clamp(-1.0, 1.0).acos(),
            count_per_p: if !(count_per_p >= 0.0) { f64::INFINITY } else { count_per_p },
            stiff,
            over_disc: cell.finite_light,
            spread: 1.0 + (2.0 + al + av) / (2.0 * r.cos_alpha),
            image: self.light_radius * al / (2.0 * r.cos_alpha),
        }
    }

    /// An upper bound of `<N> / A` over a cell from its four corners, and whether the density
    /// of flake normals is rougher over the cell's flake normals than the stated error allows
    /// (then the cell is evaluated exactly). Any normal of the cell lies within one step (in
    /// angle: the projection stretches by at most `1 / cos 40°` out to `MAX_ANGLE`, and the
    /// half-diagonal is `0.71` steps) of a corner, so its `beta` lies within `step spread` of
    /// that corner's, widened by the disc's image; `P` is bounded over that range exactly, and
    /// the smooth factor by its largest corner times its spread over the corners. The spreads
    /// are the corners' with a quarter more for their change across the cell.
    fn bound(&self, model: &Model, corners: [Option<Reach>; 4]) -> (f32, bool) {
        let [Some(c0), Some(c1), Some(c2), Some(c3)] = corners else { return (f32::INFINITY, true) };
        let c = [c0, c1, c2, c3];
        if c.iter().any(|r| r.stiff) {
            return (f32::INFINITY, true);
        }
        let max = |f: fn(&Reach) -> f64| c.iter().map(f).fold(0.0, f64::max);
        let min_count = c.iter().map(|r| r.count_per_p).fold(f64::INFINITY, f64::min);
        let widen = 1.25 * (max(|r| r.spread) / self.inv_step + max(|r| r.image));
        let beta_lo = (c.iter().map(|r| r.beta).fold(f64::INFINITY, f64::min) - widen).max(0.0);
        let beta_hi = (max(|r| r.beta) + widen).min(std::f64::consts::PI);
        // A Gaussian is as smooth as the stated error assumes by definition. Where eq. (4) gives
        // way to the disc integral the values step by up to the finite-light tolerance: a cell
        // with corners of both kinds is not smooth.
        let mixed = c.iter().any(|r| r.over_disc) && !c.iter().all(|r| r.over_disc);
        let rough = mixed
            || matches!(model.tables.feature(), super::Feature::Table(_))
                && model.tables.ln_roughness(beta_lo, beta_hi) > self.stated_roughness(beta_hi - beta_lo);
        let count = max(|r| r.count_per_p);
        let smooth_factor = count * (count / min_count) * (1.0 + 1e-3);
        let p = model.tables.p_bound_between((beta_lo / 2.0).sin(), (beta_hi / 2.0).sin());
        let bound = smooth_factor * p;
        // Rounded up into a single float; a factor left unbounded leaves the texels exact.
        let b32 = bound as f32;
        (
            if !bound.is_finite() {
                f32::INFINITY
            } else if (b32 as f64) < bound {
                b32.next_up()
            } else {
                b32
            },
            rough,
        )
    }

    /// The roughness of `ln P` over a range of `w` rad that a table's stated error,
    /// `(step / width)² / 2` of the mean, allows: that of a Gaussian of half the density's
    /// width (a Gaussian itself is held to a quarter of it, `(step / sigma)² / 8`).
    fn stated_roughness(&self, w: f64) -> f64 {
        w * w / (2.0 * self.width * self.width)
    }

    /// Nodes evaluated so far.
    pub fn nodes_built(&self) -> usize {
        self.tiles.iter().filter(|t| t.get().is_some()).count() * (TILE + 1) * (TILE + 1)
    }
}

/// The factors of the mean that go to zero at the horizon, `cos theta_l (1 - r_eta(theta_l'))
/// (1 - r_eta(theta_v))`: taken out, what is left is as smooth as the density of flake normals
/// up to the horizon (the refracted cosines stay above `sqrt(1 - 1 / eta²)`). A lookup takes
/// it from [`Model::grazing`], the same floats without the rest of the geometry.
fn grazing_factor(r: &super::Refracted) -> f64 {
    r.cos_theta_l * r.transmission
}

/// The largest `|d beta / d n|` (rad per rad) at the half vector `centre` and one to three
/// `width`s from it on either side in two directions, by central differences: how much faster than the paint
/// normal the angle to the specular flake normal moves.
fn beta_rate(model: &Model, centre: DVec3, to_light: DVec3, to_view: DVec3, width: f64) -> f64 {
    let beta = |n: DVec3| model.refract(n, to_light, to_view, false).map(|r| r.cos_beta.clamp(-1.0, 1.0).acos());
    let t1 = centre.any_orthonormal_vector();
    let t2 = centre.cross(t1);
    let eps = 1e-4;
    let mut rate = 0.0f64;
    for (at, k) in [DVec3::ZERO, t1, -t1, t2, -t2].into_iter().flat_map(|at| (1..=3).map(move |k| (at, k))) {
        let n = (centre + at * (k as f64 * width).min(1.2).tan()).normalize();
        for t in [t1, t2] {
            let d = t - n * n.dot(t);
            if let (Some(a), Some(b)) = (beta((n + d * eps).normalize()), beta((n - d * eps).normalize())) {
                rate = rate.max((a - b).abs() / (2.0 * eps * d.length()));
            }
        }
    }
    rate
}

/// `e^x` in single floats to about one ulp, the same on every machine (libm's `expf` may differ
/// in the last bit between platforms, and the maps are compared to the byte). Cody-Waite
/// reduction by `ln 2` and Cephes' minimax polynomial on `|r| <= ln 2 / 2`. Below `e^-87` (under
/// the smallest normal float, and far under the smallest half) it gives 0.
#[inline]
pub fn exp(x: f32) -> f32 {
    // Branch-free, so that a loop of them vectorises: computed on the clamped argument, then 0
    // selected below e^-87 (and for NaN).
    let below = !(x > -87.0);
    let x = x.max(-87.0).min(88.0);
    // Round to nearest by the float's own rounding: no `round` call on baseline x86-64.
    const SHIFT: f32 = 12_582_912.0; // 1.5 * 2^23
    let n = (x * std::f32::consts::LOG2_E + SHIFT) - SHIFT;
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    // The polynomial by Estrin's scheme: a third of Horner's chain of dependent operations, which
    // is the critical path of a texel's lookup.
    let r2 = r * r;
    let p = (5.000_000_1e-1 + 1.666_666_5e-1 * r)
        + r2 * ((4.166_579_6e-2 + 8.333_452e-3 * r) + r2 * (1.398_199_9e-3 + 1.987_569_1e-4 * r));
    let e = p * r2 + (r + 1.0);
    let e = e * f32::from_bits(((n as i32 + 127) as u32) << 23);
    if below { 0.0 } else { e }
}

#[cfg(test)]
mod tests;
