//! The GPU backend (feature `gpu`): [`GpuRenderer`], a [`Renderer`] on wgpu whose kernels are
//! the WGSL files in `shaders/` (the rows of the stroke → Gaussian expansion, tile binning
//! with prefix sums, forward compositing over 8×8 tiles, per-pixel loss and gradient image,
//! backward gather per (Gaussian, tile), reduction per Gaussian, the expansion's adjoint per
//! sample and its sums per stroke).
//!
//! One device per process ([`GpuRenderer::shared`]). A scheduler thread owns it: every
//! `loss_grad` / `render` call, from any thread, becomes a request; the scheduler gathers the
//! requests that arrive while it is busy or within a short window (closed early once every
//! caller expected back is waiting: replied within 100 ms or twice its last turnaround; the
//! window grows with the device time of the last batch and the callers' turnaround, up to
//! 1 s) and runs them as one batch: the drawings packed as layers of one set of buffers, one
//! submission, one read-back. N small jobs thus cost about one
//! dispatch. Batches are split where they would exceed the device's buffer limits; a single
//! drawing over the limits gets a [`RenderError::Backend`] before anything is allocated.
//!
//! The expansion is split at its samples: the caller's thread lays out the centerline samples
//! ([`splat::expand_samples_into`], so callers expand in parallel), and the device makes each
//! sample's rows of Gaussians (`shaders/rows.wgsl`), bins them into tiles (`bin.wgsl`), pulls their
//! gradients back to each sample's frame and from there to control points and the width
//! (`adjoint.wgsl`), and sums those per stroke (`stroke_grad.wgsl`), so only the strokes' gradients
//! come back ([`pack::unpack_grad`]; the CPU model of the device's adjoint is [`splat::device`]).
//! Everything of a sample that depends on the strokes' parameters is evaluated there
//! (`expansion.wgsl`): its frame from the stroke's control points, its band extent from the width
//! polynomial and the band calibration (a table uploaded once per device), its mass and its texture
//! lookup from `k`, `d` and the texture (all in the stroke's table), so 28 bytes per sample go up
//! (what the layout fixed of it, 16, and where it sits on its stroke, 12), not 24 per Gaussian.
//! What stays on the CPU: the sample layout (where the samples sit, their bands, rows and cells;
//! nothing of a sample that depends on the parameters is evaluated there, and the tile entries are
//! bounded by each band's largest scale), and, on a fresh layout every iteration (the fit's
//! default), the Adam update (in [`crate::engine::fit`]). With a layout kept for N iterations the fit
//! hands them to [`Renderer::fit_chain`]: a chain request, run with the other chains of its
//! length that arrive with it as one batch ([`GpuContext::chains`]), steps on the device
//! (`shaders/adam.wgsl`, [`adam`]) and reads back once per N iterations. [`Renderer::loss_grad_kept`] keeps each stroke's layout for several calls
//! ([`splat::expand_samples_kept_into`]; not in `loss_grad_batch`, whose jobs carry no layouts),
//! which leaves little but the texture's opacity to the CPU on calls that reuse a layout (at 512 px
//! / 100 strokes 0.3 instead of 0.8 ms CPU per call with 4 uses, `examples/render_cost.rs`). A
//! fit's iterations share one copy of its target ([`targets::SharedTarget`], kept in its
//! [`KeptLayout`]): hashed once, and found in the device's target cache by pointer. The strokes'
//! gradients are read back every iteration outside chains; targets stay on the device across iterations
//! ([`targets`]). Packs and expansions are pooled (at most 16 of each, and 256 MiB, kept): the
//! scheduler hands each job's pack back after its batch and callers refill it
//! ([`JobPack::refill`]), since fresh vectors of that size cost more in page faults than the
//! packing itself.
//!
//! Errors: a device loss, out-of-memory or validation error fails the batch it hit with a
//! [`RenderError::Backend`] naming it; after a device loss every later call runs on the CPU
//! renderer ([`CpuRenderer`]) and a warning is logged, so the process keeps serving.

pub mod adam_pack;
pub mod batch;
pub mod bound;
pub mod context;
pub mod layout;
pub mod pack;
pub mod reference;
pub mod targets;

/// [`adam_pack`] under its former name (the path `gpu::adam::AdamPack` of the tests and
/// benches).
pub use adam_pack as adam;

