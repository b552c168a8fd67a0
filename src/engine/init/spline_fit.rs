//! Curve fitting for stroke initialisation: an ordered skeleton path (pixel centres, 1 px
//! spacing, staircase-noisy) becomes a cubic Bézier spline, and per-point half-width samples
//! become the half-width polynomial of [`crate::engine::stroke::Stroke::width`].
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
//! from the polyline (the point-to-curve distance alone cannot see loops). [`fit_width`] is a
//! robust (Huber, then Tukey bisquare) least-squares polynomial of half-width over normalised
//! arc length, with the median as its constant; [`polyline_arclen`] gives the abscissae.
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

use kurbo::{CubicBez, ParamCurve, ParamCurveDeriv, ParamCurveNearest, Point, Vec2};

/// Turning angle (degrees) from which a point of the path may be a corner. It is measured on
/// the smoothed path, where a turn reads a few degrees less than on the raw pixels (45° here is
/// about 50° on the staircase).
pub const CORNER_ANGLE_DEG: f64 = 45.0;

/// Arc length (px) behind and ahead of a point over which its turning angle is measured.
pub const CORNER_WINDOW_PX: f64 = 3.0;

/// Least part (degrees) of the turning angle that must be concentrated at a corner point
/// itself rather than spread along the curve (see `corner_strength`).
pub const CORNER_CONCENTRATION_DEG: f64 = 25.0;

/// The legs of a corner, for locating it (see `snap_corners`), are the points between these
/// arc lengths (px) from it.
const CORNER_LEG_SKIP_PX: f64 = 1.5;
const CORNER_LEG_PX: f64 = 8.0;

/// A corner moves to where its legs meet when that is at most this far (px) away.
pub const CORNER_SNAP_PX: f64 = 2.0;

/// Within a run of corner candidates, points whose angle is this close (degrees) to the run's
/// largest angle count as equally sharp; the corner is the middle one of them.
const CORNER_PLATEAU_DEG: f64 = 2.0;

/// Passes of the (1, 2, 1)/4 binomial filter applied along each piece before fitting (two
/// passes are the (1, 4, 6, 4, 1)/16 filter, a Gaussian of σ = 1 px).
pub const SMOOTHING_PASSES: usize = 2;

/// Arc length (px) on each side of a point used to estimate the tangent there.
pub const TANGENT_WINDOW_PX: f64 = 3.0;

/// Smallest tolerance (px) honoured; smaller (or negative) requests are raised to it.
pub const MIN_TOLERANCE_PX: f64 = 0.05;

/// Tolerance (px) used when the requested one is NaN.
pub const DEFAULT_TOLERANCE_PX: f64 = 1.0;

/// Points closer than this (px) to their predecessor are duplicates and dropped.
const DUPLICATE_EPS_PX: f64 = 1e-9;

/// Newton reparametrisation is tried when the first error is below this many tolerances
/// (Schneider's "iteration error"; beyond it, splitting is the better use of time).
const REPARAM_RANGE: f64 = 4.0;

/// Most Newton reparametrisation rounds per fit.
const MAX_REPARAM_ITERATIONS: usize = 12;

/// Samples per cubic for the check that it stays near the polyline.
const STRAY_SAMPLES: usize = 16;

/// A cubic may be at most this many tolerances away from the polyline it fits.
pub const STRAY_FACTOR: f64 = 1.5;

/// Longest handle accepted from the least-squares solve, as a fraction of the span's arc length.
const MAX_HANDLE_FACTOR: f64 = 1.0;

/// Half-width (px) returned by [`fit_width`] when it has no finite sample.
pub const FALLBACK_HALF_WIDTH_PX: f64 = 0.5;

/// [`fit_width`] returns the median when (q90 − q10) / median of the samples is below this.
pub const WIDTH_CONSTANT_SPREAD: f64 = 0.25;

/// [`fit_width`] takes the lowest degree whose trimmed RMS residual is within this many px of
/// the best residual over all degrees up to the maximum.
pub const WIDTH_FIT_TOLERANCE_PX: f64 = 0.1;

/// Highest polynomial degree [`fit_width`] will fit, whatever is asked.
pub const MAX_WIDTH_DEGREE: usize = 8;

/// Fraction of the largest residuals ignored by the width-fit quality measure.
const WIDTH_TRIM_FRACTION: f64 = 0.1;

/// Floor (px) on the robust residual scale of the width fit.
const WIDTH_SCALE_FLOOR_PX: f64 = 0.05;

/// Huber IRLS rounds, then Tukey bisquare rounds, of the width fit.
const HUBER_ITERATIONS: usize = 10;
const BISQUARE_ITERATIONS: usize = 4;

/// Huber and Tukey bisquare tuning constants (in robust standard deviations).
const HUBER_K: f64 = 1.345;
const BISQUARE_C: f64 = 4.685;

/// Fits a cubic Bézier spline to an ordered path of points.
///
/// Returns 3n+1 control points (n ≥ 1): segment `i` is `points[3i..=3i+3]`. Every smoothed
/// input point lies within `tolerance` px of the spline (see the module doc for the
/// smoothing and the few cases that fall back to something simpler). Joints are G1 except at
/// corners. With `closed`, the path is a loop (its last point may or may not repeat the first);
/// the result ends where it starts and is G1 across that seam unless the seam is a corner.
///
/// Non-finite points are ignored. A NaN tolerance means [`DEFAULT_TOLERANCE_PX`], one below
/// [`MIN_TOLERANCE_PX`] is raised to it, and +∞ gives one segment per corner-free piece. No point at
/// all gives four copies of the origin; a single distinct point gives four copies of it (a
/// dot); two distinct points give a straight segment with handles at thirds (closed: there and
/// back).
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

