//! What an expansion keeps of a drawing: the Gaussians, and per stroke its sample layout and
//! what the adjoint and the GPU backend read of it.
//!
//! Owns: [`Splats`], its per-stroke part [`StrokeLayout`], and [`LayoutKey`] (what a kept layout
//! must match to be reused). Made by [`super::expansion`], laid out by [`super::kept`], read by
//! [`super::adjoint`] and [`super::device`].
//!
//! Limits: plain data; a `Splats` is valid only for the drawing it was expanded from.

use super::eval::SampleEval;
use super::gaussian::Gaussian;
use super::layout::Sample;
use crate::engine::stroke::Stroke;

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

/// What of a stroke a kept sample layout must match to be reused for it
/// ([`expand_kept_into`]): the stroke and the lengths of its parameter vectors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct LayoutKey {
    id: crate::engine::stroke::StrokeId,
    points: usize,
    width: usize,
    texture: (usize, usize),
    closed: bool,
}

impl LayoutKey {
    pub(super) fn of(s: &Stroke) -> Self {
        LayoutKey {
            id: s.id,
            points: s.points.len(),
            width: s.width.len(),
            texture: (s.texture.rows, s.texture.cols),
            closed: s.closed,
        }
    }
}
