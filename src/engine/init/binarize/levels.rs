//! The global ink and paper grey levels of a scan.
//!
//! Owns [`Levels`] (the two greys and the normalised darkness between them) and
//! [`estimate_levels`].
//!
//! Algorithm: the paper grey is the brightest substantial peak of a 256-bin histogram, refined
//! to the median of the pixels near it; the ink comes from the pixels clearly darker than the
//! local paper level ([`super::background`]), rescaled to the global paper: a low quantile of
//! them, refined to the median of the stroke cores near it.
//!
//! Limits: the ink must be at least 0.15 darker than the local paper to be found; an image of
//! one flat grey is read as paper (ink 0, no ink found); NaN pixels are skipped, out-of-range
//! ones clamped to [0, 1].

use super::background::{
    background_map, clamp_background, DEFAULT_BACKGROUND_BLOCK, DEFAULT_BACKGROUND_RADIUS,
};
use super::{grid_len, pixel};
use crate::engine::render::GrayImage;

/// Bins of the grey-level histogram.
const HISTOGRAM_BINS: usize = 256;
/// Half-width (in bins) of the box filter that smooths the histogram before peak finding.
const PAPER_SMOOTH_BINS: usize = 4;
/// A histogram peak counts as paper candidate when it holds at least this fraction of the
/// highest peak; the brightest such peak is the paper.
const PAPER_PEAK_FRACTION: f64 = 0.3;
/// The paper level is the median of the pixels within this grey distance of the paper peak.
const PAPER_BAND: f64 = 0.1;
/// Paper level of an image with no finite pixel.
const DEFAULT_PAPER: f64 = 1.0;
/// Ink level when no pixel is clearly darker than the paper: black, the largest contrast, so
/// that nothing faint becomes ink.
const NO_INK_LEVEL: f64 = 0.0;
/// A pixel is "clearly darker" than the paper (an ink sample) when it is at least this much
/// darker than the local paper level.
const INK_MIN_CONTRAST: f64 = 0.15;
/// The first ink estimate is this quantile of the clearly-dark pixels (after normalising the
/// local paper to the global one): low, to reach the stroke cores past anti-aliased edges.
const INK_QUANTILE: f64 = 0.2;
/// The ink level is refined to the median of the clearly-dark pixels within this fraction of
/// the paper-ink contrast above the first (low-quantile) estimate: the stroke cores.
const INK_CORE_BAND: f64 = 0.25;

/// The grey levels of the paper and of the ink, in [0, 1] (0 black).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Levels {
    /// Grey of the ink (the cores of the strokes).
    pub ink: f64,
    /// Grey of the paper.
    pub paper: f64,
}

impl Levels {
    /// The normalised darkness `(paper - v) / (paper - ink)` of the grey `v` against the global
    /// levels: 0 on paper, 1 on ink (not clamped). 0 when the levels have no contrast.
    pub fn darkness(&self, v: f64) -> f64 {
        let contrast = self.paper - self.ink;
        if contrast.is_finite() && contrast > 0.0 && v.is_finite() {
            (self.paper - v) / contrast
        } else {
            0.0
        }
    }
}

