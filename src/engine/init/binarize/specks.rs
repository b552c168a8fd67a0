//! Removal of specks from an ink mask, genuine dots kept.
//!
//! Owns [`remove_specks`] and its width-scaled threshold [`speck_area_for_width`].
//!
//! Algorithm: every 8-connected ink component smaller than the threshold is removed unless it
//! is a dot: compact (filling at least half its bounding box, aspect at most 3), at least 2×2
//! or 3 px, and dark (its darkest pixel reaches darkness 0.8 against the local paper level).
//!
//! Limits: a faint dot smaller than the threshold is removed; a dark speck of grain that is
//! compact enough is kept as a dot.

use super::background::{darkness_map, DEFAULT_BACKGROUND_BLOCK, DEFAULT_BACKGROUND_RADIUS};
use super::levels::Levels;
use super::{for_each_neighbour8, grid_len};
use crate::engine::init::Mask;
use crate::engine::render::GrayImage;

/// A small component is kept as a genuine dot when its darkest pixel reaches this darkness.
const DOT_MIN_DARKNESS: f64 = 0.8;
/// ... and it has at least this many pixels,
const DOT_MIN_AREA: usize = 3;
/// ... or a bounding box at least this many pixels on both sides,
const DOT_MIN_SIDE: usize = 2;
/// ... and it is compact: it fills at least this fraction of its bounding box,
const DOT_MIN_FILL: f64 = 0.5;
/// ... whose long side is at most this many times its short side.
const DOT_MAX_ASPECT: usize = 3;
/// The smallest speck threshold of [`speck_area_for_width`].
const MIN_SPECK_AREA: usize = 2;
/// Stroke widths beyond this are clamped in [`speck_area_for_width`].
const MAX_SPECK_WIDTH: f64 = 1.0e4;

/// Removes the 8-connected ink components of `mask` with fewer than `min_area` pixels, except
/// genuine dots: a compact component (filling at least half its bounding box, aspect at most
/// 3) whose darkest pixel in `img` reaches darkness 0.8 (against the local paper level and
/// `levels`) and that is at least 2×2 or at least 3 px in area. Returns the number of
/// components removed.
///
/// A mask whose `data` does not hold `width * height` entries is left alone (returns 0); if
/// `img` is not the mask's size, no component is a dot.
pub fn remove_specks(mask: &mut Mask, img: &GrayImage, levels: &Levels, min_area: usize) -> usize {
    let (w, h) = (mask.width as usize, mask.height as usize);
    let Some(n) = w.checked_mul(h) else {
        return 0;
    };
    if mask.data.len() != n || n == 0 || min_area <= 1 {
        return 0;
    }
    let same_size = img.width == mask.width && img.height == mask.height && grid_len(img).is_some();
    let mut dark: Option<Option<Vec<f32>>> = None;
    let mut seen = vec![false; n];
    let mut comp: Vec<usize> = Vec::new();
    let mut removed = 0;
    for start in 0..n {
        if !mask.data[start] || seen[start] {
            continue;
        }
        comp.clear();
        seen[start] = true;
        comp.push(start);
        let mut head = 0;
        while head < comp.len() {
            let i = comp[head];
            head += 1;
            for_each_neighbour8(i, w, h, |j| {
                if mask.data[j] && !seen[j] {
                    seen[j] = true;
                    comp.push(j);
                }
            });
        }
        if comp.len() >= min_area {
            continue;
        }
        let dark = dark.get_or_insert_with(|| {
            if same_size {
                darkness_map(
                    img,
                    levels,
                    DEFAULT_BACKGROUND_BLOCK,
                    DEFAULT_BACKGROUND_RADIUS,
                )
            } else {
                None
            }
        });
        if !is_dot(&comp, w, dark.as_deref()) {
            for &i in &comp {
                mask.data[i] = false;
            }
            removed += 1;
        }
    }
    removed
}

