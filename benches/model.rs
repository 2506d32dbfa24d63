//! Cells per second of the sparkle model on one core, including the analytic mean:
//! `cargo bench --bench model`. Prints one line per regime.

use std::hint::black_box;
use std::time::Instant;

use glam::DVec3;
use sparklebake::paint;
use sparklebake::sparkle::{CellGeometry, FlakeGrid, Model, Settings, stream_key};

/// Millions of cells per second for `cells` evaluations of `f`. Normals wobble a little per cell,
/// as on a curved mesh, so that nothing is hoisted out of the loop.
fn time_cells(cells: u64, area: f64, probe: &CellGeometry, f: impl Fn(&CellGeometry, u64) -> Option<f64>) -> f64 {
    let t0 = Instant::now();
    let mut acc = 0.0;
    for i in 0..cells {
        let w = (i % 1024) as f64 * 1e-5;
        let g = CellGeometry { normal: DVec3::new(w, 1.0, -w).normalize(), area_m2: area, ..*probe };
        acc += f(&g, i).unwrap_or(0.0);
    }
    black_box(acc);
    cells as f64 / t0.elapsed().as_secs_f64() / 1e6
}

fn main() {
    let model = Model::new(&paint::preset("silver").unwrap(), Settings::default()).unwrap();
    let light = DVec3::new(-0.4, 1.0, 0.1).normalize();
    let view = DVec3::new(0.45, 1.0, -0.05).normalize();
    let probe = CellGeometry {
        normal: DVec3::Y,
        to_light: light,
        to_view: view,
        light_radius: 0.267f64.to_radians(),
        area_m2: 1.0,
        double_sided: false,
    };
    let per_m2 = model.cell(&probe).unwrap().expected_count;
    for target in [0.01, 10.0] {
        let area = target / per_m2;
        let cells = if target < 1.0 { 20_000_000u64 } else { 2_000_000 };
        let rate = time_cells(cells, area, &probe, |g, i| {
            let cell = model.cell(g)?;
            Some(model.sample(&cell, stream_key(1, 0, i)).luminance[0] + cell.mean()[0])
        });
        println!("model: <N> ~ {target:>5}: {rate:>6.2} M cells/s on one core ({cells} cells)");
        // The same cells drawn from their coherent flake populations.
        let grid = FlakeGrid::for_light(probe.light_radius, 1.5);
        let cells = cells / 4;
        let rate = time_cells(cells, area, &probe, |g, i| {
            let (cell, cone) = model.coherent_cell(g)?;
            Some(model.sample_coherent(&cell, &cone, grid, area, 1, 0, i).0.luminance[0] + cell.mean()[0])
        });
        println!("model: <N> ~ {target:>5}: {rate:>6.2} M cells/s on one core, coherent flakes ({cells} cells)");
    }
    // The sun low over the cell, where eq. (4) is not good enough and the cell is integrated
    // over the light disc (a curved mesh's band along its terminator): 1, 3 and 5 degrees up.
    for elevation_deg in [1.0f64, 3.0, 5.0] {
        let e = elevation_deg.to_radians();
        let low = CellGeometry { to_light: DVec3::new(-e.cos(), e.sin(), 0.0), ..probe };
        let cells = 200_000;
        let rate = (0..5)
            .map(|_| {
                time_cells(cells, 1e-6, &low, |g, i| {
                    let cell = model.cell(g)?;
                    assert!(cell.finite_light, "the bench's low sun is integrated over its disc");
                    Some(model.sample(&cell, stream_key(1, 0, i)).luminance[0] + cell.mean()[0])
                })
            })
            .fold(0.0, f64::max);
        println!("model: sun {elevation_deg} degrees up, over the disc: {rate:>6.3} M cells/s on one core (best of 5)");
    }
}
