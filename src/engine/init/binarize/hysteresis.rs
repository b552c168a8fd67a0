//! Hysteresis thresholding of a darkness map, cut at half the local peak.
//!
//! Owns [`hysteresis`]: the ink pixels of a normalised darkness map before the closing.
//!
//! Algorithm: seeds are the pixels at least `high` dark; they grow 8-connected (a depth-first
//! flood) through the pixels at least `low` dark, so faint parts stay attached to real strokes.
//! A grown pixel is ink when its darkness reaches `edge_fraction` of the peak darkness (clamped
//! to 1) within `peak_radius` px, and `low`: on clean strokes the cut is at darkness 0.5, so a
//! stroke of width W gives a mask about W px wide, and a faint stroke is cut at its half
//! maximum.
//!
//! Limits: a grey wash connected to a stroke grows with it and becomes ink away from the
//! stroke.

use super::for_each_neighbour8;
use super::morphology::max_filter;

/// The ink of the row-major `w × h` darkness map `dark` (see the module docs): grown from the
/// seeds (≥ `high`) through ≥ `low`, then cut at `edge_fraction` of the local peak within
/// `peak_radius` px.
pub(super) fn hysteresis(
    dark: &[f32],
    w: usize,
    h: usize,
    high: f32,
    low: f32,
    edge_fraction: f32,
    peak_radius: u32,
) -> Vec<bool> {
    let n = dark.len();
    // Hysteresis: flood from the seeds through the pixels above `low`.
    let mut grown = vec![false; n];
    let mut stack: Vec<usize> = Vec::new();
    for (i, &d) in dark.iter().enumerate() {
        if d >= high && d >= low {
            grown[i] = true;
            stack.push(i);
        }
    }
    while let Some(i) = stack.pop() {
        for_each_neighbour8(i, w, h, |j| {
            if !grown[j] && dark[j] >= low {
                grown[j] = true;
                stack.push(j);
            }
        });
    }

    // Half of the local peak darkness.
    let clamped: Vec<f32> = dark.iter().map(|&d| d.clamp(0.0, 1.0)).collect();
    let peak = max_filter(&clamped, w, h, peak_radius as usize);
    let mut out = vec![false; n];
    for i in 0..n {
        out[i] = grown[i] && dark[i] >= low.max(edge_fraction * peak[i]);
    }
    out
}

#[cfg(test)]
mod tests {
    use crate::engine::init::binarize::test_images::*;
    use crate::engine::init::binarize::{
        binarize, estimate_levels, remove_specks, speck_area_for_width, BinarizeOptions,
    };

    #[test]
    fn clean_line_is_about_its_width() {
        for &(cy, w) in &[(30.3, 5.0), (30.0, 5.0), (30.5, 5.0), (30.8, 4.0)] {
            let mut img = canvas(160, 64, 1.0);
            draw_segment(&mut img, (10.0, cy), (150.0, cy), w, 0.0);
            let m = pipeline(&img);
            assert_eq!(count_holes(&m), 0);
            for x in 15..145 {
                let (runs, total) = column_profile(&m, x);
                assert_eq!(runs, 1, "cy {cy} column {x}");
                assert!(
                    (w as usize - 1..=w as usize + 1).contains(&total),
                    "cy {cy} column {x}: {total}"
                );
            }
            assert_eq!(count_components(&m), 1);
        }
        // A diagonal line: solid, one piece, area about length × width.
        let mut img = canvas(128, 128, 1.0);
        draw_segment(&mut img, (10.0, 15.0), (115.0, 110.0), 5.0, 0.0);
        let m = pipeline(&img);
        assert_eq!(count_holes(&m), 0);
        assert_eq!(count_components(&m), 1);
        let len = (105.0f64 * 105.0 + 95.0 * 95.0).sqrt();
        let area = len * 5.0 + std::f64::consts::PI * 6.25;
        let ratio = m.count() as f64 / area;
        assert!((0.85..1.15).contains(&ratio), "ratio {ratio}");
    }

    #[test]
    fn thin_lines_stay_connected() {
        for &width in &[1.0, 1.5, 2.0, 3.0] {
            for k in 0..8 {
                let (s, c) = (k as f64 * 0.2).sin_cos();
                let mut img = canvas(100, 100, 1.0);
                let a = (50.0 - 40.0 * c, 50.0 - 40.0 * s);
                let b = (50.0 + 40.0 * c, 50.0 + 40.0 * s);
                draw_segment(&mut img, a, b, width, 0.0);
                let l = estimate_levels(&img);
                let mut m = binarize(&img, &l, &BinarizeOptions::default());
                assert_eq!(
                    remove_specks(&mut m, &img, &l, speck_area_for_width(width)),
                    0
                );
                assert_eq!(count_components(&m), 1, "width {width} angle {k}");
                let per_length = m.count() as f64 / 80.0;
                assert!(
                    per_length > 0.9 * width && per_length < width + 1.3,
                    "width {width} angle {k}: {per_length}"
                );
            }
        }
        // A small ring keeps its counter.
        let mut img = canvas(60, 60, 1.0);
        for k in 0..64 {
            let (s0, c0) = (k as f64 / 64.0 * std::f64::consts::TAU).sin_cos();
            let (s1, c1) = ((k + 1) as f64 / 64.0 * std::f64::consts::TAU).sin_cos();
            let a = (30.0 + 5.0 * c0, 30.0 + 5.0 * s0);
            draw_segment(&mut img, a, (30.0 + 5.0 * c1, 30.0 + 5.0 * s1), 2.0, 0.0);
        }
        let m = pipeline(&img);
        assert_eq!(count_holes(&m), 1);
        assert!(!m.get(30, 30));
    }
}
