//! Fitting (paper sections 3.3 and 5.1, DESIGN.md section 5): gradient descent of a drawing's
//! parameters on the MSE between its rendering and the input.
//!
//! [`fit`] runs the stages of a [`Mode`]: *geometry* (control points, a constant width on clean
//! input, the ink and paper levels) and, on textured input, *texture* (16×32 texture logits,
//! width polynomial up to degree 8, stepped in its Bernstein basis ([`crate::engine::bernstein`]), density;
//! the centerlines held, so the point regularisers of [`regular`] are not run). Between blocks
//! of iterations it edits the topology ([`edit`]: prune faint strokes, add strokes where input
//! ink is not drawn, drop control points that are not needed; at the end of a stage once more
//! the strokes left under others, [`edit::prune_redundant`]), and it stops a stage when the
//! loss has stopped moving, at the iteration cap, at the time cap,
//! or when the progress callback asks it to.
//!
//! With a kept layout (`relayout_every` N > 1) on a backend that chains iterations on its
//! device ([`Renderer::fit_chain`]: the GPU backend), the N iterations of each layout run
//! there in one go (loss, gradient and Adam step; one read-back per chain, not per
//! iteration); the fit then reports them one by one from the chain's losses. A chain ends at
//! the stage's cap and at the next scheduled edit; the progress of its iterations comes when
//! it has run, with the drawing (and preview) at its last step, and an edit or a stop on
//! convergence inside it comes after its last step.
//!
//! Limits: one image at a time (each of the service's workers runs one fit; on the GPU backend
//! the scheduler batches the iterations of the fits that call it at once, so a fit needs no
//! batch of its own; chains of one length run together, apart from single iterations); the
//! loss is the plain MSE of the renderer.

pub mod edit;
pub mod regular;

use crate::engine::optim::{Adam, Groups, LearningRates};
use crate::engine::render::{GrayImage, KeptLayout, RenderError, Renderer};
use crate::engine::stroke::{Drawing, Texture};
use std::ops::ControlFlow;
use std::time::{Duration, Instant};

/// Kind of input, which decides the stages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Flat ink: geometry only, constant widths, solid 1×1 texture.
    Clean,
    /// Brush work: geometry, then texture, variable width and density.
    Textured,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Clean => "clean",
            Mode::Textured => "textured",
        }
    }
}

/// A stage of the fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// The initialisation is done (reported once, before the first iteration).
    Init,
    /// The geometry stage at half resolution (coarse to fine).
    Coarse,
    /// Control points, width, ink/paper levels.
    Geometry,
    /// Texture, width polynomial, density (textured input only).
    Texture,
}

impl Stage {
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Init => "init",
            Stage::Coarse => "coarse",
            Stage::Geometry => "geometry",
            Stage::Texture => "texture",
        }
    }
}

/// Images with a shorter side than this (px) are fitted at full resolution only.
pub const COARSE_MIN_SIDE: u32 = 128;

/// Texture rows (across the stroke) and columns (along it) in the texture stage.
pub const TEXTURE_ROWS: usize = 16;
pub const TEXTURE_COLS: usize = 32;
/// Length of one texture period along a stroke, px (sets the initial `k`).
pub const TEXTURE_PERIOD_PX: f64 = 96.0;
/// Highest degree of the width polynomial in the texture stage.
pub const TEXTURE_WIDTH_DEGREE: usize = 8;

