//! What every run of a job shares, whichever kind it is (an image, [`super::worker`]; a clip,
//! [`super::clip_job`]): the stop flag and its cause ([`RunFlags`]), the notes a fit sends
//! to the progress writer ([`Note`]), what a run produced ([`RunResult`]), the preview
//! event's data, and the blob keys of a job's files.
//!
//! Limits: a run's files are named by format; one file per format.

use crate::engine::export;
use crate::engine::Drawing;
use crate::service::store::JobRow;
use serde_json::json;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Why a running fit was told to stop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum StopCause {
    None = 0,
    /// The client canceled (or deleted) the job.
    Canceled = 1,
    /// The service is shutting down: hand the job back.
    Shutdown = 2,
    /// The lease was lost: another worker owns the job now.
    LeaseLost = 3,
}

/// The stop flag of one running job.
#[derive(Debug, Default)]
pub struct RunFlags {
    /// Shared with a clip fit, which polls it inside each frame's fit.
    stop: Arc<AtomicBool>,
    cause: AtomicU8,
}

impl RunFlags {
    /// Asks the fit to stop; the first cause given wins.
    pub fn stop(&self, cause: StopCause) {
        let _ = self.cause.compare_exchange(
            StopCause::None as u8,
            cause as u8,
            Ordering::SeqCst,
            Ordering::SeqCst,
        );
        self.stop.store(true, Ordering::SeqCst);
    }

    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// The stop flag itself, for a fit that polls it.
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    pub fn cause(&self) -> StopCause {
        match self.cause.load(Ordering::SeqCst) {
            1 => StopCause::Canceled,
            2 => StopCause::Shutdown,
            3 => StopCause::LeaseLost,
            _ => StopCause::None,
        }
    }
}

/// Blob keys of a job.
pub fn input_key(id: &str) -> String {
    format!("jobs/{id}/input")
}
/// Part `k` of a clip's upload of several `file` parts (part 0 is [`input_key`]).
pub fn input_part_key(id: &str, k: usize) -> String {
    if k == 0 {
        input_key(id)
    } else {
        format!("jobs/{id}/input-{k:05}")
    }
}
pub fn init_key(id: &str) -> String {
    format!("jobs/{id}/init.json")
}
pub fn result_key(id: &str, format: &str) -> String {
    match format {
        "svg" => format!("jobs/{id}/result.svg"),
        "json" => format!("jobs/{id}/result.json"),
        "clip" => format!("jobs/{id}/result.clip.json"),
        _ => format!("jobs/{id}/result.brush.png"),
    }
}

/// A message from the fit thread to the progress writer.
pub enum Note {
    Progress(String),
    Preview(String),
}

/// Shortest time between two mid-fit `preview` events of a job.
pub const PREVIEW_INTERVAL: Duration = Duration::from_millis(500);

pub fn preview_json(d: &Drawing, stage: &str) -> String {
    // Progress snapshots draw textures flat (no masks to bake at every stage).
    let flat = export::SvgOptions {
        texture: export::SvgTexture::MeanOpacity,
    };
    json!({"stage": stage, "strokes": d.strokes.len(), "svg": export::to_svg_with(d, &flat)})
        .to_string()
}

/// What the blocking part of a job produced.
pub enum RunResult {
    /// The fit ended: its metrics (the job resource's `metrics`), whether it was stopped by
    /// [`RunFlags`] (nothing to store then), and its exported files (format, bytes).
    Done {
        metrics: serde_json::Value,
        stopped: bool,
        files: Vec<(String, Vec<u8>)>,
    },
    Failed(&'static str, String),
}

/// How long the job waited in the queue before its first run, ms.
pub fn queue_ms(row: &JobRow) -> i64 {
    row.started_at.unwrap_or(row.created_at) - row.created_at
}

/// The panic of a job's blocking task, logged, as the job's failure.
pub fn panicked(id: &str, e: tokio::task::JoinError) -> RunResult {
    tracing::error!(job = %id, error = %e, "the fit panicked");
    RunResult::Failed(
        "internal_error",
        "the fit stopped on an internal error; it has been logged".into(),
    )
}
