//! How large a drawing's expansion can get, known before anything is allocated: an upper
//! estimate of its Gaussian count from the control points and width coefficients alone (no
//! arc-length table, no samples), and the limit every render holds a drawing to.
//!
//! A drawing read from a file can hold a stroke a million pixels wide or with a control point
//! 10⁷ px away; its expansion would take tens of gigabytes, enough for the process to be
//! killed, before a single pixel is drawn. [`check`] refuses such a drawing with a message.
//! It refuses a canvas over [`MAX_CANVAS_PIXELS`] too: every render allocates its canvas as
//! rasters of `f32`, and a 100000 × 100000 canvas (40 GB a raster) would abort the process when
//! the allocation fails. Callers with stricter limits (the CLI's and the service's
//! `--max-pixels`, [`crate::engine::input::InputLimits`]) check their own before this one.
//!
//! Limits: an estimate, not the exact count ([`super::expand`] gives that). It bounds the
//! centerline's length by the control polygon's, the half-width by the largest Bernstein
//! coefficient of the width polynomial, the turning of each segment by [`TURN_PER_SEGMENT`]
//! (the bend stretch of the sample layout) and every cap by a stretch of [`CAP_LENGTH`]
//! extents; a stroke with a cusp can exceed it. The limit is generous: drawings the fit makes
//! from an image stay far below it (test below).

use super::profile::{
    self, BandCalibration, ALONG_PITCH_MAX, EDGE_ROWS, INTERIOR_PITCH, ROW_PITCH_MAX,
};
use crate::engine::bernstein;
use crate::engine::stroke::{poly_eval, Drawing, Stroke};

/// Gaussians a drawing may expand to per pixel of its canvas (about 3 per ink pixel is
/// typical, so this leaves room for strokes overlapping many times over).
pub const GAUSSIANS_PER_PIXEL: f64 = 16.0;

/// Gaussians every drawing may expand to whatever its canvas (about 150 MB of expansion).
pub const GAUSSIANS_BASE: f64 = (1 << 20) as f64;

/// The turning of one cubic segment the estimate allows, radians (a cubic without a cusp
/// turns less than 2π).
pub const TURN_PER_SEGMENT: f64 = 2.0 * std::f64::consts::PI;

/// Length of centerline, in band extents, the estimate adds for each of a stroke's ends (its
/// round cap).
pub const CAP_LENGTH: f64 = 2.0;

/// The largest canvas any render draws, in pixels (2²⁸: 1 GiB for each `f32` raster of it;
/// a loss and gradient holds a few). Far above the input limits' default of 64 MP.
pub const MAX_CANVAS_PIXELS: u64 = 1 << 28;

/// Points along a stroke at which a width polynomial of a degree over
/// [`bernstein::MAX_DEGREE`] is evaluated for its largest value.
pub const WIDTH_PROBES: usize = 256;

/// The most Gaussians [`check`] lets `drawing` expand to.
pub fn limit(drawing: &Drawing) -> f64 {
    GAUSSIANS_PER_PIXEL * drawing.width as f64 * drawing.height as f64 + GAUSSIANS_BASE
}

/// An upper estimate of the Gaussians of `drawing`'s expansion.
pub fn estimate(drawing: &Drawing) -> f64 {
    let cal = BandCalibration::get();
    drawing
        .strokes
        .iter()
        .map(|s| stroke_estimate(s, cal))
        .sum()
}

