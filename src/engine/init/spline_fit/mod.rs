//! Spline fitting for stroke initialisation: an ordered skeleton path (pixel centres, 1 px
//! spacing, staircase-noisy) becomes a cubic Bézier spline.
//!
//! Owns [`fit_spline`] (the whole fit: clean-up, corners, smoothing, the fit of each piece, the
//! seam of a closed path) and [`polyline_arclen`] (normalised arc-length abscissae of a path).
//! The steps live in submodules: `corners` (corner detection and snapping), `smooth` (binomial
//! smoothing and tangent estimates) and `schneider` (the least-squares cubic fit with split and
//! merge). The half-width polynomial of [`crate::engine::stroke::Stroke::width`] is fitted by
//! [`super::width_fit`]; [`fit_width`] is re-exported here for the callers that fit both.
//!
//! Algorithm. [`fit_spline`] drops non-finite and repeated points and finds corners on the
//! lightly smoothed path: points whose chords to the points [`CORNER_WINDOW_PX`] of arc length
//! behind and ahead turn by at least [`CORNER_ANGLE_DEG`], with most of that turn concentrated
//! at the point (which tells a corner from a small loop), one per run, moved to where its two
//! legs meet. It cuts the path there, smooths each piece by [`SMOOTHING_PASSES`] passes of the
//! binomial filter (1, 2, 1)/4 with its ends pinned, and fits each piece by Philip Schneider's
//! algorithm ("An Algorithm for Automatically Fitting Digitized Curves", Graphics Gems, 1990):
//! chord-length parameters, least-squares handles, Newton reparametrisation, and a split at the
//! point of largest error with a tangent shared by both sides (so joints are G1); a final pass
//! merges neighbouring segments whenever one cubic covers both. At open ends and corners the
//! handles are free 2-D least-squares unknowns (no end tangent has to be guessed from noisy
//! pixels); at G1 joints only the handle lengths are. A cubic is accepted when every smoothed
//! point lies within `tolerance` of it (kurbo's exact nearest point where the parametric
//! distance is not already enough) and it never strays more than [`STRAY_FACTOR`] × `tolerance`
//! from the polyline (the point-to-curve distance alone cannot see loops).
//!
//! kurbo's `fit_to_bezpath` is not used: it fits a curve that can be evaluated anywhere
//! (`ParamCurveFit`), not a noisy point sequence, and it neither keeps corners nor lets us
//! smooth, pin ends or choose the tolerance measure.
//!
//! Limits. The tolerance is measured against the smoothed points, not the raw staircase:
//! smoothing removes about half of the ±0.5 px pixel noise on diagonal runs but little on
//! long flat runs of nearly axis-aligned lines, so tolerances under about 0.4 px split such
//! lines into several segments. Turns of less than about 90° whose corner pixel the thinning
//! cut off spread over too many pixels for the short window and become tight G1 bends instead
//! of corners; rounded corners of radius up to about 3 px count as corners, loops of radius
//! 4 px and up stay smooth. Splitting plus merging gives few segments but not a proven
//! minimum, and a path on which the worst point keeps falling next to a span's end costs time
//! quadratic in its length. Smoothing shrinks a curve of radius `r` by about `1 / (2 r)` px.
//! A closed path with a corner starts (and ends) at its sharpest corner, not its first point.

mod corners;
mod schneider;
mod smooth;
#[cfg(test)]
mod test_support;

pub use super::width_fit::fit_width;
pub(crate) use super::width_fit::weighted_poly_fit;
pub(crate) use corners::chord_turn;
pub use corners::{CORNER_ANGLE_DEG, CORNER_CONCENTRATION_DEG, CORNER_SNAP_PX, CORNER_WINDOW_PX};
pub use schneider::STRAY_FACTOR;
pub use smooth::{SMOOTHING_PASSES, TANGENT_WINDOW_PX};

use corners::{detect_corners, snap_corners};
use kurbo::Point;
use schneider::{fit_piece, fit_piece_open, Joint, Span};
use smooth::{center_tangent, smooth_cyclic, smooth_open};

/// Smallest tolerance (px) honoured; smaller (or negative) requests are raised to it.
pub const MIN_TOLERANCE_PX: f64 = 0.05;

/// Tolerance (px) used when the requested one is NaN.
pub const DEFAULT_TOLERANCE_PX: f64 = 1.0;

/// Points closer than this (px) to their predecessor are duplicates and dropped.
const DUPLICATE_EPS_PX: f64 = 1e-9;

