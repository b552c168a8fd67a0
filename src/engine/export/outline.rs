//! The filled outline of a variable-width stroke, as cubic Béziers (used by the SVG export).
//!
//! The outline of a stroke is its two offset curves `B(T) ± w(T) n(T)` (half-width `w`,
//! unit normal `n`, normalised arc length `T` mapped exactly as [`ArcLengthTable`] maps it),
//! closed by round caps (half circles of radius `w` at the ends). Where consecutive segments
//! meet at an angle the outer side gets a round join and the inner side passes through the
//! joint (as Skia's stroker does, so `nonzero` filling leaves no hole). Closed strokes give two
//! loops of opposite orientation.
//!
//! Algorithm: every curve (each side of each Bézier segment, caps, joins) is fitted by cubic
//! Hermite interpolation (end points and analytic derivatives in the curve's own parameter),
//! checked at interior samples against the exact point at the same parameter, and bisected
//! until the error is below the tolerance.
//!
//! Limits: the half-width is clamped at 0 where the polynomial goes negative. Where `w`
//! exceeds the radius of curvature the inner offset folds into a loop; `nonzero` filling
//! covers the stroke there but the outline is not the exact envelope. At an interior cusp
//! (`B' = 0` inside a segment) the offset jumps and the fit stops at its depth limit, so the
//! tolerance is not met at that point. The caps are centred half circles, not the exact
//! envelope of the swept discs when `w' ≠ 0` at the ends. At the seam of a closed stroke with
//! `w(0) ≠ w(1)` the outline steps (a line, or a spiral join at a corner). Strokes with
//! coordinates or widths beyond 1e15 px get no outline, and one outline has at most 20 000
//! pieces (reached only for absurd or non-finite input).
//!
//! [`ArcLengthTable`]: crate::engine::stroke::ArcLengthTable

use crate::engine::stroke::{poly_eval, ArcLengthTable, Stroke};
use kurbo::{BezPath, CubicBez, ParamCurve, ParamCurveDeriv, Point, Vec2};
use std::f64::consts::PI;

/// Tolerance (px) used by the SVG export: the outline is within this distance of the exact
/// offset curve at every checked sample, well inside the 0.1 px promised by `docs/format.md`.
pub const DEFAULT_TOLERANCE: f64 = 0.02;
/// Bisection depth limit per segment side.
const MAX_DEPTH: u32 = 18;
/// Interior samples checked per fitted piece.
const CHECK_SAMPLES: usize = 8;
/// Joints turning less than this (radians) get no round join.
const MIN_JOIN_ANGLE: f64 = 1e-7;
/// Most cubic pieces in one stroke's outline; past it pieces are accepted unchecked (this only
/// happens for absurd input: non-finite or astronomically large values).
const MAX_PIECES: usize = 20_000;
/// Strokes with coordinates or widths beyond this (px) get no outline.
const MAX_COORDINATE: f64 = 1e15;

/// Tolerance and the remaining piece budget of one outline.
struct Fit {
    tol: f64,
    budget: std::cell::Cell<usize>,
}

