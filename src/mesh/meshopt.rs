//! `EXT_meshopt_compression` and its ratified twin `KHR_meshopt_compression`: a buffer view whose
//! bytes are meshoptimizer's codec output, held in another buffer. gltfpack writes these by
//! default. The view's own buffer is a *fallback*: when it has data (a `uri`, or the GLB chunk)
//! that data is read as it is; when it has none, each compressed view is decoded into it here,
//! and the accessors then read it like any other buffer.

use gltf::buffer::Data;
use serde_json::Value;

/// The extension's names, both read the same way (the KHR one adds the `COLOR` filter).
pub(super) const NAMES: [&str; 2] = ["EXT_meshopt_compression", "KHR_meshopt_compression"];

/// The most decoded bytes accepted per compressed byte. The codecs reach about 64 (vertices)
/// and 24 (triangles) on constant data; a larger claim is a corrupt `count`, refused before it
/// allocates.
const MAX_RATIO: usize = 1024;

/// The most bytes that `compressed` bytes may decode to.
pub(super) fn decoded_limit(compressed: usize) -> usize {
    compressed.saturating_mul(MAX_RATIO).saturating_add(1 << 16)
}

/// Whether `buffer` is a fallback with no data of its own, to be filled by decoding.
pub(super) fn is_empty_fallback(buffer: &gltf::Buffer) -> bool {
    let marked = NAMES
        .iter()
        .any(|n| buffer.extension_value(n).and_then(|e| e.get("fallback")).and_then(Value::as_bool) == Some(true));
    marked && matches!(buffer.source(), gltf::buffer::Source::Bin)
}

/// Decodes every compressed view whose buffer is an empty fallback (`empty[b]`) into that
/// buffer. The error names the view and the cause.
pub(super) fn decode_views(document: &gltf::Document, buffers: &mut [Data], empty: &[bool]) -> Result<(), String> {
    for view in document.views() {
        let Some((name, ext)) = NAMES.iter().find_map(|n| view.extension_value(n).map(|e| (*n, e))) else {
            continue;
        };
        let target = view.buffer().index();
        if !empty.get(target).copied().unwrap_or(false) {
            continue; // the fallback's own data is read
        }
        let what = |why: String| format!("buffer view {} ({name}) {why}", view.index());
        let field = |k: &str| ext.get(k).and_then(Value::as_u64).and_then(|v| usize::try_from(v).ok());
        let (Some(source), Some(length), Some(stride), Some(count)) =
            (field("buffer"), field("byteLength"), field("byteStride"), field("count"))
        else {
            return Err(what("lacks one of buffer, byteLength, byteStride and count".into()));
        };
        let offset = field("byteOffset").unwrap_or(0);
        let mode = ext.get("mode").and_then(Value::as_str).unwrap_or("(none)");
        let filter = ext.get("filter").and_then(Value::as_str).unwrap_or("NONE");
        if empty.get(source) != Some(&false) {
            return Err(what(format!("takes its data from buffer {source}, which is missing or has no data")));
        }
        let src = offset
            .checked_add(length)
            .and_then(|end| buffers[source].0.get(offset..end))
            .ok_or_else(|| what(format!("lies past the end of buffer {source}")))?;
        let size = count.checked_mul(stride).filter(|&s| s <= view.length()).ok_or_else(|| {
            what(format!("decodes {count} x {stride} bytes, more than its {}-byte view", view.length()))
        })?;
        if size > decoded_limit(length) {
            return Err(what(format!("claims {count} elements from {length} compressed bytes")));
        }
        let decoded = decode(src, mode, filter, count, stride).map_err(what)?;
        let out = buffers[target]
            .0
            .get_mut(view.offset()..view.offset() + size)
            .ok_or_else(|| what(format!("lies past the end of its fallback buffer {target}")))?;
        out.copy_from_slice(&decoded);
    }
    Ok(())
}

