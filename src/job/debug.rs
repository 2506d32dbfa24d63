//! `--debug-texel X,Y`: one texel of every layer baked on the bake's own code path (the same
//! rasteriser, layer setup and band bake, the same random streams), with its cell printed:
//! geometry, `<N>`, the sparkles drawn and the mean. In the manner of pbrt's `--debugstart`.

use std::fmt;
use std::time::Instant;

use crate::bake::{self, Quantity, Scratch};
use crate::config::ParamError;
use crate::raster::Texel;
use crate::scene::BakeJob;
use crate::sparkle::{Cell, Refracted, layer};

use super::Clock;
use super::prepare::prepare;
use super::summary::{BakeError, Summary};

/// One texel of a bake, as `--debug-texel` prints it.
#[derive(Debug, Clone)]
pub struct TexelReport {
    pub x: u32,
    pub y: u32,
    /// The cell baked there, and the pixel it belongs to when (x, y) is gutter; `None` outside
    /// every chart.
    pub texel: Option<(Texel, Option<(u32, u32)>)>,
    pub layers: Vec<LayerReport>,
}

/// One layer's view of the texel.
#[derive(Debug, Clone)]
pub struct LayerReport {
    pub name: String,
    /// `V'`, `V`, unit, world space; `Delta`, rad; the lamp's `1 / d²` (1 for a distant light).
    pub to_light: glam::DVec3,
    pub to_view: glam::DVec3,
    pub light_radius_rad: f64,
    pub falloff: f64,
    /// The angles in and out of the binder; `None` when no sparkle is possible.
    pub refracted: Option<Refracted>,
    /// `<N>` and the analytic mean, as the model evaluates the cell.
    pub cell: Option<Cell>,
    /// Every quantity the bake writes at the pixel, in [`Quantity::ALL`] order, as written
    /// (after half-float rounding).
    pub written: Vec<(Quantity, f32)>,
}

/// Bakes pixel (`x`, `y`) of every layer of `job`, writing nothing.
pub fn debug_texel(job: &BakeJob, x: u32, y: u32) -> Result<TexelReport, BakeError> {
    if x >= job.resolution || y >= job.resolution {
        return Err(ParamError::new(
            "--debug-texel",
            "",
            format!("{x},{y} is outside the {0}x{0} atlas; give X,Y below {0}", job.resolution),
        )
        .into());
    }
    let mut clock = Clock(Instant::now());
    let prepared = prepare(job, &mut Summary::default(), &mut clock)?;
    // The bake's rasteriser, counting the coverage even where no file writes it (the cells are
    // the same either way).
    let set = crate::raster::Rasterizer::new(&prepared.uv_mesh, job.resolution, job.gutter).band(y..y + 1);
    let w = job.resolution;
    let pixel = y * w + x;
    let texel = match set.cells().iter().find(|t| t.pixel == pixel) {
        Some(t) => Some((*t, None)),
        None => set.gutter.iter().find(|(p, _)| *p == pixel).map(|&(_, src)| {
            let t = set.texels[src as usize];
            (t, Some((t.pixel % w, t.pixel / w)))
        }),
    };
    let (model, draw, quantities) = (&prepared.model, job.draw(prepared.centre), job.channels.quantities());
    let mut scratch = Scratch::default();
    let mut layers = Vec::new();
    for (i, named) in job.layers.iter().enumerate() {
        let setup = draw.setup(model, &named.layer, i as u64, &quantities);
        let maps = bake::bake_band(model, &set, &setup, &quantities, &draw, &mut scratch);
        let written = quantities.iter().map(|&q| (q, maps.get(q).map_or(0.0, |p| p.get(x as usize)))).collect();
        let geometry = texel.and_then(|(t, _)| layer::geometry(&t, &named.layer, draw.double_sided));
        let (to_light, to_view, light_radius_rad, falloff) = match geometry {
            Some((g, s)) => (g.to_light, g.to_view, g.light_radius, s),
            None => (glam::DVec3::ZERO, glam::DVec3::ZERO, 0.0, 0.0),
        };
        let refracted = geometry.and_then(|(g, _)| model.refract(g.normal, g.to_light, g.to_view, g.double_sided));
        let cell = geometry.and_then(|(g, _)| model.cell(&g));
        layers.push(LayerReport {
            name: named.name.clone(),
            to_light,
            to_view,
            light_radius_rad,
            falloff,
            refracted,
            cell,
            written,
        });
    }
    Ok(TexelReport { x, y, texel, layers })
}

impl fmt::Display for TexelReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let deg = |c: f64| c.clamp(-1.0, 1.0).acos().to_degrees();
        let v = |v: glam::DVec3| format!("({:.6}, {:.6}, {:.6})", v.x, v.y, v.z);
        writeln!(f, "texel {},{}", self.x, self.y)?;
        let Some((t, gutter)) = &self.texel else {
            return writeln!(f, "  no cell: the pixel lies outside every chart and its gutter");
        };
        if let Some((gx, gy)) = gutter {
            writeln!(f, "  gutter: repeats the cell of texel {gx},{gy}")?;
        }
        writeln!(f, "  position   {} m (world)", v(t.position.as_dvec3()))?;
        writeln!(f, "  normal     {} (world, unit)", v(t.normal.as_dvec3()))?;
        writeln!(f, "  area       {:.6e} m^2 ({:.4} mm^2), coverage {:.3}", t.area_m2, t.area_m2 * 1e6, t.coverage)?;
        for l in &self.layers {
            writeln!(f, "layer {}", l.name)?;
            writeln!(
                f,
                "  to light   {}, radius {:.6} deg, fall-off {:.6e}",
                v(l.to_light),
                l.light_radius_rad.to_degrees(),
                l.falloff
            )?;
            writeln!(f, "  to view    {}", v(l.to_view))?;
            match l.refracted {
                Some(r) => {
                    writeln!(
                        f,
                        "  theta', theta {:.4} / {:.4} deg outside, {:.4} / {:.4} deg inside",
                        deg(r.cos_theta_l),
                        deg(r.cos_theta_v),
                        deg(r.cos_theta_lp),
                        deg(r.cos_theta_vp)
                    )?;
                    writeln!(f, "  flake      beta {:.4} deg, alpha {:.4} deg", deg(r.cos_beta), deg(r.cos_alpha))?;
                }
                None => writeln!(
                    f,
                    "  no sparkle possible (opposite sides, inside the lamp, or total internal reflection)"
                )?,
            }
            if let Some(c) = &l.cell {
                let m = c.mean();
                writeln!(f, "  <N>        {:.6e} expected sparkles", c.expected_count)?;
                writeln!(
                    f,
                    "  mean       {:.6e} {:.6e} {:.6e} 1/sr (f_flake cos theta', before fall-off)",
                    m[0], m[1], m[2]
                )?;
            }
            let written: Vec<String> = l.written.iter().map(|(q, x)| format!("{}={x}", q.name())).collect();
            writeln!(f, "  written    {}", written.join(" "))?;
        }
        Ok(())
    }
}
