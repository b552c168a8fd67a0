//! The expansion of a drawing into Gaussians, and what it keeps of each stroke for the adjoint
//! and the GPU backend ([`Splats`]).
//!
//! Owns: [`Splats`] and its per-stroke part ([`StrokeLayout`]: the sample layout, what each
//! sample's rows share, the texture's opacity, where the stroke's Gaussians are), and the
//! expansions on a fresh layout ([`expand`], [`expand_into`], [`expand_samples_into`]) or on
//! the layout already there ([`reexpand`]).
//!
//! Algorithm: lay out every stroke ([`super::layout`]), take each texture's opacity once per
//! stroke, then evaluate every sample and its rows ([`super::eval`]). Strokes are laid out and
//! evaluated in parallel, each into its own slice of the Gaussians.
//!
//! Behaviour: the result does not depend on the thread count; invalid strokes
//! ([`Drawing::validate`]) get no samples.
//!
//! Limits: [`expand_samples_into`] leaves the evaluation to the device, so its splats are not
//! for the CPU's [`adjoint`](fn@super::adjoint).

use super::eval::{eval_row, eval_sample, SampleEval};
use super::gaussian::Gaussian;
use super::kept::{layout_into, LayoutKey};
use super::layout::Sample;
use super::texture::sample_tex;
use crate::engine::stroke::{sigmoid, Drawing};
use rayon::prelude::*;

/// The Gaussians of a drawing and how they were made.
#[derive(Clone, Debug, Default)]
pub struct Splats {
    /// All Gaussians, stroke after stroke, each sample's rows consecutive.
    pub gaussians: Vec<Gaussian>,
    pub(super) parts: Vec<StrokeLayout>,
}

/// The sample layout of one stroke.
#[derive(Clone, Debug, Default)]
pub(super) struct StrokeLayout {
    /// The stroke the samples were laid out for, and how many evaluations have used them
    /// since (`None`: not laid out, or for an invalid stroke, which has no samples).
    pub(super) key: Option<LayoutKey>,
    pub(super) uses: u32,
    /// The stroke's centerline length when it was laid out, px.
    pub(super) laid_len: f64,
    pub(super) samples: Vec<Sample>,
    /// What each sample's rows share, as the last [`reexpand`] computed it;
    /// [`adjoint`](fn@super::adjoint) reads it instead of evaluating the frame again (a second
    /// evaluation would repeat a large part of the adjoint's work).
    pub(super) evals: Vec<SampleEval>,
    /// Index of the stroke's first Gaussian in `Splats::gaussians`, and how many it has.
    pub(super) offset: usize,
    pub(super) count: usize,
    /// `sigmoid` of each texture logit, filled by [`reexpand`] (a bilinear sample reads four
    /// cells; taking the exponentials once per stroke, not per Gaussian, saves most of the
    /// expansion's exponentials on textured strokes).
    pub(super) opacity: Vec<f64>,
}

/// Expands every stroke of `drawing` into Gaussians. Strokes must be valid
/// ([`Drawing::validate`]); invalid ones are skipped.
pub fn expand(drawing: &Drawing) -> Splats {
    let mut sp = Splats::default();
    expand_into(drawing, &mut sp);
    sp
}

/// [`expand`] into reused buffers (no allocation once they are large enough). Strokes are
/// laid out and expanded in parallel; the result does not depend on the thread count.
pub fn expand_into(drawing: &Drawing, sp: &mut Splats) {
    layout_into(drawing, sp);
    reexpand(drawing, sp);
}

/// The part of [`expand_into`] the GPU backend runs on the CPU: the sample layout (where the
/// samples sit, their rows, bands and cells, [`Splats::samples`]) and the texture's opacity,
/// but nothing of a sample that depends on the stroke's parameters (no frames, band extents,
/// masses or texture lookups) and no Gaussians (`sp.gaussians` is left empty;
/// [`Splats::gaussian_count`] says how many the rows make). Its device evaluates all of that
/// (`shaders/expansion.wgsl`) and makes the rows (`shaders/rows.wgsl`). Such splats are not for
/// [`adjoint`](fn@super::adjoint), which needs what [`expand_into`] evaluates per sample (and
/// panics without it rather than return a zero gradient).
pub fn expand_samples_into(drawing: &Drawing, sp: &mut Splats) {
    layout_into(drawing, sp);
    prepare(drawing, sp, false);
}

/// Recomputes the Gaussians of `drawing` on the sample layout already in `sp` (same samples,
/// Bézier parameters, row counts and pitches). This is the function whose exact derivative
/// [`adjoint`](fn@super::adjoint) computes; finite-difference tests perturb parameters through it.
pub fn reexpand(drawing: &Drawing, sp: &mut Splats) {
    let total = prepare(drawing, sp, true);
    evaluate(drawing, sp, total);
}

/// What every evaluation on the layout in `sp` starts with: each stroke's texture opacity and
/// where its Gaussians start; empties `sp.gaussians` and, without `evals`, what each sample's
/// rows share (so nothing stale is left for [`adjoint`](fn@super::adjoint)). Returns the
/// Gaussian count.
pub(super) fn prepare(drawing: &Drawing, sp: &mut Splats, evals: bool) -> usize {
    sp.parts
        .par_iter_mut()
        .zip(drawing.strokes.par_iter())
        .for_each(|(part, stroke)| {
            part.opacity.clear();
            part.opacity
                .extend(stroke.texture.logits.iter().map(|&l| sigmoid(l)));
            if !evals {
                part.evals.clear();
            }
        });
    let mut total = 0;
    for part in &mut sp.parts {
        part.offset = total;
        total += part.count;
    }
    sp.gaussians.clear();
    total
}

/// What the rows of each sample on the layout in `sp` share (kept for the adjoint) and its
/// rows' Gaussians (`total` of them, from [`prepare`]).
fn evaluate(drawing: &Drawing, sp: &mut Splats, total: usize) {
    sp.gaussians.resize(total, Gaussian::default());
    let mut slices: Vec<&mut [Gaussian]> = Vec::with_capacity(sp.parts.len());
    let mut rest: &mut [Gaussian] = &mut sp.gaussians;
    for part in &sp.parts {
        let (head, tail) = rest.split_at_mut(part.count);
        slices.push(head);
        rest = tail;
    }
    slices
        .into_par_iter()
        .zip(sp.parts.par_iter_mut())
        .for_each(|(out, part)| {
            let StrokeLayout {
                samples,
                evals,
                opacity,
                ..
            } = part;
            evals.clear();
            let mut k = 0;
            for smp in samples.iter() {
                let se = eval_sample(drawing, smp);
                let stroke = &drawing.strokes[smp.stroke];
                let tex = sample_tex(&stroke.texture, opacity, smp.t_norm);
                for r in 0..smp.rows {
                    out[k] = eval_row(&se, &tex, stroke, opacity, smp, drawing.density, r).g;
                    k += 1;
                }
                evals.push(se);
            }
        });
}
