//! The per-paint tables of section 4: the flake-normal density `P` over `cos(beta)` and the mean
//! projected flake area `<sigma>` over `cos(theta_p)`, both linearly interpolated (the paper's
//! `process_flakes()` tables).
//!
//! A narrow `P` is a spike at `cos(beta) = 1`, which a grid uniform in `cos(beta)` resolves badly.
//! `P` is therefore tabulated over `s = sin(beta / 2) = sqrt((1 - cos beta) / 2)`, nearly uniform
//! in `beta`, and only up to the angle `beta_max` past which the density is negligible (zero).

use std::f64::consts::{FRAC_PI_2, PI};

use rayon::prelude::*;

use crate::paint::Orientation;

/// A Gaussian density is cut at this many standard deviations (`exp(-40.5)` ~ 3e-18 of the peak).
const GAUSS_CUT: f64 = 9.0;

/// Quadrature intervals (Simpson) over `beta` for the normalisation and `<sigma>`.
const QUAD: usize = 2048;

/// How `P(beta)` is evaluated in the per-cell hot path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Evaluation {
    /// Linear interpolation in a table of the given number of intervals (the fast default).
    Table(usize),
    /// The defining formula (the reference the table is measured against).
    Direct,
}

impl Evaluation {
    /// The table's intervals, as `--table-size` gives them: 0 for the defining formula.
    pub fn intervals(self) -> u32 {
        match self {
            Evaluation::Table(n) => n as u32,
            Evaluation::Direct => 0,
        }
    }
}

/// The density of flake normals, normalised so that `integral_0^1 P d(cos beta) = 1`.
#[derive(Debug, Clone)]
pub struct FlakeTables {
    orientation: Orientation,
    /// Normalisation: the raw density divided by this integrates to 1 over `cos(beta)`.
    norm: f64,
    /// `beta_max`, rad: `P = 0` beyond.
    beta_max: f64,
    /// `sin(beta_max / 2)`.
    s_max: f64,
    /// Table intervals per unit of `s`.
    p_scale: f64,
    evaluation: Evaluation,
    /// `P` at `s = s_max * i / (len - 1)`.
    p: Vec<f64>,
    /// `<sigma>` at `cos(theta_p) = i / (len - 1)`; below `sigma_from`, copies of that entry.
    sigma: Vec<f64>,
    /// The first entry of `sigma` integrated: the binder's refraction keeps every ray inside
    /// above it, so none reads the entries before.
    sigma_from: usize,
    /// Nodes `(s, P)` of the piecewise-linear `P` in increasing `s`, with `P` replaced by its
    /// maximum over this and all later nodes: with `P` at `s0` it bounds `P` over `s >= s0`.
    /// Empty for a direct Gaussian, which decreases monotonically.
    suffix_max: Vec<(f64, f64)>,
    /// The same nodes with their own `P`: the knots of the piecewise-linear `P` over `s`.
    knots: Vec<(f64, f64)>,
    /// The largest `P` of the knots `i..i + 2^k` at `[k][i]`: the largest over any run of knots
    /// from two of them (a sparse table), where a table's bounds over normals took a hundred.
    knot_max: Vec<Vec<f64>>,
    feature: Feature,
}

/// The finest angular feature of a density of flake normals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Feature {
    /// A Gaussian of this `sigma`, rad: its curvature is known everywhere.
    Gaussian(f64),
    /// A table whose narrowest interval over which the density changes is this wide, rad:
    /// nothing narrower can hide in it.
    Table(f64),
}

impl FlakeTables {
    /// Builds the tables. `sigma_entries` intervals are used for `<sigma>` whatever `evaluation` says:
    /// it is smooth, and its own error is measured separately.
    pub fn new(orientation: &Orientation, evaluation: Evaluation, sigma_entries: usize) -> Self {
        Self::reaching(orientation, evaluation, sigma_entries, 0.0)
    }