/// Fits a cubic Bézier spline to an ordered path of points.
///
/// Returns 3n+1 control points (n ≥ 1): segment `i` is `points[3i..=3i+3]`. Every smoothed
/// input point lies within `tolerance` px of the spline (see the module doc for the
/// smoothing and the few cases that fall back to something simpler). Joints are G1 except at
/// corners. With `closed`, the path is a loop (its last point may or may not repeat the first);
/// the result ends where it starts and is G1 across that seam unless the seam is a corner.
///
/// Non-finite points are ignored. A NaN tolerance means [`DEFAULT_TOLERANCE_PX`], one below
/// [`MIN_TOLERANCE_PX`] is raised to it, and +∞ gives one segment per corner-free piece. No
/// point at all gives four copies of the origin; a single distinct point gives four copies of
/// it (a dot); two distinct points give a straight segment with handles at thirds (closed:
/// there and back).
pub fn fit_spline(points: &[Point], closed: bool, tolerance: f64) -> Vec<Point> {
    let tol = if tolerance.is_nan() {
        DEFAULT_TOLERANCE_PX
    } else {
        tolerance.max(MIN_TOLERANCE_PX)
    };
    let mut pts = clean_points(points);
    while closed && pts.len() >= 2 && (pts[0] - pts[pts.len() - 1]).hypot() <= DUPLICATE_EPS_PX {
        pts.pop();
    }
    let out = match pts.len() {
        0 => vec![Point::ZERO; 4],
        1 => vec![pts[0]; 4],
        2 if closed => {
            let mut v = line_segment(pts[0], pts[1]);
            v.extend_from_slice(&line_segment(pts[1], pts[0])[1..]);
            v
        }
        2 => line_segment(pts[0], pts[1]),
        _ if closed => fit_closed(&pts, tol),
        _ => fit_open(&pts, tol),
    };
    if is_valid_spline(&out) {
        out
    } else {
        // Only reachable with coordinates so large that the arithmetic overflows.
        let (a, b) = (pts.first().copied(), pts.last().copied());
        match (a, b) {
            (Some(a), Some(_)) if closed => vec![a; 4],
            (Some(a), Some(b)) => line_segment(a, b),
            _ => vec![Point::ZERO; 4],
        }
    }
}

/// Normalised cumulative arc length of a polyline: 0 at the first point, 1 at the last, one
/// value per point. Non-finite steps count as zero length; a polyline of zero length gets
/// evenly spaced values (a single point gets `[0.0]`, none gets `[]`).
pub fn polyline_arclen(points: &[Point]) -> Vec<f64> {
    let mut cum = Vec::with_capacity(points.len());
    let mut acc = 0.0;
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            let d = (*p - points[i - 1]).hypot();
            if d.is_finite() {
                acc += d;
            }
        }
        cum.push(acc);
    }
    let n = cum.len();
    if acc > 0.0 && acc.is_finite() {
        for c in &mut cum {
            *c /= acc;
        }
        if let Some(last) = cum.last_mut() {
            *last = 1.0;
        }
    } else if n > 1 {
        for (i, c) in cum.iter_mut().enumerate() {
            *c = i as f64 / (n - 1) as f64;
        }
    }
    cum
}

/// A straight cubic from `a` to `b` with handles at thirds.
fn line_segment(a: Point, b: Point) -> Vec<Point> {
    vec![a, a.lerp(b, 1.0 / 3.0), a.lerp(b, 2.0 / 3.0), b]
}

/// 3n+1 finite points, n ≥ 1.
fn is_valid_spline(p: &[Point]) -> bool {
    p.len() >= 4
        && (p.len() - 1).is_multiple_of(3)
        && p.iter().all(|q| q.x.is_finite() && q.y.is_finite())
}

/// Finite points with consecutive duplicates removed.
fn clean_points(points: &[Point]) -> Vec<Point> {
    let mut out: Vec<Point> = Vec::with_capacity(points.len());
    for &p in points {
        if !(p.x.is_finite() && p.y.is_finite()) {
            continue;
        }
        if let Some(&q) = out.last() {
            let d = (p - q).hypot();
            if d.is_nan() || d <= DUPLICATE_EPS_PX {
                continue;
            }
        }
        out.push(p);
    }
    out
}

