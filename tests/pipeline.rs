//! The bake pipeline end to end: physics on flat and curved meshes, the unwrap round trip, and
//! byte-identical output for any thread count.

use std::path::Path;

use glam::{DVec3, Quat, Vec3};
use sparklebake::bake::{Draw, Flakes, Layer, LayerMaps, Light, Quantity, View, bake_layer};
use sparklebake::raster::TexelSet;

#[path = "common/cli.rs"]
mod cli;
use cli::{bin, run_ok, scratch};

/// The maps of a layer read back per texel: luminance and mean.
struct PerTexel {
    luminance: Vec<[f32; 3]>,
    mean: Vec<[f32; 3]>,
    sparkles: f64,
    max_expected: f64,
}

fn bake_all(model: &Model, set: &TexelSet, layer: &Layer, seed: u64) -> PerTexel {
    let draw = Draw { seed, flakes: Flakes::Independent, double_sided: false, half: false };
    let maps: LayerMaps = bake_layer(model, set, layer, 0, &Quantity::ALL, &draw, &mut Default::default());
    let at = |q: Quantity, i: usize| maps.get(q).unwrap().get(set.texels[i].pixel as usize);
    let n = set.texels.len();
    PerTexel {
        luminance: (0..n).map(|i| [at(Quantity::R, i), at(Quantity::G, i), at(Quantity::B, i)]).collect(),
        mean: (0..n).map(|i| [at(Quantity::MeanR, i), at(Quantity::MeanG, i), at(Quantity::MeanB, i)]).collect(),
        sparkles: maps.stats.sparkles,
        max_expected: maps.stats.max_expected,
    }
}
use sparklebake::output::read_exr;
use sparklebake::paint::{self, Orientation, Paint};
use sparklebake::raster::rasterize;
use sparklebake::shapes;
use sparklebake::sparkle::{AngularRadius, CellGeometry, Model, Settings};
use sparklebake::unwrap::{UvMesh, UvSource};

fn uv_mesh(s: shapes::Shape, rotation: Quat) -> UvMesh {
    UvMesh {
        positions: s.positions.iter().map(|&p| rotation * p).collect(),
        normals: s.normals.iter().map(|&n| rotation * n).collect(),
        uvs: s.uvs.unwrap(),
        triangles: s.triangles,
        source: UvSource::Existing { set: 0 },
    }
}

/// Every texel of a flat plane has the same geometry, so the map mean over cells is a Monte
/// Carlo estimate of the analytic mean, and the mean count one of `<N>`.
fn plane_identity(rotation: Quat, light: DVec3, view: DVec3) {
    let paint = paint::preset("silver").unwrap();
    let model = Model::new(&paint, Settings::default()).unwrap();
    let set = rasterize(&uv_mesh(shapes::plane(1.0), rotation), 512, 4);
    assert_eq!(set.texels.len(), 512 * 512);
    let layer = Layer {
        light: Light::Directional {
            to_light: light.normalize(),
            radius: AngularRadius::from_deg(0.267, "test").unwrap(),
        },
        view: View::Distant(view.normalize()),
    };
    let v = bake_all(&model, &set, &layer, 7);
    let m = set.texels.len() as f64;
    assert!(v.mean[0][1] > 0.0, "geometry must sparkle");
    for c in 0..3 {
        let (mut s1, mut s2, mut analytic) = (0.0, 0.0, 0.0);
        for (l, mean) in v.luminance.iter().zip(&v.mean) {
            // One geometry, up to the f32 rounding of the rotated, interpolated normals.
            assert!((mean[c] / v.mean[0][c] - 1.0).abs() < 1e-4, "a flat plane has one geometry");
            s1 += l[c] as f64;
            s2 += (l[c] as f64).powi(2);
            analytic += mean[c] as f64;
        }
        let (mean, analytic) = (s1 / m, analytic / m);
        let se = ((s2 / m - mean * mean) / (m - 1.0)).sqrt();
        let z = (mean - analytic) / se;
        assert!(z.abs() < 4.0, "channel {c}: map mean {mean} vs analytic {analytic} ({z:.2} se)");
    }
    let n_mean = v.sparkles / m;
    // Per-texel <N> from the model at the plane's geometry.
    let normal = (rotation * Vec3::Y).as_dvec3();
    let t = set.texels[0];
    let expected = model
        .cell(&CellGeometry {
            normal,
            to_light: light.normalize(),
            to_view: view.normalize(),
            light_radius: 0.267f64.to_radians(),
            area_m2: t.area_m2 as f64,
            double_sided: false,
        })
        .unwrap()
        .expected_count;
    assert!((v.max_expected / expected - 1.0).abs() < 1e-4);
    let var = if expected < 0.1 { expected * (1.0 - expected) } else { expected };
    let z = (n_mean - expected) / (var / m).sqrt();
    assert!(z.abs() < 4.0, "mean count {n_mean} vs {expected} ({z:.2} se)");
}

