//! Darkness profiles across a stroke, as the split of doubled lines reads them: the two lines
//! on either side of a light valley, and the band of ink around the centre.
//!
//! Owns `doubled_lines`, `band`, the bilinear sampling of the input they are read from,
//! and their thresholds ([`DOUBLED_CONTRAST`], [`DOUBLED_PEAK`], [`BAND_LEVEL`]) and step
//! ([`PROFILE_STEP_PX`]).
//!
//! Algorithm: a profile is the darkness (0 paper, 1 ink) sampled every [`PROFILE_STEP_PX`]
//! along the stroke's normal, centred on the centerline. The doubled reading finds the deepest
//! valley within reach of the centre below the running maxima on its two sides; each line
//! spans the samples at least half as dark as its peak. The band walks out from the centre to
//! where the darkness drops below [`BAND_LEVEL`].
//!
//! Limits: a line or band whose outer edge lies past the end of the profile is not measured
//! (`None`); edges are interpolated linearly between samples.

use crate::engine::render::GrayImage;

/// A sample reads as doubled when the deepest valley of its profile across the stroke lies
/// this much (in darkness, 0 paper to 1 ink) below the lower of the peaks on its two sides.
/// The split runs on clean input only, whose ink is solid, so a shallow valley is already two
/// lines: two pen lines that part by less than a pixel leave a valley of 0.1-0.3, and a
/// variable-width stroke would otherwise swell over both.
pub const DOUBLED_CONTRAST: f64 = 0.12;
/// Both peaks of a doubled sample are at least this dark: two lines, not grain on one.
pub const DOUBLED_PEAK: f64 = 0.6;
/// Step (px) of the profile across a stroke.
pub const PROFILE_STEP_PX: f64 = 0.25;
/// A profile's ink band: darkness at least this, around the stroke's centre.
pub const BAND_LEVEL: f64 = 0.5;

pub(super) fn bilinear(img: &GrayImage, x: f64, y: f64) -> f64 {
    let (w, h) = (img.width as i64, img.height as i64);
    let (fx, fy) = (x - 0.5, y - 0.5);
    let (x0, y0) = (fx.floor(), fy.floor());
    let (tx, ty) = (fx - x0, fy - y0);
    let at =
        |xi: i64, yi: i64| img.data[(yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1)) as usize] as f64;
    let (xi, yi) = (x0 as i64, y0 as i64);
    let top = at(xi, yi) * (1.0 - tx) + at(xi + 1, yi) * tx;
    let bot = at(xi, yi + 1) * (1.0 - tx) + at(xi + 1, yi + 1) * tx;
    top * (1.0 - ty) + bot * ty
}

/// One line found in a profile: its centre (offset along the normal, px) and full width.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Line {
    pub(super) centre: f64,
    pub(super) width: f64,
}

/// The two lines on either side of the deepest valley of a darkness profile `p` (samples
/// [`PROFILE_STEP_PX`] apart, offset `u = (i - p.len() / 2) · step`), when the valley lies
/// within `reach` of the centre, is [`DOUBLED_CONTRAST`] deep below the lower of the two
/// peaks, and both peaks reach [`DOUBLED_PEAK`]. Each line spans the samples at least half
/// as dark as its peak (linearly interpolated); on the valley side it ends at the valley
/// when the valley stays darker than that. `None` when there is no such valley, or a line's
/// outer edge lies past the end of the profile.
pub(super) fn doubled_lines(p: &[f64], reach: f64) -> Option<(Line, Line)> {
    let n = p.len();
    if n < 3 {
        return None;
    }
    let mut left = vec![0usize; n];
    for i in 1..n {
        left[i] = if p[i] > p[left[i - 1]] {
            i
        } else {
            left[i - 1]
        };
    }
    let mut right = vec![n - 1; n];
    for i in (0..n - 1).rev() {
        right[i] = if p[i] > p[right[i + 1]] {
            i
        } else {
            right[i + 1]
        };
    }
    let c = (n / 2) as f64;
    let u = |x: f64| (x - c) * PROFILE_STEP_PX;
    let (mut best, mut at) = (DOUBLED_CONTRAST, None);
    for i in 1..n - 1 {
        if u(i as f64).abs() > reach {
            continue;
        }
        let depth = p[left[i]].min(p[right[i]]) - p[i];
        if depth > best {
            best = depth;
            at = Some(i);
        }
    }
    let v = at?;
    let (l, r) = (left[v], right[v]);
    if p[l].min(p[r]) < DOUBLED_PEAK {
        return None;
    }
    // Where the profile first drops below `thr` walking from `from` in steps of `dir`,
    // interpolated between samples; `stop` bounds the walk (returned when reached).
    let edge = |from: usize, dir: isize, thr: f64, stop: Option<usize>| -> Option<f64> {
        let mut i = from as isize;
        loop {
            let j = i + dir;
            if j < 0 || j >= n as isize {
                return None;
            }
            let (a, b) = (p[i as usize], p[j as usize]);
            if b < thr {
                return Some(i as f64 + dir as f64 * (a - thr) / (a - b));
            }
            if stop == Some(j as usize) {
                return Some(j as f64);
            }
            i = j;
        }
    };
    let line = |peak: usize, outward: isize| -> Option<Line> {
        let thr = 0.5 * p[peak];
        let outer = edge(peak, outward, thr, None)?;
        let inner = edge(peak, -outward, thr, Some(v))?;
        Some(Line {
            centre: u((outer + inner) / 2.0),
            width: (outer - inner).abs() * PROFILE_STEP_PX,
        })
    };
    Some((line(l, -1)?, line(r, 1)?))
}

