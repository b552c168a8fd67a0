//! The scheduler thread that owns the device: every `loss_grad` / `render` / chain call, from
//! any thread, becomes a [`Request`]; the scheduler gathers the requests that arrive while it
//! is busy or within a short window, runs them as few batches as the device limits allow, and
//! replies to each.
//!
//! Algorithm: after a round's first request the scheduler waits for every other caller it
//! expects back (one replied within [`ACTIVE_FOR`] or twice its last turnaround), at most a
//! window that grows with the device time of the last batch and the callers' turnaround
//! (between [`DEFAULT_WINDOW`] or the renderer's own window and [`MAX_WINDOW`]): where a batch
//! takes long, callers' CPU work between two calls must not split the next batch; where it is
//! quick, the window keeps the latency low. The round's drawings are grouped in order into
//! batches that fit the device ([`GpuContext::check_fits`]); chains are grouped by length
//! ([`GpuContext::chains`]).
//!
//! Behaviour: a drawing that alone exceeds the device limits gets its error and the others
//! run; a failure of the device fails the batch it hit, marks the renderer lost (later calls
//! run on the CPU) and is logged once. Packs go back to the pool after their batch, without
//! their target ([`give_back`]). [`Stats`] counts what was run.

use super::adam_pack::AdamPack;
use super::batch::{Batch, Footprint};
use super::context::{self, GpuContext};
use super::pack::JobPack;
use super::pool::Pool;
use crate::engine::optim::LearningRates;
use crate::engine::render::RenderError;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::ThreadId;
use std::time::{Duration, Instant};

/// How long the scheduler waits for more callers after the first request of a batch, at
/// least (it waits longer, up to 1 s, when the last batch took longer on the device).
pub const DEFAULT_WINDOW: Duration = Duration::from_millis(2);
/// Longest wait for the other active callers once a batch has its first request.
const MAX_WINDOW: Duration = Duration::from_millis(1000);
/// A caller counts as active (a batch waits for it, within the window) this long after its
/// last reply, or twice its last turnaround if that is longer.
const ACTIVE_FOR: Duration = Duration::from_millis(100);

/// A chain of fitting iterations on one drawing ([`Renderer::fit_chain`]), run with the
/// other chains of its length that arrive with it ([`GpuContext::chains`]).
pub(super) struct ChainRequest {
    pub(super) adam: AdamPack,
    pub(super) lrs: Vec<LearningRates>,
    pub(super) reply: mpsc::Sender<Result<context::ChainResult, RenderError>>,
}

/// One caller's drawings (one for `loss_grad` / `render`, several for `loss_grad_batch`).
pub(super) struct Request {
    pub(super) packs: Vec<JobPack>,
    /// The iterations to chain on the one pack (its reply comes on the chain's channel).
    pub(super) chain: Option<ChainRequest>,
    pub(super) want_image: bool,
    /// Destroy the device instead (tests of the device-loss path).
    pub(super) destroy: bool,
    pub(super) caller: ThreadId,
    pub(super) reply: mpsc::Sender<Vec<Result<Reply, RenderError>>>,
}

pub(super) struct Reply {
    pub(super) loss_sums: [f64; 3],
    /// The batch's read-back, shared by its jobs' replies (not copied per job), and this
    /// job's ranges in it.
    grads: Arc<context::Grads>,
    /// This job's floats in [`context::Grads::strokes`].
    grad_range: std::ops::Range<usize>,
    pub(super) t_img: Vec<f32>,
}

impl Reply {
    pub(super) fn stroke_grad(&self) -> &[f32] {
        self.grads
            .strokes
            .get(self.grad_range.clone())
            .unwrap_or_default()
    }
}