/// Options of a fit.
#[derive(Clone, Debug)]
pub struct FitOptions {
    pub mode: Mode,
    /// Iteration cap of the geometry stage at half resolution, before the full-resolution one
    /// (0: none; skipped on images smaller than [`COARSE_MIN_SIDE`]).
    pub coarse_iterations: u32,
    /// Iteration cap of the geometry stage.
    pub geometry_iterations: u32,
    /// Iteration cap of the texture stage (textured mode only).
    pub texture_iterations: u32,
    /// Wall-clock cap of the whole fit.
    pub time_limit: Option<Duration>,
    pub lr: LearningRates,
    /// The learning rates decay exponentially over a stage to this fraction at its cap.
    pub lr_final: f64,
    /// Iterations between topology edits (0: never edit).
    pub edit_every: u32,
    /// Topology edits stop this many iterations before a stage ends, so the last strokes settle.
    pub settle: u32,
    /// A stage stops when the loss fell by less than this fraction over `converge_window`.
    pub converge_tol: f64,
    pub converge_window: u32,
    /// Iterations each stroke keeps its sample layout for ([`KeptLayout`]; 1: a new layout
    /// every iteration). The layout is held fixed within an iteration anyway; keeping it
    /// longer saves laying it out again (a kept layout's samples follow the stroke to their
    /// arc lengths and their rows follow its width, but their counts, bands and caps stay
    /// those of the layout). On the GPU backend N > 1 runs each layout's N iterations on the
    /// device in one submission ([`Renderer::fit_chain`]). On ../shared/bench 4 now scores
    /// clean PSNR within the spread of 1 (34.58 against 34.57 dB, means over six and eleven
    /// learning rates), dense 0.05 dB lower and textured the same (README, "A kept layout's
    /// rows follow its width"). Default 1: on the CPU 4 saves no time measurably, and on a
    /// real GPU what chains save is not measured yet.
    pub relayout_every: u32,
    pub edits: edit::EditOptions,
    /// Seeds the small jitter of fresh texture logits.
    pub seed: u64,
}

/// Clean input's geometry-stage work budget, in megapixel-iterations ([`FitOptions::for_input`]).
pub const CLEAN_WORK: f64 = 40.0;
/// Fewest geometry iterations on clean input (the large drawings).
pub const CLEAN_ITERATIONS_MIN: u32 = 70;
/// Most geometry iterations on clean input (the small drawings).
pub const CLEAN_ITERATIONS_MAX: u32 = 150;

impl FitOptions {
    /// Defaults for a mode.
    /// [`Self::for_mode`] with the geometry stage's iteration count scaled to the input's
    /// size: on clean input, [`CLEAN_WORK`] megapixel-iterations, between
    /// [`CLEAN_ITERATIONS_MIN`] and [`CLEAN_ITERATIONS_MAX`] (150 at 512 × 512, 70 from about
    /// 760 × 760 up). Small drawings are cheap per iteration and keep improving past 70
    /// (clean bench at 256 and 512 px: PSNR +0.9 dB, length difference 5.3 → 3.6 % with
    /// 150); large ones keep the whole command near its time budget.
    pub fn for_input(mode: Mode, width: u32, height: u32) -> Self {
        let mut o = Self::for_mode(mode);
        if mode == Mode::Clean {
            let mpx = (width as f64 * height as f64 / 1e6).max(1e-6);
            o.geometry_iterations = (CLEAN_WORK / mpx)
                .round()
                .clamp(CLEAN_ITERATIONS_MIN as f64, CLEAN_ITERATIONS_MAX as f64)
                as u32;
        }
        o
    }

    pub fn for_mode(mode: Mode) -> Self {
        FitOptions {
            mode,
            // The coarse stage is off by default. On textured input half resolution blurs
            // grain into the strokes and moved centerlines (textured CD 0.96 -> 1.95 px on
            // textured_003). On clean input, at equal cost, 70 full-resolution iterations
            // beat 40 coarse + 60 full (clean bench PSNR 31.88 vs 31.71 dB), because the
            // first full-resolution iterations after the coarse stage only recover from the
            // change of scale.
            coarse_iterations: 0,
            geometry_iterations: if mode == Mode::Clean { 70 } else { 80 },
            texture_iterations: if mode == Mode::Textured { 100 } else { 0 },
            time_limit: None,
            lr: LearningRates::default(),
            lr_final: 1.0,
            edit_every: 20,
            settle: 10,
            converge_tol: 2e-3,
            converge_window: 20,
            relayout_every: 1,
            edits: edit::EditOptions {
                textured: mode == Mode::Textured,
                join: mode == Mode::Textured,
                densify_dist: if mode == Mode::Clean {
                    edit::CLEAN_DENSIFY_DIST
                } else {
                    edit::EditOptions::default().densify_dist
                },
                ..edit::EditOptions::default()
            },
            seed: 0,
        }
    }
}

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
        self.coarse_iterations + self.iterations[0] + self.iterations[1]
    }
}