fn stroke_estimate(s: &Stroke, cal: &BandCalibration) -> f64 {
    let polygon: f64 = s.points.windows(2).map(|p| p[0].distance(p[1])).sum();
    let a = cal.extent(half_width_bound(&s.width)).0;
    let segments = s.segment_count() as f64;
    // The outer rows of a bend are longer than the centerline by a·(turning), and the caps
    // add their own samples.
    let length = polygon + a * (TURN_PER_SEGMENT * segments + 2.0 * CAP_LENGTH) + ALONG_PITCH_MAX;
    let per_px = if profile::split_band(a) {
        (2 * EDGE_ROWS) as f64 / ALONG_PITCH_MAX
            + profile::interior_rows_for(a) as f64 / INTERIOR_PITCH
    } else {
        // rows_for(a) without its rounding (and so without overflow for any `a`).
        (2.0 * a / ROW_PITCH_MAX + 1.0) / ALONG_PITCH_MAX
    };
    let e = length * per_px;
    if e.is_nan() {
        f64::INFINITY
    } else {
        e
    }
}

/// An upper bound of `|w(T)|` on `[0, 1]` for the monomial coefficients `w`: the largest
/// Bernstein coefficient (the polynomial lies in their convex hull). The monomials' own
/// magnitudes are no bound worth having: a fitted textured stroke's cancel one another and
/// sum to 10⁵ times its width. Above [`bernstein::MAX_DEGREE`] (where the change of basis is
/// ill-conditioned and costs O(m³)) the largest of [`WIDTH_PROBES`] values along the stroke
/// instead: an estimate, not a bound.
fn half_width_bound(w: &[f64]) -> f64 {
    if w.len() <= bernstein::MAX_DEGREE + 1 {
        bernstein::from_monomial(w)
            .iter()
            .fold(0.0, |m, b| m.max(b.abs()))
    } else {
        (0..=WIDTH_PROBES)
            .map(|k| poly_eval(w, k as f64 / WIDTH_PROBES as f64).abs())
            .fold(0.0, f64::max)
    }
}

/// Refuses a canvas over [`MAX_CANVAS_PIXELS`] before any raster of it is allocated.
pub fn check_canvas(width: u32, height: u32) -> Result<(), String> {
    let pixels = u64::from(width) * u64::from(height);
    if pixels <= MAX_CANVAS_PIXELS {
        return Ok(());
    }
    Err(format!(
        "the canvas is {width}x{height} ({pixels} pixels), more than the {MAX_CANVAS_PIXELS} \
         pixels any render draws"
    ))
}