/// Counters of the scheduler (for tests, the bench and logs).
#[derive(Debug, Default)]
pub struct Stats {
    /// Submissions made.
    pub batches: AtomicU64,
    /// Drawings run.
    pub jobs: AtomicU64,
    /// Targets uploaded (a fit's target is uploaded once while the device keeps it).
    pub targets_uploaded: AtomicU64,
    /// Bytes uploaded to and read back from the device.
    pub upload_bytes: AtomicU64,
    pub readback_bytes: AtomicU64,
    /// Nanoseconds the scheduler spent writing uploads into staging memory, waiting from
    /// each submission to its read-back (device work and transfers), and copying the
    /// read-back out of mapped memory.
    pub write_ns: AtomicU64,
    pub wait_ns: AtomicU64,
    pub read_ns: AtomicU64,
    /// Chains of fitting iterations run on the device ([`Renderer::fit_chain`]; those of one
    /// round of requests and one length share a submission), and the iterations they held.
    pub chains: AtomicU64,
    pub chained_iterations: AtomicU64,
}

/// What the scheduler knows of one caller: when it last got a reply, and how long it took
/// to come back the time before (its CPU work between two calls).
struct Seen {
    replied: Instant,
    turnaround: Duration,
}

impl Seen {
    /// Whether the caller is expected back: replied within `ACTIVE_FOR`, or within twice its
    /// last turnaround.
    fn expected(&self, now: Instant) -> bool {
        now.duration_since(self.replied) < ACTIVE_FOR.max(self.turnaround * 2)
    }
}

/// The scheduler loop: gather, split by the device limits, run, reply.
pub(super) fn schedule(
    mut ctx: GpuContext,
    rx: mpsc::Receiver<Request>,
    window: Duration,
    lost: Arc<AtomicBool>,
    stats: Arc<Stats>,
    packs: Arc<Pool<JobPack>>,
) {
    let mut seen: HashMap<ThreadId, Seen> = HashMap::new();
    let mut batch = Batch::default();
    // The wait for stragglers grows with the device time of the last batch and the callers'
    // turnaround (up to MAX_WINDOW): where a batch takes long, callers' CPU work between two
    // calls (expansion, adjoint, Adam) must not split the next batch; where it is quick,
    // `window` keeps the latency low.
    let mut last_run = Duration::ZERO;
    let arrived = |seen: &mut HashMap<ThreadId, Seen>, r: &Request| {
        if let Some(s) = seen.get_mut(&r.caller) {
            s.turnaround = s.replied.elapsed();
        }
    };
    while let Ok(first) = rx.recv() {
        let start = Instant::now();
        arrived(&mut seen, &first);
        let mut reqs = vec![first];
        let slowest = seen
            .values()
            .map(|s| s.turnaround)
            .max()
            .unwrap_or_default();
        let wait = last_run.max(slowest).clamp(window, MAX_WINDOW.max(window));
        // Wait for the other expected callers, at most `wait`.
        loop {
            let now = Instant::now();
            let waiting: std::collections::HashSet<ThreadId> =
                reqs.iter().map(|r| r.caller).collect();
            seen.retain(|c, s| waiting.contains(c) || s.expected(now));
            if seen.keys().all(|c| waiting.contains(c)) {
                break;
            }
            let Some(left) = wait.checked_sub(now.duration_since(start)) else {
                break;
            };
            match rx.recv_timeout(left) {
                Ok(r) => {
                    arrived(&mut seen, &r);
                    reqs.push(r);
                }
                Err(_) => break,
            }
        }
        // Also take whatever is already queued.
        while let Ok(r) = rx.try_recv() {
            arrived(&mut seen, &r);
            reqs.push(r);
        }
        let callers: Vec<ThreadId> = reqs.iter().map(|r| r.caller).collect();
        let t0 = Instant::now();
        run_requests(&mut ctx, &mut batch, reqs, &lost, &stats, &packs);
        last_run = t0.elapsed();
        let now = Instant::now();
        for c in callers {
            seen.entry(c)
                .and_modify(|s| s.replied = now)
                .or_insert(Seen {
                    replied: now,
                    turnaround: Duration::ZERO,
                });
        }
    }
}

