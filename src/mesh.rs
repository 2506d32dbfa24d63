//! Loading glTF (`.gltf`, `.glb`) into one world-space triangle mesh.
//!
//! Every node of the default scene (or the first scene) contributes its triangle primitives,
//! transformed to world space (normals by the inverse transpose). glTF is Y-up and in metres.

use std::fmt;
use std::path::{Path, PathBuf};

use glam::{Mat3, Mat4, Vec2, Vec3};
use gltf::mesh::Mode;

/// A triangle mesh in world space, metres.
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    pub positions: Vec<Vec3>,
    /// Unit shading normals, world space.
    pub normals: Vec<Vec3>,
    /// `TEXCOORD_0`, when every primitive has it.
    pub uvs: Option<Vec<Vec2>>,
    pub triangles: Vec<[u32; 3]>,
    pub stats: LoadStats,
}

/// What loading kept and what it left out.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LoadStats {
    pub primitives: usize,
    /// Point and line primitives: not surfaces, so not baked.
    pub skipped_primitives: usize,
    /// Zero-area triangles and triangles with a repeated vertex.
    pub degenerate_triangles: usize,
    /// Primitives whose normals were computed (area-weighted) because the file had none.
    pub computed_normals: usize,
}

/// Why a mesh could not be loaded.
#[derive(Debug)]
pub enum MeshError {
    /// The file could not be read or parsed as glTF.
    Read { path: PathBuf, reason: String },
    /// The file is glTF but its content is unusable; `hint` says what would fix it.
    Invalid { path: PathBuf, what: String, hint: &'static str },
}

impl fmt::Display for MeshError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MeshError::Read { path, reason } => {
                write!(f, "{}: cannot load glTF: {reason}; give a valid .gltf or .glb file", path.display())
            }
            MeshError::Invalid { path, what, hint } => {
                write!(f, "{}: {what}; {hint}", path.display())
            }
        }
    }
}

impl std::error::Error for MeshError {}

/// Loads every triangle of the default scene of a `.gltf` or `.glb` file.
pub fn load(path: &Path) -> Result<Mesh, MeshError> {
    let bytes = std::fs::read(path)
        .map_err(|e| MeshError::Read { path: path.to_path_buf(), reason: e.to_string().to_lowercase() })?;
    load_slice(&bytes, path)
}

/// Loads a `.gltf` or `.glb` held in memory; `path` names it in errors and locates external
/// buffers (relative to its folder).
pub fn load_slice(bytes: &[u8], path: &Path) -> Result<Mesh, MeshError> {
    let read = |reason: String| MeshError::Read {
        path: path.to_path_buf(),
        reason: reason.to_lowercase().replace('\n', "; ").trim_end_matches([';', ' ']).to_string(),
    };
    let invalid = |what: String, hint| MeshError::Invalid { path: path.to_path_buf(), what, hint };
    let gltf = guarded(|| gltf::Gltf::from_slice(bytes))
        .map_err(|why| read(format!("the glTF parser failed on malformed data ({why})")))?
        .map_err(|e| {
            let text = e.to_string();
            match text.to_lowercase().split_once("unsupported extension") {
                Some(_) => invalid(
                    format!(
                        "the file requires a glTF extension sparklebake does not support ({})",
                        text.trim_end_matches([';', ' '])
                    ),
                    "export without it (for compression: an uncompressed .glb)",
                ),
                None => read(text),
            }
        })?;
    if let Some(ext) = gltf.document.extensions_required().next() {
        return Err(invalid(
            format!("the file requires the glTF extension {ext}, which sparklebake does not support"),
            "export without it (for compression: an uncompressed .glb)",
        ));
    }
    // Name a missing external buffer file, which the importer would not.
    for buffer in gltf.document.buffers() {
        if let gltf::buffer::Source::Uri(uri) = buffer.source() {
            let file = path.parent().unwrap_or(Path::new("")).join(uri);
            if !uri.starts_with("data:") && !file.is_file() {
                return Err(invalid(
                    format!("buffer {} file {uri} is not beside the .gltf", buffer.index()),
                    "copy the .bin next to it, or export a .glb",
                ));
            }
        }
    }
    let buffers =
        gltf::import_buffers(&gltf.document, path.parent(), gltf.blob.clone()).map_err(|e| read(e.to_string()))?;

    let Some(scene) = gltf.document.default_scene().or_else(|| gltf.document.scenes().next()) else {
        return Err(invalid("the file has no scene".into(), "export the mesh inside a scene"));
    };
    let mut mesh = Mesh { uvs: Some(Vec::new()), ..Mesh::default() };
    let mut stack: Vec<(gltf::Node, Mat4)> = scene.nodes().map(|n| (n, Mat4::IDENTITY)).collect();
    let mut visited = 0usize;
    while let Some((node, parent)) = stack.pop() {
        visited += 1;
        if visited > 1_000_000 {
            return Err(invalid("the node hierarchy does not end (a cycle?)".into(), "fix the node children"));
        }
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        if !world.is_finite() {
            return Err(invalid(
                format!("node {} has a non-finite transform", node.index()),
                "fix the node's matrix or TRS",
            ));
        }
        if let Some(m) = node.mesh() {
            for prim in m.primitives() {
                let what = format!("mesh {} ({}) primitive {}", m.index(), m.name().unwrap_or("unnamed"), prim.index());
                add_primitive(&mut mesh, &prim, &buffers, world, &what).map_err(|(w, h)| invalid(w, h))?;
            }
        }
        stack.extend(node.children().map(|c| (c, world)));
    }
    if mesh.triangles.is_empty() {
        let what = format!(
            "no triangles to bake ({} primitives, {} points/lines skipped, {} degenerate triangles)",
            mesh.stats.primitives, mesh.stats.skipped_primitives, mesh.stats.degenerate_triangles
        );
        return Err(invalid(what, "give a mesh with triangle primitives of non-zero area"));
    }
    Ok(mesh)
}

