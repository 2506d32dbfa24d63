use super::*;
use crate::unwrap::UvSource;

/// A square of side `side` metres in the XZ plane, UVs covering `uv_lo..uv_hi`, two triangles.
fn square(side: f32, uv_lo: f32, uv_hi: f32) -> UvMesh {
    let s = side;
    UvMesh {
        positions: vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(s, 0.0, 0.0), Vec3::new(s, 0.0, s), Vec3::new(0.0, 0.0, s)],
        normals: vec![Vec3::Y; 4],
        uvs: vec![Vec2::new(uv_lo, uv_lo), Vec2::new(uv_hi, uv_lo), Vec2::new(uv_hi, uv_hi), Vec2::new(uv_lo, uv_hi)],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        source: UvSource::Existing { set: 0 },
    }
}

/// Each texel's position and normal are the barycentric interpolation at its centre, by the
/// textbook formula in double precision, on a skewed triangle far from the UV origin with
/// three different normals (clockwise in UV, so it is reordered).
#[test]
fn texels_interpolate_the_vertices_at_their_centres() {
    let normals =
        [Vec3::new(0.3, 1.0, 0.0), Vec3::new(-0.5, 0.8, 0.2), Vec3::new(0.1, 0.7, -0.6)].map(|n| n.normalize());
    let mesh = UvMesh {
        positions: vec![Vec3::new(1.0, 2.0, 3.0), Vec3::new(1.3, 2.1, 3.0), Vec3::new(1.1, 2.0, 3.4)],
        normals: normals.to_vec(),
        uvs: vec![Vec2::new(0.62, 0.91), Vec2::new(0.97, 0.55), Vec2::new(0.70, 0.52)],
        triangles: vec![[0, 1, 2]],
        source: UvSource::Existing { set: 0 },
    };
    let set = rasterize(&mesh, 512, 0);
    assert!(set.texels.len() > 10_000, "{}", set.texels.len());
    let p = mesh.uvs.iter().map(|uv| (*uv * 512.0).as_dvec2()).collect::<Vec<_>>();
    let cross = |a: glam::DVec2, b: glam::DVec2| a.x * b.y - a.y * b.x;
    let area2 = cross(p[1] - p[0], p[2] - p[0]);
    let mut worst = (0.0f64, 0.0f64);
    for t in &set.texels {
        let c = glam::DVec2::new((t.pixel % 512) as f64 + 0.5, (t.pixel / 512) as f64 + 0.5);
        let b = [cross(p[1] - c, p[2] - c), cross(p[2] - c, p[0] - c), cross(p[0] - c, p[1] - c)].map(|e| e / area2);
        assert!(b.iter().all(|&b| b >= -1e-9), "texel centre outside the triangle: {b:?}");
        let at = |v: &[Vec3]| (0..3).map(|k| v[k].as_dvec3() * b[k]).sum::<glam::DVec3>();
        worst.0 = worst.0.max((t.position.as_dvec3() - at(&mesh.positions)).length());
        worst.1 = worst.1.max((t.normal.as_dvec3() - at(&mesh.normals).normalize()).length());
    }
    // Single floats: about 1e-7 of the coordinates (metres) and of a unit normal.
    assert!(worst.0 < 2e-6 && worst.1 < 2e-6, "{worst:?}");
}

#[test]
fn full_square_gives_every_texel_once_with_the_right_area() {
    let set = rasterize(&square(2.0, 0.0, 1.0), 64, 0);
    assert_eq!(set.texels.len(), 64 * 64, "shared diagonal must not double or drop texels");
    assert_eq!(set.overlapping, 0);
    assert!((set.area_m2() - 4.0).abs() < 1e-3);
    for t in &set.texels {
        assert!((t.area_m2 - 4.0 / 4096.0).abs() < 1e-7);
        assert_eq!(t.coverage, 1.0);
        assert_eq!(t.normal, Vec3::Y);
    }
    // The texel at pixel (x, y) has its centre at uv ((x + 0.5) / 64, (y + 0.5) / 64).
    let t = set.texels[(10 * 64 + 3) as usize];
    assert!((t.position - Vec3::new(3.5 / 32.0, 0.0, 10.5 / 32.0)).length() < 1e-5);
}

