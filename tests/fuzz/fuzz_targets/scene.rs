//! Scene files: parse and validate into a job.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(t) = sparklebake::config::parse_toml("fuzz.toml", text) {
        if let Ok(o) = sparklebake::scene::Options::from_table("fuzz.toml", &t) {
            let _ = o.build();
        }
    }
});