type Invalid = (String, &'static str);

/// Runs `f`, turning a panic into an error with its message. The `gltf` crate panics on some
/// malformed files (an attribute naming an accessor that does not exist, in its validation);
/// bad input must end with a message, not a crash. The panic hook is silenced meanwhile so
/// that nothing reaches stderr but the error.
fn guarded<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    std::panic::set_hook(hook);
    result.map_err(|p| {
        p.downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown".into())
    })
}

/// Checks that an accessor's data lies inside its buffer, before the reader slices into it.
fn check_accessor(a: &gltf::Accessor, buffers: &[gltf::buffer::Data]) -> Result<(), String> {
    if a.sparse().is_some() {
        return Err("is sparse, which is not supported; export without sparse accessors".into());
    }
    let Some(view) = a.view() else {
        return Err("has no bufferView".into());
    };
    let data = buffers.get(view.buffer().index()).ok_or("refers to a missing buffer")?;
    let view_end = view.offset().checked_add(view.length()).ok_or("has an overflowing bufferView")?;
    if view_end > data.0.len() {
        return Err(format!("has a bufferView ending at byte {view_end} of a {}-byte buffer", data.0.len()));
    }
    // The reader computes `count - 1` and steps by the stride unchecked: both must be sane first.
    if a.count() == 0 {
        return Err("has count 0, and glTF requires at least 1".into());
    }
    let elem = a.size();
    let stride = view.stride().unwrap_or(elem);
    if stride < elem {
        return Err(format!("has a byteStride of {stride} bytes, less than its {elem}-byte element"));
    }
    let end = (a.count() - 1)
        .checked_mul(stride)
        .and_then(|x| x.checked_add(a.offset()))
        .and_then(|x| x.checked_add(elem))
        .ok_or("is too large")?;
    if end > view.length() {
        return Err(format!("needs {end} bytes of a {}-byte bufferView", view.length()));
    }
    Ok(())
}

