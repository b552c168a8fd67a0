//! Decoding of input drawings: PNG, JPEG, WebP, BMP, TIFF and GIF (first frame), with size
//! limits checked from the header before any pixel is decoded.
//!
//! The format is sniffed from the bytes (not the file name). The dimensions are read from the
//! header first, so an oversized image — or a decompression bomb — is refused without decoding;
//! the decoder also runs under `image::Limits` so a lying header cannot allocate past the limit.
//! Colour becomes grey (luma) and alpha is composited on white ([`GrayImage::from_dynamic`]).
//!
//! Limits: animated formats give their first frame only; 16-bit and float images are reduced
//! to grey f32 like any other.

use crate::engine::render::GrayImage;
use image::ImageReader;
use std::io::Cursor;

/// Size limits for decoded input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InputLimits {
    /// Largest width × height.
    pub max_pixels: u64,
    /// Largest width or height.
    pub max_side: u32,
}

impl Default for InputLimits {
    /// 64 megapixels, 16384 px a side.
    fn default() -> Self {
        InputLimits {
            max_pixels: 64 * 1024 * 1024,
            max_side: 16_384,
        }
    }
}

impl InputLimits {
    /// Whether a `width × height` raster is within the limits (an input image, or the canvas
    /// of a drawing to be rendered: both are allocated as such a raster).
    pub fn allows(&self, width: u32, height: u32) -> bool {
        width <= self.max_side
            && height <= self.max_side
            && u64::from(width) * u64::from(height) <= self.max_pixels
    }
}

/// Why an input image was refused.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("not an image in a supported format (PNG, JPEG, WebP, BMP, TIFF, GIF)")]
    UnknownFormat,
    #[error("image is {width}x{height}, larger than the limit of {max_side} px a side or {max_pixels} pixels")]
    TooLarge {
        width: u32,
        height: u32,
        max_side: u32,
        max_pixels: u64,
    },
    #[error("image has no pixels ({width}x{height})")]
    Empty { width: u32, height: u32 },
    #[error("cannot decode image: {0}")]
    Decode(String),
}

/// Decodes an image from bytes, refusing it before decoding when it is over `limits`.
pub fn decode_image(bytes: &[u8], limits: &InputLimits) -> Result<GrayImage, InputError> {
    let reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| InputError::Decode(e.to_string()))?;
    if reader.format().is_none() {
        return Err(InputError::UnknownFormat);
    }
    let (width, height) = reader
        .into_dimensions()
        .map_err(|e| InputError::Decode(e.to_string()))?;
    if width == 0 || height == 0 {
        return Err(InputError::Empty { width, height });
    }
    if !limits.allows(width, height) {
        return Err(InputError::TooLarge {
            width,
            height,
            max_side: limits.max_side,
            max_pixels: limits.max_pixels,
        });
    }
    let mut reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| InputError::Decode(e.to_string()))?;
    let mut lim = image::Limits::default();
    lim.max_image_width = Some(limits.max_side);
    lim.max_image_height = Some(limits.max_side);
    // RGBA f32 working copy plus the decoded buffer.
    lim.max_alloc = Some(limits.max_pixels.saturating_mul(32));
    reader.limits(lim);
    let img = reader
        .decode()
        .map_err(|e| InputError::Decode(e.to_string()))?;
    Ok(GrayImage::from_dynamic(&img))
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageFormat, Rgba, RgbaImage};

    fn encode(img: &RgbaImage, fmt: ImageFormat) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        image::DynamicImage::ImageRgba8(img.clone())
            .write_to(&mut out, fmt)
            .unwrap();
        out.into_inner()
    }

    fn sample() -> RgbaImage {
        let mut img = RgbaImage::from_pixel(8, 6, Rgba([255, 255, 255, 255]));
        img.put_pixel(2, 3, Rgba([0, 0, 0, 255]));
        // Transparent pixel: composited on white.
        img.put_pixel(5, 1, Rgba([0, 0, 0, 0]));
        img
    }

    #[test]
    fn decodes_every_supported_format() {
        for fmt in [
            ImageFormat::Png,
            ImageFormat::Bmp,
            ImageFormat::Tiff,
            ImageFormat::Gif,
            ImageFormat::WebP,
        ] {
            let g = decode_image(&encode(&sample(), fmt), &InputLimits::default())
                .unwrap_or_else(|e| panic!("{fmt:?}: {e}"));
            assert_eq!((g.width, g.height), (8, 6), "{fmt:?}");
            assert!(g.get(2, 3) < 0.1, "{fmt:?}");
            assert!(g.get(5, 1) > 0.9, "{fmt:?}: alpha on white");
        }
        let rgb = image::DynamicImage::ImageRgba8(sample()).to_rgb8();
        let mut out = Cursor::new(Vec::new());
        image::DynamicImage::ImageRgb8(rgb)
            .write_to(&mut out, ImageFormat::Jpeg)
            .unwrap();
        let g = decode_image(&out.into_inner(), &InputLimits::default()).unwrap();
        assert_eq!((g.width, g.height), (8, 6));
    }

    #[test]
    fn refuses_oversized_before_decoding_and_garbage() {
        let png = encode(&sample(), ImageFormat::Png);
        let lim = InputLimits {
            max_pixels: 40,
            max_side: 100,
        };
        assert!(matches!(
            decode_image(&png, &lim),
            Err(InputError::TooLarge {
                width: 8,
                height: 6,
                ..
            })
        ));
        assert!(matches!(
            decode_image(b"hello world", &InputLimits::default()),
            Err(InputError::UnknownFormat)
        ));
        // A truncated PNG: header fine, data missing.
        let cut = &png[..png.len() / 2];
        assert!(decode_image(cut, &InputLimits::default()).is_err());
    }
}