#[test]
fn flat_plane_map_mean_is_the_analytic_mean() {
    plane_identity(Quat::IDENTITY, DVec3::new(-0.5, 1.0, 0.1), DVec3::new(0.45, 1.0, -0.05));
}

#[test]
fn tilted_plane_map_mean_is_the_analytic_mean() {
    let r = Quat::from_rotation_x(0.6) * Quat::from_rotation_z(-0.3);
    let n = (r * Vec3::Y).as_dvec3();
    // Light and view mirrored about the tilted normal, a little off the exact mirror.
    let light = (n + DVec3::new(0.4, 0.0, 0.2)).normalize();
    let view = (2.0 * light.dot(n) * n - light + DVec3::new(0.0, 0.03, 0.0)).normalize();
    plane_identity(r, light, view);
}

/// The table over normals changes no sparkle (it only skips texels that certainly draw none)
/// and moves the mean by at most its interpolation bound, `(step / sigma)^2 / 8` in the log.
/// One layer baked with the default table over normals and with every texel exact.
fn with_and_without_table(paint: &Paint, set: &TexelSet, layer: &Layer) -> (PerTexel, PerTexel) {
    let bake = |step: f64| {
        let model = Model::new(paint, Settings { normal_table_step: step, ..Settings::default() }).unwrap();
        bake_all(&model, set, layer, 7)
    };
    (bake(Settings::default().normal_table_step), bake(0.0))
}

/// Bakes `paint` on the 256² sphere under the sun with and without the table over normals,
/// asserts that the sparkles are bit for bit the same, and returns the largest relative error of
/// the mean and the number of texels whose mean the table gave, wherever the mean is at least
/// 1e-3 of the layer's peak (in the far tail the log of the piecewise-linear P table is not
/// smooth, but there the mean is negligible).
fn table_against_exact(paint: &Paint, case: &str) -> (f64, usize) {
    let set = rasterize(&uv_mesh(shapes::sphere(0.5, 64), Quat::IDENTITY), 256, 0);
    let (light, view) = (DVec3::new(0.6, 0.8, 0.2).normalize(), DVec3::new(-0.3, 0.5, 0.8).normalize());
    let layer = Layer {
        light: Light::Directional { to_light: light, radius: AngularRadius::from_deg(0.267, "test").unwrap() },
        view: View::Distant(view),
    };
    let (tabled, exact) = with_and_without_table(paint, &set, &layer);
    assert!(exact.sparkles > 100.0, "{case}: too few sparkles to compare: {}", exact.sparkles);
    assert_eq!(tabled.sparkles, exact.sparkles, "{case}: the table lost sparkles");
    assert!(tabled.luminance == exact.luminance, "{case}: the table changed a sparkle");
    let peak = exact.mean.iter().flatten().fold(0.0f32, |a, &b| a.max(b)) as f64;
    let (mut worst, mut tabled_texels) = (0.0f64, 0);
    for (&t, &e) in tabled.mean.iter().flatten().zip(exact.mean.iter().flatten()) {
        if e as f64 >= 1e-3 * peak {
            worst = worst.max((t as f64 / e as f64 - 1.0).abs());
            tabled_texels += usize::from(t != e);
        }
    }
    (worst, tabled_texels)
}

