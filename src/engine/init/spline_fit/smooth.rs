//! Smoothing and tangent estimates for the spline fit's point sequences.
//!
//! Owns the binomial filter run along each piece before it is fitted (`smooth_open`, with both
//! ends pinned, and `smooth_cyclic` round a loop: [`SMOOTHING_PASSES`] passes of (1, 2, 1)/4)
//! and the tangent estimates at a piece's joints (`window_sum`, `center_tangent`): the
//! direction of the summed offsets to the points within [`TANGENT_WINDOW_PX`] of arc length on
//! each side.
//!
//! Limits. Smoothing shrinks a curve of radius `r` by about `1 / (2 r)` px and removes only part
//! of the staircase noise of nearly axis-aligned runs (see the parent module). Where the
//! points do not move, a tangent falls back to the chord between the neighbours, then to +x.

use kurbo::{Point, Vec2};

/// Passes of the (1, 2, 1)/4 binomial filter applied along each piece before fitting (two
/// passes are the (1, 4, 6, 4, 1)/16 filter, a Gaussian of σ = 1 px).
pub const SMOOTHING_PASSES: usize = 2;

/// Arc length (px) on each side of a point used to estimate the tangent there.
pub const TANGENT_WINDOW_PX: f64 = 3.0;

/// Binomial smoothing of an open piece with both ends pinned.
pub(super) fn smooth_open(p: &[Point]) -> Vec<Point> {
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
pub(super) fn smooth_cyclic(p: &[Point]) -> Vec<Point> {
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
pub(super) fn window_sum(d: &[Point], i: usize, cyclic: bool, forward: bool) -> Vec2 {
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
pub(super) fn unit_or(v: Vec2, fallback: Vec2) -> Vec2 {
    let l = v.hypot();
    if l > 1e-12 && l.is_finite() {
        v / l
    } else {
        fallback
    }
}

/// Forward unit tangent at an interior point, from the points on both sides.
pub(super) fn center_tangent(d: &[Point], i: usize, cyclic: bool) -> Vec2 {
    let v = window_sum(d, i, cyclic, true) - window_sum(d, i, cyclic, false);
    let n = d.len();
    let near = if i > 0 && i + 1 < n {
        d[i + 1] - d[i - 1]
    } else {
        d[n - 1] - d[0]
    };
    unit_or(v, unit_or(near, Vec2::new(1.0, 0.0)))
}