#[test]
fn gutter_repeats_the_nearest_cell_and_stops_after_its_rings() {
    let set = rasterize(&square(1.0, 0.25, 0.75), 32, 2);
    assert_eq!(set.texels.len(), 16 * 16);
    // Two rings around a 16x16 block: 20^2 - 16^2 pixels.
    assert_eq!(set.gutter.len(), 20 * 20 - 16 * 16);
    for &(pix, src) in &set.gutter {
        let (x, y) = ((pix % 32) as i32, (pix / 32) as i32);
        let s = set.texels[src as usize].pixel;
        let (sx, sy) = ((s % 32) as i32, (s / 32) as i32);
        assert!((x - sx).abs() <= 2 && (y - sy).abs() <= 2);
    }
}

/// Bands of any height, pieced together, are the whole atlas: the same cells, and every
/// gutter pixel repeating the same cell, even where the gutter reaches across bands.
#[test]
fn bands_piece_together_into_the_whole_atlas() {
    let s = crate::shapes::sphere(0.5, 12);
    let m = UvMesh {
        positions: s.positions,
        normals: s.normals,
        // Shrunk into the middle, so that the gutter has room on every side.
        uvs: s.uvs.unwrap().into_iter().map(|uv| uv * 0.8 + Vec2::splat(0.1)).collect(),
        triangles: s.triangles,
        source: UvSource::Existing { set: 0 },
    };
    let whole = rasterize(&m, 100, 4);
    assert!(whole.gutter.len() > 100 && whole.texels.len() > 3000);
    let r = Rasterizer::new(&m, 100, 4);
    // One first pass shared by bands (as the bake's windows share one) or a band's own.
    let shared = r.first_pass(0..100, true);
    // One set reused by every band, as the pass reuses one: its bands grow and shrink.
    let mut reused = TexelSet::default();
    for height in [1u32, 45, 7, 32] {
        let (mut cells, mut gutter, mut overlapping) = (Vec::new(), Vec::new(), 0);
        for y0 in (0..100).step_by(height as usize) {
            let band = r.band(y0..(y0 + height).min(100));
            let cut = r.band_of(&shared, y0..(y0 + height).min(100));
            assert!(
                (&cut.texels, &cut.gutter, &cut.core, cut.overlapping)
                    == (&band.texels, &band.gutter, &band.core, band.overlapping),
                "band height {height} at {y0}: the shared first pass gives other cells"
            );
            r.band_into(&shared, y0..(y0 + height).min(100), &mut reused);
            assert!(
                (&reused.texels, &reused.gutter, &reused.core, reused.overlapping, &reused.flat_run, &reused.rows)
                    == (&band.texels, &band.gutter, &band.core, band.overlapping, &band.flat_run, &band.rows),
                "band height {height} at {y0}: a reused set gives other cells"
            );
            // Outside its rows a band makes only the cells its gutter repeats and their
            // covered neighbours in the row.
            let sources: Vec<u32> = band.gutter.iter().map(|&(_, s)| band.texels[s as usize].pixel).collect();
            for (i, t) in band.texels.iter().enumerate() {
                if !band.core.contains(&i) {
                    let near = |s: &u32| s / 100 == t.pixel / 100 && s.abs_diff(t.pixel) <= 1;
                    assert!(sources.iter().any(near), "band height {height}: cell {} is not needed", t.pixel);
                }
            }
            cells.extend_from_slice(band.cells());
            gutter.extend(band.gutter.iter().map(|&(pix, src)| (pix, band.texels[src as usize])));
            overlapping += band.overlapping;
        }
        assert!(cells == whole.texels, "band height {height}: cells differ");
        let want: Vec<(u32, Texel)> = whole.gutter.iter().map(|&(p, s)| (p, whole.texels[s as usize])).collect();
        assert!(gutter == want, "band height {height}: gutter differs");
        assert_eq!(overlapping, whole.overlapping);
    }
}

