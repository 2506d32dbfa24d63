//! OpenEXR: scanline files of ZIP blocks of 16 rows, encoded band by band as the bake goes and
//! joined in order, and read back for `diff`, `merge` and the tests.

use std::path::Path;

use rayon::prelude::*;

use crate::samples::Samples;

use super::EncodeError;

use exr::prelude::{AttributeValue, Compression, FlatSamples, LayerAttributes, LineOrder, SmallVec, Text};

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
pub fn encode_exr(width: u32, height: u32, channels: Vec<Channel>, metadata: &str) -> Result<Vec<u8>, EncodeError> {
    let names: Vec<String> = channels.iter().map(|c| c.name.clone()).collect();
    let half = channels.iter().all(|c| matches!(c.values, Samples::F16(_)));
    if channels.iter().any(|c| matches!(c.values, Samples::F16(_)) != half) {
        return Err(EncodeError::Shape("half and single floats mixed in one image".into()));
    }
    let mut writer = ExrWriter::new(width, height, &names, half)?;
    let planes: Vec<&Samples> = channels.iter().map(|c| &c.values).collect();
    let rows = writer.encode(0, &planes)?;
    writer.add(rows)?;
    writer.finish(metadata)
}

/// Lines of a ZIP block.
const BLOCK_LINES: usize = 16;

/// An EXR written a band of rows at a time. [`ExrWriter::encode`] compresses the ZIP blocks
/// (16 lines) that its rows cover on the caller's thread, so bands compress in parallel; the
/// blocks are kept compressed until [`ExrWriter::finish`] writes the header with the metadata,
/// which is known only at the end of a bake. The bytes do not depend on how the rows were cut
/// into bands, nor on the thread count.
#[derive(Debug)]
pub struct ExrWriter {
    width: usize,
    height: usize,
    /// For each channel in EXR order (sorted by name), its place in the caller's order.
    order: Vec<usize>,
    half: bool,
    /// The header, with the metadata left empty until `finish` (compression does not read it).
    headers: exr::meta::Headers,
    chunks: Vec<Option<exr::block::chunk::Chunk>>,
    /// Lines of the blocks that straddle two `encode` calls, per block.
    pending: std::collections::BTreeMap<usize, Vec<Option<Vec<u8>>>>,
    /// The compressed all-zero block of full and of last-block height.
    zero: [std::sync::OnceLock<exr::block::chunk::Chunk>; 2],
}

/// What one [`ExrWriter::encode`] produced: compressed blocks, and the lines of blocks it covers
/// only in part.
#[derive(Debug, Default)]
pub struct EncodedRows {
    chunks: Vec<(usize, exr::block::chunk::Chunk)>,
    /// Lines of blocks covered in part, each as its even then its odd bytes (see `encode`).
    lines: Vec<(usize, Vec<u8>)>,
}

impl ExrWriter {
    /// An image of `names` channels, all half or all single floats.
    pub fn new(width: u32, height: u32, names: &[String], half: bool) -> Result<Self, EncodeError> {
        use exr::meta::attribute::{ChannelDescription, SampleType};
        use exr::meta::header::Header;
        let mut order: Vec<usize> = (0..names.len()).collect();
        order.sort_by(|&a, &b| names[a].as_bytes().cmp(names[b].as_bytes()));
        if order.windows(2).any(|w| names[w[0]] == names[w[1]]) {
            return Err(EncodeError::Shape("two channels of the same name".into()));
        }
        let sample = if half { SampleType::F16 } else { SampleType::F32 };
        let mut list = SmallVec::new();
        for &i in &order {
            let name = Text::new_or_none(&names[i])
                .ok_or_else(|| EncodeError::Shape(format!("channel name `{}` is not ascii", names[i])))?;
            list.push(ChannelDescription::named(name, sample));
        }
        let size = (width as usize, height as usize);
        let header = Header::new(Text::from(""), size, list)
            .with_encoding(Compression::ZIP16, exr::meta::BlockDescription::ScanLines, LineOrder::Increasing)
            .with_attributes(layer_attributes(""));
        let blocks = (height as usize).div_ceil(BLOCK_LINES);
        Ok(ExrWriter {
            width: width as usize,
            height: height as usize,
            order,
            half,
            headers: SmallVec::from_vec(vec![header]),
            chunks: vec![None; blocks],
            pending: Default::default(),
            zero: Default::default(),
        })
    }