/// Builds the filled outline of `stroke` within `tolerance` px of the exact offset curves
/// (a non-positive or non-finite tolerance means [`DEFAULT_TOLERANCE`]). Returns an empty path
/// when the stroke has no width anywhere.
pub fn stroke_outline(stroke: &Stroke, tolerance: f64) -> BezPath {
    let tol = if tolerance.is_finite() && tolerance > 0.0 {
        tolerance
    } else {
        DEFAULT_TOLERANCE
    };
    // Far from the origin f64 cannot resolve the tolerance; keep bisection bounded.
    let scale = stroke
        .points
        .iter()
        .map(|p| p.x.abs().max(p.y.abs()))
        .chain(stroke.width.iter().map(|a| a.abs()))
        .fold(0.0, f64::max);
    if scale > MAX_COORDINATE {
        return BezPath::new();
    }
    let fit = Fit {
        tol: tol.max(scale * 1e-12),
        budget: std::cell::Cell::new(MAX_PIECES),
    };
    let segs: Vec<CubicBez> = stroke
        .points
        .windows(4)
        .step_by(3)
        .filter_map(|w| match *w {
            [a, b, c, d] => Some(CubicBez::new(a, b, c, d)),
            _ => None,
        })
        .collect();
    let off = Offsetter::new(stroke, &fit);
    let live: Vec<usize> = (0..segs.len())
        .filter(|&i| off.map.segment_length(i) > 0.0)
        .collect();
    let mut path = BezPath::new();
    let (Some(&first), Some(&last)) = (live.first(), live.last()) else {
        // No length: a disc of radius w(0) at the first point.
        let r = off.half_width(0.0).0;
        if let (Some(&c), true) = (stroke.points.first(), r > 0.0) {
            emit_chain(&mut path, spiral(c, r, r, 0.0, 2.0 * PI, &fit));
        }
        return path;
    };

    let mut left = Vec::new();
    let mut right = Vec::new();
    for (k, &i) in live.iter().enumerate() {
        if k > 0 {
            off.join(live[k - 1], i, &segs, &mut left, &mut right);
        }
        off.fit_segment(i, &segs[i], &mut left, &mut right);
    }
    if stroke.closed {
        off.join(last, first, &segs, &mut left, &mut right);
        emit_chain(&mut path, left);
        emit_chain(&mut path, right.into_iter().rev().map(reversed));
        return path;
    }
    let start = off.frame(&segs[first], 0.0);
    let end = off.frame(&segs[last], 1.0);
    let r_end = off.half_width(1.0).0;
    let r_start = off.half_width(0.0).0;
    let end_cap = spiral(end.point, r_end, r_end, angle(end.normal), -PI, &fit);
    let start_cap = spiral(
        start.point,
        r_start,
        r_start,
        angle(-start.normal),
        -PI,
        &fit,
    );
    emit_chain(
        &mut path,
        left.into_iter()
            .chain(end_cap)
            .chain(right.into_iter().rev().map(reversed))
            .chain(start_cap),
    );
    path
}

/// Appends the pieces as one closed subpath, bridging any gap between pieces with a line.
fn emit_chain(path: &mut BezPath, pieces: impl IntoIterator<Item = CubicBez>) {
    let mut cur: Option<Point> = None;
    for c in pieces {
        match cur {
            None => path.move_to(c.p0),
            Some(p) if (p - c.p0).hypot() > 1e-9 => path.line_to(c.p0),
            Some(_) => {}
        }
        path.curve_to(c.p1, c.p2, c.p3);
        cur = Some(c.p3);
    }
    if cur.is_some() {
        path.close_path();
    }
}

fn reversed(c: CubicBez) -> CubicBez {
    CubicBez::new(c.p3, c.p2, c.p1, c.p0)
}

fn angle(v: Vec2) -> f64 {
    v.y.atan2(v.x)
}

/// The straight line `a → b` as a cubic.
fn line_piece(a: Point, b: Point) -> CubicBez {
    let d = b - a;
    CubicBez::new(a, a + d / 3.0, a + d * (2.0 / 3.0), b)
}

/// Cubic pieces of the spiral around `c` from angle `start`, sweeping `sweep`, whose radius
/// goes linearly from `r0` to `r1` (a circular arc when they are equal). Empty for radius 0.
fn spiral(c: Point, r0: f64, r1: f64, start: f64, sweep: f64, fit: &Fit) -> Vec<CubicBez> {
    let mut out = Vec::new();
    let has_radius = r0 > 0.0 || r1 > 0.0;
    if !has_radius || !sweep.is_finite() {
        return out;
    }
    let dr = r1 - r0;
    let f = |u: f64| {
        let (sn, cs) = (start + sweep * u).sin_cos();
        let r = r0 + dr * u;
        (
            c + Vec2::new(r * cs, r * sn),
            Vec2::new(dr * cs - r * sweep * sn, dr * sn + r * sweep * cs),
        )
    };
    // Quarter turns at most per starting piece.
    let n = ((sweep.abs() / (0.5 * PI)).ceil() as usize).clamp(1, 8);
    for k in 0..n {
        let (u0, u1) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
        fit_hermite(&f, (u0, f(u0)), (u1, f(u1)), fit, 0, &mut out);
    }
    out
}

