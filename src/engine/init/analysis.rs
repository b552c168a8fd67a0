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
//! (grain above [`PAPER_GRAIN_MIN`] farther than [`PAPER_MARGIN_PX`] from any ink); on such
//! paper a smaller mid-grey share is texture too when it is far above what anti-aliasing gives
//! at the ink's width ([`ANTIALIAS_EXCESS`]: wide brush strokes).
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
/// A mid-grey share under [`TEXTURED_SCORE`] that is still well above what anti-aliasing gives
/// at the ink's width ([`ANTIALIAS_EXCESS`]) is texture too. Limits: brush work on perfectly
/// flat digital paper is judged clean (override the mode).
pub fn is_textured(img: &GrayImage, levels: &Levels) -> bool {
    if paper_grain(img, levels) <= PAPER_GRAIN_MIN {
        return false;
    }
    let score = texture_score(img, levels);
    score > TEXTURED_SCORE || score * ink_ridge_distance(img, levels) > ANTIALIAS_EXCESS
}

/// Anti-aliasing alone makes about `1 / w` of a clean stroke's ink-ish pixels mid-grey, for
/// half-width `w` (its two edge pixels of `2w`), so `texture_score` times the ink's
/// [`ink_ridge_distance`] (about `w + 0.5`) stays near 0.5 on clean line art whatever its
/// width (0.36-0.77 on the benchmark's clean and inked drawings of four seeds). Above this the
/// mid-grey share is nearly twice what the edges explain: grain and streaks inside wide
/// strokes, which [`is_textured`] takes as texture on paper that is not flat even when the
/// share is under [`TEXTURED_SCORE`] (wide brush strokes have few edge pixels).
pub const ANTIALIAS_EXCESS: f64 = 0.9;

/// Typical distance (px) from the middle of the ink (darkness at least one half) to the paper:
/// the median of the distance transform over its ridge (pixels at least as far from paper as
/// their eight neighbours), about the half-width plus half a pixel
/// ([`distance::distance_transform`]); 0 without ink or for a degenerate image.
pub fn ink_ridge_distance(img: &GrayImage, levels: &Levels) -> f64 {
    let mut ink = Mask::new(img.width, img.height);
    for (m, &v) in ink.data.iter_mut().zip(&img.data) {
        *m = levels.darkness(v as f64) >= 0.5;
    }
    let dt = distance::distance_transform(&ink);
    let (w, h) = (img.width as usize, img.height as usize);
    if dt.len() != w * h || img.data.len() != w * h {
        return 0.0;
    }
    let mut ridge: Vec<f32> = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let d = dt[y * w + x];
            if d <= 0.0 {
                continue;
            }
            let top = (y.saturating_sub(1)..=(y + 1).min(h - 1)).all(|yy| {
                (x.saturating_sub(1)..=(x + 1).min(w - 1)).all(|xx| dt[yy * w + xx] <= d)
            });
            if top {
                ridge.push(d);
            }
        }
    }
    if ridge.is_empty() {
        return 0.0;
    }
    ridge.sort_by(|a, b| a.total_cmp(b));
    ridge[ridge.len() / 2] as f64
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

    /// A 96×72 page of paper 0.95 with a deterministic grain of ±0.02, and a horizontal bar of
    /// ink 0.05 on rows 20..52 (32 px wide) whose first row is anti-aliased (mid-grey, as about
    /// one pixel across a clean stroke is); `streak(x, y)` makes a pixel of the bar a lighter
    /// ink, mid-grey yet darker than half-way (so it stays in the ink's mask).
    fn grainy_bar(streak: impl Fn(usize, usize) -> bool) -> GrayImage {
        let (w, h) = (96usize, 72usize);
        let mut img = GrayImage::filled(w as u32, h as u32, 0.95);
        for y in 0..h {
            for x in 0..w {
                let g = ((x * 7 + y * 13) % 5) as f32 / 4.0 - 0.5;
                img.data[y * w + x] += 0.04 * g;
                if (20..52).contains(&y) && (8..88).contains(&x) {
                    img.data[y * w + x] = if y == 20 {
                        0.5
                    } else if streak(x, y) {
                        0.41
                    } else {
                        0.05
                    };
                }
            }
        }
        img
    }

    #[test]
    fn wide_streaky_strokes_are_textured_below_the_plain_score() {
        let levels = Levels {
            ink: 0.05,
            paper: 0.95,
        };
        // Lighter streaks along the bar, every fourth row: about a quarter of its ink-ish
        // pixels are mid-grey, under TEXTURED_SCORE, but far more than its edge explains.
        let streaky = grainy_bar(|_, y| y % 4 == 0);
        let score = texture_score(&streaky, &levels);
        let ridge = ink_ridge_distance(&streaky, &levels);
        assert!(paper_grain(&streaky, &levels) > PAPER_GRAIN_MIN);
        assert!(score < TEXTURED_SCORE, "{score}");
        assert!(score * ridge > ANTIALIAS_EXCESS, "{score} x {ridge}");
        assert!(is_textured(&streaky, &levels));
        // The same bar without streaks is clean, on the same paper.
        let plain = grainy_bar(|_, _| false);
        let p = texture_score(&plain, &levels) * ink_ridge_distance(&plain, &levels);
        assert!(p < 0.75, "{p}");
        assert!(!is_textured(&plain, &levels));
        // And the streaky bar on flat paper is clean (the limit the docs state).
        let mut flat = streaky.clone();
        for (v, p) in flat.data.iter_mut().zip(&plain.data) {
            if (*p - 0.95).abs() < 0.03 {
                *v = 0.95;
            }
        }
        assert!(!is_textured(&flat, &levels));
        // No ink: no ridge.
        assert_eq!(
            ink_ridge_distance(&GrayImage::filled(8, 8, 0.95), &levels),
            0.0
        );
    }
}
