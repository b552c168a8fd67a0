//! The worker pool: each worker claims the oldest queued job with a lease, renews the lease
//! while it runs (heartbeat), runs the pipeline on the blocking pool with the shared renderer,
//! streams throttled progress into the event log, and ends the job in one transaction with its
//! results. Also the lease reaper (expired leases back to the queue) and the retention sweeper.
//!
//! Cancellation: the progress callback checks an `AtomicBool` every iteration, so a cancel
//! (from the API in this process, or seen by the heartbeat in the database) stops the fit
//! within one iteration. The same flag stops fits at the end of the shutdown grace period;
//! those jobs are handed back to the queue without using up an attempt. A worker that loses
//! its lease stops and writes nothing (the store fences every write by lease token).
//!
//! The database going away: heartbeats and progress notes that fail are logged (progress is
//! dropped while the database cannot be reached) and the fit goes on; its end is retried until
//! the database is back ([`finish_with_retry`]). If the lease expired meanwhile and another
//! claim won, the fence makes this run's end a no-op and the job's next run records it.
//!
//! Results are written to the blob store (temp file + rename) before the transaction that
//! marks the job succeeded records them; a crash in between leaves unreferenced files that
//! the sweeper removes, never a succeeded job without its results.
//!
//! Previews: the pipeline hands out the drawing after the initialisation and every
//! [`crate::engine::fit::PREVIEW_EVERY`] iterations; `preview` events send it as SVG at most
//! once per [`PREVIEW_INTERVAL`], plus the start drawing of a resume job and the final one.

use super::blobs::BlobStore;
use super::clock::now_ms;
use super::jobs::{metrics_json, ResolvedOptions};
use super::store::{is_unavailable, Finish, Heartbeat, JobRow};
use super::Shared;
use crate::engine::export;
use crate::engine::fit::{Progress, Stage, StopReason};
use crate::engine::input::decode_image;
use crate::engine::pipeline;
use crate::engine::Drawing;
use serde_json::json;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

pub use super::run::{
    init_key, input_key, input_part_key, result_key, RunFlags, StopCause, PREVIEW_INTERVAL,
};
use super::run::{panicked, preview_json, queue_ms, Note, RunResult};

