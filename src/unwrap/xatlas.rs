//! The only `unsafe` in the crate: a small FFI layer over the xatlas library that `xatlas-rs`
//! compiles.
//!
//! `xatlas-rs` 0.1.3 ships bindings with MSVC symbol names, which do not link on Linux. The
//! library it builds exports the Itanium-mangled names used below, and the structs are those of
//! its `vendor/xatlas.h` (the 2019 API: `ComputeCharts`, `ParameterizeCharts` and `PackCharts` with
//! their option structs passed by value). The mangled names were read with `nm` from the
//! `libxatlas.a` it builds.
#![allow(unsafe_code)]

use std::ffi::c_void;

// Link the static library that xatlas-rs builds, without using its bindings.
use xatlas_rs as _;

#[repr(C)]
struct Chart {
    atlas_index: u32,
    index_array: *mut u32,
    index_count: u32,
}

#[repr(C)]
#[derive(Clone, Copy)]
struct Vertex {
    atlas_index: i32,
    uv: [f32; 2],
    xref: u32,
}

#[repr(C)]
struct Mesh {
    chart_array: *mut Chart,
    chart_count: u32,
    index_array: *mut u32,
    index_count: u32,
    vertex_array: *mut Vertex,
    vertex_count: u32,
}

#[repr(C)]
struct Atlas {
    width: u32,
    height: u32,
    atlas_count: u32,
    chart_count: u32,
    mesh_count: u32,
    meshes: *mut Mesh,
    utilization: *mut f32,
    texels_per_unit: f32,
}

#[repr(C)]
struct MeshDecl {
    vertex_count: u32,
    vertex_position_data: *const c_void,
    vertex_position_stride: u32,
    vertex_normal_data: *const c_void,
    vertex_normal_stride: u32,
    vertex_uv_data: *const c_void,
    vertex_uv_stride: u32,
    index_count: u32,
    index_data: *const c_void,
    index_offset: i32,
    index_format: u32, // IndexFormat::Enum: 0 = UInt16, 1 = UInt32
    face_ignore_data: *const bool,
}

#[repr(C)]
#[derive(Clone, Copy)]
struct ChartOptions {
    max_chart_area: f32,
    max_boundary_length: f32,
    proxy_fit_metric_weight: f32,
    roundness_metric_weight: f32,
    straightness_metric_weight: f32,
    normal_seam_metric_weight: f32,
    texture_seam_metric_weight: f32,
    max_threshold: f32,
    grow_face_count: u32,
    max_iterations: u32,
}

impl Default for ChartOptions {
    /// The defaults of `xatlas.h`.
    fn default() -> Self {
        ChartOptions {
            max_chart_area: 0.0,
            max_boundary_length: 0.0,
            proxy_fit_metric_weight: 2.0,
            roundness_metric_weight: 0.01,
            straightness_metric_weight: 6.0,
            normal_seam_metric_weight: 4.0,
            texture_seam_metric_weight: 0.5,
            max_threshold: 2.0,
            grow_face_count: 32,
            max_iterations: 1,
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy)]
struct PackOptions {
    attempts: i32,
    texels_per_unit: f32,
    resolution: u32,
    max_chart_size: u32,
    block_align: bool,
    conservative: bool,
    padding: u32,
}

type ParameterizeFunc = Option<unsafe extern "C" fn(*const f32, *mut f32, u32, *const u32, u32, bool)>;
type ProgressFunc = Option<unsafe extern "C" fn(u32, i32, *mut c_void)>;

unsafe extern "C" {
    #[link_name = "_ZN6xatlas6CreateEv"]
    fn xatlas_create() -> *mut Atlas;
    #[link_name = "_ZN6xatlas7DestroyEPNS_5AtlasE"]
    fn xatlas_destroy(atlas: *mut Atlas);
    #[link_name = "_ZN6xatlas7AddMeshEPNS_5AtlasERKNS_8MeshDeclE"]
    fn xatlas_add_mesh(atlas: *mut Atlas, decl: *const MeshDecl) -> u32;
    #[link_name = "_ZN6xatlas13ComputeChartsEPNS_5AtlasENS_12ChartOptionsEPFvNS_16ProgressCategory4EnumEiPvES5_"]
    fn xatlas_compute_charts(atlas: *mut Atlas, options: ChartOptions, progress: ProgressFunc, user: *mut c_void);
    #[link_name = "_ZN6xatlas18ParameterizeChartsEPNS_5AtlasEPFvPKfPfjPKjjbEPFvNS_16ProgressCategory4EnumEiPvESB_"]
    fn xatlas_parameterize_charts(atlas: *mut Atlas, func: ParameterizeFunc, progress: ProgressFunc, user: *mut c_void);
    #[link_name = "_ZN6xatlas10PackChartsEPNS_5AtlasENS_11PackOptionsEPFvNS_16ProgressCategory4EnumEiPvES5_"]
    fn xatlas_pack_charts(atlas: *mut Atlas, options: PackOptions, progress: ProgressFunc, user: *mut c_void);
}

#[cfg(unix)]
unsafe extern "C" {
    fn dup(fd: i32) -> i32;
    fn dup2(from: i32, to: i32) -> i32;
    fn close(fd: i32) -> i32;
}

/// Runs `f` with the process's stderr pointed at /dev/null: xatlas prints diagnostics such as
/// "triangulation created non-manifold geometry" straight to it, beside our one-line errors.
fn quiet<T>(f: impl FnOnce() -> T) -> T {
    #[cfg(unix)]
    {
        use std::os::fd::AsRawFd;
        let Ok(null) = std::fs::File::options().write(true).open("/dev/null") else { return f() };
        // SAFETY: plain descriptor calls on stderr and a file we hold open; stderr is restored
        // from the saved copy before returning, and the copy is closed.
        let saved = unsafe { dup(2) };
        if saved < 0 || unsafe { dup2(null.as_raw_fd(), 2) } < 0 {
            if saved >= 0 {
                unsafe { close(saved) };
            }
            return f();
        }
        let out = f();
        unsafe {
            dup2(saved, 2);
            close(saved);
        }
        out
    }
    #[cfg(not(unix))]
    f()
}

/// xatlas's hook for the map of one chart (called from its worker threads): our own
/// [`super::lscm::conformal_map`] in place of its single-float solver. Planar charts keep the
/// orthogonal projection xatlas starts from, as xatlas's own does; so do single triangles,
/// which xatlas maps itself before it would call this.
unsafe extern "C" fn parameterize(
    positions: *const f32,
    texcoords: *mut f32,
    vertex_count: u32,
    indices: *const u32,
    index_count: u32,
    is_planar: bool,
) {
    if is_planar || positions.is_null() || texcoords.is_null() || indices.is_null() {
        return;
    }
    let (n, m) = (vertex_count as usize, index_count as usize);
    // SAFETY: xatlas passes its chart mesh's arrays: `vertex_count` positions of three floats
    // and texcoords of two, and `index_count` indices, valid and unaliased for the call.
    let (positions, texcoords, indices) = unsafe {
        (
            std::slice::from_raw_parts(positions, 3 * n),
            std::slice::from_raw_parts_mut(texcoords, 2 * n),
            std::slice::from_raw_parts(indices, m),
        )
    };
    // A panic must not unwind into C++.
    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        super::lscm::conformal_map(positions, texcoords, indices)
    }));
}

