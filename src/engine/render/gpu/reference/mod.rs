//! The CPU references of the device's kernels, one file per kernel as the kernels are named
//! (`shaders/rows.wgsl`: [`rows`], `shaders/bin.wgsl`: [`bin`]): the same results by plain
//! serial loops, which the tests hold the device to and which the kernels follow in form.
//!
//! Owns only references of the device's own steps. The f64 model of the device's expansion
//! adjoint (`shaders/adjoint.wgsl`, `stroke_grad.wgsl`) is [`crate::engine::splat::device`],
//! next to the expansion it differentiates; the renderers' ground truth (forward, loss and
//! backward) is [`crate::engine::render::cpu::reference`].
//!
//! Limits: slow by design (serial, one pass per Gaussian); for tests.

pub mod bin;
pub mod rows;

pub use bin::{reference_bins, tile_span};
pub use rows::reference_gaussians;