/// Fits an open path (≥ 3 distinct points): cut at corners, smooth and fit each piece.
fn fit_open(pts: &[Point], tol: f64) -> Vec<Point> {
    let corners: Vec<usize> = detect_corners(pts, false)
        .into_iter()
        .map(|c| c.0)
        .filter(|&c| c > 0 && c + 1 < pts.len())
        .collect();
    let pts = &snap_corners(pts, &corners, false);
    let mut cuts = Vec::with_capacity(corners.len() + 2);
    cuts.push(0);
    cuts.extend(corners);
    cuts.push(pts.len() - 1);
    let mut out = Vec::new();
    for w in cuts.windows(2) {
        let piece = smooth_open(&pts[w[0]..=w[1]]);
        append_spans(&mut out, &fit_piece_open(&piece, tol));
    }
    out
}

/// Fits a closed path (≥ 3 distinct points, no repeated last point).
fn fit_closed(pts: &[Point], tol: f64) -> Vec<Point> {
    let n = pts.len();
    let corners = detect_corners(pts, true);
    let mut out = Vec::new();
    if corners.is_empty() {
        // A smooth loop: smooth cyclically, seam at the first point with a shared tangent,
        // and a second joint half way round so no single span starts and ends at one point.
        let mut ring = smooth_cyclic(pts);
        ring.push(ring[0]);
        let cum = cumulative(&ring);
        let total = cum[n];
        let mid = cum.partition_point(|&c| c < total / 2.0).clamp(1, n - 1);
        let t0 = center_tangent(&ring, 0, true);
        let tm = center_tangent(&ring, mid, true);
        let joints = [
            Joint::fixed(0, t0),
            Joint::fixed(mid, tm),
            Joint::fixed(n, t0),
        ];
        let spans = fit_piece(&ring, true, &joints, tol);
        append_spans(&mut out, &spans);
    } else {
        // Start the loop at the sharpest corner, then fit corner to corner like an open path.
        let start = corners
            .iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(0, |c| c.0);
        let idx: Vec<usize> = corners.iter().map(|c| c.0).collect();
        let pts = &snap_corners(pts, &idx, true);
        let mut ring: Vec<Point> = pts[start..].iter().chain(&pts[..start]).copied().collect();
        ring.push(ring[0]);
        let mut cuts: Vec<usize> = corners.iter().map(|c| (c.0 + n - start) % n).collect();
        cuts.sort_unstable();
        cuts.dedup();
        cuts.push(n);
        for w in cuts.windows(2) {
            let piece = smooth_open(&ring[w[0]..=w[1]]);
            append_spans(&mut out, &fit_piece_open(&piece, tol));
        }
    }
    if let Some(&f) = out.first() {
        let last = out.len() - 1;
        out[last] = f;
    }
    out
}

/// Appends the control points of `spans` to `out`, sharing the joint with what is there.
fn append_spans(out: &mut Vec<Point>, spans: &[Span]) {
    for s in spans {
        if out.is_empty() {
            out.push(s.bez.p0);
        }
        out.extend([s.bez.p1, s.bez.p2, s.bez.p3]);
    }
}

/// Cumulative arc length along a polyline (same length as the input, starting at 0).
fn cumulative(p: &[Point]) -> Vec<f64> {
    let mut cum = Vec::with_capacity(p.len());
    let mut acc = 0.0;
    for (i, q) in p.iter().enumerate() {
        if i > 0 {
            acc += (*q - p[i - 1]).hypot();
        }
        cum.push(acc);
    }
    cum
}

#[cfg(test)]
mod tests {
    use super::test_support::*;
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn quarter_circle_fits_in_few_segments() {
        let (cx, cy, r) = (40.0, 40.0, 30.0);
        let pts = digitise(
            |s| {
                let a = s * PI / 2.0;
                Point::new(cx + r * a.cos(), cy + r * a.sin())
            },
            20_000,
        );
        let cp = fit_spline(&pts, false, 0.7);
        assert_valid(&cp);
        let n = (cp.len() - 1) / 3;
        assert!(n <= 3, "{n} segments");
        let e = max_curve_dist(&cp, |p| ((p - Point::new(cx, cy)).hypot() - r).abs());
        assert!(e <= 0.7, "{e} px from the circle");
        let e = max_point_dist(&cp, &smoothed(&pts));
        assert!(e <= 0.7 + 1e-9, "{e} px from the points");
        assert_g1_except(&cp, &[]);
    }

    #[test]
    fn staircase_line_is_one_segment() {
        let (a, b) = (Point::new(2.5, 3.5), Point::new(60.5, 20.5));
        let pts = digitise(|s| a.lerp(b, s), 20_000);
        let cp = fit_spline(&pts, false, 0.5);
        assert_valid(&cp);
        assert_eq!(cp.len(), 4, "{cp:?}");
        let dir = (b - a).normalize();
        let e = max_curve_dist(&cp, |p| (p - a).cross(dir).abs());
        assert!(e <= 0.5, "{e} px from the line");
    }

