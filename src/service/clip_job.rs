//! A worker's run of a clip job: its uploaded parts read back from the blob store, decoded
//! to frames ([`crate::service::clip_input`], as at submission), fitted as one set of tracked
//! strokes ([`crate::engine::clip::sequence::fit_clip`]) and exported as the clip JSON
//! (`clip`) and its animated SVG (`svg`). The lease, fencing, retries and the end of the job
//! are the image worker's ([`super::worker`]).
//!
//! Progress: a `progress` event at each frame (throttled by `--progress-interval`, always at a
//! change of stage and at the last frame), with `stage` (`keyframe` or `track`), `frame`,
//! `frames`, `keyframes`, `strokes`, `worst_psnr`, and `iteration` / `iterations` counting
//! frames (so a client that draws a bar from those works for both kinds); a `preview` event
//! with each new reference drawing (stage `keyframe`) and the first frame's drawing at the end
//! (stage `final`).
//!
//! Cancellation: a cancel or shutdown stops the fit within one iteration of the keyframe's
//! vectorize or the frame's fit that is running (the flag is [`ClipOptions::cancel`]).
//!
//! Limits: crash safety is the image jobs': a clip that was running when its process died runs
//! again from its first frame (nothing of a clip fit is kept between attempts).

use super::clip_input::{self, ClipInfo};
use super::jobs::{stop_str, ResolvedOptions};
use super::run::{input_part_key, panicked, preview_json, queue_ms, Note, RunFlags, RunResult};
use super::Shared;
use crate::engine::clip::sequence::{self, ClipOptions, ClipProgress};
use crate::engine::clip::{format, svg};
use crate::engine::fit::StopReason;
use serde_json::json;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// Runs the clip job `row` (its `clip` column is set).
pub(super) async fn run(
    shared: &Arc<Shared>,
    row: &super::store::JobRow,
    flags: Arc<RunFlags>,
    tx: mpsc::Sender<Note>,
) -> RunResult {
    let info: ClipInfo = match row.clip.as_deref().map(serde_json::from_str) {
        Some(Ok(i)) => i,
        _ => return RunResult::Failed("internal_error", "the stored clip is unreadable".into()),
    };
    let opts: ResolvedOptions = match serde_json::from_str(&row.options) {
        Ok(o) => o,
        Err(e) => return RunResult::Failed("internal_error", format!("stored options: {e}")),
    };
    let mut parts = Vec::with_capacity(info.parts);
    for k in 0..info.parts {
        match shared.blobs.get(&input_part_key(&row.id, k)).await {
            Ok(b) => parts.push(b),
            Err(e) => {
                return RunResult::Failed(
                    "input_missing",
                    format!("part {k} of the uploaded clip cannot be read: {e}"),
                )
            }
        }
    }
    let limits = shared.config.clip_limits;
    let (ffmpeg, tmp) = (
        shared.config.ffmpeg.clone(),
        shared.config.data_dir.join("tmp"),
    );
    let renderer = shared.renderer.clone();
    let interval = shared.config.progress_interval;
    let (attempt, queued) = (row.attempts, queue_ms(row));
    let id = row.id.clone();
    let task = tokio::task::spawn_blocking(move || {
        let mut frames = match clip_input::decode(&parts, &limits, ffmpeg.as_deref(), &tmp) {
            Ok(f) => f,
            Err(e) => return RunResult::Failed("clip_undecodable", e.to_string()),
        };
        // The frames are all that is fitted from here: the encoded parts go.
        drop(parts);
        if opts.fps.is_some() {
            frames.fps = opts.fps;
        }
        let time_limit = Duration::try_from_secs_f64(opts.time_limit).ok();
        let mut vectorize = opts.to_vectorize(None);
        vectorize.time_limit = time_limit;
        let co = ClipOptions {
            vectorize,
            iterations: opts.iterations,
            time_limit,
            cancel: Some(flags.stop_flag()),
            ..ClipOptions::default()
        };
        let run_start = Instant::now();
        let mut last_sent: Option<(Instant, &'static str)> = None;
        let mut previews = 0;
        let mut on_progress = |p: &ClipProgress| {
            if flags.stopped() {
                return ControlFlow::Break(());
            }
            let now = Instant::now();
            if p.keyframes > previews {
                if let Some(d) = &p.reference {
                    if tx
                        .try_send(Note::Preview(preview_json(d, "keyframe")))
                        .is_ok()
                    {
                        previews = p.keyframes;
                    }
                }
            }
            // A change of stage and the last frame are always told (waiting for room in the
            // channel); other frames only past the interval, and dropped when it is full.
            let must =
                last_sent.is_none_or(|(_, stage)| stage != p.stage) || p.frame + 1 == p.frames;
            let due = must || last_sent.is_some_and(|(t, _)| now - t >= interval);
            let note = || Note::Progress(progress_json(p, now - run_start));
            let sent = if must {
                tx.blocking_send(note()).is_ok()
            } else {
                due && tx.try_send(note()).is_ok()
            };
            if sent {
                last_sent = Some((now, p.stage));
            }
            ControlFlow::Continue(())
        };
        let (clip, report) =
            match sequence::fit_clip(&frames, &co, renderer.as_ref(), &mut on_progress) {
                Ok(r) => r,
                Err(e) => return RunResult::Failed("vectorize_failed", e.to_string()),
            };
        let stopped = flags.stopped();
        let reason = if stopped {
            StopReason::Cancelled
        } else if report.stopped_early {
            StopReason::TimeLimit
        } else {
            StopReason::Done
        };
        let n = report.psnr.len().max(1) as f64;
        let finite = |v: f64| if v.is_finite() { json!(v) } else { json!(null) };
        let metrics = json!({
            "kind": "clip",
            "mode": report.mode.as_str(),
            "frames": clip.frames.len(),
            "fps": clip.fps,
            "strokes": report.strokes,
            "keyframes": report.keyframes,
            "psnr": finite(report.psnr.iter().sum::<f64>() / n),
            "worst_psnr": finite(report.psnr.iter().copied().fold(f64::INFINITY, f64::min)),
            "frame_psnr": report.psnr.iter().map(|v| finite(*v)).collect::<Vec<_>>(),
            "stopped": stop_str(reason),
            "seconds": report.elapsed.as_secs_f64(),
            "queue_seconds": queued as f64 / 1000.0,
            "attempt": attempt,
        });
        let mut files = Vec::new();
        if !stopped {
            if !clip.frames.is_empty() {
                let _ = tx.blocking_send(Note::Preview(preview_json(&clip.frame(0), "final")));
            }
            for f in &opts.outputs {
                match f.as_str() {
                    "clip" => files.push(("clip".into(), format::to_json(&clip).into_bytes())),
                    _ => files.push(("svg".into(), svg::to_animated_svg(&clip).into_bytes())),
                }
            }
        }
        RunResult::Done {
            metrics,
            stopped,
            files,
        }
    });
    task.await.unwrap_or_else(|e| panicked(&id, e))
}

/// A clip's `progress` event (see the module doc).
fn progress_json(p: &ClipProgress, elapsed: Duration) -> String {
    json!({
        "stage": p.stage,
        "frame": p.frame,
        "frames": p.frames,
        "iteration": p.frame,
        "iterations": p.frames,
        "keyframes": p.keyframes,
        "strokes": p.strokes,
        "worst_psnr": if p.worst_psnr.is_finite() { json!(p.worst_psnr) } else { json!(null) },
        "elapsed": elapsed.as_secs_f64(),
    })
    .to_string()
}
