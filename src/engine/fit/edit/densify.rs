//! Densification: add strokes where the input has ink that the drawing does not cover.
//!
//! Owns [`densify`], [`edge_blob`], [`TEXTURED_DENSIFY_SCALE`] and [`EDGE_BLOB_WIDTHS`].
//!
//! Algorithm: the drawing is rendered; input ink (darkness above one half) farther than
//! [`EditOptions::densify_dist`] from the rendered ink (by the exact distance transform of the
//! rendering's paper) is the residual; when it covers at least
//! [`EditOptions::densify_min_area`] pixels, the input is cut out along it (grown by one pixel
//! for its soft edge) onto paper and run through the initialisation
//! ([`crate::engine::init::initialise`]), and its strokes of at least
//! [`EditOptions::min_length`] are added, except on clean input those that are blobs at an
//! existing stroke's edge ([`edge_blob`]: shorter than [`EDGE_BLOB_WIDTHS`] of its widths):
//! that ink is the stroke's misfit, and the rule in widths keeps a scan at a higher
//! resolution, whose misfits are longer in pixels, from gaining strokes.
//!
//! Behaviour: on textured input the residual is read from a softened copy of the input and
//! both thresholds scale by [`TEXTURED_DENSIFY_SCALE`] (grain is not missing ink); outside the
//! texture stage the new strokes get a constant width, in it the texture stage's layout
//! ([`crate::engine::fit::to_texture_stage`]). Limits: only strokes a few pixels long are
//! found (the initialisation's speck and spur rules apply to the residual); a drawing whose
//! ink and paper levels meet adds nothing.

use super::{stroke_length, EditOptions};
use crate::engine::fit::Stage;
use crate::engine::init::{self, distance, InitOptions, Mask};
use crate::engine::render::{GrayImage, RenderError, Renderer};
use crate::engine::stroke::{Drawing, Stroke, StrokeId};
use kurbo::{ParamCurve, ParamCurveNearest, Point, Rect};

/// On textured input, densify needs regions this many times [`EditOptions::densify_min_area`]
/// and strokes this many times [`EditOptions::min_length`].
pub const TEXTURED_DENSIFY_SCALE: f64 = 4.0;

/// Adds strokes where input ink lies far from rendered ink; returns the new ids.
pub fn densify(
    d: &mut Drawing,
    target: &GrayImage,
    renderer: &dyn Renderer,
    opts: &EditOptions,
    stage: Stage,
) -> Result<Vec<StrokeId>, RenderError> {
    let rendered = renderer.render(d)?;
    let softened;
    let (target, scale) = if opts.textured {
        softened = init::soften(target);
        (&softened, TEXTURED_DENSIFY_SCALE)
    } else {
        (target, 1.0)
    };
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
    if (area as f64) < opts.densify_min_area as f64 * scale {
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
        if stroke_length(&s) < opts.min_length * scale {
            continue;
        }
        if !opts.textured && edge_blob(&s, &d.strokes, opts.densify_dist) {
            continue;
        }
        if stage != Stage::Texture {
            let hw = s.mean_full_width() / 2.0;
            s.width = vec![hw.max(crate::engine::optim::MIN_HALF_WIDTH)];
        }
        ids.push(d.push(s));
    }
    if stage == Stage::Texture {
        crate::engine::fit::to_texture_stage(d, ids.len() as u64);
    }
    Ok(ids)
}

/// A found stroke shorter than this many full widths of an existing stroke, lying along that
/// stroke's edge, is skipped ([`edge_blob`]). A longer bound also drops residuals that the fit
/// needs and costs PSNR; this one keeps the stroke count of a 4× scan near the drawing's (see
/// docs/benchmarks.md, Scans).
pub const EDGE_BLOB_WIDTHS: f64 = 1.0;

/// Share of a found stroke's centerline samples that must lie within reach of the existing
/// stroke for [`edge_blob`].
const EDGE_HUG_SHARE: f64 = 0.8;

/// Centerline samples of a found stroke that [`edge_blob`] reads.
const EDGE_SAMPLES: usize = 8;

