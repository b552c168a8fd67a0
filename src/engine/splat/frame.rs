//! Where a sample sits on its stroke's centerline: a cubic segment and its first two
//! derivatives, and the stroke's direction at its ends.
//!
//! Owns: the Bernstein weights of a cubic and of its derivatives ([`bernstein`]), `B`, `B'`,
//! `B''` of one segment ([`eval_segment`]), directions ([`unit()`]) and the end tangent a round
//! cap is laid along ([`end_tangent`]). The evaluation ([`super::eval`]) and the adjoint
//! ([`super::adjoint`](mod@super::adjoint)) both go through these, so the adjoint
//! differentiates exactly what was drawn.
//!
//! Limits: below [`MIN_SPEED`] a vector has no direction (`None`); the caller then fixes the
//! frame and takes no gradient through it.

use kurbo::{Point, Vec2};

/// Below this speed `|B'|` a sample's frame is taken as fixed (no gradient through it).
pub const MIN_SPEED: f64 = 1e-9;

/// Bernstein weights of a cubic and of its first two derivatives at `t`.
pub(super) fn bernstein(t: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let mt = 1.0 - t;
    let b = [mt * mt * mt, 3.0 * mt * mt * t, 3.0 * mt * t * t, t * t * t];
    let d = [
        -3.0 * mt * mt,
        3.0 * mt * mt - 6.0 * mt * t,
        6.0 * mt * t - 3.0 * t * t,
        3.0 * t * t,
    ];
    let dd = [6.0 * mt, -12.0 * mt + 6.0 * t, 6.0 * mt - 12.0 * t, 6.0 * t];
    (b, d, dd)
}

/// `B`, `B'`, `B''` of segment `seg` at `t`.
pub(super) fn eval_segment(p: &[Point], seg: usize, t: f64) -> (Vec2, Vec2, Vec2) {
    let (b, d, dd) = bernstein(t);
    let mut out = (Vec2::ZERO, Vec2::ZERO, Vec2::ZERO);
    for k in 0..4 {
        let q = p[3 * seg + k].to_vec2();
        out.0 += q * b[k];
        out.1 += q * d[k];
        out.2 += q * dd[k];
    }
    out
}

/// Unit vector along `v`, or `None` when `v` is too short to have a direction.
pub(super) fn unit(v: Vec2) -> Option<Vec2> {
    let l = v.hypot();
    (l > MIN_SPEED).then(|| v / l)
}

/// Direction of a stroke at one end (`at_end`: increasing T at T = 1; else at T = 0), taken
/// from the first non-degenerate control-point difference, as a cubic's tangent is.
pub(super) fn end_tangent(points: &[Point], at_end: bool) -> Option<(Vec2, usize, usize)> {
    let n = points.len();
    if at_end {
        for j in (0..n - 1).rev() {
            if let Some(u) = unit(points[n - 1] - points[j]) {
                return Some((u, j, n - 1));
            }
        }
    } else {
        for j in 1..n {
            if let Some(u) = unit(points[j] - points[0]) {
                return Some((u, 0, j));
            }
        }
    }
    None
}
