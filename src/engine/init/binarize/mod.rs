//! Raster → clean binary ink mask: the first stage of stroke initialisation.
//!
//! Owns the thresholding of a grey image into a solid ink [`Mask`] ([`binarize`] and its
//! [`BinarizeOptions`]), composed of: the ink/paper grey levels of a scan (`levels`:
//! [`estimate_levels`]), the local paper level and the darkness against it (`background`),
//! hysteresis thresholding (`hysteresis`), the closing and hole filling (`morphology`), and
//! the removal of specks ([`remove_specks`], in `specks`). The skeletoniser that follows needs
//! strokes that are solid (no holes) and a background without specks. `ink_mask` composes
//! them into the mask the initialisation skeletonises (textured input thresholded as it is and
//! softened by the filters of `blur`, the union cleaned of specks).
//!
//! Algorithm: the paper grey is the brightest substantial peak of a 256-bin histogram; a local
//! paper level (a high percentile per 16 px block, max-filtered over neighbouring blocks and
//! interpolated) follows tint gradients and vignetting, and every pixel gets a normalised
//! darkness `(paper - v) / (paper - ink)` against it (ink scaled with the local paper, as
//! under an illumination change). Hysteresis keeps the pixels connected (8-neighbours) through
//! darkness ≥ `low` to a seed of darkness ≥ `high`, of which a pixel counts as ink when it
//! reaches half the local peak darkness (so a clean stroke of width W gives a mask W px
//! wide); a morphological closing and the filling of small holes then make grainy and
//! dry-brush strokes solid.
//!
//! Limits: grey images only; the ink must be clearly darker than the paper (contrast at least
//! 0.15 for the ink level to be found); solid fills much larger than the local paper window are
//! found through a clamp on the local paper, not measured; the closing merges strokes closer
//! than about 2 px and fills holes up to 2 px across (a loop's counter that small is lost);
//! a grey wash connected to a stroke becomes ink away from the stroke; an image of one flat
//! grey (all ink, no paper) is read as paper and gives an empty mask. NaN grey values count as
//! paper, out-of-range ones are clamped to [0, 1].

mod background;
pub(super) mod blur;
mod hysteresis;
pub(super) mod ink_mask;
mod levels;
mod morphology;
mod specks;
#[cfg(test)]
mod test_images;

pub use levels::{estimate_levels, Levels};
pub use specks::{remove_specks, speck_area_for_width};

use blur::{box_blur, soften, wide_soften_radius};

use super::Mask;
use crate::engine::render::GrayImage;
use background::{darkness_map, DEFAULT_BACKGROUND_BLOCK, DEFAULT_BACKGROUND_RADIUS};
use hysteresis::hysteresis;
use morphology::{close, fill_holes};

/// Tuning of [`binarize`]. Darknesses are normalised: 0 paper, 1 ink.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BinarizeOptions {
    /// Hysteresis seed threshold: a component is ink only if it holds a pixel at least this
    /// dark. Default 0.5.
    pub high: f64,
    /// Hysteresis growth threshold: seeds grow (8-connected) through pixels at least this dark.
    /// Should be in (0, `high`]; a larger value is lowered to `high`. Default 0.25.
    pub low: f64,
    /// A grown pixel counts as ink when its darkness is at least this fraction of the peak
    /// darkness (clamped to 1) within `peak_radius`, and at least `low`. For clean strokes the
    /// cut is then darkness 0.5, so a stroke of width W gives a mask about W px wide; a faint
    /// stroke is cut at its half maximum. Default 0.5.
    pub edge_fraction: f64,
    /// Radius (px) of the square window of the local peak darkness. Default 2.
    pub peak_radius: u32,
    /// Block size (px) of the local paper level. Default 16.
    pub background_block: u32,
    /// Max-filter radius (in blocks) of the local paper level: strokes up to about
    /// `background_block · (2 · background_radius + 1)` px wide keep the true paper level.
    /// Default 2.
    pub background_radius: u32,
    /// Radius (px) of the square structuring element of the morphological closing that fills
    /// gaps inside strokes (0: no closing). Default 1 (3×3: fills gaps up to 2 px).
    pub close_radius: u32,
    /// Holes (background components enclosed by ink, 4-connected) of at most this many pixels
    /// are filled. Default 8.
    pub max_hole_area: usize,
}

impl Default for BinarizeOptions {
    fn default() -> Self {
        BinarizeOptions {
            high: 0.5,
            low: 0.25,
            edge_fraction: 0.5,
            peak_radius: 2,
            background_block: DEFAULT_BACKGROUND_BLOCK,
            background_radius: DEFAULT_BACKGROUND_RADIUS,
            close_radius: 1,
            max_hole_area: 8,
        }
    }
}

