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
}
