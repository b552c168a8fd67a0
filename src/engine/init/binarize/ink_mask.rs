//! The ink mask of one image as the initialisation needs it, and the typical stroke width
//! measured on it.
//!
//! Owns [`ink_mask`]: the threshold of the image ([`super::binarize`]), on textured input
//! united with the thresholds of softened copies, then specks removed at an area that scales
//! with the typical stroke width.
//!
//! Algorithm: a clean drawing is thresholded as it is, so thin lines keep their width. Grain
//! and dry brush break a stroke's mask into fragments, so textured input is thresholded three
//! times and the masks united: as it is (which keeps thin, faint strokes that softening
//! fades), softened by [`super::soften`] (σ ≈ 1.15 px), and, where its strokes are wide,
//! softened in proportion to their typical width ([`super::box_blur`] at
//! [`super::wide_soften_radius`]), so grain holes inside a 20 px brush stroke do not split
//! its skeleton into loops. The typical half-width is the median distance transform on the
//! skeleton of the first mask (the threshold of the image and, when textured, of its
//! [`super::soften`]ed copy).
//!
//! Limits: one typical width per drawing, so thin strokes on a drawing of mostly wide ones get
//! the wide softening too (the union with the unsoftened mask keeps them; neighbours closer
//! than the softening may merge, which few benchmark images exercise: see
//! docs/benchmarks.md).

use super::{binarize, box_blur, remove_specks, soften, speck_area_for_width, wide_soften_radius};
use super::{BinarizeOptions, Levels};
use crate::engine::init::{distance, skeleton, Mask};
use crate::engine::render::GrayImage;

/// On textured input, specks up to this many times the clean speck area are removed.
pub const TEXTURED_SPECK_SCALE: usize = 4;

/// The clean ink mask of an image and the typical stroke half-width measured on it.
pub(crate) struct InkMask {
    pub mask: Mask,
    /// Median half-width of the strokes, px (from the first mask, before the wide softening).
    pub typical_half: f64,
}

/// The ink mask of `img` (see the module docs) at its `levels`, thresholded with `bopts`;
/// `textured` chooses the textured path. `img` must be non-empty, its `data` `width * height`
/// long.
pub(crate) fn ink_mask(
    img: &GrayImage,
    levels: &Levels,
    textured: bool,
    bopts: &BinarizeOptions,
) -> InkMask {
    let mut mask = binarize(img, levels, bopts);
    if textured {
        let soft = binarize(&soften(img), levels, bopts);
        for (m, s) in mask.data.iter_mut().zip(&soft.data) {
            *m |= *s;
        }
    }
    let dt0 = distance::distance_transform(&mask);
    let skel0 = skeleton::thin(&mask);
    let typical_half = {
        let mut v: Vec<f32> = skel0
            .data
            .iter()
            .zip(&dt0)
            .filter(|(s, _)| **s)
            .map(|(_, d)| *d)
            .collect();
        v.sort_by(|a, b| a.total_cmp(b));
        v.get(v.len() / 2)
            .map_or(1.0, |&d| (d as f64 - 0.5).max(0.5))
    };
    // Wide grainy strokes: grain leaves holes and channels larger than the 1.15 px softening
    // closes, and the skeleton wanders between them (many strokes for one). Threshold a copy
    // softened in proportion to the stroke width as well.
    if textured {
        let radius = wide_soften_radius(typical_half);
        if radius > 0 {
            let soft = binarize(&box_blur(img, radius), levels, bopts);
            for (m, s) in mask.data.iter_mut().zip(&soft.data) {
                *m |= *s;
            }
        }
    }
    // Texture leaves more and larger fragments of grain: a larger speck area there.
    let speck_scale = if textured { TEXTURED_SPECK_SCALE } else { 1 };
    remove_specks(
        &mut mask,
        img,
        levels,
        speck_scale * speck_area_for_width(2.0 * typical_half),
    );
    InkMask { mask, typical_half }
}
