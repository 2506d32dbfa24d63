//! The sample meshes in `meshes/` are exactly what `sparklebake::shapes` makes:
//! `UPDATE_MESHES=1 cargo test --release --test meshes` rewrites them and fails that run.

use sparklebake::output::{encode_triangles_glb, write_atomic};
use sparklebake::shapes::{self, Shape};

#[test]
fn sample_meshes_are_reproducible() {
    let meshes: [(&str, Shape); 3] = [
        ("plane", shapes::plane(1.0)),
        ("sphere", shapes::sphere(0.5, 48)),
        ("panel", shapes::panel(1.1, 0.7, 2.2, 3.5, 20)),
    ];
    let update = std::env::var_os("UPDATE_MESHES").is_some();
    for (name, s) in meshes {
        let path = format!("meshes/{name}.glb");
        let bytes = encode_triangles_glb(&s.positions, &s.normals, s.uvs.as_deref(), &s.triangles, name);
        if update {
            write_atomic(path.as_ref(), &bytes).unwrap();
            continue;
        }
        assert!(
            std::fs::read(&path).unwrap() == bytes,
            "{path} is not what shapes.rs makes; UPDATE_MESHES=1 rewrites it"
        );
        // And the loader reads back what was made.
        let mesh = sparklebake::mesh::load(path.as_ref()).unwrap();
        assert_eq!(mesh.uvs(0).is_some(), s.uvs.is_some());
        assert!(mesh.triangles.len() <= s.triangles.len() && mesh.triangles.len() + 2 * 48 >= s.triangles.len());
    }
    assert!(!update, "UPDATE_MESHES: rewrote meshes/; run again without it");
}
