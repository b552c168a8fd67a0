//! Topology edits between blocks of fitting iterations (paper section 3.3, DESIGN.md section 5):
//! prune strokes that draw almost nothing, add strokes where the input has ink that the drawing
//! does not cover, and drop control points whose removal leaves the centerline within a
//! tolerance.
//!
//! * **Prune**: mean opacity below [`EditOptions::prune_opacity`], or a half-width that stays
//!   below [`EditOptions::min_half_width`] (short strokes stay: they are dots).
//! * **Densify**: input ink (darkness above one half) farther than [`EditOptions::densify_dist`]
//!   from the rendered ink is cut out into a residual image, whose strokes are found by the
//!   initialisation ([`crate::core::init::initialise`]) and added.
//! * **Simplify**: each stroke's centerline is sampled every half pixel and refitted with the
//!   spline fitter at [`EditOptions::simplify_tolerance`]; the refit replaces the stroke when it
//!   has fewer segments. The largest deviation bounds the change of the centerline Chamfer
//!   distance by the tolerance.
//!
//! Frozen strokes are never pruned or refitted; a stroke with frozen control points is never
//! refitted. Limits: densify finds only strokes at least a few pixels long (the
//! initialisation's speck and spur rules apply to the residual).

use super::Stage;
use crate::core::init::{self, distance, fit as spline, InitOptions, Mask};
use crate::core::render::{GrayImage, RenderError, Renderer};
use crate::core::stroke::{ArcLengthTable, Drawing, StrokeId};
use kurbo::{ParamCurve, ParamCurveNearest};

/// Tuning of the edits.
#[derive(Clone, Debug, PartialEq)]
pub struct EditOptions {
    pub prune_opacity: f64,
    /// Densify adds no stroke shorter than this (px).
    pub min_length: f64,
    /// Strokes whose half-width stays below this (px) everywhere are pruned.
    pub min_half_width: f64,
    /// Input ink this far (px) from any rendered ink is residual.
    pub densify_dist: f64,
    /// Residual regions smaller than this many pixels are ignored.
    pub densify_min_area: usize,
    /// Largest deviation (px) a simplified centerline may have from the current one.
    pub simplify_tolerance: f64,
}

impl Default for EditOptions {
    fn default() -> Self {
        EditOptions {
            prune_opacity: 0.15,
            min_length: 3.0,
            min_half_width: 0.35,
            densify_dist: 1.5,
            densify_min_area: 12,
            simplify_tolerance: 0.35,
        }
    }
}

/// What one round of edits did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EditResult {
    pub pruned: usize,
    pub added: usize,
    pub removed_points: usize,
    /// Strokes whose parameter layout changed (their optimiser state must restart).
    pub touched: Vec<StrokeId>,
}

impl EditResult {
    pub fn changed(&self) -> bool {
        self.pruned + self.added + self.removed_points > 0
    }
}

fn stroke_length(s: &crate::core::stroke::Stroke) -> f64 {
    ArcLengthTable::new(s).length()
}

/// Prunes, densifies and simplifies `d` against `target`.
pub fn edit(
    d: &mut Drawing,
    target: &GrayImage,
    renderer: &dyn Renderer,
    opts: &EditOptions,
    stage: Stage,
) -> Result<EditResult, RenderError> {
    let mut r = EditResult::default();
    r.pruned = prune(d, opts);
    r.removed_points = simplify(d, opts, &mut r.touched);
    let added = densify(d, target, renderer, opts, stage)?;
    r.added = added.len();
    r.touched.extend(added);
    Ok(r)
}

/// Removes faint, tiny and hairline strokes; returns how many.
pub fn prune(d: &mut Drawing, opts: &EditOptions) -> usize {
    let before = d.strokes.len();
    d.strokes.retain(|s| {
        if s.freeze.stroke {
            return true;
        }
        // Short strokes stay: with their round caps they are dots.
        let faint = s.texture.mean_opacity() < opts.prune_opacity;
        let thin = (0..=16).all(|i| s.half_width(i as f64 / 16.0) < opts.min_half_width);
        !(faint || thin)
    });
    before - d.strokes.len()
}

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
        let samples = sample_centerline(s, 0.5);
        let refit = spline::fit_spline(&samples, s.closed, opts.simplify_tolerance);
        if refit.len() < s.points.len()
            && refit.len() >= 4
            && deviation(&refit, &samples) <= opts.simplify_tolerance * 1.5
        {
            removed += s.points.len() - refit.len();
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
pub fn sample_centerline(s: &crate::core::stroke::Stroke, step: f64) -> Vec<kurbo::Point> {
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

/// Adds strokes where input ink lies far from rendered ink; returns the new ids.
pub fn densify(
    d: &mut Drawing,
    target: &GrayImage,
    renderer: &dyn Renderer,
    opts: &EditOptions,
    stage: Stage,
) -> Result<Vec<StrokeId>, RenderError> {
    let rendered = renderer.render(d)?;
    let (w, h) = (target.width, target.height);
    let span = d.paper - d.ink;
    if span.abs() < 1e-6 {
        return Ok(Vec::new());
    }
    let dark = |v: f32| (d.paper - v as f64) / span;
    // Distance of every pixel to the nearest rendered ink: the transform of "not ink".
    let mut not_ink = Mask::new(w, h);
    for (m, &v) in not_ink.data.iter_mut().zip(&rendered.data) {
        *m = dark(v) < 0.5;
    }
    let dist = distance::distance_transform(&not_ink);
    let mut residual = Mask::new(w, h);
    let mut area = 0usize;
    for ((r, &t), &dd) in residual.data.iter_mut().zip(&target.data).zip(&dist) {
        if dark(t) > 0.5 && dd as f64 > opts.densify_dist {
            *r = true;
            area += 1;
        }
    }
    if area < opts.densify_min_area {
        return Ok(Vec::new());
    }
    // The residual image: the input where residual (grown by one pixel for its soft edge),
    // paper elsewhere.
    let mut img = GrayImage::filled(w, h, d.paper as f32);
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let near = (-1..=1).any(|dy| (-1..=1).any(|dx| residual.get(x + dx, y + dy)));
            if near {
                let i = (y * w as i64 + x) as usize;
                img.data[i] = target.data[i];
            }
        }
    }
    let (found, _) = init::initialise(&img, &InitOptions::default());
    let mut ids = Vec::new();
    for mut s in found.strokes {
        if stroke_length(&s) < opts.min_length {
            continue;
        }
        if stage == Stage::Geometry {
            let hw = s.mean_full_width() / 2.0;
            s.width = vec![hw.max(super::adam::MIN_HALF_WIDTH)];
        }
        ids.push(d.push(s));
    }
    if stage == Stage::Texture {
        super::to_texture_stage(d, ids.len() as u64);
    }
    Ok(ids)
}