#[test]
fn normal_table_keeps_the_exact_sparkles_and_bounds_the_mean_error() {
    let step = Settings::default().normal_table_step;
    let (worst, _) = table_against_exact(&paint::preset("silver").unwrap(), "silver");
    let bound = step * step / 8.0;
    assert!(worst > 0.0 && worst < bound, "mean error {worst:e} against the bound {bound:e}");
}

/// Orientation tables with a feature narrower than two table steps away from beta = 0 (a ring),
/// a narrow core on a broad pedestal, and a binder of index 0.7 (total internal reflection near
/// the critical angle): the table over normals decides "certainly none" only from a rigorous
/// bound, so the sparkles are bit for bit those of exact evaluation, and the mean is within
/// its stated error: (step / width)² / 2 for a table, / 8 for a Gaussian.
#[test]
fn normal_table_keeps_the_exact_sparkles_for_any_table_and_index() {
    let deg = |d: &[f64]| d.iter().map(|x| x.to_radians()).collect::<Vec<_>>();
    // A ring 0.5 degree wide at 5 degrees on a faint pedestal to 30 degrees: the table's step
    // (1/16 of the density's root-mean-square angle) is wider than the ring.
    let ring =
        Orientation::Table { beta_rad: deg(&[0.0, 4.75, 5.0, 5.25, 30.0]), density: vec![0.02, 0.02, 1.0, 0.02, 0.02] };
    let measured = Orientation::Table {
        beta_rad: deg(&[0.0, 0.5, 1.0, 2.0, 10.0, 20.0, 30.0]),
        density: vec![40.0, 30.0, 1.0, 0.8, 0.5, 0.1, 0.0],
    };
    let silver = paint::preset("silver").unwrap();
    let cases = [
        ("ring", Paint { orientation: ring, ..silver.clone() }),
        ("core on a pedestal", Paint { orientation: measured, ..silver.clone() }),
        ("index 0.7", Paint { ior: 0.7, ..silver.clone() }),
    ];
    let step = Settings::default().normal_table_step;
    for (case, paint) in &cases {
        let (worst, tabled_texels) = table_against_exact(paint, case);
        let stated = step * step / if matches!(paint.orientation, Orientation::Table { .. }) { 2.0 } else { 8.0 };
        assert!(worst < stated, "{case}: mean error {worst:e} against the stated {stated:e}");
        // Above 1e-3 of the peak, the core's kinks leave no cell smooth enough, and at index
        // 0.7 the flake normal turns about 3 times faster than the paint normal here, so there
        // is no table: those texels are all exact. The ring's pedestal is tabled.
        if *case == "ring" {
            assert!(tabled_texels > 1000, "{case}: only {tabled_texels} texels took the table's mean");
        }
    }
}

/// Drawn and analytic green energy summed over two regions of texels (`region` gives 0 or 1),
/// with the variance of the drawn sum (each texel compound Poisson: `<N> E[L_k²]`) and the
/// texel count: `(drawn, analytic, variance, texels)`.
fn energies(
    model: &Model,
    set: &TexelSet,
    layer: &Layer,
    v: &PerTexel,
    region: impl Fn(&sparklebake::raster::Texel) -> usize,
) -> [(f64, f64, f64, f64); 2] {
    let (Light::Directional { to_light, radius }, View::Distant(to_view)) = (layer.light, layer.view) else {
        panic!("a distant light and view")
    };
    let mut regions = [(0.0, 0.0, 0.0, 0.0); 2];
    for (i, t) in set.texels.iter().enumerate() {
        let g = CellGeometry {
            normal: t.normal.as_dvec3(),
            to_light,
            to_view,
            light_radius: radius.rad(),
            area_m2: t.area_m2 as f64,
            double_sided: false,
        };
        let Some(cell) = model.cell(&g) else { continue };
        let r = &mut regions[region(t)];
        r.0 += v.luminance[i][1] as f64;
        r.1 += cell.mean()[1];
        r.2 += cell.mean()[1].powi(2) * model.second_moment_ratio(&cell)[1] / cell.expected_count;
        r.3 += 1.0;
    }
    regions
}