/// Runs requests in as few batches as the device limits allow and replies to each.
fn run_requests(
    ctx: &mut GpuContext,
    batch: &mut Batch,
    reqs: Vec<Request>,
    lost: &AtomicBool,
    stats: &Stats,
    pool: &Pool<JobPack>,
) {
    // Every drawing of every request, as (request, pack); results in the same order.
    let mut results: Vec<Vec<Option<Result<Reply, RenderError>>>> = Vec::new();
    let mut items: Vec<(usize, usize, JobPack, bool)> = Vec::new();
    let mut replies = Vec::new();
    let mut chains: Vec<(JobPack, ChainRequest)> = Vec::new();
    for (ri, mut r) in reqs.into_iter().enumerate() {
        if r.destroy {
            ctx.destroy();
        }
        if let Some(c) = r.chain.take() {
            results.push(Vec::new());
            replies.push(r.reply);
            match r.packs.pop() {
                Some(pack) => chains.push((pack, c)),
                None => {
                    let why = RenderError::Backend("a chain without a drawing".into());
                    let _ = c.reply.send(Err(why));
                }
            }
            continue;
        }
        results.push((0..r.packs.len()).map(|_| None).collect());
        for (k, p) in r.packs.into_iter().enumerate() {
            items.push((ri, k, p, r.want_image));
        }
        replies.push(r.reply);
    }
    let mut group: Vec<(usize, usize, JobPack, bool)> = Vec::new();
    for it in items {
        if let Err(e) = ctx.check_fits(Footprint::of([&it.2])) {
            results[it.0][it.1] = Some(Err(e));
            continue;
        }
        let fits = ctx
            .check_fits(Footprint::of(group.iter().map(|g| &g.2).chain([&it.2])))
            .is_ok();
        if !fits {
            run_group(
                ctx,
                batch,
                std::mem::take(&mut group),
                &mut results,
                lost,
                stats,
                pool,
            );
        }
        group.push(it);
    }
    if !group.is_empty() {
        run_group(ctx, batch, group, &mut results, lost, stats, pool);
    }
    run_chains(ctx, chains, lost, stats, pool);
    for (reply, res) in replies.into_iter().zip(results) {
        let _ = reply.send(
            res.into_iter()
                .map(|r| r.unwrap_or_else(|| Err(RenderError::Backend("not run".into()))))
                .collect(),
        );
    }
}

/// Runs the chains of a round of requests: those of the same length together, as one batch
/// ([`GpuContext::chains`]) as far as the device limits allow, and replies to each.
fn run_chains(
    ctx: &mut GpuContext,
    mut chains: Vec<(JobPack, ChainRequest)>,
    lost: &AtomicBool,
    stats: &Stats,
    pool: &Pool<JobPack>,
) {
    chains.sort_by_key(|c| c.1.lrs.len());
    let mut group: Vec<(JobPack, ChainRequest)> = Vec::new();
    for c in chains {
        if let Err(e) = ctx.check_fits(Footprint::of([&c.0])) {
            let _ = c.1.reply.send(Err(e));
            give_back(pool, c.0);
            continue;
        }
        let joins = group.first().is_none_or(|g| g.1.lrs.len() == c.1.lrs.len())
            && ctx
                .check_fits(Footprint::of(group.iter().map(|g| &g.0).chain([&c.0])))
                .is_ok();
        if !joins {
            run_chain_group(ctx, std::mem::take(&mut group), lost, stats, pool);
        }
        group.push(c);
    }
    if !group.is_empty() {
        run_chain_group(ctx, group, lost, stats, pool);
    }
}

