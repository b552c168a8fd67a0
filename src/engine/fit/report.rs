//! What a fit tells its caller: a [`Progress`] report every iteration (with a preview of the
//! drawing every [`PREVIEW_EVERY`] iterations), the [`FitReport`] at the end with its
//! [`StopReason`], and the [`FitError`] it may fail with.
//!
//! Limits: the losses are the renderer's plain MSE at the stage's resolution (the coarse
//! stage's at half resolution); the final [`FitReport::loss`] is of the final drawing at full
//! resolution.

use super::{Mode, Stage};
use crate::engine::render::RenderError;
use crate::engine::stroke::Drawing;
use std::time::Duration;

/// One progress report (sent every iteration).
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    pub stage: Stage,
    /// Iteration within the stage, from 1.
    pub iteration: u32,
    /// The stage's iteration cap.
    pub iterations: u32,
    /// MSE of the iteration's render.
    pub loss: f64,
    pub strokes: usize,
    pub elapsed: Duration,
    /// The drawing as it stands, in the input's coordinates, every [`PREVIEW_EVERY`]
    /// iterations (and on the last of a stage); `None` otherwise.
    pub preview: Option<Drawing>,
}

/// Iterations between the drawings handed out in [`Progress::preview`].
pub const PREVIEW_EVERY: u32 = 10;

/// Why the fit stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// Every stage ran to its iteration cap or converged.
    Done,
    /// The time cap was reached.
    TimeLimit,
    /// The progress callback asked to stop.
    Cancelled,
}

/// What a fit did.
#[derive(Clone, Debug, PartialEq)]
pub struct FitReport {
    pub mode: Mode,
    /// Iterations run at half resolution.
    pub coarse_iterations: u32,
    /// Iterations run per stage at full resolution (geometry, texture).
    pub iterations: [u32; 2],
    /// Iterations of the full-resolution refinement after a fit at a working resolution
    /// ([`super::refine`]; 0 when the fit ran at the input's resolution).
    pub refine_iterations: u32,
    pub initial_loss: f64,
    /// MSE of the final drawing.
    pub loss: f64,
    pub pruned: usize,
    pub added: usize,
    pub removed_points: usize,
    pub stopped: StopReason,
    pub elapsed: Duration,
}

impl FitReport {
    /// The report of a fit that did not run.
    pub fn skipped(mode: Mode, loss: f64, cancelled: bool) -> Self {
        FitReport {
            mode,
            coarse_iterations: 0,
            iterations: [0, 0],
            refine_iterations: 0,
            initial_loss: loss,
            loss,
            pruned: 0,
            added: 0,
            removed_points: 0,
            stopped: if cancelled {
                StopReason::Cancelled
            } else {
                StopReason::Done
            },
            elapsed: Duration::ZERO,
        }
    }

    pub fn total_iterations(&self) -> u32 {
        self.coarse_iterations + self.iterations[0] + self.iterations[1] + self.refine_iterations
    }
}

/// Errors of a fit.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FitError {
    #[error(transparent)]
    Render(#[from] RenderError),
}