/// The identity holds on meshes without UVs that sparklebake unwraps (a sphere cut into many
/// projected charts, the curved panel as one stretched chart): the drawn energy over the whole
/// atlas is the analytic energy within 4 standard errors, and the cells' areas add up to the
/// mesh's area.
#[test]
fn unwrapped_meshes_keep_the_identity() {
    let paint = paint::preset("silver").unwrap();
    let model = Model::new(&paint, Settings::default()).unwrap();
    let (light, view) = (DVec3::new(0.3, 0.5, 0.9).normalize(), DVec3::new(-0.2, 0.3, 0.9).normalize());
    let layer = Layer {
        light: Light::Directional { to_light: light, radius: AngularRadius::from_deg(2.0, "test").unwrap() },
        view: View::Distant(view),
    };
    for (name, s) in [("sphere", shapes::sphere(0.5, 48)), ("panel", shapes::panel(1.1, 0.7, 2.2, 3.5, 20))] {
        let mut mesh = sparklebake::mesh::Mesh {
            positions: s.positions,
            normals: s.normals,
            triangles: s.triangles,
            ..Default::default()
        };
        // The sphere's poles have triangles of no area, which loading drops.
        let p = mesh.positions.clone();
        mesh.triangles.retain(|t| {
            let [a, b, c] = t.map(|i| p[i as usize]);
            (b - a).cross(c - a).length() > 1e-9
        });
        let area: f64 = mesh
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| p[i as usize].as_dvec3());
                0.5 * (b - a).cross(c - a).length()
            })
            .sum();
        let uv = sparklebake::unwrap::unwrap(&mesh, 384, 4);
        let set = rasterize(&uv, 384, 0);
        assert!((set.area_m2() / area - 1.0).abs() < 0.01, "{name}: cells hold {} of {area} m²", set.area_m2());
        let v = bake_all(&model, &set, &layer, 11);
        let [(drawn, analytic, var, _), _] = energies(&model, &set, &layer, &v, |_| 0);
        let z = (drawn - analytic) / var.sqrt();
        assert!(analytic > 0.0 && z.abs() < 4.0, "{name}: drawn {drawn} vs analytic {analytic} ({z:.2} se)");
    }
}

#[test]
fn sphere_mean_peaks_where_the_normal_is_the_half_vector() {
    let paint = paint::preset("silver").unwrap();
    let model = Model::new(&paint, Settings::default()).unwrap();
    let set = rasterize(&uv_mesh(shapes::sphere(0.5, 64), Quat::IDENTITY), 256, 0);
    let (light, view) = (DVec3::new(0.6, 0.8, 0.2).normalize(), DVec3::new(-0.3, 0.5, 0.8).normalize());
    let layer = Layer {
        light: Light::Directional { to_light: light, radius: AngularRadius::from_deg(0.267, "test").unwrap() },
        view: View::Distant(view),
    };
    let v = bake_all(&model, &set, &layer, 1);
    // The mean is f cos theta': the cosine pulls its peak towards the light by a few degrees.
    // f itself is symmetric in light and view, so it peaks where the normal is the half vector.
    let f = |i: usize| v.mean[i][1] as f64 / set.texels[i].normal.as_dvec3().dot(light).max(1e-9);
    let peak = (0..set.texels.len()).max_by(|&a, &b| f(a).total_cmp(&f(b))).unwrap();
    let half = (light + view).normalize();
    let angle = set.texels[peak].normal.as_dvec3().dot(half).acos().to_degrees();
    // Neighbouring texels differ in normal by about 1.4 degrees.
    assert!(angle < 1.5, "f peaks {angle} degrees from the half vector");
    let (mean_peak, _) = v.mean.iter().enumerate().max_by(|a, b| a.1[1].total_cmp(&b.1[1])).unwrap();
    let n = set.texels[mean_peak].normal.as_dvec3();
    assert!(
        n.dot(half).acos().to_degrees() < 6.0 && n.dot(light) > half.dot(light),
        "mean peak is pulled towards the light"
    );
    // The sparkles follow the mean: inside and outside a 20 degree cone around the half vector
    // the drawn energy matches the analytic energy within 4 standard errors.
    let cos_cone = 20f64.to_radians().cos();
    let regions = energies(&model, &set, &layer, &v, |t| usize::from(t.normal.as_dvec3().dot(half) < cos_cone));
    for (k, (drawn, analytic, var, _)) in regions.iter().enumerate() {
        let z = (drawn - analytic) / var.sqrt();
        assert!(*analytic > 0.0 && z.abs() < 4.0, "region {k}: drawn {drawn} vs analytic {analytic} ({z:.2} se)");
    }
    let per_texel = regions.map(|r| r.1 / r.3);
    assert!(per_texel[0] > 3.0 * per_texel[1], "the highlight is not brighter: {per_texel:?}");
}