/// The band of ink around the centre of a profile (as in [`doubled_lines`]): the offsets of
/// its edges, where the darkness crosses [`BAND_LEVEL`] (interpolated). `None` when the centre
/// is lighter or an edge lies past the end of the profile.
pub(super) fn band(p: &[f64]) -> Option<(f64, f64)> {
    let n = p.len();
    let c = n / 2;
    if n < 3 || p[c] < BAND_LEVEL {
        return None;
    }
    let u = |x: f64| (x - c as f64) * PROFILE_STEP_PX;
    let mut lo = c;
    while p[lo] >= BAND_LEVEL {
        lo = lo.checked_sub(1)?;
    }
    let mut hi = c;
    while p[hi] >= BAND_LEVEL {
        hi += 1;
        if hi == n {
            return None;
        }
    }
    let cross = |out: usize, inn: usize| -> f64 {
        let (a, b) = (p[inn], p[out]);
        inn as f64 + (out as f64 - inn as f64) * (a - BAND_LEVEL) / (a - b)
    };
    Some((u(cross(lo, lo + 1)), u(cross(hi, hi - 1))))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_profile_of_two_lines_gives_their_centres_and_widths() {
        // Two 2 px lines (8 samples of 0.25 px) with a 1 px gap, centred on the profile.
        let mut p = vec![0.0; 33];
        for v in &mut p[6..14] {
            *v = 1.0;
        }
        for v in &mut p[18..26] {
            *v = 1.0;
        }
        let (l, r) = doubled_lines(&p, 2.0).expect("doubled");
        assert!(
            (l.centre + 1.625).abs() < 0.2 && (r.centre - 1.375).abs() < 0.2,
            "{l:?} {r:?}"
        );
        assert!(
            (l.width - 2.0).abs() < 0.3 && (r.width - 2.0).abs() < 0.3,
            "{l:?} {r:?}"
        );
        // The valley must lie under the stroke (within `reach` of the centre): shifted by
        // 1 px, the gap spans offsets -1.5 to -0.75 px.
        let shifted: Vec<f64> = p[4..].iter().copied().chain([0.0; 4]).collect();
        assert!(doubled_lines(&shifted, 2.0).is_some());
        assert!(doubled_lines(&shifted, 0.5).is_none());
        // A shallow valley (under DOUBLED_CONTRAST), a solid band, or a faint line are not two
        // lines; a valley just deeper than DOUBLED_CONTRAST is.
        let mut shallow = p.clone();
        for v in &mut shallow[14..18] {
            *v = 1.0 - 0.8 * DOUBLED_CONTRAST;
        }
        assert!(doubled_lines(&shallow, 2.0).is_none());
        for v in &mut shallow[14..18] {
            *v = 1.0 - 1.2 * DOUBLED_CONTRAST;
        }
        assert!(doubled_lines(&shallow, 2.0).is_some());
        let solid: Vec<f64> = (0..33)
            .map(|i| if (6..26).contains(&i) { 1.0 } else { 0.0 })
            .collect();
        assert!(doubled_lines(&solid, 2.0).is_none());
        let mut faint = p.clone();
        for v in &mut faint[18..26] {
            *v = 0.4;
        }
        assert!(doubled_lines(&faint, 2.0).is_none());
        // A line cut off by the end of the profile is not measured.
        assert!(doubled_lines(&p[6..], 2.0).is_none());
        // The band spans both lines, edges at half darkness.
        let (lo, hi) = band(&solid).expect("band");
        assert!(
            (lo + 2.5).abs() < 0.2 && (hi - 2.5).abs() < 0.2,
            "{lo} {hi}"
        );
        assert!(band(&p).is_none(), "the centre of the profile is the gap");
    }
}
