//! Fitting (paper sections 3.3 and 5.1, docs/design.md section 6): gradient descent of a drawing's
//! parameters on the MSE between its rendering and the input.
//!
//! [`fit`] runs the stages of a [`Mode`]: *geometry* (control points, on clean input a width
//! polynomial of degree [`FitOptions::width_degree`] whose swell [`width_model::cap_swell`]
//! holds and whose degree [`width_model::select_width_degree`] lowers at the end, the ink and
//! paper levels) and, on textured input, *texture* (16×32 texture logits,
//! width polynomial up to degree 8, stepped in its Bernstein basis
//! ([`crate::engine::bernstein`]), density; the centerlines held, so the point regularisers of
//! [`regular`] are not run). Between blocks of iterations it edits the topology ([`edit`]:
//! prune faint strokes, add strokes where input ink is not drawn, drop control points that are
//! not needed; at the end of a stage once more the strokes left under others,
//! [`edit::prune_redundant`]), and it stops a stage when the loss has stopped moving, at the
//! iteration cap, at the time cap, or when the progress callback asks it to.
//!
//! With a kept layout (`relayout_every` N > 1) on a backend that chains iterations on its
//! device ([`Renderer::fit_chain`]: the GPU backend), the N iterations of each layout run
//! there in one go (loss, gradient and Adam step; one read-back per chain, not per
//! iteration); the fit then reports them one by one from the chain's losses. A chain ends at
//! the stage's cap and at the next scheduled edit; the progress of its iterations comes when
//! it has run, with the drawing (and preview) at its last step, and an edit or a stop on
//! convergence inside it comes after its last step.
//!
//! This module owns the loop ([`fit`] and the stages it runs: steps, chains, edits,
//! convergence, time cap and progress) and [`refine`], the full-resolution stage after a fit at
//! a working resolution; its files `options.rs` hold [`FitOptions`] and
//! [`Mode`], `stage.rs` the [`Stage`]s and what each starts from, `report.rs` what the fit
//! reports ([`Progress`], [`FitReport`], [`FitError`]); all are re-exported here.
//!
//! Limits: one image at a time (each of the service's workers runs one fit; on the GPU backend
//! the scheduler batches the iterations of the fits that call it at once, so a fit needs no
//! batch of its own; chains of one length run together, apart from single iterations); the
//! loss is the plain MSE of the renderer.

pub mod edit;
mod options;
pub mod regular;
mod report;
mod stage;
pub mod width_model;

pub use options::{
    FitOptions, Mode, CLEAN_ITERATIONS_MAX, CLEAN_ITERATIONS_MIN, CLEAN_WORK, COARSE_MIN_SIDE,
};
pub use report::{FitError, FitReport, Progress, StopReason, PREVIEW_EVERY};
pub use stage::{
    downsample2, scale_drawing, to_constant_width, to_texture_stage, to_width_degree, Stage,
    CLEAN_WIDTH_DEGREE, TEXTURE_COLS, TEXTURE_PERIOD_PX, TEXTURE_ROWS, TEXTURE_WIDTH_DEGREE,
};

use crate::engine::optim::{Adam, Groups, LearningRates};
use crate::engine::render::{GrayImage, KeptLayout, Renderer};
use crate::engine::stroke::Drawing;
use std::ops::ControlFlow;
use std::time::{Duration, Instant};

/// Shared state of the stages of one fit.
struct Run<'a> {
    renderer: &'a dyn Renderer,
    opts: &'a FitOptions,
    start: Instant,
    report: FitReport,
    on_progress: &'a mut dyn FnMut(&Progress) -> ControlFlow<()>,
}

impl Run<'_> {
    /// The report of the finished fit: the final drawing's loss (one render) and the time.
    fn finish(self, d: &Drawing, target: &GrayImage) -> Result<FitReport, FitError> {
        let mut report = self.report;
        report.loss =
            crate::engine::metrics::mse(&self.renderer.render(d)?, target).unwrap_or(f64::INFINITY);
        if report.initial_loss.is_nan() {
            report.initial_loss = report.loss;
        }
        report.elapsed = self.start.elapsed();
        Ok(report)
    }

    /// Clean input: no stroke's width swells past [`FitOptions::width_swell`] times the median
    /// of its width's Bernstein coefficients ([`width_model::cap_swell`]), after every step
    /// (on a device chain, after the chain).
    fn cap_swell(&self, d: &mut Drawing) {
        if self.opts.mode == Mode::Clean {
            width_model::cap_swell(d, self.opts.width_swell);
        }
    }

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
        // Textured input's refinement refits what the working resolution blurred (texture,
        // width, density) with the centerlines held, as its texture stage does.
        let texture =
            stage == Stage::Texture || (stage == Stage::Refine && opts.mode == Mode::Textured);
        let groups = Groups {
            // The texture stage holds the centerlines: free points let texture and geometry
            // trade (strokes drift into grain; see docs/benchmarks.md).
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
                            self.cap_swell(d);
                            chained.pop_front().unwrap_or(f64::NAN)
                        }
                        None => {
                            let mut lg = self.renderer.loss_grad_kept(d, target, &mut kept)?;
                            lg.grad.scale(npix);
                            // No geometric regularisers (`regular`): they act on control
                            // points only, and the texture stage holds the points, so there
                            // they would change nothing and only take time; in the geometry
                            // stage of textured fits they cost quality (see
                            // docs/benchmarks.md).
                            adam.step(d, &lg.grad, &lrs[0], groups);
                            self.cap_swell(d);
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
                if opts.mode == Mode::Clean {
                    // Strokes the edits added come with the initialisation's degree.
                    to_width_degree(d, opts.width_degree);
                }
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

/// Iterations of [`refine`] after a fit at a working resolution (the pipeline's default).
pub const REFINE_ITERATIONS: u32 = 20;

/// The learning rates' decay over [`refine`] ([`FitOptions::lr_final`]): the scaled-up drawing
/// is already close, and full steps would shake it by more than the refinement gains.
pub const REFINE_LR_FINAL: f64 = 0.1;

/// Refines `d`, fitted at a working resolution and scaled up to `target`'s canvas, on `target`
/// for at most `iterations`, with the topology frozen (no edits; clean strokes keep their width
/// degrees). On clean input the control points, widths and levels move; on textured input the
/// textures, widths, density and levels, with the centerlines held as in its texture stage. The
/// report counts the iterations in [`FitReport::refine_iterations`]; `opts` gives the learning
/// rates (decaying to [`REFINE_LR_FINAL`] of them), convergence, time cap and layout keeping.
pub fn refine(
    d: &mut Drawing,
    target: &GrayImage,
    renderer: &dyn Renderer,
    opts: &FitOptions,
    iterations: u32,
    on_progress: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<FitReport, FitError> {
    let opts = FitOptions {
        edit_every: 0,
        lr_final: REFINE_LR_FINAL,
        ..opts.clone()
    };
    let mut run = Run {
        renderer,
        opts: &opts,
        start: Instant::now(),
        report: FitReport::skipped(opts.mode, f64::NAN, false),
        on_progress,
    };
    let (n, _) = run.stage(
        d,
        target,
        Stage::Refine,
        iterations,
        (target.width, target.height, 1.0),
    )?;
    run.report.refine_iterations = n;
    run.finish(d, target)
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
            refine_iterations: 0,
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
        to_width_degree(d, opts.width_degree);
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
    if opts.mode == Mode::Clean {
        width_model::select_width_degree(d);
    }
    run.finish(d, target)
}