/// Runs chains of one length as one batch and replies to each.
fn run_chain_group(
    ctx: &mut GpuContext,
    group: Vec<(JobPack, ChainRequest)>,
    lost: &AtomicBool,
    stats: &Stats,
    pool: &Pool<JobPack>,
) {
    stats.batches.fetch_add(1, Ordering::Relaxed);
    stats.jobs.fetch_add(group.len() as u64, Ordering::Relaxed);
    stats
        .chains
        .fetch_add(group.len() as u64, Ordering::Relaxed);
    let iterations: usize = group.iter().map(|g| g.1.lrs.len()).sum();
    stats
        .chained_iterations
        .fetch_add(iterations as u64, Ordering::Relaxed);
    let jobs: Vec<(&JobPack, &AdamPack, &[LearningRates])> = group
        .iter()
        .map(|(p, c)| (p, &c.adam, c.lrs.as_slice()))
        .collect();
    let run = ctx.chains(&jobs);
    drop(jobs);
    match run {
        Ok(results) => {
            for ((pack, c), r) in group.into_iter().zip(results) {
                let _ = c.reply.send(Ok(r));
                give_back(pool, pack);
            }
        }
        Err(e) => {
            if ctx.failure().is_some() && !lost.swap(true, Ordering::Relaxed) {
                log::warn!("{e}; later renders run on the CPU");
            }
            for (pack, c) in group {
                let _ = c.reply.send(Err(e.clone()));
                give_back(pool, pack);
            }
        }
    }
}

/// Keeps a pack for the next caller, without its target (the caller's to keep alive, not
/// the pool's).
fn give_back(pool: &Pool<JobPack>, mut pack: JobPack) {
    pack.target = None;
    pool.give(pack);
}

fn run_group(
    ctx: &mut GpuContext,
    batch: &mut Batch,
    group: Vec<(usize, usize, JobPack, bool)>,
    results: &mut [Vec<Option<Result<Reply, RenderError>>>],
    lost: &AtomicBool,
    stats: &Stats,
    pool: &Pool<JobPack>,
) {
    let packs: Vec<&JobPack> = group.iter().map(|g| &g.2).collect();
    batch.plan(&packs);
    let want_t = group.iter().any(|g| g.3);
    stats.batches.fetch_add(1, Ordering::Relaxed);
    stats.jobs.fetch_add(group.len() as u64, Ordering::Relaxed);
    let run = ctx.run(batch, &packs, want_t);
    drop(packs);
    match run {
        Ok(rb) => {
            stats
                .targets_uploaded
                .fetch_add(rb.targets_uploaded, Ordering::Relaxed);
            stats
                .upload_bytes
                .fetch_add(rb.upload_bytes, Ordering::Relaxed);
            stats
                .readback_bytes
                .fetch_add(rb.readback_bytes, Ordering::Relaxed);
            let ns = |d: Duration| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
            stats
                .write_ns
                .fetch_add(ns(rb.write_time), Ordering::Relaxed);
            stats.wait_ns.fetch_add(ns(rb.wait_time), Ordering::Relaxed);
            stats.read_ns.fetch_add(ns(rb.read_time), Ordering::Relaxed);
            let grads = rb.grads.clone();
            for ((ri, k, pack, want_image), range) in group.into_iter().zip(&batch.ranges) {
                give_back(pool, pack);
                let mut sums = [0.0f64; 3];
                for t in &rb.tile_sums[range.tile_offset..range.tile_offset + range.tiles] {
                    for (s, v) in sums.iter_mut().zip(t) {
                        *s += *v as f64;
                    }
                }
                let reply = Reply {
                    loss_sums: sums,
                    grads: grads.clone(),
                    grad_range: range.grad_offset..range.grad_offset + range.grad,
                    t_img: if want_image {
                        rb.t_img[range.pix_offset..range.pix_offset + range.pixels].to_vec()
                    } else {
                        Vec::new()
                    },
                };
                results[ri][k] = Some(Ok(reply));
            }
        }
        Err(e) => {
            if ctx.failure().is_some() && !lost.swap(true, Ordering::Relaxed) {
                log::warn!("{e}; later renders run on the CPU");
            }
            for (ri, k, pack, _) in group {
                give_back(pool, pack);
                results[ri][k] = Some(Err(e.clone()));
            }
        }
    }
}