/// One worker: claim, run, repeat, until shutdown.
pub async fn worker_loop(shared: Arc<Shared>, n: usize) {
    let mut shutdown = shared.shutdown_rx();
    loop {
        if *shutdown.borrow() {
            break;
        }
        let token = uuid::Uuid::new_v4().to_string();
        match shared.store.claim(&token, shared.config.lease).await {
            Ok(Some((row, evs))) => {
                super::crashpoint::hit("claimed");
                shared.hub.publish(&evs);
                if row.attempts == 1 {
                    shared.metrics.queue_wait.observe(Duration::from_millis(
                        (now_ms() - row.created_at).max(0) as u64,
                    ));
                }
                tracing::info!(worker = n, job = %row.id, attempt = row.attempts, "job claimed");
                run_job(&shared, row, token).await;
            }
            Ok(None) => {
                tokio::select! {
                    _ = shared.wake.notified() => {}
                    _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                    _ = shutdown.changed() => {}
                }
            }
            Err(e) => {
                tracing::error!(worker = n, error = %e, "claiming a job failed");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
}

/// A progress event; `elapsed` is measured from the start of the run (the pipeline's own
/// clock restarts with the fit).
fn progress_json(p: &Progress, elapsed: Duration) -> String {
    json!({
        "stage": p.stage.as_str(),
        "iteration": p.iteration,
        "iterations": p.iterations,
        "loss": if p.loss.is_finite() { json!(p.loss) } else { json!(null) },
        "strokes": p.strokes,
        "elapsed": elapsed.as_secs_f64(),
    })
    .to_string()
}

async fn load_inputs(
    shared: &Shared,
    row: &JobRow,
) -> Result<(Vec<u8>, Option<Drawing>), (&'static str, String)> {
    let input = shared.blobs.get(&input_key(&row.id)).await.map_err(|e| {
        (
            "input_missing",
            format!("the uploaded image cannot be read: {e}"),
        )
    })?;
    let init = if row.has_init {
        let b = shared.blobs.get(&init_key(&row.id)).await.map_err(|e| {
            (
                "input_missing",
                format!("the start drawing cannot be read: {e}"),
            )
        })?;
        Some(
            export::read_drawing(&b)
                .map_err(|e| ("invalid_init", format!("the start drawing: {e}")))?,
        )
    } else {
        None
    };
    Ok((input, init))
}

async fn run_job(shared: &Arc<Shared>, row: JobRow, token: String) {
    let started = Instant::now();
    let id = row.id.clone();
    let flags = Arc::new(RunFlags::default());
    shared.register(&id, flags.clone());
    if row.cancel_requested {
        flags.stop(StopCause::Canceled);
    }
    // Heartbeat: renew the lease, notice cancels made elsewhere, stop on a lost lease.
    let hb = {
        let shared = shared.clone();
        let (id, token, flags) = (id.clone(), token.clone(), flags.clone());
        tokio::spawn(async move {
            let every = shared.config.lease / 3;
            loop {
                tokio::time::sleep(every).await;
                match shared
                    .store
                    .heartbeat(&id, &token, shared.config.lease)
                    .await
                {
                    Ok(Heartbeat::Renewed { cancel_requested }) => {
                        if cancel_requested {
                            flags.stop(StopCause::Canceled);
                        }
                    }
                    Ok(Heartbeat::Lost) => {
                        tracing::warn!(job = %id, "lease lost; stopping this run");
                        flags.stop(StopCause::LeaseLost);
                        break;
                    }
                    Err(e) => tracing::warn!(job = %id, error = %e, "heartbeat failed"),
                }
            }
        })
    };
    // Progress writer: commits each note as an event, then publishes it.
    let (tx, mut rx) = mpsc::channel::<Note>(16);
    let writer = {
        let shared = shared.clone();
        let (id, token) = (id.clone(), token.clone());
        tokio::spawn(async move {
            let mut quiet_until: Option<Instant> = None;
            while let Some(note) = rx.recv().await {
                let (kind, data) = match note {
                    Note::Progress(d) => ("progress", d),
                    Note::Preview(d) => ("preview", d),
                };
                if quiet_until.is_some_and(|t| Instant::now() < t) {
                    continue;
                }
                match shared.store.record(&id, &token, kind, &data).await {
                    Ok(Some(ev)) => shared.hub.publish(&[ev]),
                    Ok(None) => {}
                    Err(e) => {
                        tracing::warn!(job = %id, error = %e, "writing progress failed");
                        // Progress is best effort: while the database cannot be reached, drop
                        // notes rather than queue waits on it, so the end of the job is not
                        // held up behind them.
                        if is_unavailable(&e) {
                            quiet_until = Some(Instant::now() + PROGRESS_PAUSE);
                        }
                    }
                }
            }
        })
    };
    // Held until the run has ended; a run stopped while it waited stops at its first step.
    let memory = reserve_memory(shared, &row, &flags, &tx).await;
    let result = if row.clip.is_some() {
        super::clip_job::run(shared, &row, flags.clone(), tx).await
    } else {
        match load_inputs(shared, &row).await {
            Err((code, detail)) => {
                drop(tx);
                RunResult::Failed(code, detail)
            }
            Ok((input, init)) => run_blocking(shared, &row, input, init, flags.clone(), tx).await,
        }
    };
    drop(memory);
    let _ = writer.await;
    hb.abort();
    let cause = flags.cause();
    let finish = match result {
        RunResult::Failed(code, detail) => Some(Finish::Failed {
            code: code.to_string(),
            detail,
            metrics: None,
        }),
        RunResult::Done {
            mut metrics,
            stopped,
            files,
        } => {
            // The backend that ran the fit (`cpu`, `gpu`), as chosen by `--backend`.
            metrics["renderer"] = json!(shared.renderer.name());
            let metrics = metrics.to_string();
            if stopped {
                match cause {
                    StopCause::Shutdown => {
                        match shared.store.release(&id, &token).await {
                            Ok(Some(evs)) => shared.hub.publish(&evs),
                            Ok(None) => {}
                            Err(e) => tracing::error!(job = %id, error = %e, "release failed"),
                        }
                        tracing::info!(job = %id, "job handed back to the queue at shutdown");
                        None
                    }
                    StopCause::LeaseLost => None,
                    StopCause::Canceled | StopCause::None => Some(Finish::Canceled {
                        metrics: Some(metrics),
                    }),
                }
            } else {
                match store_results(shared.blobs.as_ref(), &id, files).await {
                    Ok(formats) => Some(Finish::Succeeded {
                        metrics,
                        results: json!(formats).to_string(),
                    }),
                    Err(e) => {
                        // A full disk or a refused write: the job fails now, saying why,
                        // rather than running again into the same wall. Results written before
                        // the failing one stay invisible (only a succeeded job lists results)
                        // and go with the job when it is deleted or swept.
                        tracing::error!(job = %id, error = %e, "storing results failed");
                        Some(Finish::Failed {
                            code: "storage_failed".into(),
                            detail: format!("the results could not be stored: {e}"),
                            metrics: Some(metrics),
                        })
                    }
                }
            }
        }
    };
    if let Some(f) = finish {
        match finish_with_retry(shared, &id, &token, &f).await {
            Ok(Some((status, evs))) => {
                shared.hub.publish(&evs);
                shared.webhook_wake.notify_one();
                shared.metrics.inc(&format!(
                    "linesplat_jobs_finished_total{{status=\"{status}\"}}"
                ));
                tracing::info!(job = %id, status = %status, seconds = started.elapsed().as_secs_f64(), "job finished");
            }
            Ok(None) => {
                // Not ours any more. If the job was deleted meanwhile, drop what we wrote.
                if let Ok(false) = shared.store.exists(&id).await {
                    let _ = shared.blobs.delete_prefix(&format!("jobs/{id}")).await;
                }
                tracing::info!(job = %id, "run ended without the lease; nothing recorded");
            }
            Err(e) => tracing::error!(job = %id, error = %e, "recording the end of a job failed"),
        }
    }
    shared.metrics.job_duration.observe(started.elapsed());
    shared.unregister(&id);
}

/// The memory `row`'s run may take, MiB ([`pipeline::memory_estimate`]; a clip's decoded
/// frames, 4 bytes a pixel each, on top).
pub fn memory_mib(row: &JobRow) -> u64 {
    let (w, h) = (
        u32::try_from(row.width).unwrap_or(u32::MAX),
        u32::try_from(row.height).unwrap_or(u32::MAX),
    );
    let frames = row
        .clip
        .as_deref()
        .and_then(|c| serde_json::from_str::<serde_json::Value>(c).ok())
        .and_then(|c| c["frames"].as_u64())
        .unwrap_or(0);
    let bytes = pipeline::memory_estimate(w, h)
        .saturating_add(frames.saturating_mul(4 * u64::from(w) * u64::from(h)));
    bytes.div_ceil(1 << 20)
}

/// Reserves `row`'s memory ([`memory_mib`], all of the budget for a job larger than it) from
/// the fits' budget, waiting in turn while running jobs hold it. Waiting ends when the run is
/// stopped (cancel, shutdown, lost lease): the run then stops at its first step. `None` without
/// a budget.
async fn reserve_memory<'a>(
    shared: &'a Shared,
    row: &JobRow,
    flags: &RunFlags,
    tx: &mpsc::Sender<Note>,
) -> Option<tokio::sync::SemaphorePermit<'a>> {
    let sem = shared.fit_memory.as_ref()?;
    let budget = shared.config.fit_memory_mb?;
    let want = memory_mib(row).clamp(1, budget.clamp(1, u64::from(u32::MAX))) as u32;
    let acquire = sem.acquire_many(want);
    tokio::pin!(acquire);
    let mut waited = false;
    loop {
        tokio::select! {
            permit = &mut acquire => {
                if waited {
                    tracing::info!(job = %row.id, mib = want, "memory reserved; the job runs");
                }
                return permit.ok();
            }
            _ = tokio::time::sleep(MEMORY_POLL) => {
                if !waited {
                    tracing::info!(job = %row.id, mib = want, "waiting for memory held by running jobs");
                    // Told once, so the job's progress says why a running job has not started.
                    let _ = tx.try_send(Note::Progress(waiting_json()));
                    waited = true;
                }
                if flags.stopped() {
                    return None;
                }
            }
        }
    }
}

/// The progress of a job waiting for its memory ([`reserve_memory`]): stage `waiting`, nothing
/// fitted yet.
fn waiting_json() -> String {
    json!({
        "stage": "waiting",
        "iteration": 0,
        "iterations": 0,
        "loss": null,
        "strokes": 0,
        "elapsed": 0.0,
    })
    .to_string()
}

/// How often a job waiting for memory looks whether it was stopped.
const MEMORY_POLL: Duration = Duration::from_millis(100);

/// How long the progress writer drops notes after the database could not be reached.
pub const PROGRESS_PAUSE: Duration = Duration::from_secs(1);
/// First and longest wait between two tries to record the end of a job while the database
/// cannot be reached (the wait doubles in between).
pub const FINISH_RETRY_FIRST: Duration = Duration::from_millis(250);
pub const FINISH_RETRY_MAX: Duration = Duration::from_secs(5);

/// [`crate::service::store::Store::finish`], tried again while the database cannot be reached:
/// a fit that ended during an outage is recorded once the database is back, rather than run
/// again after its lease expires. It gives up at shutdown; the job is then still running in
/// the database and its expired lease queues it again. Retrying is safe: the write is one
/// transaction fenced by the lease token, so a try that did commit makes the next one a no-op.
async fn finish_with_retry(
    shared: &Shared,
    id: &str,
    token: &str,
    f: &Finish,
) -> Result<Option<(String, Vec<crate::service::store::StoredEvent>)>, sqlx::Error> {
    let mut shutdown = shared.shutdown_rx();
    let mut wait = FINISH_RETRY_FIRST;
    loop {
        match shared.store.finish(id, token, f).await {
            Err(e) if is_unavailable(&e) && !*shutdown.borrow() => {
                tracing::warn!(job = %id, error = %e, retry_in = ?wait, "recording the end of a job failed; retrying");
                shared.metrics.inc("linesplat_job_finish_retries_total");
                tokio::select! {
                    _ = tokio::time::sleep(wait) => {}
                    _ = shutdown.changed() => {}
                }
                wait = (wait * 2).min(FINISH_RETRY_MAX);
            }
            r => return r,
        }
    }
}

async fn store_results(
    blobs: &dyn BlobStore,
    id: &str,
    files: Vec<(String, Vec<u8>)>,
) -> std::io::Result<Vec<String>> {
    let mut formats = Vec::new();
    for (format, bytes) in files {
        blobs.put(&result_key(id, &format), bytes).await?;
        super::crashpoint::hit("result-written");
        formats.push(format);
    }
    Ok(formats)
}

async fn run_blocking(
    shared: &Arc<Shared>,
    row: &JobRow,
    input: Vec<u8>,
    init: Option<Drawing>,
    flags: Arc<RunFlags>,
    tx: mpsc::Sender<Note>,
) -> RunResult {
    let opts: ResolvedOptions = match serde_json::from_str(&row.options) {
        Ok(o) => o,
        Err(e) => return RunResult::Failed("internal_error", format!("stored options: {e}")),
    };
    let limits = shared.config.input_limits;
    let renderer = shared.renderer.clone();
    let metrics = shared.metrics.clone();
    let interval = shared.config.progress_interval;
    let id = row.id.clone();
    let (attempt, queue_ms) = (row.attempts, queue_ms(row));
    let task = tokio::task::spawn_blocking(move || {
        let img = match decode_image(&input, &limits) {
            Ok(i) => i,
            Err(e) => return RunResult::Failed("image_undecodable", e.to_string()),
        };
        if let Some(d) = &init {
            let _ = tx.blocking_send(Note::Preview(preview_json(d, "start")));
        }
        let vo = opts.to_vectorize(init);
        let run_start = Instant::now();
        let mut last_sent: Option<(Instant, Stage)> = None;
        let mut last_call = Instant::now();
        let mut last_preview: Option<Instant> = None;
        let mut on_progress = |p: &Progress| {
            let now = Instant::now();
            if p.stage != Stage::Init {
                metrics.iteration_duration.observe(now - last_call);
            }
            last_call = now;
            if flags.stopped() {
                return ControlFlow::Break(());
            }
            if let Some(d) = &p.preview {
                if last_preview.is_none_or(|t| now - t >= PREVIEW_INTERVAL)
                    && tx
                        .try_send(Note::Preview(preview_json(d, p.stage.as_str())))
                        .is_ok()
                {
                    last_preview = Some(now);
                }
            }
            let due = match last_sent {
                None => true,
                Some((t, stage)) => {
                    stage != p.stage || now - t >= interval || p.iteration >= p.iterations
                }
            };
            if due
                && tx
                    .try_send(Note::Progress(progress_json(p, now - run_start)))
                    .is_ok()
            {
                last_sent = Some((now, p.stage));
            }
            ControlFlow::Continue(())
        };
        let out = match pipeline::vectorize(&img, &vo, renderer.as_ref(), &mut on_progress) {
            Ok(o) => o,
            Err(e) => return RunResult::Failed("vectorize_failed", e.to_string()),
        };
        let mut files = Vec::new();
        if out.report.fit.stopped != StopReason::Cancelled {
            let _ = tx.blocking_send(Note::Preview(preview_json(&out.drawing, "final")));
            for f in &opts.outputs {
                match f.as_str() {
                    "svg" => files.push(("svg".into(), export::to_svg(&out.drawing).into_bytes())),
                    "json" => {
                        files.push(("json".into(), export::to_json(&out.drawing).into_bytes()))
                    }
                    _ => match export::brush_png(&out.drawing) {
                        Ok(Some(png)) => files.push(("brush".into(), png)),
                        Ok(None) => {}
                        Err(e) => return RunResult::Failed("export_failed", e.to_string()),
                    },
                }
            }
        }
        RunResult::Done {
            metrics: metrics_json(&out.report, attempt, queue_ms),
            stopped: out.report.fit.stopped == StopReason::Cancelled,
            files,
        }
    });
    task.await.unwrap_or_else(|e| panicked(&id, e))
}

/// Re-queues (or fails) jobs whose lease expired, every half lease.
pub async fn reaper_loop(shared: Arc<Shared>) {
    let mut shutdown = shared.shutdown_rx();
    let every = (shared.config.lease / 2).max(Duration::from_millis(100));
    loop {
        match shared.store.expire_leases().await {
            Ok(evs) if !evs.is_empty() => {
                shared.hub.publish(&evs);
                for e in evs.iter().filter(|e| e.kind == "status") {
                    tracing::warn!(job = %e.job_id, event = %e.data, "lease expired");
                }
                shared.wake.notify_waiters();
                shared.webhook_wake.notify_one();
            }
            Ok(_) => {}
            Err(e) => tracing::error!(error = %e, "expiring leases failed"),
        }
        tokio::select! {
            _ = tokio::time::sleep(every) => {}
            _ = shutdown.changed() => break,
        }
    }
}

/// Unreferenced job directories younger than this are left alone (a submission may be
/// between writing its upload and committing its row).
pub const ORPHAN_GRACE: Duration = Duration::from_secs(600);

/// One retention pass: removes jobs past their expiry (row, events, blobs) and blob
/// directories of jobs that no longer exist. Returns (expired jobs, orphan directories).
pub async fn sweep_once(shared: &Shared, orphan_grace: Duration) -> (usize, usize) {
    let mut expired = 0;
    loop {
        let ids = match shared.store.expired(100).await {
            Ok(ids) => ids,
            Err(e) => {
                tracing::error!(error = %e, "listing expired jobs failed");
                break;
            }
        };
        if ids.is_empty() {
            break;
        }
        for id in &ids {
            match shared.store.delete(id).await {
                Ok(_) => {
                    super::crashpoint::hit("sweep-deleted");
                    shared.hub.close(id);
                    if let Err(e) = shared.blobs.delete_prefix(&format!("jobs/{id}")).await {
                        tracing::warn!(job = %id, error = %e, "removing expired blobs failed");
                    }
                    expired += 1;
                }
                Err(e) => tracing::error!(job = %id, error = %e, "removing expired job failed"),
            }
        }
    }
    let mut orphans = 0;
    match shared.blobs.list("jobs").await {
        Ok(dirs) => {
            for (name, modified) in dirs {
                let old = modified
                    .elapsed()
                    .map(|a| a >= orphan_grace)
                    .unwrap_or(false);
                if old && matches!(shared.store.exists(&name).await, Ok(false)) {
                    if let Err(e) = shared.blobs.delete_prefix(&format!("jobs/{name}")).await {
                        tracing::warn!(dir = %name, error = %e, "removing orphan blobs failed");
                    } else {
                        orphans += 1;
                    }
                }
            }
        }
        Err(e) => tracing::warn!(error = %e, "listing blobs failed"),
    }
    if expired + orphans > 0 {
        tracing::info!(expired, orphans, "retention sweep");
    }
    (expired, orphans)
}

/// Runs [`sweep_once`] every `sweep_every` until shutdown.
pub async fn sweeper_loop(shared: Arc<Shared>) {
    let mut shutdown = shared.shutdown_rx();
    loop {
        sweep_once(&shared, ORPHAN_GRACE).await;
        tokio::select! {
            _ = tokio::time::sleep(shared.config.sweep_every) => {}
            _ = shutdown.changed() => break,
        }
    }
}
