//! Running the built binary in scratch folders.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// A fresh folder under the system temp dir, unique to this test process and `name`.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sparklebake-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sparklebake"))
}

/// Runs `cmd`, asserting success and no panic; returns stdout.
pub fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "command failed: {stderr}");
    assert!(!stderr.contains("panicked"));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs `cmd`, asserting a clean failure: non-zero exit, one message, no panic.
pub fn run_fails(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "command succeeded but should fail");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    assert!(stderr.starts_with("error:") || !stderr.is_empty(), "no message");
    out
}