/// `flat_run` marks a texel whose normal is a row neighbour's, bit for bit, and a band marks its
/// cells, and the cells its gutter repeats, as the whole atlas does.
#[test]
fn flat_runs_are_the_same_in_every_band() {
    // A flat square beside a smooth sphere: long flat runs, and texels on none.
    let sphere = crate::shapes::sphere(0.5, 12);
    let flat = square(1.0, 0.05, 0.45);
    let offset = flat.positions.len() as u32;
    let m = UvMesh {
        positions: [flat.positions, sphere.positions].concat(),
        normals: [flat.normals, sphere.normals].concat(),
        uvs: [flat.uvs, sphere.uvs.unwrap().into_iter().map(|uv| uv * 0.4 + Vec2::splat(0.5)).collect()].concat(),
        triangles: flat.triangles.into_iter().chain(sphere.triangles.iter().map(|t| t.map(|v| v + offset))).collect(),
        source: UvSource::Existing { set: 0 },
    };
    let whole = rasterize(&m, 100, 4);
    let marked = whole.flat_run.iter().filter(|&&f| f).count();
    assert!(marked > 1000 && marked + 500 < whole.texels.len(), "{marked} of {} marked", whole.texels.len());
    for (i, t) in whole.texels.iter().enumerate() {
        let beside = |j: usize| {
            whole.texels.get(j).is_some_and(|n| {
                n.normal == t.normal && n.pixel / 100 == t.pixel / 100 && n.pixel.abs_diff(t.pixel) == 1
            })
        };
        assert_eq!(whole.flat_run[i], (i > 0 && beside(i - 1)) || beside(i + 1), "texel {}", t.pixel);
    }
    let by_pixel: std::collections::HashMap<u32, bool> =
        whole.texels.iter().zip(&whole.flat_run).map(|(t, &f)| (t.pixel, f)).collect();
    let r = Rasterizer::new(&m, 100, 4);
    let shared = r.first_pass(0..100, true);
    // One set reused by every band, as the pass reuses one.
    let mut reused = TexelSet::default();
    for height in [1u32, 32, 7] {
        for y0 in (0..100).step_by(height as usize) {
            let band = r.band(y0..(y0 + height).min(100));
            let sources = band.gutter.iter().map(|&(_, src)| src as usize);
            for i in band.core.clone().chain(sources) {
                let pixel = band.texels[i].pixel;
                assert_eq!(band.flat_run[i], by_pixel[&pixel], "band height {height}: texel {pixel}");
            }
            r.band_into(&shared, y0..(y0 + height).min(100), &mut reused);
            assert!(reused.flat_run == band.flat_run, "band height {height} at {y0}: a reused set marks others");
        }
    }
}

/// A sphere's atlas (`segments` around, UVs moved by `uv`) with every seventh triangle laid
/// twice: overlaps, and most texels on edges.
fn sphere_laid_twice(segments: u32, uv: impl Fn(Vec2) -> Vec2) -> UvMesh {
    let s = crate::shapes::sphere(0.5, segments);
    let mut triangles = s.triangles.clone();
    triangles.extend(s.triangles.iter().step_by(7).copied());
    UvMesh {
        positions: s.positions,
        normals: s.normals,
        uvs: s.uvs.unwrap().into_iter().map(uv).collect(),
        triangles,
        source: UvSource::Existing { set: 0 },
    }
}

