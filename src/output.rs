//! Writing the bake: EXR atlases, the mesh with atlas UVs as `.glb`, and a PNG preview. Every
//! file is written to a temporary name beside its target and renamed, so a failed bake never
//! leaves a half file nor clobbers an older one.

use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};

use exr::prelude::{
    AnyChannel, AnyChannels, AttributeValue, Blocks, Compression, Encoding, FlatSamples, Image, Layer, LayerAttributes,
    LineOrder, SmallVec, Text, WritableImage, f16,
};

use glam::{Vec2, Vec3};
use rayon::prelude::*;

use crate::unwrap::UvMesh;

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

/// The largest finite half float; larger values are clamped to it (and counted by the caller).
pub const HALF_MAX: f32 = 65504.0;

/// The bits of `v` as a half float (clamped to the largest finite one), little-endian order
/// left to the caller.
#[inline]
pub fn f16_bits(v: f32) -> u16 {
    f16::from_f32(v.min(HALF_MAX)).to_bits()
}

/// The values of one channel, one per pixel, row-major from the top: half floats as they go to
/// the file, or single floats.
#[derive(Debug, Clone, PartialEq)]
pub enum Samples {
    F16(Vec<f16>),
    F32(Vec<f32>),
}

impl Samples {
    pub fn zeros(len: usize, half: bool) -> Self {
        if half { Samples::F16(vec![f16::ZERO; len]) } else { Samples::F32(vec![0.0; len]) }
    }

    /// From single floats, rounded to half floats (clamped to [`HALF_MAX`]) when `half`.
    pub fn from_f32(values: &[f32], half: bool) -> Self {
        if !half {
            return Samples::F32(values.to_vec());
        }
        let mut out = vec![f16::ZERO; values.len()];
        out.par_chunks_mut(1 << 16)
            .zip(values.par_chunks(1 << 16))
            .for_each(|(o, v)| o.iter_mut().zip(v).for_each(|(o, &v)| *o = f16::from_f32(v.min(HALF_MAX))));
        Samples::F16(out)
    }

