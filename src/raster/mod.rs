//! Rasterising the atlas: every texel whose centre a triangle covers becomes a cell of the model,
//! with world position, shading normal and world-space area; a gutter around the charts points
//! at the nearest cell so that bilinear filtering and mip-maps do not pull in black.

use std::time::Instant;

use glam::{Vec2, Vec3, Vec4};
use rayon::prelude::*;

use crate::unwrap::UvMesh;

use edge::{Borders, Edge, RowTerms, centre_claim, coverage, cross, reached};
use gutter::dilate;

mod edge;
mod gutter;

/// One cell: a texel covered by the mesh.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Texel {
    /// Pixel index `y * width + x`; also the texel's key in the random streams.
    pub pixel: u32,
    /// World-space position of the texel centre on the surface, m.
    pub position: Vec3,
    /// Unit world-space shading normal.
    pub normal: Vec3,
    /// `A`: world-space area of the texel on the surface, m².
    pub area_m2: f32,
    /// Fraction of the texel covered by triangles (4x4 subsamples); 0 from a rasteriser made
    /// [`Rasterizer::without_coverage`].
    pub coverage: f32,
}

/// The cells of an atlas, or of a band of its rows, and the gutter.
#[derive(Debug, Clone, Default)]
pub struct TexelSet {
    pub width: u32,
    pub height: u32,
    /// The atlas rows this set is for (all of them for a whole atlas).
    pub rows: std::ops::Range<u32>,
    /// Covered texels in pixel order: those of `rows`, and for a band also those of the
    /// neighbouring rows that its gutter repeats.
    pub texels: Vec<Texel>,
    /// The texels in `rows`: an index range of `texels`.
    pub core: std::ops::Range<usize>,
    /// Gutter pixels in `rows` and the index (into `texels`) of the cell whose values they repeat.
    pub gutter: Vec<(u32, u32)>,
    /// Texel centres in `rows` claimed by more than one triangle (overlapping UVs); the first
    /// one wins.
    pub overlapping: usize,
    /// Per texel of `texels`: whether it shares its normal bit for bit with the texel beside it
    /// in its row, so that it lies on a flat run of a flat triangle. Decided within the row, so
    /// that every division of the atlas into bands gives every texel the same answer.
    pub flat_run: Vec<bool>,
}

impl TexelSet {
    /// The cells in `rows`.
    pub fn cells(&self) -> &[Texel] {
        &self.texels[self.core.clone()]
    }

    /// Total world-space area of the cells in `rows`, m².
    pub fn area_m2(&self) -> f64 {
        self.cells().iter().map(|t| t.area_m2 as f64).sum()
    }
}

/// The rasteriser's first pass over consecutive atlas rows: which triangle owns each texel
/// centre (the first in triangle order), the covered subsamples of every texel, and per row
/// the claims that found the centre taken (overlapping UVs). A row's values depend on that row
/// alone, so any rows that hold a band give it the same cells.
pub struct Owners {
    rows: std::ops::Range<usize>,
    owner: Vec<u32>,
    subsamples: Vec<u8>,
    taken: Vec<u32>,
    /// Per row, the pixels that a triangle owns.
    owned: Vec<u32>,
    /// CPU time the pass took, s, summed over its pieces: it runs beside other work, so its
    /// wall time does not tell.
    cpu_s: f64,
}

impl Owners {
    /// CPU time this first pass took, s (for a bake's stage times).
    pub fn cpu_seconds(&self) -> f64 {
        self.cpu_s
    }
}

/// No triangle owns the pixel.
const EMPTY: u32 = u32::MAX;
/// Subsamples per texel side.
const SUB: usize = 4;
/// Atlas rows per bin of triangles, and per parallel piece of a band.
const BIN: usize = 32;
/// How far past a triangle's exact extent in a row [`SetupTriangle::span`] reaches, and how far
/// inside its edges [`SetupTriangle::inner`] keeps, texels: far more than the edge functions'
/// rounding (a few ulps of the largest pixel coordinate, 2^-9 at 16384: about 0.01 texels),
/// so that both decide exactly as [`coverage`] would, and a small part of a texel, so that few
/// texels beyond the partly covered ones are tested.
const EXACT_MARGIN: f32 = 0.125;
/// A row's span of at most this many texels is tested texel by texel in the first pass: working
/// out its wholly covered part costs more than it saves.
const SHORT_SPAN: usize = 4;