/// One view's decoded bytes, `count` elements of `stride` bytes, little-endian.
fn decode(src: &[u8], mode: &str, filter: &str, count: usize, stride: usize) -> Result<Vec<u8>, String> {
    let native = |e: meshopt::Error| format!("does not decode: the compressed data is malformed ({e})");
    if mode != "ATTRIBUTES" && filter != "NONE" {
        return Err(format!("has filter {filter} on mode {mode}; filters apply to ATTRIBUTES only"));
    }
    match (mode, stride) {
        ("TRIANGLES", _) if count % 3 != 0 => {
            Err(format!("has mode TRIANGLES and a count of {count}, not whole triangles"))
        }
        ("TRIANGLES", 2) => Ok(le(&meshopt::decode_index_buffer::<u16>(src, count).map_err(native)?)),
        ("TRIANGLES", 4) => Ok(le(&meshopt::decode_index_buffer::<u32>(src, count).map_err(native)?)),
        ("INDICES", 2) => Ok(le(&meshopt::decode_index_sequence::<u16>(src, count).map_err(native)?)),
        ("INDICES", 4) => Ok(le(&meshopt::decode_index_sequence::<u32>(src, count).map_err(native)?)),
        ("ATTRIBUTES", s) if s % 4 == 0 && (4..=256).contains(&s) => {
            let unfilter = unfilter(filter, s)?;
            let mut bytes = vertices(src, count, s).map_err(native)?;
            unfilter(&mut bytes);
            Ok(bytes)
        }
        _ => Err(format!("has mode {mode} with byteStride {stride}, which the extension does not define")),
    }
}

/// One vertex of `N` bytes, for the decoder's element type.
#[derive(Clone, Copy)]
struct Vertex<const N: usize>([u8; N]);

impl<const N: usize> Default for Vertex<N> {
    fn default() -> Self {
        Vertex([0; N])
    }
}

fn vertices_of<const N: usize>(src: &[u8], count: usize) -> meshopt::Result<Vec<u8>> {
    Ok(meshopt::decode_vertex_buffer::<Vertex<N>>(src, count)?.into_iter().flat_map(|v| v.0).collect())
}

/// The vertex decoder takes its stride from the element type: one instance per allowed stride.
fn vertices(src: &[u8], count: usize, stride: usize) -> meshopt::Result<Vec<u8>> {
    macro_rules! strides {
        ($($n:literal)*) => {
            match stride {
                $($n => vertices_of::<$n>(src, count),)*
                _ => unreachable!("stride {stride} was checked to be a multiple of 4 up to 256"),
            }
        };
    }
    strides!(4 8 12 16 20 24 28 32 36 40 44 48 52 56 60 64 68 72 76 80 84 88 92 96 100 104 108 112
        116 120 124 128 132 136 140 144 148 152 156 160 164 168 172 176 180 184 188 192 196 200 204
        208 212 216 220 224 228 232 236 240 244 248 252 256)
}

/// What undoes `filter` in place on vertices of `stride` bytes.
fn unfilter(filter: &str, stride: usize) -> Result<fn(&mut [u8]), String> {
    Ok(match (filter, stride) {
        ("NONE", _) => |_| {},
        ("OCTAHEDRAL", 4) => |b| through::<i8, 4>(b, |v| meshopt::decode_filter_oct(v)),
        ("OCTAHEDRAL", 8) => |b| through::<i16, 4>(b, |v| meshopt::decode_filter_oct(v)),
        ("QUATERNION", 8) => |b| through::<i16, 4>(b, meshopt::decode_filter_quat),
        // Each 32-bit component is decoded in isolation, whatever the stride.
        ("EXPONENTIAL", _) => |b| through::<u32, 1>(b, meshopt::decode_filter_exp::<1>),
        ("COLOR", 4) => |b| through::<u8, 4>(b, |v| meshopt::decode_filter_color(v)),
        ("COLOR", 8) => |b| through::<u16, 4>(b, |v| meshopt::decode_filter_color(v)),
        _ => return Err(format!("has filter {filter} with byteStride {stride}, which the extension does not define")),
    })
}

/// Little-endian scalars, to and from bytes.
trait Scalar: Copy + Default {
    const SIZE: usize;
    fn read(b: &[u8]) -> Self;
    fn write(self, b: &mut [u8]);
}

macro_rules! scalar {
    ($($t:ty),*) => {$(
        impl Scalar for $t {
            const SIZE: usize = std::mem::size_of::<$t>();
            fn read(b: &[u8]) -> Self {
                <$t>::from_le_bytes(b.try_into().expect("a slice of the scalar's size"))
            }
            fn write(self, b: &mut [u8]) {
                b.copy_from_slice(&self.to_le_bytes());
            }
        }
    )*};
}
scalar!(i8, u8, i16, u16, u32);