/// Prepares the strokes for the clean geometry stage: a constant width.
pub fn to_constant_width(d: &mut Drawing) {
    for s in &mut d.strokes {
        if s.width.len() > 1 && !s.freeze.width_frozen() && !d.freeze.width {
            let w = s.mean_full_width() / 2.0;
            s.width = vec![w.max(crate::engine::optim::MIN_HALF_WIDTH)];
        }
    }
}

/// Prepares the strokes for the texture stage: 16×32 logits (from the current opacity, with a
/// small seeded jitter), `k` from the stroke length, width polynomial of degree 8.
pub fn to_texture_stage(d: &mut Drawing, seed: u64) {
    let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut jitter = move || {
        // SplitMix64: a handful of numbers, no need for a generator crate here.
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for s in &mut d.strokes {
        if !s.freeze.texture_frozen() && !d.freeze.texture && s.texture.logits.len() == 1 {
            let base = s.texture.logits[0].min(3.0);
            let len: f64 = s
                .segments()
                .map(|c| kurbo::ParamCurveArclen::arclen(&c, 0.05))
                .sum();
            s.texture = Texture {
                rows: TEXTURE_ROWS,
                cols: TEXTURE_COLS,
                logits: (0..TEXTURE_ROWS * TEXTURE_COLS)
                    .map(|_| base + 0.2 * jitter())
                    .collect(),
                k: (len / TEXTURE_PERIOD_PX).max(1.0),
                d: 0.0,
            };
        }
        if !s.freeze.width_frozen() && !d.freeze.width && s.width.len() < TEXTURE_WIDTH_DEGREE + 1 {
            s.width.resize(TEXTURE_WIDTH_DEGREE + 1, 0.0);
        }
    }
}

/// Errors of a fit.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FitError {
    #[error(transparent)]
    Render(#[from] RenderError),
}

/// Half-resolution copy of an image: each pixel the mean of a 2×2 block (edge blocks of odd
/// sizes average what they hold). Pixel `i` covers `[i, i+1)`, so coordinates scale by ½ exactly.
pub fn downsample2(img: &GrayImage) -> GrayImage {
    let (w, h) = (img.width as usize, img.height as usize);
    let (sw, sh) = (w.div_ceil(2), h.div_ceil(2));
    let mut data = vec![0.0f32; sw * sh];
    for (sy, row) in data.chunks_mut(sw).enumerate() {
        for (sx, v) in row.iter_mut().enumerate() {
            let (mut sum, mut n) = (0.0f32, 0.0f32);
            for y in 2 * sy..(2 * sy + 2).min(h) {
                for x in 2 * sx..(2 * sx + 2).min(w) {
                    sum += img.data[y * w + x];
                    n += 1.0;
                }
            }
            *v = sum / n;
        }
    }
    GrayImage {
        width: sw as u32,
        height: sh as u32,
        data,
    }
}

/// The drawing scaled by `f` (a power of two, so scaling there and back is exact) onto a
/// canvas of `width × height`.
pub fn scale_drawing(d: &Drawing, f: f64, width: u32, height: u32) -> Drawing {
    let mut out = d.clone();
    out.width = width;
    out.height = height;
    for s in &mut out.strokes {
        for p in &mut s.points {
            p.x *= f;
            p.y *= f;
        }
        for a in &mut s.width {
            *a *= f;
        }
    }
    out
}

/// Shared state of the stages of one fit.
struct Run<'a> {
    renderer: &'a dyn Renderer,
    opts: &'a FitOptions,
    start: Instant,
    report: FitReport,
    on_progress: &'a mut dyn FnMut(&Progress) -> ControlFlow<()>,
}