/// A triangle set up for rasterising: pixel-space UVs (counter-clockwise), edges, and what its
/// texels inherit. The default is the empty triangle that stands for one left out: no extent,
/// and `inv_area2` 0.
#[derive(Default)]
struct SetupTriangle {
    edges: [Edge; 3],
    /// `1 / (2 x UV area)`, pixels⁻²: edge functions times it are barycentrics.
    inv_area2: f32,
    lo: Vec2,
    hi: Vec2,
    /// `lo.x` and `hi.x` as columns, for the rows' clipping.
    columns: (usize, usize),
    /// World positions and unit shading normals of the vertices, in edge order.
    positions: [Vec3; 3],
    normals: [Vec3; 3],
    /// The mesh's vertex indices, in the order of the UVs (counter-clockwise).
    vertices: [u32; 3],
    /// World area of one texel of this triangle, m².
    texel_area: f32,
    /// Per edge, `1 / d.y` and `d.x / d.y` (for [`SetupTriangle::span`] and
    /// [`SetupTriangle::inner`]): products where each row took divisions. Their rounding is far
    /// inside [`EXACT_MARGIN`].
    per_row: [(f32, f64); 3],
    /// What [`SetupTriangle::row_line`] needs that no row changes: per edge
    /// `d.y (origin - a.x)`, and the change of position and normal per pixel. The same float
    /// operations as making them per row, done once.
    across: [f32; 3],
    d_position: Vec3,
    d_normal: Vec3,
}

/// A mesh set up to rasterise any band of rows of its atlas: the triangles in pixel space,
/// binned by rows. Bands give the same cells as the whole atlas, so a bake can stream band by
/// band without ever holding the atlas's texels.
pub struct Rasterizer {
    tris: Vec<SetupTriangle>,
    bins: Vec<Vec<u32>>,
    resolution: u32,
    gutter: u32,
    /// Whether the first pass counts each texel's covered subsamples (`Texel::coverage`).
    coverage: bool,
    /// Where the count must test subsamples: made by the first pass that counts.
    borders: std::sync::OnceLock<Borders>,
}

/// Rasterises `mesh` into a `resolution` x `resolution` atlas with `gutter` rings of dilation.
pub fn rasterize(mesh: &UvMesh, resolution: u32, gutter: u32) -> TexelSet {
    Rasterizer::new(mesh, resolution, gutter).band(0..resolution)
}

impl Rasterizer {
    pub fn new(mesh: &UvMesh, resolution: u32, gutter: u32) -> Self {
        let h = resolution as usize;
        let scale = resolution as f32;
        // In parallel: the setup is on the critical path before the pass, and the overlap probe
        // of a mesh's own UVs makes one too. `collect` keeps the triangle order, and from an
        // indexed iterator writes in place: a filtered one gathers pieces and copies them, whose
        // fresh pages (the setup of a 16k-triangle mesh is 5 MB) took most of its time. A
        // triangle left out is an empty one, which no bin holds.
        let tris: Vec<SetupTriangle> = mesh
            .triangles
            .par_iter()
            .with_min_len(1024)
            .map(|tri| SetupTriangle::new(mesh, tri, scale).unwrap_or_default())
            .collect();
        // Bins hold their triangles in triangle order: the first triangle wins a texel.
        let bins_n = h.div_ceil(BIN).max(1);
        let mut bins: Vec<Vec<u32>> = vec![Vec::new(); bins_n];
        for (i, t) in tris.iter().enumerate() {
            if t.hi.y <= t.lo.y || t.hi.x <= t.lo.x {
                continue;
            }
            for b in (t.lo.y as usize / BIN)..=((t.hi.y as usize - 1) / BIN).min(bins_n - 1) {
                bins[b].push(i as u32);
            }
        }
        Rasterizer { tris, bins, resolution, gutter, coverage: true, borders: std::sync::OnceLock::new() }
    }

    /// The same rasteriser without the coverage count: the same cells, owners and gutter (a
    /// centre is claimed where some subsample is covered either way), with `Texel::coverage` 0,
    /// for bakes that write no coverage channel. The count is about a third of the raster's work.
    pub fn without_coverage(self) -> Self {
        Rasterizer { coverage: false, ..self }
    }