/// Whether `s`, found in the residual, is a blob at the edge of one of `existing`: shorter than
/// [`EDGE_BLOB_WIDTHS`] of that stroke's full widths, with [`EDGE_HUG_SHARE`] of its centerline
/// within the two half-widths plus `gap` (and a pixel of anti-aliasing) of that stroke's
/// centerline. Such ink is the existing stroke's misfit (a cap or a bulge the optimiser has not
/// closed yet), not a missing stroke. The length is measured in widths, so a scan at twice
/// the resolution, whose misfits are twice as long in pixels, adds no more strokes than the
/// drawing at its own size; long residuals along a stroke (a parallel line it covers) are
/// still added.
pub fn edge_blob(s: &Stroke, existing: &[Stroke], gap: f64) -> bool {
    let len = stroke_length(s);
    let hw = s.mean_full_width() / 2.0;
    let n = s.segment_count();
    if n == 0 {
        return false;
    }
    let samples: Vec<Point> = (0..EDGE_SAMPLES)
        .map(|k| {
            let t = (k as f64 + 0.5) / EDGE_SAMPLES as f64 * n as f64;
            let i = (t.floor() as usize).min(n - 1);
            s.segment(i).eval(t - i as f64)
        })
        .collect();
    let need = (EDGE_HUG_SHARE * samples.len() as f64).ceil() as usize;
    existing.iter().any(|e| {
        let ehw = e.mean_full_width() / 2.0;
        if e.points.is_empty() || ehw <= 0.0 || len >= EDGE_BLOB_WIDTHS * 2.0 * ehw {
            return false;
        }
        let reach = ehw + hw + gap + 1.0;
        // A cubic lies in its control points' hull: a sample within reach of the curve lies in
        // their bounding box grown by reach.
        let bbox = e
            .points
            .iter()
            .fold(Rect::from_points(e.points[0], e.points[0]), |r, p| {
                r.union_pt(*p)
            })
            .inflate(reach, reach);
        if samples.iter().filter(|p| bbox.contains(**p)).count() < need {
            return false;
        }
        let near = samples
            .iter()
            .filter(|p| {
                e.segments()
                    .any(|seg| seg.nearest(**p, NEAREST_ACCURACY).distance_sq <= reach * reach)
            })
            .count();
        near >= need
    })
}

/// Accuracy, px, of the nearest-point queries of [`edge_blob`].
const NEAREST_ACCURACY: f64 = 1e-3;

#[cfg(test)]
mod tests {
    use super::super::test_util::line;
    use super::*;

    /// A stroke 10 px wide along y = 20, and a 2 px blob 6 px off its centerline: `k` times
    /// the size.
    fn wide_and_blob(k: f64, blob_len: f64, offset: f64) -> (Stroke, Stroke) {
        let wide = line(0, (0.0, 20.0 * k), (100.0 * k, 20.0 * k), 10.0 * k);
        let y = (20.0 + offset) * k;
        let blob = line(1, (40.0 * k, y), ((40.0 + blob_len) * k, y), 2.0 * k);
        (wide, blob)
    }

    #[test]
    fn a_short_residual_along_a_stroke_edge_is_its_misfit() {
        let (wide, blob) = wide_and_blob(1.0, 8.0, 6.0);
        assert!(edge_blob(&blob, &[wide], 1.25));
    }

    #[test]
    fn the_blob_rule_reads_widths_not_pixels() {
        for k in [2.0, 4.0] {
            let (wide, blob) = wide_and_blob(k, 8.0, 6.0);
            assert!(edge_blob(&blob, &[wide], 1.25), "at {k}x");
        }
    }

    #[test]
    fn long_or_distant_residuals_are_strokes() {
        let (wide, long) = wide_and_blob(1.0, 40.0, 6.0);
        assert!(
            !edge_blob(&long, &[wide], 1.25),
            "a parallel line it covers"
        );
        let (wide, far) = wide_and_blob(1.0, 8.0, 20.0);
        assert!(
            !edge_blob(&far, &[wide], 1.25),
            "ink away from every stroke"
        );
        let (_, lone) = wide_and_blob(1.0, 8.0, 6.0);
        assert!(!edge_blob(&lone, &[], 1.25));
    }
}
