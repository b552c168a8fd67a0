//! Texture masks: a textured stroke's opacity, baked into a grey PNG that the SVG export applies
//! to the stroke's path as a luminance `<mask>`, so that any SVG renderer draws the brush texture
//! the way our renderer does.
//!
//! Algorithm: over the stroke's bounding box, the stroke alone is rendered by the fast CPU
//! renderer (ink 0 on paper 1, so `α_tex = 1 - I`), and its SVG path is rasterised by resvg (the
//! path's coverage `c`, an exact-area antialiased edge; our renderer is calibrated to it, see
//! `tests/engine/calibration.rs`). The mask is `α_tex / max(c, COVER_FLOOR)`, clamped to [0, 1] and
//! rounded to 8 bits. An SVG renderer multiplies the path's coverage by the mask, which gives
//! back `α_tex`: the texture inside, our edge profile at the rim. Other rasterisers' coverage
//! differs from resvg's only in antialiasing detail.
//!
//! Limits: the mask is a raster at canvas resolution, fixed in canvas space: a path edited in a
//! vector editor keeps the mask where it was (our importer ignores masks and re-renders the
//! texture from the embedded JSON). Ink that our renderer puts outside the path (where `c` is
//! below [`COVER_FLOOR`]) is lost. Strokes whose box exceeds [`MAX_MASK_PIXELS`], lie off the
//! canvas, or fail to render get no mask ([`texture_mask`] returns `None`) and the exporter falls
//! back to their mean opacity.

use crate::engine::render::cpu::CpuRenderer;
use crate::engine::render::Renderer;
use crate::engine::stroke::{Drawing, Stroke};
use kurbo::Vec2;

/// Largest mask (in pixels) made for one stroke.
pub const MAX_MASK_PIXELS: u64 = 1 << 24;
/// Floor of the path coverage in the ratio: beyond the path's antialiased rim it draws
/// (almost) nothing, so the mask value there hardly matters; the floor keeps it bounded.
pub const COVER_FLOOR: f32 = 0.02;
/// Pixels added around the control-point box beyond the widest half-width (the Gaussians'
/// `3σ` boxes reach about one pixel past the ink edge).
const BOX_MARGIN_PX: f64 = 3.0;
/// Samples of the width polynomial used to find the widest point.
const WIDTH_SAMPLES: usize = 64;

/// A stroke's mask: an 8-bit grey PNG covering the canvas pixels `[x, x+width) × [y, y+height)`.
#[derive(Clone, Debug, PartialEq)]
pub struct TextureMask {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
    pub png: Vec<u8>,
}

/// Integer pixel box `(x0, y0, x1, y1)` of the stroke's ink on the canvas, or `None` when it
/// misses the canvas or is degenerate.
fn pixel_box(d: &Drawing, s: &Stroke) -> Option<(u32, u32, u32, u32)> {
    if !s.points.iter().all(|p| p.is_finite()) {
        return None;
    }
    let half = (0..=WIDTH_SAMPLES)
        .map(|i| s.half_width(i as f64 / WIDTH_SAMPLES as f64).abs())
        .fold(0.0_f64, f64::max);
    let pad = half + BOX_MARGIN_PX;
    let (mut lo, mut hi) = (
        (f64::INFINITY, f64::INFINITY),
        (f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    for p in &s.points {
        lo = (lo.0.min(p.x), lo.1.min(p.y));
        hi = (hi.0.max(p.x), hi.1.max(p.y));
    }
    let clip = |v: f64, n: u32| v.clamp(0.0, f64::from(n));
    let x0 = clip((lo.0 - pad).floor(), d.width);
    let y0 = clip((lo.1 - pad).floor(), d.height);
    let x1 = clip((hi.0 + pad).ceil(), d.width);
    let y1 = clip((hi.1 + pad).ceil(), d.height);
    // A NaN half-width fails the comparison and gives no box.
    if !(x1 > x0 && y1 > y0) {
        return None;
    }
    Some((x0 as u32, y0 as u32, x1 as u32, y1 as u32))
}

/// Coverage in [0, 1] of the path element `<path d="{path_d}" {paint}/>` (painted opaque)
/// over the canvas pixels `[x0, x0+w) × [y0, y0+h)`, as resvg rasterises it.
fn path_coverage(path_d: &str, paint: &str, x0: u32, y0: u32, w: u32, h: u32) -> Option<Vec<f32>> {
    let svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"{x0} {y0} {w} {h}\"><path d=\"{path_d}\" {paint}/></svg>"
    );
    let tree = usvg::Tree::from_str(&svg, &usvg::Options::default()).ok()?;
    let mut pm = resvg::tiny_skia::Pixmap::new(w, h)?;
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::identity(),
        &mut pm.as_mut(),
    );
    Some(
        pm.pixels()
            .iter()
            .map(|p| f32::from(p.alpha()) / 255.0)
            .collect(),
    )
}