    /// The atlas rows whose first pass a band of rows `rows` needs: its own, and the `gutter`
    /// rows on each side that its gutter reaches.
    fn band_reach(&self, rows: std::ops::Range<u32>) -> std::ops::Range<u32> {
        rows.start.saturating_sub(self.gutter)..(rows.end + self.gutter).min(self.resolution)
    }

    /// The first pass for the bands `bands`, over every row that their reaches span (`None`
    /// for no band): bands side by side share it.
    pub fn owners_for<'a>(&self, bands: impl IntoIterator<Item = &'a std::ops::Range<u32>>) -> Option<Owners> {
        let reach = bands.into_iter().map(|r| self.band_reach(r.clone()));
        let rows = reach.reduce(|a, b| a.start.min(b.start)..a.end.max(b.end))?;
        Some(self.first_pass(rows.start as usize..rows.end as usize, self.coverage))
    }

    /// The cells and gutter of atlas rows `rows`. The gutter reaches `gutter` rows past a band,
    /// so those rows are rasterised too and the cells there that the gutter repeats are kept.
    pub fn band(&self, rows: std::ops::Range<u32>) -> TexelSet {
        let owners = self.owners_for([&rows]).expect("one band");
        self.band_of(&owners, rows)
    }

    /// [`Rasterizer::band`] from the first pass `owners` of rows that hold the band and the
    /// `gutter` rows on each side that its gutter reaches ([`Rasterizer::owners_for`]): bands
    /// side by side share one first pass, which then runs once for the rows that their gutters
    /// reach into.
    pub fn band_of(&self, owners: &Owners, rows: std::ops::Range<u32>) -> TexelSet {
        let mut set = TexelSet::default();
        self.band_into(owners, rows, &mut set);
        set
    }

    /// [`Rasterizer::band_of`] into `set`, whose space is reused: a band's cells are written
    /// into slots of the texels of the band before, where a fresh vector would first be filled
    /// with defaults (a tenth of the raster's time at 2048²). Every slot counted is written.
    pub fn band_into(&self, owners: &Owners, rows: std::ops::Range<u32>, set: &mut TexelSet) {
        let w = self.resolution as usize;
        let reach = self.band_reach(rows.clone());
        let (ya, yb) = (reach.start as usize, reach.end as usize);
        assert!(owners.rows.start <= ya && yb <= owners.rows.end, "the first pass holds the band's reach");
        let (core_a, core_b) = (rows.start as usize - ya, rows.end as usize - ya); // band-local rows
        let pieces = pieces(ya, yb);
        let at = (ya - owners.rows.start) * w..(yb - owners.rows.start) * w;
        let (owner, subsamples) = (&owners.owner[at.clone()], &owners.subsamples[at]);
        let taken = &owners.taken[ya - owners.rows.start..yb - owners.rows.start];
        let overlapping = taken[core_a..core_b].iter().map(|&n| n as usize).sum();
        let core_pixels = core_a * w..core_b * w;
        // The gutter first, by pixel: a map in which every covered pixel names itself, dilated,
        // gives each gutter pixel the pixel whose cell it repeats.
        let mut source: Vec<u32> =
            owner.iter().zip(0u32..).map(|(&o, pix)| if o == EMPTY { EMPTY } else { pix }).collect();
        let gutter: Vec<(u32, u32)> = dilate(&mut source, w, yb - ya, self.gutter)
            .into_iter()
            .filter(|&(pix, _)| core_pixels.contains(&(pix as usize)))
            .collect();
        drop(source);
        // Outside the band's rows only the cells that the gutter repeats are made, and their
        // covered neighbours in the row, which decide whether a cell lies on a flat run (the
        // `TexelSet::flat_run`) as they do in the whole atlas.
        let mut keep = vec![false; owner.len()];
        for &(_, src) in &gutter {
            let s = src as usize;
            if core_pixels.contains(&s) {
                continue;
            }
            for q in [s.wrapping_sub(1), s, s + 1] {
                if q < owner.len() && q / w == s / w && owner[q] != EMPTY {
                    keep[q] = true;
                }
            }
        }
        let counts: Vec<usize> = pieces
            .iter()
            .map(|r| {
                let made = |y: usize| {
                    if (core_a..core_b).contains(&(y - ya)) {
                        owners.owned[y - owners.rows.start] as usize
                    } else {
                        keep[(y - ya) * w..(y - ya + 1) * w].iter().filter(|&&k| k).count()
                    }
                };
                (r.start..r.end).map(made).sum::<usize>()
            })
            .collect();
        // Pass 2: the cells, written in place into their final slots (pieces in order give the
        // texels in pixel order).
        let texels = &mut set.texels;
        texels.resize(counts.iter().sum(), Texel::default());
        let slots = split_lengths(texels, counts.iter().copied());
        slots.into_par_iter().zip(pieces.par_iter()).for_each(|(mut slots, r)| {
            let owner = &owner[(r.start - ya) * w..(r.end - ya) * w];
            let subsamples = &subsamples[(r.start - ya) * w..(r.end - ya) * w];
            let keep = &keep[(r.start - ya) * w..(r.end - ya) * w];
            for (row, ((owner, subsamples), keep)) in
                owner.chunks_exact(w).zip(subsamples.chunks_exact(w)).zip(keep.chunks_exact(w)).enumerate()
            {
                let y = r.start + row;
                let in_core = (core_a..core_b).contains(&(y - ya));
                let made = |x: usize, o: u32| o != EMPTY && (in_core || keep[x]);
                let mut x = 0;
                // Run by run of one triangle's cells: its row line once, then a loop over
                // the run with nothing to test.
                while x < w {
                    let ti = owner[x];
                    if !made(x, ti) {
                        x += 1;
                        continue;
                    }
                    // In the band's rows a cell is made wherever a triangle owns the pixel:
                    // the run ends where the owner changes.
                    let end = if in_core {
                        x + 1 + owner[x + 1..].iter().take_while(|&&o| o == ti).count()
                    } else {
                        x + 1 + (x + 1..w).take_while(|&e| owner[e] == ti && made(e, ti)).count()
                    };
                    let t = &self.tris[ti as usize];
                    let line = t.row_line(y);
                    let (run, rest) = std::mem::take(&mut slots).split_at_mut(end - x);
                    slots = rest;
                    line.cells(t, (y * w) as u32, x, run, &subsamples[x..end]);
                    x = end;
                }
            }
            debug_assert!(slots.is_empty(), "every counted texel was made");
        });
        drop(keep);
        // A gutter pixel's source is a cell: found among the texels, which are in pixel order
        // (far fewer searches than cells, which thus need no index map).
        let base = (ya * w) as u32;
        let gutter = gutter.into_iter().map(|(pix, src)| {
            let at = texels.partition_point(|t| t.pixel < base + src);
            debug_assert_eq!(texels[at].pixel, base + src, "a gutter pixel repeats a cell");
            (base + pix, at as u32)
        });
        set.gutter.clear();
        set.gutter.extend(gutter);
        let (first, last) = ((rows.start as usize * w) as u32, (rows.end as usize * w) as u32);
        set.core = texels.partition_point(|t| t.pixel < first)..texels.partition_point(|t| t.pixel < last);
        flat_runs(texels, w, &mut set.flat_run);
        (set.width, set.height, set.rows, set.overlapping) = (self.resolution, self.resolution, rows, overlapping);
    }

    /// Pass 1 over atlas rows `rows` ([`Owners`]), pieces of rows in parallel: which triangle owns each texel centre, and, when `counting`,
    /// the covered subsamples of every texel (else they stay 0: a claim needs only one).
    fn first_pass(&self, rows: std::ops::Range<usize>, counting: bool) -> Owners {
        let started = Instant::now();
        let (w, n) = (self.resolution as usize, rows.len());
        let pieces = pieces(rows.start, rows.end);
        let mut owner = vec![EMPTY; n * w];
        let mut subsamples = vec![0u8; n * w];
        let sub_pieces = split_rows(&mut subsamples, &pieces, w);
        let borders = counting.then(|| {
            self.borders.get_or_init(|| {
                // The triangles left out have no edges: one beside a border must not seem to share it.
                let kept: Vec<&SetupTriangle> = self.tris.iter().filter(|t| t.inv_area2 > 0.0).collect();
                let vertices: Vec<[u32; 3]> = kept.iter().map(|t| t.vertices).collect();
                // The UVs p0, p1, p2 from the edges' starts (the edges run p1 p2, p2 p0, p0 p1).
                let uvs = |i: usize| {
                    let e = &kept[i].edges;
                    [e[2].a, e[0].a, e[1].a]
                };
                Borders::new(&vertices, uvs, self.resolution)
            })
        });
        let setup_s = started.elapsed().as_secs_f64();
        let claims: Vec<(Vec<u32>, Vec<u32>, f64)> = split_rows(&mut owner, &pieces, w)
            .into_par_iter()
            .zip(sub_pieces)
            .zip(pieces.par_iter())
            .map(|((owner, subsamples), r)| {
                let started = Instant::now();
                let (mut taken, mut owned) = (vec![0u32; r.len()], vec![0u32; r.len()]);
                for &ti in &self.bins[r.start / BIN] {
                    let t = &self.tris[ti as usize];
                    for y in (t.lo.y as usize).max(r.start)..(t.hi.y as usize).min(r.end) {
                        let (overlapping, owned) = (&mut taken[y - r.start], &mut owned[y - r.start]);
                        let Some((x0, x1)) = t.span(y as f32) else { continue };
                        let (x0, x1) = (x0.max(t.columns.0), x1.min(t.columns.1).max(x0));
                        // A short span is tested texel by texel: working out its wholly
                        // covered part costs more than it saves (the test claims those texels
                        // too, since they pass it).
                        let (i0, i1) = if x1 - x0 <= SHORT_SPAN { (x0, x0) } else { t.inner(y as f32) };
                        let (i0, i1) = (i0.clamp(x0, x1), i1.clamp(x0, x1));
                        let (i0, i1) = if i0 < i1 { (i0, i1) } else { (x0, x0) };
                        let row = (y - r.start) * w;
                        // The row's terms for the subsample count, made at the first texel
                        // that a border reaches.
                        let mut terms: Option<RowTerms> = None;
                        let border = borders.map_or(&[][..], |b| b.row(y));
                        // Wholly inside: every subsample and the centre are covered. One loop
                        // without branches.
                        let span = &mut owner[row + i0..row + i1];
                        let mut already = 0;
                        let mut fill = |o: &mut u32| {
                            already += u32::from(*o != EMPTY);
                            *o = if *o == EMPTY { ti } else { *o };
                        };
                        if counting {
                            for (s, o) in subsamples[row + i0..row + i1].iter_mut().zip(span) {
                                *s = s.saturating_add((SUB * SUB) as u8);
                                fill(o);
                            }
                        } else {
                            span.iter_mut().for_each(fill);
                        }
                        *overlapping += already;
                        *owned += (i1 - i0) as u32 - already;
                        let mut claim = |pix: usize, owner: &mut [u32]| {
                            if owner[pix] != EMPTY {
                                *overlapping += 1;
                            } else {
                                owner[pix] = ti;
                                *owned += 1;
                            }
                        };
                        for x in (x0..i0).chain(i1..x1) {
                            let pix = row + x;
                            let corner = Vec2::new(x as f32, y as f32);
                            let centre = || t.edges.iter().all(|e| e.inside(corner + Vec2::splat(0.5)));
                            if !counting {
                                if centre_claim(&t.edges, corner).1 {
                                    claim(pix, owner);
                                }
                                continue;
                            }
                            if !reached(border, x) {
                                // Wholly inside the charts or wholly outside ([`Borders`]):
                                // inside, the triangle of the centre counts all sixteen.
                                let (inside, claims) = centre_claim(&t.edges, corner);
                                if inside {
                                    subsamples[pix] = subsamples[pix].saturating_add((SUB * SUB) as u8);
                                }
                                if claims {
                                    claim(pix, owner);
                                }
                                continue;
                            }
                            let terms = terms.get_or_insert_with(|| RowTerms::new(&t.edges, y as f32));
                            let count = coverage(&t.edges, terms, corner.x);
                            if count == 0 {
                                continue;
                            }
                            subsamples[pix] = subsamples[pix].saturating_add(count);
                            // All sixteen subsamples inside put the centre inside: an edge's
                            // terms at the centre lie between those of the subsamples around it
                            // (the float operations are monotone), so it needs no test.
                            if count == (SUB * SUB) as u8 || centre() {
                                claim(pix, owner);
                            }
                        }
                    }
                }
                (taken, owned, started.elapsed().as_secs_f64())
            })
            .collect();
        let cpu_s = setup_s + claims.iter().map(|(.., s)| s).sum::<f64>();
        let taken = claims.iter().flat_map(|(t, ..)| t.iter().copied()).collect();
        let owned = claims.iter().flat_map(|(_, o, _)| o.iter().copied()).collect();
        Owners { rows, owner, subsamples, taken, owned, cpu_s }
    }

    /// How many texel centres of the whole atlas are covered, and how many of them more than one
    /// triangle claims (overlapping UVs): the counts of `band(0..resolution)` without its cells.
    pub fn claims(&self) -> (usize, usize) {
        let all = self.first_pass(0..self.resolution as usize, false);
        let sum = |v: &[u32]| v.iter().map(|&n| n as usize).sum();
        (sum(&all.owned), sum(&all.taken))
    }
}