    pub fn len(&self) -> usize {
        match self {
            Samples::F16(v) => v.len(),
            Samples::F32(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    #[inline]
    pub fn get(&self, i: usize) -> f32 {
        match self {
            Samples::F16(v) => v[i].to_f32(),
            Samples::F32(v) => v[i],
        }
    }

    pub fn to_f32(&self) -> Vec<f32> {
        match self {
            Samples::F16(v) => v.iter().map(|x| x.to_f32()).collect(),
            Samples::F32(v) => v.clone(),
        }
    }

    /// Zeroes every value outside `keep`.
    pub fn zero_outside(&mut self, keep: std::ops::Range<usize>) {
        match self {
            Samples::F16(v) => {
                v[..keep.start].fill(f16::ZERO);
                v[keep.end..].fill(f16::ZERO);
            }
            Samples::F32(v) => {
                v[..keep.start].fill(0.0);
                v[keep.end..].fill(0.0);
            }
        }
    }

    /// Copies `len` values from `src` at `from` to `self` at `to`; the two must have the same type.
    pub fn copy_from(&mut self, to: usize, src: &Samples, from: usize, len: usize) -> Result<(), String> {
        match (self, src) {
            (Samples::F16(d), Samples::F16(s)) => d[to..to + len].copy_from_slice(&s[from..from + len]),
            (Samples::F32(d), Samples::F32(s)) => d[to..to + len].copy_from_slice(&s[from..from + len]),
            _ => return Err("half and single floats mixed; bake every part with the same --float".into()),
        }
        Ok(())
    }
}

/// One channel to write or read: name and values.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    pub name: String,
    pub values: Samples,
}

/// Name of the header attribute that holds how the image was made (JSON text).
pub const METADATA: &str = "sparklebake";

/// Encodes an EXR with ZIP compression, each channel in its own sample type, and `metadata`
/// (JSON saying how the image was made) as a text attribute of the header.
pub fn encode_exr(width: u32, height: u32, channels: Vec<Channel>, metadata: &str) -> Result<Vec<u8>, String> {
    let size = (width as usize, height as usize);
    let list: Vec<AnyChannel<FlatSamples>> = channels
        .into_iter()
        .map(|c| {
            let samples = match c.values {
                Samples::F16(v) => FlatSamples::F16(v),
                Samples::F32(v) => FlatSamples::F32(v),
            };
            AnyChannel::new(c.name.as_str(), samples)
        })
        .collect();
    let mut attrs = LayerAttributes::default();
    attrs.software_name = Some(Text::from(concat!("sparklebake ", env!("CARGO_PKG_VERSION"))));
    // One attribute only: the exr crate writes custom attributes in hash-map order, which
    // changes from run to run, and the bytes must not.
    attrs.other.insert(Text::from(METADATA), AttributeValue::Text(Text::from(metadata)));
    let encoding =
        Encoding { compression: Compression::ZIP16, blocks: Blocks::ScanLines, line_order: LineOrder::Increasing };
    let layer = Layer::new(size, attrs, encoding, AnyChannels::sort(SmallVec::from_vec(list)));
    let mut buf = std::io::Cursor::new(Vec::new());
    Image::from_layer(layer).write().to_buffered(&mut buf).map_err(|e| e.to_string())?;
    Ok(buf.into_inner())
}

/// An EXR read back: its size, channels (sorted by name, as EXR stores them), whether they were
/// half floats, and its metadata attribute.
#[derive(Debug, Clone)]
pub struct ExrImage {
    pub width: u32,
    pub height: u32,
    pub channels: Vec<Channel>,
    pub half: bool,
    pub metadata: Option<String>,
}

impl ExrImage {
    /// The values of a channel as single floats.
    pub fn channel(&self, name: &str) -> Option<Vec<f32>> {
        self.samples(name).map(Samples::to_f32)
    }

    pub fn samples(&self, name: &str) -> Option<&Samples> {
        self.channels.iter().find(|c| c.name == name).map(|c| &c.values)
    }
}

/// Reads the first layer of an EXR file with all its channels in their sample types
/// (unsigned-integer channels, which sparklebake never writes, as single floats).
pub fn read_exr(path: &Path) -> Result<ExrImage, String> {
    let image = exr::prelude::read_first_flat_layer_from_file(path).map_err(|e| {
        format!(
            "{}: cannot read exr: {}; give an EXR written by sparklebake",
            path.display(),
            e.to_string().to_lowercase()
        )
    })?;
    let layer = image.layer_data;
    let half = layer.channel_data.list.iter().all(|c| matches!(c.sample_data, FlatSamples::F16(_)));
    let channels = layer
        .channel_data
        .list
        .iter()
        .map(|c| Channel {
            name: c.name.to_string(),
            values: match &c.sample_data {
                FlatSamples::F16(v) => Samples::F16(v.clone()),
                other => Samples::F32(other.values_as_f32().collect()),
            },
        })
        .collect();
    let metadata = match layer.attributes.other.get(&Text::from(METADATA)) {
        Some(AttributeValue::Text(t)) => Some(t.to_string()),
        _ => None,
    };
    Ok(ExrImage { width: layer.size.0 as u32, height: layer.size.1 as u32, channels, half, metadata })
}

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

/// Encodes a tone-mapped sRGB preview of a luminance map: `1 - exp(-L / white)` per channel,
/// so the mean flake lobe shows as a dim glow and sparkles saturate.
pub fn encode_png(width: u32, height: u32, rgb: [&[f32]; 3], white: f32) -> Result<Vec<u8>, String> {
    let mut pixels = Vec::with_capacity((width * height * 3) as usize);
    for i in 0..(width * height) as usize {
        for c in rgb {
            let x = 1.0 - (-c[i] / white).exp();
            let s = if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * x.powf(1.0 / 2.4) - 0.055 };
            pixels.push((s.clamp(0.0, 1.0) * 255.0 + 0.5) as u8);
        }
    }
    let mut out = Vec::new();
    // A preview: fast compression, since a 4096² deflate at the default level costs more than the bake.
    let encoder = image::codecs::png::PngEncoder::new_with_quality(
        &mut out,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    );
    image::ImageEncoder::write_image(encoder, &pixels, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| e.to_string())?;
    Ok(out)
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
