//! Cells per second of the sparkle model on one core, including the analytic mean:
//! `cargo bench --bench model`. Prints one line per regime.

use std::hint::black_box;
use std::time::Instant;

use glam::DVec3;
use sparklebake::paint;
use sparklebake::sparkle::{CellGeometry, FlakeGrid, Model, Settings, stream_key};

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
        // Normals wobble a little per cell, as on a curved mesh, so nothing is hoisted.
        let t0 = Instant::now();
        let mut acc = 0.0;
        for i in 0..cells {
            let w = (i % 1024) as f64 * 1e-5;
            let g = CellGeometry { normal: DVec3::new(w, 1.0, -w).normalize(), area_m2: area, ..probe };
            if let Some(cell) = model.cell(&g) {
                let s = model.sample(&cell, stream_key(1, 0, i));
                acc += s.luminance[0] + cell.mean()[0];
            }
        }
        black_box(acc);
        let secs = t0.elapsed().as_secs_f64();
        println!(
            "model: <N> ~ {target:>5}: {:>6.2} M cells/s on one core ({cells} cells in {secs:.3} s)",
            cells as f64 / secs / 1e6
        );
        // The same cells drawn from their coherent flake populations.
        let grid = FlakeGrid::for_light(probe.light_radius, 1.5);
        let t0 = Instant::now();
        let mut acc = 0.0;
        let cells = cells / 4;
        for i in 0..cells {
            let w = (i % 1024) as f64 * 1e-5;
            let g = CellGeometry { normal: DVec3::new(w, 1.0, -w).normalize(), area_m2: area, ..probe };
            if let Some((cell, cone)) = model.coherent_cell(&g) {
                let (s, _) = model.sample_coherent(&cell, &cone, grid, area, 1, 0, i);
                acc += s.luminance[0] + cell.mean()[0];
            }
        }
        black_box(acc);
        let secs = t0.elapsed().as_secs_f64();
        println!(
            "model: <N> ~ {target:>5}: {:>6.2} M cells/s on one core, coherent flakes ({cells} cells in {secs:.3} s)",
            cells as f64 / secs / 1e6
        );
    }
}
