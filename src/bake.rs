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
    Directional {
        to_light: DVec3,
        radius: AngularRadius,
    },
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

/// What one layer bake computed for each cell, in texel order (`TexelSet::texels`).
#[derive(Debug, Clone, Default)]
pub struct LayerValues {
    /// `L / E_perp` per channel, 1/sr, and the analytic mean, per cell.
    pub luminance: Vec<[f32; 3]>,
    pub mean: Vec<[f32; 3]>,
    /// Sparkles drawn per cell.
    pub count: Vec<f32>,
    /// Sum of the counts.
    pub sparkles: f64,
    /// The largest `<N>` of any cell: sparkles per texel at the highlight.
    pub max_expected: f64,
}

/// Bakes one layer. `double_sided` flips normals of texels seen from behind.
pub fn bake_layer(
    model: &Model,
    set: &TexelSet,
    layer: &Layer,
    layer_index: u64,
    seed: u64,
    double_sided: bool,
) -> LayerValues {
    let per_texel: Vec<([f32; 3], [f32; 3], f32, f64)> = set
        .texels
        .par_iter()
        .with_min_len(1024)
        .map(|t| {
            let p = t.position.as_dvec3();
            let (to_light, light_radius, scale) = match layer.light {
                Light::Directional { to_light, radius } => (to_light, radius.rad(), 1.0),
                Light::Sphere { position, radius_m } => {
                    let d = position - p;
                    let dist = d.length();
                    if !(dist > radius_m) {
                        return ([0.0; 3], [0.0; 3], 0.0, 0.0); // inside the lamp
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
                return ([0.0; 3], [0.0; 3], 0.0, 0.0);
            };
            let s = model.sample(&cell, &mut CellRng::new(seed, layer_index, t.pixel as u64));
            (
                s.luminance.map(|l| (l * scale) as f32),
                cell.mean.map(|m| (m * scale) as f32),
                s.count as f32,
                cell.expected_count,
            )
        })
        .collect();
    let mut out = LayerValues {
        max_expected: 0.0,
        ..LayerValues::default()
    };
    out.luminance.reserve_exact(per_texel.len());
    out.mean.reserve_exact(per_texel.len());
    out.count.reserve_exact(per_texel.len());
    for (l, m, n, e) in per_texel {
        out.luminance.push(l);
        out.mean.push(m);
        out.count.push(n);
        out.sparkles += n as f64;
        out.max_expected = out.max_expected.max(e);
    }
    out
}
