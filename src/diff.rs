//! Comparing two EXR files channel by channel with a tolerance, for golden-image tests.

use crate::output::ExrImage;

/// The comparison of one channel.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelDiff {
    pub name: String,
    pub max_abs: f64,
    /// Texels where `|a - b| > atol + rtol |b|` (NaN equals NaN; NaN against a number differs).
    pub beyond: usize,
}

/// The comparison of two images.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Report {
    pub channels: Vec<ChannelDiff>,
    /// Channels present in only one of the two images.
    pub missing: Vec<String>,
    /// `(width, height)` of both when they differ.
    pub size_mismatch: Option<((u32, u32), (u32, u32))>,
    /// Per pixel, the largest error relative to the tolerance over all channels.
    pub excess: Vec<f32>,
}

/// One line a channel, then the verdict: what `sparklebake diff` prints.
impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some((sa, sb)) = self.size_mismatch {
            return writeln!(f, "size differs: {}x{} vs {}x{}", sa.0, sa.1, sb.0, sb.1);
        }
        for m in &self.missing {
            writeln!(f, "{m:<16} present in only one image")?;
        }
        for c in &self.channels {
            writeln!(f, "{:<16} max abs error {:.6e}, {} texel(s) beyond tolerance", c.name, c.max_abs, c.beyond)?;
        }
        writeln!(f, "{}", if self.passed() { "same within tolerance" } else { "DIFFERENT beyond tolerance" })
    }
}

impl Report {
    pub fn passed(&self) -> bool {
        self.size_mismatch.is_none() && self.missing.is_empty() && self.channels.iter().all(|c| c.beyond == 0)
    }
}

/// Compares `a` against the reference `b`.
pub fn compare(a: &ExrImage, b: &ExrImage, atol: f64, rtol: f64) -> Report {
    let mut report = Report::default();
    if (a.width, a.height) != (b.width, b.height) {
        report.size_mismatch = Some(((a.width, a.height), (b.width, b.height)));
        return report;
    }
    report.excess = vec![0.0; (a.width * a.height) as usize];
    for c in &b.channels {
        if a.channel(&c.name).is_none() {
            report.missing.push(c.name.clone());
        }
    }
    for ca in &a.channels {
        let Some(vb) = b.channel(&ca.name) else {
            report.missing.push(ca.name.clone());
            continue;
        };
        let mut d = ChannelDiff { name: ca.name.clone(), max_abs: 0.0, beyond: 0 };
        for (i, (&x, &y)) in ca.values.to_f32().iter().zip(&vb).enumerate() {
            let (x, y) = (x as f64, y as f64);
            let err = match (x.is_nan(), y.is_nan()) {
                (true, true) => 0.0,
                (false, false) if x == y => 0.0, // also equal infinities
                (false, false) => (x - y).abs(),
                _ => f64::INFINITY,
            };
            d.max_abs = d.max_abs.max(err);
            let tol = atol + if y.is_finite() { rtol * y.abs() } else { 0.0 };
            if err > tol {
                d.beyond += 1;
            }
            let e = if tol > 0.0 {
                err / tol
            } else if err > 0.0 {
                f64::INFINITY
            } else {
                0.0
            };
            report.excess[i] = report.excess[i].max(e.min(f32::MAX as f64) as f32);
        }
        report.channels.push(d);
    }
    report.missing.sort();
    report.missing.dedup();
    report
}

/// A PNG of where `a` (under test) and `b` (the reference) differ: the reference, the mask and
/// `a`, side by side, of the first colour channel of `b`. The mask is red beyond the tolerance
/// and grey, by how close to it, below.
pub fn diff_image(a: &ExrImage, b: &ExrImage, report: &Report) -> Result<Vec<u8>, crate::output::EncodeError> {
    let name = b.channels.iter().map(|c| &c.name).find(|n| n.ends_with('R')).or(b.channels.first().map(|c| &c.name));
    let expected = name.and_then(|n| b.channel(n)).unwrap_or_default();
    let actual = name.and_then(|n| a.channel(n)).unwrap_or_default();
    let (w, h) = (b.width as usize, b.height as usize);
    let white = expected.iter().chain(&actual).copied().filter(|v| v.is_finite()).fold(0.0f32, f32::max);
    let white = if white > 0.0 { white } else { 1.0 };
    let mut rgb = vec![[0.0f32; 3]; 3 * w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let excess = report.excess.get(i).copied().unwrap_or(0.0);
            rgb[y * 3 * w + x] = [expected.get(i).copied().unwrap_or(0.0); 3];
            rgb[y * 3 * w + 2 * w + x] = [actual.get(i).copied().unwrap_or(0.0); 3];
            // Saturated red under the tone map of `encode_png`.
            rgb[y * 3 * w + w + x] = if excess > 1.0 { [1e9 * white, 0.0, 0.0] } else { [0.5 * excess * white; 3] };
        }
    }
    crate::output::encode_png(3 * w as u32, h as u32, &rgb, white)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::Channel;

    fn image(values: Vec<f32>) -> ExrImage {
        ExrImage {
            width: values.len() as u32,
            height: 1,
            channels: vec![Channel { name: "R".into(), values: crate::samples::Samples::F32(values) }],
            half: false,
            metadata: None,
        }
    }

    #[test]
    fn tolerance_nan_and_missing_channels() {
        let b = image(vec![1.0, f32::NAN, 100.0]);
        assert!(compare(&image(vec![1.0, f32::NAN, 100.0]), &b, 0.0, 0.0).passed());
        let r = compare(&image(vec![1.0005, f32::NAN, 100.05]), &b, 1e-3, 1e-4);
        assert_eq!(r.channels[0].beyond, 1, "{r:?}");
        assert!(!compare(&image(vec![1.0, 0.0, 100.0]), &b, 1.0, 1.0).passed(), "NaN against a number");
        let mut c = image(vec![1.0, f32::NAN, 100.0]);
        c.channels[0].name = "G".into();
        assert_eq!(compare(&c, &b, 0.0, 0.0).missing, vec!["G".to_string(), "R".to_string()]);
    }

    #[test]
    fn the_diff_image_marks_only_the_texels_beyond_tolerance() {
        let (a, b) = (image(vec![1.0, 2.0, 3.5, 4.0]), image(vec![1.0, 2.0, 3.0, 4.0]));
        let report = compare(&a, &b, 0.1, 0.0);
        let png = diff_image(&a, &b, &report).unwrap();
        let img = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (12, 1), "reference | mask | under test");
        let mask: Vec<[u8; 3]> = (4..8).map(|x| img.get_pixel(x, 0).0).collect();
        assert_eq!(mask[2], [255, 0, 0], "{mask:?}");
        for k in [0, 1, 3] {
            assert_eq!(mask[k], [0, 0, 0], "{mask:?}");
        }
        assert!(img.get_pixel(10, 0).0[0] > img.get_pixel(2, 0).0[0], "the image under test is brighter there");
    }
}
