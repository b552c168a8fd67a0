//! linesplat: raster line art to editable cubic Bézier strokes, fitted by 2D Gaussian splatting.
//!
//! The crate is a library plus the `linesplat` binary. [`engine`] is the pure, synchronous,
//! deterministic math (stroke model, splatting, renderers, formats); it knows nothing of HTTP,
//! databases or async code and builds with `--no-default-features`. [`ffmpeg`] (feature `ffmpeg`)
//! decodes video files through the `ffmpeg` program. [`service`] (feature
//! `service`) is the HTTP service built on it. See ARCHITECTURE.md.

pub mod engine;
#[cfg(feature = "ffmpeg")]
pub mod ffmpeg;
#[cfg(feature = "service")]
pub mod service;
