//! Philip Schneider's least-squares cubic fit of one smoothed piece ("An Algorithm for
//! Automatically Fitting Digitized Curves", Graphics Gems, 1990), with free handles at open
//! ends and corners.
//!
//! Owns the joints and spans of a piece (`Joint`, `Span`), the fit of a piece between its
//! joints (`fit_piece`, `fit_piece_open`) and the fit of one cubic to one span (`fit_span`).
//!
//! Algorithm. Chord-length parameters; least-squares handles (a fixed joint solves for its
//! handle length along its tangent, a free joint for the handle's 2-D position); Newton
//! reparametrisation while the first error is within a few tolerances, keeping the best round;
//! otherwise a split at the point of largest error, with a tangent shared by both sides (so
//! joints are G1), on an explicit stack. A final pass merges neighbouring spans whenever one
//! cubic covers both. A cubic is accepted when every point lies within the tolerance of it
//! (kurbo's exact nearest point where the distance at the point's parameter is not already
//! enough) and no sample of it is more than [`STRAY_FACTOR`] tolerances from the polyline (the
//! point-to-curve distance alone cannot see loops).
//!
//! Limits. Splitting plus merging gives few segments but not a proven minimum, and a piece on
//! which the worst point keeps falling next to a span's end costs time quadratic in its
//! length. A singular least-squares system, or handles that point backwards or are longer than
//! the span's arc length, fall back to handles a third of the chord long along the joints'
//! tangents.

use super::smooth::{center_tangent, unit_or, window_sum};
use super::{cumulative, line_segment};
use kurbo::{CubicBez, ParamCurve, ParamCurveDeriv, ParamCurveNearest, Point, Vec2};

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

/// A joint of the piece being fitted: its index and forward unit tangent; `free` joints (open
/// ends and corners) let the least squares choose the handle direction too.
#[derive(Clone, Copy, Debug)]
pub(super) struct Joint {
    idx: usize,
    dir: Vec2,
    free: bool,
}

impl Joint {
    pub(super) fn fixed(idx: usize, dir: Vec2) -> Self {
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
pub(super) struct Span {
    a: Joint,
    b: Joint,
    pub(super) bez: CubicBez,
}

/// Fits an open piece whose two ends are free (path ends or corners).
pub(super) fn fit_piece_open(piece: &[Point], tol: f64) -> Vec<Span> {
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
pub(super) fn fit_piece(d: &[Point], cyclic: bool, joints: &[Joint], tol: f64) -> Vec<Span> {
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
