//! Brush PNG: the opacity textures of a drawing's textured strokes as one atlas image.
//!
//! The atlas stacks one band per textured stroke (texture larger than 1×1), in stroke order,
//! top to bottom. A band is `cols × CELL_PX` pixels wide and `rows × CELL_PX` high; texture
//! cell `(r, c)` fills the `CELL_PX × CELL_PX` block at `(c·CELL_PX, y₀ + r·CELL_PX)`. Row `r`
//! runs across the stroke (row 0 at `s = -1`, the side opposite the normal), column `c` along
//! it. Pixels are 8-bit grey + alpha: grey = ink level, alpha = round(255 · sigmoid(logit));
//! the strip right of a narrower band is transparent.
//!
//! Algorithm: [`brush_layout`] computes the bands, [`brush_png`] fills an LA8 buffer and encodes
//! it with the `image` crate's PNG encoder.
//!
//! Limits: cells are upscaled by nearest neighbour (no interpolation); the atlas is refused past
//! [`MAX_ATLAS_PIXELS`] pixels; `k` and `d` (repetition and offset along the stroke) are not in
//! the image, they are in the JSON.

use super::svg::is_textured;
use super::FormatError;
use crate::engine::stroke::{sigmoid, Drawing, StrokeId};
use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder};

/// Side of the square block of pixels that shows one texture cell.
pub const CELL_PX: u32 = 8;
/// Largest atlas (in pixels) that [`brush_png`] makes.
pub const MAX_ATLAS_PIXELS: u64 = 1 << 26;

/// Where one stroke's texture sits in the atlas.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BrushBand {
    pub stroke_id: StrokeId,
    /// Index of the stroke in `Drawing::strokes`.
    pub stroke_index: usize,
    /// Top row of the band in the atlas.
    pub y: u32,
    /// Band width: texture columns × [`CELL_PX`].
    pub width: u32,
    /// Band height: texture rows × [`CELL_PX`].
    pub height: u32,
}

/// The bands of the atlas and its size `(bands, width, height)`; no bands when no stroke is
/// textured.
pub fn brush_layout(d: &Drawing) -> Result<(Vec<BrushBand>, u32, u32), FormatError> {
    let mut bands = Vec::new();
    let (mut w, mut h) = (0u32, 0u32);
    for (i, s) in d.strokes.iter().enumerate() {
        if !is_textured(s) {
            continue;
        }
        let t = &s.texture;
        let too_big = || {
            FormatError::Brush(format!(
                "stroke {}: texture {}x{} is too large for an atlas",
                s.id, t.rows, t.cols
            ))
        };
        let bw = u32::try_from(t.cols)
            .ok()
            .and_then(|c| c.checked_mul(CELL_PX))
            .ok_or_else(too_big)?;
        let bh = u32::try_from(t.rows)
            .ok()
            .and_then(|r| r.checked_mul(CELL_PX))
            .ok_or_else(too_big)?;
        bands.push(BrushBand {
            stroke_id: s.id,
            stroke_index: i,
            y: h,
            width: bw,
            height: bh,
        });
        w = w.max(bw);
        h = h.checked_add(bh).ok_or_else(too_big)?;
    }
    if u64::from(w) * u64::from(h) > MAX_ATLAS_PIXELS {
        return Err(FormatError::Brush(format!(
            "the atlas would be {w}x{h} px, more than {MAX_ATLAS_PIXELS} pixels"
        )));
    }
    Ok((bands, w, h))
}

/// The brush atlas as PNG bytes (layout in the module doc and `docs/format.md`), or `None`
/// when no stroke is textured.
pub fn brush_png(d: &Drawing) -> Result<Option<Vec<u8>>, FormatError> {
    let (bands, w, h) = brush_layout(d)?;
    if bands.is_empty() {
        return Ok(None);
    }
    let grey = (d.ink.clamp(0.0, 1.0) * 255.0).round() as u8;
    let (wu, hu) = (w as usize, h as usize);
    let mut buf = vec![0u8; wu * hu * 2];
    for band in &bands {
        let Some(s) = d.strokes.get(band.stroke_index) else {
            continue;
        };
        let t = &s.texture;
        for (r, row) in t.logits.chunks(t.cols.max(1)).take(t.rows).enumerate() {
            for (c, &logit) in row.iter().enumerate() {
                let alpha = (sigmoid(logit).clamp(0.0, 1.0) * 255.0).round() as u8;
                let (x0, y0) = (c * CELL_PX as usize, band.y as usize + r * CELL_PX as usize);
                for y in y0..y0 + CELL_PX as usize {
                    let start = (y * wu + x0) * 2;
                    let end = start + CELL_PX as usize * 2;
                    if let Some(px) = buf.get_mut(start..end) {
                        for p in px.chunks_exact_mut(2) {
                            p[0] = grey;
                            p[1] = alpha;
                        }
                    }
                }
            }
        }
    }
    let mut png = Vec::new();
    PngEncoder::new(&mut png)
        .write_image(&buf, w, h, ExtendedColorType::La8)
        .map_err(|e| FormatError::Brush(e.to_string()))?;
    Ok(Some(png))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::stroke::{Stroke, Texture};
    use kurbo::Point;

    #[test]
    fn layout_and_pixels() {
        let mut d = Drawing::new(10, 10);
        let line = vec![Point::new(0.0, 0.0); 4];
        d.push(Stroke::new(0, line.clone(), 1.0));
        assert_eq!(brush_png(&d).unwrap(), None);
        let mut s = Stroke::new(0, line, 1.0);
        s.texture = Texture {
            rows: 2,
            cols: 3,
            logits: vec![0.0, 100.0, -100.0, 0.0, 0.0, 0.0],
            k: 1.0,
            d: 0.0,
        };
        d.push(s);
        let (bands, w, h) = brush_layout(&d).unwrap();
        assert_eq!((w, h), (24, 16));
        assert_eq!(bands[0].stroke_id, 2);
        let png = brush_png(&d).unwrap().unwrap();
        let img = image::load_from_memory(&png).unwrap().to_luma_alpha8();
        assert_eq!(img.dimensions(), (24, 16));
        assert_eq!(img.get_pixel(0, 0).0, [0, 128]);
        assert_eq!(img.get_pixel(15, 7).0, [0, 255]);
        assert_eq!(img.get_pixel(16, 0).0, [0, 0]);
        assert_eq!(img.get_pixel(23, 15).0, [0, 128]);
    }
}
