//! glTF files as users have them, in `tests/gltf/` (written by `UPDATE_GLTF=1 cargo test
//! --release --test gltf_corpus`, which then fails): sparse accessors, quantized attributes,
//! two UV sets, partial UVs, a centimetre-scale mesh, morph targets. Each bakes to the maps of
//! its plain float twin within half-float rounding, or fails in one line that names the cause.

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

#[path = "common/cli.rs"]
mod cli;
use cli::{bin, scratch};
use sparklebake::diff::compare;
use sparklebake::output::read_exr;

/// A 5 x 5 grid over one square metre in XZ, facing +Y, gently bumped: coordinates are
/// multiples of 1/1024 m, so that quantized and float files hold the same numbers.
struct Grid {
    positions: Vec<[f32; 3]>,
    /// Normals as signed bytes (normalized: `c / 127`).
    normals_i8: Vec<[i8; 3]>,
    /// UVs as unsigned bytes (normalized: `c / 255`).
    uvs_u8: Vec<[u8; 2]>,
    indices: Vec<u16>,
}

fn grid() -> Grid {
    let (mut positions, mut normals_i8, mut uvs_u8, mut indices) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for j in 0..5u16 {
        for i in 0..5u16 {
            let bump = ((i * 7 + j * 3) % 5) as f32 / 1024.0;
            positions.push([i as f32 / 4.0 - 0.5, bump, j as f32 / 4.0 - 0.5]);
            normals_i8.push([((i as i8) - 2) * 3, 127, ((j as i8) - 2) * 2]);
            uvs_u8.push([(i * 63) as u8, (j * 63) as u8]);
        }
    }
    for j in 0..4u16 {
        for i in 0..4u16 {
            let a = j * 5 + i;
            indices.extend([a, a + 5, a + 1, a + 1, a + 5, a + 6]);
        }
    }
    Grid { positions, normals_i8, uvs_u8, indices }
}

fn normal_f32(n: [i8; 3]) -> [f32; 3] {
    n.map(|c| (c as f32 / 127.0).max(-1.0))
}

fn uv_f32(uv: [u8; 2]) -> [f32; 2] {
    uv.map(|c| c as f32 / 255.0)
}

/// Builds one glTF file with its buffer embedded as a data URI.
#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

const F32: u32 = 5126;
const I8: u32 = 5120;
const U8: u32 = 5121;
const I16: u32 = 5122;
const U16: u32 = 5123;

