//! Rendering: the [`Renderer`] trait every backend implements, the grey image type, and the
//! CPU backends.
//!
//! A renderer turns a [`Drawing`] into an image (`I = ink + (paper - ink) · Π(1 - α_g)`, order
//! independent, docs/design.md section 3) and, for fitting, returns the MSE loss against a target
//! image and its gradient with respect to every parameter of the drawing. All backends render
//! the same Gaussians (from [`crate::engine::splat`]); the CPU reference is the ground truth the
//! others are tested against. A fit may keep each stroke's sample layout for several
//! iterations ([`KeptLayout`], [`Renderer::loss_grad_kept`]): the CPU renderers and the GPU
//! backend then differentiate the loss of the kept samples.
//!
//! Limits: grey images only (ink is one colour); the loss is the plain mean squared error.

pub mod backend;
pub mod cpu;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod raster;

use crate::engine::optim::{Adam, Groups, LearningRates};
use crate::engine::splat::{DrawingGrad, Splats};
use crate::engine::stroke::Drawing;
pub use raster::GrayImage;

/// A drawing's sample layout kept across the iterations of a fit
/// ([`Renderer::loss_grad_kept`]): each stroke's samples are laid out anew every `every`
/// evaluations, or when the stroke changed shape ([`crate::engine::splat::expand_kept_into`]).
#[derive(Debug, Default)]
pub struct KeptLayout {
    pub(crate) splats: Splats,
    every: u32,
    /// The target as the GPU backend last shared it with its packs (one copy and one hash
    /// per fit, not per iteration: [`gpu::targets::SharedTarget::reuse`]).
    #[cfg(feature = "gpu")]
    pub(crate) target: Option<gpu::targets::SharedTarget>,
}

impl KeptLayout {
    /// A layout that each stroke keeps for `every` evaluations (0 and 1: a new layout every
    /// time, as [`Renderer::loss_grad`]).
    pub fn new(every: u32) -> Self {
        KeptLayout {
            every: every.max(1),
            ..KeptLayout::default()
        }
    }

    /// Evaluations a stroke's layout is used for.
    pub fn every(&self) -> u32 {
        self.every
    }

    /// Forgets the layout: the next evaluation lays out every stroke.
    pub fn clear(&mut self) {
        self.splats = Splats::default();
    }
}

/// Why a render could not run.
#[derive(Clone, Debug, thiserror::Error, PartialEq)]
pub enum RenderError {
    #[error("invalid drawing: {0}")]
    InvalidDrawing(String),
    #[error("target image is {got_w}x{got_h} but the drawing's canvas is {want_w}x{want_h}")]
    SizeMismatch {
        got_w: u32,
        got_h: u32,
        want_w: u32,
        want_h: u32,
    },
    /// The backend failed: GPU device lost, out of memory, a buffer over the device's limits.
    #[error("render backend: {0}")]
    Backend(String),
}

/// Loss of one drawing against its target, with the gradient.
#[derive(Clone, Debug)]
pub struct LossGrad {
    /// Mean squared error over all pixels, grey levels in [0, 1].
    pub loss: f64,
    pub grad: DrawingGrad,
}

/// A backend that draws drawings and differentiates the loss.
pub trait Renderer: Send + Sync {
    /// Short name for logs and metrics (`cpu-reference`, `cpu`, `gpu`).
    fn name(&self) -> &'static str;

    /// Renders the drawing at its canvas size.
    fn render(&self, drawing: &Drawing) -> Result<GrayImage, RenderError>;

    /// MSE loss against `target` and its gradient with respect to every parameter.
    fn loss_grad(&self, drawing: &Drawing, target: &GrayImage) -> Result<LossGrad, RenderError>;

    /// [`Renderer::loss_grad`] on the sample layout kept in `kept`, which this call refreshes
    /// where it is stale (see [`KeptLayout`]); `kept` must be used with one drawing only (and
    /// its later states). A backend that lays out samples overrides this; the default lays
    /// out anew.
    fn loss_grad_kept(
        &self,
        drawing: &Drawing,
        target: &GrayImage,
        kept: &mut KeptLayout,
    ) -> Result<LossGrad, RenderError> {
        let _ = kept;
        self.loss_grad(drawing, target)
    }

    /// Runs `lrs.len()` fitting iterations of `drawing` against `target` on the backend's
    /// device in one go, without coming back between them: each renders the drawing on one
    /// sample layout (laid out now into `kept` and held for all of them, as a [`KeptLayout`]
    /// of `lrs.len()` holds it), takes the loss and its gradient, and steps `adam` on the
    /// groups `on` with that iteration's learning rates (on the gradient times the pixel
    /// count, as the fit steps). Returns each iteration's loss, before its step. `None`: the
    /// backend has no such chains, or not for this drawing, and the caller iterates itself
    /// (the default; the GPU backend runs them, `gpu::context::GpuContext::chain`).
    fn fit_chain(
        &self,
        drawing: &mut Drawing,
        target: &GrayImage,
        kept: &mut KeptLayout,
        adam: &mut Adam,
        lrs: &[LearningRates],
        on: Groups,
    ) -> Option<Result<Vec<f64>, RenderError>> {
        let _ = (drawing, target, kept, adam, lrs, on);
        None
    }

    /// Renders several drawings; a backend that can batch overrides this.
    fn render_batch(&self, drawings: &[&Drawing]) -> Vec<Result<GrayImage, RenderError>> {
        drawings.iter().map(|d| self.render(d)).collect()
    }

    /// Loss and gradient of several (drawing, target) pairs; a backend that can batch
    /// overrides this (the GPU scheduler runs all active jobs' iterations in one submission).
    fn loss_grad_batch(
        &self,
        jobs: &[(&Drawing, &GrayImage)],
    ) -> Vec<Result<LossGrad, RenderError>> {
        jobs.iter().map(|(d, t)| self.loss_grad(d, t)).collect()
    }
}

/// Checks a drawing and target before rendering.
pub(crate) fn check(drawing: &Drawing, target: Option<&GrayImage>) -> Result<(), RenderError> {
    drawing.validate().map_err(RenderError::InvalidDrawing)?;
    crate::engine::splat::budget::check(drawing).map_err(RenderError::InvalidDrawing)?;
    if let Some(t) = target {
        if t.width != drawing.width || t.height != drawing.height {
            return Err(RenderError::SizeMismatch {
                got_w: t.width,
                got_h: t.height,
                want_w: drawing.width,
                want_h: drawing.height,
            });
        }
    }
    Ok(())
}
