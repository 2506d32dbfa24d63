//! Cubature rules of the unit disc and of `[0, 1]`, for the integrals over a light's disc
//! (`docs/MODEL.md` section 10): Gauss-Legendre, polar products, Radon's degree-5 rule, and the
//! chords of a disc that the horizon cuts.

use std::f64::consts::PI;

/// Radial Gauss-Legendre orders of the polar rules where `P` varies over the disc's image (orders
/// 1 to 3 of the disc integral); the azimuthal rule has twice as many points.
const ORDERS: [usize; 3] = [12, 24, 48];

/// A Gauss-Legendre rule on `[0, 1]`, and the polar rule's azimuths to go with it.
#[derive(Debug, Clone)]
pub(super) struct Rule {
    pub(super) nodes: Vec<f64>,
    /// Summing to 1.
    pub(super) weights: Vec<f64>,
    /// `(sin, cos)` of twice as many azimuths as nodes, at the midpoints of equal arcs: the
    /// same for every cell, so computed once.
    pub(super) azimuths: Vec<(f64, f64)>,
}

impl Rule {
    pub(super) fn new(n: usize) -> Self {
        let (nodes, weights) = gauss_legendre(n);
        let d_phi = 2.0 * PI / (2 * n) as f64;
        let azimuths = (0..2 * n).map(|j| (d_phi * (j as f64 + 0.5)).sin_cos()).collect();
        Rule { nodes, weights, azimuths }
    }
}

/// A cubature rule on the light disc, in the unit disc of an equal-area map: the squared radius
/// of a point is its `(1 - cos rho) / (1 - cos Delta)`, so that the solid angle is the map's area
/// and a rule exact for polynomials of degree `d` in the unit disc is exact to degree `d` on the
/// cap (the map is analytic).
#[derive(Debug, Clone)]
pub(super) struct DiscRule {
    /// `(r², sin phi, cos phi, weight)`, the weights summing to 1.
    pub(super) points: Vec<(f64, f64, f64, f64)>,
}

impl DiscRule {
    /// Gauss-Legendre in `r²` times twice as many azimuths: `n` nodes make it exact to degree
    /// `2 n - 1`, `m` azimuths (`2 n` unless given) to degree `m - 1`.
    fn polar(n: usize, m: Option<usize>) -> Self {
        let (nodes, weights) = gauss_legendre(n);
        let m = m.unwrap_or(2 * n);
        let d_phi = 2.0 * PI / m as f64;
        let azimuths: Vec<(f64, f64)> = (0..m).map(|j| (d_phi * (j as f64 + 0.5)).sin_cos()).collect();
        let points = nodes
            .iter()
            .zip(&weights)
            .flat_map(|(&u, &w)| azimuths.iter().map(move |&(sp, cp)| (u, sp, cp, w / m as f64)))
            .collect();
        DiscRule { points }
    }

    /// Radon's rule of degree 5 in 7 points: the centre, and six points at `r² = 2/3`.
    fn radon() -> Self {
        let ring = (0..6).map(|k| {
            let (sp, cp) = (PI / 3.0 * k as f64).sin_cos();
            (2.0 / 3.0, sp, cp, 1.0 / 8.0)
        });
        DiscRule { points: std::iter::once((0.0, 0.0, 1.0, 0.25)).chain(ring).collect() }
    }
}

/// The quadrature rules of the light disc.
#[derive(Debug, Clone)]
pub(super) struct DiscRules {
    /// Polar rules, one per entry of [`ORDERS`].
    pub(super) polar: Vec<DiscRule>,
    /// Where `P` is smooth over the image: degree 7 in 16 points, and degree 5 in 7 where the
    /// disc is also small against its elevation.
    pub(super) smooth: (DiscRule, DiscRule),
    /// Across and along the chords of a disc that the horizon cuts.
    pub(super) chords: (Rule, Rule),
    /// The polar rule over the flake normals that mirror the disc.
    pub(super) flake_normals: Rule,
}

impl DiscRules {
    pub(super) fn new() -> Self {
        DiscRules {
            polar: ORDERS.iter().map(|&n| DiscRule::polar(n, None)).collect(),
            smooth: (DiscRule::polar(2, Some(8)), DiscRule::radon()),
            chords: (Rule::new(8), Rule::new(4)),
            flake_normals: Rule::new(24),
        }
    }
}

/// The Gauss-Legendre rule of order `n` on `[0, 1]`, by Newton's iteration on the Legendre
/// polynomial from the usual first guesses.
fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let (mut nodes, mut weights) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for i in 0..n {
        let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 0.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let k = k as f64;
                (p0, p1) = (p1, ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k);
            }
            dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-15 {
                break;
            }
        }
        nodes.push(0.5 * (1.0 - x));
        weights.push(1.0 / ((1.0 - x * x) * dp * dp));
    }
    (nodes, weights)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        for n in [6, 12, 24] {
            let Rule { nodes, weights, .. } = Rule::new(n);
            assert!((weights.iter().sum::<f64>() - 1.0).abs() < 1e-13, "order {n}");
            for k in 0..2 * n {
                let q: f64 = nodes.iter().zip(&weights).map(|(x, w)| w * x.powi(k as i32)).sum();
                assert!((q - 1.0 / (k as f64 + 1.0)).abs() < 1e-12, "order {n}, x^{k}: {q}");
            }
        }
    }

    /// Each disc rule integrates every monomial `x^a y^b` of the unit disc up to its degree
    /// exactly, and not the next degree: the degree its error goes by.
    #[test]
    fn the_disc_rules_have_their_degrees() {
        let rules = DiscRules::new();
        let mut cases: Vec<(&DiscRule, i32)> = vec![(&rules.smooth.0, 7), (&rules.smooth.1, 5)];
        cases.extend(rules.polar.iter().zip(ORDERS).map(|(rule, n)| (rule, 2 * n as i32 - 1)));
        for (rule, degree) in cases {
            let sum = |f: &dyn Fn(f64, f64) -> f64| -> f64 {
                rule.points.iter().map(|&(u, sp, cp, w)| w * f(u.sqrt() * cp, u.sqrt() * sp)).sum()
            };
            for d in 0..=degree {
                for a in 0..=d {
                    let b = d - a;
                    // The disc's mean of x^a y^b: the radial integral times a midpoint rule in
                    // azimuth, exact for these frequencies.
                    let azimuth = (0..256)
                        .map(|j| (2.0 * PI * (j as f64 + 0.5) / 256.0).sin_cos())
                        .map(|(s, c)| c.powi(a) * s.powi(b));
                    let mean = 2.0 / (d as f64 + 2.0) * azimuth.sum::<f64>() / 256.0;
                    let q = sum(&|x, y| x.powi(a) * y.powi(b));
                    assert!((q - mean).abs() < 1e-12, "{} points, x^{a} y^{b}: {q} against {mean}", rule.points.len());
                }
            }
            // The next degree: r^d cos(d phi), of mean 0, and r^d, of mean 2 / (d + 2), as the
            // highest azimuthal frequency and the highest radial power.
            let d = degree + 1;
            let harmonic = sum(&|x, y| ((d as f64) * y.atan2(x)).cos() * x.hypot(y).powi(d));
            let radial = sum(&|x, y| x.hypot(y).powi(d)) - 2.0 / (d as f64 + 2.0);
            assert!(
                harmonic.abs().max(if d % 2 == 0 { radial.abs() } else { 0.0 }) > 1e-6,
                "{} points: exact beyond degree {degree}",
                rule.points.len()
            );
        }
    }
}