#[test]
fn mesh_without_uvs_unwraps_bakes_and_round_trips() {
    let dir = scratch("unwrap");
    let out = dir.join("panel.exr");
    let stdout = run_ok(bin().args(["bake", "--mesh", "meshes/panel.glb", "--resolution", "256", "--out"]).arg(&out));
    assert!(stdout.contains("baked"), "{stdout}");
    let input = sparklebake::mesh::load(Path::new("meshes/panel.glb")).unwrap();
    assert!(input.uv_sets.is_empty());
    let baked = sparklebake::mesh::load(&dir.join("panel.glb")).unwrap();
    assert_eq!(baked.triangles.len(), input.triangles.len());
    let uvs = baked.uvs(0).expect("the written mesh has TEXCOORD_0");
    assert!(uvs.iter().all(|uv| uv.x >= 0.0 && uv.x <= 1.0 && uv.y >= 0.0 && uv.y <= 1.0));
    // The written UVs address the atlas: re-baking with them covers as many texels.
    let exr = read_exr(&out).unwrap();
    let coverage = exr.channel("A").unwrap();
    let cells = coverage.iter().filter(|&&a| a > 0.0).count();
    assert!(cells > 256 * 256 / 3, "only {cells} cells");
    for name in ["R", "G", "B", "N", "mean.R", "mean.G", "mean.B", "A"] {
        assert!(exr.channel(name).unwrap().iter().all(|x| x.is_finite() && *x >= 0.0), "channel {name}");
    }
    let meta = exr.metadata.unwrap();
    assert!(meta.contains("\"paint\": \"silver\"") && meta.contains("\"seed\": 1"), "{meta}");
    assert!(dir.join("panel.png").is_file() && dir.join("panel.json").is_file());
    // The sidecar and the summary say which UVs were used and why.
    let sidecar: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("panel.json")).unwrap()).unwrap();
    let uv = &sidecar["uv"];
    assert_eq!(uv["source"], "unwrap", "{uv}");
    assert!(uv["set"].is_null() && uv["reason"].as_str().unwrap().contains("no TEXCOORD_0"), "{uv}");
    assert_eq!(uv["charts"], 1);
    let utilization = uv["utilization"].as_f64().unwrap();
    assert!((utilization - cells as f64 / (256.0 * 256.0)).abs() < 1e-9 && utilization > 0.85, "{uv}");
    assert!(uv["density_spread"].as_f64().unwrap() < 0.25, "{uv}");
    assert!(stdout.contains("uv unwrap (the mesh has no TEXCOORD_0; unwrapped; 1 charts"), "{stdout}");
    let again = dir.join("again.exr");
    run_ok(
        bin()
            .args(["bake", "--uv", "existing", "--resolution", "256", "--mesh"])
            .arg(dir.join("panel.glb"))
            .arg("--out")
            .arg(&again),
    );
    let sidecar: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("again.json")).unwrap()).unwrap();
    assert_eq!((&sidecar["uv"]["source"], &sidecar["uv"]["set"]), (&"existing".into(), &0.into()));
    let cells_again = read_exr(&again).unwrap().channel("A").unwrap().iter().filter(|&&a| a > 0.0).count();
    assert!((cells_again as f64 / cells as f64 - 1.0).abs() < 0.01, "{cells_again} vs {cells}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn output_bytes_do_not_depend_on_the_thread_count() {
    let dir = scratch("threads");
    for threads in ["1", "2"] {
        let out = dir.join(format!("t{threads}.exr"));
        run_ok(
            bin()
                .args(["bake", "--mesh", "meshes/sphere.glb", "--resolution", "128", "--threads", threads, "--out"])
                .arg(&out),
        );
    }
    for ext in ["exr", "glb", "png", "json"] {
        let a = std::fs::read(dir.join(format!("t1.{ext}"))).unwrap();
        let b = std::fs::read(dir.join(format!("t2.{ext}"))).unwrap();
        assert!(a == b, "{ext} differs between 1 and 2 threads");
    }
    let n: f32 = read_exr(&dir.join("t1.exr")).unwrap().channel("N").unwrap().iter().sum();
    assert!(n > 0.0, "the scene must draw sparkles for the comparison to mean anything");
    std::fs::remove_dir_all(&dir).ok();
}

