//! Shared by the integration tests: an independent implementation of the analytic flake BRDF.
#![allow(dead_code)]

use std::f64::consts::PI;

use glam::DVec3;
use sparklebake::paint::Paint;
use sparklebake::sparkle::Model;

pub const SUN: f64 = 0.267;

/// Unit vector at polar angle `theta` from +Y (the normal) and azimuth `phi`, degrees.
pub fn dir(theta_deg: f64, phi_deg: f64) -> DVec3 {
    let (t, p) = (theta_deg.to_radians(), phi_deg.to_radians());
    DVec3::new(t.sin() * p.cos(), t.cos(), t.sin() * p.sin())
}

/// `f_flake` of docs/MODEL.md section 7, from polar angles; `None` under total internal reflection.
pub fn f_reference(paint: &Paint, model: &Model, l: (f64, f64), v: (f64, f64)) -> Option<[f64; 3]> {
    let eta = paint.ior;
    let inside = |(theta, phi): (f64, f64)| -> Option<(f64, f64, DVec3)> {
        let t = theta.to_radians();
        let s = t.sin() / eta;
        if s >= 1.0 {
            return None;
        }
        let tp = s.asin();
        Some((t, tp, dir(tp.to_degrees(), phi)))
    };
    let (tl, tlp, vl) = inside(l)?;
    let (tv, tvp, vv) = inside(v)?;
    let nf = (vl + vv).normalize();
    let (cos_beta, cos_alpha) = (nf.y, vl.dot(nf));
    let fresnel = |ti: f64, tt: f64| -> f64 {
        if ti < 1e-9 {
            return ((eta - 1.0) / (eta + 1.0)).powi(2);
        }
        if (ti - tt).abs() < 1e-15 {
            return 0.0;
        }
        let rs = (ti - tt).sin() / (ti + tt).sin();
        let rp = (ti - tt).tan() / (ti + tt).tan();
        0.5 * (rs * rs + rp * rp)
    };
    let p = model.tables.p_direct(cos_beta);
    let h = paint.thickness_m;
    let (sl, sv) = (model.tables.sigma_direct(tlp.cos()), model.tables.sigma_direct(tvp.cos()));
    Some(std::array::from_fn(|c| {
        let tau = |s: f64| {
            paint.absorption_per_m[c] + paint.scattering_per_m[c] + paint.ds_per_m * (1.0 - paint.transmittance[c]) * s
        };
        let t = tau(sl) / tlp.cos() + tau(sv) / tvp.cos();
        let rp = paint.f0[c] + (1.0 - paint.f0[c]) * (1.0 - cos_alpha).powi(5);
        let depth = if t * h < 1e-12 { h } else { (1.0 - (-t * h).exp()) / t };
        paint.ds_per_m * p / (2.0 * PI) * rp * (1.0 - fresnel(tl, tlp)) * (1.0 - fresnel(tv, tvp))
            / (4.0 * eta * eta * tvp.cos() * tlp.cos())
            * depth
    }))
}
