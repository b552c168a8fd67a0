//! The library and the CLI on data each test makes, in one test binary: the renderer against
//! resvg (calibration.rs on single strokes, fidelity.rs on many kinds of drawing), gradients,
//! initialisation, fitting, the file formats, `linesplat eval`, and
//! the learned cues without ONNX Runtime, property-based fuzzing of the decoders and importers
//! (fuzz.rs), `linesplat video` on clips the tests draw (video.rs), the same strokes from a drawing
//! at 4× its resolution (scale.rs), and
//! the rule that the crate's layers point one way (layers.rs).
//!
//! Needs no service, no device and no runtime library. The learned-cue tests here check the
//! errors for a missing or broken ONNX Runtime, which are deterministic only in a process that
//! never loads one: the tests that load it are their own binary (tests/learned_onnx).

#[path = "../support/mod.rs"]
mod support;

mod calibration;
mod eval;
mod fidelity;
mod fit;
mod formats;
mod fuzz;
mod gradients;
mod init;
mod layers;
mod learned_cues;
mod scale;
mod video;
mod width;
