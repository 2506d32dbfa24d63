//! Writes the sample meshes of `meshes/`: `cargo run --release --example make_meshes`.

use sparklebake::output::{encode_triangles_glb, write_atomic};
use sparklebake::shapes::{self, Shape};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let meshes: [(&str, Shape); 3] = [
        ("plane", shapes::plane(1.0)),
        ("sphere", shapes::sphere(0.5, 48)),
        ("panel", shapes::panel(1.1, 0.7, 2.2, 3.5, 20)),
    ];
    for (name, s) in meshes {
        let path = format!("meshes/{name}.glb");
        write_atomic(
            path.as_ref(),
            &encode_triangles_glb(&s.positions, &s.normals, s.uvs.as_deref(), &s.triangles, name),
        )?;
        println!("wrote {path}: {} triangles", s.triangles.len());
    }
    Ok(())
}