/// The mask of a textured stroke of `d` whose visible SVG path is `<path d="{path_d}"
/// {paint}/>` (see the module doc), `None` when it gets none.
pub fn texture_mask(d: &Drawing, s: &Stroke, path_d: &str, paint: &str) -> Option<TextureMask> {
    let (x0, y0, x1, y1) = pixel_box(d, s)?;
    let (w, h) = (x1 - x0, y1 - y0);
    if u64::from(w) * u64::from(h) > MAX_MASK_PIXELS {
        return None;
    }
    // The stroke alone on a canvas the size of its box, moved by whole pixels (the renderer
    // is exactly translation-equivariant under such moves).
    let shift = Vec2::new(-f64::from(x0), -f64::from(y0));
    let mut local = s.clone();
    for p in &mut local.points {
        *p += shift;
    }
    let mut one = Drawing::new(w, h);
    one.density = d.density;
    one.strokes.push(local);
    let textured = CpuRenderer::new().render(&one).ok()?;
    let cover = path_coverage(path_d, paint, x0, y0, w, h)?;
    let mask: Vec<u8> = textured
        .data
        .iter()
        .zip(&cover)
        .map(|(&t, &c)| {
            let ratio = (1.0 - t) / c.max(COVER_FLOOR);
            (ratio.clamp(0.0, 1.0) * 255.0).round() as u8
        })
        .collect();
    let img = image::GrayImage::from_raw(w, h, mask)?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .ok()?;
    Some(TextureMask {
        x: x0,
        y: y0,
        width: w,
        height: h,
        png,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::stroke::Texture;
    use kurbo::Point;

    fn textured() -> Stroke {
        let mut s = Stroke::new(
            1,
            vec![
                Point::new(10.0, 20.0),
                Point::new(30.0, 5.0),
                Point::new(50.0, 35.0),
                Point::new(70.0, 20.0),
            ],
            6.0,
        );
        s.texture = Texture {
            rows: 2,
            cols: 4,
            logits: vec![2.0, -1.0, 0.5, 3.0, -2.0, 1.0, 0.0, 4.0],
            k: 1.0,
            d: 0.0,
        };
        s
    }

    fn paths(s: &Stroke) -> (String, String) {
        let d = crate::engine::export::svg::centerline_d(s);
        let w = s.mean_full_width();
        (
            d,
            format!("fill=\"none\" stroke=\"#000\" stroke-width=\"{w}\" stroke-linecap=\"round\""),
        )
    }

    fn decode(m: &TextureMask) -> image::GrayImage {
        image::load_from_memory(&m.png).unwrap().to_luma8()
    }

    #[test]
    fn mask_covers_the_stroke_and_carries_its_texture() {
        let d = Drawing::new(80, 40);
        let s = textured();
        let (path_d, paint) = paths(&s);
        let m = texture_mask(&d, &s, &path_d, &paint).expect("a mask");
        // Box: control points 10..70 × 5..35, padded by half-width 3 + 3 px, clipped.
        assert_eq!((m.x, m.y, m.width, m.height), (4, 0, 72, 40));
        let img = decode(&m);
        assert_eq!(img.dimensions(), (m.width, m.height));
        // Along the stroke the mask takes different values (the texture varies), all inside
        // the range of the cell opacities (bilinear blends stay between them).
        let values: Vec<f64> = img
            .pixels()
            .filter(|p| p.0[0] > 0)
            .map(|p| f64::from(p.0[0]) / 255.0)
            .collect();
        let max = values.iter().cloned().fold(0.0, f64::max);
        let min_inside = values.iter().cloned().fold(1.0, f64::min);
        assert!(max > 0.9, "an opaque cell shows: {max}");
        assert!(
            max - min_inside > 0.3,
            "texture varies: {min_inside}..{max}"
        );
    }

    #[test]
    fn off_canvas_and_nan_strokes_get_no_mask() {
        let d = Drawing::new(80, 40);
        let mut s = textured();
        for p in &mut s.points {
            p.x += 500.0;
        }
        let (path_d, paint) = paths(&s);
        assert_eq!(texture_mask(&d, &s, &path_d, &paint), None);
        s.points[0].x = f64::NAN;
        assert_eq!(texture_mask(&d, &s, &path_d, &paint), None);
    }
}