/// The surface along the centre line of one atlas row across one triangle, as affine functions
/// of `x - origin` (pixels): texel by texel two multiply-adds per component instead of three edge
/// functions. The origin is a vertex of the triangle, so the terms stay of the size of the
/// triangle and the rounding of the texel's own.
#[derive(Default)]
struct RowLine {
    /// Pixel column of the triangle's vertex the functions start from.
    origin: f32,
    /// World position at `origin` on the row's centre line, m, and its change per pixel, m.
    position: Vec3,
    d_position: Vec3,
    /// Interpolated, not yet unit, shading normal at `origin`, and its change per pixel.
    normal: Vec3,
    d_normal: Vec3,
}

impl RowLine {
    /// The cells of a run of the row's texels from column `x`, into `run`, with their subsample
    /// counts: four at a time in vector lanes (the same operations per texel as one at a time,
    /// so the same floats).
    fn cells(&self, t: &SetupTriangle, row_pixel: u32, x: usize, run: &mut [Texel], subsamples: &[u8]) {
        const LANES: usize = 4;
        let origin = Vec4::splat(self.origin);
        let axis = |v: f32, d: f32, dx: Vec4| Vec4::splat(v) + Vec4::splat(d) * dx;
        for (k, (run, subsamples)) in run.chunks_mut(LANES).zip(subsamples.chunks(LANES)).enumerate() {
            let x0 = x + k * LANES;
            // Columns below 2^24: `x0 + i` is exact in a float either way (and through `u32`,
            // one conversion instruction where `usize`'s is a branchy sequence).
            let dx = (Vec4::splat(x0 as u32 as f32) + Vec4::new(0.0, 1.0, 2.0, 3.0) + 0.5) - origin;
            let (nx, ny, nz) = (
                axis(self.normal.x, self.d_normal.x, dx),
                axis(self.normal.y, self.d_normal.y, dx),
                axis(self.normal.z, self.d_normal.z, dx),
            );
            let p = [
                axis(self.position.x, self.d_position.x, dx).to_array(),
                axis(self.position.y, self.d_position.y, dx).to_array(),
                axis(self.position.z, self.d_position.z, dx).to_array(),
            ];
            // `Vec3::normalize_or_zero`, lane by lane: a normal it would make zero (shading
            // normals that cancel, which is rare) takes the triangle's face normal.
            let rcp = Vec4::ONE / Vec4::from_array((nx * nx + ny * ny + nz * nz).to_array().map(f32::sqrt));
            let unit = rcp.is_finite_mask() & rcp.cmpgt(Vec4::ZERO);
            let n = if unit.all() {
                [nx * rcp, ny * rcp, nz * rcp].map(|c| c.to_array())
            } else {
                let face = t.face_normal();
                [(nx, face.x), (ny, face.y), (nz, face.z)]
                    .map(|(c, f)| Vec4::select(unit, c * rcp, Vec4::splat(f)).to_array())
            };
            // A whole chunk converts in lanes; the short last one pads with zeros, never read.
            let counts = match *subsamples {
                [a, b, c, d] => Vec4::new(a as f32, b as f32, c as f32, d as f32),
                _ => Vec4::from_array(std::array::from_fn(|i| subsamples.get(i).map_or(0.0, |&s| s as f32))),
            };
            let coverage = (counts / (SUB * SUB) as f32).min(Vec4::ONE).to_array();
            for (i, slot) in run.iter_mut().enumerate() {
                *slot = Texel {
                    pixel: row_pixel + (x0 + i) as u32,
                    position: Vec3::new(p[0][i], p[1][i], p[2][i]),
                    normal: Vec3::new(n[0][i], n[1][i], n[2][i]),
                    area_m2: t.texel_area,
                    coverage: coverage[i],
                };
            }
        }
    }
}