    /// Encodes lines `y0..y0 + n`, given one plane of `n * width` samples per channel in the
    /// order of `names`. Blocks wholly inside are compressed (in parallel), the others' lines
    /// kept for [`ExrWriter::add`] to complete.
    pub fn encode(&self, y0: usize, planes: &[&Samples]) -> Result<EncodedRows, EncodeError> {
        let n = planes.first().map_or(0, |p| p.len() / self.width.max(1));
        if planes.len() != self.order.len()
            || planes.iter().any(|p| p.len() != n * self.width || matches!(p, Samples::F16(_)) != self.half)
            || y0 + n > self.height
        {
            return Err(EncodeError::Shape(format!("rows {y0}..{} do not fit the image", y0 + n)));
        }
        let half_line = self.order.len() * self.width * if self.half { 1 } else { 2 };
        // OpenEXR's ZIP first splits a block's little-endian bytes into its even and its odd
        // ones; the lines are written straight into those two halves. Line `y`'s share: per
        // channel in EXR order, the even then the odd bytes of its samples.
        let split_line = |y: usize, evens: &mut [u8], odds: &mut [u8]| {
            let (a, b) = ((y - y0) * self.width, (y - y0 + 1) * self.width);
            let mut at = 0;
            for &c in &self.order {
                match planes[c] {
                    Samples::F16(v) => {
                        let (e, o) = (&mut evens[at..at + self.width], &mut odds[at..at + self.width]);
                        for ((e, o), x) in e.iter_mut().zip(o.iter_mut()).zip(&v[a..b]) {
                            [*e, *o] = x.to_bits().to_le_bytes();
                        }
                        at += self.width;
                    }
                    Samples::F32(v) => {
                        let (e, o) = (&mut evens[at..at + 2 * self.width], &mut odds[at..at + 2 * self.width]);
                        for ((e, o), x) in e.chunks_exact_mut(2).zip(o.chunks_exact_mut(2)).zip(&v[a..b]) {
                            let [b0, b1, b2, b3] = x.to_le_bytes();
                            e.copy_from_slice(&[b0, b2]);
                            o.copy_from_slice(&[b1, b3]);
                        }
                        at += 2 * self.width;
                    }
                }
            }
        };
        thread_local! {
            /// A block's split bytes before compression, kept from block to block: every byte is
            /// written, so it is never cleared.
            static BLOCK: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
        }
        let blocks = y0 / BLOCK_LINES..(y0 + n).div_ceil(BLOCK_LINES);
        let whole = |b: usize| b * BLOCK_LINES >= y0 && ((b + 1) * BLOCK_LINES).min(self.height) <= y0 + n;
        let chunks = blocks
            .clone()
            .into_par_iter()
            .filter(|&b| whole(b))
            .map(|b| {
                BLOCK.with_borrow_mut(|split| {
                    let lines = self.lines(b);
                    split.resize(2 * lines.len() * half_line, 0);
                    let (evens, odds) = split.split_at_mut(lines.len() * half_line);
                    for (k, y) in lines.enumerate() {
                        let at = k * half_line..(k + 1) * half_line;
                        split_line(y, &mut evens[at.clone()], &mut odds[at]);
                    }
                    self.compress(b, split).map(|c| (b, c))
                })
            })
            .collect::<Result<Vec<_>, EncodeError>>()?;
        let lines = blocks.filter(|&b| !whole(b)).flat_map(|b| self.lines(b)).filter(|y| (y0..y0 + n).contains(y));
        let line = |y: usize| {
            let mut halves = vec![0u8; 2 * half_line];
            let (evens, odds) = halves.split_at_mut(half_line);
            split_line(y, evens, odds);
            (y, halves)
        };
        Ok(EncodedRows { chunks, lines: lines.map(line).collect() })
    }