impl Builder {
    fn view(&mut self, bytes: &[u8]) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        self.views.push(json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()}));
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }

    /// A view of vertex attributes of `elem` bytes each, padded to a stride of a multiple of 4
    /// bytes as glTF requires of vertex data.
    fn vertex_view(&mut self, bytes: &[u8], elem: usize) -> usize {
        let stride = elem.div_ceil(4) * 4;
        let mut padded = Vec::new();
        for e in bytes.chunks(elem) {
            padded.extend_from_slice(e);
            padded.resize(padded.len() + stride - elem, 0);
        }
        let v = self.view(&padded);
        if stride != elem {
            self.views[v]["byteStride"] = stride.into();
        }
        v
    }

    /// An accessor; `view` may be `None` for a sparse one over zeros.
    fn accessor(&mut self, view: Option<usize>, component: u32, normalized: bool, count: usize, ty: &str) -> usize {
        let mut a = json!({"componentType": component, "count": count, "type": ty});
        if let Some(v) = view {
            a["bufferView"] = v.into();
        }
        if normalized {
            a["normalized"] = true.into();
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    /// Makes accessor `a` sparse: `values` (raw bytes) at the rising `indices` (u16).
    fn sparse(&mut self, a: usize, indices: &[u16], values: &[u8]) {
        let iv = self.view(&le_all(indices));
        let vv = self.view(values);
        self.accessors[a]["sparse"] = json!({
            "count": indices.len(),
            "indices": {"bufferView": iv, "componentType": U16},
            "values": {"bufferView": vv},
        });
    }

    fn bounds(&mut self, a: usize, positions: &[[f32; 3]]) {
        let lo = (0..3).map(|k| positions.iter().map(|p| p[k]).fold(f32::INFINITY, f32::min)).collect::<Vec<_>>();
        let hi = (0..3).map(|k| positions.iter().map(|p| p[k]).fold(f32::NEG_INFINITY, f32::max)).collect::<Vec<_>>();
        self.accessors[a]["min"] = json!(lo);
        self.accessors[a]["max"] = json!(hi);
    }

    fn finish(self, meshes: Value, nodes: Value, required: &[&str]) -> String {
        use std::fmt::Write;
        const B64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut uri = String::from("data:application/octet-stream;base64,");
        for chunk in self.bin.chunks(3) {
            let n = (chunk[0] as u32) << 16
                | (*chunk.get(1).unwrap_or(&0) as u32) << 8
                | *chunk.get(2).unwrap_or(&0) as u32;
            for k in 0..4 {
                if k <= chunk.len() {
                    uri.push(B64[(n >> (18 - 6 * k) & 63) as usize] as char);
                } else {
                    uri.push('=');
                }
            }
        }
        let mut doc = json!({
            "asset": {"version": "2.0", "generator": "sparklebake tests/gltf_corpus.rs"},
            "scene": 0,
            "scenes": [{"nodes": (0..nodes.as_array().unwrap().len()).collect::<Vec<_>>()}],
            "nodes": nodes,
            "meshes": meshes,
            "buffers": [{"byteLength": self.bin.len(), "uri": uri}],
            "bufferViews": self.views,
            "accessors": self.accessors,
        });
        if !required.is_empty() {
            doc["extensionsUsed"] = json!(required);
            doc["extensionsRequired"] = json!(required);
        }
        let mut out = serde_json::to_string_pretty(&doc).unwrap();
        writeln!(out).unwrap();
        out
    }
}

/// How one view is compressed: mode, filter and byteStride.
type Codec = (&'static str, &'static str, usize);

impl Builder {
    /// As [`Builder::finish`], with every view meshopt-compressed by `codecs` into buffer 0 and
    /// pointing into buffer 1, a fallback without data, as gltfpack writes them.
    fn finish_meshopt(mut self, ext: &str, codecs: &[Codec], meshes: Value, nodes: Value, required: &[&str]) -> String {
        let mut packed = Vec::new();
        for (view, &(mode, filter, stride)) in self.views.iter_mut().zip(codecs) {
            let (off, len) =
                (view["byteOffset"].as_u64().unwrap() as usize, view["byteLength"].as_u64().unwrap() as usize);
            let raw = &self.bin[off..off + len];
            let indices = || -> Vec<u32> {
                raw.chunks(stride)
                    .map(|c| {
                        if stride == 2 {
                            u16::from_le_bytes([c[0], c[1]]) as u32
                        } else {
                            u32::from_le_bytes(c.try_into().unwrap())
                        }
                    })
                    .collect()
            };
            let encoded = match mode {
                "ATTRIBUTES" => encode_vertices(raw, stride),
                "TRIANGLES" => meshopt::encode_index_buffer(&indices(), 25).unwrap(),
                _ => meshopt::encode_index_sequence(&indices(), 25).unwrap(),
            };
            while packed.len() % 4 != 0 {
                packed.push(0);
            }
            let mut codec = json!({"buffer": 0, "byteOffset": packed.len(), "byteLength": encoded.len(),
                "byteStride": stride, "count": len / stride, "mode": mode});
            if filter != "NONE" {
                codec["filter"] = filter.into();
            }
            view["buffer"] = 1.into();
            view["extensions"] = json!({ext: codec});
            packed.extend(encoded);
        }
        let fallback = self.bin.len();
        self.bin = packed;
        let mut doc: Value = serde_json::from_str(&self.finish(meshes, nodes, required)).unwrap();
        doc["buffers"]
            .as_array_mut()
            .unwrap()
            .push(json!({"byteLength": fallback, "extensions": {ext: {"fallback": true}}}));
        serde_json::to_string_pretty(&doc).unwrap() + "\n"
    }
}

fn encode_vertices(raw: &[u8], stride: usize) -> Vec<u8> {
    fn rows<const N: usize>(raw: &[u8]) -> Vec<u8> {
        let v: Vec<[u8; N]> = raw.chunks(N).map(|c| c.try_into().unwrap()).collect();
        meshopt::encode_vertex_buffer(&v).unwrap()
    }
    match stride {
        4 => rows::<4>(raw),
        8 => rows::<8>(raw),
        12 => rows::<12>(raw),
        _ => unreachable!("the corpus uses strides 4, 8 and 12"),
    }
}

/// The plain grid, every view compressed (`EXT_meshopt_compression`, required): float
/// attributes, triangle-coded indices.
fn meshopt_plain() -> String {
    let g = grid();
    let mut b = Builder::default();
    let (pos, nrm, uv) = float_attributes(&mut b, &g);
    let v = b.view(&le_all(&g.indices));
    let idx = b.accessor(Some(v), U16, false, g.indices.len(), "SCALAR");
    let meshes = json!([{"name": "grid", "primitives": [primitive(pos, nrm, &[uv], idx)]}]);
    let codecs =
        [("ATTRIBUTES", "NONE", 12), ("ATTRIBUTES", "NONE", 12), ("ATTRIBUTES", "NONE", 8), ("TRIANGLES", "NONE", 2)];
    b.finish_meshopt("EXT_meshopt_compression", &codecs, meshes, json!([{"mesh": 0}]), &["EXT_meshopt_compression"])
}

/// The short-quantized grid compressed as `KHR_meshopt_compression`: normals through the
/// octahedral filter, indices as a sequence.
fn meshopt_quantized() -> String {
    let (b, meshes, node) = quantized_parts(true, Variant::Oct);
    let codecs =
        [("ATTRIBUTES", "NONE", 8), ("ATTRIBUTES", "OCTAHEDRAL", 8), ("ATTRIBUTES", "NONE", 4), ("INDICES", "NONE", 2)];
    let ext = ["KHR_mesh_quantization", "KHR_meshopt_compression"];
    b.finish_meshopt("KHR_meshopt_compression", &codecs, meshes, node, &ext)
}

/// The bytes of plain numbers, little-endian.
trait Le {
    fn le(&self) -> Vec<u8>;
}
macro_rules! le {
    ($($t:ty),*) => {$(impl Le for $t { fn le(&self) -> Vec<u8> { self.to_le_bytes().to_vec() } })*};
}
le!(f32, i8, u8, i16, u16);
impl<T: Le, const N: usize> Le for [T; N] {
    fn le(&self) -> Vec<u8> {
        self.iter().flat_map(Le::le).collect()
    }
}
fn le_all<T: Le>(v: &[T]) -> Vec<u8> {
    v.iter().flat_map(Le::le).collect()
}

/// A primitive of the grid with positions, normals, UV sets and indices as given accessors.
fn primitive(pos: usize, normal: usize, uvs: &[usize], indices: usize) -> Value {
    let mut attributes = json!({"POSITION": pos, "NORMAL": normal});
    for (k, a) in uvs.iter().enumerate() {
        attributes[format!("TEXCOORD_{k}")] = (*a).into();
    }
    json!({"attributes": attributes, "indices": indices})
}

/// The plain float grid, positions scaled by `scale`; extra UV sets `extra_uvs` before the
/// grid's own (so the grid's is the last set).
fn plain(scale: f32, extra_uvs: &[Vec<[f32; 2]>]) -> String {
    let g = grid();
    let mut b = Builder::default();
    let positions: Vec<[f32; 3]> = g.positions.iter().map(|p| p.map(|c| c * scale)).collect();
    let v = b.view(&le_all(&positions));
    let pos = b.accessor(Some(v), F32, false, 25, "VEC3");
    b.bounds(pos, &positions);
    let v = b.view(&le_all(&g.normals_i8.iter().map(|&n| normal_f32(n)).collect::<Vec<_>>()));
    let nrm = b.accessor(Some(v), F32, false, 25, "VEC3");
    let mut uv_accessors = Vec::new();
    for set in extra_uvs.iter().cloned().chain([g.uvs_u8.iter().map(|&u| uv_f32(u)).collect()]) {
        let v = b.view(&le_all(&set));
        uv_accessors.push(b.accessor(Some(v), F32, false, 25, "VEC2"));
    }
    let v = b.view(&le_all(&g.indices));
    let idx = b.accessor(Some(v), U16, false, g.indices.len(), "SCALAR");
    let meshes = json!([{"name": "grid", "primitives": [primitive(pos, nrm, &uv_accessors, idx)]}]);
    b.finish(meshes, json!([{"mesh": 0}]), &[])
}

/// The grid with sparse positions and normals on top of a buffer view that is wrong at a few
/// vertices, UVs sparse on zeros, and indices sparse over a view with two wrong entries.
fn sparse() -> String {
    let g = grid();
    let mut b = Builder::default();
    let fix = [3u16, 12, 24];
    let mut wrong = g.positions.clone();
    for &i in &fix {
        wrong[i as usize][1] += 7.0;
    }
    let v = b.view(&le_all(&wrong));
    let pos = b.accessor(Some(v), F32, false, 25, "VEC3");
    b.bounds(pos, &g.positions);
    let values: Vec<[f32; 3]> = fix.iter().map(|&i| g.positions[i as usize]).collect();
    b.sparse(pos, &fix, &le_all(&values));
    let normals: Vec<[f32; 3]> = g.normals_i8.iter().map(|&n| normal_f32(n)).collect();
    let mut wrong_n = normals.clone();
    wrong_n[7] = [1.0, 0.0, 0.0];
    let v = b.view(&le_all(&wrong_n));
    let nrm = b.accessor(Some(v), F32, false, 25, "VEC3");
    b.sparse(nrm, &[7], &le_all(&[normals[7]]));
    // Vertex 0 has UV (0, 0): the zeros; every other vertex is a sparse value.
    let uv = b.accessor(None, F32, false, 25, "VEC2");
    let rest: Vec<u16> = (1..25).collect();
    let uvs: Vec<[f32; 2]> = g.uvs_u8[1..].iter().map(|&u| uv_f32(u)).collect();
    b.sparse(uv, &rest, &le_all(&uvs));
    let mut wrong_i = g.indices.clone();
    wrong_i[4] = 0;
    wrong_i[40] = 24;
    let v = b.view(&le_all(&wrong_i));
    let idx = b.accessor(Some(v), U16, false, g.indices.len(), "SCALAR");
    b.sparse(idx, &[4, 40], &le_all(&[g.indices[4], g.indices[40]]));
    let meshes = json!([{"name": "grid", "primitives": [primitive(pos, nrm, &[uv], idx)]}]);
    b.finish(meshes, json!([{"mesh": 0}]), &[])
}

/// The grid quantized (`KHR_mesh_quantization`): positions as integers of 1/1024 m dequantized
/// by the node's scale, normals and UVs normalized; shorts or bytes.
fn quantized(short: bool) -> String {
    let (b, meshes, node) = quantized_parts(short, Variant::Plain);
    b.finish(meshes, node, &["KHR_mesh_quantization"])
}

/// The short-quantized grid with gltfpack's 12-bit UVs, dequantized by the texture transform of
/// the material's base colour texture (a 1 x 1 PNG).
fn quantized_uv12() -> String {
    let (b, mut meshes, node) = quantized_parts(true, Variant::Uv12);
    meshes[0]["primitives"][0]["material"] = 0.into();
    let mut doc: Value = serde_json::from_str(&b.finish(meshes, node, &["KHR_mesh_quantization"])).unwrap();
    doc["extensionsUsed"] = json!(["KHR_mesh_quantization", "KHR_texture_transform"]);
    doc["materials"] = json!([{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0,
        "extensions": {"KHR_texture_transform": {"scale": [UV12_SCALE, UV12_SCALE]}}}}}]);
    doc["textures"] = json!([{"source": 0}]);
    doc["images"] = json!([{"uri": "data:image/png;base64,iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mNk+M9QDwADhgGAWjR9awAAAABJRU5ErkJggg=="}]);
    serde_json::to_string_pretty(&doc).unwrap() + "\n"
}