impl SetupTriangle {
    /// The triangle `tri` of `mesh` in an atlas `scale` pixels wide, or `None` where it has no
    /// area in the atlas or in the world.
    fn new(mesh: &UvMesh, tri: &[u32; 3], scale: f32) -> Option<Self> {
        let mut idx = tri.map(|i| i as usize);
        let mut p = idx.map(|i| mesh.uvs[i] * scale);
        let mut area2 = cross(p[1] - p[0], p[2] - p[0]);
        if area2 < 0.0 {
            p.swap(1, 2);
            idx.swap(1, 2);
            area2 = -area2;
        }
        if !(area2 > 1e-12) {
            return None; // zero UV area: no texel can be attributed to it
        }
        let positions = idx.map(|i| mesh.positions[i]);
        let [wa, wb, wc] = positions;
        let world_area = 0.5 * (wb - wa).cross(wc - wa).length();
        if !(world_area > 0.0) {
            return None; // no surface behind these texels
        }
        let edges = [Edge::new(p[1], p[2]), Edge::new(p[2], p[0]), Edge::new(p[0], p[1])];
        let (inv_area2, normals) = (1.0 / area2, idx.map(|i| mesh.normals[i]));
        // Edge functions over twice the area are the barycentrics of the vertex opposite
        // each edge: along a row they change by `-d.y` per pixel.
        let slope = edges.each_ref().map(|e| -e.d.y * inv_area2);
        let origin = edges[0].a.x;
        let lo = p[0].min(p[1]).min(p[2]).floor().max(Vec2::ZERO);
        let hi = p[0].max(p[1]).max(p[2]).ceil().min(Vec2::splat(scale));
        Some(SetupTriangle {
            columns: (lo.x as usize, hi.x as usize),
            lo,
            hi,
            per_row: edges.each_ref().map(|e| (1.0 / e.d.y, e.d.x as f64 / e.d.y as f64)),
            across: edges.each_ref().map(|e| e.d.y * (origin - e.a.x)),
            d_position: mix(&positions, slope),
            d_normal: mix(&normals, slope),
            edges,
            inv_area2,
            positions,
            normals,
            vertices: idx.map(|i| i as u32),
            // The triangle's world/UV area ratio times one texel.
            texel_area: world_area / (0.5 * area2),
        })
    }

