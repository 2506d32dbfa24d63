//! Loading glTF (`.gltf`, `.glb`) into one world-space triangle mesh.
//!
//! Every node of the default scene (or the first scene) contributes its triangle primitives,
//! transformed to world space (normals by the inverse transpose). glTF is Y-up and in metres.

use std::fmt;
use std::path::{Path, PathBuf};

use glam::{Mat3, Mat4, Vec2, Vec3};
use gltf::mesh::Mode;

mod meshopt;

/// A triangle mesh in world space, metres.
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    pub positions: Vec<Vec3>,
    /// Unit shading normals, world space.
    pub normals: Vec<Vec3>,
    /// `TEXCOORD_n` at index `n`, for every set some primitive has.
    pub uv_sets: Vec<UvSet>,
    pub triangles: Vec<[u32; 3]>,
    pub stats: LoadStats,
}

/// One set of texture coordinates over the whole mesh.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UvSet {
    /// Per vertex (zero where a primitive lacks the set).
    pub uvs: Vec<Vec2>,
    /// The primitives without this set, as `mesh M (name) primitive P`.
    pub missing: Vec<String>,
}

impl Mesh {
    /// `TEXCOORD_set`, when every primitive has it.
    pub fn uvs(&self, set: u32) -> Option<&[Vec2]> {
        self.uv_sets.get(set as usize).filter(|s| s.missing.is_empty()).map(|s| &s.uvs[..])
    }

