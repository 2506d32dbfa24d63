//! The mesh with its atlas UVs as binary glTF, for the engine to draw the maps on.

use glam::{Vec2, Vec3};

use crate::unwrap::UvMesh;

/// Encodes the mesh with its atlas UVs as a binary glTF.
pub fn encode_glb(mesh: &UvMesh, name: &str) -> Vec<u8> {
    encode_triangles_glb(&mesh.positions, &mesh.normals, Some(&mesh.uvs), &mesh.triangles, name)
}

/// Encodes triangles as a binary glTF (positions, normals, optional `TEXCOORD_0`, u32 indices),
/// one node at the origin: positions are in world space, metres.
pub fn encode_triangles_glb(
    positions: &[Vec3],
    normals: &[Vec3],
    uvs: Option<&[Vec2]>,
    triangles: &[[u32; 3]],
    name: &str,
) -> Vec<u8> {
    let n = positions.len();
    let mut bin: Vec<u8> = Vec::with_capacity(n * 32 + triangles.len() * 12);
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in positions {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
        p.to_array().iter().for_each(|v| bin.extend(v.to_le_bytes()));
    }
    let normals_at = bin.len();
    for v in normals {
        v.to_array().iter().for_each(|x| bin.extend(x.to_le_bytes()));
    }
    let uvs_at = bin.len();
    for uv in uvs.unwrap_or(&[]) {
        uv.to_array().iter().for_each(|x| bin.extend(x.to_le_bytes()));
    }
    let indices_at = bin.len();
    for t in triangles {
        t.iter().for_each(|i| bin.extend(i.to_le_bytes()));
    }
    let index_len = bin.len() - indices_at;
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let mut views = vec![(0, normals_at, 34962), (normals_at, uvs_at - normals_at, 34962)];
    let mut accessors = vec![
        serde_json::json!({"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3", "min": lo, "max": hi}),
        serde_json::json!({"bufferView": 1, "componentType": 5126, "count": n, "type": "VEC3"}),
    ];
    let mut attributes = serde_json::json!({"POSITION": 0, "NORMAL": 1});
    if uvs.is_some() {
        attributes["TEXCOORD_0"] = accessors.len().into();
        accessors
            .push(serde_json::json!({"bufferView": views.len(), "componentType": 5126, "count": n, "type": "VEC2"}));
        views.push((uvs_at, indices_at - uvs_at, 34962));
    }
    let indices = accessors.len();
    accessors.push(serde_json::json!({"bufferView": views.len(), "componentType": 5125, "count": triangles.len() * 3, "type": "SCALAR"}));
    views.push((indices_at, index_len, 34963));
    let views: Vec<_> = views
        .into_iter()
        .map(|(offset, len, target)| serde_json::json!({"buffer": 0, "byteOffset": offset, "byteLength": len, "target": target}))
        .collect();
    let json = serde_json::json!({
        "asset": {"version": "2.0", "generator": concat!("sparklebake ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": name}],
        "meshes": [{"name": name, "primitives": [{"attributes": attributes, "indices": indices, "mode": 4, "material": 0}]}],
        "materials": [{"name": "paint", "pbrMetallicRoughness": {"metallicFactor": 0.6, "roughnessFactor": 0.35}}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": views,
        "accessors": accessors,
    });
    let mut json = serde_json::to_vec(&json).expect("json of plain values");
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut glb = Vec::with_capacity(total);
    glb.extend(b"glTF");
    glb.extend(2u32.to_le_bytes());
    glb.extend((total as u32).to_le_bytes());
    glb.extend((json.len() as u32).to_le_bytes());
    glb.extend(b"JSON");
    glb.extend(json);
    glb.extend((bin.len() as u32).to_le_bytes());
    glb.extend(b"BIN\0");
    glb.extend(bin);
    glb
}
