//! The softening filters applied to textured input before it is thresholded.
//!
//! Owns [`soften`] (a light blur that closes fine grain), [`box_blur`] (a blur of any
//! strength, three box passes) and [`wide_soften_radius`], the box radius for strokes of a
//! given width.
//!
//! Algorithm: [`soften`] is a 3×3 box filter applied twice (about a Gaussian of σ = 1.15 px);
//! [`box_blur`] is three passes of a `(2r+1)`-wide box along rows and columns with running
//! sums (about a Gaussian of σ² = r(r+1), at a cost that does not grow with `r`). Edges are
//! clamped.
//!
//! Limits: grey images only; the blurs are not exact Gaussians (box passes).

use crate::engine::render::GrayImage;

/// A 3×3 box filter applied twice (about a Gaussian of σ = 1.15 px), edges clamped.
pub fn soften(img: &GrayImage) -> GrayImage {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut cur = img.data.clone();
    let mut tmp = vec![0.0f32; cur.len()];
    for _ in 0..2 {
        for y in 0..h {
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(1), (x + 1).min(w - 1));
                tmp[y * w + x] = (cur[y * w + x0] + cur[y * w + x] + cur[y * w + x1]) / 3.0;
            }
        }
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(1), (y + 1).min(h - 1));
            for x in 0..w {
                cur[y * w + x] = (tmp[y0 * w + x] + tmp[y * w + x] + tmp[y1 * w + x]) / 3.0;
            }
        }
    }
    GrayImage {
        width: img.width,
        height: img.height,
        data: cur,
    }
}

/// Softening of wide textured strokes, as a share of the typical half-width: the Gaussian
/// scale of [`box_blur`] that closes their grain.
pub const WIDE_SOFTEN_SHARE: f64 = 0.4;

/// Radius of the three box passes of [`box_blur`] for strokes of typical half-width
/// `typical_half` (`σ² = r(r+1)`, σ = [`WIDE_SOFTEN_SHARE`] of it); 0 where [`soften`] is
/// already as strong.
pub fn wide_soften_radius(typical_half: f64) -> usize {
    let sigma = WIDE_SOFTEN_SHARE * typical_half;
    if sigma <= 1.5 {
        return 0;
    }
    // r(r+1) = σ²
    ((-1.0 + (1.0 + 4.0 * sigma * sigma).sqrt()) / 2.0)
        .round()
        .max(1.0) as usize
}

/// Three passes of a `(2r+1)`-wide box filter along rows and columns (about a Gaussian of
/// σ² = r(r+1)), edges clamped; running sums, so the cost does not grow with `r`.
///
/// Written by hand rather than with `image::imageops::fast_blur` (the same three-box scheme):
/// that one rounds each box radius up to an odd number, so at the small σ of 1.6-3 px used
/// here its variance misses σ² by a large share, in steps, and the softening would jump with
/// the stroke width instead of following it.
pub fn box_blur(img: &GrayImage, r: usize) -> GrayImage {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut cur = img.data.clone();
    let mut line: Vec<f32> = Vec::new();
    // One pass over `lines` lines of `n` samples: sample `i` of line `l` is at
    // `l * line_step + i * stride`.
    let mut pass = |v: &mut [f32], lines: usize, line_step: usize, n: usize, stride: usize| {
        let norm = 1.0 / (2 * r + 1) as f32;
        for l in 0..lines {
            line.clear();
            line.extend((0..n).map(|i| v[l * line_step + i * stride]));
            let at = |i: isize| line[i.clamp(0, n as isize - 1) as usize];
            let mut sum: f32 = (-(r as isize)..=r as isize).map(at).sum();
            for i in 0..n {
                v[l * line_step + i * stride] = sum * norm;
                sum += at(i as isize + r as isize + 1) - at(i as isize - r as isize);
            }
        }
    };
    if w > 0 && h > 0 {
        for _ in 0..3 {
            pass(&mut cur, h, w, w, 1);
            pass(&mut cur, w, 1, h, w);
        }
    }
    GrayImage {
        width: img.width,
        height: img.height,
        data: cur,
    }
}
