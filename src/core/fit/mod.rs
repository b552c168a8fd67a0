//! Fitting (paper sections 3.3 and 5.1, DESIGN.md section 5): gradient descent of a drawing's
//! parameters on the MSE between its rendering and the input.
//!
//! [`fit`] runs the stages of a [`Mode`]: *geometry* (control points, a constant width on clean
//! input, the ink and paper levels) and, on textured input, *texture* (16×32 texture logits,
//! width polynomial up to degree 8, density, plus the geometric regularisers of
//! [`regular`]). Between blocks of iterations it edits the topology ([`edit`]: prune faint
//! strokes, add strokes where input ink is not drawn, drop control points that are not needed),
//! and it stops a stage when the loss has stopped moving, at the iteration cap, at the time cap,
//! or when the progress callback asks it to.
//!
//! Limits: one image at a time (batches go through [`Renderer::loss_grad_batch`] in the service);
//! the loss is the plain MSE of the renderer.

pub mod adam;
pub mod edit;
pub mod regular;

use crate::core::render::{GrayImage, RenderError, Renderer};
use crate::core::splat::DrawingGrad;
use crate::core::stroke::{Drawing, Texture};
use adam::{Adam, Groups, LearningRates};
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
    /// Control points, width, ink/paper levels.
    Geometry,
    /// Texture, width polynomial, density (textured input only).
    Texture,
}

impl Stage {
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Init => "init",
            Stage::Geometry => "geometry",
            Stage::Texture => "texture",
        }
    }
}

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
    /// Iteration cap of the geometry stage.
    pub geometry_iterations: u32,
    /// Iteration cap of the texture stage (textured mode only).
    pub texture_iterations: u32,
    /// Wall-clock cap of the whole fit.
    pub time_limit: Option<Duration>,
    pub lr: LearningRates,
    /// Iterations between topology edits (0: never edit).
    pub edit_every: u32,
    /// Topology edits stop this many iterations before a stage ends, so the last strokes settle.
    pub settle: u32,
    /// A stage stops when the loss fell by less than this fraction over `converge_window`.
    pub converge_tol: f64,
    pub converge_window: u32,
    pub edits: edit::EditOptions,
    /// Seeds the small jitter of fresh texture logits.
    pub seed: u64,
}

impl FitOptions {
    /// Defaults for a mode.
    pub fn for_mode(mode: Mode) -> Self {
        FitOptions {
            mode,
            geometry_iterations: 150,
            texture_iterations: if mode == Mode::Textured { 150 } else { 0 },
            time_limit: None,
            lr: LearningRates::default(),
            edit_every: 40,
            settle: 20,
            converge_tol: 2e-3,
            converge_window: 20,
            edits: edit::EditOptions::default(),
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
}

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
    /// Iterations run per stage (geometry, texture).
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
        self.iterations[0] + self.iterations[1]
    }
}

/// Scales the gradient from a mean over pixels to a sum, so Adam's ε is negligible.
fn scale(grad: &mut DrawingGrad, k: f64) {
    for s in &mut grad.strokes {
        s.points.iter_mut().for_each(|p| *p *= k);
        s.width.iter_mut().for_each(|w| *w *= k);
        s.logits.iter_mut().for_each(|l| *l *= k);
        s.k *= k;
        s.d *= k;
    }
    grad.ink *= k;
    grad.paper *= k;
    grad.density *= k;
}

/// Prepares the strokes for the clean geometry stage: a constant width.
pub fn to_constant_width(d: &mut Drawing) {
    for s in &mut d.strokes {
        if s.width.len() > 1 && !s.freeze.width_frozen() && !d.freeze.width {
            let w = s.mean_full_width() / 2.0;
            s.width = vec![w.max(adam::MIN_HALF_WIDTH)];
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
    let start = Instant::now();
    let npix = (target.width as f64) * (target.height as f64);
    let mut report = FitReport {
        mode: opts.mode,
        iterations: [0, 0],
        initial_loss: f64::NAN,
        loss: f64::NAN,
        pruned: 0,
        added: 0,
        removed_points: 0,
        stopped: StopReason::Done,
        elapsed: Duration::ZERO,
    };
    let mut stages = vec![(Stage::Geometry, opts.geometry_iterations)];
    if opts.mode == Mode::Textured && opts.texture_iterations > 0 {
        stages.push((Stage::Texture, opts.texture_iterations));
    }
    if opts.mode == Mode::Clean {
        to_constant_width(d);
    }
    'stages: for (si, &(stage, cap)) in stages.iter().enumerate() {
        if stage == Stage::Texture {
            to_texture_stage(d, opts.seed);
        }
        let groups = match stage {
            Stage::Init | Stage::Geometry => Groups {
                points: true,
                width: true,
                texture: false,
                density: false,
                levels: true,
            },
            Stage::Texture => Groups {
                points: true,
                width: true,
                texture: true,
                density: true,
                levels: true,
            },
        };
        let mut adam = Adam::new();
        let mut history: Vec<f64> = Vec::new();
        for it in 1..=cap {
            let mut lg = renderer.loss_grad(d, target)?;
            if report.initial_loss.is_nan() {
                report.initial_loss = lg.loss;
            }
            history.push(lg.loss);
            scale(&mut lg.grad, npix);
            if stage == Stage::Texture {
                regular::add_gradient(d, &mut lg.grad, &regular::Weights::default());
            }
            adam.step(d, &lg.grad, &opts.lr, groups);
            report.iterations[si] = it;
            let p = Progress {
                stage,
                iteration: it,
                iterations: cap,
                loss: lg.loss,
                strokes: d.strokes.len(),
                elapsed: start.elapsed(),
            };
            if on_progress(&p).is_break() {
                report.stopped = StopReason::Cancelled;
                break 'stages;
            }
            if opts.time_limit.is_some_and(|t| start.elapsed() >= t) {
                report.stopped = StopReason::TimeLimit;
                break 'stages;
            }
            let w = opts.converge_window as usize;
            let converged = w > 0 && history.len() > w && {
                let old = history[history.len() - 1 - w];
                old <= 0.0 || (old - lg.loss) / old < opts.converge_tol
            };
            let may_edit = opts.edit_every > 0 && it + opts.settle < cap;
            if may_edit && (it % opts.edit_every == 0 || converged) {
                let e = edit::edit(d, target, renderer, &opts.edits, stage)?;
                report.pruned += e.pruned;
                report.added += e.added;
                report.removed_points += e.removed_points;
                if e.changed() {
                    history.clear();
                }
                let changed = e.changed();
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
    }
    report.loss = crate::core::pipeline::mse(&renderer.render(d)?, target);
    if report.initial_loss.is_nan() {
        report.initial_loss = report.loss;
    }
    report.elapsed = start.elapsed();
    Ok(report)
}