fn add_primitive(
    mesh: &mut Mesh,
    prim: &gltf::Primitive,
    buffers: &[gltf::buffer::Data],
    world: Mat4,
    what: &str,
) -> Result<(), Invalid> {
    mesh.stats.primitives += 1;
    let mode = prim.mode();
    if matches!(mode, Mode::Points | Mode::Lines | Mode::LineLoop | Mode::LineStrip) {
        mesh.stats.skipped_primitives += 1;
        return Ok(());
    }
    use gltf::Semantic;
    use gltf::accessor::{DataType, Dimensions};
    let named = prim.attributes().map(|(s, a)| (Some(s), a));
    for (semantic, accessor) in named.chain(prim.indices().map(|a| (None, a))) {
        // The reader assumes the types the glTF specification allows; others would panic in it.
        let (t, d) = (accessor.data_type(), accessor.dimensions());
        let typed = match &semantic {
            None => matches!(t, DataType::U8 | DataType::U16 | DataType::U32) && d == Dimensions::Scalar,
            Some(Semantic::Positions | Semantic::Normals) => t == DataType::F32 && d == Dimensions::Vec3,
            Some(Semantic::TexCoords(_)) => {
                matches!(t, DataType::F32 | DataType::U8 | DataType::U16) && d == Dimensions::Vec2
            }
            Some(_) => true, // attributes sparklebake does not read
        };
        let name = semantic.as_ref().map_or("indices".to_string(), |s| format!("{s:?}"));
        if !typed {
            let why = format!(
                "{what}: accessor {} ({name}) has type {t:?} {d:?}, which glTF does not allow there",
                accessor.index()
            );
            return Err((why, "fix or re-export the file"));
        }
        check_accessor(&accessor, buffers).map_err(|why| {
            (format!("{what}: accessor {} ({name}) {why}", accessor.index()), "fix or re-export the file")
        })?;
    }
    let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    let Some(positions) = reader.read_positions() else {
        return Err((format!("{what} has no POSITION attribute"), "export positions"));
    };
    let local: Vec<Vec3> = positions.map(Vec3::from).collect();
    if let Some(i) = local.iter().position(|p| !p.is_finite()) {
        return Err((
            format!("{what}: vertex {i} has a non-finite position"),
            "fix or remove the NaN/infinite vertices",
        ));
    }
    let n = local.len() as u32;
    let indices: Vec<u32> = match reader.read_indices() {
        Some(ix) => ix.into_u32().collect(),
        None => (0..n).collect(),
    };
    if let Some(&bad) = indices.iter().find(|&&i| i >= n) {
        return Err((format!("{what}: index {bad} is out of range for {n} vertices"), "fix the index buffer"));
    }
    let tris: Vec<[u32; 3]> = match mode {
        Mode::Triangles => indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
        // Alternate the winding of every other strip triangle so that all face the same way.
        Mode::TriangleStrip => (2..indices.len())
            .map(|i| {
                if i % 2 == 0 {
                    [indices[i - 2], indices[i - 1], indices[i]]
                } else {
                    [indices[i - 1], indices[i - 2], indices[i]]
                }
            })
            .collect(),
        Mode::TriangleFan => (2..indices.len()).map(|i| [indices[0], indices[i - 1], indices[i]]).collect(),
        _ => unreachable!("points and lines returned above"),
    };
    let normal_matrix = Mat3::from_mat4(world).inverse().transpose();
    let flip = Mat3::from_mat4(world).determinant() < 0.0;
    let base = mesh.positions.len() as u32;
    let pos: Vec<Vec3> = local.iter().map(|&p| world.transform_point3(p)).collect();
    let normals: Vec<Vec3> = match reader.read_normals() {
        Some(ns) => {
            let ns: Vec<Vec3> = ns.map(|v| (normal_matrix * Vec3::from(v)).normalize_or_zero()).collect();
            if ns.len() != pos.len() || ns.iter().any(|v| !v.is_finite()) {
                return Err((format!("{what}: NORMAL does not match POSITION"), "fix the normals or remove them"));
            }
            ns
        }
        None => {
            mesh.stats.computed_normals += 1;
            let mut acc = vec![Vec3::ZERO; pos.len()];
            for t in &tris {
                let w = (pos[t[1] as usize] - pos[t[0] as usize]).cross(pos[t[2] as usize] - pos[t[0] as usize]);
                let w = if flip { -w } else { w };
                for &i in t {
                    acc[i as usize] += w; // |cross| is twice the area: area-weighted
                }
            }
            acc.into_iter().map(Vec3::normalize_or_zero).collect()
        }
    };
    match (reader.read_tex_coords(0), mesh.uvs.as_mut()) {
        (Some(tc), Some(uvs)) => {
            let tc: Vec<Vec2> = tc.into_f32().map(Vec2::from).collect();
            if tc.len() != pos.len() {
                return Err((format!("{what}: TEXCOORD_0 does not match POSITION"), "fix the texture coordinates"));
            }
            uvs.extend(tc);
        }
        _ => mesh.uvs = None,
    }
    // Vertices whose normal could not be formed (all adjacent triangles degenerate) take a
    // triangle's face normal below; none stays zero for a triangle that is kept.
    let mut normals = normals;
    for t in tris {
        let [a, b, c] = t.map(|i| pos[i as usize]);
        let cross = (b - a).cross(c - a);
        let scale = (b - a).length_squared().max((c - a).length_squared());
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || !(cross.length_squared() > 1e-14 * scale * scale) {
            mesh.stats.degenerate_triangles += 1;
            continue;
        }
        let face = if flip { -cross } else { cross }.normalize();
        for &i in &t {
            if normals[i as usize] == Vec3::ZERO {
                normals[i as usize] = face;
            }
        }
        mesh.triangles.push(if flip { [t[0] + base, t[2] + base, t[1] + base] } else { t.map(|i| i + base) });
    }
    mesh.positions.extend(pos);
    mesh.normals.extend(normals);
    Ok(())
}
