//! Writing the bake: EXR atlases, the mesh with atlas UVs as `.glb`, and a PNG preview. Every
//! file is written to a temporary name beside its target and renamed, so a failed bake never
//! leaves a half file nor clobbers an older one.

use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};

mod exr;
mod glb;
mod png;
mod sidecar;

pub use exr::{Channel, EncodedRows, ExrImage, ExrWriter, METADATA, encode_exr, read_exr};
pub use glb::{encode_glb, encode_triangles_glb};
pub use png::encode_png;
pub use sidecar::{ShardPart, ShardRecord, Sidecar, SidecarLayer, UvReport};

/// Why an image could not be encoded; nothing is written then.
#[derive(Debug, Clone, PartialEq)]
pub enum EncodeError {
    /// The planes or rows handed to a writer do not fit its image.
    Shape(String),
    /// The compressor, or the format's crate, failed.
    Codec(String),
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EncodeError::Shape(s) | EncodeError::Codec(s) => f.write_str(s),
        }
    }
}

impl std::error::Error for EncodeError {}

impl WriteError {
    /// The file at `path` could not be encoded.
    pub fn encoding(path: &Path, e: EncodeError) -> Self {
        WriteError { path: path.to_path_buf(), reason: e.to_string() }
    }
}

/// Why an output could not be written.
#[derive(Debug)]
pub struct WriteError {
    pub path: PathBuf,
    pub reason: String,
}

impl fmt::Display for WriteError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: cannot write: {}; check that the folder is writable and the disk not full",
            self.path.display(),
            self.reason
        )
    }
}

impl std::error::Error for WriteError {}

fn write_err(path: &Path, e: impl fmt::Display) -> WriteError {
    WriteError { path: path.to_path_buf(), reason: e.to_string().to_lowercase() }
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| write_err(dir, e))?;
    }
    let name = path.file_name().map_or("out".into(), |n| n.to_string_lossy().into_owned());
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        write_err(path, e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = std::env::temp_dir().join(format!("sparklebake-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let target = dir.join("a.exr");
        write_atomic(&target, b"old").unwrap();
        // A directory in the way of the rename makes the write fail after the temporary exists.
        let blocked = dir.join("b");
        std::fs::create_dir_all(blocked.join("x")).unwrap();
        assert!(write_atomic(&blocked, b"new").is_err());
        assert_eq!(std::fs::read(&target).unwrap(), b"old");
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left.len(), 2, "{left:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
