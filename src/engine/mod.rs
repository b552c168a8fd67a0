//! The math core: stroke model, stroke → Gaussian splatting, renderers, the file formats, and
//! the quality metrics.
//!
//! Pure and synchronous; nothing here does I/O beyond reading and writing byte buffers, and
//! every result is deterministic for the same input.

pub mod bernstein;
pub mod clip;
pub mod export;
pub mod fit;
pub mod init;
pub mod input;
pub mod metrics;
pub mod optim;
pub mod pipeline;
pub mod render;
pub mod splat;
pub mod stroke;

pub use stroke::{Drawing, Stroke, StrokeId};
