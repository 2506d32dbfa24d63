//! The glTF loader on arbitrary bytes: errors are fine, panics are not.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = sparklebake::mesh::load_slice(data, std::path::Path::new("fuzz.glb"));
});