#[test]
fn overlapping_uvs_are_counted() {
    let mut m = square(1.0, 0.0, 1.0);
    m.triangles.push([0, 1, 2]);
    let set = rasterize(&m, 16, 0);
    assert_eq!(set.texels.len(), 256);
    assert!(set.overlapping > 100, "{}", set.overlapping);
    // The probe of `--uv auto` counts the same without making the cells.
    assert_eq!(Rasterizer::new(&m, 16, 0).claims(), (set.texels.len(), set.overlapping));
    // And where only part of the mesh overlaps, on a resolution across several bins.
    let mut half = square(1.0, 0.3, 0.8);
    half.triangles.push([0, 1, 2]);
    let whole = rasterize(&half, 100, 0);
    assert_eq!(Rasterizer::new(&half, 100, 0).claims(), (whole.texels.len(), whole.overlapping));
    // And on a sphere's atlas with every seventh triangle laid twice, where most texels are
    // on edges and slivers pass between texel centres and subsamples: the probe's claims
    // (without counting subsamples) are the cells' and overlaps of the full pass.
    let sphere = sphere_laid_twice(90, |uv| uv);
    // A sliver along a row of texel centres, between two rows of subsamples: it covers
    // centres but no subsample, so it claims nothing.
    let mut sliver = square(1.0, 0.0, 1.0);
    sliver.uvs = vec![Vec2::new(0.1, 0.1049), Vec2::new(0.9, 0.1049), Vec2::new(0.5, 0.1052), Vec2::ZERO];
    sliver.triangles = vec![[0, 1, 2]];
    assert_eq!(rasterize(&sliver, 100, 0).texels.len(), 0);
    assert_eq!(Rasterizer::new(&sliver, 100, 0).claims(), (0, 0));
    for res in [300, 512] {
        let whole = rasterize(&sphere, res, 0);
        assert!(whole.overlapping > 1000, "{}", whole.overlapping);
        assert_eq!(Rasterizer::new(&sphere, res, 0).claims(), (whole.texels.len(), whole.overlapping));
    }
}

/// Without the coverage count the bands have the same cells (but for `coverage`, then 0), gutter
/// and overlaps: on a sphere's atlas with every seventh triangle laid twice (overlaps, most texels
/// on edges), with a gutter, and on a sliver that covers texel centres but no subsample, alone
/// and inside a chart (every edge of it shared, so that the count takes its texels whole).
#[test]
fn a_raster_without_coverage_makes_the_same_cells() {
    let sphere = sphere_laid_twice(60, |uv| uv * 0.9 + Vec2::splat(0.05));
    let mut sliver = square(1.0, 0.0, 1.0);
    sliver.uvs = vec![Vec2::new(0.1, 0.1049), Vec2::new(0.9, 0.1049), Vec2::new(0.5, 0.1052), Vec2::new(0.2, 0.5)];
    sliver.triangles = vec![[0, 1, 2], [3, 0, 2]];
    let mut inside = sliver.clone();
    inside.uvs.extend([Vec2::new(0.5, 0.0), Vec2::new(0.7, 0.3), Vec2::new(0.3, 0.3)]);
    inside.positions.extend([Vec3::new(0.5, 0.2, 0.0), Vec3::new(0.7, 0.3, 0.9), Vec3::new(0.2, 0.4, 0.8)]);
    inside.normals.extend([Vec3::Y; 3]);
    inside.triangles = vec![[0, 1, 2], [0, 4, 1], [1, 2, 5], [2, 0, 6]];
    let (mut partial, mut cells) = (0, 0);
    for (m, res) in [(&sphere, 700), (&sliver, 100), (&inside, 100)] {
        let (counted, uncounted) = (Rasterizer::new(m, res, 3), Rasterizer::new(m, res, 3).without_coverage());
        for y0 in (0..res).step_by(64) {
            let rows = y0..(y0 + 64).min(res);
            let (a, b) = (counted.band(rows.clone()), uncounted.band(rows));
            assert!(b.texels.iter().all(|t| t.coverage == 0.0));
            let blank = |t: &Texel| Texel { coverage: 0.0, ..*t };
            assert!(a.texels.iter().map(blank).eq(b.texels.iter().copied()), "rows from {y0}: other cells");
            assert_eq!((&a.gutter, &a.core, a.overlapping), (&b.gutter, &b.core, b.overlapping));
            partial += a.cells().iter().filter(|t| t.coverage < 1.0).count();
            cells += a.cells().len();
        }
    }
    assert!(partial > 300 && cells > 300_000, "{partial} partly covered cells of {cells}");
}

