//! The PNG preview of a bake.

use rayon::prelude::*;

use super::EncodeError;

/// Encodes a tone-mapped sRGB preview of a luminance map: `1 - exp(-L / white)` per channel,
/// so the mean flake lobe shows as a dim glow and sparkles saturate.
pub fn encode_png<const N: usize>(
    width: u32,
    height: u32,
    pixels: &[[f32; N]],
    white: f32,
) -> Result<Vec<u8>, EncodeError> {
    let n = (width * height) as usize;
    if pixels.len() < n || N < 3 {
        return Err(EncodeError::Shape(format!("a {width}x{height} preview needs {n} pixels of 3 channels or more")));
    }
    let mut bytes = vec![0u8; 3 * n];
    bytes.par_chunks_mut(3 * 4096).enumerate().for_each(|(k, chunk)| {
        for (j, px) in chunk.chunks_exact_mut(3).enumerate() {
            let value = &pixels[k * 4096 + j];
            for (p, &c) in px.iter_mut().zip(value) {
                // Most of a sparkle map is black: no exponential for it.
                if c != 0.0 {
                    let x = 1.0 - (-c / white).exp();
                    let s = if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * x.powf(1.0 / 2.4) - 0.055 };
                    *p = (s.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                }
            }
        }
    });
    let mut out = Vec::new();
    // A preview: fast compression, since a 4096² deflate at the default level costs more than the bake.
    let encoder = image::codecs::png::PngEncoder::new_with_quality(
        &mut out,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    );
    image::ImageEncoder::write_image(encoder, &bytes, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| EncodeError::Codec(e.to_string()))?;
    Ok(out)
}