    /// The largest extent of the mesh's bounding box, m.
    pub fn extent_m(&self) -> f32 {
        let lo = self.positions.iter().fold(Vec3::splat(f32::INFINITY), |a, &p| a.min(p));
        let hi = self.positions.iter().fold(Vec3::splat(f32::NEG_INFINITY), |a, &p| a.max(p));
        (hi - lo).max_element().max(0.0)
    }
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
    /// Primitives with morph targets and nodes with skins: baked in the rest pose.
    pub morph_targets: usize,
    pub skins: usize,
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

/// The sample meshes of `meshes/`, built into the binary: the default bake and the report use
/// them from any folder.
const SAMPLES: [(&str, &[u8]); 3] = [
    ("meshes/panel.glb", include_bytes!("../../meshes/panel.glb")),
    ("meshes/sphere.glb", include_bytes!("../../meshes/sphere.glb")),
    ("meshes/plane.glb", include_bytes!("../../meshes/plane.glb")),
];

/// Loads every triangle of the default scene of a `.gltf` or `.glb` file. A sample's path
/// (`meshes/panel.glb`, `meshes/sphere.glb`, `meshes/plane.glb`) that is not on disk is the
/// built-in sample.
pub fn load(path: &Path) -> Result<Mesh, MeshError> {
    let bytes = match std::fs::read(path) {
        Ok(bytes) => bytes,
        Err(e) => match SAMPLES.iter().find(|(name, _)| Path::new(name) == path) {
            Some((_, sample)) => sample.to_vec(),
            None => return Err(MeshError::Read { path: path.to_path_buf(), reason: e.to_string().to_lowercase() }),
        },
    };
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
    let gltf = guarded(|| gltf::Gltf::from_slice_without_validation(bytes))
        .map_err(|why| read(format!("the glTF parser failed on malformed data ({why})")))?
        .map_err(|e| read(e.to_string()))?;
    // Required extensions come first: a compressed file is refused in one line that names the
    // extension, before validation lists every accessor whose data it cannot see.
    if let Some(ext) = gltf.document.extensions_required().find(|e| !READ_EXTENSIONS.contains(e)) {
        return Err(invalid(
            format!("requires the glTF extension {ext}, which sparklebake cannot decode"),
            "re-export the mesh without compression (Blender: glTF export, Compression off)",
        ));
    }
    let errors = guarded(|| validation_errors(&gltf.document))
        .map_err(|why| read(format!("the glTF parser failed on malformed data ({why})")))?;
    if let Some(first) = errors.first() {
        let more = if errors.len() > 1 { format!(" (and {} more)", errors.len() - 1) } else { String::new() };
        return Err(read(format!("invalid glTF: {first}{more}")));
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
    // The importer's loop, but a meshopt fallback buffer without data is zeros, filled by
    // decoding its compressed views.
    let (mut buffers, mut empty, mut blob) = (Vec::new(), Vec::new(), gltf.blob.clone());
    for buffer in gltf.document.buffers() {
        let fallback = meshopt::is_empty_fallback(&buffer);
        let data = if fallback {
            gltf::buffer::Data(Vec::new()) // sized below, once the data it comes from is known
        } else {
            gltf::buffer::Data::from_source_and_blob(buffer.source(), path.parent(), &mut blob)
                .map_err(|e| read(e.to_string()))?
        };
        if !fallback && data.0.len() < buffer.length() {
            return Err(read(format!(
                "buffer {} has {} bytes, fewer than its byteLength {}",
                buffer.index(),
                data.0.len(),
                buffer.length()
            )));
        }
        buffers.push(data);
        empty.push(fallback);
    }
    let held: usize = buffers.iter().map(|d| d.0.len()).sum();
    for buffer in gltf.document.buffers().filter(|b| empty[b.index()]) {
        if buffer.length() > meshopt::decoded_limit(held) {
            return Err(invalid(
                format!("fallback buffer {} claims {} bytes from {held} of data", buffer.index(), buffer.length()),
                "fix the buffer's byteLength, or re-export the file",
            ));
        }
        buffers[buffer.index()].0 = vec![0; buffer.length()];
    }
    meshopt::decode_views(&gltf.document, &mut buffers, &empty)
        .map_err(|what| invalid(what, "re-export the file with gltfpack or without compression"))?;

    let Some(scene) = gltf.document.default_scene().or_else(|| gltf.document.scenes().next()) else {
        return Err(invalid("the file has no scene".into(), "export the mesh inside a scene"));
    };
    let mut mesh = Mesh::default();
    let mut uv_parts: Vec<UvPart> = Vec::new();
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
            mesh.stats.skins += usize::from(node.skin().is_some());
            for prim in m.primitives() {
                let what = format!("mesh {} ({}) primitive {}", m.index(), m.name().unwrap_or("unnamed"), prim.index());
                add_primitive(&mut mesh, &mut uv_parts, &prim, &buffers, world, &what)
                    .map_err(|(w, h)| invalid(w, h))?;
            }
        }
        stack.extend(node.children().map(|c| (c, world)));
    }
    // Every set some primitive has, over every vertex: zeros where a primitive lacks it.
    let sets = uv_parts.iter().flat_map(|p| p.sets.iter().map(|s| s.0 + 1)).max().unwrap_or(0);
    mesh.uv_sets = (0..sets).map(|_| UvSet::default()).collect();
    for part in uv_parts {
        for (n, set) in mesh.uv_sets.iter_mut().enumerate() {
            match part.sets.iter().find(|s| s.0 as usize == n) {
                Some((_, uvs)) => set.uvs.extend(uvs),
                None => {
                    set.uvs.extend(std::iter::repeat_n(Vec2::ZERO, part.vertices));
                    set.missing.push(part.name.clone());
                }
            }
        }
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

/// The texture coordinates one primitive brought: its name, its vertex count and its sets.
struct UvPart {
    name: String,
    vertices: usize,
    sets: Vec<(u32, Vec<Vec2>)>,
}

/// Extensions a file may require that the loader reads: quantized attributes, and meshopt
/// compression (decoded in [`meshopt`]).
const READ_EXTENSIONS: &[&str] = &["KHR_mesh_quantization", meshopt::NAMES[0], meshopt::NAMES[1]];

/// What the `gltf` crate's validator finds, less its refusal of the required extensions in
/// [`READ_EXTENSIONS`] (it does not know them; this loader reads their data itself).
fn validation_errors(document: &gltf::Document) -> Vec<String> {
    use gltf::json::validation::Validate;
    let root = document.as_json();
    let mut errors = Vec::new();
    root.validate(root, gltf::json::Path::new, &mut |path, error| {
        let path = path().to_string();
        let known = path.strip_prefix("extensionsRequired[").and_then(|i| i.split(']').next()?.parse::<usize>().ok());
        if !known.is_some_and(|i| READ_EXTENSIONS.contains(&root.extensions_required[i].as_str())) {
            errors.push(format!("{path}: {error}"));
        }
    });
    errors
}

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
    // The reader computes `count - 1` and steps by the stride unchecked: both must be sane first.
    if a.count() == 0 {
        return Err("has count 0, and glTF requires at least 1".into());
    }
    let elem = a.size();
    match a.view() {
        Some(view) => {
            let stride = view.stride().unwrap_or(elem);
            if stride < elem {
                return Err(format!("has a byteStride of {stride} bytes, less than its {elem}-byte element"));
            }
            let end = (a.count() - 1)
                .checked_mul(stride)
                .and_then(|x| x.checked_add(a.offset()))
                .and_then(|x| x.checked_add(elem))
                .ok_or("is too large")?;
            view_bytes(&view, buffers, end)?;
        }
        None if a.sparse().is_none() => return Err("has no bufferView and is not sparse".into()),
        None => {} // zeros, with the sparse values on top
    }
    if let Some(sparse) = a.sparse() {
        // The sparse reader takes values as long as indices come, and matches them in order:
        // indices must rise, stay below the count, and have a value each.
        let n = sparse.count();
        if n == 0 || n > a.count() {
            return Err(format!("has {n} sparse values for {} elements", a.count()));
        }
        let (indices, values) = (sparse.indices(), sparse.values());
        let size = indices.index_type().size();
        let bytes = view_bytes(&indices.view(), buffers, indices.offset() + n * size)?;
        let bytes = &bytes[indices.offset()..];
        let mut last: Option<usize> = None;
        for k in 0..n {
            let b = &bytes[k * size..(k + 1) * size];
            let i = match size {
                1 => b[0] as usize,
                2 => u16::from_le_bytes([b[0], b[1]]) as usize,
                _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize,
            };
            if i >= a.count() || last.is_some_and(|l| i <= l) {
                return Err(format!("has sparse index {i} out of order or past its {} elements", a.count()));
            }
            last = Some(i);
        }
        view_bytes(&values.view(), buffers, values.offset() + n * elem)?;
    }
    Ok(())
}

/// The bytes of `view`, checked to lie in its buffer and to hold at least `need` bytes.
fn view_bytes<'b>(
    view: &gltf::buffer::View,
    buffers: &'b [gltf::buffer::Data],
    need: usize,
) -> Result<&'b [u8], String> {
    let data = buffers.get(view.buffer().index()).ok_or("refers to a missing buffer")?;
    let view_end = view.offset().checked_add(view.length()).ok_or("has an overflowing bufferView")?;
    if view_end > data.0.len() {
        return Err(format!("has a bufferView ending at byte {view_end} of a {}-byte buffer", data.0.len()));
    }
    if need > view.length() {
        return Err(format!("needs {need} bytes of a {}-byte bufferView", view.length()));
    }
    Ok(&data.0[view.offset()..view_end])
}