    /// Keeps what [`ExrWriter::encode`] produced, compressing the blocks it completes.
    pub fn add(&mut self, rows: EncodedRows) -> Result<(), EncodeError> {
        for (b, chunk) in rows.chunks {
            self.chunks[b] = Some(chunk);
        }
        for (y, halves) in rows.lines {
            let b = y / BLOCK_LINES;
            let count = self.lines(b).len();
            let lines = self.pending.entry(b).or_insert_with(|| vec![None; count]);
            lines[y - b * BLOCK_LINES] = Some(halves);
            if lines.iter().all(Option::is_some) {
                // Every line's even bytes, then every line's odd ones.
                let lines: Vec<Vec<u8>> = self.pending.remove(&b).into_iter().flatten().flatten().collect();
                let half = |k: usize| {
                    lines.iter().flat_map(move |l| l[k * l.len() / 2..(k + 1) * l.len() / 2].iter().copied())
                };
                let split: Vec<u8> = half(0).chain(half(1)).collect();
                self.chunks[b] = Some(self.compress(b, &split)?);
            }
        }
        Ok(())
    }

    /// The file: the header with `metadata`, then every block. Fails if a row was never given.
    pub fn finish(mut self, metadata: &str) -> Result<Vec<u8>, EncodeError> {
        use exr::block::writer::ChunksWriter;
        let missing = self.chunks.iter().filter(|c| c.is_none()).count();
        if missing > 0 {
            return Err(EncodeError::Shape(format!("{missing} blocks of rows of the image were never baked")));
        }
        let chunks: Vec<_> = std::mem::take(&mut self.chunks).into_iter().flatten().collect();
        self.headers[0].own_attributes = layer_attributes(metadata);
        let mut buf = std::io::Cursor::new(Vec::new());
        exr::block::write(&mut buf, self.headers, true, |_, writer| {
            for (i, chunk) in chunks.into_iter().enumerate() {
                writer.write_chunk(i, chunk)?;
            }
            Ok(())
        })
        .map_err(|e| EncodeError::Codec(e.to_string()))?;
        Ok(buf.into_inner())
    }

    fn lines(&self, block: usize) -> std::ops::Range<usize> {
        block * BLOCK_LINES..((block + 1) * BLOCK_LINES).min(self.height)
    }

    /// Compresses block `block` given as its split bytes (see [`ExrWriter::encode`]).
    fn compress(&self, block: usize, split: &[u8]) -> Result<exr::block::chunk::Chunk, EncodeError> {
        use exr::block::chunk::{Chunk, CompressedBlock, CompressedScanLineBlock};
        let lines = self.lines(block);
        let chunk = |compressed_pixels_le| Chunk {
            layer_index: 0,
            compressed_block: CompressedBlock::ScanLine(CompressedScanLineBlock {
                y_coordinate: lines.start as i32,
                compressed_pixels_le,
            }),
        };
        // Empty rows are common (shards, atlas margins): their block compresses to the same bytes
        // wherever it is, but for its position.
        if split.iter().fold(0u8, |any, &b| any | b) == 0 {
            let zero = &self.zero[usize::from(lines.len() < BLOCK_LINES)];
            let template = match zero.get() {
                Some(c) => c.clone(),
                None => zero.get_or_init(|| chunk(zip_split(split).expect("a zero block compresses"))).clone(),
            };
            return Ok(at_block(template, lines.start));
        }
        zip_split(split).map(chunk)
    }
}

/// zlib level of the ZIP blocks: zlib-rs at 4 compresses these maps (long runs between smooth
/// channels) about as tight as the exr crate's miniz at 4 (within 5 %), in a third of the time.
const ZIP_LEVEL: i32 = 4;