#[test]
fn partial_texels_have_fractional_coverage() {
    // A square covering uv 0.25..0.75 of a 10-texel atlas: its border runs through texel middles.
    let set = rasterize(&square(1.0, 0.25, 0.75), 10, 0);
    let total: f32 = set.texels.iter().map(|t| t.coverage).sum();
    assert!(set.texels.iter().any(|t| t.coverage < 1.0));
    // The border runs through texel centres 2.5 and 7.5: the top-left rule makes cells of one
    // side's half texels (coverage 1/2) and not the other's, so 4.5 x 4.5 texels are counted.
    assert_eq!(set.texels.len(), 25);
    assert_eq!(total, 20.25);
}

/// `span` leaves out only texels that the corner test finds empty and whose centre no edge
/// admits, and `inner` takes only texels that it finds wholly covered with their centre
/// inside: on every row of a sphere's atlas at 2048, of a sixth of it at the largest
/// resolution (where rounding is coarsest), and of slivers at every angle there.
#[test]
fn span_and_inner_decide_as_the_corner_test() {
    let sphere = crate::shapes::sphere(0.5, 90);
    let mesh = |uvs: Vec<Vec2>, triangles: Vec<[u32; 3]>| UvMesh {
        positions: uvs.iter().map(|uv| uv.extend(1.0)).collect(),
        normals: vec![Vec3::Z; uvs.len()],
        uvs,
        triangles,
        source: UvSource::Existing { set: 0 },
    };
    let mut far = sphere.triangles.iter().step_by(6).copied().collect::<Vec<_>>();
    let mut uvs = sphere.uvs.clone().unwrap();
    for k in 0..3000u32 {
        let (angle, at) =
            (k as f32 * 0.0137, Vec2::new(0.1 + (k % 60) as f32 * 0.0151, 0.05 + (k / 60) as f32 * 0.0181));
        let (dir, across) = (Vec2::from_angle(angle), Vec2::from_angle(angle).perp() * (0.05 + (k % 7) as f32 * 0.4));
        let n = uvs.len() as u32;
        uvs.extend([at, at + dir * 6.0 / 16384.0, at + (dir * 3.0 + across) / 16384.0]);
        far.push([n, n + 1, n + 2]);
    }
    let cases = [(mesh(sphere.uvs.clone().unwrap(), sphere.triangles.clone()), 2048), (mesh(uvs, far), 16384)];
    let (mut tested, mut rows, mut partial) = (0usize, 0usize, 0usize);
    for (m, res) in cases {
        let r = Rasterizer::new(&m, res, 0);
        for t in &r.tris {
            for y in t.lo.y as usize..t.hi.y as usize {
                let (span, (i0, i1)) = (t.span(y as f32), t.inner(y as f32));
                let (x0, x1) = span.unwrap_or((0, 0));
                assert!(i0 >= i1 || (x0 <= i0 && i1 <= x1), "inner {i0}..{i1} outside span {x0}..{x1}");
                for x in (t.lo.x as usize).saturating_sub(2)..t.hi.x as usize + 2 {
                    let corner = Vec2::new(x as f32, y as f32);
                    let (count, centre) = (
                        coverage(&t.edges, &edge::RowTerms::new(&t.edges, y as f32), x as f32),
                        t.edges.iter().all(|e| e.inside(corner + Vec2::splat(0.5))),
                    );
                    if !(x0..x1).contains(&x) {
                        assert!(count == 0 && !centre, "texel {x},{y} left out of {x0}..{x1} has {count} subsamples");
                    } else if (i0..i1).contains(&x) {
                        assert!(count == 16 && centre, "texel {x},{y} taken as inside has {count} subsamples");
                    } else {
                        tested += 1;
                        partial += usize::from(count > 0 && count < 16);
                    }
                }
                rows += 1;
            }
        }
    }
    // Beyond the partly covered texels, those that the triangle's extent in the row touches
    // but no subsample of is covered (about one a row here), and a quarter of a texel a row
    // for the margins (a whole texel each side gave 4.7 a row).
    assert!(
        rows > 800_000 && tested - partial < 2 * rows,
        "{tested} texels corner-tested on {rows} rows, {partial} partly covered"
    );
}