/// The values of a two- or three-component accessor as floats: single floats as they are,
/// integers as glTF (and `KHR_mesh_quantization`) define them, normalized or not.
macro_rules! read_floats {
    ($accessor:expr, $buffers:expr, $n:literal) => {{
        use gltf::accessor::{DataType, Iter};
        let a: &gltf::Accessor = $accessor;
        let get = |b: gltf::Buffer| $buffers.get(b.index()).map(|d: &gltf::buffer::Data| &d.0[..]);
        let norm = a.normalized();
        let out: Option<Vec<[f32; $n]>> = match a.data_type() {
            DataType::F32 => Iter::<[f32; $n]>::new(a.clone(), get).map(|i| i.collect()),
            DataType::I8 => Iter::<[i8; $n]>::new(a.clone(), get)
                .map(|i| i.map(|v| v.map(|c| if norm { (c as f32 / 127.0).max(-1.0) } else { c as f32 })).collect()),
            DataType::U8 => Iter::<[u8; $n]>::new(a.clone(), get)
                .map(|i| i.map(|v| v.map(|c| if norm { c as f32 / 255.0 } else { c as f32 })).collect()),
            DataType::I16 => Iter::<[i16; $n]>::new(a.clone(), get)
                .map(|i| i.map(|v| v.map(|c| if norm { (c as f32 / 32767.0).max(-1.0) } else { c as f32 })).collect()),
            DataType::U16 => Iter::<[u16; $n]>::new(a.clone(), get)
                .map(|i| i.map(|v| v.map(|c| if norm { c as f32 / 65535.0 } else { c as f32 })).collect()),
            DataType::U32 => None,
        };
        out
    }};
}

