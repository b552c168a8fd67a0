//! [`GpuRenderer`], the [`Renderer`] of the GPU backend: what a caller's thread does before
//! and after the device.
//!
//! Owns: opening the device and its scheduler thread ([`GpuRenderer::open`], one per process
//! through [`GpuRenderer::shared`]), the caller's share of each call (the sample layout, kept
//! or fresh, and the pack, into pooled objects; the strokes' gradients from the reply,
//! [`super::pack::unpack_grad`]), the hand-off of a fit's kept-layout iterations to the device
//! ([`Renderer::fit_chain`]), and the limits checked before anything is packed (canvas side,
//! control points per stroke).
//!
//! Behaviour: after a device loss every call runs on the CPU renderer ([`CpuRenderer`]);
//! `loss_grad_batch` packs its jobs in parallel (rayon) and sends them as one request.
//!
//! Limits: a canvas over [`layout::MAX_SIDE`] px a side, or a stroke of more than
//! [`layout::MAX_POINTS`] control points, is refused with a [`RenderError::Backend`] naming the
//! CPU backend.

use super::adam_pack::AdamPack;
use super::context::{self, GpuContext};
use super::layout;
use super::pack::{self, JobPack};
use super::pool::Pool;
use super::scheduler::{schedule, ChainRequest, Reply, Request, Stats, DEFAULT_WINDOW};
use super::targets::SharedTarget;
use crate::engine::optim::{Adam, Groups, LearningRates};
use crate::engine::render::cpu::CpuRenderer;
use crate::engine::render::{check, GrayImage, KeptLayout, LossGrad, RenderError, Renderer};
use crate::engine::splat;
use crate::engine::stroke::Drawing;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex, OnceLock};
use std::time::Duration;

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
}
