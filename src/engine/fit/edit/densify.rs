//! Densification: add strokes where the input has ink that the drawing does not cover.
//!
//! Owns [`densify`] and [`TEXTURED_DENSIFY_SCALE`].
//!
//! Algorithm: the drawing is rendered; input ink (darkness above one half) farther than
//! [`EditOptions::densify_dist`] from the rendered ink (by the exact distance transform of the
//! rendering's paper) is the residual; when it covers at least
//! [`EditOptions::densify_min_area`] pixels, the input is cut out along it (grown by one pixel
//! for its soft edge) onto paper and run through the initialisation
//! ([`crate::engine::init::initialise`]), and its strokes of at least
//! [`EditOptions::min_length`] are added.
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
use crate::engine::stroke::{Drawing, StrokeId};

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
