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

use super::eval::{eval_row, eval_sample};
use super::gaussian::Gaussian;
use super::kept::{layout_into, relayout_into};
use super::splats::{Splats, StrokeLayout};
use super::texture::sample_tex;
use crate::engine::stroke::{sigmoid, Drawing};
use rayon::prelude::*;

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

/// [`expand_into`] on the sample layout already in `sp` where it is fresh
/// enough: a stroke keeps its samples (their normalised arc lengths `T`, rows, bands, caps) for
/// `every` evaluations in a row, as long as it is the same stroke (id) with parameter vectors
/// of the same lengths (points, width coefficients, texture cells) and closedness; other
/// strokes are laid out anew. `every` = 1 is [`expand_into`]. A kept layout
/// follows its stroke (`follow_stroke`): at each evaluation its body samples go to where their
/// `T` now is, their cells scale with the stroke's length, and every sample's rows follow its
/// band extent (up to [`ROW_HEADROOM`](super::ROW_HEADROOM) more than laid out). The Gaussians
/// are a smooth function of the parameters within an evaluation, and
/// [`adjoint`](fn@super::adjoint) its exact derivative (the layout is held fixed within an
/// evaluation either way). What a kept layout still fixes is the sample counts, the bands, the
/// bend-aware spacing of `T`, and the caps (their count and offsets in pixels) until the next
/// layout; what that costs in score is in docs/benchmarks.md. Laying out is most of the
/// expansion's time (the arc-length table, the probes of the bend-aware pitch; following needs
/// the table again, not the probes; `examples/render_cost.rs` measures both halves). Returns
/// how many strokes were laid out.
pub fn expand_kept_into(drawing: &Drawing, sp: &mut Splats, every: u32) -> usize {
    let n = relayout_into(drawing, sp, every);
    reexpand(drawing, sp);
    n
}

/// [`expand_samples_into`] on a kept layout, as
/// [`expand_kept_into`] keeps it.
pub fn expand_samples_kept_into(drawing: &Drawing, sp: &mut Splats, every: u32) -> usize {
    let n = relayout_into(drawing, sp, every);
    prepare(drawing, sp, false);
    n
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