    /// [`FlakeTables::new`] for a binder whose refracted rays keep `cos theta_p >= lowest_cos`
    /// (`sqrt(1 - 1 / eta²)` for an index `eta > 1`): `<sigma>` is integrated from two entries
    /// below it. Each entry is a quadrature of 2049 nodes, and a binder of index 1.5 reaches
    /// only the last quarter of them.
    pub fn reaching(orientation: &Orientation, evaluation: Evaluation, sigma_entries: usize, lowest_cos: f64) -> Self {
        let beta_max = match orientation {
            Orientation::Gaussian { sigma_rad } => (GAUSS_CUT * sigma_rad).min(FRAC_PI_2),
            Orientation::Table { beta_rad, .. } => *beta_rad.last().unwrap_or(&FRAC_PI_2),
        };
        let mut t = FlakeTables {
            orientation: orientation.clone(),
            norm: 1.0,
            beta_max,
            s_max: (beta_max / 2.0).sin(),
            p_scale: match evaluation {
                Evaluation::Table(n) => n as f64 / (beta_max / 2.0).sin(),
                Evaluation::Direct => 0.0,
            },
            evaluation,
            p: Vec::new(),
            sigma: Vec::new(),
            sigma_from: 0,
            suffix_max: Vec::new(),
            knots: Vec::new(),
            knot_max: Vec::new(),
            feature: match orientation {
                Orientation::Gaussian { sigma_rad } => Feature::Gaussian(*sigma_rad),
                Orientation::Table { beta_rad, density } => Feature::Table(
                    beta_rad
                        .windows(2)
                        .zip(density.windows(2))
                        .filter(|(_, d)| d[0] != d[1])
                        .map(|(b, _)| b[1] - b[0])
                        .fold(beta_max, f64::min),
                ),
            },
        };
        t.norm = simpson(0.0, beta_max, QUAD, |b| t.raw(b) * b.sin());
        if let Evaluation::Table(n) = evaluation {
            t.p = (0..=n)
                .map(|i| {
                    let s = t.s_max * i as f64 / n as f64;
                    t.raw(2.0 * s.asin()) / t.norm
                })
                .collect();
        }
        let mut nodes: Vec<(f64, f64)> = match (evaluation, orientation) {
            (Evaluation::Table(n), _) => {
                t.p.iter().enumerate().map(|(i, &p)| (t.s_max * i as f64 / n as f64, p)).collect()
            }
            (Evaluation::Direct, Orientation::Table { beta_rad, density }) => {
                beta_rad.iter().zip(density).map(|(b, d)| ((b / 2.0).sin(), d / t.norm)).collect()
            }
            (Evaluation::Direct, Orientation::Gaussian { .. }) => Vec::new(),
        };
        t.knots = nodes.clone();
        let mut level: Vec<f64> = nodes.iter().map(|&(_, p)| p).collect();
        let mut width = 1;
        while !level.is_empty() {
            let next = (0..level.len().saturating_sub(width)).map(|i| level[i].max(level[i + width])).collect();
            t.knot_max.push(std::mem::replace(&mut level, next));
            width *= 2;
        }
        for i in (0..nodes.len().saturating_sub(1)).rev() {
            nodes[i].1 = nodes[i].1.max(nodes[i + 1].1);
        }
        t.suffix_max = nodes;
        // The quadrature's nodes serve every entry: each node's angle and density once, not once
        // per entry (the same numbers, so the same sums). The entries are summed in parallel,
        // each on one thread, so the same on any: the tables are built while the mesh loads and
        // unwraps, and a small mesh waits for them.
        let nodes = t.sigma_nodes();
        // Two entries of margin: a ray's cosine may round below the bound, and `lerp` reads the
        // entry below the one it falls in.
        let from = ((lowest_cos.clamp(0.0, 1.0) * sigma_entries as f64) as usize).saturating_sub(2).min(sigma_entries);
        let integrated: Vec<f64> = (from..=sigma_entries)
            .into_par_iter()
            .map(|i| t.sigma_over(&nodes, i as f64 / sigma_entries as f64))
            .collect();
        t.sigma = std::iter::repeat_n(integrated[0], from).chain(integrated).collect();
        t.sigma_from = from;
        t
    }