/// Texels whose shading normals cancel take the face normal: with the normals of the square's
/// first triangle all zero and the fourth vertex's tilted, the first triangle's texels carry
/// its face normal and the second's the tilted one, side by side in runs of every length and
/// phase (the cells are made four at a time).
#[test]
fn cancelled_normals_take_the_face_normal() {
    let tilted = Vec3::new(1.0, 1.0, 0.0).normalize();
    for res in [64, 61, 37, 30] {
        let mut m = square(1.0, 0.0, 1.0);
        m.normals = vec![Vec3::ZERO, Vec3::ZERO, Vec3::ZERO, tilted];
        let [a, b, c] = [0, 1, 2].map(|i| m.positions[i]);
        let face = (b - a).cross(c - a).normalize();
        let set = rasterize(&m, res, 0);
        let (mut faced, mut interpolated) = (0, 0);
        for t in &set.texels {
            if t.normal == face {
                faced += 1;
            } else {
                assert!((t.normal - tilted).length() < 1e-6, "texel {} of {res}² has normal {}", t.pixel, t.normal);
                interpolated += 1;
            }
        }
        assert_eq!(faced + interpolated, (res * res) as usize);
        assert!(faced > res as usize * 10 && interpolated > res as usize * 10, "{faced} and {interpolated} at {res}²");
    }
}

/// Inside the charts a texel's coverage is taken whole, without testing its subsamples
/// ([`edge::Borders`]); it must be what counting every subsample against every triangle gives
/// (clamped at one), on every cell: a sphere's atlas turned and shrunk so that its borders cut
/// texels at an angle, the same with every seventh triangle laid twice (edges shared by more
/// than two), and a fold, where two triangles on the same side of an edge are all that have it.
#[test]
fn coverage_inside_the_charts_is_every_subsample_counted() {
    let turned = |uv: Vec2| Vec2::from_angle(0.3).rotate(uv - Vec2::splat(0.5)) * 0.6 + Vec2::splat(0.5);
    let sphere = crate::shapes::sphere(0.5, 40);
    let sphere = UvMesh {
        positions: sphere.positions,
        normals: sphere.normals,
        uvs: sphere.uvs.unwrap().into_iter().map(turned).collect(),
        triangles: sphere.triangles,
        source: UvSource::Existing { set: 0 },
    };
    let mut fold = square(1.0, 0.0, 1.0);
    fold.uvs = vec![Vec2::new(0.1, 0.13), Vec2::new(0.83, 0.31), Vec2::new(0.52, 0.9), Vec2::new(0.3, 0.61)];
    fold.triangles = vec![[0, 1, 2], [0, 1, 3]];
    let twice = sphere_laid_twice(40, turned);
    let (mut partial, mut whole, mut cells) = (0, 0, 0);
    for (m, res) in [(&sphere, 500), (&sphere, 1024), (&twice, 700), (&fold, 300)] {
        let r = Rasterizer::new(m, res, 0);
        let w = res as usize;
        let mut count = vec![0u32; w * w];
        for t in &r.tris {
            for y in t.lo.y as usize..t.hi.y as usize {
                let row = edge::RowTerms::new(&t.edges, y as f32);
                for x in t.lo.x as usize..t.hi.x as usize {
                    count[y * w + x] += u32::from(coverage(&t.edges, &row, x as f32));
                }
            }
        }
        for t in r.band(0..res).cells() {
            let want = count[t.pixel as usize].min(16) as f32 / 16.0;
            assert_eq!(t.coverage, want, "resolution {res}, texel {}", t.pixel);
            partial += usize::from(want < 1.0);
            whole += usize::from(count[t.pixel as usize] >= 16);
            cells += 1;
        }
    }
    assert!(partial > 2000 && whole > 500_000, "{partial} partly and {whole} wholly covered of {cells}");
}
