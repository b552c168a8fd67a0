//! The width model of a fitted stroke: the lowest degree of width polynomial that draws what
//! the fit found ([`select_width_degree`]).
//!
//! The clean geometry stage fits every stroke's half-width as a polynomial of degree
//! [`super::CLEAN_WIDTH_DEGREE`] (pen-pressure ink tapers and swells along its strokes); at
//! the end of the fit each stroke gets the lowest degree whose profile stays within
//! [`WIDTH_DEGREE_TOLERANCE_PX`] of the fitted one, and a constant width when the fitted
//! profile stays within [`CONSTANT_WIDTH_TOLERANCE_PX`] (or [`CONSTANT_WIDTH_TOLERANCE_REL`]
//! of the mean) of its mean. A constant-width stroke exports as a stroked centerline, a
//! variable one as its filled outline (`export::outline`), so this rule decides which a
//! user gets.
//!
//! Algorithm: the profile is sampled at [`PROFILE_SAMPLES`] + 1 evenly spaced arc lengths;
//! each lower degree is its least-squares fit to those samples (the same solver as the
//! initialisation's width fit), accepted when its largest deviation is within the tolerance.
//! The drawn width is clamped at [`crate::engine::optim::MIN_HALF_WIDTH`] as the fit clamps it.
//!
//! Limits: the test reads the polynomial, not the image: a profile the fit left uneven where
//! the ink is even (noise of a few tenths of a pixel near the caps) stays variable only when
//! it exceeds the tolerance. Frozen widths (the stroke's or the drawing's) are left as they are.

use crate::engine::bernstein;
use crate::engine::init::spline_fit::weighted_poly_fit;
use crate::engine::optim::MIN_HALF_WIDTH;
use crate::engine::stroke::{poly_eval, Drawing, Stroke};

/// Clean input's cap on a stroke's swell ([`cap_swell`]): a pen stroke's width swells and
/// thins with pressure, but where a stretch of one stroke would swell to more than this many
/// times the rest it covers two lines that touch side by side (pen-plotter fonts, strokes
/// that merge at a shallow angle), which the edits draw as two strokes when the width holds.
pub const CLEAN_WIDTH_SWELL: f64 = 1.5;

/// Samples of the profile along the stroke that the degree test reads.
pub const PROFILE_SAMPLES: usize = 64;
/// A stroke whose fitted half-width stays within this many px of its mean is constant ...
pub const CONSTANT_WIDTH_TOLERANCE_PX: f64 = 0.25;
/// ... or within this fraction of its mean half-width, whichever is larger.
pub const CONSTANT_WIDTH_TOLERANCE_REL: f64 = 0.08;
/// A lower degree replaces the fitted one when its half-width stays within this many px.
pub const WIDTH_DEGREE_TOLERANCE_PX: f64 = 0.1;

/// The half-width profile of `s` at `PROFILE_SAMPLES + 1` arc lengths, clamped as drawn.
fn profile(s: &Stroke) -> (Vec<f64>, Vec<f64>) {
    let ts: Vec<f64> = (0..=PROFILE_SAMPLES)
        .map(|i| i as f64 / PROFILE_SAMPLES as f64)
        .collect();
    let ws = ts
        .iter()
        .map(|&t| poly_eval(&s.width, t).max(MIN_HALF_WIDTH))
        .collect();
    (ts, ws)
}

fn max_deviation(c: &[f64], ts: &[f64], ws: &[f64]) -> f64 {
    ts.iter()
        .zip(ws)
        .map(|(&t, &w)| (poly_eval(c, t).max(MIN_HALF_WIDTH) - w).abs())
        .fold(0.0, f64::max)
}

/// The lowest-degree width of `s` that draws its fitted profile within the tolerances (the
/// stroke's own coefficients when no lower degree does).
pub fn simplest_width(s: &Stroke) -> Vec<f64> {
    if s.width.len() <= 1 {
        return s.width.clone();
    }
    let (ts, ws) = profile(s);
    let mean = ws.iter().sum::<f64>() / ws.len() as f64;
    let tol = CONSTANT_WIDTH_TOLERANCE_PX.max(CONSTANT_WIDTH_TOLERANCE_REL * mean);
    if ws.iter().all(|&w| (w - mean).abs() <= tol) {
        return vec![mean];
    }
    let ones = vec![1.0; ts.len()];
    for deg in 1..s.width.len() - 1 {
        if let Some(c) = weighted_poly_fit(&ts, &ws, &ones, deg) {
            if max_deviation(&c, &ts, &ws) <= WIDTH_DEGREE_TOLERANCE_PX {
                return c;
            }
        }
    }
    s.width.clone()
}

/// Gives every stroke whose width may change its [`simplest_width`]; returns how many
/// strokes end with a constant width.
pub fn select_width_degree(d: &mut Drawing) -> usize {
    if d.freeze.width {
        return d.strokes.iter().filter(|s| s.width.len() == 1).count();
    }
    for s in &mut d.strokes {
        if !s.freeze.width_frozen() {
            s.width = simplest_width(s);
        }
    }
    d.strokes.iter().filter(|s| s.width.len() == 1).count()
}