    /// The unnormalised density at polar angle `beta` (rad).
    fn raw(&self, beta: f64) -> f64 {
        if beta > self.beta_max {
            return 0.0;
        }
        match &self.orientation {
            Orientation::Gaussian { sigma_rad } => (-0.5 * (beta / sigma_rad).powi(2)).exp(),
            Orientation::Table { beta_rad, density } => {
                let i = beta_rad.partition_point(|&b| b <= beta).clamp(1, beta_rad.len() - 1);
                let (b0, b1) = (beta_rad[i - 1], beta_rad[i]);
                let w = ((beta - b0) / (b1 - b0)).clamp(0.0, 1.0);
                density[i - 1] + w * (density[i] - density[i - 1])
            }
        }
    }

    /// `P(beta)` by its definition, from `cos(beta)`.
    pub fn p_direct(&self, cos_beta: f64) -> f64 {
        let s = ((1.0 - cos_beta) * 0.5).max(0.0).sqrt();
        self.raw(2.0 * s.min(1.0).asin()) / self.norm
    }

    /// `P(beta)`, density over `cos(beta)`, as the model evaluates it.
    #[inline]
    pub fn p(&self, cos_beta: f64) -> f64 {
        self.p_at(((1.0 - cos_beta) * 0.5).max(0.0).sqrt())
    }

    /// An upper bound of `P` (as [`FlakeTables::p`] evaluates it) over all flake normals with
    /// `sin(beta / 2) >= s0`.
    pub fn p_bound(&self, s0: f64) -> f64 {
        if s0 >= self.s_max {
            return 0.0;
        }
        let at = self.p_at(s0);
        // The first node at or beyond s0; the table's nodes are uniform in s. The ceiling of a
        // value in [0, n) by truncation: the library's `ceil` is a call on baseline x86-64, and
        // coherent flakes bound a grid cell's `P` with this for every grid cell they plan.
        let i = match self.evaluation {
            Evaluation::Table(n) => {
                let x = s0 / self.s_max * n as f64;
                let t = x as usize;
                t + usize::from((t as f64) < x)
            }
            Evaluation::Direct => self.suffix_max.partition_point(|&(s, _)| s < s0),
        };
        self.suffix_max.get(i).map_or(at, |&(_, m)| m.max(at))
    }

    /// An upper bound of `P` (as [`FlakeTables::p`] evaluates it) over all flake normals with
    /// `sin(beta / 2)` in `[s_lo, s_hi]`: `P` is piecewise linear in `s` between its knots (or a
    /// Gaussian, which decreases), so its largest value there is at an end or at a knot.
    pub fn p_bound_between(&self, s_lo: f64, s_hi: f64) -> f64 {
        if self.knots.is_empty() {
            return self.p_bound(s_lo);
        }
        let ends = self.p_at(s_lo).max(self.p_at(s_hi));
        // The knots in the range (they increase in `s`): the largest of two overlapping runs of
        // a power of two that cover it.
        let from = self.knots.partition_point(|&(s, _)| s < s_lo);
        let n = self.knots[from..].partition_point(|&(s, _)| s <= s_hi);
        if n == 0 {
            return ends;
        }
        let k = n.ilog2() as usize;
        let level = &self.knot_max[k];
        ends.max(level[from]).max(level[from + n - (1 << k)])
    }

    /// How far the linear interpolation of `ln P` across `[beta_lo, beta_hi]` (rad) can miss it,
    /// in units of `ln`: its kinks (the jump of the slope of `ln P` at a node, `J w / 4`) and
    /// its curvature between them (`kappa w² / 8`). For a Gaussian `w² / (8 sigma²)`, which the
    /// table over normals states as its error; infinite across a zero of `P`.
    pub fn ln_roughness(&self, beta_lo: f64, beta_hi: f64) -> f64 {
        let w = beta_hi - beta_lo;
        let (beta_rad, density) = match &self.orientation {
            Orientation::Gaussian { sigma_rad } => return w * w / (8.0 * sigma_rad * sigma_rad),
            Orientation::Table { beta_rad, density } => (beta_rad, density),
        };
        let slope = |i: usize| (density[i + 1] - density[i]) / (beta_rad[i + 1] - beta_rad[i]);
        let (mut kinks, mut kappa) = (0.0f64, 0.0f64);
        let first = beta_rad.partition_point(|&b| b <= beta_lo).saturating_sub(1);
        for i in first..beta_rad.len() - 1 {
            if beta_rad[i] > beta_hi {
                break;
            }
            let (s, low) = (slope(i), density[i].min(density[i + 1]));
            // ln of a linear segment bends as (slope / density)²; a segment at zero has no log.
            kappa = kappa.max(if s == 0.0 && low > 0.0 { 0.0 } else { (s / low).powi(2) });
            if i > first && beta_rad[i] > beta_lo {
                let jump = (s - slope(i - 1)).abs();
                kinks += if jump == 0.0 { 0.0 } else { jump / density[i] };
            }
        }
        // Past the last node P is zero.
        if beta_hi > self.beta_max && density.last().is_some_and(|&d| d > 0.0) {
            return f64::INFINITY;
        }
        kinks * w / 4.0 + kappa * w * w / 8.0
    }

