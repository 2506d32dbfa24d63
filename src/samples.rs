//! Planes of samples: one value per texel of a channel, as half or single floats. The bake
//! fills them, the writers encode them, the readers give them back.

use rayon::prelude::*;

use exr::prelude::f16;

/// The largest finite half float; larger values are clamped to it (and counted by the caller).
pub const HALF_MAX: f32 = 65504.0;
/// The smallest positive half float, `2^-24`: smaller values become 0 or it (counted by the
/// caller, which warns).
pub const HALF_MIN: f32 = 5.960_464_5e-8;

/// The bits of `v` as a half float (clamped to the largest finite one), little-endian order
/// left to the caller.
#[inline]
pub fn f16_bits(v: f32) -> u16 {
    f16::from_f32(v.min(HALF_MAX)).to_bits()
}

/// The values of one channel, one per pixel, row-major from the top: half floats as they go to
/// the file, or single floats.
#[derive(Debug, Clone, PartialEq)]
pub enum Samples {
    F16(Vec<f16>),
    F32(Vec<f32>),
}

impl Samples {
    pub fn zeros(len: usize, half: bool) -> Self {
        if half { Samples::F16(vec![f16::ZERO; len]) } else { Samples::F32(vec![0.0; len]) }
    }

    /// From single floats, rounded to half floats (clamped to [`HALF_MAX`]) when `half`.
    pub fn from_f32(values: &[f32], half: bool) -> Self {
        if !half {
            return Samples::F32(values.to_vec());
        }
        use half::slice::HalfFloatSliceExt;
        let mut out = vec![f16::ZERO; values.len()];
        out.par_chunks_mut(1 << 16).zip(values.par_chunks(1 << 16)).for_each(|(o, v)| {
            // The vectorised conversion rounds like `f16::from_f32`; values past the half range
            // (the only infinities: maps hold finite values) are clamped to the largest half.
            o.convert_from_f32_slice(v);
            for x in o.iter_mut() {
                // Branch-free, so that it vectorises: +inf (0x7c00) becomes f16::MAX (0x7bff).
                let b = x.to_bits();
                *x = f16::from_bits(b - u16::from(b == 0x7c00));
            }
        });
        Samples::F16(out)
    }

    pub fn len(&self) -> usize {
        match self {
            Samples::F16(v) => v.len(),
            Samples::F32(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    #[inline]
    pub fn get(&self, i: usize) -> f32 {
        match self {
            Samples::F16(v) => v[i].to_f32(),
            Samples::F32(v) => v[i],
        }
    }

    /// The values from `start` on into `out`, as single floats (vectorised for half floats).
    pub fn read_into(&self, start: usize, out: &mut [f32]) {
        use half::slice::HalfFloatSliceExt;
        match self {
            Samples::F16(v) => v[start..start + out.len()].convert_to_f32_slice(out),
            Samples::F32(v) => out.copy_from_slice(&v[start..start + out.len()]),
        }
    }

    /// Sets sample `i` to `x`, rounded to a half float (clamped to [`HALF_MAX`]) when half.
    #[inline]
    pub fn set(&mut self, i: usize, x: f32) {
        match self {
            Samples::F16(v) => v[i] = f16::from_bits(f16_bits(x)),
            Samples::F32(v) => v[i] = x,
        }
    }

    pub fn to_f32(&self) -> Vec<f32> {
        let mut out = vec![0.0; self.len()];
        self.read_into(0, &mut out);
        out
    }

    /// The values at `range`.
    pub fn slice(&self, range: std::ops::Range<usize>) -> Samples {
        match self {
            Samples::F16(v) => Samples::F16(v[range].to_vec()),
            Samples::F32(v) => Samples::F32(v[range].to_vec()),
        }
    }

    /// Copies `len` values from `src` at `from` to `self` at `to`; the two must have the same type.
    pub fn copy_from(&mut self, to: usize, src: &Samples, from: usize, len: usize) -> Result<(), String> {
        match (self, src) {
            (Samples::F16(d), Samples::F16(s)) => d[to..to + len].copy_from_slice(&s[from..from + len]),
            (Samples::F32(d), Samples::F32(s)) => d[to..to + len].copy_from_slice(&s[from..from + len]),
            _ => return Err("half and single floats mixed; bake every part with the same --float".into()),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_conversion_rounds_like_the_scalar_one_and_clamps() {
        let values: Vec<f32> =
            (0..70_000).map(|i| i as f32 * 1.37 + 1e-3 * (i % 7) as f32).chain([1e9, 65519.0]).collect();
        let Samples::F16(got) = Samples::from_f32(&values, true) else { panic!("half asked for") };
        for (g, v) in got.iter().zip(&values) {
            assert_eq!(g.to_bits(), f16_bits(*v), "{v}");
        }
        assert_eq!(got[got.len() - 2], f16::MAX);
    }
}