/// The grid's normals as meshopt's octahedral filter stores them: four shorts, `z` = 1.
fn oct_normals(g: &Grid) -> Vec<[i16; 4]> {
    let unit: Vec<[f32; 4]> = g
        .normals_i8
        .iter()
        .map(|&n| {
            let [x, y, z] = normal_f32(n);
            let l = (x * x + y * y + z * z).sqrt();
            [x / l, y / l, z / l, 0.0]
        })
        .collect();
    meshopt::encode_filter_oct(&unit, 16)
}

/// How a quantized grid differs from [`quantized`]'s.
#[derive(Clone, Copy, PartialEq)]
enum Variant {
    Plain,
    /// Normals octahedral-encoded, for meshopt's filter.
    Oct,
    /// 12-bit UVs in normalized shorts, scaled up by a `KHR_texture_transform`, as gltfpack
    /// quantizes them.
    Uv12,
}

/// The texture transform's scale that maps 12-bit UVs in normalized shorts back to [0, 1].
const UV12_SCALE: f64 = 65535.0 / 4095.0;

/// [`quantized`]'s builder, mesh and node, before the file is finished.
fn quantized_parts(short: bool, variant: Variant) -> (Builder, Value, Value) {
    let oct = variant == Variant::Oct;
    let g = grid();
    let mut b = Builder::default();
    // Bytes hold -128..127: positions in units of 1/128 m then (the bump, 0..4/1024 m, is lost
    // to them: the byte twin is the grid without it).
    let step = if short { 1.0 / 1024.0 } else { 1.0 / 128.0 };
    let q: Vec<[i32; 3]> = g.positions.iter().map(|p| p.map(|c| (c / step).round() as i32)).collect();
    let (pos, bytes) = if short {
        let v: Vec<[u16; 3]> = q.iter().map(|p| p.map(|c| (c + 1024) as u16)).collect();
        (U16, le_all(&v))
    } else {
        let v: Vec<[i8; 3]> = q.iter().map(|p| p.map(|c| c as i8)).collect();
        (I8, le_all(&v))
    };
    let v = b.vertex_view(&bytes, if short { 6 } else { 3 });
    let pos = b.accessor(Some(v), pos, false, 25, "VEC3");
    let qf: Vec<[f32; 3]> = q.iter().map(|p| p.map(|c| if short { (c + 1024) as f32 } else { c as f32 })).collect();
    b.bounds(pos, &qf);
    let (nrm, nbytes) = if oct {
        (I16, le_all(&oct_normals(&g)))
    } else if short {
        let v: Vec<[i16; 3]> = g.normals_i8.iter().map(|n| n.map(|c| c as i16 * 258)).collect();
        (I16, le_all(&v))
    } else {
        (I8, le_all(&g.normals_i8))
    };
    let v = if oct { b.vertex_view(&nbytes, 8) } else { b.vertex_view(&nbytes, if short { 6 } else { 3 }) };
    if oct {
        b.views[v]["byteStride"] = 8.into();
    }
    let nrm = b.accessor(Some(v), nrm, true, 25, "VEC3");
    let (uvt, uvbytes) = if short {
        let q = if variant == Variant::Uv12 { 16 } else { 257 };
        let v: Vec<[u16; 2]> = g.uvs_u8.iter().map(|u| u.map(|c| c as u16 * q)).collect();
        (U16, le_all(&v))
    } else {
        (U8, le_all(&g.uvs_u8))
    };
    let v = b.vertex_view(&uvbytes, if short { 4 } else { 2 });
    let uv = b.accessor(Some(v), uvt, true, 25, "VEC2");
    let v = b.view(&le_all(&g.indices));
    let idx = b.accessor(Some(v), U16, false, g.indices.len(), "SCALAR");
    let meshes = json!([{"name": "grid", "primitives": [primitive(pos, nrm, &[uv], idx)]}]);
    let offset = if short { -1.0 } else { 0.0 };
    let node = json!([{"mesh": 0, "scale": [step, step, step], "translation": [offset, offset, offset]}]);
    (b, meshes, node)
}

