//! Baking one layer (one light, one view) over a texel set: each texel is a cell of the model,
//! evaluated in parallel with a random stream keyed by (seed, layer, pixel), so the result does
//! not depend on the thread count.

use glam::DVec3;
use rayon::prelude::*;

use crate::raster::TexelSet;
use crate::sparkle::{AngularRadius, CellGeometry, CellRng, Model};

/// The light of one layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Light {
    /// A distant light: `to_light` is the unit world-space direction towards it.
    Directional { to_light: DVec3, radius: AngularRadius },
    /// A spherical lamp at `position` (world, m) of radius `radius_m`: angular size and
    /// inverse-square fall-off per texel; maps are then per unit illuminance at 1 m.
    Sphere { position: DVec3, radius_m: f64 },
}

/// The observer of one layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum View {
    /// A distant viewer: unit world-space direction towards it.
    Distant(DVec3),
    /// A camera at a world-space position, m.
    Camera(DVec3),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layer {
    pub light: Light,
    pub view: View,
}

/// Which values a bake computes: the others cost nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Want {
    /// Draw the sparkles (for the luminance or the count).
    pub sparkles: bool,
    /// The analytic mean.
    pub mean: bool,
}

/// What one layer bake computed per cell, in texel order (`TexelSet::texels`); a vector is
/// empty when its value was not wanted.
#[derive(Debug, Clone, Default)]
pub struct LayerValues {
    /// `L / E_perp` per channel, 1/sr.
    pub luminance: Vec<[f32; 3]>,
    /// Sparkles drawn per cell.
    pub count: Vec<f32>,
    /// Analytic mean of `L / E_perp`, 1/sr.
    pub mean: Vec<[f32; 3]>,
    /// Sum of the counts.
    pub sparkles: f64,
    /// The largest `<N>` of any cell: sparkles per texel at the highlight.
    pub max_expected: f64,
}

/// Per-texel result before it is split into the vectors of [`LayerValues`].
type TexelValue = ([f32; 3], f32, [f32; 3], f64);
const NOTHING: TexelValue = ([0.0; 3], 0.0, [0.0; 3], 0.0);

/// Bakes one layer. `double_sided` flips normals of texels seen from behind. With `needed`,
/// only the texels marked true are evaluated (the others stay zero).
pub fn bake_layer(
    model: &Model,
    set: &TexelSet,
    layer: &Layer,
    layer_index: u64,
    seed: u64,
    double_sided: bool,
    want: Want,
    needed: Option<&[bool]>,
) -> LayerValues {
    let per_texel: Vec<TexelValue> = set
        .texels
        .par_iter()
        .enumerate()
        .with_min_len(1024)
        .map(|(i, t)| {
            if !(want.sparkles || want.mean) || needed.is_some_and(|n| !n[i]) {
                return NOTHING;
            }
            let p = t.position.as_dvec3();
            let (to_light, light_radius, scale) = match layer.light {
                Light::Directional { to_light, radius } => (to_light, radius.rad(), 1.0),
                Light::Sphere { position, radius_m } => {
                    let d = position - p;
                    let dist = d.length();
                    if !(dist > radius_m) {
                        return NOTHING; // inside the lamp
                    }
                    (d / dist, (radius_m / dist).asin(), 1.0 / (dist * dist))
                }
            };
            let to_view = match layer.view {
                View::Distant(v) => v,
                View::Camera(c) => (c - p).normalize_or_zero(),
            };
            let g = CellGeometry {
                normal: t.normal.as_dvec3(),
                to_light,
                to_view,
                light_radius,
                area_m2: t.area_m2 as f64,
                double_sided,
            };
            let Some(cell) = model.cell(&g) else {
                return NOTHING;
            };
            let (l, n) = if want.sparkles {
                let s = model.sample(&cell, &mut CellRng::new(seed, layer_index, t.pixel as u64));
                (s.luminance.map(|l| (l * scale) as f32), s.count as f32)
            } else {
                ([0.0; 3], 0.0)
            };
            let m = if want.mean { cell.mean().map(|m| (m * scale) as f32) } else { [0.0; 3] };
            (l, n, m, cell.expected_count)
        })
        .collect();
    let mut out = LayerValues::default();
    if want.sparkles {
        out.luminance = per_texel.iter().map(|v| v.0).collect();
        out.count = per_texel.iter().map(|v| v.1).collect();
        out.sparkles = out.count.iter().map(|&n| n as f64).sum();
    }
    if want.mean {
        out.mean = per_texel.iter().map(|v| v.2).collect();
    }
    out.max_expected = per_texel.iter().map(|v| v.3).fold(0.0, f64::max);
    out
}