/// Caps every variable-width stroke's half-width at `ratio` times the median of its Bernstein
/// coefficients (which bound the polynomial from above, [`bernstein`]): each coefficient is
/// held at the cap or less, so a local swell (a few coefficients far above the rest) is cut
/// down and a broad one left. Constant widths, frozen widths and polynomials of a degree above
/// [`bernstein::MAX_DEGREE`] are left alone; a `ratio` that is not finite and positive caps
/// nothing.
pub fn cap_swell(d: &mut Drawing, ratio: f64) {
    if !(ratio.is_finite() && ratio > 0.0) || d.freeze.width {
        return;
    }
    for s in &mut d.strokes {
        let n = s.width.len();
        if !(2..=bernstein::MAX_DEGREE + 1).contains(&n) || s.freeze.width_frozen() {
            continue;
        }
        let mut b = bernstein::from_monomial(&s.width);
        let mut sorted = b.clone();
        sorted.sort_by(|x, y| x.total_cmp(y));
        let cap = ratio * sorted[sorted.len() / 2];
        if b.iter().any(|&c| c > cap) {
            for c in &mut b {
                *c = c.min(cap);
            }
            s.width = bernstein::to_monomial(&b);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kurbo::Point;

    fn stroke(width: Vec<f64>) -> Stroke {
        let mut s = Stroke::new(
            1,
            vec![
                Point::new(0.0, 0.0),
                Point::new(30.0, 0.0),
                Point::new(60.0, 0.0),
                Point::new(90.0, 0.0),
            ],
            2.0,
        );
        s.width = width;
        s
    }

    #[test]
    fn a_nearly_constant_profile_becomes_constant() {
        // Within 0.1 px of 2 everywhere: degree 5 noise of the fit.
        let s = stroke(vec![2.0, 0.4, -1.2, 1.6, -0.8, 0.0]);
        let (_, ws) = profile(&s);
        assert!(ws.iter().all(|w| (w - 2.0).abs() < 0.25), "{ws:?}");
        let w = simplest_width(&s);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!((w[0] - 2.0).abs() < 0.1, "{w:?}");
    }

    #[test]
    fn a_taper_keeps_the_lowest_degree_that_draws_it() {
        // A linear taper padded to degree 5 comes back as degree 1.
        let s = stroke(vec![3.0, -2.0, 0.0, 0.0, 0.0, 0.0]);
        let w = simplest_width(&s);
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(
            (w[0] - 3.0).abs() < 1e-6 && (w[1] + 2.0).abs() < 1e-6,
            "{w:?}"
        );
        // A swell needs degree 2 and is not made constant.
        let s = stroke(vec![1.0, 8.0, -8.0, 0.0, 0.0, 0.0]);
        assert_eq!(simplest_width(&s).len(), 3);
        // A profile no lower degree draws keeps its coefficients.
        let s = stroke(vec![1.0, 40.0, -200.0, 360.0, -200.0]);
        assert_eq!(simplest_width(&s), s.width);
    }

    #[test]
    fn frozen_widths_are_left_alone() {
        let mut d = Drawing::new(100, 20);
        d.push(stroke(vec![2.0, 0.01, 0.0]));
        let mut frozen = stroke(vec![2.0, 0.01, 0.0]);
        frozen.freeze.width = true;
        d.push(frozen);
        assert_eq!(select_width_degree(&mut d), 1);
        assert_eq!(d.strokes[0].width.len(), 1);
        assert_eq!(d.strokes[1].width, vec![2.0, 0.01, 0.0]);
        d.freeze.width = true;
        d.strokes[0].width = vec![2.0, 0.01];
        select_width_degree(&mut d);
        assert_eq!(d.strokes[0].width, vec![2.0, 0.01]);
    }

    #[test]
    fn a_local_swell_is_capped_at_its_ratio_to_the_median() {
        let mut d = Drawing::new(100, 20);
        // A local swell: Bernstein coefficients 1, 1, 9, 1, 1 (half-width 1 at the ends, 4.4 in
        // the middle; median coefficient 1).
        d.push(stroke(bernstein::to_monomial(&[1.0, 1.0, 9.0, 1.0, 1.0])));
        // Constant and gentle strokes are not touched.
        d.push(stroke(vec![2.0]));
        d.push(stroke(vec![2.0, 0.4, -0.4]));
        let before = d.clone();
        cap_swell(&mut d, 1.5);
        let s = &d.strokes[0];
        let peak = (0..=100)
            .map(|i| s.half_width(i as f64 / 100.0))
            .fold(0.0, f64::max);
        assert!(peak <= 1.5 + 1e-9, "{peak} {:?}", s.width);
        assert_eq!(d.strokes[1], before.strokes[1]);
        assert_eq!(d.strokes[2], before.strokes[2]);
        // No cap for a ratio that is not finite and positive.
        let mut e = before.clone();
        cap_swell(&mut e, f64::INFINITY);
        cap_swell(&mut e, 0.0);
        assert_eq!(e, before);
    }
}