/// Fits `f` (point and derivative at a parameter) on `[t0, t1]` by cubic Hermite pieces,
/// bisecting until every checked interior sample is within the tolerance of the piece.
fn fit_hermite(
    f: &dyn Fn(f64) -> (Point, Vec2),
    (t0, (p0, d0)): (f64, (Point, Vec2)),
    (t1, (p1, d1)): (f64, (Point, Vec2)),
    fit: &Fit,
    depth: u32,
    out: &mut Vec<CubicBez>,
) {
    let h = t1 - t0;
    let c = CubicBez::new(p0, p0 + d0 * (h / 3.0), p1 - d1 * (h / 3.0), p1);
    let mut ok = true;
    for k in 1..=CHECK_SAMPLES {
        let u = k as f64 / (CHECK_SAMPLES + 1) as f64;
        let e = (c.eval(u) - f(t0 + u * h).0).hypot();
        // NaN (only from non-finite input) cannot improve by bisecting: accept the piece.
        if e > fit.tol {
            ok = false;
            break;
        }
    }
    let budget = fit.budget.get();
    if ok || depth >= MAX_DEPTH || budget < 2 {
        out.push(c);
        fit.budget.set(budget.saturating_sub(1));
        return;
    }
    let tm = 0.5 * (t0 + t1);
    let m = f(tm);
    fit_hermite(f, (t0, (p0, d0)), (tm, m), fit, depth + 1, out);
    fit_hermite(f, (tm, m), (t1, (p1, d1)), fit, depth + 1, out);
}

/// Point and unit normal of the centerline at a segment parameter.
struct CenterFrame {
    point: Point,
    normal: Vec2,
}

struct Offsetter<'a> {
    width: &'a [f64],
    dwidth: Vec<f64>,
    map: ArcLengthTable,
    fit: &'a Fit,
}

impl<'a> Offsetter<'a> {
    fn new(stroke: &'a Stroke, fit: &'a Fit) -> Self {
        let dwidth = stroke
            .width
            .iter()
            .enumerate()
            .skip(1)
            .map(|(k, a)| k as f64 * a)
            .collect();
        Offsetter {
            width: &stroke.width,
            dwidth,
            map: ArcLengthTable::new(stroke),
            fit,
        }
    }

    /// Half-width and its derivative in `T`, clamped at zero.
    fn half_width(&self, tn: f64) -> (f64, f64) {
        let w = poly_eval(self.width, tn);
        if w > 0.0 {
            (w, poly_eval(&self.dwidth, tn))
        } else {
            (0.0, 0.0)
        }
    }

    fn frame(&self, seg: &CubicBez, t: f64) -> CenterFrame {
        let tan = robust_tangent(seg, t);
        CenterFrame {
            point: seg.eval(t),
            normal: Vec2::new(-tan.y, tan.x),
        }
    }

    /// Offset point `B(t) + side w n(t)` and its derivative in `t`.
    fn eval(&self, i: usize, seg: &CubicBez, t: f64, side: f64) -> (Point, Vec2) {
        let p = seg.eval(t);
        let d1 = seg.deriv().eval(t).to_vec2();
        let d2 = seg.deriv().deriv().eval(t).to_vec2();
        let (w, dw) = self.half_width(self.map.t_norm(i, t));
        let speed = d1.hypot();
        if speed.is_nan() || speed <= 1e-9 {
            let tan = robust_tangent(seg, t);
            let n = Vec2::new(-tan.y, tan.x);
            return (p + n * (side * w), Vec2::ZERO);
        }
        let tan = d1 / speed;
        let n = Vec2::new(-tan.y, tan.x);
        let dn = tan * (-d1.cross(d2) / (speed * speed));
        let dt_norm = speed / self.map.length();
        let dp = d1 + (n * (dw * dt_norm) + dn * w) * side;
        (p + n * (side * w), dp)
    }