use crate::engine::optim::{Adam, Groups, LearningRates};
use crate::engine::render::cpu::CpuRenderer;
use crate::engine::render::{check, GrayImage, KeptLayout, LossGrad, RenderError, Renderer};
use crate::engine::splat;
use crate::engine::stroke::Drawing;
use adam_pack::AdamPack;
use context::GpuContext;
use batch::{Batch, Footprint};
use pack::JobPack;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex, OnceLock};
use std::thread::ThreadId;
use std::time::{Duration, Instant};
use targets::SharedTarget;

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
struct ChainRequest {
    adam: AdamPack,
    lrs: Vec<LearningRates>,
    reply: mpsc::Sender<Result<context::ChainResult, RenderError>>,
}

/// One caller's drawings (one for `loss_grad` / `render`, several for `loss_grad_batch`).
struct Request {
    packs: Vec<JobPack>,
    /// The iterations to chain on the one pack (its reply comes on the chain's channel).
    chain: Option<ChainRequest>,
    want_image: bool,
    /// Destroy the device instead (tests of the device-loss path).
    destroy: bool,
    caller: ThreadId,
    reply: mpsc::Sender<Vec<Result<Reply, RenderError>>>,
}

struct Reply {
    loss_sums: [f64; 3],
    /// The batch's read-back, shared by its jobs' replies (not copied per job: 0.7 MB per
    /// job at 512 px), and this job's ranges in it.
    grads: Arc<context::Grads>,
    /// This job's floats in [`context::Grads::strokes`].
    grad_range: std::ops::Range<usize>,
    t_img: Vec<f32>,
}

impl Reply {
    fn stroke_grad(&self) -> &[f32] {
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

/// Most packs, and most expansions, kept for reuse.
const POOL_MAX: usize = 16;
/// Most memory the kept packs, and the kept expansions, may hold (a pack at 512 px / 100
/// strokes holds about 7 MB; one of a 4096 px drawing can hold hundreds).
const POOL_BYTES: usize = 256 << 20;

/// Objects kept for the next caller to refill, so an iteration does not take fresh memory
/// (and its page faults) from the kernel: the scheduler gives each job's pack back after
/// its batch, callers their expansion after the adjoint.
struct Pool<T> {
    items: Mutex<Vec<T>>,
    /// Heap bytes an item holds.
    size: fn(&T) -> usize,
}

impl<T: Default> Pool<T> {
    fn new(size: fn(&T) -> usize) -> Self {
        Pool {
            items: Mutex::new(Vec::new()),
            size,
        }
    }

    fn take(&self) -> T {
        self.items
            .lock()
            .ok()
            .and_then(|mut v| v.pop())
            .unwrap_or_default()
    }

    /// Keeps `t` unless the pool is full (by count or bytes); otherwise drops it.
    fn give(&self, t: T) {
        if let Ok(mut v) = self.items.lock() {
            let held: usize = v.iter().map(self.size).sum();
            if v.len() < POOL_MAX && held + (self.size)(&t) <= POOL_BYTES {
                v.push(t);
            }
        }
    }
}

/// The wgpu renderer. Cheap to share (`Arc`); all instances made by [`GpuRenderer::shared`]
/// are the same one.
pub struct GpuRenderer {
    tx: Mutex<mpsc::Sender<Request>>,
    adapter: String,
    max_buffer: u64,
    lost: Arc<AtomicBool>,
    fallback: CpuRenderer,
    stats: Arc<Stats>,
    packs: Arc<Pool<JobPack>>,
    splats: Pool<splat::Splats>,
}

impl std::fmt::Debug for GpuRenderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuRenderer")
            .field("adapter", &self.adapter)
            .finish_non_exhaustive()
    }
}

static SHARED: OnceLock<Result<Arc<GpuRenderer>, String>> = OnceLock::new();

impl GpuRenderer {
    /// The process's GPU renderer, opened on first use; the error says why there is none
    /// (no adapter, device refused, pipelines failed).
    pub fn shared() -> Result<Arc<GpuRenderer>, String> {
        SHARED
            .get_or_init(|| GpuRenderer::open(DEFAULT_WINDOW).map(Arc::new))
            .clone()
    }