/// One packed atlas, read back from xatlas into owned memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Packed {
    /// Atlas size in texels.
    pub width: u32,
    pub height: u32,
    pub charts: u32,
    /// Per output vertex: the input vertex it came from, and its UV in texels.
    pub xref: Vec<u32>,
    pub uv: Vec<[f32; 2]>,
    /// Per output vertex: whether xatlas placed it in the atlas (it leaves out faces it finds
    /// degenerate, with UV (0, 0)).
    pub placed: Vec<bool>,
    /// Three output-vertex indices per triangle, in input triangle order.
    pub indices: Vec<u32>,
}

/// An atlas with one mesh added and its charts computed and parameterised, ready to be packed
/// at any texel density (packing is the only step that depends on it).
pub struct Charts(*mut Atlas);

impl Drop for Charts {
    fn drop(&mut self) {
        // SAFETY: the pointer came from `xatlas_create` and is destroyed exactly once.
        unsafe { xatlas_destroy(self.0) }
    }
}

impl Charts {
    /// Adds the mesh (positions, normals, three indices per triangle) and computes its charts.
    pub fn new(positions: &[[f32; 3]], normals: &[[f32; 3]], indices: &[u32]) -> Result<Self, String> {
        if positions.len() != normals.len()
            || indices.len() % 3 != 0
            || positions.len() > u32::MAX as usize
            || indices.len() > u32::MAX as usize
        {
            return Err("inconsistent mesh arrays".into());
        }
        if let Some(&i) = indices.iter().find(|&&i| i as usize >= positions.len()) {
            return Err(format!("index {i} out of range"));
        }
        let decl = MeshDecl {
            vertex_count: positions.len() as u32,
            vertex_position_data: positions.as_ptr().cast(),
            vertex_position_stride: 12,
            vertex_normal_data: normals.as_ptr().cast(),
            vertex_normal_stride: 12,
            vertex_uv_data: std::ptr::null(),
            vertex_uv_stride: 0,
            index_count: indices.len() as u32,
            index_data: indices.as_ptr().cast(),
            index_offset: 0,
            index_format: 1,
            face_ignore_data: std::ptr::null(),
        };
        // SAFETY: `xatlas_create` returns a fresh atlas or null; `Charts` destroys it.
        let charts = Charts(unsafe { xatlas_create() });
        if charts.0.is_null() {
            return Err("xatlas could not allocate an atlas".into());
        }
        // SAFETY: `decl` points into slices that outlive the call; xatlas copies the data, and
        // the indices were checked against the vertex count above.
        let status = unsafe { xatlas_add_mesh(charts.0, &decl) };
        if status != 0 {
            return Err(format!("xatlas rejected the mesh (AddMeshError {status})"));
        }
        // SAFETY: the atlas holds one valid mesh; the options match the header by value.
        quiet(|| unsafe {
            xatlas_compute_charts(charts.0, ChartOptions::default(), None, std::ptr::null_mut());
            xatlas_parameterize_charts(charts.0, Some(parameterize), None, std::ptr::null_mut());
        });
        Ok(charts)
    }