/// Runs `f` on `bytes` seen as rows of `K` scalars `T`, and writes the rows back.
fn through<T: Scalar, const K: usize>(bytes: &mut [u8], f: impl FnOnce(&mut [[T; K]])) {
    let mut rows: Vec<[T; K]> = bytes
        .chunks_exact(T::SIZE * K)
        .map(|row| std::array::from_fn(|k| T::read(&row[k * T::SIZE..(k + 1) * T::SIZE])))
        .collect();
    f(&mut rows);
    for (row, out) in rows.iter().zip(bytes.chunks_exact_mut(T::SIZE * K)) {
        for (k, v) in row.iter().enumerate() {
            v.write(&mut out[k * T::SIZE..(k + 1) * T::SIZE]);
        }
    }
}

fn le<T: Scalar>(values: &[T]) -> Vec<u8> {
    let mut out = vec![0; values.len() * T::SIZE];
    for (v, b) in values.iter().zip(out.chunks_exact_mut(T::SIZE)) {
        v.write(b);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vertices_and_indices_come_back_as_encoded() {
        let verts: Vec<[f32; 3]> = (0..100).map(|i| [i as f32 * 0.25, (i % 7) as f32, -(i as f32)]).collect();
        let enc = meshopt::encode_vertex_buffer(&verts).unwrap();
        let bytes: Vec<u8> = verts.iter().flatten().flat_map(|c| c.to_le_bytes()).collect();
        assert_eq!(decode(&enc, "ATTRIBUTES", "NONE", 100, 12).unwrap(), bytes);
        let idx: Vec<u32> = (0..30).flat_map(|t| [t, t + 1, t + 2]).collect();
        let enc = meshopt::encode_index_buffer(&idx, 32).unwrap();
        // The triangle codec may rotate a triangle's corners, never its winding.
        let got = decode(&enc, "TRIANGLES", "NONE", 90, 2).unwrap();
        for (t, want) in got.chunks_exact(6).zip(idx.chunks_exact(3)) {
            let t: Vec<u32> = t.chunks_exact(2).map(|b| u16::read(b) as u32).collect();
            assert!((0..3).any(|r| (0..3).all(|k| t[(k + r) % 3] == want[k])), "{t:?} is not {want:?}");
        }
        let enc = meshopt::encode_index_sequence(&idx, 32).unwrap();
        assert_eq!(decode(&enc, "INDICES", "NONE", 90, 4).unwrap(), le(&idx));
    }

    #[test]
    fn the_octahedral_filter_gives_unit_normals_back() {
        let normals: Vec<[f32; 4]> = (0..64)
            .map(|i| {
                let (a, b) = (i as f32 * 0.37, i as f32 * 0.11 - 3.0);
                let n = glam::Vec3::new(a.cos() * b.cos(), b.sin(), a.sin() * b.cos()).normalize();
                [n.x, n.y, n.z, 0.0]
            })
            .collect();
        let oct: Vec<[i16; 4]> = meshopt::encode_filter_oct(&normals, 16);
        let enc = meshopt::encode_vertex_buffer(&oct).unwrap();
        let bytes = decode(&enc, "ATTRIBUTES", "OCTAHEDRAL", 64, 8).unwrap();
        for (n, row) in normals.iter().zip(bytes.chunks_exact(8)) {
            let c = |k: usize| i16::read(&row[2 * k..2 * k + 2]) as f32 / 32767.0;
            let got = glam::Vec3::new(c(0), c(1), c(2));
            assert!((got - glam::Vec3::new(n[0], n[1], n[2])).length() < 2e-4, "{n:?} -> {got}");
        }
    }

    #[test]
    fn bad_streams_and_shapes_are_refused() {
        assert!(decode(&[0xA0, 1, 2, 3], "ATTRIBUTES", "NONE", 10, 12).unwrap_err().contains("malformed"));
        assert!(decode(&[], "ATTRIBUTES", "NONE", 10, 6).unwrap_err().contains("byteStride 6"));
        assert!(decode(&[], "TRIANGLES", "NONE", 10, 2).unwrap_err().contains("not whole triangles"));
        assert!(decode(&[], "INDICES", "OCTAHEDRAL", 3, 2).unwrap_err().contains("ATTRIBUTES only"));
        assert!(decode(&[], "ATTRIBUTES", "QUATERNION", 3, 4).unwrap_err().contains("filter QUATERNION"));
    }
}
