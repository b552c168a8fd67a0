//! Splitting a skeleton path at corners where the ink's width changes (clean input).
//!
//! A clean stroke has one width, so a path that runs round a corner from a thick bar into a
//! thin one (the sides of a box in a kanji, traced as one loop because its corners are not
//! junctions) is fitted with a compromise width: the thick part is drawn too thin, and the
//! fit later fills the uncovered rims with thin parallel strokes that add length and strokes
//! but no drawing. [`split_at_width_steps`] cuts such a path at the corners whose two sides
//! have median half-widths more than [`WIDTH_STEP_PX`] and [`WIDTH_STEP_RATIO`] apart, so each
//! side gets its own width. A corner here is a turn of at least [`CORNER_TURN_DEG`] between
//! chords of [`CORNER_CHORD_HALF_WIDTHS`] local half-widths on either side: the skeleton of a
//! thick stroke rounds its corners over a few pixels, which the spline fitter's corner test
//! over [`super::spline_fit::CORNER_WINDOW_PX`] of arc length (`spline_fit::corners`) reads as
//! a bend. A closed path with a cut becomes open paths that start and end at its cuts; the
//! pieces share their corner points, so their round caps meet.
//!
//! Limits: the half-width is the ink's distance transform on the skeleton, which reads high
//! near junctions and corners: each side's median skips [`CORNER_SKIP_HALF_WIDTHS`] local
//! half-widths at its ends, and sides too short for that are not measured (no cut next to
//! them). Smooth width changes without a corner are left to the width fit.

use super::partition::StrokePath;
use super::spline_fit::chord_turn;
use kurbo::Point;

/// Least difference (px) of the median half-widths on the two sides of a corner for a cut.
pub const WIDTH_STEP_PX: f64 = 0.75;
/// Least difference of the two medians relative to the larger, for a cut.
pub const WIDTH_STEP_RATIO: f64 = 0.15;
/// Least turn (degrees) between the chords behind and ahead of a corner.
pub const CORNER_TURN_DEG: f64 = 55.0;
/// Length of those chords, in local half-widths (at least [`MIN_CHORD_PX`]).
pub const CORNER_CHORD_HALF_WIDTHS: f64 = 1.5;
/// Shortest chord of the corner test (px).
pub const MIN_CHORD_PX: f64 = 3.0;
/// Sides shorter than this many of their median half-widths (and than [`MIN_SIDE_PX`]) are
/// not measured: a hook or the taper of an end is not a side of its own.
pub const MIN_SIDE_HALF_WIDTHS: f64 = 6.0;
/// Shortest side that is measured (px).
pub const MIN_SIDE_PX: f64 = 8.0;
/// Sides whose median half-width is below this (px) are not measured: a hairline's distance
/// transform is all rounding.
pub const MIN_SIDE_HALF_WIDTH: f64 = 1.0;
/// Each side's median leaves out this many half-widths of path at both of its ends.
pub const CORNER_SKIP_HALF_WIDTHS: f64 = 1.5;

/// Median of `hw` over `pts[lo..=hi]` (indices modulo `pts.len()`), leaving out `skip` px of
/// arc length at both ends; `None` when nothing is left.
fn side_median(pts: &[Point], hw: &[f64], lo: usize, hi: usize, skip: f64) -> Option<f64> {
    let n = pts.len();
    let count = if hi >= lo { hi - lo } else { hi + n - lo };
    let idx: Vec<usize> = (0..=count).map(|k| (lo + k) % n).collect();
    let mut acc = vec![0.0; idx.len()];
    for k in 1..idx.len() {
        acc[k] = acc[k - 1] + (pts[idx[k]] - pts[idx[k - 1]]).hypot();
    }
    let total = *acc.last()?;
    if total < MIN_SIDE_PX {
        return None;
    }
    let mut v: Vec<f64> = idx
        .iter()
        .zip(&acc)
        .filter(|(_, &a)| a >= skip && a <= total - skip)
        .map(|(&i, _)| hw[i])
        .filter(|x| x.is_finite())
        .collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    Some(v[v.len() / 2])
}