impl Run<'_> {
    /// Runs one stage for at most `cap` iterations; returns the iterations run and whether the
    /// whole fit must stop (time limit, cancel).
    /// `full` is the canvas of the input and the factor from the stage's coordinates to it
    /// (2 in the half-resolution stage), for the previews.
    fn stage(
        &mut self,
        d: &mut Drawing,
        target: &GrayImage,
        stage: Stage,
        cap: u32,
        full: (u32, u32, f64),
    ) -> Result<(u32, bool), FitError> {
        let opts = self.opts;
        let npix = (target.width as f64) * (target.height as f64);
        let texture = stage == Stage::Texture;
        let groups = Groups {
            // The texture stage holds the centerlines: free points let texture and geometry
            // trade (strokes drift into grain); measured on the bench, see the README.
            points: !texture,
            width: true,
            texture,
            density: texture,
            levels: true,
        };
        // At half resolution a pixel is two: steps in pixels halve.
        let lr = if stage == Stage::Coarse {
            LearningRates {
                points: opts.lr.points * 0.5,
                width: opts.lr.width * 0.5,
                ..opts.lr
            }
        } else {
            opts.lr
        };
        let mut adam = Adam::new();
        let mut kept = KeptLayout::new(opts.relayout_every);
        let mut history: Vec<f64> = Vec::new();
        let mut done = 0;
        let decay = |it: u32| opts.lr_final.powf((it - 1) as f64 / cap.max(1) as f64);
        // Losses of iterations a chain on the backend's device already ran (and stepped).
        let mut chained: std::collections::VecDeque<f64> = Default::default();
        for it in 1..=cap {
            let loss = match chained.pop_front() {
                Some(loss) => loss,
                None => {
                    // A chain holds the iterations of one kept layout, and ends before the
                    // stage's cap and at the next scheduled edit.
                    let mut k = opts.relayout_every.max(1).min(cap - it + 1);
                    if opts.edit_every > 0 && it + opts.settle < cap {
                        k = k.min(opts.edit_every - (it - 1) % opts.edit_every);
                    }
                    let lrs: Vec<LearningRates> =
                        (it..it + k).map(|j| lr.scaled(decay(j))).collect();
                    let run = (k > 1)
                        .then(|| {
                            self.renderer
                                .fit_chain(d, target, &mut kept, &mut adam, &lrs, groups)
                        })
                        .flatten();
                    match run {
                        Some(losses) => {
                            chained.extend(losses?);
                            chained.pop_front().unwrap_or(f64::NAN)
                        }
                        None => {
                            let mut lg = self.renderer.loss_grad_kept(d, target, &mut kept)?;
                            lg.grad.scale(npix);
                            // No geometric regularisers (`regular`): they act on control
                            // points only, and the texture stage holds the points, so there
                            // they changed nothing and took 5 % of a textured fit. In the
                            // geometry stage of textured fits they cost quality (bench,
                            // 2026-12-17: CD 0.827 -> 0.863 px, PSNR 27.86 -> 27.70 dB).
                            adam.step(d, &lg.grad, &lrs[0], groups);
                            lg.loss
                        }
                    }
                }
            };
            if self.report.initial_loss.is_nan() {
                self.report.initial_loss = loss;
            }
            history.push(loss);
            // Within a chain the drawing is already at the chain's last step.
            done = it + chained.len() as u32;
            let p = Progress {
                stage,
                iteration: it,
                iterations: cap,
                loss,
                strokes: d.strokes.len(),
                elapsed: self.start.elapsed(),
                preview: (it % PREVIEW_EVERY == 0 || it == cap)
                    .then(|| scale_drawing(d, full.2, full.0, full.1)),
            };
            if (self.on_progress)(&p).is_break() {
                self.report.stopped = StopReason::Cancelled;
                return Ok((done, true));
            }
            if opts.time_limit.is_some_and(|t| self.start.elapsed() >= t) {
                self.report.stopped = StopReason::TimeLimit;
                return Ok((done, true));
            }
            let w = opts.converge_window as usize;
            // Means of the two halves of the window, so Adam's oscillation does not read as
            // convergence.
            let converged = w >= 2 && history.len() >= w && {
                let n = history.len();
                let half = w / 2;
                let older: f64 = history[n - 2 * half..n - half].iter().sum::<f64>();
                let recent: f64 = history[n - half..].iter().sum::<f64>();
                older <= 0.0 || (older - recent) / older < opts.converge_tol
            };
            let may_edit = opts.edit_every > 0 && it + opts.settle < cap;
            if may_edit && (it % opts.edit_every == 0 || converged) {
                let e = edit::edit(d, target, self.renderer, &opts.edits, stage)?;
                self.report.pruned += e.pruned;
                self.report.added += e.added;
                self.report.removed_points += e.removed_points;
                let changed = e.changed();
                if changed {
                    history.clear();
                    kept.clear();
                    // A chain's later iterations were of the drawing before the edit.
                    chained.clear();
                }
                for id in e.touched {
                    adam.reset_stroke(id);
                }
                if changed || !converged {
                    continue;
                }
            }
            if converged {
                break;
            }
        }
        // Strokes that densify added beside others can end up under them once both settled;
        // the last edit round came `settle` iterations before the end, so drop them here.
        if opts.edit_every > 0 {
            self.report.pruned += edit::prune_redundant(d);
        }
        Ok((done, false))
    }
}

