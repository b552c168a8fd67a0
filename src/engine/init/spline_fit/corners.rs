//! Corners of a skeleton path for the spline fit: the points where the spline gets a joint
//! without tangent continuity, and where exactly that joint sits.
//!
//! Owns the corner constants, [`chord_turn`] (the turning angle between the chords over a given
//! arc length behind and ahead of a point, which `super::super::width_split` uses too),
//! `detect_corners` and `snap_corners`.
//!
//! Algorithm. On the lightly smoothed path, a point is a candidate when its chords to the
//! points [`CORNER_WINDOW_PX`] of arc length behind and ahead turn by at least
//! [`CORNER_ANGLE_DEG`] and `2 a(W) - a(2W)`, the part of that turn concentrated at the point
//! itself, reaches [`CORNER_CONCENTRATION_DEG`] (a smooth curve turns twice as much over twice
//! the window, a corner between straight legs about as much). Each run of candidates gives one
//! corner, the middle of its sharpest plateau. Snapping then moves each corner to where the
//! least-squares lines through its two legs meet, when that is within [`CORNER_SNAP_PX`]: a
//! thinning cuts corners diagonally, and the joint belongs where the legs meet.
//!
//! Limits. Turns of less than about 90° whose corner pixel the thinning cut off spread over
//! too many pixels for the short window and read as bends; rounded corners of radius up to
//! about 3 px count as corners, loops of radius 4 px and up do not. A tiny closed loop on
//! which every point turns sharply keeps only its sharpest point as a corner.

use super::smooth::{smooth_cyclic, smooth_open};
use kurbo::{Point, Vec2};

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
pub(super) fn detect_corners(p: &[Point], closed: bool) -> Vec<(usize, f64)> {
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
pub(super) fn snap_corners(p: &[Point], corners: &[usize], closed: bool) -> Vec<Point> {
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

#[cfg(test)]
mod tests {
    use super::super::fit_spline;
    use super::super::test_support::*;
    use super::*;
    use std::f64::consts::PI;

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
}
