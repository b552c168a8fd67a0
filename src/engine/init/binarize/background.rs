//! The local paper level and the darkness of every pixel against it.
//!
//! Owns the local paper map (a high percentile per block, max-filtered over neighbouring
//! blocks and interpolated between block centres), its clamp under large solid fills, and the
//! normalised darkness map that [`super::binarize`] thresholds and [`super::remove_specks`]
//! reads to tell dots from specks.
//!
//! Algorithm: per block of `block` px the 75th percentile of its pixels (a block may be three
//! quarters ink and still show its paper), max-filtered over `radius` blocks, bilinear between
//! block centres; the map never drops more than half the paper-ink contrast below the global
//! paper. A pixel's darkness is `(local paper - v) / local contrast`, the contrast scaled with
//! the local paper (ink darkens with the paper under an illumination change).
//!
//! Limits: strokes wider than about `block · (2 · radius + 1)` px pull the local paper down
//! (the clamp keeps them ink, but their darkness is not measured against the true paper).

use super::levels::Levels;
use super::morphology::max_filter;
use super::pixel;
use crate::engine::render::GrayImage;

/// Levels with a paper-ink contrast below this give an empty mask.
const MIN_LEVEL_CONTRAST: f64 = 0.05;
/// The local paper level of a block is this quantile of its pixels (a block may be three
/// quarters ink and still show its paper).
const BLOCK_PAPER_QUANTILE: f64 = 0.75;
/// The local paper level never drops more than this fraction of the paper-ink contrast below
/// the global paper level (inside a large solid fill the blocks only see ink).
const MAX_PAPER_DROP: f64 = 0.5;
/// Block size (px) of the local paper estimate used by [`estimate_levels`] and
/// [`remove_specks`] (the default of [`BinarizeOptions::background_block`]).
pub(super) const DEFAULT_BACKGROUND_BLOCK: u32 = 16;
/// Max-filter radius (in blocks) of the local paper estimate (the default of
/// [`BinarizeOptions::background_radius`]).
pub(super) const DEFAULT_BACKGROUND_RADIUS: u32 = 2;

/// The local paper level of every pixel (row major): per block of `block` px the
/// [`BLOCK_PAPER_QUANTILE`] of its finite pixels, max-filtered over `radius` blocks, bilinear
/// between block centres. Blocks with no finite pixel in reach take `fallback`. `img` must be
/// consistent ([`grid_len`]).
pub(super) fn background_map(img: &GrayImage, block: u32, radius: u32, fallback: f64) -> Vec<f32> {
    let (w, h) = (img.width as usize, img.height as usize);
    if w == 0 || h == 0 {
        return Vec::new();
    }
    let block = (block.max(1) as usize).min(w.max(h));
    let (nbx, nby) = (w.div_ceil(block), h.div_ceil(block));
    let mut blocks = vec![f32::NEG_INFINITY; nbx * nby];
    let mut buf: Vec<f32> = Vec::with_capacity(block * block);
    for by in 0..nby {
        for bx in 0..nbx {
            buf.clear();
            for y in by * block..((by + 1) * block).min(h) {
                for x in bx * block..((bx + 1) * block).min(w) {
                    if let Some(v) = pixel(img, y * w + x) {
                        buf.push(v as f32);
                    }
                }
            }
            if !buf.is_empty() {
                let k = ((buf.len() - 1) as f64 * BLOCK_PAPER_QUANTILE).round() as usize;
                let (_, &mut q, _) = buf.select_nth_unstable_by(k, f32::total_cmp);
                blocks[by * nbx + bx] = q;
            }
        }
    }
    let mut blocks = max_filter(&blocks, nbx, nby, radius as usize);
    for b in blocks.iter_mut() {
        if *b == f32::NEG_INFINITY {
            *b = fallback as f32;
        }
    }
    // Bilinear between block centres ((b + 0.5) · block), clamped at the borders.
    let axis = |len: usize, nb: usize| -> Vec<(usize, usize, f32)> {
        (0..len)
            .map(|p| {
                let f = ((p as f64 + 0.5) / block as f64 - 0.5).clamp(0.0, (nb - 1) as f64);
                let i0 = (f.floor() as usize).min(nb - 1);
                (i0, (i0 + 1).min(nb - 1), (f - i0 as f64) as f32)
            })
            .collect()
    };
    let (ax, ay) = (axis(w, nbx), axis(h, nby));
    let mut out = vec![0.0f32; w * h];
    for (y, &(y0, y1, ty)) in ay.iter().enumerate() {
        for (x, &(x0, x1, tx)) in ax.iter().enumerate() {
            let at = |bx: usize, by: usize| blocks[by * nbx + bx];
            let top = at(x0, y0) * (1.0 - tx) + at(x1, y0) * tx;
            let bottom = at(x0, y1) * (1.0 - tx) + at(x1, y1) * tx;
            out[y * w + x] = top * (1.0 - ty) + bottom * ty;
        }
    }
    out
}

