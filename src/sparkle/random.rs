//! Random streams that do not depend on evaluation order, and the deviates the model draws.
//!
//! Every cell owns a generator seeded from `(seed, layer, cell)` through SplitMix64 finalisers, so
//! a cell gives the same sparkles whichever thread evaluates it, in whatever order (the pbrt-v4
//! policy of hashing the pixel, not counting samples).

use rand_core::{RngCore, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// The SplitMix64 output function: a bijective 64-bit mix with full avalanche.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Key of one random stream: a hash of the bake seed, a stream tag (layer or flake-normal
/// cell) and the cell index. Nested mixing keeps `(a, b)` and `(b, a)` apart.
#[inline]
pub fn stream_key(seed: u64, tag: u64, cell: u64) -> u64 {
    pixel_key(layer_key(seed, tag), cell)
}

/// The keys of a bake's streams go seed → layer key → pixel key: the part of a stream key
/// shared by every texel of one layer (or of one flake-normal grid cell, in coherent mode), made
/// once per layer, so that `stream_key(seed, layer, pixel) == pixel_key(layer_key(seed, layer), pixel)`.
#[inline]
pub fn layer_key(seed: u64, layer: u64) -> u64 {
    layer_key_hashed(mix64(seed), layer)
}

/// The key of texel `pixel`'s stream under a [`layer_key`].
#[inline]
pub fn pixel_key(layer_key: u64, pixel: u64) -> u64 {
    mix64(layer_key ^ pixel)
}

/// [`layer_key`] (or a coherent grid cell's key, with its tag) given the seed's hash
/// `mix64(seed)`.
#[inline]
pub(crate) fn layer_key_hashed(seed_hash: u64, tag: u64) -> u64 {
    mix64(seed_hash ^ tag)
}

/// The generator of one cell.
pub struct CellRng(Xoshiro256PlusPlus);

impl CellRng {
    #[inline]
    pub fn new(seed: u64, layer: u64, cell: u64) -> Self {
        Self::from_key(stream_key(seed, layer, cell))
    }

    /// The generator of a stream key from [`stream_key`].
    #[inline]
    pub fn from_key(key: u64) -> Self {
        CellRng(Xoshiro256PlusPlus::seed_from_u64(key))
    }

    /// Uniform deviate in [0, 1) with 53 random bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal deviate (Box-Muller; one of the pair is enough at the rate sparkles occur).
    #[inline]
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]: the logarithm stays finite
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Normal deviate of mean `mean > 0` and deviation `sd`, truncated to values > 0.
    /// Acceptance is at least one half since the mean is positive, so 64 rejections in a row have
    /// probability below 1e-19; the mean is returned then rather than looping forever.
    #[inline]
    pub fn positive_normal(&mut self, mean: f64, sd: f64) -> f64 {
        if sd == 0.0 {
            return mean;
        }
        for _ in 0..64 {
            let s = mean + sd * self.normal();
            if s > 0.0 {
                return s;
            }
        }
        mean
    }

    /// Poisson deviate of mean `lambda >= 0`: inversion below 10, Hörmann's PTRS above.
    pub fn poisson(&mut self, lambda: f64) -> u64 {
        // The rejection loop below never ends on NaN or infinity; callers never pass them.
        if !(lambda.is_finite() && lambda > 0.0) {
            debug_assert!(lambda == 0.0, "poisson mean {lambda}");
            return 0;
        }
        if lambda < POISSON_INVERSION_BELOW {
            return poisson_inversion(lambda, self.uniform());
        }
        // W. Hörmann, "The transformed rejection method for generating Poisson random variables",
        // Insurance: Mathematics and Economics 12 (1993), algorithm PTRS.
        let slam = lambda.sqrt();
        let loglam = lambda.ln();
        let b = 0.931 + 2.53 * slam;
        let a = -0.059 + 0.02483 * b;
        let inv_alpha = 1.1239 + 1.1328 / (b - 3.4);
        let vr = 0.9277 - 3.6224 / (b - 2.0);
        loop {
            let u = self.uniform() - 0.5;
            let v = self.uniform();
            let us = 0.5 - u.abs();
            let k = ((2.0 * a / us + b) * u + lambda + 0.43).floor();
            if us >= 0.07 && v <= vr {
                return k as u64;
            }
            if k < 0.0 || (us < 0.013 && v > us) {
                continue;
            }
            if v.ln() + inv_alpha.ln() - (a / (us * us) + b).ln() <= -lambda + k * loglam - ln_factorial(k) {
                return k as u64;
            }
        }
    }
}

/// Means below this are drawn by inversion of one uniform.
pub const POISSON_INVERSION_BELOW: f64 = 10.0;

/// The Poisson deviate of mean `lambda` (below [`POISSON_INVERSION_BELOW`]) whose distribution
/// function first exceeds the uniform `u`.
#[inline]
pub fn poisson_inversion(lambda: f64, u: f64) -> u64 {
    // `exp(-lambda) >= 1 - lambda`: most uniforms fall below it and are 0 without the exponential.
    if u < 1.0 - lambda {
        return 0;
    }
    let mut p = (-lambda).exp();
    let mut cdf = p;
    let mut k = 0u64;
    while u >= cdf && k < 200 {
        k += 1;
        p *= lambda / k as f64;
        cdf += p;
    }
    k
}