    #[test]
    fn l_shape_keeps_its_corner() {
        let mut pts: Vec<Point> = (0..=20).map(|x| Point::new(x as f64 + 0.5, 0.5)).collect();
        pts.extend((1..=20).map(|y| Point::new(20.5, y as f64 + 0.5)));
        let corner = Point::new(20.5, 0.5);
        let cp = fit_spline(&pts, false, 0.5);
        assert_valid(&cp);
        let j = (3..cp.len() - 1)
            .step_by(3)
            .min_by(|&x, &y| {
                (cp[x] - corner)
                    .hypot()
                    .total_cmp(&(cp[y] - corner).hypot())
            })
            .expect("no interior joint");
        assert!((cp[j] - corner).hypot() <= 1.5, "joint at {:?}", cp[j]);
        let a = angle_deg(cp[j] - cp[j - 1], cp[j + 1] - cp[j]);
        assert!(a > 60.0, "tangents differ by {a}°");
        assert!(max_point_dist(&cp, &pts) <= 0.5 + 1e-9);
        assert_g1_except(&cp, &[j]);
    }

    #[test]
    fn closed_circle_is_closed_and_g1() {
        let (cx, cy, r) = (50.0, 50.0, 30.0);
        let mut pts = digitise_loop(
            |s| {
                let a = s * 2.0 * PI;
                Point::new(cx + r * a.cos(), cy + r * a.sin())
            },
            40_000,
        );
        if pts.first() != pts.last() {
            pts.push(pts[0]);
        }
        let cp = fit_spline(&pts, true, 0.7);
        assert_valid(&cp);
        assert_eq!(cp[0], cp[cp.len() - 1]);
        let e = max_curve_dist(&cp, |p| ((p - Point::new(cx, cy)).hypot() - r).abs());
        assert!(e <= 0.7, "{e} px from the circle");
        let m = cp.len();
        let seam = angle_deg(cp[0] - cp[m - 2], cp[1] - cp[0]);
        assert!(seam < 1e-6, "seam bends by {seam}°");
        assert_g1_except(&cp, &[]);
        // The same loop without the repeated last point gives the same kind of result.
        let cp2 = fit_spline(&pts[..pts.len() - 1], true, 0.7);
        assert_valid(&cp2);
        assert_eq!(cp2[0], cp2[cp2.len() - 1]);
    }

    #[test]
    fn closed_square_starts_at_a_corner() {
        let mut pts = Vec::new();
        for x in 0..20 {
            pts.push(Point::new(x as f64 + 0.5, 0.5));
        }
        for y in 0..20 {
            pts.push(Point::new(20.5, y as f64 + 0.5));
        }
        for x in (1..=20).rev() {
            pts.push(Point::new(x as f64 + 0.5, 20.5));
        }
        for y in (1..=20).rev() {
            pts.push(Point::new(0.5, y as f64 + 0.5));
        }
        // Start mid-side so the seam is not a corner.
        pts.rotate_left(10);
        pts.push(pts[0]);
        let cp = fit_spline(&pts, true, 0.5);
        assert_valid(&cp);
        assert_eq!(cp[0], cp[cp.len() - 1]);
        assert_eq!((cp.len() - 1) / 3, 4, "{cp:?}");
        for &c in &[(0.5, 0.5), (20.5, 0.5), (20.5, 20.5), (0.5, 20.5)] {
            let c = Point::new(c.0, c.1);
            assert!(cp.iter().step_by(3).any(|&p| (p - c).hypot() < 1e-9));
        }
    }

    #[test]
    fn two_turn_spiral_fits_within_tolerance() {
        let c = Point::new(60.0, 60.0);
        let spiral = |s: f64| {
            let a = s * 4.0 * PI;
            let r = 10.0 + 35.0 * s;
            Point::new(c.x + r * a.cos(), c.y + r * a.sin())
        };
        let pts = digitise(spiral, 100_000);
        let tol = 0.7;
        let cp = fit_spline(&pts, false, tol);
        assert_valid(&cp);
        let e = max_point_dist(&cp, &smoothed(&pts));
        assert!(e <= tol + 1e-9, "{e} px from the smoothed points");
        // Distance to the true spiral, by dense sampling of it.
        let truth: Vec<Point> = (0..=20_000).map(|k| spiral(k as f64 / 20_000.0)).collect();
        let e = max_curve_dist(&cp, |p| {
            truth
                .iter()
                .map(|q| (p - *q).hypot())
                .fold(f64::INFINITY, f64::min)
        });
        // The contract is the distance to the smoothed points; the smoothed points themselves
        // are up to about 0.6 px from the true spiral where it is tight (radius 10 px), so the
        // spline may be a little farther than `tol` from the truth there.
        assert!(e <= tol + 0.3, "{e} px from the spiral");
        assert_g1_except(&cp, &[]);
        let n = (cp.len() - 1) / 3;
        assert!(n <= 16, "{n} segments");
    }

