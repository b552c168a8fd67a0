//! Simplification: refit each stroke's centerline with fewer segments, and cut the small knots
//! that the stroke's own ink hides.
//!
//! Owns [`simplify`], [`remove_knots`] and [`sample_centerline`] (the centerline sampled at a
//! fixed step, which pruning and the tests read too).
//!
//! Algorithm: the centerline is sampled every half pixel; [`remove_knots`] cuts the runs that
//! come back within the stroke's half-width of where they started after between
//! [`KNOT_MIN_RUN`] and [`KNOT_MAX_RUN`] half-widths; the samples are refitted by the spline
//! fitter at [`EditOptions::simplify_tolerance`], and the refit replaces the stroke when it
//! has fewer control points (or knots were cut), at least one segment, and stays within 1.5
//! times the tolerance of the samples.
//!
//! Behaviour: strokes with any frozen points (or a drawing with frozen points) and strokes of
//! one segment are left as they are; a closed stroke's refit is closed again at its first
//! point. Limits: the deviation is measured against a polyline of 32 samples per segment, not
//! the exact curve.

use super::EditOptions;
use crate::engine::init::spline_fit;
use crate::engine::stroke::{Drawing, StrokeId};
use kurbo::{ParamCurve, ParamCurveNearest};

/// Refits every stroke with fewer segments where the tolerance allows; returns the number of
/// control points removed.
pub fn simplify(d: &mut Drawing, opts: &EditOptions, touched: &mut Vec<StrokeId>) -> usize {
    let mut removed = 0;
    let global_frozen = d.freeze.points;
    for s in &mut d.strokes {
        if global_frozen
            || s.freeze.stroke
            || s.freeze.points
            || !s.freeze.control_points.is_empty()
            || s.segment_count() < 2
        {
            continue;
        }
        let mut samples = sample_centerline(s, 0.5);
        let knots = remove_knots(&mut samples, s.mean_full_width() / 2.0);
        let refit = spline_fit::fit_spline(&samples, s.closed, opts.simplify_tolerance);
        if (knots > 0 || refit.len() < s.points.len())
            && refit.len() >= 4
            && deviation(&refit, &samples) <= opts.simplify_tolerance * 1.5
        {
            removed += s.points.len().saturating_sub(refit.len()).max(knots);
            s.points = refit;
            if s.closed {
                let n = s.points.len();
                s.points[n - 1] = s.points[0];
            }
            touched.push(s.id);
        }
    }
    removed
}

/// Points along the centerline every `step` px (at least both ends).
pub fn sample_centerline(s: &crate::engine::stroke::Stroke, step: f64) -> Vec<kurbo::Point> {
    let mut out = Vec::new();
    for seg in s.segments() {
        let len = kurbo::ParamCurveArclen::arclen(&seg, 0.05);
        let n = ((len / step).ceil() as usize).max(1);
        let from = if out.is_empty() { 0 } else { 1 };
        for j in from..=n {
            out.push(seg.eval(j as f64 / n as f64));
        }
    }
    out
}

/// Largest distance from `samples` to the polyline through the spline `points` (sampled).
fn deviation(points: &[kurbo::Point], samples: &[kurbo::Point]) -> f64 {
    let mut poly = Vec::new();
    for c in points.chunks(3).collect::<Vec<_>>().windows(2) {
        let (a, b) = (c[0], c[1]);
        if a.is_empty() || b.is_empty() || a.len() < 3 {
            continue;
        }
        let seg = kurbo::CubicBez::new(a[0], a[1], a[2], b[0]);
        for j in 0..=32 {
            poly.push(seg.eval(j as f64 / 32.0));
        }
    }
    samples
        .iter()
        .map(|p| {
            poly.windows(2)
                .map(|w| kurbo::Line::new(w[0], w[1]).nearest(*p, 1e-9).distance_sq)
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        })
        .fold(0.0, f64::max)
}

/// Cuts small loops and knots out of a sampled centerline: where the curve comes back within
/// the stroke's half-width of itself after running more than [`KNOT_MIN_RUN`] half-widths (and
/// less than [`KNOT_MAX_RUN`]), the run between is invisible under the stroke's own ink.
/// Returns the number of runs cut.
pub fn remove_knots(samples: &mut Vec<kurbo::Point>, half_width: f64) -> usize {
    let reach = half_width.max(0.75);
    let step = 0.5;
    let (min_run, max_run) = (
        (KNOT_MIN_RUN * reach.max(1.0) / step) as usize,
        (KNOT_MAX_RUN * reach.max(1.0) / step) as usize,
    );
    let mut cuts = 0;
    let mut i = 0;
    while i + min_run < samples.len() {
        let hi = (i + max_run).min(samples.len() - 1);
        // The farthest return within reach, so a whole knot goes at once.
        let back = (i + min_run..=hi)
            .rev()
            .find(|&j| (samples[j] - samples[i]).hypot() < reach);
        if let Some(j) = back {
            samples.drain(i + 1..j);
            cuts += 1;
        }
        i += 1;
    }
    cuts
}

/// A knot is at least this many half-widths of centerline that return to where they started.
pub const KNOT_MIN_RUN: f64 = 4.0;
/// Longer returns are real loops, kept.
pub const KNOT_MAX_RUN: f64 = 14.0;