/// A uniform deviate in [0, 1) that is a pure function of `key`, for decisions that should not
/// pay for seeding a generator (most cells have no flake at all).
#[inline]
pub fn key_uniform(key: u64) -> f64 {
    // Through i64: the 53-bit integer converts exactly either way, and the signed conversion is
    // one instruction on x86-64 where the unsigned one is a branchy sequence (every texel pays it).
    ((mix64(key ^ 0x5851_f42d_4c95_7f2d) >> 11) as i64) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// For randomised tests: uniforms from [`key_uniform`] of the keys after `key`, one a call.
#[cfg(test)]
pub(crate) fn key_uniforms(mut key: u64) -> impl FnMut() -> f64 {
    move || {
        key += 1;
        key_uniform(key)
    }
}

/// `ln(k!)` for integer-valued `k >= 0` (Stirling series past a small table).
pub fn ln_factorial(k: f64) -> f64 {
    const TABLE: [f64; 10] = [
        0.0,
        0.0,
        std::f64::consts::LN_2,
        1.791_759_469_228_055,
        3.178_053_830_347_945_6,
        4.787_491_742_782_046,
        6.579_251_212_010_101,
        8.525_161_361_065_415,
        10.604_602_902_745_25,
        12.801_827_480_081_469,
    ];
    if k < 10.0 {
        return TABLE[k as usize];
    }
    let x = k + 1.0;
    let inv = 1.0 / x;
    let inv2 = inv * inv;
    (x - 0.5) * x.ln() - x
        + 0.5 * (std::f64::consts::TAU).ln()
        + inv * (1.0 / 12.0 - inv2 * (1.0 / 360.0 - inv2 * (1.0 / 1260.0 - inv2 / 1680.0)))
}

/// The standard normal distribution function, `Phi(x)`, to about 1e-15 absolute.
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// Complementary error function: Maclaurin series of erf below 2, Lentz's continued fraction above
/// (relative error near 1e-15 over the whole line).
pub fn erfc(x: f64) -> f64 {
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    if x < 2.0 {
        return 1.0 - erf_small(x);
    }
    if x > 27.0 {
        return 0.0;
    }
    // The continued fraction converges in a few dozen terms for x >= 2 and keeps relative accuracy
    // in the tail, where 1 - erf would cancel.
    let tiny = 1e-300;
    let mut f = x;
    let mut c = x;
    let mut d = 0.0;
    let mut i = 1.0;
    while i < 300.0 {
        let an = i * 0.5;
        d = x + an * d;
        d = if d.abs() < tiny { tiny } else { d };
        c = x + an / c;
        c = if c.abs() < tiny { tiny } else { c };
        d = 1.0 / d;
        let delta = c * d;
        f *= delta;
        if (delta - 1.0).abs() < 1e-16 {
            break;
        }
        i += 1.0;
    }
    (-x * x).exp() / (f * std::f64::consts::PI.sqrt())
}

fn erf_small(x: f64) -> f64 {
    // Maclaurin series; below 2 the terms fall under 1e-17 of the sum within 60 terms.
    let x2 = x * x;
    let mut term = x;
    let mut sum = x;
    for n in 1..60 {
        term *= -x2 / n as f64;
        sum += term / (2 * n + 1) as f64;
    }
    sum * 2.0 / std::f64::consts::PI.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A layer's key made once and a cell's key from it are the cell's stream key, and keys
    /// differ between tags and cells.
    #[test]
    fn layer_and_pixel_keys_compose_to_the_stream_key() {
        for (seed, tag, cell) in [(1u64, 0u64, 0u64), (1, 3, 77), (9, 3, 77), (u64::MAX, 1 << 40, 12345)] {
            // The nesting written out: every stream of every bake is pinned by it.
            assert_eq!(stream_key(seed, tag, cell), mix64(mix64(mix64(seed) ^ tag) ^ cell));
            assert_eq!(pixel_key(layer_key_hashed(mix64(seed), tag), cell), stream_key(seed, tag, cell));
        }
        assert_ne!(stream_key(1, 3, 77), stream_key(1, 77, 3));
    }

    /// The shortcut for the uniforms below `1 - lambda` gives the counts of the full inversion.
    #[test]
    fn poisson_inversion_shortcut_changes_no_count() {
        let full = |lambda: f64, u: f64| {
            let (mut p, mut k) = ((-lambda).exp(), 0u64);
            let mut cdf = p;
            while u >= cdf && k < 200 {
                k += 1;
                p *= lambda / k as f64;
                cdf += p;
            }
            k
        };
        for lambda in [1e-12, 1e-6, 1e-3, 0.05, 0.3, 1.0, 4.0] {
            for i in 0..20_000 {
                let u = key_uniform(i);
                assert_eq!(poisson_inversion(lambda, u), full(lambda, u), "lambda {lambda}, u {u}");
            }
            // Right at the edge of the shortcut.
            let u = 1.0 - lambda;
            assert_eq!(poisson_inversion(lambda, u), full(lambda, u));
        }
    }

    #[test]
    fn streams_are_fixed_by_key_not_by_order() {
        let a: Vec<f64> = (0..100).map(|c| CellRng::new(7, 2, c).uniform()).collect();
        let b: Vec<f64> = (0..100).rev().map(|c| CellRng::new(7, 2, c).uniform()).collect();
        assert!(a.iter().eq(b.iter().rev()));
        assert_ne!(CellRng::new(7, 2, 3).uniform(), CellRng::new(7, 3, 2).uniform());
        assert_ne!(CellRng::new(8, 2, 3).uniform(), CellRng::new(7, 2, 3).uniform());
    }

    #[test]
    fn erfc_matches_known_values() {
        // Reference values printed by the C library erfc (glibc, through Python).
        let cases = [
            (0.0, 1.0),
            (0.3, 0.671_373_240_540_872_8),
            (1.0, 0.157_299_207_050_285_13),
            (1.9, 0.007_209_570_764_742_524),
            (2.0, 0.004_677_734_981_047_266),
            (3.0, 2.209_049_699_858_544e-5),
            (6.0, 2.151_973_671_249_891_3e-17),
        ];
        for (x, want) in cases {
            let got = erfc(x);
            assert!(((got - want) / want).abs() < 1e-13, "erfc({x}) = {got}, want {want}");
        }
        assert!((erfc(-1.0) - (2.0 - 0.157_299_207_050_285_13)).abs() < 1e-15);
    }

    #[test]
    fn ln_factorial_is_continuous_across_the_table() {
        let mut exact = 0.0f64;
        for k in 1..200u32 {
            exact += (k as f64).ln();
            assert!((ln_factorial(k as f64) - exact).abs() < 1e-11 * exact.max(1.0), "k = {k}");
        }
    }

    /// Chi-square of `m` Poisson draws against the pmf, bins with expectation below 5 pooled;
    /// fails beyond the mean of the statistic plus 4 of its standard deviations.
    fn poisson_chi_square(lambda: f64, m: u64) {
        let mut rng = CellRng::new(1, 0, lambda.to_bits());
        let kmax = (lambda + 12.0 * lambda.sqrt() + 20.0) as usize;
        let mut hist = vec![0u64; kmax + 1];
        for _ in 0..m {
            hist[(rng.poisson(lambda) as usize).min(kmax)] += 1;
        }
        let pmf = |k: usize| (-lambda + k as f64 * lambda.ln() - ln_factorial(k as f64)).exp();
        let (mut chi2, mut dof) = (0.0, 0usize);
        let (mut obs, mut exp) = (0.0, 0.0);
        let mut cum = 0.0;
        for k in 0..=kmax {
            let p = if k == kmax { 1.0 - cum } else { pmf(k) };
            cum += p;
            obs += hist[k] as f64;
            exp += p * m as f64;
            if exp >= 5.0 && (k == kmax || 1.0 - cum > 5.0 / m as f64) {
                chi2 += (obs - exp).powi(2) / exp;
                dof += 1;
                obs = 0.0;
                exp = 0.0;
            }
        }
        if exp > 0.0 {
            chi2 += (obs - exp).powi(2) / exp;
            dof += 1;
        }
        let k = (dof - 1) as f64;
        assert!(chi2 < k + 4.0 * (2.0 * k).sqrt(), "lambda {lambda}: chi2 {chi2} over {k} dof");
    }

    /// Regression: a NaN mean once spun the rejection loop forever.
    #[test]
    fn poisson_of_a_non_finite_mean_returns() {
        let mut rng = CellRng::new(1, 2, 3);
        if cfg!(not(debug_assertions)) {
            assert_eq!(rng.poisson(f64::NAN), 0);
            assert_eq!(rng.poisson(f64::INFINITY), 0);
        }
        assert_eq!(rng.poisson(0.0), 0);
    }

    #[test]
    fn poisson_matches_its_pmf() {
        for lambda in [0.2, 3.0, 9.9, 10.0, 47.0, 800.0] {
            poisson_chi_square(lambda, 400_000);
        }
    }

    #[test]
    fn positive_normal_has_the_truncated_mean() {
        let (mean, sd) = (1.0f64, 2.0f64);
        let a = -mean / sd;
        let phi = (-0.5 * a * a).exp() / (std::f64::consts::TAU).sqrt();
        let z = 1.0 - normal_cdf(a);
        let want = mean + sd * phi / z;
        let var = sd * sd * (1.0 + a * phi / z - (phi / z).powi(2));
        let m = 1_000_000;
        let mut rng = CellRng::new(3, 0, 0);
        let mut sum = 0.0;
        for _ in 0..m {
            let s = rng.positive_normal(mean, sd);
            assert!(s > 0.0);
            sum += s;
        }
        let got = sum / m as f64;
        assert!((got - want).abs() < 4.0 * (var / m as f64).sqrt(), "{got} vs {want}");
    }
}