/// The float twin of a quantized grid: the same dequantized numbers as plain floats (for
/// [`Variant::Oct`], the normals that meshopt's octahedral filter decodes).
fn quantized_twin(short: bool, variant: Variant) -> String {
    let oct = variant == Variant::Oct;
    let g = grid();
    let mut b = Builder::default();
    let step = if short { 1.0f32 / 1024.0 } else { 1.0 / 128.0 };
    let positions: Vec<[f32; 3]> = g.positions.iter().map(|p| p.map(|c| (c / step).round() * step)).collect();
    let v = b.view(&le_all(&positions));
    let pos = b.accessor(Some(v), F32, false, 25, "VEC3");
    b.bounds(pos, &positions);
    let normals: Vec<[f32; 3]> = if oct {
        let mut rows = oct_normals(&g);
        meshopt::decode_filter_oct(&mut rows);
        rows.iter().map(|r| [r[0], r[1], r[2]].map(|c| (c as f32 / 32767.0).max(-1.0))).collect()
    } else if short {
        g.normals_i8.iter().map(|n| n.map(|c| (c as f32 * 258.0 / 32767.0).max(-1.0))).collect()
    } else {
        g.normals_i8.iter().map(|&n| normal_f32(n)).collect()
    };
    let v = b.view(&le_all(&normals));
    let nrm = b.accessor(Some(v), F32, false, 25, "VEC3");
    let uvs: Vec<[f32; 2]> = if variant == Variant::Uv12 {
        g.uvs_u8.iter().map(|u| u.map(|c| (c as u16 * 16) as f32 / 65535.0 * UV12_SCALE as f32)).collect()
    } else if short {
        g.uvs_u8.iter().map(|u| u.map(|c| (c as u16 * 257) as f32 / 65535.0)).collect()
    } else {
        g.uvs_u8.iter().map(|&u| uv_f32(u)).collect()
    };
    let v = b.view(&le_all(&uvs));
    let uv = b.accessor(Some(v), F32, false, 25, "VEC2");
    let v = b.view(&le_all(&g.indices));
    let idx = b.accessor(Some(v), U16, false, g.indices.len(), "SCALAR");
    let meshes = json!([{"name": "grid", "primitives": [primitive(pos, nrm, &[uv], idx)]}]);
    b.finish(meshes, json!([{"mesh": 0}]), &[])
}