/// OpenEXR's ZIP compression of one block whose little-endian bytes were split into the even
/// and the odd ones (`split`: all the even bytes, then all the odd): every byte replaced by its
/// difference to the one before plus 128, then zlib. A block that would not shrink is stored as
/// its bytes, which readers recognise by the size. A pure function of the bytes: zlib-rs's
/// output does not depend on the CPU.
fn zip_split(split: &[u8]) -> Result<Vec<u8>, EncodeError> {
    /// Space kept from block to block on each thread: the differences, zlib's output and its
    /// state (fresh megabyte buffers and a fresh state per block cost page faults and zeroing;
    /// a reset state compresses as a new one).
    #[derive(Default)]
    struct Space {
        predicted: Vec<u8>,
        out: Vec<u8>,
        zlib: Option<zlib_rs::Deflate>,
    }
    thread_local! {
        static SPACE: std::cell::RefCell<Space> = std::cell::RefCell::new(Space::default());
    }
    let n = split.len();
    let Some(&first) = split.first() else { return Ok(Vec::new()) };
    SPACE.with_borrow_mut(|Space { predicted, out, zlib }| {
        predicted.clear();
        predicted.push(first);
        predicted.extend(split[1..].iter().zip(split).map(|(b, before)| b.wrapping_sub(*before).wrapping_add(128)));
        let bound = zlib_rs::compress_bound(n);
        if out.len() < bound {
            out.resize(bound, 0);
        }
        let zlib =
            zlib.get_or_insert_with(|| zlib_rs::Deflate::new_with_config(zlib_rs::DeflateConfig::new(ZIP_LEVEL)));
        zlib.reset();
        // The whole output bound at once: one call ends the stream.
        let status = zlib.compress(predicted, out, zlib_rs::DeflateFlush::Finish);
        if status != Ok(zlib_rs::Status::StreamEnd) {
            return Err(EncodeError::Codec(format!("zlib failed to compress a block ({status:?})")));
        }
        let written = &out[..zlib.total_out() as usize];
        if written.len() < n {
            return Ok(written.to_vec());
        }
        // Stored: the bytes interleaved again.
        let (evens, odds) = split.split_at(n.div_ceil(2));
        let mut raw = Vec::with_capacity(n);
        for (k, e) in evens.iter().enumerate() {
            raw.push(*e);
            raw.extend(odds.get(k));
        }
        Ok(raw)
    })
}

/// A compressed scan-line block moved to start at line `y`.
fn at_block(mut chunk: exr::block::chunk::Chunk, y: usize) -> exr::block::chunk::Chunk {
    if let exr::block::chunk::CompressedBlock::ScanLine(b) = &mut chunk.compressed_block {
        b.y_coordinate = y as i32;
    }
    chunk
}