    /// `P` at `s = sin(beta / 2)`, as [`FlakeTables::p`] evaluates it.
    #[inline]
    fn p_at(&self, s: f64) -> f64 {
        match self.evaluation {
            Evaluation::Table(_) if s < self.s_max => lerp(&self.p, s * self.p_scale),
            Evaluation::Table(_) => 0.0,
            Evaluation::Direct => self.raw(2.0 * s.min(1.0).asin()) / self.norm,
        }
    }

    /// `<sigma>(theta_p)`, the mean projected area of a unit flake seen along a ray at polar angle
    /// `theta_p` from the paint normal, from `cos(theta_p)` (interpolated).
    #[inline]
    pub fn sigma(&self, cos_theta_p: f64) -> f64 {
        lerp(&self.sigma, cos_theta_p.clamp(0.0, 1.0) * (self.sigma.len() - 1) as f64)
    }

    /// `<sigma>` by quadrature over the flake normals.
    pub fn sigma_direct(&self, cos_theta: f64) -> f64 {
        self.sigma_over(&self.sigma_nodes(), cos_theta)
    }

    /// The nodes of `<sigma>`'s quadrature over `beta`, as [`simpson`] places them:
    /// `(unnormalised density times sin beta, sin beta, cos beta)`.
    fn sigma_nodes(&self) -> Vec<(f64, f64, f64)> {
        let h = self.beta_max / QUAD as f64;
        (0..=QUAD)
            .map(|i| {
                let b = if i == QUAD { self.beta_max } else { h * i as f64 };
                let (sb, cb) = b.sin_cos();
                (self.raw(b) * sb, sb, cb)
            })
            .collect()
    }