/// Baking band by band gives the whole atlas's values to the bit, whatever the band height: on a
/// mesh with flat facets (the memo) beside smooth ones (the table over normals), with a gutter
/// that reaches across bands, in both flake modes.
#[test]
fn bands_bake_the_same_values_as_the_whole_atlas() {
    use sparklebake::bake::{Scratch, bake_band};
    use sparklebake::raster::Rasterizer;
    use sparklebake::sparkle::FlakeGrid;
    // A sphere whose lower half is faceted: every triangle there has its own face normal. With
    // its UVs transposed, the seam (normals of every latitude, the highlight's among them) runs
    // along the top and bottom rows, so gutter pixels of one band repeat smooth cells of the
    // next, which take the table's batched path there and its one-texel path here.
    // 2 cm across, so that texels of 0.4 mm hold few flakes: most certainly draw none and take
    // the table's mean, the others are exact.
    let s = shapes::sphere(0.01, 16);
    let model = Model::new(&paint::preset("silver").unwrap(), Settings::default()).unwrap();
    let res = 150u32;
    for transposed in [false, true] {
        let layer = Layer {
            light: Light::Directional {
                to_light: DVec3::new(0.3, 1.0, 0.2).normalize(),
                radius: AngularRadius::from_deg(2.0, "test").unwrap(),
            },
            view: View::Distant(DVec3::new(-0.2, 1.0, 0.4).normalize()),
        };
        let (mut positions, mut normals, mut uvs, mut triangles) = (vec![], vec![], vec![], vec![]);
        let suv = s.uvs.as_ref().unwrap();
        for tri in &s.triangles {
            let p = tri.map(|i| s.positions[i as usize]);
            let face = (p[1] - p[0]).cross(p[2] - p[0]).normalize();
            let faceted = p.iter().all(|q| q.y < 0.0);
            for &i in tri {
                triangles.push(positions.len() as u32);
                positions.push(s.positions[i as usize]);
                normals.push(if faceted { face } else { s.normals[i as usize] });
                let uv = suv[i as usize] * 0.9 + glam::Vec2::splat(0.05);
                uvs.push(if transposed { glam::Vec2::new(uv.y, uv.x) } else { uv });
            }
        }
        let triangles: Vec<[u32; 3]> = triangles.chunks(3).map(|t| [t[0], t[1], t[2]]).collect();
        let mesh = UvMesh { positions, normals, uvs, triangles, source: UvSource::Existing { set: 0 } };
        let whole = rasterize(&mesh, res, 4);
        assert!(whole.gutter.len() > 500);
        for flakes in [Flakes::Independent, Flakes::Coherent(FlakeGrid::for_light(2f64.to_radians(), 1.5))] {
            let draw = Draw { seed: 5, flakes, double_sided: false, half: false };
            let want = bake_layer(&model, &whole, &layer, 3, &Quantity::ALL, &draw, &mut Scratch::default());
            assert!(want.stats.sparkles > 20.0, "{flakes:?}: too few sparkles to compare ({})", want.stats.sparkles);
            let raster = Rasterizer::new(&mesh, res, 4);
            let setup = draw.setup(&model, &layer, 3, &Quantity::ALL);
            for height in [5u32, 64] {
                let mut scratch = Scratch::default();
                for y0 in (0..res).step_by(height as usize) {
                    let rows = y0..(y0 + height).min(res);
                    let band =
                        bake_band(&model, &raster.band(rows.clone()), &setup, &Quantity::ALL, &draw, &mut scratch);
                    let offset = (rows.start * res) as usize;
                    for ((q, got), (_, all)) in band.planes.iter().zip(&want.planes) {
                        for i in 0..got.len() {
                            assert_eq!(
                                got.get(i).to_bits(),
                                all.get(offset + i).to_bits(),
                                "{flakes:?}, bands of {height}, transposed {transposed}: {q:?} differs at pixel {}",
                                offset + i
                            );
                        }
                    }
                }
            }
        }
    }
}