/// The grid's positions, normals and UVs as single-float accessors.
fn float_attributes(b: &mut Builder, g: &Grid) -> (usize, usize, usize) {
    let v = b.view(&le_all(&g.positions));
    let pos = b.accessor(Some(v), F32, false, 25, "VEC3");
    b.bounds(pos, &g.positions);
    let v = b.view(&le_all(&g.normals_i8.iter().map(|&n| normal_f32(n)).collect::<Vec<_>>()));
    let nrm = b.accessor(Some(v), F32, false, 25, "VEC3");
    let v = b.view(&le_all(&g.uvs_u8.iter().map(|&u| uv_f32(u)).collect::<Vec<_>>()));
    let uv = b.accessor(Some(v), F32, false, 25, "VEC2");
    (pos, nrm, uv)
}

/// The grid in two primitives (the first 8 and the last 24 triangles), only the first with UVs.
fn partial_uvs() -> String {
    let g = grid();
    let mut b = Builder::default();
    let (pos, nrm, uv) = float_attributes(&mut b, &g);
    let v = b.view(&le_all(&g.indices[..24]));
    let first = b.accessor(Some(v), U16, false, 24, "SCALAR");
    let v = b.view(&le_all(&g.indices[24..]));
    let second = b.accessor(Some(v), U16, false, g.indices.len() - 24, "SCALAR");
    let meshes = json!([{"name": "halves", "primitives": [
        primitive(pos, nrm, &[uv], first),
        primitive(pos, nrm, &[], second),
    ]}]);
    b.finish(meshes, json!([{"mesh": 0}]), &[])
}