/// Least-squares polynomial `Σ a_k T^k` of half-width over normalised arc length.
///
/// `arclen_t[i]` (normally from [`polyline_arclen`]) and `half_widths[i]` are one sample; pairs
/// with a non-finite member are skipped and the longer slice is cut to the shorter. Returns the
/// median (degree 0) when `max_degree` is 0 or the samples are nearly constant (relative spread
/// below [`WIDTH_CONSTANT_SPREAD`]); otherwise the lowest degree ≤ `max_degree` (and ≤
/// [`MAX_WIDTH_DEGREE`], and below the number of distinct abscissae) whose trimmed RMS
/// residual is within [`WIDTH_FIT_TOLERANCE_PX`] of the best degree's, fitted robustly (Huber
/// then Tukey bisquare reweighting) so that a few outliers, such as junction blobs at the ends,
/// do not bend it. Never empty, always finite; [`FALLBACK_HALF_WIDTH_PX`] without samples.
pub fn fit_width(arclen_t: &[f64], half_widths: &[f64], max_degree: usize) -> Vec<f64> {
    let (ts, ws): (Vec<f64>, Vec<f64>) = arclen_t
        .iter()
        .zip(half_widths)
        .filter(|(t, w)| t.is_finite() && w.is_finite())
        .map(|(&t, &w)| (t, w))
        .unzip();
    if ws.is_empty() {
        return vec![FALLBACK_HALF_WIDTH_PX];
    }
    let med = median(&ws);
    if !med.is_finite() {
        return vec![FALLBACK_HALF_WIDTH_PX];
    }
    if max_degree == 0 {
        return vec![med];
    }
    let spread = quantile(&ws, 0.9) - quantile(&ws, 0.1);
    if spread / med.abs().max(WIDTH_SCALE_FLOOR_PX) < WIDTH_CONSTANT_SPREAD {
        return vec![med];
    }
    let max_deg = max_degree
        .min(MAX_WIDTH_DEGREE)
        .min(distinct_count(&ts).saturating_sub(1));
    let mut fits: Vec<(Vec<f64>, f64)> = vec![(vec![med], trimmed_rms(&ts, &ws, &[med]))];
    for deg in 1..=max_deg {
        match robust_poly_fit(&ts, &ws, deg) {
            Some(c) => {
                let q = trimmed_rms(&ts, &ws, &c);
                if q.is_finite() {
                    fits.push((c, q));
                }
            }
            None => break,
        }
    }
    let best = fits.iter().map(|f| f.1).fold(f64::INFINITY, f64::min);
    fits.into_iter()
        .find(|f| f.1 <= best + WIDTH_FIT_TOLERANCE_PX)
        .map(|f| f.0)
        .unwrap_or_else(|| vec![med])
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

// ---------------------------------------------------------------------------------------------
// Spline fitting.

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

/// Index reached by walking from `i` (forwards or backwards) until at least `dist` of arc
/// length is covered; `None` if an open path ends first or a closed one wraps half way.
fn walk(p: &[Point], i: usize, closed: bool, forward: bool, dist: f64) -> Option<usize> {
    let n = p.len();
    let mut j = i;
    let mut acc = 0.0;
    for _ in 0..n {
        let next = if forward {
            if j + 1 < n {
                j + 1
            } else if closed {
                0
            } else {
                return None;
            }
        } else if j > 0 {
            j - 1
        } else if closed {
            n - 1
        } else {
            return None;
        };
        acc += (p[next] - p[j]).hypot();
        j = next;
        if j == i {
            return None;
        }
        if acc >= dist {
            return Some(j);
        }
    }
    None
}

/// Turning angle (radians, 0..π) at point `i` between the chord from the point `window` px
/// of arc length behind and the chord to the point as far ahead; `None` where a window does
/// not fit (near the ends of an open path, or on a loop shorter than two windows).
pub(crate) fn chord_turn(p: &[Point], i: usize, closed: bool, window: f64) -> Option<f64> {
    let b = walk(p, i, closed, false, window)?;
    let f = walk(p, i, closed, true, window)?;
    if b == f {
        return None;
    }
    let u = p[i] - p[b];
    let v = p[f] - p[i];
    let a = u.cross(v).abs().atan2(u.dot(v));
    a.is_finite().then_some(a)
}

/// Corner strength (radians) of point `i`: its turning angle over [`CORNER_WINDOW_PX`] when
/// that is at least [`CORNER_ANGLE_DEG`] and concentrated at the point, else 0.
///
/// Concentration: a smooth curve turns twice as much over twice the window, a corner between
/// straight legs about as much, so `2 a(W) - a(2W)` estimates the part of the turning that
/// happens at the point itself; it must reach [`CORNER_CONCENTRATION_DEG`]. This keeps small
/// loops (radius down to about 6 px, where `a(W)` alone exceeds the threshold through pixel
/// noise) smooth. When the doubled window does not fit, `a(W)` alone decides.
fn corner_strength(p: &[Point], i: usize, closed: bool) -> f64 {
    let Some(a1) = chord_turn(p, i, closed, CORNER_WINDOW_PX) else {
        return 0.0;
    };
    let a2 = chord_turn(p, i, closed, 2.0 * CORNER_WINDOW_PX).unwrap_or(a1);
    if a1 >= CORNER_ANGLE_DEG.to_radians() && 2.0 * a1 - a2 >= CORNER_CONCENTRATION_DEG.to_radians()
    {
        a1
    } else {
        0.0
    }
}

/// Corners as (index, strength), by increasing index: one per run of points of the smoothed
/// path with a non-zero [`corner_strength`], at the middle of the run's sharpest plateau.
fn detect_corners(p: &[Point], closed: bool) -> Vec<(usize, f64)> {
    let n = p.len();
    if n < 3 {
        return Vec::new();
    }
    // Measured on the smoothed path: one-pixel jags (the tip pixel of a digital circle, say)
    // turn sharply but are noise.
    let q = if closed {
        smooth_cyclic(p)
    } else {
        smooth_open(p)
    };
    let angles: Vec<f64> = (0..n).map(|i| corner_strength(&q, i, closed)).collect();
    let cand: Vec<bool> = angles.iter().map(|&a| a > 0.0).collect();
    let pick = |run: &[usize]| -> (usize, f64) {
        let max = run.iter().map(|&i| angles[i]).fold(f64::MIN, f64::max);
        let near: Vec<usize> = run
            .iter()
            .copied()
            .filter(|&i| angles[i] >= max - CORNER_PLATEAU_DEG.to_radians())
            .collect();
        let i = near[near.len() / 2];
        (i, angles[i])
    };
    let Some(start) = (0..n).find(|&i| !cand[i]) else {
        // Every point turns sharply (a tiny closed loop): keep the single sharpest one.
        let all: Vec<usize> = (0..n).collect();
        return vec![pick(&all)];
    };
    let start = if closed { start } else { 0 };
    let mut corners = Vec::new();
    let mut run = Vec::new();
    for k in 0..n {
        let i = (start + k) % n;
        if cand[i] {
            run.push(i);
        } else if !run.is_empty() {
            corners.push(pick(&run));
            run.clear();
        }
    }
    if !run.is_empty() {
        corners.push(pick(&run));
    }
    corners.sort_unstable_by_key(|c| c.0);
    corners.dedup_by_key(|c| c.0);
    corners
}

/// Least-squares line (centroid, unit direction) through the points of one leg of corner
/// `c`: those between [`CORNER_LEG_SKIP_PX`] and [`CORNER_LEG_PX`] of arc length away on one
/// side, stopping at the path's end or at another corner. `None` with fewer than two points.
fn leg_line(
    p: &[Point],
    c: usize,
    corners: &[usize],
    closed: bool,
    forward: bool,
) -> Option<(Point, Vec2)> {
    let n = p.len();
    let mut leg = Vec::new();
    let (mut j, mut acc) = (c, 0.0);
    for _ in 0..n {
        let next = if forward {
            if j + 1 < n {
                j + 1
            } else if closed {
                0
            } else {
                break;
            }
        } else if j > 0 {
            j - 1
        } else if closed {
            n - 1
        } else {
            break;
        };
        acc += (p[next] - p[j]).hypot();
        j = next;
        if j == c || acc > CORNER_LEG_PX {
            break;
        }
        if acc >= CORNER_LEG_SKIP_PX {
            leg.push(p[j]);
        }
        if corners.contains(&j) {
            break;
        }
    }
    if leg.len() < 2 {
        return None;
    }
    let k = leg.len() as f64;
    let cx = leg.iter().map(|q| q.x).sum::<f64>() / k;
    let cy = leg.iter().map(|q| q.y).sum::<f64>() / k;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for q in &leg {
        let (dx, dy) = (q.x - cx, q.y - cy);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    let a = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let dir = Vec2::new(a.cos(), a.sin());
    (a.is_finite() && cx.is_finite() && cy.is_finite()).then_some((Point::new(cx, cy), dir))
}

/// Copy of `p` with each corner moved to the intersection of the lines through its two legs
/// when that is within [`CORNER_SNAP_PX`]: a thinning cuts corners diagonally, and the joint
/// belongs where the legs meet.
fn snap_corners(p: &[Point], corners: &[usize], closed: bool) -> Vec<Point> {
    let mut out = p.to_vec();
    let min_sin = (0.5 * CORNER_ANGLE_DEG).to_radians().sin();
    for &c in corners {
        let (Some((c1, d1)), Some((c2, d2))) = (
            leg_line(p, c, corners, closed, false),
            leg_line(p, c, corners, closed, true),
        ) else {
            continue;
        };
        let den = d1.cross(d2);
        if den.abs() < min_sin {
            continue;
        }
        let s = (c2 - c1).cross(d2) / den;
        let x = c1 + d1 * s;
        if (x - p[c]).hypot() <= CORNER_SNAP_PX && x.x.is_finite() && x.y.is_finite() {
            out[c] = x;
        }
    }
    out
}

/// Binomial smoothing of an open piece with both ends pinned.
fn smooth_open(p: &[Point]) -> Vec<Point> {
    let mut s = p.to_vec();
    let n = s.len();
    if n < 3 {
        return s;
    }
    for _ in 0..SMOOTHING_PASSES {
        let prev = s.clone();
        for i in 1..n - 1 {
            s[i] = binomial(prev[i - 1], prev[i], prev[i + 1]);
        }
    }
    s
}

/// Binomial smoothing of a closed loop (no repeated last point).
fn smooth_cyclic(p: &[Point]) -> Vec<Point> {
    let mut s = p.to_vec();
    let n = s.len();
    if n < 3 {
        return s;
    }
    for _ in 0..SMOOTHING_PASSES {
        let prev = s.clone();
        for i in 0..n {
            s[i] = binomial(prev[(i + n - 1) % n], prev[i], prev[(i + 1) % n]);
        }
    }
    s
}

fn binomial(a: Point, b: Point, c: Point) -> Point {
    Point::new(
        0.25 * a.x + 0.5 * b.x + 0.25 * c.x,
        0.25 * a.y + 0.5 * b.y + 0.25 * c.y,
    )
}

/// Sum of `d[j] - d[i]` over the points within [`TANGENT_WINDOW_PX`] of arc length on one side
/// of `i`. With `cyclic`, `d` is a loop whose last point repeats the first.
fn window_sum(d: &[Point], i: usize, cyclic: bool, forward: bool) -> Vec2 {
    let m = if cyclic { d.len() - 1 } else { d.len() };
    if m < 2 {
        return Vec2::ZERO;
    }
    let i = if cyclic { i % m } else { i };
    let mut j = i;
    let mut acc = 0.0;
    let mut sum = Vec2::ZERO;
    for _ in 0..m - 1 {
        let next = if forward {
            if j + 1 < m {
                j + 1
            } else if cyclic {
                0
            } else {
                break;
            }
        } else if j > 0 {
            j - 1
        } else if cyclic {
            m - 1
        } else {
            break;
        };
        acc += (d[next] - d[j]).hypot();
        j = next;
        sum += d[j] - d[i];
        if acc >= TANGENT_WINDOW_PX {
            break;
        }
    }
    sum
}

/// Unit vector, or `fallback` when `v` is zero or not finite.
fn unit_or(v: Vec2, fallback: Vec2) -> Vec2 {
    let l = v.hypot();
    if l > 1e-12 && l.is_finite() {
        v / l
    } else {
        fallback
    }
}

/// Forward unit tangent at an interior point, from the points on both sides.
fn center_tangent(d: &[Point], i: usize, cyclic: bool) -> Vec2 {
    let v = window_sum(d, i, cyclic, true) - window_sum(d, i, cyclic, false);
    let n = d.len();
    let near = if i > 0 && i + 1 < n {
        d[i + 1] - d[i - 1]
    } else {
        d[n - 1] - d[0]
    };
    unit_or(v, unit_or(near, Vec2::new(1.0, 0.0)))
}

/// A joint of the piece being fitted: its index and forward unit tangent; `free` joints (open
/// ends and corners) let the least squares choose the handle direction too.
#[derive(Clone, Copy, Debug)]
struct Joint {
    idx: usize,
    dir: Vec2,
    free: bool,
}

impl Joint {
    fn fixed(idx: usize, dir: Vec2) -> Self {
        Joint {
            idx,
            dir,
            free: false,
        }
    }
    fn free(idx: usize, dir: Vec2) -> Self {
        Joint {
            idx,
            dir,
            free: true,
        }
    }
}

/// One fitted cubic between two joints of a piece.
#[derive(Clone, Copy, Debug)]
struct Span {
    a: Joint,
    b: Joint,
    bez: CubicBez,
}

/// Fits an open piece whose two ends are free (path ends or corners).
fn fit_piece_open(piece: &[Point], tol: f64) -> Vec<Span> {
    let n = piece.len();
    let fallback = unit_or(piece[n - 1] - piece[0], Vec2::new(1.0, 0.0));
    let t0 = unit_or(window_sum(piece, 0, false, true), fallback);
    let t1 = unit_or(-window_sum(piece, n - 1, false, false), fallback);
    fit_piece(
        piece,
        false,
        &[Joint::free(0, t0), Joint::free(n - 1, t1)],
        tol,
    )
}

/// Schneider's recursive fit of `d` between consecutive `joints`, then the merge pass.
fn fit_piece(d: &[Point], cyclic: bool, joints: &[Joint], tol: f64) -> Vec<Span> {
    let mut spans: Vec<Span> = Vec::new();
    // Explicit stack (leftmost span on top) instead of recursion: paths can be long.
    let mut stack: Vec<(Joint, Joint)> = joints.windows(2).rev().map(|w| (w[0], w[1])).collect();
    while let Some((a, b)) = stack.pop() {
        let fit = fit_span(&d[a.idx..=b.idx], a, b, tol);
        if fit.ok || b.idx - a.idx < 2 {
            spans.push(Span { a, b, bez: fit.bez });
        } else {
            let s = a.idx + fit.split.clamp(1, b.idx - a.idx - 1);
            let js = Joint::fixed(s, center_tangent(d, s, cyclic));
            stack.push((js, b));
            stack.push((a, js));
        }
    }
    // Merge neighbours that one cubic can cover.
    loop {
        let mut merged = false;
        let mut k = 0;
        while k + 1 < spans.len() {
            let (a, b) = (spans[k].a, spans[k + 1].b);
            let fit = fit_span(&d[a.idx..=b.idx], a, b, tol);
            if fit.ok {
                spans[k] = Span { a, b, bez: fit.bez };
                spans.remove(k + 1);
                merged = true;
            } else {
                k += 1;
            }
        }
        if !merged {
            break;
        }
    }
    spans
}

/// Result of fitting one cubic to a span.
struct SpanFit {
    bez: CubicBez,
    /// Within tolerance and near the polyline.
    ok: bool,
    /// Local index of the worst point, where to split otherwise (1 ≤ split ≤ len - 2).
    split: usize,
}

/// Fits one cubic to the points `d` (the span from joint `a` to joint `b`).
fn fit_span(d: &[Point], a: Joint, b: Joint, tol: f64) -> SpanFit {
    let n = d.len();
    if n == 2 {
        let bez = if a.free || b.free {
            let v = line_segment(d[0], d[1]);
            CubicBez::new(v[0], v[1], v[2], v[3])
        } else {
            let l = (d[1] - d[0]).hypot() / 3.0;
            CubicBez::new(d[0], d[0] + a.dir * l, d[1] - b.dir * l, d[1])
        };
        return SpanFit {
            bez,
            ok: true,
            split: 0,
        };
    }
    let mut u = chord_params(d);
    let mut bez = generate_bezier(d, &u, a, b);
    let (mut perr, mut pworst) = param_error(d, &bez, &u);
    if perr >= REPARAM_RANGE * tol {
        // Far off: split without spending reparametrisation or nearest-point searches on it.
        return SpanFit {
            bez,
            ok: false,
            split: pworst.clamp(1, n - 2),
        };
    }
    if perr > tol {
        let mut best = (perr, pworst, bez, u.clone());
        for _ in 0..MAX_REPARAM_ITERATIONS {
            reparametrize(d, &bez, &mut u);
            bez = generate_bezier(d, &u, a, b);
            (perr, pworst) = param_error(d, &bez, &u);
            if perr < best.0 {
                best = (perr, pworst, bez, u.clone());
            }
            if perr <= tol {
                break;
            }
        }
        (perr, pworst, bez, u) = best;
    }
    // The distance at a point's parameter bounds its distance to the curve from above, so the
    // exact nearest-point search is needed only when that bound is not good enough.
    let (err, worst) = if perr <= tol {
        (perr, pworst)
    } else {
        nearest_error(d, &bez, &u, tol)
    };
    let ok = err <= tol && !strays(d, &bez, STRAY_FACTOR * tol);
    let split = if err > tol { worst } else { n / 2 };
    SpanFit {
        bez,
        ok,
        split: split.clamp(1, n - 2),
    }
}

/// Chord-length parameters in [0, 1] (uniform when the points do not move).
fn chord_params(d: &[Point]) -> Vec<f64> {
    let cum = cumulative(d);
    let total = cum[cum.len() - 1];
    let n = d.len();
    if total > 0.0 && total.is_finite() {
        cum.iter().map(|c| c / total).collect()
    } else {
        (0..n).map(|i| i as f64 / (n - 1) as f64).collect()
    }
}

/// Least-squares cubic through `d[0]` and `d[last]` at parameters `u`: fixed joints solve for
/// the handle length along their tangent, free joints for the handle position.
fn generate_bezier(d: &[Point], u: &[f64], a: Joint, b: Joint) -> CubicBez {
    let n = d.len();
    let (p0, p3) = (d[0], d[n - 1]);
    let chord = (p3 - p0).hypot();
    let arc = cumulative(d)[n - 1];
    let scale = if chord > 1e-9 { chord } else { arc };
    let fallback = CubicBez::new(
        p0,
        p0 + a.dir * (scale / 3.0),
        p3 - b.dir * (scale / 3.0),
        p3,
    );
    let k = (if a.free { 2 } else { 1 }) + (if b.free { 2 } else { 1 });
    let mut m = [[0.0f64; 4]; 4];
    let mut r = [0.0f64; 4];
    for (p, &t) in d.iter().zip(u) {
        let mt = 1.0 - t;
        let (b0, b1, b2, b3) = (mt * mt * mt, 3.0 * t * mt * mt, 3.0 * t * t * mt, t * t * t);
        let mut c = [Vec2::ZERO; 4];
        let j = if a.free {
            c[0] = Vec2::new(b1, 0.0);
            c[1] = Vec2::new(0.0, b1);
            2
        } else {
            c[0] = a.dir * b1;
            1
        };
        if b.free {
            c[j] = Vec2::new(b2, 0.0);
            c[j + 1] = Vec2::new(0.0, b2);
        } else {
            c[j] = -b.dir * b2;
        }
        let rhs = p.to_vec2() - (p0.to_vec2() * (b0 + b1) + p3.to_vec2() * (b2 + b3));
        for i in 0..k {
            for l in 0..k {
                m[i][l] += c[i].dot(c[l]);
            }
            r[i] += c[i].dot(rhs);
        }
    }
    let Some(x) = solve_small(&mut m, &mut r, k) else {
        return fallback;
    };
    let max_len = MAX_HANDLE_FACTOR * arc;
    let min_len = 1e-6 * scale.max(1e-9);
    let (h1, j) = if a.free {
        (Vec2::new(x[0], x[1]), 2)
    } else {
        (a.dir * x[0], 1)
    };
    let h2 = if b.free {
        -Vec2::new(x[j], x[j + 1])
    } else {
        b.dir * x[j]
    };
    // Handles must point along the curve (h1 forwards, h2 backwards from p3: here h2 is the
    // forward-pointing vector p3 - p2) and not be absurdly long.
    let good = |h: Vec2, dir: Vec2| {
        let along = h.dot(dir);
        along > min_len && h.hypot() <= max_len && h.hypot().is_finite()
    };
    if !(good(h1, a.dir) && good(h2, b.dir)) {
        return fallback;
    }
    CubicBez::new(p0, p0 + h1, p3 - h2, p3)
}

/// Gaussian elimination with partial pivoting on the leading `k`×`k` block; `None` when
/// (numerically) singular.
fn solve_small(m: &mut [[f64; 4]; 4], r: &mut [f64; 4], k: usize) -> Option<[f64; 4]> {
    let scale = (0..k).map(|i| m[i][i].abs()).fold(0.0, f64::max);
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    for col in 0..k {
        let piv = (col..k).max_by(|&x, &y| m[x][col].abs().total_cmp(&m[y][col].abs()))?;
        if m[piv][col].abs() <= 1e-12 * scale {
            return None;
        }
        m.swap(col, piv);
        r.swap(col, piv);
        for row in col + 1..k {
            let f = m[row][col] / m[col][col];
            let (top, bottom) = m.split_at_mut(row);
            for (x, y) in bottom[0][col..k].iter_mut().zip(&top[col][col..k]) {
                *x -= f * y;
            }
            r[row] -= f * r[col];
        }
    }
    let mut x = [0.0; 4];
    for row in (0..k).rev() {
        let mut s = r[row];
        for c in row + 1..k {
            s -= m[row][c] * x[c];
        }
        x[row] = s / m[row][row];
    }
    x[..k].iter().all(|v| v.is_finite()).then_some(x)
}

/// Largest distance between a point and the curve at the point's parameter, and its index.
fn param_error(d: &[Point], bez: &CubicBez, u: &[f64]) -> (f64, usize) {
    let mut worst = (0.0, d.len() / 2);
    for (i, (p, &t)) in d.iter().zip(u).enumerate() {
        let e = (bez.eval(t) - *p).hypot();
        if e.is_nan() || e > worst.0 {
            worst = (if e.is_finite() { e } else { f64::INFINITY }, i);
        }
    }
    worst
}

/// One Newton step per point towards the parameter of its nearest curve point.
fn reparametrize(d: &[Point], bez: &CubicBez, u: &mut [f64]) {
    let d1 = bez.deriv();
    let d2 = d1.deriv();
    let n = u.len();
    for (i, (p, t)) in d.iter().zip(u.iter_mut()).enumerate() {
        if i == 0 || i + 1 == n {
            continue;
        }
        let diff = bez.eval(*t) - *p;
        let q1 = d1.eval(*t).to_vec2();
        let q2 = d2.eval(*t).to_vec2();
        let num = diff.dot(q1);
        let den = q1.hypot2() + diff.dot(q2);
        if den.abs() > 1e-12 {
            let nt = *t - num / den;
            if nt.is_finite() {
                *t = nt.clamp(0.0, 1.0);
            }
        }
    }
}

/// Largest distance from an interior point to the curve, and its index. Exact (kurbo's
/// nearest point) for the points whose distance at their parameter `u` exceeds `tol`; for the
/// others that distance, an upper bound already within `tol`, stands in.
fn nearest_error(d: &[Point], bez: &CubicBez, u: &[f64], tol: f64) -> (f64, usize) {
    let mut worst = (0.0, d.len() / 2);
    for (i, (p, &t)) in d.iter().zip(u).enumerate().take(d.len() - 1).skip(1) {
        let mut e = (bez.eval(t) - *p).hypot();
        if e.is_nan() || e > tol {
            e = bez.nearest(*p, 1e-9).distance_sq.sqrt();
        }
        if e.is_nan() || e > worst.0 {
            worst = (if e.is_finite() { e } else { f64::INFINITY }, i);
        }
    }
    worst
}

/// True when some sample of the curve is farther than `limit` from the polyline `d`.
fn strays(d: &[Point], bez: &CubicBez, limit: f64) -> bool {
    (0..STRAY_SAMPLES).any(|k| {
        let q = bez.eval((k as f64 + 0.5) / STRAY_SAMPLES as f64);
        let dist = d
            .windows(2)
            .map(|w| point_segment_distance(q, w[0], w[1]))
            .fold(f64::INFINITY, f64::min);
        dist.is_nan() || dist > limit
    })
}

fn point_segment_distance(q: Point, a: Point, b: Point) -> f64 {
    let ab = b - a;
    let l2 = ab.hypot2();
    let t = if l2 > 0.0 {
        ((q - a).dot(ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (q - (a + ab * t)).hypot()
}

// ---------------------------------------------------------------------------------------------
// Width fitting.

/// Median (mean of the two middle values for an even count). `xs` must be non-empty.
fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Linearly interpolated quantile `q ∈ [0, 1]`. `xs` must be non-empty.
fn quantile(xs: &[f64], q: f64) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let x = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let i = (x.floor() as usize).min(v.len() - 1);
    let j = (i + 1).min(v.len() - 1);
    v[i] + (x - i as f64) * (v[j] - v[i])
}

/// Number of distinct values.
fn distinct_count(xs: &[f64]) -> usize {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v.dedup();
    v.len()
}

fn poly(c: &[f64], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &a| acc * x + a)
}

/// RMS residual after dropping the largest [`WIDTH_TRIM_FRACTION`] of the residuals.
fn trimmed_rms(ts: &[f64], ws: &[f64], c: &[f64]) -> f64 {
    let mut r2: Vec<f64> = ts
        .iter()
        .zip(ws)
        .map(|(&t, &w)| (poly(c, t) - w).powi(2))
        .collect();
    r2.sort_by(f64::total_cmp);
    let keep = ((r2.len() as f64 * (1.0 - WIDTH_TRIM_FRACTION)).ceil() as usize).clamp(1, r2.len());
    (r2[..keep].iter().sum::<f64>() / keep as f64).sqrt()
}

/// Robust scale of residuals: 1.4826 × median absolute residual, floored.
fn robust_scale(res: &[f64]) -> f64 {
    let abs: Vec<f64> = res.iter().map(|r| r.abs()).collect();
    (1.4826 * median(&abs)).max(WIDTH_SCALE_FLOOR_PX)
}

/// Degree-`deg` polynomial by iteratively reweighted least squares: plain, then Huber, then
/// Tukey bisquare weights. `None` when the system is singular from the start.
fn robust_poly_fit(ts: &[f64], ws: &[f64], deg: usize) -> Option<Vec<f64>> {
    let mut weights = vec![1.0; ts.len()];
    let mut c = weighted_poly_fit(ts, ws, &weights, deg)?;
    for it in 0..HUBER_ITERATIONS + BISQUARE_ITERATIONS {
        let res: Vec<f64> = ts.iter().zip(ws).map(|(&t, &w)| w - poly(&c, t)).collect();
        let s = robust_scale(&res);
        for (wt, r) in weights.iter_mut().zip(&res) {
            *wt = if it < HUBER_ITERATIONS {
                let k = HUBER_K * s;
                if r.abs() <= k {
                    1.0
                } else {
                    k / r.abs()
                }
            } else {
                let u = r / (BISQUARE_C * s);
                if u.abs() < 1.0 {
                    (1.0 - u * u).powi(2)
                } else {
                    0.0
                }
            };
        }
        match weighted_poly_fit(ts, ws, &weights, deg) {
            Some(next) => c = next,
            None => break,
        }
    }
    Some(c)
}

/// Weighted least-squares polynomial by Householder QR of the Vandermonde matrix.
pub(crate) fn weighted_poly_fit(
    ts: &[f64],
    ws: &[f64],
    weights: &[f64],
    deg: usize,
) -> Option<Vec<f64>> {
    let m = ts.len();
    let n = deg + 1;
    if m < n {
        return None;
    }
    // Column-major matrix of sqrt(w) * t^k, right-hand side sqrt(w) * y.
    let mut a: Vec<Vec<f64>> = (0..n)
        .map(|k| {
            ts.iter()
                .zip(weights)
                .map(|(&t, &w)| w.sqrt() * t.powi(k as i32))
                .collect()
        })
        .collect();
    let mut b: Vec<f64> = ws
        .iter()
        .zip(weights)
        .map(|(&y, &w)| w.sqrt() * y)
        .collect();
    for k in 0..n {
        let norm = a[k][k..].iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm.is_nan() || norm <= 1e-300 {
            return None;
        }
        let alpha = if a[k][k] > 0.0 { -norm } else { norm };
        let mut v: Vec<f64> = a[k][k..].to_vec();
        v[0] -= alpha;
        let vn2: f64 = v.iter().map(|x| x * x).sum();
        if vn2 > 0.0 {
            for col in a.iter_mut().skip(k) {
                let s: f64 = v.iter().zip(&col[k..]).map(|(x, y)| x * y).sum();
                let f = 2.0 * s / vn2;
                for (cv, vv) in col[k..].iter_mut().zip(&v) {
                    *cv -= f * vv;
                }
            }
            let s: f64 = v.iter().zip(&b[k..]).map(|(x, y)| x * y).sum();
            let f = 2.0 * s / vn2;
            for (bv, vv) in b[k..].iter_mut().zip(&v) {
                *bv -= f * vv;
            }
        }
    }
    let rmax = (0..n).map(|k| a[k][k].abs()).fold(0.0, f64::max);
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let diag = a[row][row].abs();
        if diag.is_nan() || diag <= 1e-10 * rmax {
            return None;
        }
        let mut s = b[row];
        for col in row + 1..n {
            s -= a[col][row] * x[col];
        }
        x[row] = s / a[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// Pixel centres of the cells a dense sampling of `f` over [0, 1] passes through, as an
    /// 8-connected path without the 4-connected "elbow" pixels a thinning would remove.
    fn digitise(f: impl Fn(f64) -> Point, samples: usize) -> Vec<Point> {
        let mut cells: Vec<(i64, i64)> = Vec::new();
        for k in 0..=samples {
            let p = f(k as f64 / samples as f64);
            let c = (p.x.floor() as i64, p.y.floor() as i64);
            if cells.last() != Some(&c) {
                cells.push(c);
            }
        }
        let mut out: Vec<(i64, i64)> = Vec::new();
        for (i, &c) in cells.iter().enumerate() {
            if let (Some(&prev), Some(&next)) = (out.last(), cells.get(i + 1)) {
                let cheb = (prev.0 - next.0).abs().max((prev.1 - next.1).abs());
                if cheb <= 1 && prev != next {
                    continue;
                }
            }
            out.push(c);
        }
        out.into_iter()
            .map(|(x, y)| Point::new(x as f64 + 0.5, y as f64 + 0.5))
            .collect()
    }

    /// [`digitise`] for a closed curve (`f(0) == f(1)`): the loop without a repeated last
    /// point and without an elbow pixel at the seam.
    fn digitise_loop(f: impl Fn(f64) -> Point, samples: usize) -> Vec<Point> {
        let mut pts = digitise(f, samples);
        while pts.len() > 1 && pts.first() == pts.last() {
            pts.pop();
        }
        let cheb = |a: Point, b: Point| (a.x - b.x).abs().max((a.y - b.y).abs());
        while pts.len() > 3 && cheb(pts[pts.len() - 1], pts[1]) <= 1.0 {
            pts.remove(0);
        }
        while pts.len() > 3 && cheb(pts[pts.len() - 2], pts[0]) <= 1.0 {
            pts.pop();
        }
        pts
    }

    fn beziers(cp: &[Point]) -> Vec<CubicBez> {
        cp.chunks(3)
            .zip(cp.iter().skip(3).step_by(3))
            .map(|(c, &p3)| CubicBez::new(c[0], c[1], c[2], p3))
            .collect()
    }

    fn assert_valid(cp: &[Point]) {
        assert!(is_valid_spline(cp), "invalid spline: {cp:?}");
    }

    /// Largest value of `dist` over dense samples of the spline.
    fn max_curve_dist(cp: &[Point], dist: impl Fn(Point) -> f64) -> f64 {
        beziers(cp)
            .iter()
            .flat_map(|b| (0..=100).map(move |k| b.eval(k as f64 / 100.0)))
            .map(dist)
            .fold(0.0, f64::max)
    }

    /// Largest distance from a point to the spline.
    fn max_point_dist(cp: &[Point], pts: &[Point]) -> f64 {
        let bs = beziers(cp);
        pts.iter()
            .map(|&p| {
                bs.iter()
                    .map(|b| b.nearest(p, 1e-9).distance_sq.sqrt())
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max)
    }

    /// Angle (degrees) between two vectors.
    fn angle_deg(u: Vec2, v: Vec2) -> f64 {
        u.cross(v).abs().atan2(u.dot(v)).to_degrees()
    }

    /// Every interior joint is G1: the handles on both sides are collinear and opposite.
    fn assert_g1_except(cp: &[Point], except: &[usize]) {
        for j in (3..cp.len() - 1).step_by(3) {
            if except.contains(&j) {
                continue;
            }
            let a = angle_deg(cp[j] - cp[j - 1], cp[j + 1] - cp[j]);
            assert!(a < 1e-6, "joint {j} bends by {a}°");
        }
    }

    /// Smoothed points exactly as the fitter sees them (open path without corners).
    fn smoothed(pts: &[Point]) -> Vec<Point> {
        smooth_open(&clean_points(pts))
    }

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
    fn small_loops_stay_smooth() {
        for r in [5.0, 8.0, 15.0] {
            let c = Point::new(40.0, 40.0);
            let pts = digitise_loop(
                |s| {
                    let a = s * 2.0 * PI;
                    Point::new(c.x + r * a.cos(), c.y + r * a.sin())
                },
                20_000,
            );
            assert!(detect_corners(&pts, true).is_empty(), "r = {r}");
            let cp = fit_spline(&pts, true, 0.7);
            assert_valid(&cp);
            assert_eq!(cp[0], cp[cp.len() - 1]);
            let m = cp.len();
            assert!(angle_deg(cp[0] - cp[m - 2], cp[1] - cp[0]) < 1e-6);
            assert_g1_except(&cp, &[]);
            let e = max_curve_dist(&cp, |p| ((p - c).hypot() - r).abs());
            assert!(e <= 0.7, "r = {r}: {e} px from the circle");
        }
    }

    #[test]
    fn sharp_turns_are_corners_and_gentle_bends_are_not() {
        let apex = Point::new(50.0, 50.0);
        for (turn_deg, corner) in [(150.0f64, true), (120.0, true), (90.0, true), (20.0, false)] {
            let th = turn_deg.to_radians();
            let out = Vec2::new(th.cos(), th.sin());
            let pts = digitise(
                |s| {
                    if s < 0.5 {
                        apex - Vec2::new(30.0 * (1.0 - 2.0 * s), 0.0)
                    } else {
                        apex + out * (30.0 * (2.0 * s - 1.0))
                    }
                },
                20_000,
            );
            let found = detect_corners(&pts, false);
            assert_eq!(found.len(), usize::from(corner), "{turn_deg}°: {found:?}");
            for &(i, _) in &found {
                assert!((pts[i] - apex).hypot() < 2.0, "{turn_deg}°: {:?}", pts[i]);
            }
        }
    }

    /// Deterministic uniform noise in [-1, 1].
    fn noise(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn max_err(c: &[f64], f: impl Fn(f64) -> f64) -> f64 {
        (0..=100)
            .map(|k| k as f64 / 100.0)
            .map(|t| (poly(c, t) - f(t)).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn fit_width_recovers_a_constant() {
        let mut seed = 7;
        let n = 120;
        let t: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
        let mut w: Vec<f64> = (0..n).map(|_| 2.5 + 0.3 * noise(&mut seed)).collect();
        // Junction blobs at both ends.
        for i in [0, 1, 2, n - 3, n - 2, n - 1] {
            w[i] = 6.0;
        }
        let c = fit_width(&t, &w, 3);
        assert_eq!(c.len(), 1, "{c:?}");
        assert!(max_err(&c, |_| 2.5) <= 0.2, "{c:?}");
        // Thin strokes: the same absolute noise is a large relative spread.
        let w: Vec<f64> = (0..n).map(|_| 0.8 + 0.3 * noise(&mut seed)).collect();
        let c = fit_width(&t, &w, 3);
        assert!(max_err(&c, |_| 0.8) <= 0.2, "{c:?}");
    }

    #[test]
    fn fit_width_recovers_a_taper() {
        let mut seed = 11;
        let n = 150;
        let t: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
        let mut w: Vec<f64> = t
            .iter()
            .map(|&x| 1.0 + 3.0 * x + 0.3 * noise(&mut seed))
            .collect();
        for i in [0, 1, 2, n - 3, n - 2, n - 1] {
            w[i] += 3.0;
        }
        let c = fit_width(&t, &w, 4);
        assert!(c.len() >= 2, "{c:?}");
        assert!(max_err(&c, |x| 1.0 + 3.0 * x) <= 0.2, "{c:?}");
        // Exact samples give the exact line.
        let exact: Vec<f64> = t.iter().map(|&x| 1.0 + 3.0 * x).collect();
        let c = fit_width(&t, &exact, 4);
        assert_eq!(c.len(), 2, "{c:?}");
        assert!(max_err(&c, |x| 1.0 + 3.0 * x) <= 1e-9, "{c:?}");
    }

    #[test]
    fn fit_width_degenerate_inputs() {
        assert_eq!(fit_width(&[], &[], 3), vec![FALLBACK_HALF_WIDTH_PX]);
        assert_eq!(
            fit_width(&[f64::NAN], &[1.0], 3),
            vec![FALLBACK_HALF_WIDTH_PX]
        );
        assert_eq!(fit_width(&[0.0, 1.0, 0.5], &[1.0, 3.0, 2.0], 0), vec![2.0]);
        assert_eq!(fit_width(&[0.5, 0.5, 0.5], &[1.0, 3.0, 2.0], 4), vec![2.0]);
        for c in [
            fit_width(&[0.0, 1.0], &[1.0, 3.0, 9.0], 5),
            fit_width(&[0.0, 1.0, f64::INFINITY], &[1.0, 3.0, 2.0], 5),
            fit_width(&[0.0, 0.5, 1.0], &[1e300, -1e300, 1e300], 5),
            fit_width(&[0.0, 0.0, 1.0, 1.0], &[0.0, 0.0, 0.0, 0.0], 5),
        ] {
            assert!(!c.is_empty() && c.iter().all(|v| v.is_finite()), "{c:?}");
        }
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
