//! Geometric regularisers of the texture stage (paper section 3.3), so that texture and
//! geometry do not compensate each other: G1 continuity at segment joints, no self-intersecting
//! segment, and no curvature above `kappa_max`.
//!
//! Each term is a smooth function of one stroke's control points; its gradient is taken by
//! central finite differences (the terms are cheap, a few dozen evaluations of the curve per
//! point, and this keeps each term a few lines; `regular_gradient_matches_its_value` checks the
//! gradients against the values). Weights are in the units of the fit's loss, the sum of squared
//! pixel errors.
//!
//! Not run by the default schedule ([`super::fit`]): its texture stage holds the control
//! points these terms act on, and in the geometry stage of textured fits they cost quality.
//!
//! Limits: the self-intersection term is a proxy (the two inner control points of a segment
//! must not swap order along its chord, which is when a cubic forms a loop); it does not look
//! at intersections between different segments.

use crate::engine::splat::DrawingGrad;
use crate::engine::stroke::{Drawing, Stroke};
use kurbo::{CubicBez, ParamCurveDeriv, Point, Vec2};

/// Weights of the regularisers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    /// Per joint: `w · (1 − cos θ)` between the incoming and outgoing handles.
    pub g1: f64,
    /// Per segment: `w · relu(a − b)²` where a, b are the inner points' positions along the chord.
    pub self_intersection: f64,
    /// `w · ∫ relu(κ − κ_max)² ds`.
    pub curvature: f64,
    /// Largest curvature that costs nothing, 1/px.
    pub kappa_max: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Weights {
            g1: 2.0,
            self_intersection: 1.0,
            curvature: 4.0,
            kappa_max: 0.5,
        }
    }
}

/// Samples per segment for the curvature term.
const CURVATURE_SAMPLES: usize = 8;
/// Finite-difference step, px.
const FD_STEP: f64 = 1e-4;

fn g1_term(p: &[Point], w: &Weights) -> f64 {
    let mut e = 0.0;
    let n = p.len();
    let mut j = 3;
    while j + 1 < n {
        let a = p[j] - p[j - 1];
        let b = p[j + 1] - p[j];
        let (la, lb) = (a.hypot(), b.hypot());
        if la > 1e-6 && lb > 1e-6 {
            e += w.g1 * (1.0 - a.dot(b) / (la * lb));
        }
        j += 3;
    }
    e
}

fn segment_terms(c: &CubicBez, w: &Weights) -> f64 {
    let chord = c.p3 - c.p0;
    let l = chord.hypot();
    let mut e = 0.0;
    if l > 1e-6 {
        let u = chord / l;
        let a = (c.p1 - c.p0).dot(u);
        let b = (c.p2 - c.p0).dot(u);
        let over = (a - b).max(0.0);
        e += w.self_intersection * over * over;
    }
    let d1 = c.deriv();
    let d2 = d1.deriv();
    for k in 0..CURVATURE_SAMPLES {
        let t = (k as f64 + 0.5) / CURVATURE_SAMPLES as f64;
        let v: Vec2 = kurbo::ParamCurve::eval(&d1, t).to_vec2();
        let a: Vec2 = kurbo::ParamCurve::eval(&d2, t).to_vec2();
        let speed = v.hypot();
        if speed < 1e-6 {
            continue;
        }
        let kappa = v.cross(a).abs() / (speed * speed * speed);
        let over = (kappa - w.kappa_max).max(0.0);
        e += w.curvature * over * over * speed / CURVATURE_SAMPLES as f64;
    }
    e
}

/// The regularisers of one stroke's control points.
pub fn stroke_energy(points: &[Point], w: &Weights) -> f64 {
    let mut e = g1_term(points, w);
    let mut i = 0;
    while i + 3 < points.len() {
        e += segment_terms(
            &CubicBez::new(points[i], points[i + 1], points[i + 2], points[i + 3]),
            w,
        );
        i += 3;
    }
    e
}