/// Corners of the path: in each run of points that turn by at least [`CORNER_TURN_DEG`], the
/// sharpest one.
fn corners(pts: &[Point], hw: &[f64], closed: bool) -> Vec<usize> {
    let n = pts.len();
    let turn: Vec<f64> = (0..n)
        .map(|i| {
            let chord = (CORNER_CHORD_HALF_WIDTHS * hw[i]).max(MIN_CHORD_PX);
            chord_turn(pts, i, closed, chord).unwrap_or(0.0)
        })
        .collect();
    let sharp = |i: usize| turn[i] >= CORNER_TURN_DEG.to_radians();
    let Some(start) = (0..n).find(|&i| !sharp(i)) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let mut best: Option<usize> = None;
    for k in 0..=n {
        let i = (start + k) % n;
        if k < n && sharp(i) && (closed || i >= start) {
            if best.is_none_or(|b| turn[i] > turn[b]) {
                best = Some(i);
            }
        } else if let Some(b) = best.take() {
            out.push(b);
        }
    }
    out.sort_unstable();
    out
}

/// Arc length of `pts[lo..=hi]` (indices modulo `pts.len()`).
fn side_length(pts: &[Point], lo: usize, hi: usize) -> f64 {
    let n = pts.len();
    let count = if hi >= lo { hi - lo } else { hi + n - lo };
    (0..count)
        .map(|k| (pts[(lo + k + 1) % n] - pts[(lo + k) % n]).hypot())
        .sum()
}

/// Whether two sides' median half-widths differ enough for a cut between them.
fn steps(a: f64, b: f64) -> bool {
    let d = (a - b).abs();
    d > WIDTH_STEP_PX && d > WIDTH_STEP_RATIO * a.max(b)
}

