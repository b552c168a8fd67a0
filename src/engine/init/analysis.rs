//! The analysis of one input image, made once and handed down: its ink and paper grey levels
//! and whether it is textured.
//!
//! Owns [`Analysis`] and [`analyse`], and the texture test they use: [`texture_score`] (the
//! share of mid-grey ink), [`paper_grain`] (the spread of the paper far from ink) and
//! [`is_textured`]. The pipeline analyses an image once and passes the analysis to the
//! initialisation ([`super::initialise`] reads the levels to threshold and the texture to pick
//! its textured or clean path) and to the choice of the fitting mode.
//!
//! Algorithm: the levels are [`binarize::estimate_levels`]; the image is textured when more
//! than [`TEXTURED_SCORE`] of its ink-ish pixels are mid-grey and its paper is not flat
//! (grain above [`PAPER_GRAIN_MIN`] farther than [`PAPER_MARGIN_PX`] from any ink).
//!
//! Limits: one judgement per image (a drawing with a few brush strokes among clean lines is
//! one or the other); brush work on perfectly flat digital paper is judged clean (override the
//! mode); degenerate images (empty, or `data` not `width * height` long) are analysed as they
//! are, and the initialisation ignores the analysis of such an image.

use super::binarize::{self, Levels};
use super::{distance, Mask};
use crate::engine::render::GrayImage;

/// What the initialisation and the mode choice need to know of an image, computed once by
/// [`analyse`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Analysis {
    /// Estimated ink and paper grey levels ([`binarize::estimate_levels`]).
    pub levels: Levels,
    /// Whether the image is textured ([`is_textured`] at `levels`).
    pub textured: bool,
}

/// The analysis of `img`: its levels, then the texture test at those levels.
pub fn analyse(img: &GrayImage) -> Analysis {
    let levels = binarize::estimate_levels(img);
    let textured = is_textured(img, &levels);
    Analysis { levels, textured }
}

/// Share of "ink-ish" pixels (darkness above 0.2) that are mid-grey (below 0.8): about 2/W for
/// clean anti-aliased strokes of width W, far more for grain, bristle streaks and dry brush.
pub fn texture_score(img: &GrayImage, levels: &Levels) -> f64 {
    let (mut inkish, mut mid) = (0usize, 0usize);
    for &v in &img.data {
        let d = levels.darkness(v as f64);
        if d > 0.2 {
            inkish += 1;
            if d < 0.8 {
                mid += 1;
            }
        }
    }
    if inkish == 0 {
        0.0
    } else {
        mid as f64 / inkish as f64
    }
}

/// Above this [`texture_score`] the drawing may be textured (see [`is_textured`]).
pub const TEXTURED_SCORE: f64 = 0.45;

/// Paper farther than this (px) from any ink is where [`paper_grain`] is measured.
pub const PAPER_MARGIN_PX: f32 = 4.0;

/// Above this [`paper_grain`] the paper is not flat (scanned or brushed, not digital flat fill).
pub const PAPER_GRAIN_MIN: f64 = 5e-4;

/// Standard deviation of the grey level of the paper far from any ink (0 for flat digital
/// paper; grain, tint noise and scans give more).
pub fn paper_grain(img: &GrayImage, levels: &Levels) -> f64 {
    let mut not_ink = Mask::new(img.width, img.height);
    for (m, &v) in not_ink.data.iter_mut().zip(&img.data) {
        *m = levels.darkness(v as f64) < 0.3;
    }
    let dt = distance::distance_transform(&not_ink);
    let (mut n, mut sum, mut sum2) = (0usize, 0.0f64, 0.0f64);
    for (&d, &v) in dt.iter().zip(&img.data) {
        if d > PAPER_MARGIN_PX {
            n += 1;
            sum += v as f64;
            sum2 += (v as f64) * (v as f64);
        }
    }
    if n < 16 {
        return 0.0;
    }
    let mean = sum / n as f64;
    (sum2 / n as f64 - mean * mean).max(0.0).sqrt()
}

/// Whether a drawing is textured: many mid-grey ink pixels ([`texture_score`]) *and* paper
/// that is not flat ([`paper_grain`]). The score alone cannot tell brush grain from thin
/// anti-aliased lines, whose pixels are mostly mid-grey too; the paper rules those out.
/// Limits: brush work on perfectly flat digital paper is judged clean (override the mode).
pub fn is_textured(img: &GrayImage, levels: &Levels) -> bool {
    texture_score(img, levels) > TEXTURED_SCORE && paper_grain(img, levels) > PAPER_GRAIN_MIN
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analysis_is_the_levels_and_the_texture_test_at_them() {
        // A clean anti-aliased bar on flat paper.
        let mut img = GrayImage::filled(64, 48, 1.0);
        for y in 20..26 {
            for x in 8..56 {
                img.data[y * 64 + x] = if y == 20 || y == 25 { 0.5 } else { 0.0 };
            }
        }
        let a = analyse(&img);
        let levels = binarize::estimate_levels(&img);
        assert_eq!(a.levels, levels);
        assert_eq!(a.textured, is_textured(&img, &levels));
        assert!(!a.textured, "{a:?}");
        // Degenerate images are analysed as they are: no ink, not textured.
        let empty = analyse(&GrayImage::filled(0, 0, 1.0));
        assert_eq!((empty.levels.ink, empty.levels.paper), (0.0, 1.0));
        assert!(!empty.textured);
    }
}