/// Refuses a drawing whose canvas is over [`MAX_CANVAS_PIXELS`] ([`check_canvas`]) or whose
/// expansion [`estimate`] is over its [`limit`], naming the stroke that takes the most.
pub fn check(drawing: &Drawing) -> Result<(), String> {
    check_canvas(drawing.width, drawing.height)?;
    let est = estimate(drawing);
    let lim = limit(drawing);
    if est <= lim {
        return Ok(());
    }
    let cal = BandCalibration::get();
    let worst = drawing
        .strokes
        .iter()
        .max_by(|a, b| stroke_estimate(a, cal).total_cmp(&stroke_estimate(b, cal)));
    let which = worst.map_or(String::new(), |s| {
        format!(
            "; stroke {} alone about {:.3e} (control polygon {:.3e} px long, half-width up to {:.3e} px)",
            s.id,
            stroke_estimate(s, cal),
            s.points.windows(2).map(|p| p[0].distance(p[1])).sum::<f64>(),
            half_width_bound(&s.width),
        )
    });
    Err(format!(
        "the strokes would expand to about {est:.3e} Gaussians, more than the {lim:.3e} a \
         {}x{} canvas allows ({GAUSSIANS_PER_PIXEL} per pixel + {GAUSSIANS_BASE}){which}: a stroke far \
         wider or longer than the canvas",
        drawing.width, drawing.height
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::splat::expand;
    use crate::engine::stroke::Stroke;
    use kurbo::Point;

    fn drawing_with(points: Vec<Point>, half_width: f64) -> Drawing {
        let mut d = Drawing::new(160, 160);
        d.strokes.push(Stroke::new(1, points, 2.0 * half_width));
        d
    }

    fn line(x1: f64, half_width: f64) -> Drawing {
        let pts = (0..4)
            .map(|i| Point::new(10.0 + (x1 - 10.0) * i as f64 / 3.0, 80.0))
            .collect();
        drawing_with(pts, half_width)
    }

    #[test]
    fn the_estimate_bounds_the_expansion_from_above_and_not_by_much() {
        let mut cases = vec![line(150.0, 0.4), line(150.0, 2.0), line(150.0, 9.0)];
        // An S bend, a tight loop, and a closed circle-like stroke of two segments.
        cases.push(drawing_with(
            vec![
                Point::new(20.0, 20.0),
                Point::new(140.0, 20.0),
                Point::new(20.0, 140.0),
                Point::new(140.0, 140.0),
            ],
            3.0,
        ));
        cases.push(drawing_with(
            vec![
                Point::new(40.0, 80.0),
                Point::new(120.0, 10.0),
                Point::new(120.0, 150.0),
                Point::new(45.0, 80.0),
            ],
            6.0,
        ));
        let mut ring = drawing_with(
            vec![
                Point::new(80.0, 20.0),
                Point::new(160.0, 20.0),
                Point::new(160.0, 140.0),
                Point::new(80.0, 140.0),
                Point::new(0.0, 140.0),
                Point::new(0.0, 20.0),
                Point::new(80.0, 20.0),
            ],
            1.5,
        );
        ring.strokes[0].closed = true;
        cases.push(ring);
        // Widths as the texture stage fits them: degree 8, monomials that cancel one
        // another (their magnitudes sum to far more than the width); and one of degree 30.
        let mut wavy = line(150.0, 1.0);
        wavy.strokes[0].width =
            bernstein::to_monomial(&[3.0, 1.0, 4.0, 1.5, 5.0, 0.9, 2.6, 5.3, 3.5]);
        assert!(wavy.strokes[0].width.iter().map(|c| c.abs()).sum::<f64>() > 200.0);
        cases.push(wavy);
        let mut high = line(150.0, 1.0);
        high.strokes[0].width = (0..=30).map(|k| if k == 0 { 2.0 } else { 0.0 }).collect();
        high.strokes[0].width[30] = 1.0;
        cases.push(high);
        for d in &cases {
            let n = expand(d).gaussians.len() as f64;
            let e = estimate(d);
            assert!(e >= n, "estimate {e} under the expansion's {n}");
            assert!(e <= 4.0 * n, "estimate {e} over 4x the expansion's {n}");
            assert!(check(d).is_ok());
        }
    }

    #[test]
    fn huge_strokes_are_refused_before_expanding() {
        // Unchecked, each of these would take gigabytes (or abort on an allocation).
        let wide = line(150.0, 1e6);
        let far = {
            let mut d = line(150.0, 2.0);
            d.strokes[0].points[1] = Point::new(1e7, 5.0);
            d
        };
        let infinite = line(150.0, f64::MAX);
        for (d, what) in [
            (wide, "half-width up to 1.000e6"),
            (far, "control polygon 2.000e7"),
        ] {
            let e = check(&d).unwrap_err();
            assert!(e.contains("stroke 1 alone") && e.contains(what), "{e}");
            assert!(e.contains("160x160 canvas"), "{e}");
        }
        assert!(check(&infinite).is_err());
        // A wide brush stroke across the canvas is fine.
        assert!(check(&line(150.0, 40.0)).is_ok());
    }

    #[test]
    fn canvases_over_the_limit_are_refused_whatever_their_strokes() {
        let side = 1u32 << 14;
        assert!(check_canvas(side, side).is_ok());
        assert!(check_canvas(u32::MAX, 0).is_ok());
        let e = check_canvas(side, side + 1).unwrap_err();
        assert!(
            e.contains("16384x16385") && e.contains("268435456 pixels"),
            "{e}"
        );
        assert!(check_canvas(u32::MAX, u32::MAX).is_err());
        // An empty drawing on such a canvas too: it is the rasters that do not fit.
        assert!(check(&Drawing::new(100_000, 100_000)).is_err());
    }
}
