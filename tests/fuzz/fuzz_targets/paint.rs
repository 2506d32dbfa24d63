//! Paint files: parse, and when they parse, build the model and evaluate one geometry.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(p) = sparklebake::paint::parse("fuzz.toml", text, None) {
        if let Ok(m) = sparklebake::sparkle::Model::new(&p, Default::default()) {
            let l = glam::DVec3::new(0.3, 1.0, 0.0).normalize();
            let v = glam::DVec3::new(-0.3, 1.0, 0.0).normalize();
            let _ = m.brdf(glam::DVec3::Y, l, v, sparklebake::sparkle::AngularRadius::from_deg(0.267, "x").unwrap());
        }
    }
});