    /// Opens a device of its own with the given batching window. Prefer [`Self::shared`]:
    /// one device per process.
    pub fn open(window: Duration) -> Result<GpuRenderer, String> {
        let ctx = GpuContext::new()?;
        let adapter = ctx.adapter();
        let max_buffer = ctx.max_binding();
        let (tx, rx) = mpsc::channel::<Request>();
        let lost = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Stats::default());
        let packs = Arc::new(Pool::new(JobPack::heap_bytes));
        let (l, s, p) = (lost.clone(), stats.clone(), packs.clone());
        std::thread::Builder::new()
            .name("linesplat-gpu".into())
            .spawn(move || schedule(ctx, rx, window, l, s, p))
            .map_err(|e| format!("cannot start the GPU scheduler thread: {e}"))?;
        Ok(GpuRenderer {
            tx: Mutex::new(tx),
            adapter,
            max_buffer,
            lost,
            fallback: CpuRenderer::new(),
            stats,
            packs,
            splats: Pool::new(|sp: &splat::Splats| {
                // The Gaussians are most of an expansion's memory.
                sp.gaussians.capacity() * std::mem::size_of::<splat::Gaussian>()
            }),
        })
    }

    /// `"<adapter name> (<backend>)"`, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)`.
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    /// The largest buffer the device can bind, in bytes.
    pub fn max_buffer_bytes(&self) -> u64 {
        self.max_buffer
    }

    /// Submission and job counters.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Whether the device was lost (later calls run on the CPU).
    pub fn is_lost(&self) -> bool {
        self.lost.load(Ordering::Relaxed)
    }

    /// Sends one request and waits for its replies (one per pack, in order).
    fn submit(
        &self,
        packs: Vec<JobPack>,
        want_image: bool,
    ) -> Result<Vec<Result<Reply, RenderError>>, RenderError> {
        let (reply, rx) = mpsc::channel();
        let req = Request {
            packs,
            chain: None,
            want_image,
            destroy: false,
            caller: std::thread::current().id(),
            reply,
        };
        self.send(req)?;
        rx.recv()
            .map_err(|_| RenderError::Backend("the GPU scheduler dropped the request".into()))
    }

    /// Sends one drawing's chain of iterations and waits for its result.
    fn submit_chain(
        &self,
        pack: JobPack,
        adam: AdamPack,
        lrs: Vec<LearningRates>,
    ) -> Result<context::ChainResult, RenderError> {
        let (reply, rx) = mpsc::channel();
        let (unused, _) = mpsc::channel();
        let req = Request {
            packs: vec![pack],
            chain: Some(ChainRequest { adam, lrs, reply }),
            want_image: false,
            destroy: false,
            caller: std::thread::current().id(),
            reply: unused,
        };
        self.send(req)?;
        rx.recv()
            .map_err(|_| RenderError::Backend("the GPU scheduler dropped the chain".into()))?
    }

    /// Hands a request to the scheduler.
    fn send(&self, req: Request) -> Result<(), RenderError> {
        let sent = self
            .tx
            .lock()
            .map_err(|_| RenderError::Backend("GPU scheduler lock poisoned".into()))?
            .send(req);
        sent.map_err(|_| RenderError::Backend("the GPU scheduler has stopped".into()))
    }

    /// [`Renderer::fit_chain`] once the Adam pack is made.
    fn run_chain(
        &self,
        drawing: &mut Drawing,
        target: &GrayImage,
        kept: &mut KeptLayout,
        adam: &mut Adam,
        pack_adam: AdamPack,
        lrs: &[LearningRates],
    ) -> Result<Vec<f64>, RenderError> {
        check_side(drawing)?;
        splat::expand_samples_into(drawing, &mut kept.splats);
        let shared = SharedTarget::reuse(&mut kept.target, &target.data);
        let mut pack = self.packs.take();
        pack.refill_chain(drawing, &kept.splats, Some(shared));
        let r = self.submit_chain(pack, pack_adam.clone(), lrs.to_vec())?;
        pack_adam.finish(drawing, adam, &r.state, lrs.len() as u32);
        Ok(r.losses.iter().map(|&l| l as f64).collect())
    }

    /// Sends one drawing and waits for its reply.
    fn submit_one(&self, pack: JobPack, want_image: bool) -> Result<Reply, RenderError> {
        self.submit(vec![pack], want_image)?
            .pop()
            .unwrap_or_else(|| {
                Err(RenderError::Backend(
                    "the GPU scheduler sent no reply".into(),
                ))
            })
    }

    /// Destroys the device, as a driver reset would (tests of the device-loss path); the next
    /// call fails with the loss, later ones run on the CPU.
    #[doc(hidden)]
    pub fn destroy_device(&self) {
        let (reply, _rx) = mpsc::channel();
        let req = Request {
            packs: Vec::new(),
            chain: None,
            want_image: false,
            destroy: true,
            caller: std::thread::current().id(),
            reply,
        };
        if let Ok(tx) = self.tx.lock() {
            let _ = tx.send(req);
        }
    }

    /// The drawing's sample layout and frames, into a pooled expansion: the device makes
    /// the rows' Gaussians (`shaders/rows.wgsl`).
    fn expand(&self, drawing: &Drawing) -> splat::Splats {
        let mut sp = self.splats.take();
        splat::expand_samples_into(drawing, &mut sp);
        sp
    }

    /// The drawing's pack, into a pooled one (the scheduler gives it back after its batch).
    fn pack(&self, drawing: &Drawing, sp: &splat::Splats, target: Option<SharedTarget>) -> JobPack {
        let mut pack = self.packs.take();
        pack.refill(drawing, sp, target);
        pack
    }

    /// Carries one reply's gradients back to the stroke parameters.
    fn finish(drawing: &Drawing, n: f64, r: Reply) -> LossGrad {
        let mut grad = pack::unpack_grad(drawing, r.stroke_grad());
        grad.ink = r.loss_sums[1];
        grad.paper = r.loss_sums[2];
        LossGrad {
            loss: r.loss_sums[0] / n,
            grad,
        }
    }
}