/// Keeps the local paper level at least `paper - MAX_PAPER_DROP · contrast`.
pub(super) fn clamp_background(background: &mut [f32], paper: f64, contrast: f64) {
    let floor = (paper - MAX_PAPER_DROP * contrast) as f32;
    for b in background.iter_mut() {
        *b = b.max(floor);
    }
}

/// The normalised darkness of every pixel against the local paper level (NaN pixels: 0), or
/// `None` when the levels have no usable contrast. `img` must be consistent ([`grid_len`]).
pub(super) fn darkness_map(
    img: &GrayImage,
    levels: &Levels,
    block: u32,
    radius: u32,
) -> Option<Vec<f32>> {
    let (paper, ink) = (levels.paper, levels.ink);
    let contrast = paper - ink;
    if !(paper.is_finite() && ink.is_finite() && contrast >= MIN_LEVEL_CONTRAST) {
        return None;
    }
    let mut background = background_map(img, block, radius, paper);
    clamp_background(&mut background, paper, contrast);
    let out = background
        .iter()
        .enumerate()
        .map(|(i, &lp)| match pixel(img, i) {
            Some(v) => {
                let lp = lp as f64;
                // Ink scales with the local paper (an illumination change).
                let local_contrast = (lp * contrast / paper).max(MIN_LEVEL_CONTRAST);
                ((lp - v) / local_contrast) as f32
            }
            None => 0.0,
        })
        .collect();
    Some(out)
}

#[cfg(test)]
mod tests {
    use crate::engine::init::binarize::test_images::*;
    use crate::engine::init::test_rng::Rng;

    #[test]
    fn paper_gradient_is_not_ink() {
        let (w, h) = (160u32, 120u32);
        let mut img = canvas(w, h, 1.0);
        for y in 0..h {
            for x in 0..w {
                img.data[(y * w + x) as usize] = 1.0 - 0.25 * x as f32 / (w - 1) as f32;
            }
        }
        assert_eq!(pipeline(&img).count(), 0);
        // Also in the other direction and with grain.
        let mut t = canvas(h, w, 1.0);
        for y in 0..w {
            for x in 0..h {
                t.data[(y * h + x) as usize] = 0.75 + 0.25 * y as f32 / (w - 1) as f32;
            }
        }
        add_grain(&mut t, 0.05, &mut Rng::new(9));
        assert_eq!(pipeline(&t).count(), 0);
        // A line on the gradient comes out alone, its width kept.
        let mut g = img.clone();
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let c = coverage(x, y, (10.0, 60.3), (150.0, 60.3), 5.0) as f32;
                g.data[i] *= 1.0 - c;
            }
        }
        let m = pipeline(&g);
        assert_eq!(count_components(&m), 1);
        for x in 15..145 {
            let (runs, total) = column_profile(&m, x);
            assert_eq!(runs, 1);
            assert!((4..=6).contains(&total), "column {x}: {total}");
        }
    }

    #[test]
    fn thick_strokes_and_fills_stay_solid() {
        let mut img = canvas(300, 300, 1.0);
        draw_segment(&mut img, (80.0, 80.0), (80.0, 80.0), 60.0, 0.0);
        for y in 150..290 {
            for x in 140..290 {
                img.data[y * 300 + x] = 0.05;
            }
        }
        add_grain(&mut img, 0.05, &mut Rng::new(5));
        let m = pipeline(&img);
        assert_eq!(count_holes(&m), 0);
        assert_eq!(count_components(&m), 2);
        let fill = (150..290)
            .flat_map(|y| (140..290).map(move |x| (x, y)))
            .filter(|&(x, y)| m.get(x, y))
            .count();
        assert_eq!(fill, 140 * 150);
        let disc = std::f64::consts::PI * 900.0;
        let ratio = (m.count() - fill) as f64 / disc;
        assert!((0.97..1.03).contains(&ratio), "disc ratio {ratio}");
    }
}