/// Fits `d` to `target` in place. Calls `on_progress` every iteration; `ControlFlow::Break`
/// stops the fit (the drawing keeps the last step). Deterministic for the same input, options
/// and renderer.
pub fn fit(
    d: &mut Drawing,
    target: &GrayImage,
    renderer: &dyn Renderer,
    opts: &FitOptions,
    on_progress: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<FitReport, FitError> {
    let mut run = Run {
        renderer,
        opts,
        start: Instant::now(),
        report: FitReport {
            mode: opts.mode,
            coarse_iterations: 0,
            iterations: [0, 0],
            initial_loss: f64::NAN,
            loss: f64::NAN,
            pruned: 0,
            added: 0,
            removed_points: 0,
            stopped: StopReason::Done,
            elapsed: Duration::ZERO,
        },
        on_progress,
    };
    if opts.mode == Mode::Clean {
        to_constant_width(d);
    }
    let mut stop = false;
    let coarse = opts.coarse_iterations > 0
        && target.width.min(target.height) >= COARSE_MIN_SIDE
        && opts.geometry_iterations > 0;
    if coarse {
        let small = downsample2(target);
        let mut ds = scale_drawing(d, 0.5, small.width, small.height);
        let (n, s) = run.stage(
            &mut ds,
            &small,
            Stage::Coarse,
            opts.coarse_iterations,
            (target.width, target.height, 2.0),
        )?;
        run.report.coarse_iterations = n;
        stop = s;
        *d = scale_drawing(&ds, 2.0, target.width, target.height);
    }
    if !stop {
        let (n, s) = run.stage(
            d,
            target,
            Stage::Geometry,
            opts.geometry_iterations,
            (target.width, target.height, 1.0),
        )?;
        run.report.iterations[0] = n;
        stop = s;
    }
    if !stop && opts.mode == Mode::Textured && opts.texture_iterations > 0 {
        to_texture_stage(d, opts.seed);
        let (n, _) = run.stage(
            d,
            target,
            Stage::Texture,
            opts.texture_iterations,
            (target.width, target.height, 1.0),
        )?;
        run.report.iterations[1] = n;
    }
    let mut report = run.report;
    report.loss =
        crate::engine::metrics::mse(&renderer.render(d)?, target).unwrap_or(f64::INFINITY);
    if report.initial_loss.is_nan() {
        report.initial_loss = report.loss;
    }
    report.elapsed = run.start.elapsed();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clean_iterations_scale_with_the_input_size() {
        let its = |w, h| FitOptions::for_input(Mode::Clean, w, h).geometry_iterations;
        assert_eq!(its(256, 256), CLEAN_ITERATIONS_MAX);
        assert_eq!(its(512, 512), CLEAN_ITERATIONS_MAX);
        assert_eq!(its(1024, 1024), CLEAN_ITERATIONS_MIN);
        assert_eq!(its(4096, 4096), CLEAN_ITERATIONS_MIN);
        let mid = its(600, 600);
        assert!(
            mid > CLEAN_ITERATIONS_MIN && mid < CLEAN_ITERATIONS_MAX,
            "{mid}"
        );
        assert!(its(0, 0) == CLEAN_ITERATIONS_MAX);
        // Textured input keeps its stage lengths.
        let t = FitOptions::for_input(Mode::Textured, 256, 256);
        let m = FitOptions::for_mode(Mode::Textured);
        assert_eq!(
            (t.geometry_iterations, t.texture_iterations),
            (m.geometry_iterations, m.texture_iterations)
        );
    }
}