    #[inline]
    fn row_line(&self, y: usize) -> RowLine {
        let yc = y as f32 + 0.5;
        // e(origin + dx, yc) = d.x (yc - a.y) - d.y (origin - a.x) - d.y dx; over twice the
        // area, the barycentric of the vertex opposite the edge.
        let at = [0, 1, 2].map(|k| {
            let e = &self.edges[k];
            (e.d.x * (yc - e.a.y) - self.across[k]) * self.inv_area2
        });
        RowLine {
            origin: self.edges[0].a.x,
            position: mix(&self.positions, at),
            d_position: self.d_position,
            normal: mix(&self.normals, at),
            d_normal: self.d_normal,
        }
    }

    /// Unit normal of the triangle's plane, for a texel whose shading normals cancel.
    fn face_normal(&self) -> Vec3 {
        let [wa, wb, wc] = self.positions;
        (wb - wa).cross(wc - wa).normalize()
    }

    /// The texel columns `x0..x1` whose squares in the row `y..y + 1` can meet the triangle:
    /// the x-extent of the triangle clipped to the row, widened by [`EXACT_MARGIN`] and to whole
    /// texels. A texel left out of it has every subsample and its centre at least 1/8 of a texel
    /// past the triangle, where the edge functions' rounding cannot reach: [`coverage`] would
    /// count none, so skipping it changes nothing.
    #[inline]
    fn span(&self, y: f32) -> Option<(usize, usize)> {
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for (e, &(inv_dy, _)) in self.edges.iter().zip(&self.per_row) {
            let (p, q) = (e.a, e.a + e.d);
            let (t0, t1) = if e.d.y == 0.0 {
                if p.y < y || p.y > y + 1.0 {
                    continue;
                }
                (0.0, 1.0)
            } else {
                let (ta, tb) = ((y - p.y) * inv_dy, (y + 1.0 - p.y) * inv_dy);
                let (ta, tb) = if ta <= tb { (ta, tb) } else { (tb, ta) };
                (if ta > 0.0 { ta } else { 0.0 }, if tb < 1.0 { tb } else { 1.0 })
            };
            if t0 > t1 {
                continue;
            }
            // Comparisons rather than `f32::min` and `max`, which also order NaNs (never met
            // here) at a few instructions more.
            for t in [t0, t1] {
                let x = p.x + t * (q.x - p.x);
                lo = if x < lo { x } else { lo };
                hi = if x > hi { x } else { hi };
            }
        }
        // Truncation is the floor of what is not negative, and a negative column clamps to 0
        // either way: the floors without the library calls that they are on x86-64.
        (lo <= hi).then(|| {
            let (first, last) = (lo - EXACT_MARGIN, hi + EXACT_MARGIN);
            (first.max(0.0) as usize, if last >= 0.0 { last as usize + 1 } else { 0 })
        })
    }

