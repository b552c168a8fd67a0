//! Digitised test curves and spline checks shared by the spline fit's unit tests.

use super::{clean_points, is_valid_spline, smooth::smooth_open};
use kurbo::{CubicBez, ParamCurve, ParamCurveNearest, Point, Vec2};

/// Pixel centres of the cells a dense sampling of `f` over [0, 1] passes through, as an
/// 8-connected path without the 4-connected "elbow" pixels a thinning would remove.
pub(super) fn digitise(f: impl Fn(f64) -> Point, samples: usize) -> Vec<Point> {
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
pub(super) fn digitise_loop(f: impl Fn(f64) -> Point, samples: usize) -> Vec<Point> {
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

pub(super) fn assert_valid(cp: &[Point]) {
    assert!(is_valid_spline(cp), "invalid spline: {cp:?}");
}

/// Largest value of `dist` over dense samples of the spline.
pub(super) fn max_curve_dist(cp: &[Point], dist: impl Fn(Point) -> f64) -> f64 {
    beziers(cp)
        .iter()
        .flat_map(|b| (0..=100).map(move |k| b.eval(k as f64 / 100.0)))
        .map(dist)
        .fold(0.0, f64::max)
}

/// Largest distance from a point to the spline.
pub(super) fn max_point_dist(cp: &[Point], pts: &[Point]) -> f64 {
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
pub(super) fn angle_deg(u: Vec2, v: Vec2) -> f64 {
    u.cross(v).abs().atan2(u.dot(v)).to_degrees()
}

/// Every interior joint is G1: the handles on both sides are collinear and opposite.
pub(super) fn assert_g1_except(cp: &[Point], except: &[usize]) {
    for j in (3..cp.len() - 1).step_by(3) {
        if except.contains(&j) {
            continue;
        }
        let a = angle_deg(cp[j] - cp[j - 1], cp[j + 1] - cp[j]);
        assert!(a < 1e-6, "joint {j} bends by {a}°");
    }
}

/// Smoothed points exactly as the fitter sees them (open path without corners).
pub(super) fn smoothed(pts: &[Point]) -> Vec<Point> {
    smooth_open(&clean_points(pts))
}