/// Cuts `path` at the corners where the half-width (`half_width` at each point) steps; returns
/// the path itself when there is no such corner.
pub fn split_at_width_steps(
    path: &StrokePath,
    half_width: impl Fn(Point) -> f64,
) -> Vec<StrokePath> {
    let pts = &path.points;
    let n = pts.len();
    if n < 3 {
        return vec![path.clone()];
    }
    let hw: Vec<f64> = pts
        .iter()
        .map(|&p| half_width(p))
        .map(|h| if h.is_finite() { h } else { 0.0 })
        .collect();
    let corners: Vec<usize> = corners(pts, &hw, path.closed)
        .into_iter()
        .filter(|&c| path.closed || (c > 0 && c + 1 < n))
        .collect();
    if corners.is_empty() || (path.closed && corners.len() < 2) {
        return vec![path.clone()];
    }
    // The sides, as inclusive index ranges from one break to the next.
    let mut breaks = corners.clone();
    if !path.closed {
        breaks.insert(0, 0);
        breaks.push(n - 1);
    }
    let sides: Vec<(usize, usize)> = if path.closed {
        (0..breaks.len())
            .map(|k| (breaks[k], breaks[(k + 1) % breaks.len()]))
            .collect()
    } else {
        breaks.windows(2).map(|w| (w[0], w[1])).collect()
    };
    let medians: Vec<Option<f64>> = sides
        .iter()
        .map(|&(lo, hi)| {
            let rough = side_median(pts, &hw, lo, hi, 0.0)?;
            let m = side_median(pts, &hw, lo, hi, CORNER_SKIP_HALF_WIDTHS * rough.max(1.0))?;
            let len: f64 = side_length(pts, lo, hi);
            (m >= MIN_SIDE_HALF_WIDTH && len >= MIN_SIDE_HALF_WIDTHS * m).then_some(m)
        })
        .collect();
    // Corner k of `corners` lies between sides k and k + 1 (open; the first side runs from the
    // start) or between sides k - 1 and k (closed; side k starts at corner k).
    let mut cuts = Vec::new();
    for (k, &c) in corners.iter().enumerate() {
        let (a, b) = if path.closed {
            (medians[(k + corners.len() - 1) % corners.len()], medians[k])
        } else {
            (medians[k], medians[k + 1])
        };
        if let (Some(a), Some(b)) = (a, b) {
            if steps(a, b) {
                cuts.push(c);
            }
        }
    }
    if cuts.is_empty() {
        return vec![path.clone()];
    }
    let piece = |lo: usize, hi: usize| {
        let count = if hi > lo { hi - lo } else { hi + n - lo };
        StrokePath {
            points: (0..=count).map(|k| pts[(lo + k) % n]).collect(),
            closed: false,
        }
    };
    let mut out = Vec::new();
    if path.closed {
        for k in 0..cuts.len() {
            out.push(piece(cuts[k], cuts[(k + 1) % cuts.len()]));
        }
    } else {
        let mut from = 0;
        for &c in &cuts {
            out.push(piece(from, c));
            from = c;
        }
        out.push(piece(from, n - 1));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points every pixel along the polyline through `corners`.
    fn polyline(corners: &[(f64, f64)], closed: bool) -> Vec<Point> {
        let mut v: Vec<(f64, f64)> = corners.to_vec();
        if closed {
            v.push(corners[0]);
        }
        let mut out = Vec::new();
        for w in v.windows(2) {
            let (a, b) = (Point::new(w[0].0, w[0].1), Point::new(w[1].0, w[1].1));
            let steps = (b - a).hypot().ceil() as usize;
            for k in 0..steps {
                out.push(a.lerp(b, k as f64 / steps as f64));
            }
        }
        if !closed {
            let l = *v.last().unwrap();
            out.push(Point::new(l.0, l.1));
        }
        out
    }

    #[test]
    fn a_box_with_one_thick_side_is_cut_at_that_sides_corners() {
        let pts = polyline(
            &[(20.0, 20.0), (80.0, 20.0), (80.0, 80.0), (20.0, 80.0)],
            true,
        );
        let path = StrokePath {
            points: pts,
            closed: true,
        };
        // The bottom side (y = 80) is 7 px half-wide, the others 5.
        let out = split_at_width_steps(&path, |p| if p.y > 79.0 { 7.0 } else { 5.0 });
        assert_eq!(out.len(), 2, "{out:?}");
        assert!(out.iter().all(|p| !p.closed));
        let bottom = out
            .iter()
            .find(|p| p.points.iter().all(|q| q.y > 79.0))
            .expect("the bottom side alone");
        assert!((bottom.points[0].x - bottom.points.last().unwrap().x).abs() > 55.0);
        let total: usize = out.iter().map(|p| p.points.len()).sum();
        assert_eq!(
            total,
            path.points.len() + 2,
            "each cut shares its corner point"
        );
    }

    #[test]
    fn equal_widths_smooth_bends_and_small_steps_stay_whole() {
        let l = polyline(&[(10.0, 10.0), (60.0, 10.0), (60.0, 60.0)], false);
        let path = StrokePath {
            points: l,
            closed: false,
        };
        assert_eq!(split_at_width_steps(&path, |_| 4.0).len(), 1);
        // 4.0 against 4.5: under both the absolute and the relative step.
        let out = split_at_width_steps(&path, |p| if p.y > 10.5 { 4.5 } else { 4.0 });
        assert_eq!(out.len(), 1);
        // A circle has no corner, whatever its widths.
        let circle: Vec<Point> = (0..200)
            .map(|k| {
                let a = k as f64 / 200.0 * std::f64::consts::TAU;
                Point::new(50.0 + 30.0 * a.cos(), 50.0 + 30.0 * a.sin())
            })
            .collect();
        let path = StrokePath {
            points: circle,
            closed: true,
        };
        assert_eq!(
            split_at_width_steps(&path, |p| if p.x > 50.0 { 8.0 } else { 3.0 }).len(),
            1
        );
    }

    #[test]
    fn an_l_with_a_width_step_is_cut_at_its_corner() {
        let l = polyline(&[(10.0, 10.0), (60.0, 10.0), (60.0, 60.0)], false);
        let path = StrokePath {
            points: l,
            closed: false,
        };
        let out = split_at_width_steps(&path, |p| if p.y > 10.5 { 3.0 } else { 6.0 });
        assert_eq!(out.len(), 2);
        let c = out[0].points.last().unwrap();
        assert!(
            (c.x - 60.0).abs() < 2.0 && (c.y - 10.0).abs() < 2.0,
            "cut at {c:?}"
        );
        assert_eq!(out[1].points[0], *c);
        // Non-finite widths never cut.
        assert_eq!(split_at_width_steps(&path, |_| f64::NAN).len(), 1);
    }
}