/// Estimates the paper and ink grey levels of a line-art image.
///
/// The paper is the brightest peak of the (smoothed) grey histogram that holds at least 30% of
/// the highest peak, refined to the median of the pixels within 0.1 of it. The ink comes from
/// the pixels at least 0.15 darker than the local paper level (their grey rescaled so that the
/// local paper matches the global one): a low quantile (20%) of them, refined to the median of
/// those within a quarter of the contrast above it (the stroke cores). So it works for black
/// or grey ink, tinted paper, grain and vignetting; on strokes too thin to have a fully
/// covered pixel it reads the darkest anti-aliased grey.
///
/// An image with no clearly-dark pixel has no ink: `ink` is then 0 (black, the largest
/// contrast), so that [`binarize`] finds nothing. An image with no finite pixel (empty, all
/// NaN, or `data` not `width * height` long) gives paper 1, ink 0. An image that is all one
/// dark grey is taken as paper.
pub fn estimate_levels(img: &GrayImage) -> Levels {
    let Some(n) = grid_len(img) else {
        return Levels {
            ink: NO_INK_LEVEL,
            paper: DEFAULT_PAPER,
        };
    };
    let mut hist = [0u64; HISTOGRAM_BINS];
    let mut total = 0u64;
    for i in 0..n {
        if let Some(v) = pixel(img, i) {
            hist[bin_of(v)] += 1;
            total += 1;
        }
    }
    if total == 0 {
        return Levels {
            ink: NO_INK_LEVEL,
            paper: DEFAULT_PAPER,
        };
    }
    let paper = paper_from_histogram(&hist);
    let mut background = background_map(
        img,
        DEFAULT_BACKGROUND_BLOCK,
        DEFAULT_BACKGROUND_RADIUS,
        paper,
    );
    // The ink is unknown yet: clamp as if it were black.
    clamp_background(&mut background, paper, paper);
    let mut dark: Vec<f64> = Vec::new();
    for (i, &lp) in background.iter().enumerate() {
        if let Some(v) = pixel(img, i) {
            let lp = lp as f64;
            if lp - v >= INK_MIN_CONTRAST {
                dark.push(v * paper / lp);
            }
        }
    }
    let ink = if dark.is_empty() {
        NO_INK_LEVEL
    } else {
        let k = ((dark.len() - 1) as f64 * INK_QUANTILE) as usize;
        let (_, &mut first, _) = dark.select_nth_unstable_by(k, f64::total_cmp);
        // Refine: the median of the stroke cores (pixels near the first estimate), which
        // removes the low quantile's bias under grain.
        let cut = first + INK_CORE_BAND * (paper - first);
        let mut core: Vec<f64> = dark.into_iter().filter(|&v| v <= cut).collect();
        let median = if core.is_empty() {
            first
        } else {
            let m = core.len() / 2;
            *core.select_nth_unstable_by(m, f64::total_cmp).1
        };
        median.clamp(0.0, paper)
    };
    Levels { ink, paper }
}

fn bin_of(v: f64) -> usize {
    ((v * HISTOGRAM_BINS as f64) as usize).min(HISTOGRAM_BINS - 1)
}

/// The paper grey from a non-empty histogram (see [`estimate_levels`]).
fn paper_from_histogram(hist: &[u64; HISTOGRAM_BINS]) -> f64 {
    let mut smooth = [0u64; HISTOGRAM_BINS];
    for (i, s) in smooth.iter_mut().enumerate() {
        let lo = i.saturating_sub(PAPER_SMOOTH_BINS);
        let hi = (i + PAPER_SMOOTH_BINS).min(HISTOGRAM_BINS - 1);
        *s = hist[lo..=hi].iter().sum();
    }
    let top = smooth.iter().copied().max().unwrap_or(0);
    let mut peak = smooth.iter().position(|&s| s == top).unwrap_or(0);
    for i in (0..HISTOGRAM_BINS).rev() {
        let left = if i > 0 { smooth[i - 1] } else { 0 };
        let right = if i + 1 < HISTOGRAM_BINS {
            smooth[i + 1]
        } else {
            0
        };
        let s = smooth[i];
        if s > 0 && s >= left && s >= right && s as f64 >= PAPER_PEAK_FRACTION * top as f64 {
            peak = i;
            break;
        }
    }
    let centre = (peak as f64 + 0.5) / HISTOGRAM_BINS as f64;
    let lo = bin_of((centre - PAPER_BAND).max(0.0));
    let hi = bin_of((centre + PAPER_BAND).min(1.0));
    histogram_median(&hist[lo..=hi], lo).unwrap_or(centre)
}