/// The header attributes of every EXR sparklebake writes.
fn layer_attributes(metadata: &str) -> LayerAttributes {
    let mut attrs = LayerAttributes::default();
    attrs.software_name = Some(Text::from(concat!("sparklebake ", env!("CARGO_PKG_VERSION"))));
    // One attribute only: the exr crate writes custom attributes in hash-map order, which
    // changes from run to run, and the bytes must not.
    attrs.other.insert(Text::from(METADATA), AttributeValue::Text(Text::from(metadata)));
    attrs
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::write_atomic;

    /// Bands given in any order and any height give the bytes of the whole image at once, and
    /// the exr crate reads back every sample: of blocks compressed, of the cached zero block
    /// moved to its rows, and of a block of noise that is stored raw because it would not shrink.
    #[test]
    fn rows_in_pieces_make_the_same_file() {
        for half in [true, false] {
            rows_in_pieces(half);
        }
    }

    fn rows_in_pieces(half: bool) {
        let (w, h) = (37u32, 53u32);
        // Rows 16..48 are empty: two blocks from the one cached zero block, moved to their rows.
        // Rows 48.. are noise in every bit.
        let value = |i: u32, k: f32| match i / w {
            16..48 => 0.0,
            48.. => f32::from_bits(crate::sparkle::random::mix64(i as u64 ^ k.to_bits() as u64) as u32 >> 2),
            _ => ((i as f32 * k).sin() * 4.0).max(0.0),
        };
        let plane = |k: f32| Samples::from_f32(&(0..w * h).map(|i| value(i, k)).collect::<Vec<_>>(), half);
        let planes = [plane(0.37), plane(1.1)];
        let names = ["mean.R".to_string(), "A".to_string()];
        let whole = encode_exr(
            w,
            h,
            names.iter().zip(&planes).map(|(n, p)| Channel { name: n.clone(), values: p.clone() }).collect(),
            "{}",
        )
        .unwrap();
        let path = std::env::temp_dir().join(format!("sparklebake-pieces-{}-{half}.exr", std::process::id()));
        write_atomic(&path, &whole).unwrap();
        let back = read_exr(&path).unwrap();
        std::fs::remove_file(&path).ok();
        for (n, p) in names.iter().zip(&planes) {
            assert!(back.samples(n) == Some(p), "{n} read back differs (half {half})");
        }
        let mut writer = ExrWriter::new(w, h, &names, half).unwrap();
        for rows in [40..53, 7..40, 0..7] {
            let range = rows.start as usize * w as usize..rows.end as usize * w as usize;
            let part: Vec<Samples> = planes.iter().map(|p| p.slice(range.clone())).collect();
            let refs: Vec<&Samples> = part.iter().collect();
            let encoded = writer.encode(rows.start as usize, &refs).unwrap();
            writer.add(encoded).unwrap();
        }
        assert!(writer.finish("{}").unwrap() == whole);
        let mut missing = ExrWriter::new(w, h, &names, half).unwrap();
        let part: Vec<Samples> = planes.iter().map(|p| p.slice(0..(w * 20) as usize)).collect();
        let encoded = missing.encode(0, &part.iter().collect::<Vec<_>>()).unwrap();
        missing.add(encoded).unwrap();
        assert!(matches!(missing.finish("{}"), Err(EncodeError::Shape(s)) if s.contains("never baked")));
    }

    /// A block that shrinks undoes to its bytes through zlib, the predictor and the
    /// interleave, by the steps of OpenEXR's reader; one that would not shrink is kept raw.
    #[test]
    fn zip_blocks_undo_to_their_bytes() {
        let split_of = |data: &[u8]| -> Vec<u8> {
            data.iter().step_by(2).chain(data.iter().skip(1).step_by(2)).copied().collect()
        };
        let smooth: Vec<u8> = (0..4001u32).map(|i| (i / 7 % 5) as u8 * 3).collect();
        let packed = zip_split(&split_of(&smooth)).unwrap();
        assert!(packed.len() < smooth.len() / 4, "{}", packed.len());
        let mut split = vec![0u8; smooth.len()];
        let (got, code) = zlib_rs::decompress_slice(&mut split, &packed, zlib_rs::InflateConfig::default());
        assert_eq!((got.len(), code), (smooth.len(), zlib_rs::ReturnCode::Ok));
        for i in 1..split.len() {
            split[i] = split[i].wrapping_add(split[i - 1]).wrapping_sub(128);
        }
        let half = split.len().div_ceil(2);
        let undone: Vec<u8> =
            (0..split.len()).map(|i| if i % 2 == 0 { split[i / 2] } else { split[half + i / 2] }).collect();
        assert!(undone == smooth);
        for len in [4000, 4001] {
            let noise: Vec<u8> = (0..len as u64).map(|i| crate::sparkle::random::mix64(i) as u8).collect();
            assert!(zip_split(&split_of(&noise)).unwrap() == noise, "raw, {len} bytes");
        }
        assert!(zip_split(&[7]).unwrap() == [7] && zip_split(&[]).unwrap().is_empty());
    }
}