/// The `KHR_texture_transform` of the first of `material`'s textures that reads `TEXCOORD_set`,
/// as the affine map it applies to UVs. gltfpack dequantizes UVs through it (12-bit UVs as
/// normalized shorts, scaled up by the transform), so the atlas its textures see is the
/// transformed one; a tiling transform takes the UVs out of [0, 1], and `--uv auto` unwraps.
fn texture_transform(material: &gltf::Material, set: u32) -> Option<glam::Affine2> {
    use serde_json::Value;
    let pbr = material.pbr_metallic_roughness();
    // Five texture types of three Rust types, asked the same two things.
    macro_rules! set_and_transform {
        ($t:expr) => {
            $t.map(|t| (t.tex_coord(), t.extension_value("KHR_texture_transform").cloned()))
        };
    }
    let textures = [
        set_and_transform!(pbr.base_color_texture()),
        set_and_transform!(pbr.metallic_roughness_texture()),
        set_and_transform!(material.normal_texture()),
        set_and_transform!(material.occlusion_texture()),
        set_and_transform!(material.emissive_texture()),
    ];
    let (_, transform) = textures.into_iter().flatten().find(|(tex_coord, t)| {
        let own = t.as_ref().and_then(|t| t.get("texCoord")).and_then(Value::as_u64);
        own.unwrap_or(*tex_coord as u64) == set as u64
    })?;
    let t = transform?;
    let pair = |key: &str, default: f32| -> Vec2 {
        let v = t.get(key).and_then(Value::as_array);
        let c = |k: usize| v.and_then(|v| v.get(k)).and_then(Value::as_f64).map_or(default, |x| x as f32);
        Vec2::new(c(0), c(1))
    };
    let rotation = t.get("rotation").and_then(Value::as_f64).unwrap_or(0.0) as f32;
    let (sin, cos) = rotation.sin_cos();
    // The extension's T * R * S, with R turning (u, v) to (cos u + sin v, -sin u + cos v).
    let m = glam::Mat2::from_cols(Vec2::new(cos, -sin), Vec2::new(sin, cos))
        * glam::Mat2::from_diagonal(pair("scale", 1.0));
    let map = glam::Affine2::from_mat2_translation(m, pair("offset", 0.0));
    map.is_finite().then_some(map)
}

fn add_primitive(
    mesh: &mut Mesh,
    uv_parts: &mut Vec<UvPart>,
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
    mesh.stats.morph_targets += usize::from(prim.morph_targets().next().is_some());
    use gltf::Semantic;
    use gltf::accessor::{DataType, Dimensions};
    let named = prim.attributes().map(|(s, a)| (Some(s), a));
    for (semantic, accessor) in named.chain(prim.indices().map(|a| (None, a))) {
        // The reader assumes the types the glTF specification allows; others would panic in it.
        let (t, d) = (accessor.data_type(), accessor.dimensions());
        let typed = match &semantic {
            None => matches!(t, DataType::U8 | DataType::U16 | DataType::U32) && d == Dimensions::Scalar,
            // Integers only with KHR_mesh_quantization, which allows them normalized or not.
            Some(Semantic::Positions) => t != DataType::U32 && d == Dimensions::Vec3,
            Some(Semantic::Normals) => {
                (t == DataType::F32 || (matches!(t, DataType::I8 | DataType::I16) && accessor.normalized()))
                    && d == Dimensions::Vec3
            }
            Some(Semantic::TexCoords(_)) => t != DataType::U32 && d == Dimensions::Vec2,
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
    let Some(positions) = prim.get(&Semantic::Positions) else {
        return Err((format!("{what} has no POSITION attribute"), "export positions"));
    };
    let local: Vec<Vec3> = read_floats!(&positions, buffers, 3)
        .ok_or_else(|| (format!("{what}: POSITION cannot be read"), "fix or re-export the file"))?
        .into_iter()
        .map(Vec3::from)
        .collect();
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
    let normals: Vec<Vec3> = match prim.get(&Semantic::Normals).and_then(|a| read_floats!(&a, buffers, 3)) {
        Some(ns) => {
            let ns: Vec<Vec3> = ns.into_iter().map(|v| (normal_matrix * Vec3::from(v)).normalize_or_zero()).collect();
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
    let mut sets = Vec::new();
    for (semantic, accessor) in prim.attributes() {
        if let Semantic::TexCoords(n) = semantic {
            let uvs: Vec<Vec2> = read_floats!(&accessor, buffers, 2)
                .ok_or_else(|| (format!("{what}: TEXCOORD_{n} cannot be read"), "fix or re-export the file"))?
                .into_iter()
                .map(Vec2::from)
                .collect();
            if uvs.len() != pos.len() {
                return Err((format!("{what}: TEXCOORD_{n} does not match POSITION"), "fix the texture coordinates"));
            }
            let uvs = match texture_transform(&prim.material(), n) {
                Some(t) => uvs.into_iter().map(|uv| t.transform_point2(uv)).collect(),
                None => uvs,
            };
            sets.push((n, uvs));
        }
    }
    sets.sort_by_key(|s| s.0);
    uv_parts.push(UvPart { name: what.to_string(), vertices: pos.len(), sets });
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
