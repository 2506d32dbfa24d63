//! One geometry's flake BRDF and sparkle density, as `sparklebake brdf` prints it for people
//! tuning paints: the same [`Model::cell`] a bake evaluates, without a mesh.

use std::fmt::Write;

use glam::DVec3;

use super::{AngularRadius, CellGeometry, Model, Refracted, depth_integral};

impl Model {
    /// The flake BRDF and expected sparkle density at one geometry (unit vectors, one frame).
    pub fn brdf(&self, normal: DVec3, to_light: DVec3, to_view: DVec3, light: AngularRadius) -> Brdf {
        let g =
            CellGeometry { normal, to_light, to_view, light_radius: light.rad(), area_m2: 1.0, double_sided: false };
        let r = self.refract(normal, to_light, to_view, false);
        let cell = self.cell(&g);
        let mean = cell.map_or([0.0; 3], |c| c.mean());
        let cos_l = r.map_or(0.0, |r| r.cos_theta_l);
        // Without the depth cut-off and the no-masking depth weighting: nu H Pr with A = 1 m².
        let all = cell.map_or(0.0, |c| c.expected_count * self.thickness_m / depth_integral(c.depth_rate, c.depth_m));
        Brdf {
            f: mean.map(|m| if cos_l > 0.0 { m / cos_l } else { 0.0 }),
            mean,
            count_per_m2: cell.map_or(0.0, |c| c.expected_count),
            count_per_m2_all_depths: all,
            finite_light: cell.is_some_and(|c| c.finite_light),
            refracted: r,
            normal,
            to_light,
            to_view,
        }
    }
}

/// The result of [`Model::brdf`].
#[derive(Debug, Clone, Copy)]
pub struct Brdf {
    /// `f_flake`, 1/sr.
    pub f: [f64; 3],
    /// `f_flake cos theta'` = `E[L / E_perp]`, 1/sr.
    pub mean: [f64; 3],
    /// Expected sparkles per m² of paint (eq. 5 or 6 with `A` = 1 m²): what the `N` channel
    /// counts, down to the depth cut-off.
    pub count_per_m2: f64,
    /// The same at every depth of the binder: the cut-off leaves out flakes whose light is
    /// attenuated below it.
    pub count_per_m2_all_depths: f64,
    /// The light is too large for eq. (4): counted exactly over its disc.
    pub finite_light: bool,
    pub refracted: Option<Refracted>,
    /// The geometry asked for: paint normal, directions to the light and the viewer (unit).
    pub normal: DVec3,
    pub to_light: DVec3,
    pub to_view: DVec3,
}

/// The angle of a cosine, degrees.
fn deg(c: f64) -> f64 {
    c.clamp(-1.0, 1.0).acos().to_degrees()
}

impl Brdf {
    /// One JSON object of the result and the geometry, angles in degrees.
    pub fn to_json(&self, paint: &str, light_radius_deg: f64) -> serde_json::Value {
        let r = self.refracted;
        serde_json::json!({
            "paint": paint,
            "f": self.f,
            "mean": self.mean,
            "count_per_m2": self.count_per_m2,
            "count_per_m2_all_depths": self.count_per_m2_all_depths,
            "finite_light": self.finite_light,
            "light_dir": self.to_light.to_array(),
            "view_dir": self.to_view.to_array(),
            "normal": self.normal.to_array(),
            "light_radius_deg": light_radius_deg,
            "theta_light_deg": r.map(|r| deg(r.cos_theta_l)),
            "theta_view_deg": r.map(|r| deg(r.cos_theta_v)),
            "beta_deg": r.map(|r| deg(r.cos_beta)),
            "alpha_deg": r.map(|r| deg(r.cos_alpha)),
        })
    }

    /// The result as a table for a terminal, one quantity a line.
    pub fn table(&self, paint: &str) -> String {
        let mut t = format!("paint            {paint}\n");
        // Writing into a String cannot fail.
        let mut line = |s: String| {
            let _ = writeln!(t, "{s}");
        };
        match self.refracted {
            Some(r) => {
                line(format!("theta' / theta   {:.3} / {:.3} deg (outside)", deg(r.cos_theta_l), deg(r.cos_theta_v)));
                line(format!("inside binder    {:.3} / {:.3} deg", deg(r.cos_theta_lp), deg(r.cos_theta_vp)));
                line(format!(
                    "flake normal     beta {:.3} deg, incidence alpha {:.3} deg",
                    deg(r.cos_beta),
                    deg(r.cos_alpha)
                ));
            }
            None => line(
                "geometry         no sparkle possible (opposite sides, grazing, or total internal reflection)".into(),
            ),
        }
        let (f, m) = (self.f, self.mean);
        line(format!("f_flake          {:.6e} {:.6e} {:.6e} 1/sr", f[0], f[1], f[2]));
        line(format!("f cos theta'     {:.6e} {:.6e} {:.6e} 1/sr (mean L / E_perp)", m[0], m[1], m[2]));
        line(format!(
            "sparkles         {:.6e} per m^2 ({:.4} per mm^2): the N channel's count",
            self.count_per_m2,
            self.count_per_m2 * 1e-6
        ));
        line(format!(
            "at every depth   {:.6e} per m^2 (the depth cut-off leaves out the rest)",
            self.count_per_m2_all_depths
        ));
        if self.finite_light {
            line("light            counted exactly over its disc (too large for eq. (4))".into());
        }
        t
    }
}