    /// `<sigma>` at `cos theta` by Simpson's rule on `nodes` ([`FlakeTables::sigma_nodes`]).
    fn sigma_over(&self, nodes: &[(f64, f64, f64)], cos_theta: f64) -> f64 {
        let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
        let f = |&(g, sb, cb): &(f64, f64, f64)| g * azimuthal_mean_abs(cb * cos_theta, sb * sin_theta);
        let mut sum = f(&nodes[0]) + f(&nodes[QUAD]);
        for (i, node) in nodes.iter().enumerate().take(QUAD).skip(1) {
            sum += f(node) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        sum * (self.beta_max / QUAD as f64) / 3.0 / self.norm
    }

    /// The largest polar angle of a flake normal that has non-zero density, rad.
    pub fn beta_max(&self) -> f64 {
        self.beta_max
    }

    /// The finest feature of the density, which sets where eq. (4)'s small-light limit holds
    /// (`docs/MODEL.md` section 10).
    pub fn feature(&self) -> Feature {
        self.feature
    }

    /// Width of the density of flake normals, rad: `sigma` for a Gaussian, the root mean square
    /// of `beta` for a table. Interpolation steps over normals are set in units of it.
    pub fn width(&self) -> f64 {
        match self.orientation {
            Orientation::Gaussian { sigma_rad } => sigma_rad,
            Orientation::Table { .. } => {
                let moment = |k: i32| simpson(0.0, self.beta_max, QUAD, |b| b.powi(k) * self.raw(b) * b.sin());
                (moment(2) / moment(0)).sqrt()
            }
        }
    }
}

/// Linear interpolation in `table` at fractional index `x >= 0`.
#[inline]
fn lerp(table: &[f64], x: f64) -> f64 {
    let last = table.len() - 1;
    // Tables hold at most 2^24 + 1 entries: the 32-bit conversion is exact, and cheaper than
    // the 64-bit unsigned one (`max` keeps a negative index at 0, as that one did).
    let i = (x.max(0.0) as i32 as usize).min(last - 1);
    let w = (x - i as f64).min(1.0);
    table[i] + w * (table[i + 1] - table[i])
}

/// Mean over the azimuth `phi` of `|a + b cos(phi)|`, for `a, b >= 0`.
fn azimuthal_mean_abs(a: f64, b: f64) -> f64 {
    if a >= b {
        return a;
    }
    // Where a + b cos(phi) changes sign: the negative part is counted twice with the opposite sign.
    let phi0 = (-a / b).acos();
    a * (2.0 * phi0 / PI - 1.0) + 2.0 / PI * b * phi0.sin()
}

/// Composite Simpson rule with `n` (even) intervals.
pub(crate) fn simpson(a: f64, b: f64, n: usize, f: impl Fn(f64) -> f64) -> f64 {
    let h = (b - a) / n as f64;
    let mut sum = f(a) + f(b);
    for i in 1..n {
        sum += f(a + h * i as f64) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    sum * h / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gauss(deg: f64) -> Orientation {
        Orientation::Gaussian { sigma_rad: deg.to_radians() }
    }

    #[test]
    fn density_is_normalised_over_cos_beta() {
        for deg in [0.1, 1.0, 10.0, 60.0] {
            let t = FlakeTables::new(&gauss(deg), Evaluation::Table(1024), 64);
            // Integrate the interpolated table over cos(beta) on a grid independent of the table's.
            let total = simpson(0.0, t.beta_max(), 100_000, |b| t.p(b.cos()) * b.sin());
            assert!((total - 1.0).abs() < 1e-4, "sigma {deg} deg: integral {total}");
        }
    }

    #[test]
    fn table_matches_direct_evaluation() {
        for deg in [0.1, 5.0, 30.0] {
            let t = FlakeTables::new(&gauss(deg), Evaluation::Table(4096), 64);
            let peak = t.p_direct(1.0);
            for i in 0..2000 {
                let c = (t.beta_max() * i as f64 / 2000.0).cos();
                let err = (t.p(c) - t.p_direct(c)).abs() / peak;
                assert!(err < 1e-5, "sigma {deg}: cos {c}: {} vs {}", t.p(c), t.p_direct(c));
            }
        }
    }

    #[test]
    fn narrow_gaussian_approaches_its_small_angle_form() {
        // For small sigma, P(beta) ~ exp(-beta^2 / 2 sigma^2) / sigma^2 (the integral of
        // beta exp(-beta^2 / 2 sigma^2) d beta is sigma^2).
        let s = 0.2f64.to_radians();
        let t = FlakeTables::new(&gauss(0.2), Evaluation::Direct, 16);
        assert!((t.p_direct(1.0) * s * s - 1.0).abs() < 1e-4);
    }

    #[test]
    fn bound_holds_beyond_every_point() {
        let bumpy = Orientation::Table {
            beta_rad: [0.0f64, 4.0, 9.0, 15.0, 30.0].map(f64::to_radians).to_vec(),
            density: vec![0.5, 1.0, 0.2, 0.6, 0.0],
        };
        for o in [gauss(7.0), bumpy] {
            for e in [Evaluation::Table(64), Evaluation::Direct] {
                let t = FlakeTables::new(&o, e, 16);
                for i in 0..400 {
                    let s0 = 0.3 * i as f64 / 400.0;
                    let bound = t.p_bound(s0);
                    for j in 0..200 {
                        let s = s0 + (0.3 - s0) * j as f64 / 200.0;
                        assert!(t.p(1.0 - 2.0 * s * s) <= bound * (1.0 + 1e-12), "{o:?} {e:?} s0 {s0} s {s}");
                    }
                }
            }
        }
    }

    #[test]
    fn parallel_flakes_project_as_cos_theta() {
        let t = FlakeTables::new(&gauss(0.05), Evaluation::Direct, 256);
        for c in [0.05, 0.3, 0.7, 1.0] {
            assert!((t.sigma(c) - c).abs() < 2e-3, "cos {c}: {}", t.sigma(c));
        }
    }

    #[test]
    fn isotropic_flakes_project_as_one_half() {
        // A uniform density over cos(beta) is isotropic over the hemisphere: the mean of |n . d|
        // over the hemisphere is 1/2 for every direction d.
        let o = Orientation::Table { beta_rad: vec![0.0, FRAC_PI_2], density: vec![1.0, 1.0] };
        let t = FlakeTables::new(&o, Evaluation::Direct, 32);
        for c in [0.0, 0.4, 1.0] {
            assert!((t.sigma_direct(c) - 0.5).abs() < 1e-6, "cos {c}: {}", t.sigma_direct(c));
        }
        assert!((t.p(0.3) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn azimuthal_mean_matches_quadrature() {
        for (a, b) in [(0.0, 1.0), (0.3, 0.9), (0.5, 0.5), (0.8, 0.2)] {
            let q = simpson(0.0, 2.0 * PI, 20_000, |p: f64| (a + b * p.cos()).abs()) / (2.0 * PI);
            assert!((azimuthal_mean_abs(a, b) - q).abs() < 1e-6, "a {a} b {b}");
        }
    }

    /// `p_bound_between` is at least `P` at every point of its range, for a Gaussian and for a
    /// ring table, evaluated directly and by the table, and no larger than `P`'s largest value.
    #[test]
    fn p_bound_between_bounds_p_over_its_range() {
        let ring = Orientation::Table {
            beta_rad: [0.0, 4.75, 5.0, 5.25, 30.0].map(f64::to_radians).to_vec(),
            density: vec![0.02, 0.02, 1.0, 0.02, 0.02],
        };
        for o in [gauss(13.0), ring] {
            for evaluation in [Evaluation::Table(1024), Evaluation::Direct] {
                let t = FlakeTables::new(&o, evaluation, 64);
                // P is largest at a knot (or at 0 for a Gaussian).
                let peak = t.knots.iter().map(|&(s, _)| t.p_at(s)).fold(t.p_at(0.0), f64::max);
                for k in 0..200 {
                    let lo = t.s_max * (k as f64 * 0.618_033_988_75).fract();
                    let hi = (lo + 0.05 * t.s_max * (k % 7) as f64 / 7.0).min(1.0);
                    let bound = t.p_bound_between(lo, hi);
                    assert!(bound <= peak * (1.0 + 1e-12), "{o:?}: bound {bound} above the peak {peak}");
                    for j in 0..=100 {
                        let s = lo + (hi - lo) * j as f64 / 100.0;
                        assert!(t.p_at(s) <= bound, "{o:?} {evaluation:?}: P({s}) = {} above {bound}", t.p_at(s));
                    }
                }
            }
        }
    }

    /// A model's `<sigma>` integrated only from its binder's critical angle gives every cell the
    /// same bits as the whole table: for paints of index above 1 (and 1.02, whose bound is near
    /// zero), cells anywhere on the hemisphere, grazing light and view included, and lights
    /// from the sun's size to 20 degrees (the disc integral, and the coherent exact disc).
    #[test]
    fn the_sigma_entries_that_refraction_cannot_reach_are_never_read() {
        use crate::sparkle::{CellGeometry, Model, Settings};
        use glam::DVec3;
        let mut uniform = crate::sparkle::random::key_uniforms(0x6a09_e667_f3bc_c909);
        let direction = |grazing: bool, u: &mut dyn FnMut() -> f64| {
            let t = if grazing { (80.0 + 9.99 * u()).to_radians() } else { (89.99 * u()).to_radians() };
            let p = std::f64::consts::TAU * u();
            DVec3::new(t.sin() * p.cos(), t.sin() * p.sin(), t.cos())
        };
        for (name, ior) in [("silver", None), ("pearl", None), ("gold", Some(1.02)), ("fine-silver", Some(2.4))] {
            let mut paint = crate::paint::preset(name).unwrap();
            paint.ior = ior.unwrap_or(paint.ior);
            let model = Model::new(&paint, Settings::default()).unwrap();
            assert!(model.tables.sigma_from > 0, "{name}: index {} reaches every entry", paint.ior);
            let mut whole = model.clone();
            whole.tables =
                FlakeTables::new(&paint.orientation, Settings::default().p_evaluation, Settings::default().sigma_table);
            let (mut cells, mut discs) = (0, 0);
            for i in 0..20_000 {
                let normal = direction(false, &mut uniform);
                let (to_light, to_view) = (direction(i % 3 == 0, &mut uniform), direction(i % 5 == 0, &mut uniform));
                let light_radius = (0.267 + 20.0 * uniform().powi(3)).to_radians();
                let g = CellGeometry { normal, to_light, to_view, light_radius, area_m2: 1e-6, double_sided: true };
                let (a, b) = (model.coherent_cell(&g), whole.coherent_cell(&g));
                assert_eq!(format!("{a:?}"), format!("{b:?}"), "{name}: {g:?}");
                cells += usize::from(a.is_some());
                discs += usize::from(a.is_some_and(|(c, _)| c.finite_light));
            }
            assert!(cells > 2000 && discs > 200, "{name}: only {cells} cells, {discs} over the disc");
        }
    }

    /// The sparse table's maximum is the largest `P` of the knots in the range, bit for bit as
    /// a fold over them gives it: over ranges of every length from none to all the knots.
    #[test]
    fn p_bound_between_takes_the_largest_knot_in_its_range() {
        let ring = Orientation::Table {
            beta_rad: [0.0, 4.75, 5.0, 5.25, 30.0].map(f64::to_radians).to_vec(),
            density: vec![0.02, 0.02, 1.0, 0.02, 0.02],
        };
        for (o, evaluation) in
            [(gauss(13.0), Evaluation::Table(1024)), (gauss(4.0), Evaluation::Table(300)), (ring, Evaluation::Direct)]
        {
            let t = FlakeTables::new(&o, evaluation, 64);
            let n = t.knots.len();
            for k in 0..3000 {
                let a = (k * 7919) % (n + 1);
                let b = (a + (k * 104_729) % (n + 2 - a)).min(n);
                // Ends between knots, on them, and outside them.
                let at = |i: usize, f: f64| if i < n { t.knots[i].0 + f * 1e-9 } else { t.s_max + 1e-9 };
                let (lo, hi) = (at(a, (k % 3) as f64 - 1.0), at(b.max(a), (k % 5) as f64 - 2.0));
                let folded = t.knots.iter().filter(|&&(s, _)| lo <= s && s <= hi).map(|&(_, p)| p);
                let want = folded.fold(t.p_at(lo).max(t.p_at(hi)), f64::max);
                assert_eq!(t.p_bound_between(lo, hi).to_bits(), want.to_bits(), "{o:?}: [{lo}, {hi}]");
            }
        }
    }

    /// A Gaussian's roughness is `w² / (8 sigma²)`; a table's counts its kinks, and is infinite
    /// across a zero of the density.
    #[test]
    fn ln_roughness_sees_kinks_and_zeros() {
        let g = FlakeTables::new(&gauss(10.0), Evaluation::Table(1024), 64);
        let sigma = 10f64.to_radians();
        assert!((g.ln_roughness(0.1, 0.2) - 0.01 / (8.0 * sigma * sigma)).abs() < 1e-12);
        let deg = |d: &[f64]| d.iter().map(|x| x.to_radians()).collect::<Vec<_>>();
        let flat_then_ring =
            Orientation::Table { beta_rad: deg(&[0.0, 4.0, 5.0, 6.0, 30.0]), density: vec![0.5, 0.5, 1.0, 0.5, 0.0] };
        let t = FlakeTables::new(&flat_then_ring, Evaluation::Table(1024), 64);
        let r = |a: f64, b: f64| t.ln_roughness(a.to_radians(), b.to_radians());
        assert_eq!(r(1.0, 3.0), 0.0, "a flat segment is smooth");
        assert!(r(3.5, 4.5) > 0.0 && r(3.5, 4.5).is_finite(), "the kink at 4 degrees");
        assert!(r(3.5, 4.5) > r(3.8, 4.2), "wider ranges are rougher");
        assert_eq!(r(20.0, 25.0), f64::INFINITY, "the density falls to zero at 30 degrees");
    }
}