impl Renderer for GpuRenderer {
    fn name(&self) -> &'static str {
        "gpu"
    }

    fn render(&self, drawing: &Drawing) -> Result<GrayImage, RenderError> {
        check(drawing, None)?;
        if self.is_lost() {
            return self.fallback.render(drawing);
        }
        check_side(drawing)?;
        let sp = self.expand(drawing);
        let pack = self.pack(drawing, &sp, None);
        self.splats.give(sp);
        let r = self.submit_one(pack, true)?;
        let (ink, span) = (drawing.ink as f32, (drawing.paper - drawing.ink) as f32);
        Ok(GrayImage {
            width: drawing.width,
            height: drawing.height,
            data: r.t_img.iter().map(|&t| ink + span * t).collect(),
        })
    }

    fn loss_grad(&self, drawing: &Drawing, target: &GrayImage) -> Result<LossGrad, RenderError> {
        check(drawing, Some(target))?;
        if self.is_lost() {
            return self.fallback.loss_grad(drawing, target);
        }
        check_side(drawing)?;
        let sp = self.expand(drawing);
        let pack = self.pack(drawing, &sp, Some(SharedTarget::new(&target.data)));
        self.splats.give(sp);
        let n = pack.pixels().max(1) as f64;
        let r = self.submit_one(pack, false)?;
        Ok(Self::finish(drawing, n, r))
    }

    fn loss_grad_kept(
        &self,
        drawing: &Drawing,
        target: &GrayImage,
        kept: &mut KeptLayout,
    ) -> Result<LossGrad, RenderError> {
        check(drawing, Some(target))?;
        if self.is_lost() {
            return self.fallback.loss_grad_kept(drawing, target, kept);
        }
        check_side(drawing)?;
        let every = kept.every();
        splat::expand_samples_kept_into(drawing, &mut kept.splats, every);
        // The fit's target, shared by its iterations' packs and hashed once.
        let shared = SharedTarget::reuse(&mut kept.target, &target.data);
        let pack = self.pack(drawing, &kept.splats, Some(shared));
        let n = pack.pixels().max(1) as f64;
        let r = self.submit_one(pack, false)?;
        Ok(Self::finish(drawing, n, r))
    }

    /// On the device, with the chains of other callers of its length; `None` (the caller
    /// iterates) after a device loss, for fewer than two iterations, and for a width
    /// polynomial the device does not step (degree 9 to 20, [`adam_pack::AdamPack::new`]).
    fn fit_chain(
        &self,
        drawing: &mut Drawing,
        target: &GrayImage,
        kept: &mut KeptLayout,
        adam: &mut Adam,
        lrs: &[LearningRates],
        on: Groups,
    ) -> Option<Result<Vec<f64>, RenderError>> {
        if self.is_lost() || lrs.len() < 2 {
            return None;
        }
        if let Err(e) = check(drawing, Some(target)) {
            return Some(Err(e));
        }
        let pack_adam = AdamPack::new(drawing, on, adam).ok()?;
        Some(self.run_chain(drawing, target, kept, adam, pack_adam, lrs))
    }

    /// All pairs in one request (one submission where the device limits allow): the sample
    /// layout and packing run in parallel on the CPU (rayon), the kernels once for all.
    fn loss_grad_batch(
        &self,
        jobs: &[(&Drawing, &GrayImage)],
    ) -> Vec<Result<LossGrad, RenderError>> {
        use rayon::prelude::*;
        if self.is_lost() {
            return self.fallback.loss_grad_batch(jobs);
        }
        let prepared: Vec<Result<JobPack, RenderError>> = jobs
            .par_iter()
            .map(|(d, t)| {
                check(d, Some(t))?;
                check_side(d)?;
                let sp = self.expand(d);
                let pack = self.pack(d, &sp, Some(SharedTarget::new(&t.data)));
                self.splats.give(sp);
                Ok(pack)
            })
            .collect();
        let mut packs = Vec::new();
        let mut out: Vec<Option<Result<LossGrad, RenderError>>> = Vec::new();
        for p in prepared {
            match p {
                Ok(pack) => {
                    packs.push(pack);
                    out.push(None);
                }
                Err(e) => out.push(Some(Err(e))),
            }
        }
        let replies = match self.submit(packs, false) {
            Ok(r) => r,
            Err(e) => return jobs.iter().map(|_| Err(e.clone())).collect(),
        };
        let pending: Vec<usize> = (0..out.len()).filter(|&i| out[i].is_none()).collect();
        let done: Vec<Result<LossGrad, RenderError>> = replies
            .into_par_iter()
            .zip(pending.par_iter())
            .map(|(r, &i)| {
                let (d, t) = jobs[i];
                let n = (t.width as f64 * t.height as f64).max(1.0);
                r.map(|r| Self::finish(d, n, r))
            })
            .collect();
        for (i, r) in pending.into_iter().zip(done) {
            out[i] = Some(r);
        }
        out.into_iter()
            .map(|r| r.unwrap_or_else(|| Err(RenderError::Backend("no GPU reply".into()))))
            .collect()
    }
}

