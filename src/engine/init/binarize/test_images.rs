//! Synthetic line art and mask measures for the unit tests of the binarisation.
//!
//! Owns the test images (anti-aliased capsules composited by 4×4 supersampling, uniform
//! grain) and the measures of a mask (holes, components, column runs).

use super::{binarize, estimate_levels, remove_specks, BinarizeOptions, Levels};
use crate::engine::init::test_rng::Rng;
use crate::engine::init::Mask;
use crate::engine::render::GrayImage;

pub(super) fn canvas(w: u32, h: u32, paper: f32) -> GrayImage {
    GrayImage::filled(w, h, paper)
}

fn dist_to_segment(px: f64, py: f64, a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((px - a.0) * dx + (py - a.1) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (cx, cy) = (a.0 + t * dx, a.1 + t * dy);
    ((px - cx).powi(2) + (py - cy).powi(2)).sqrt()
}

/// Coverage (4×4 supersampling) of pixel (x, y) by the capsule of `width` around a-b.
pub(super) fn coverage(x: u32, y: u32, a: (f64, f64), b: (f64, f64), width: f64) -> f64 {
    let mut inside = 0;
    for sy in 0..4 {
        for sx in 0..4 {
            let px = x as f64 + (sx as f64 + 0.5) / 4.0;
            let py = y as f64 + (sy as f64 + 0.5) / 4.0;
            if dist_to_segment(px, py, a, b) <= width / 2.0 {
                inside += 1;
            }
        }
    }
    inside as f64 / 16.0
}

/// Composites an anti-aliased capsule (a disc when a == b) of grey `ink` over `img`.
pub(super) fn draw_segment(
    img: &mut GrayImage,
    a: (f64, f64),
    b: (f64, f64),
    width: f64,
    ink: f32,
) {
    for y in 0..img.height {
        for x in 0..img.width {
            let c = coverage(x, y, a, b, width) as f32;
            if c > 0.0 {
                let i = (y * img.width + x) as usize;
                img.data[i] = img.data[i] * (1.0 - c) + ink * c;
            }
        }
    }
}

pub(super) fn add_grain(img: &mut GrayImage, amplitude: f64, rng: &mut Rng) {
    for v in img.data.iter_mut() {
        *v = (*v as f64 + amplitude * (2.0 * rng.unit() - 1.0)).clamp(0.0, 1.0) as f32;
    }
}

pub(super) fn pipeline(img: &GrayImage) -> Mask {
    let levels = estimate_levels(img);
    binarize(img, &levels, &BinarizeOptions::default())
}

/// Background components (4-connected) not touching the border.
pub(super) fn count_holes(mask: &Mask) -> usize {
    let mut m = mask.clone();
    let before = m.count();
    let (w, h) = (m.width as usize, m.height as usize);
    let mut holes = 0;
    let mut seen = vec![false; w * h];
    for start in 0..w * h {
        if m.data[start] || seen[start] {
            continue;
        }
        let mut comp = vec![start];
        seen[start] = true;
        let mut head = 0;
        let mut border = false;
        while head < comp.len() {
            let i = comp[head];
            head += 1;
            let (x, y) = (i % w, i / w);
            border |= x == 0 || y == 0 || x == w - 1 || y == h - 1;
            for (nx, ny) in [
                (x as i64 - 1, y as i64),
                (x as i64 + 1, y as i64),
                (x as i64, y as i64 - 1),
                (x as i64, y as i64 + 1),
            ] {
                if nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h {
                    let j = ny as usize * w + nx as usize;
                    if !m.data[j] && !seen[j] {
                        seen[j] = true;
                        comp.push(j);
                    }
                }
            }
        }
        if !border {
            holes += 1;
        }
    }
    m.data.iter_mut().for_each(|v| *v = !*v);
    assert_eq!(m.count(), w * h - before);
    holes
}

/// 8-connected ink components (all removed as specks: a 0x0 image makes no dots).
pub(super) fn count_components(mask: &Mask) -> usize {
    let mut m = mask.clone();
    let levels = Levels {
        ink: 0.0,
        paper: 1.0,
    };
    remove_specks(&mut m, &canvas(0, 0, 0.0), &levels, usize::MAX)
}

/// Ink rows of column x: (number of runs, total ink).
pub(super) fn column_profile(mask: &Mask, x: i64) -> (usize, usize) {
    let mut runs = 0;
    let mut total = 0;
    let mut prev = false;
    for y in 0..mask.height as i64 {
        let v = mask.get(x, y);
        if v {
            total += 1;
            if !prev {
                runs += 1;
            }
        }
        prev = v;
    }
    (runs, total)
}