    fn fit_segment(
        &self,
        i: usize,
        seg: &CubicBez,
        left: &mut Vec<CubicBez>,
        right: &mut Vec<CubicBez>,
    ) {
        for (out, side) in [(left, 1.0), (right, -1.0)] {
            let f = |t: f64| self.eval(i, seg, t, side);
            fit_hermite(&f, (0.0, f(0.0)), (1.0, f(1.0)), self.fit, 0, out);
        }
    }

    /// Joins where segment `a` ends and segment `b` starts at an angle: a round join (a spiral
    /// when the width jumps, as at the seam of a closed stroke) on the outer side, and a path
    /// through the joint itself on the inner side (so that `nonzero` filling leaves no hole).
    fn join(
        &self,
        a: usize,
        b: usize,
        segs: &[CubicBez],
        left: &mut Vec<CubicBez>,
        right: &mut Vec<CubicBez>,
    ) {
        let (Some(sa), Some(sb)) = (segs.get(a), segs.get(b)) else {
            return;
        };
        let fa = self.frame(sa, 1.0);
        let fb = self.frame(sb, 0.0);
        let sweep = fa.normal.cross(fb.normal).atan2(fa.normal.dot(fb.normal));
        if sweep.abs() < MIN_JOIN_ANGLE {
            return; // smooth joint; a width jump is bridged by a line
        }
        let wa = self.half_width(self.map.t_norm(a, 1.0)).0;
        let wb = self.half_width(self.map.t_norm(b, 0.0)).0;
        // Turning towards +n (sweep > 0) makes the +n side the inner one.
        for (out, side) in [(left, 1.0), (right, -1.0)] {
            let from = fa.point + fa.normal * (side * wa);
            let to = fb.point + fb.normal * (side * wb);
            if sweep * side > 0.0 {
                out.push(line_piece(from, fa.point));
                out.push(line_piece(fa.point, to));
            } else {
                out.extend(spiral(
                    fa.point,
                    wa,
                    wb,
                    angle(fa.normal * side),
                    sweep,
                    self.fit,
                ));
            }
        }
    }
}