/// Refuses canvases wider or taller than the device's pixel boxes hold, and strokes of more
/// control points than a sample's frame can name.
fn check_side(d: &Drawing) -> Result<(), RenderError> {
    check_limits(d, layout::MAX_SIDE, layout::MAX_POINTS)
}

/// [`check_side`] with its limits as arguments (tests).
fn check_limits(d: &Drawing, max_side: u32, max_points: usize) -> Result<(), RenderError> {
    if d.width > max_side || d.height > max_side {
        return Err(RenderError::Backend(format!(
            "the GPU backend draws canvases up to {max_side} px a side; this one is {}x{} (use \
             the CPU backend)",
            d.width, d.height
        )));
    }
    if let Some(s) = d.strokes.iter().find(|s| s.points.len() > max_points) {
        return Err(RenderError::Backend(format!(
            "the GPU backend takes strokes of up to {max_points} control points; stroke {} has \
             {} (use the CPU backend)",
            s.id,
            s.points.len()
        )));
    }
    Ok(())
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
fn schedule(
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Canvases and strokes past the device's limits are refused with a message naming the
    /// limit and the stroke (the real limits: 65535 px, 2^30 - 1 points).
    #[test]
    fn limits_name_the_canvas_and_the_stroke() {
        use kurbo::Point;
        let mut d = Drawing::new(40, 30);
        let pts: Vec<Point> = (0..7).map(|i| Point::new(i as f64, 5.0)).collect();
        d.push(crate::engine::stroke::Stroke::new(0, pts, 2.0));
        assert!(check_limits(&d, 40, 7).is_ok());
        let e = check_limits(&d, 39, 7).unwrap_err().to_string();
        assert!(e.contains("up to 39 px") && e.contains("40x30"), "{e}");
        let e = check_limits(&d, 40, 6).unwrap_err().to_string();
        assert!(
            e.contains("up to 6 control points") && e.contains("stroke 1 has 7"),
            "{e}"
        );
        assert!(check_side(&d).is_ok());
    }

    #[test]
    fn the_pool_keeps_what_its_count_and_bytes_allow() {
        let pool: Pool<Vec<u8>> = Pool::new(Vec::capacity);
        for _ in 0..POOL_MAX + 3 {
            pool.give(Vec::with_capacity(8));
        }
        assert_eq!(pool.items.lock().unwrap().len(), POOL_MAX);
        assert_eq!(pool.take().capacity(), 8, "a kept one is handed out");
        // Over the byte budget: dropped, not kept.
        pool.give(Vec::with_capacity(POOL_BYTES));
        assert!(pool.items.lock().unwrap().iter().all(|v| v.capacity() == 8));
        let empty: Pool<Vec<u8>> = Pool::new(Vec::capacity);
        assert_eq!(empty.take().capacity(), 0, "an empty pool makes a new one");
    }
}