/// The plain grid with a morph target that lifts every vertex by 0.1 m, at weight 0.5.
fn morph() -> String {
    let g = grid();
    let mut b = Builder::default();
    let (pos, nrm, uv) = float_attributes(&mut b, &g);
    let lift = vec![[0.0f32, 0.1, 0.0]; 25];
    let v = b.view(&le_all(&lift));
    let target = b.accessor(Some(v), F32, false, 25, "VEC3");
    b.bounds(target, &lift);
    let v = b.view(&le_all(&g.indices));
    let idx = b.accessor(Some(v), U16, false, g.indices.len(), "SCALAR");
    let mut p = primitive(pos, nrm, &[uv], idx);
    p["targets"] = json!([{"POSITION": target}]);
    let meshes = json!([{"name": "grid", "primitives": [p], "weights": [0.5]}]);
    b.finish(meshes, json!([{"mesh": 0}]), &[])
}

/// The plain grid as a meshopt-compressed file that keeps uncompressed fallback data: every
/// buffer view also names (nonsense) compressed data through `EXT_meshopt_compression`, which
/// is used, not required; a reader without a decoder reads the fallback.
fn meshopt_fallback() -> String {
    let mut doc: Value = serde_json::from_str(&plain(1.0, &[])).unwrap();
    for view in doc["bufferViews"].as_array_mut().unwrap() {
        let len = view["byteLength"].as_u64().unwrap();
        view["extensions"] = json!({"EXT_meshopt_compression": {
            "buffer": 0, "byteOffset": 0, "byteLength": len.min(16), "byteStride": 4, "count": len / 4, "mode": "ATTRIBUTES"
        }});
    }
    doc["extensionsUsed"] = json!(["EXT_meshopt_compression"]);
    serde_json::to_string_pretty(&doc).unwrap() + "\n"
}