    /// Texel columns `x0..x1` of the row `y..y + 1` whose squares are wholly inside the
    /// triangle by [`EXACT_MARGIN`] at least, so that rounding cannot admit one that the corner
    /// test of [`coverage`] would not.
    #[inline]
    fn inner(&self, y: f32) -> (usize, usize) {
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for (e, &(_, x_per_y)) in self.edges.iter().zip(&self.per_row) {
            let (ax, ay, dx, dy) = (e.a.x as f64, e.a.y as f64, e.d.x as f64, e.d.y as f64);
            for yy in [y as f64, y as f64 + 1.0] {
                // e = dx (yy - ay) - dy (x - ax) >= 0 at the texel's corners x and x + 1.
                if dy == 0.0 {
                    if dx * (yy - ay) <= 0.0 {
                        return (0, 0);
                    }
                } else {
                    let bound = ax + x_per_y * (yy - ay);
                    if dy > 0.0 {
                        hi = hi.min(bound - 1.0);
                    } else {
                        lo = lo.max(bound);
                    }
                }
            }
        }
        let margin = EXACT_MARGIN as f64;
        let (first, last) = ((lo + margin).ceil(), (hi - margin).floor());
        if !(first <= last) || last < 0.0 {
            return (0, 0);
        }
        (first.max(0.0) as usize, (last + 1.0).min(u32::MAX as f64) as usize)
    }
}