    #[test]
    fn degenerate_inputs_give_valid_splines() {
        let p = Point::new(3.0, 4.0);
        let q = Point::new(9.0, 4.0);
        let nan = Point::new(f64::NAN, 1.0);
        for closed in [false, true] {
            for tol in [0.5, 0.0, -1.0, f64::NAN, f64::INFINITY] {
                for input in [
                    vec![],
                    vec![p],
                    vec![p, q],
                    vec![p; 7],
                    vec![nan, nan],
                    vec![p, nan, p, q, q, nan],
                    vec![p, q, p],
                    vec![p, q, p, q, p],
                ] {
                    let cp = fit_spline(&input, closed, tol);
                    assert_valid(&cp);
                    if closed {
                        assert_eq!(cp[0], cp[cp.len() - 1]);
                    }
                }
            }
        }
        assert_eq!(fit_spline(&[], false, 1.0), vec![Point::ZERO; 4]);
        assert_eq!(fit_spline(&[p], false, 1.0), vec![p; 4]);
        assert_eq!(fit_spline(&[p, p, p], false, 1.0), vec![p; 4]);
        let line = fit_spline(&[p, q], false, 1.0);
        assert_eq!(line.len(), 4);
        assert!((line[1] - Point::new(5.0, 4.0)).hypot() < 1e-12);
        assert!((line[2] - Point::new(7.0, 4.0)).hypot() < 1e-12);
        // Huge and tiny coordinates.
        let big = [
            Point::new(1e300, 0.0),
            Point::new(-1e300, 1e300),
            Point::new(0.0, 1.0),
        ];
        assert_valid(&fit_spline(&big, false, 1.0));
        assert_valid(&fit_spline(&big, true, 1.0));
        let tiny = [
            Point::new(0.0, 0.0),
            Point::new(1e-7, 0.0),
            Point::new(2e-7, 1e-7),
        ];
        assert_valid(&fit_spline(&tiny, false, 1.0));
    }

    #[test]
    fn infinite_tolerance_gives_one_segment_per_piece() {
        let pts: Vec<Point> = (0..40)
            .map(|i| Point::new(i as f64, 0.01 * (i as f64 - 20.0).powi(2)))
            .collect();
        assert_eq!(fit_spline(&pts, false, f64::INFINITY).len(), 4);
    }

    #[test]
    fn bevelled_l_keeps_its_corner() {
        // A thinning usually cuts the corner pixel: the path runs diagonally across it.
        let mut pts: Vec<Point> = (0..=18).map(|x| Point::new(x as f64 + 0.5, 0.5)).collect();
        pts.push(Point::new(19.5, 1.5));
        pts.extend((2..=20).map(|y| Point::new(20.5, y as f64 + 0.5)));
        let corner = Point::new(20.5, 0.5);
        let cp = fit_spline(&pts, false, 0.5);
        assert_valid(&cp);
        let j = (3..cp.len() - 1)
            .step_by(3)
            .find(|&j| (cp[j] - corner).hypot() <= 1.5)
            .expect("no joint at the corner");
        // The joint is where the legs meet, not on the diagonal pixel.
        assert!((cp[j] - corner).hypot() < 0.1, "joint at {:?}", cp[j]);
        assert!(angle_deg(cp[j] - cp[j - 1], cp[j + 1] - cp[j]) > 60.0);
    }

    #[test]
    fn polyline_arclen_is_normalised() {
        let pts = [
            Point::new(0.0, 0.0),
            Point::new(3.0, 4.0),
            Point::new(3.0, 9.0),
        ];
        assert_eq!(polyline_arclen(&pts), vec![0.0, 0.5, 1.0]);
        assert!(polyline_arclen(&[]).is_empty());
        assert_eq!(polyline_arclen(&[Point::ZERO]), vec![0.0]);
        assert_eq!(polyline_arclen(&[Point::ZERO; 3]), vec![0.0, 0.5, 1.0]);
        let v = polyline_arclen(&[Point::ZERO, Point::new(f64::NAN, 0.0), Point::new(1.0, 0.0)]);
        assert!(v.iter().all(|x| x.is_finite()));
    }
}