/// `--debug-texel` bakes on the bake's own path: what it prints as written is, to the bit, what
/// the bake writes at that pixel, in every layer and mode (a cell, a gutter pixel, the normal
/// table's texels, coherent flakes across an array).
#[test]
fn debug_texel_prints_what_the_bake_writes() {
    use sparklebake::output::read_exr;
    let dir = scratch("debug-texel");
    let cases: [&[&str]; 2] = [
        &["--mesh", "meshes/sphere.glb", "--resolution", "48"],
        &["--mesh", "meshes/panel.glb", "--resolution", "48", "--light-set", "ring:40:3", "--layout", "files"],
    ];
    for (k, args) in cases.iter().enumerate() {
        let out = dir.join(format!("b{k}.exr"));
        run_ok(bin().arg("bake").args(*args).arg("--out").arg(&out));
        let mut checked = 0;
        for (x, y) in [(24, 24), (1, 1), (10, 30), (40, 7), (3, 44)] {
            let o = bin().arg("bake").args(*args).arg("--debug-texel").arg(format!("{x},{y}")).output().unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            let text = String::from_utf8_lossy(&o.stdout).into_owned();
            let layers: Vec<&str> = text.split("\nlayer ").skip(1).collect();
            for layer in layers {
                let name = layer.lines().next().unwrap();
                let file =
                    if args.contains(&"files") { out.with_file_name(format!("b{k}.{name}.exr")) } else { out.clone() };
                let img = read_exr(&file).unwrap();
                let written = layer.lines().find_map(|l| l.trim().strip_prefix("written")).unwrap();
                for pair in written.split_whitespace() {
                    let (q, v) = pair.split_once('=').unwrap();
                    let got = img.channel(q).unwrap()[(y * img.width + x) as usize];
                    assert_eq!(
                        v.parse::<f32>().unwrap().to_bits(),
                        got.to_bits(),
                        "{args:?} {x},{y} {name} {q}: {text}"
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked >= 5 * 7, "{args:?}: only {checked} values compared");
    }
    let o = bin().args(["bake", "--resolution", "48", "--debug-texel", "48,0"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("outside the 48x48 atlas"));
    std::fs::remove_dir_all(&dir).ok();
}

/// A paint so sparse that its whole map lies near the bottom of the half-float range: the bake
/// warns, naming --float, and records the count in the sidecar; with --float it does not.
#[test]
fn half_float_underflow_is_reported_with_the_fix() {
    let dir = scratch("underflow");
    let paint = dir.join("faint.toml");
    let faint = "name = \"faint\"\n[flakes]\narea_per_volume_per_mm = 1e-5\ndiameter_um = 20.0\n\
                 orientation_sigma_deg = 10.0\nf0 = [0.9, 0.9, 0.9]\n[binder]\nior = 1.5\nthickness_um = 20.0\n";
    std::fs::write(&paint, faint).unwrap();
    let bake = |extra: &[&str], name: &str| {
        let out = bin()
            .args(["bake", "--resolution", "64", "--paint"])
            .arg(&paint)
            .arg("--out")
            .arg(dir.join(name))
            .args(extra)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let sidecar = std::fs::read_to_string(dir.join(name).with_extension("json")).unwrap();
        (String::from_utf8_lossy(&out.stderr).into_owned(), sidecar)
    };
    let (stderr, sidecar) = bake(&[], "half.exr");
    let line = stderr.lines().find(|l| l.contains("below the smallest half float"));
    assert!(line.is_some_and(|l| l.contains("--float")), "no underflow warning naming --float: {stderr}");
    assert!(sidecar.contains("\"underflow\""), "the sidecar does not record the underflow");
    let (stderr, sidecar) = bake(&["--float"], "float.exr");
    assert!(!stderr.contains("below the smallest half float"), "a warning with --float: {stderr}");
    assert!(!sidecar.contains("\"underflow\""));
}

/// A mirror-like paint (flakes aligned within 0.01 degrees) between a point-like light and its
/// mirror view: every cell's means and many of its sparkles pass the largest half float. The
/// count the half bake reports (its warning and the sidecar's `clamped`) is that of the values
/// past it in the cells of the same bake in single floats, every channel, and not of the gutter
/// that repeats them.
#[test]
fn half_float_overflow_is_counted_over_the_cells() {
    let dir = scratch("overflow");
    let paint = dir.join("mirror.toml");
    let mirror = "name = \"mirror\"\n[flakes]\narea_per_volume_per_mm = 500.0\ndiameter_um = 200.0\n\
                  orientation_sigma_deg = 0.01\nf0 = [0.9, 0.9, 0.9]\n[binder]\nior = 1.5\nthickness_um = 20.0\n";
    std::fs::write(&paint, mirror).unwrap();
    let bake = |extra: &[&str], name: &str| {
        let out = bin()
            .args(["bake", "--mesh", "meshes/plane.glb", "--uv", "unwrap", "--resolution", "64", "--paint"])
            .arg(&paint)
            .args(["--light-radius-deg", "0.001", "--light-dir", "0.3,1,0", "--view-dir", "-0.3,1,0", "--out"])
            .arg(dir.join(name))
            .args(extra)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let sidecar: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(name).with_extension("json")).unwrap()).unwrap();
        (String::from_utf8_lossy(&out.stderr).into_owned(), sidecar["layers"][0]["clamped"].as_u64().unwrap())
    };
    let (stderr, clamped) = bake(&[], "half.exr");
    let (_, clamped_float) = bake(&["--float"], "float.exr");
    let image = read_exr(&dir.join("float.exr")).unwrap();
    let coverage = image.channel("A").unwrap();
    let (mut in_cells, mut in_gutter) = (0u64, 0u64);
    for name in ["R", "G", "B", "N", "mean.R", "mean.G", "mean.B"] {
        for (x, a) in image.channel(name).unwrap().into_iter().zip(&coverage) {
            let over = u64::from(x > 65504.0);
            (in_cells, in_gutter) = if *a > 0.0 { (in_cells + over, in_gutter) } else { (in_cells, in_gutter + over) };
        }
    }
    assert!(
        in_cells > 3 * 3000 && in_gutter > 1000,
        "{in_cells} values past the half range in cells, {in_gutter} in the gutter"
    );
    assert_eq!(clamped, in_cells, "the half bake counted {clamped}");
    assert!(stderr.contains(&format!("{in_cells} values exceed the half-float range")), "{stderr}");
    assert_eq!(clamped_float, 0, "nothing is clamped in single floats");
    std::fs::remove_dir_all(&dir).ok();
}