/// The speck threshold for strokes of typical full width `full_width` (px): about
/// `(full_width / 2)²` (a square of half the stroke width), at least 2. NaN or
/// negative widths give 2.
pub fn speck_area_for_width(full_width: f64) -> usize {
    if full_width.is_nan() || full_width <= 0.0 {
        return MIN_SPECK_AREA;
    }
    let half = full_width.min(MAX_SPECK_WIDTH) / 2.0;
    ((half * half).round() as usize).max(MIN_SPECK_AREA)
}

/// Whether a small component (pixel indices, image width `w`) is a genuine dot.
fn is_dot(comp: &[usize], w: usize, dark: Option<&[f32]>) -> bool {
    let Some(dark) = dark else {
        return false;
    };
    let darkest = comp
        .iter()
        .map(|&i| dark[i])
        .fold(f32::NEG_INFINITY, f32::max);
    if darkest.is_nan() || (darkest as f64) < DOT_MIN_DARKNESS {
        return false;
    }
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for &i in comp {
        let (x, y) = (i % w, i / w);
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    let (bw, bh) = (x1 - x0 + 1, y1 - y0 + 1);
    let big_enough = comp.len() >= DOT_MIN_AREA || (bw >= DOT_MIN_SIDE && bh >= DOT_MIN_SIDE);
    let compact = comp.len() as f64 >= DOT_MIN_FILL * (bw * bh) as f64
        && bw.max(bh) <= DOT_MAX_ASPECT * bw.min(bh);
    big_enough && compact
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::init::binarize::test_images::*;
    use crate::engine::init::binarize::{binarize, estimate_levels, BinarizeOptions};

    #[test]
    fn specks_removed_dots_kept() {
        let mut img = canvas(100, 60, 1.0);
        let set =
            |img: &mut GrayImage, x: u32, y: u32, v: f32| img.data[(y * 100 + x) as usize] = v;
        // Faint specks (darkness 0.4): 1 px and 2 px.
        set(&mut img, 10, 10, 0.6);
        set(&mut img, 30, 10, 0.6);
        set(&mut img, 31, 10, 0.6);
        set(&mut img, 50, 10, 0.6);
        set(&mut img, 50, 11, 0.6);
        // Black specks: 1 px and 2 px.
        set(&mut img, 10, 40, 0.0);
        set(&mut img, 30, 40, 0.0);
        set(&mut img, 31, 40, 0.0);
        // A 3x3 black dot and a 2x2 black dot.
        for y in 30..33 {
            for x in 70..73 {
                set(&mut img, x, y, 0.0);
            }
        }
        for y in 50..52 {
            for x in 85..87 {
                set(&mut img, x, y, 0.0);
            }
        }
        let levels = Levels {
            ink: 0.0,
            paper: 1.0,
        };
        // A permissive mask that holds the faint specks too.
        let mut mask = Mask::new(100, 60);
        for (m, &v) in mask.data.iter_mut().zip(&img.data) {
            *m = v <= 0.7;
        }
        assert_eq!(mask.count(), 5 + 3 + 9 + 4);
        let removed = remove_specks(&mut mask, &img, &levels, 16);
        assert_eq!(removed, 5);
        assert_eq!(mask.count(), 13);
        assert!(mask.get(71, 31) && mask.get(85, 50));
        // The whole pipeline with the width-scaled threshold.
        let est = estimate_levels(&img);
        let mut m = binarize(&img, &est, &BinarizeOptions::default());
        let removed = remove_specks(&mut m, &img, &est, speck_area_for_width(5.0));
        assert_eq!(removed, 2);
        assert_eq!(m.count(), 13);
    }

    #[test]
    fn speck_area_scales_with_width() {
        assert_eq!(speck_area_for_width(1.0), 2);
        assert_eq!(speck_area_for_width(4.0), 4);
        assert_eq!(speck_area_for_width(5.0), 6);
        assert_eq!(speck_area_for_width(10.0), 25);
        assert_eq!(speck_area_for_width(f64::NAN), 2);
        assert_eq!(speck_area_for_width(-3.0), 2);
        assert!(speck_area_for_width(f64::INFINITY) > 1_000_000);
    }
}