/// Thresholds `img` into a clean ink mask (`true` = ink), see the module docs.
///
/// Darkness is measured against a local paper level so that tint gradients and vignetting do
/// not become ink; hysteresis (seeds ≥ `opts.high`, grown 8-connected through ≥ `opts.low`)
/// keeps faint parts attached to real strokes; a grown pixel is ink at half the local peak
/// darkness (0.5 on clean strokes); a closing of radius `opts.close_radius` and the filling of
/// holes up to `opts.max_hole_area` px make strokes solid.
///
/// Returns an all-background mask of the image's size when the levels have no usable contrast
/// (`paper - ink` below 0.05, or NaN), and a 0×0 mask when `img.data` does not hold
/// `width * height` values. NaN pixels count as paper.
pub fn binarize(img: &GrayImage, levels: &Levels, opts: &BinarizeOptions) -> Mask {
    let Some(n) = grid_len(img) else {
        return Mask::new(0, 0);
    };
    let (w, h) = (img.width as usize, img.height as usize);
    let mut mask = Mask::new(img.width, img.height);
    let Some(dark) = darkness_map(img, levels, opts.background_block, opts.background_radius)
    else {
        return mask;
    };
    if n == 0 || !(opts.high.is_finite() && opts.low.is_finite()) {
        return mask;
    }
    let high = opts.high as f32;
    let low = opts.low.min(opts.high) as f32;
    let edge_fraction = if opts.edge_fraction.is_finite() {
        opts.edge_fraction as f32
    } else {
        0.0
    };

    mask.data = hysteresis(&dark, w, h, high, low, edge_fraction, opts.peak_radius);
    close(&mut mask, opts.close_radius as usize);
    fill_holes(&mut mask, opts.max_hole_area);
    mask
}

/// `width * height` when `img.data` holds exactly that many values.
fn grid_len(img: &GrayImage) -> Option<usize> {
    let n = (img.width as usize).checked_mul(img.height as usize)?;
    (img.data.len() == n).then_some(n)
}

/// Pixel `i` clamped to [0, 1]; `None` when it is NaN or missing.
fn pixel(img: &GrayImage, i: usize) -> Option<f64> {
    let v = *img.data.get(i)?;
    if v.is_nan() {
        None
    } else {
        Some((v as f64).clamp(0.0, 1.0))
    }
}

/// Calls `f` with the index of every 8-neighbour of pixel `i` inside a `w × h` grid.
fn for_each_neighbour8(i: usize, w: usize, h: usize, mut f: impl FnMut(usize)) {
    let (x, y) = (i % w, i / w);
    for ny in y.saturating_sub(1)..=(y + 1).min(h - 1) {
        for nx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
            if nx != x || ny != y {
                f(ny * w + nx);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use test_images::*;

    #[test]
    fn edge_cases_do_not_panic() {
        let opts = BinarizeOptions::default();
        let empty = canvas(0, 0, 1.0);
        let l = estimate_levels(&empty);
        assert_eq!(binarize(&empty, &l, &opts).count(), 0);
        let thin = canvas(0, 7, 1.0);
        assert_eq!(
            binarize(&thin, &estimate_levels(&thin), &opts).data.len(),
            0
        );
        for v in [0.0f32, 0.5, 1.0, f32::NAN, f32::INFINITY, -3.0] {
            let one = canvas(1, 1, v);
            let l = estimate_levels(&one);
            let mut m = binarize(&one, &l, &opts);
            remove_specks(&mut m, &one, &l, 4);
            let all = canvas(9, 5, v);
            let l = estimate_levels(&all);
            let mut m = binarize(&all, &l, &opts);
            assert_eq!(m.data.len(), 45);
            remove_specks(&mut m, &all, &l, 4);
        }
        // All ink with given levels: all ink mask.
        let black = canvas(9, 5, 0.0);
        let m = binarize(
            &black,
            &Levels {
                ink: 0.0,
                paper: 1.0,
            },
            &opts,
        );
        assert_eq!(m.count(), 45);
        // NaN pixels in a stroke: still found, no holes.
        let mut img = canvas(80, 40, 1.0);
        draw_segment(&mut img, (5.0, 20.0), (75.0, 20.0), 5.0, 0.0);
        img.data[20 * 80 + 40] = f32::NAN;
        img.data[3] = f32::NAN;
        let m = pipeline(&img);
        assert!(m.get(40, 20));
        assert_eq!(count_holes(&m), 0);
        // Inconsistent data, odd levels and options.
        let bad = GrayImage {
            width: 5,
            height: 5,
            data: vec![0.0; 3],
        };
        let l = estimate_levels(&bad);
        assert_eq!(binarize(&bad, &l, &opts).data.len(), 0);
        let mut m = Mask::new(5, 5);
        m.set(2, 2, true);
        assert_eq!(remove_specks(&mut m, &bad, &l, 4), 1);
        let nan_levels = Levels {
            ink: f64::NAN,
            paper: 1.0,
        };
        assert_eq!(binarize(&img, &nan_levels, &opts).count(), 0);
        let weird = BinarizeOptions {
            high: f64::NAN,
            low: 3.0,
            edge_fraction: f64::NAN,
            peak_radius: u32::MAX,
            background_block: 0,
            background_radius: u32::MAX,
            close_radius: u32::MAX,
            max_hole_area: usize::MAX,
        };
        binarize(
            &img,
            &Levels {
                ink: 0.0,
                paper: 1.0,
            },
            &weird,
        );
        let weird = BinarizeOptions {
            high: 0.5,
            low: -1.0,
            ..weird
        };
        binarize(
            &img,
            &Levels {
                ink: 0.0,
                paper: 1.0,
            },
            &weird,
        );
        let mut bad_mask = Mask {
            width: 3,
            height: 3,
            data: vec![true; 2],
        };
        assert_eq!(remove_specks(&mut bad_mask, &img, &l, 4), 0);
    }
}