/// Every corpus file and what makes it.
fn corpus() -> Vec<(&'static str, String)> {
    // TEXCOORD_0 that folds every quad onto one square: a texture atlas of repeated tiles.
    let tiles: Vec<[f32; 2]> =
        grid().uvs_u8.iter().map(|u| u.map(|c| if (c / 63) % 2 == 0 { 0.1 } else { 0.4 })).collect();
    vec![
        ("plain.gltf", plain(1.0, &[])),
        ("sparse.gltf", sparse()),
        ("quantized_short.gltf", quantized(true)),
        ("quantized_short_twin.gltf", quantized_twin(true, Variant::Plain)),
        ("quantized_uv12.gltf", quantized_uv12()),
        ("quantized_uv12_twin.gltf", quantized_twin(true, Variant::Uv12)),
        ("quantized_byte.gltf", quantized(false)),
        ("quantized_byte_twin.gltf", quantized_twin(false, Variant::Plain)),
        ("two_sets.gltf", plain(1.0, &[tiles])),
        ("partial_uvs.gltf", partial_uvs()),
        ("centimetres.gltf", plain(100.0, &[])),
        ("morph.gltf", morph()),
        ("meshopt_fallback.gltf", meshopt_fallback()),
        ("meshopt.gltf", meshopt_plain()),
        ("meshopt_quantized.gltf", meshopt_quantized()),
        ("meshopt_quantized_twin.gltf", quantized_twin(true, Variant::Oct)),
    ]
}

#[test]
fn the_corpus_is_what_this_file_makes() {
    let update = std::env::var_os("UPDATE_GLTF").is_some();
    std::fs::create_dir_all("tests/gltf").unwrap();
    for (name, text) in corpus() {
        let path = Path::new("tests/gltf").join(name);
        if update {
            std::fs::write(&path, &text).unwrap();
        } else {
            let on_disk = std::fs::read_to_string(&path).unwrap_or_default();
            assert!(on_disk == text, "{} is not what this test makes; UPDATE_GLTF=1 rewrites it", path.display());
        }
    }
    assert!(!update, "UPDATE_GLTF: rewrote tests/gltf/; run again without it");
}

/// Bakes `mesh` with `extra` flags into `dir/<name>.exr`; returns the path and what was printed.
fn bake(dir: &Path, mesh: &str, name: &str, extra: &[&str]) -> (PathBuf, String) {
    let out = dir.join(format!("{name}.exr"));
    let mut cmd = bin();
    cmd.args(["bake", "--resolution", "64", "--light-dir", "0.3,1,0.2", "--view-dir", "-0.3,1,-0.1", "--mesh"])
        .arg(Path::new("tests/gltf").join(mesh))
        .args(extra)
        .arg("--out")
        .arg(&out);
    let output = cmd.output().unwrap();
    let text = String::from_utf8_lossy(&output.stdout).into_owned() + &String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{mesh}: {text}");
    (out, text)
}

/// Every channel of `a` equals `b` within half-float rounding.
fn same_maps(a: &Path, b: &Path) {
    let (a_img, b_img) = (read_exr(a).unwrap(), read_exr(b).unwrap());
    let report = compare(&a_img, &b_img, 1e-6, 2e-3);
    assert!(report.passed(), "{} differs from {}: {:?}", a.display(), b.display(), report.channels);
    let n: f32 = a_img.channel("N").unwrap().iter().sum();
    assert!(n > 0.0, "{}: no sparkle to compare", a.display());
}

