//! The grey image type shared by renderers, metrics and I/O, with PNG encode/decode.
//!
//! Values are grey levels in [0, 1] (0 black), row-major, one `f32` per pixel. Decoding
//! composites alpha on white and converts colour to luma (Rec. 601 weights, as the `image`
//! crate does).

use image::{DynamicImage, GenericImageView, ImageFormat};

/// A grey image, row-major, values in [0, 1].
#[derive(Clone, Debug, PartialEq)]
pub struct GrayImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

impl GrayImage {
    /// An image filled with `value`.
    pub fn filled(width: u32, height: u32, value: f32) -> Self {
        GrayImage {
            width,
            height,
            data: vec![value; width as usize * height as usize],
        }
    }

    /// Pixel at (x, y).
    pub fn get(&self, x: u32, y: u32) -> f32 {
        self.data[y as usize * self.width as usize + x as usize]
    }

    /// Encodes as an 8-bit grey PNG.
    pub fn to_png(&self) -> Result<Vec<u8>, image::ImageError> {
        let bytes: Vec<u8> = self
            .data
            .iter()
            .map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect();
        let img = image::GrayImage::from_raw(self.width, self.height, bytes).ok_or_else(|| {
            image::ImageError::Parameter(image::error::ParameterError::from_kind(
                image::error::ParameterErrorKind::DimensionMismatch,
            ))
        })?;
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, ImageFormat::Png)?;
        Ok(out.into_inner())
    }

    /// Converts a decoded image: alpha composited on white, colour to luma.
    pub fn from_dynamic(img: &DynamicImage) -> Self {
        let (w, h) = img.dimensions();
        let rgba = img.to_rgba32f();
        let data = rgba
            .pixels()
            .map(|p| {
                let [r, g, b, a] = p.0;
                let luma = 0.299 * r + 0.587 * g + 0.114 * b;
                (luma * a + (1.0 - a)).clamp(0.0, 1.0)
            })
            .collect();
        GrayImage {
            width: w,
            height: h,
            data,
        }
    }

    /// Decodes PNG bytes.
    pub fn from_png(bytes: &[u8]) -> Result<Self, image::ImageError> {
        let img = image::load_from_memory_with_format(bytes, ImageFormat::Png)?;
        Ok(Self::from_dynamic(&img))
    }

    /// Peak signal-to-noise ratio against `other` in dB (grey range 1), capped at 100.
    pub fn psnr(&self, other: &GrayImage) -> f64 {
        let n = self.data.len().max(1) as f64;
        let mse: f64 = self
            .data
            .iter()
            .zip(&other.data)
            .map(|(a, b)| {
                let d = (*a - *b) as f64;
                d * d
            })
            .sum::<f64>()
            / n;
        if mse <= 1e-10 {
            100.0
        } else {
            (10.0 * (1.0 / mse).log10()).min(100.0)
        }
    }
}