/// The median grey of the histogram slice `hist` (its first bin is bin `first`), interpolated
/// within the bin; `None` when the slice is empty.
fn histogram_median(hist: &[u64], first: usize) -> Option<f64> {
    let total: u64 = hist.iter().sum();
    if total == 0 {
        return None;
    }
    let half = total as f64 / 2.0;
    let mut acc = 0.0;
    for (k, &c) in hist.iter().enumerate() {
        let c = c as f64;
        if c > 0.0 && acc + c >= half {
            let t = (half - acc) / c;
            return Some(((first + k) as f64 + t) / HISTOGRAM_BINS as f64);
        }
        acc += c;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::init::binarize::test_images::*;
    use crate::engine::init::binarize::{binarize, BinarizeOptions};
    use crate::engine::init::test_rng::Rng;

    #[test]
    fn levels_black_on_white() {
        let mut img = canvas(160, 120, 1.0);
        draw_segment(&mut img, (10.0, 20.3), (150.0, 25.0), 5.0, 0.0);
        draw_segment(&mut img, (30.0, 100.0), (120.0, 40.0), 3.0, 0.0);
        draw_segment(&mut img, (80.0, 10.0), (80.5, 110.0), 8.0, 0.0);
        let l = estimate_levels(&img);
        assert!((l.paper - 1.0).abs() < 0.05, "{l:?}");
        assert!(l.ink.abs() < 0.05, "{l:?}");
    }

    #[test]
    fn levels_tinted_paper_with_grain() {
        let mut img = canvas(160, 120, 0.85);
        draw_segment(&mut img, (10.0, 20.3), (150.0, 25.0), 5.0, 0.15);
        draw_segment(&mut img, (30.0, 100.0), (120.0, 40.0), 4.0, 0.15);
        draw_segment(&mut img, (80.0, 10.0), (80.5, 110.0), 6.0, 0.15);
        add_grain(&mut img, 0.05, &mut Rng::new(1));
        let l = estimate_levels(&img);
        assert!((l.paper - 0.85).abs() < 0.05, "{l:?}");
        assert!((l.ink - 0.15).abs() < 0.05, "{l:?}");
        // And the strokes come out.
        let m = binarize(&img, &l, &BinarizeOptions::default());
        assert_eq!(count_holes(&m), 0);
        // Column 40 crosses the horizontal stroke (5 px) and the diagonal one (4 px, at 34°
        // from the horizontal: about 4.8 px tall).
        for x in 35..45 {
            let (runs, total) = column_profile(&m, x);
            assert_eq!(runs, 2, "column {x}: {runs} runs {total} px");
            assert!((8..=12).contains(&total), "column {x}: {total} px");
        }
        assert_eq!(count_components(&m), 1);
    }

    #[test]
    fn levels_grey_ink() {
        let mut img = canvas(120, 80, 1.0);
        draw_segment(&mut img, (10.0, 40.0), (110.0, 42.0), 5.0, 0.5);
        let l = estimate_levels(&img);
        assert!((l.paper - 1.0).abs() < 0.05, "{l:?}");
        assert!((l.ink - 0.5).abs() < 0.05, "{l:?}");
        let m = binarize(&img, &l, &BinarizeOptions::default());
        for x in 15..105 {
            let (runs, total) = column_profile(&m, x);
            assert_eq!(runs, 1);
            assert!((4..=6).contains(&total), "column {x}: {total}");
        }
    }

    #[test]
    fn no_ink_gives_empty_mask() {
        let mut img = canvas(64, 48, 0.9);
        add_grain(&mut img, 0.05, &mut Rng::new(3));
        let l = estimate_levels(&img);
        assert!(l.ink < l.paper);
        assert!((l.paper - 0.9).abs() < 0.05, "{l:?}");
        assert_eq!(pipeline(&img).count(), 0);
        assert_eq!(pipeline(&canvas(50, 50, 1.0)).count(), 0);
    }
}