#[test]
fn each_file_bakes_like_its_plain_twin() {
    let dir = scratch("gltf-corpus");
    let (plain, plain_says) = bake(&dir, "plain.gltf", "plain", &[]);
    let (sparse, _) = bake(&dir, "sparse.gltf", "sparse", &[]);
    same_maps(&sparse, &plain);
    for kind in ["short", "byte"] {
        let (q, _) = bake(&dir, &format!("quantized_{kind}.gltf"), kind, &[]);
        let (twin, _) = bake(&dir, &format!("quantized_{kind}_twin.gltf"), &format!("{kind}-twin"), &[]);
        same_maps(&q, &twin);
    }
    // gltfpack 1.3's own `-cc` output (tests/gltf/gltfpack_cc.glb, kept as it was written) of plain.gltf with a base colour texture: quantized,
    // meshopt-compressed with filters, UVs dequantized by the texture transform. Quantization
    // moves normals by up to 1/127, so the maps are close to the plain grid's, not equal.
    let (packed, says) = bake(&dir, "gltfpack_cc.glb", "gltfpack", &[]);
    let texels = |s: &str| s.split(" texels").next().unwrap().rsplit(' ').next().unwrap().to_string();
    assert!(says.contains("uv existing (TEXCOORD_0") && texels(&says) == texels(&plain_says), "{says}");
    let (a, b) = (read_exr(&packed).unwrap(), read_exr(&plain).unwrap());
    let n = |img: &sparklebake::output::ExrImage| img.channel("mean.G").unwrap().iter().sum::<f32>();
    // 8-bit normals move by under 0.01 rad, and the mean of a 13-degree lobe by under 1 %
    // (measured: 0.015 %). Decoded wrongly, the grid would not be one.
    assert!((n(&a) / n(&b) - 1.0).abs() < 0.01, "{} vs {}", n(&a), n(&b));
    // gltfpack's 12-bit UVs: a 16th of the square until the texture transform scales them.
    let (q, _) = bake(&dir, "quantized_uv12.gltf", "uv12", &[]);
    let (twin, _) = bake(&dir, "quantized_uv12_twin.gltf", "uv12-twin", &[]);
    same_maps(&q, &twin);
    // TEXCOORD_0 overlaps itself: --uv auto takes TEXCOORD_1, which is the plain grid's.
    let (two, says) = bake(&dir, "two_sets.gltf", "two", &[]);
    assert!(says.contains("uv existing (TEXCOORD_1 lies in [0, 1]"), "{says}");
    same_maps(&two, &plain);
    let (tile, says) = bake(&dir, "two_sets.gltf", "tile", &["--uv-set", "0"]);
    assert!(says.contains("TEXCOORD_0 overlaps itself") && says.contains("uv unwrap"), "{says}");
    assert!(tile.is_file());
    // Centimetres: warned about, and with --scale 0.01 the metre grid's maps.
    let (_, says) = bake(&dir, "centimetres.gltf", "cm", &[]);
    assert!(says.contains("100.0 m across") && says.contains("--scale 0.01"), "{says}");
    let (cm, says) = bake(&dir, "centimetres.gltf", "cm-scaled", &["--scale", "0.01"]);
    assert!(!says.contains("--scale 0.01"), "{says}");
    same_maps(&cm, &plain);
    let (fallback, _) = bake(&dir, "meshopt_fallback.gltf", "fallback", &[]);
    same_maps(&fallback, &plain);
    let (meshopt, _) = bake(&dir, "meshopt.gltf", "meshopt", &[]);
    same_maps(&meshopt, &plain);
    let (q, _) = bake(&dir, "meshopt_quantized.gltf", "meshopt-q", &[]);
    let (twin, _) = bake(&dir, "meshopt_quantized_twin.gltf", "meshopt-q-twin", &[]);
    same_maps(&q, &twin);
    // Morph targets: the rest pose, said so.
    let (morph, says) = bake(&dir, "morph.gltf", "morph", &[]);
    assert!(says.contains("baked the rest pose: 1 primitives have morph targets"), "{says}");
    same_maps(&morph, &plain);
    // Partial UVs: auto unwraps and says why; existing names the primitive that lacks them.
    let (_, says) = bake(&dir, "partial_uvs.gltf", "partial", &[]);
    assert!(says.contains("TEXCOORD_0 is missing from mesh 0 (halves) primitive 1; unwrapped"), "{says}");
    let out = bin()
        .args(["bake", "--uv", "existing", "--mesh", "tests/gltf/partial_uvs.gltf", "--out"])
        .arg(dir.join("p.exr"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.trim().lines().count() == 1 && err.contains("mesh 0 (halves) primitive 1"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