/// Sum of the regularisers over the drawing.
pub fn energy(d: &Drawing, w: &Weights) -> f64 {
    d.strokes.iter().map(|s| stroke_energy(&s.points, w)).sum()
}

fn stroke_gradient(s: &Stroke, w: &Weights, out: &mut [Vec2]) {
    let mut p = s.points.clone();
    for i in 0..p.len() {
        let orig = p[i];
        let mut g = Vec2::ZERO;
        for axis in 0..2 {
            let mut hi = orig;
            let mut lo = orig;
            if axis == 0 {
                hi.x += FD_STEP;
                lo.x -= FD_STEP;
            } else {
                hi.y += FD_STEP;
                lo.y -= FD_STEP;
            }
            p[i] = hi;
            let eh = stroke_energy(&p, w);
            p[i] = lo;
            let el = stroke_energy(&p, w);
            let d = (eh - el) / (2.0 * FD_STEP);
            if axis == 0 {
                g.x = d;
            } else {
                g.y = d;
            }
        }
        p[i] = orig;
        out[i] += g;
    }
}

/// Adds the regularisers' gradient with respect to the control points to `grad`.
pub fn add_gradient(d: &Drawing, grad: &mut DrawingGrad, w: &Weights) {
    for (s, g) in d.strokes.iter().zip(grad.strokes.iter_mut()) {
        stroke_gradient(s, w, &mut g.points);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(v: &[(f64, f64)]) -> Vec<Point> {
        v.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    #[test]
    fn smooth_straight_stroke_costs_nothing() {
        let p = pts(&[
            (0., 0.),
            (3., 0.),
            (6., 0.),
            (9., 0.),
            (12., 0.),
            (15., 0.),
            (18., 0.),
        ]);
        assert!(stroke_energy(&p, &Weights::default()) < 1e-12);
    }

    #[test]
    fn each_term_sees_its_defect() {
        let w = Weights::default();
        // A right-angle corner at the joint.
        let corner = pts(&[
            (0., 0.),
            (3., 0.),
            (6., 0.),
            (9., 0.),
            (9., 3.),
            (9., 6.),
            (9., 9.),
        ]);
        assert!((g1_term(&corner, &w) - w.g1).abs() < 1e-9);
        // Handles swapped along the chord: a loop.
        let looped = pts(&[(0., 0.), (12., 4.), (-2., 4.), (10., 0.)]);
        assert!(stroke_energy(&looped, &w) > 10.0);
        // A tight hook (radius about 1 px) is over kappa_max = 0.5.
        let hook = pts(&[(0., 0.), (2., 0.), (2., 2.), (0., 2.)]);
        let curvy = Weights {
            g1: 0.0,
            self_intersection: 0.0,
            ..w
        };
        assert!(stroke_energy(&hook, &curvy) > 0.01);
    }

    #[test]
    fn regular_gradient_matches_its_value() {
        let w = Weights::default();
        let mut s = Stroke::new(
            1,
            pts(&[
                (0., 0.),
                (6., 1.),
                (8., -4.),
                (10., 0.),
                (11., 5.),
                (16., 6.),
                (20., 2.),
            ]),
            2.0,
        );
        let mut g = vec![Vec2::ZERO; s.points.len()];
        stroke_gradient(&s, &w, &mut g);
        // A small step against the gradient lowers the energy by about |g|² · step.
        let e0 = stroke_energy(&s.points, &w);
        let step = 1e-3;
        let norm2: f64 = g.iter().map(|v| v.hypot2()).sum();
        assert!(norm2 > 0.0);
        for (p, gi) in s.points.iter_mut().zip(&g) {
            *p -= *gi * step;
        }
        let e1 = stroke_energy(&s.points, &w);
        let predicted = norm2 * step;
        assert!(
            ((e0 - e1) - predicted).abs() < 0.05 * predicted,
            "{e0} -> {e1}, predicted drop {predicted}"
        );
    }
}