    /// Packs the charts into a single atlas at `texels_per_unit` texels per metre with
    /// `padding` texels between charts.
    pub fn pack(&self, texels_per_unit: f32, padding: u32, max_chart_size: u32) -> Result<Packed, String> {
        let pack = PackOptions {
            attempts: 4096,
            texels_per_unit,
            resolution: 0, // one atlas whose size follows from texels_per_unit
            max_chart_size,
            block_align: false,
            conservative: padding > 0,
            padding,
        };
        // SAFETY: charts were computed and parameterised in `new`.
        quiet(|| unsafe { xatlas_pack_charts(self.0, pack, None, std::ptr::null_mut()) });
        // SAFETY: after packing the atlas fields and its one output mesh are populated, and the
        // arrays have the lengths xatlas reports; everything is copied out before returning.
        unsafe {
            let atlas = &*self.0;
            if atlas.mesh_count != 1 || atlas.meshes.is_null() {
                return Err("xatlas produced no output mesh".into());
            }
            let mesh = &*atlas.meshes;
            let vertices = slice(mesh.vertex_array, mesh.vertex_count);
            let out_indices = slice(mesh.index_array, mesh.index_count).to_vec();
            if out_indices.iter().any(|&i| i >= mesh.vertex_count) {
                return Err("xatlas returned an inconsistent mesh".into());
            }
            Ok(Packed {
                placed: vertices.iter().map(|v| v.atlas_index >= 0).collect(),
                width: atlas.width,
                height: atlas.height,
                charts: atlas.chart_count,
                xref: vertices.iter().map(|v| v.xref).collect(),
                uv: vertices.iter().map(|v| v.uv).collect(),
                indices: out_indices,
            })
        }
    }
}

/// # Safety
/// `ptr` must point to `len` initialised values (or `len` must be 0).
unsafe fn slice<'a, T>(ptr: *const T, len: u32) -> &'a [T] {
    if len == 0 || ptr.is_null() { &[] } else { unsafe { std::slice::from_raw_parts(ptr, len as usize) } }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit cube of 12 triangles with split corners (24 vertices).
    fn cube() -> (Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<u32>) {
        let mut p = Vec::new();
        let mut n = Vec::new();
        let mut ix = Vec::new();
        for axis in 0..3 {
            for sign in [-1.0f32, 1.0] {
                let mut normal = [0.0; 3];
                normal[axis] = sign;
                let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                let base = p.len() as u32;
                for (a, b) in [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)] {
                    let mut q = [0.0; 3];
                    q[axis] = 0.5 * sign;
                    q[u] = a;
                    q[v] = b;
                    p.push(q);
                    n.push(normal);
                }
                ix.extend([base, base + 1, base + 2, base, base + 2, base + 3]);
            }
        }
        (p, n, ix)
    }

    #[test]
    fn packs_a_cube_with_every_vertex_in_the_atlas() {
        let (p, n, ix) = cube();
        let out = Charts::new(&p, &n, &ix).unwrap().pack(64.0, 2, 1024).unwrap();
        assert_eq!(out.indices.len(), ix.len());
        assert!(out.charts >= 1 && out.width > 0 && out.height > 0);
        for (i, uv) in out.uv.iter().enumerate() {
            assert!(
                uv[0] >= 0.0 && uv[0] <= out.width as f32 && uv[1] >= 0.0 && uv[1] <= out.height as f32,
                "vertex {i}: {uv:?}"
            );
            assert!((out.xref[i] as usize) < p.len());
        }
        // Each output triangle keeps its input triangle's vertices, through xref.
        for (t, o) in ix.iter().zip(&out.indices) {
            assert_eq!(p[*t as usize], p[out.xref[*o as usize] as usize]);
        }
        // Six faces of area 1 at 64 texels per unit cover about 6 * 64^2 texels.
        let area: f32 = out
            .indices
            .chunks(3)
            .map(|t| {
                let [a, b, c] = [0, 1, 2].map(|k| out.uv[t[k] as usize]);
                0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])).abs()
            })
            .sum();
        assert!((area / (6.0 * 64.0 * 64.0) - 1.0).abs() < 0.1, "uv area {area}");
    }

    #[test]
    fn packing_is_repeatable() {
        let (p, n, ix) = cube();
        assert_eq!(
            Charts::new(&p, &n, &ix).unwrap().pack(40.0, 1, 1024).unwrap(),
            Charts::new(&p, &n, &ix).unwrap().pack(40.0, 1, 1024).unwrap()
        );
    }

    #[test]
    fn out_of_range_index_is_refused_before_the_ffi() {
        let (p, n, mut ix) = cube();
        ix[5] = 99;
        assert!(Charts::new(&p, &n, &ix).err().unwrap().contains("99"));
    }
}