/// The vertices' values `v` weighted by barycentrics `b`.
#[inline]
fn mix(v: &[Vec3; 3], b: [f32; 3]) -> Vec3 {
    v[0] * b[0] + v[1] * b[1] + v[2] * b[2]
}

/// Atlas rows `ya..yb` cut at the bin boundaries.
fn pieces(ya: usize, yb: usize) -> Vec<std::ops::Range<usize>> {
    let mut pieces = Vec::new();
    let mut y = ya;
    while y < yb {
        let end = ((y / BIN + 1) * BIN).min(yb);
        pieces.push(y..end);
        y = end;
    }
    pieces
}

/// `v` (rows of `w` pixels from the first piece's start) cut into the rows of each piece.
fn split_rows<'a, T>(v: &'a mut [T], pieces: &[std::ops::Range<usize>], w: usize) -> Vec<&'a mut [T]> {
    split_lengths(v, pieces.iter().map(|r| r.len() * w))
}

/// `v` cut into consecutive slices of the given lengths.
fn split_lengths<T>(v: &mut [T], lengths: impl Iterator<Item = usize>) -> Vec<&mut [T]> {
    let mut rest = v;
    lengths
        .map(|n| {
            let (a, b) = std::mem::take(&mut rest).split_at_mut(n);
            rest = b;
            a
        })
        .collect()
}

/// [`TexelSet::flat_run`] of `texels` (in pixel order) in an atlas `width` texels wide, into
/// `flat`.
fn flat_runs(texels: &[Texel], width: usize, flat: &mut Vec<bool>) {
    let width = width as u32;
    flat.clear();
    flat.resize(texels.len(), false);
    // The first pixel past the row of the pair's first texel, brought up to date only for
    // neighbours of one normal: a division a row at most rather than two a pair (an integer
    // division costs tens of cycles, and on a flat mesh every pair has one normal).
    let mut row_end = 0;
    for (i, pair) in texels.windows(2).enumerate() {
        let (a, b) = (&pair[0], &pair[1]);
        if a.normal == b.normal && b.pixel == a.pixel + 1 {
            if a.pixel >= row_end {
                row_end = (a.pixel / width + 1) * width;
            }
            if b.pixel < row_end {
                (flat[i], flat[i + 1]) = (true, true);
            }
        }
    }
}

#[cfg(test)]
mod tests;