/// Unit tangent at `t`, falling back to nearby parameters and then to chords where the
/// derivative vanishes (coincident control points).
fn robust_tangent(seg: &CubicBez, t: f64) -> Vec2 {
    let d = seg.deriv();
    let nudge = if t < 0.5 { 1e-6 } else { -1e-6 };
    for v in [d.eval(t).to_vec2(), d.eval(t + nudge).to_vec2()] {
        let len = v.hypot();
        if len > 1e-12 {
            return v / len;
        }
    }
    for v in [
        seg.p3 - seg.p0,
        seg.p2 - seg.p1,
        seg.p1 - seg.p0,
        seg.p3 - seg.p2,
    ] {
        let len = v.hypot();
        if len > 1e-12 {
            return v / len;
        }
    }
    Vec2::new(1.0, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::stroke::ArcLengthTable;

    #[test]
    fn extreme_inputs_stay_bounded() {
        let mut s = Stroke::new(
            1,
            vec![
                Point::new(1e200, 0.0),
                Point::new(2e200, 1e200),
                Point::new(3e200, -1e200),
                Point::new(4e200, 0.0),
            ],
            1e199,
        );
        s.width.push(1e198);
        // Beyond MAX_COORDINATE: no outline (the centerline element still carries the stroke).
        assert!(stroke_outline(&s, 0.02).is_empty());
        for p in &mut s.points {
            *p = Point::new(p.x * 1e-186, p.y * 1e-186);
        }
        s.width = vec![1e13, 2e12];
        let n = stroke_outline(&s, 0.02).elements().len();
        assert!(n > 2 && n <= MAX_PIECES + 100, "{n}");
        let realistic = stroke_outline(&tapered(), DEFAULT_TOLERANCE)
            .elements()
            .len();
        assert!(realistic < 200, "{realistic}");
        s.points[1] = Point::new(f64::NAN, 0.0);
        assert!(stroke_outline(&s, 0.02).elements().len() <= MAX_PIECES + 100);
        let mut tiny = Stroke::new(2, vec![Point::new(3.0, 3.0); 4], 1e-300);
        tiny.points[3] = Point::new(3.0 + 1e-300, 3.0);
        tiny.width.push(1e-300);
        let _ = stroke_outline(&tiny, 0.02);
    }
    use kurbo::{ParamCurveNearest, PathEl, Shape};

    fn tapered() -> Stroke {
        let mut s = Stroke::new(
            1,
            vec![
                Point::new(10.0, 50.0),
                Point::new(30.0, 10.0),
                Point::new(60.0, 10.0),
                Point::new(80.0, 50.0),
                Point::new(100.0, 90.0),
                Point::new(130.0, 80.0),
                Point::new(140.0, 40.0),
            ],
            2.0,
        );
        s.width = vec![1.0, 12.0, -14.0, 4.0];
        s
    }

    fn dist(path: &BezPath, p: Point) -> f64 {
        path.segments()
            .map(|s| s.nearest(p, 1e-9).distance_sq)
            .fold(f64::INFINITY, f64::min)
            .sqrt()
    }

    #[test]
    fn outline_follows_the_exact_offset() {
        let s = tapered();
        let path = stroke_outline(&s, DEFAULT_TOLERANCE);
        let table = ArcLengthTable::new(&s);
        for k in 0..=400 {
            let tn = k as f64 / 400.0;
            let f = s.frame_at_t(&table, tn);
            let w = s.half_width(tn).max(0.0);
            for side in [1.0, -1.0] {
                let q = f.point + f.normal * (side * w);
                let e = dist(&path, q);
                assert!(e < 0.05, "T={tn} side={side}: {e}");
            }
        }
        assert!(path.area().abs() > 100.0);
    }

    #[test]
    fn degenerate_strokes_give_a_disc_or_nothing() {
        let mut s = Stroke::new(1, vec![Point::new(5.0, 5.0); 4], 4.0);
        s.width = vec![2.0, 1.0];
        let p = stroke_outline(&s, 0.01);
        // Radial error at most the tolerance: area within perimeter x tolerance.
        assert!((p.area().abs() - PI * 4.0).abs() < 2.0 * PI * 2.0 * 0.01);
        assert!(p
            .segments()
            .all(|g| (g.eval(0.5).distance(Point::new(5.0, 5.0)) - 2.0).abs() < 0.01));
        s.width = vec![-1.0, 0.5];
        assert!(stroke_outline(&s, 0.01).is_empty());
    }

    #[test]
    fn closed_strokes_make_a_ring() {
        let k = 0.552_284_749_8 * 20.0;
        let c = Point::new(50.0, 50.0);
        let pts = vec![
            c + Vec2::new(20.0, 0.0),
            c + Vec2::new(20.0, k),
            c + Vec2::new(k, 20.0),
            c + Vec2::new(0.0, 20.0),
            c + Vec2::new(-k, 20.0),
            c + Vec2::new(-20.0, k),
            c + Vec2::new(-20.0, 0.0),
            c + Vec2::new(-20.0, -k),
            c + Vec2::new(-k, -20.0),
            c + Vec2::new(0.0, -20.0),
            c + Vec2::new(k, -20.0),
            c + Vec2::new(20.0, -k),
            c + Vec2::new(20.0, 0.0),
        ];
        let mut s = Stroke::new(1, pts, 4.0);
        s.closed = true;
        s.width = vec![2.0, 0.0, 0.0];
        let p = stroke_outline(&s, 0.01);
        // Ring between radii 18 and 22 (signed areas of opposite loops cancel the hole).
        let want = PI * (22.0f64.powi(2) - 18.0f64.powi(2));
        assert!((p.area().abs() - want).abs() < 0.5, "{}", p.area());
        assert_eq!(
            p.elements()
                .iter()
                .filter(|e| **e == PathEl::ClosePath)
                .count(),
            2
        );
    }
}
