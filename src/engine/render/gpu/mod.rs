//! The GPU backend (feature `gpu`): [`GpuRenderer`], a [`Renderer`] on wgpu whose kernels are
//! the WGSL files in `shaders/` (the rows of the stroke → Gaussian expansion, tile binning
//! with prefix sums, forward compositing over 8×8 tiles, per-pixel loss and gradient image,
//! backward gather per (Gaussian, tile), reduction per Gaussian, the expansion's adjoint per
//! sample and its sums per stroke, and the Adam step).
//!
//! One device per process ([`GpuRenderer::shared`]). A scheduler thread owns it
//! ([`scheduler`]): every `loss_grad` / `render` call, from any thread, becomes a request; the
//! scheduler gathers the requests that arrive while it is busy or within a short window
//! (closed early once every caller expected back is waiting; it grows with the device time of
//! the last batch and the callers' turnaround, up to 1 s) and runs them as one batch: the
//! drawings packed as layers of one set of buffers, one submission, one read-back, so N small
//! jobs cost about one dispatch. Batches are split where they would exceed the device's buffer
//! limits; a single drawing over the limits gets a [`RenderError::Backend`] before anything is
//! allocated.
//!
//! The expansion is split at its samples: the caller's thread lays out the centerline samples
//! ([`splat::expand_samples_into`], so callers expand in parallel), and the device makes each
//! sample's rows of Gaussians (`shaders/rows.wgsl`), bins them into tiles (`bin.wgsl`), pulls
//! their gradients back to each sample's frame and from there to control points and the width
//! (`adjoint.wgsl`), and sums those per stroke (`stroke_grad.wgsl`), so only the strokes'
//! gradients come back ([`pack::unpack_grad`]; the CPU model of the device's adjoint is
//! [`splat::device`], of its rows and binning [`reference`]). Everything of a sample that
//! depends on the strokes' parameters is evaluated there (`expansion.wgsl`): its frame from the
//! stroke's control points, its band extent from the width polynomial and the band calibration
//! (a table uploaded once per device), its mass and its texture lookup from `k`, `d` and the
//! texture (all in the stroke's table), so 28 bytes per sample go up (what the layout fixed of
//! it, 16, and where it sits on its stroke, 12), not 24 per Gaussian. What stays on the CPU: the
//! sample layout (where the samples sit, their bands, rows and cells; the tile entries are
//! bounded by each band's largest scale, [`bound`]), and, on a fresh layout every iteration (the
//! fit's default), the Adam update (in [`crate::engine::fit`]).
//!
//! With a layout kept for N iterations the fit hands them to [`Renderer::fit_chain`]: a chain
//! request, run with the other chains of its length that arrive with it as one batch
//! ([`context::GpuContext::chains`]), steps on the device (`shaders/adam.wgsl`, [`adam_pack`])
//! and reads back once per N iterations. [`Renderer::loss_grad_kept`] keeps each stroke's
//! layout for several calls ([`splat::expand_samples_kept_into`]; not in `loss_grad_batch`,
//! whose jobs carry no layouts), which leaves little but the texture's opacity to the CPU on
//! calls that reuse a layout (`examples/render_cost.rs` measures it). A fit's iterations share
//! one copy of its target ([`targets::SharedTarget`], kept in its
//! [`KeptLayout`](crate::engine::render::KeptLayout)): hashed once, and found in the device's
//! target cache by pointer. The strokes' gradients are read back every iteration outside
//! chains; targets stay on the device across iterations ([`targets`]). Packs and expansions are
//! pooled ([`pool`]): the scheduler hands each job's pack back after its batch and callers
//! refill it ([`pack::JobPack::refill`]), since fresh vectors of that size cost more in page
//! faults than the packing itself.
//!
//! Errors: a device loss, out-of-memory or validation error fails the batch it hit with a
//! [`RenderError::Backend`] naming it; after a device loss every later call runs on the CPU
//! renderer ([`CpuRenderer`](crate::engine::render::cpu::CpuRenderer)) and a warning is
//! logged, so the process keeps serving.
//!
//! Modules: [`renderer`] (the [`Renderer`], the caller's side), [`scheduler`] (the thread that
//! owns the device and batches the requests), [`pool`] (packs and expansions kept for reuse),
//! [`pack`] (one drawing for the device), [`batch`] (packs as one batch), [`bound`] (the
//! tile-entry bound), [`targets`] (targets kept on the device), [`adam_pack`] (parameters and
//! optimiser state in the device's layout), [`layout`] (the structs shared with WGSL and the
//! kernels' sources), [`context`] (the device: buffers, dispatches, read-back, Adam steps and
//! chains) and [`reference`] (the CPU references of the kernels).
//!
//! [`Renderer`]: crate::engine::render::Renderer
//! [`Renderer::fit_chain`]: crate::engine::render::Renderer::fit_chain
//! [`Renderer::loss_grad_kept`]: crate::engine::render::Renderer::loss_grad_kept
//! [`RenderError::Backend`]: crate::engine::render::RenderError::Backend
//! [`splat::expand_samples_into`]: crate::engine::splat::expand_samples_into
//! [`splat::expand_samples_kept_into`]: crate::engine::splat::expand_samples_kept_into
//! [`splat::device`]: crate::engine::splat::device

pub mod adam_pack;
pub mod batch;
pub mod bound;
pub mod context;
pub mod layout;
pub mod pack;
mod pool;
pub mod reference;
mod renderer;
mod scheduler;
pub mod targets;

pub use renderer::GpuRenderer;
pub use scheduler::{Stats, DEFAULT_WINDOW};
