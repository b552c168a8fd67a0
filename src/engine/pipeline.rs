//! The whole job: raster in, fitted drawing out. [`vectorize`] runs the initialisation (or takes
//! a drawing to resume from), decides the mode, and fits; the CLI and the service both call it.
//!
//! The image is analysed once ([`init::analyse`]: ink/paper levels, textured or clean): the
//! initialisation thresholds at its levels and the mode follows its texture judgement.
//!
//! Progress goes to a callback (every fitting iteration, plus one report when the
//! initialisation is done); returning `ControlFlow::Break` from it stops the job, which still
//! returns the drawing as it stands ([`crate::engine::fit::StopReason::Cancelled`]).
//!
//! A drawing over [`init::scale::WORK_PIXELS`] is halved first ([`init::scale`]), initialised
//! and fitted at that working resolution in the mode judged on the full image, scaled back and
//! refined at full resolution ([`fit::refine`]); [`VectorizeOptions::full_resolution`] turns
//! this off, and a resumed drawing is always fitted at its own size.
//!
//! Limits: one grey image per call; frames of a clip are separate calls.

use crate::engine::fit::{self, FitOptions, FitReport, Mode, Progress, Stage};
use crate::engine::init::{self, Analysis, InitOptions, InitReport};
use crate::engine::metrics;
use crate::engine::render::{GrayImage, RenderError, Renderer};
use crate::engine::stroke::{Drawing, StrokeId};
use std::ops::ControlFlow;
use std::time::{Duration, Instant};

/// How to choose the mode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ModeChoice {
    /// From the input ([`init::is_textured`]).
    #[default]
    Auto,
    Clean,
    Textured,
}

impl std::str::FromStr for ModeChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(ModeChoice::Auto),
            "clean" => Ok(ModeChoice::Clean),
            "textured" => Ok(ModeChoice::Textured),
            _ => Err(format!(
                "unknown mode {s:?}; expected auto, clean or textured"
            )),
        }
    }
}

/// Parameter groups frozen for every stroke.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GroupFreeze {
    pub points: bool,
    pub width: bool,
    pub texture: bool,
}

impl std::str::FromStr for GroupFreeze {
    type Err = String;
    /// A comma-separated list of `points`, `width`, `texture` (empty: nothing frozen).
    fn from_str(s: &str) -> Result<Self, String> {
        let mut f = GroupFreeze::default();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            match part {
                "points" => f.points = true,
                "width" => f.width = true,
                "texture" => f.texture = true,
                _ => {
                    return Err(format!(
                        "unknown group {part:?}; expected points, width or texture"
                    ))
                }
            }
        }
        Ok(f)
    }
}

/// Options of a job.
#[derive(Clone, Debug, Default)]
pub struct VectorizeOptions {
    pub mode: ModeChoice,
    /// Iteration cap per stage; `None` uses the mode's defaults, `Some(0)` skips the fit.
    pub iterations: Option<u32>,
    /// Wall-clock cap of the fit.
    pub time_limit: Option<Duration>,
    pub seed: u64,
    pub freeze: GroupFreeze,
    /// Strokes held entirely fixed (ids of the `init` drawing).
    pub frozen_strokes: Vec<StrokeId>,
    /// Start from this drawing instead of the initialisation.
    pub init: Option<Drawing>,
    pub init_options: InitOptions,
    /// Iterations each stroke keeps its sample layout ([`FitOptions::relayout_every`], at
    /// least 1); `None`: the default, a new layout every iteration.
    pub relayout_every: Option<u32>,
    /// Highest degree of the width polynomial on clean input ([`FitOptions::width_degree`],
    /// at most [`crate::engine::init::width_fit::MAX_WIDTH_DEGREE`]; 0: one constant width per
    /// stroke); `None`: the default, [`crate::engine::fit::CLEAN_WIDTH_DEGREE`].
    pub width_degree: Option<usize>,
    /// Initialise and fit at the input's resolution even when it is large (no working
    /// resolution, [`init::scale`]). Slower on scans, and their strokes then depend on the
    /// resolution.
    pub full_resolution: bool,
}

/// What a job did.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    pub mode: Mode,
    /// The initialisation's report; `None` when the job resumed from a drawing.
    pub init: Option<InitReport>,
    pub fit: FitReport,
    pub strokes: usize,
    /// PSNR of the drawing's rendering against the input, dB.
    pub psnr: f64,
    pub elapsed: Duration,
    /// Scale of the image the drawing was initialised and fitted at, before its refinement at
    /// full resolution ([`init::scale`]): 1 at the input's resolution, ½, ¼… for large scans.
    pub working_scale: f64,
}

/// A finished job.
#[derive(Clone, Debug)]
pub struct Outcome {
    pub drawing: Drawing,
    pub report: Report,
}

/// Why a job could not run.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum VectorizeError {
    #[error("the initial drawing is {dw}x{dh} but the image is {iw}x{ih}")]
    InitSize { dw: u32, dh: u32, iw: u32, ih: u32 },
    #[error("the initial drawing is invalid: {0}")]
    InvalidInit(String),
    #[error("frozen stroke {0} is not in the initial drawing")]
    UnknownStroke(StrokeId),
    #[error("the image is empty")]
    EmptyImage,
    #[error(transparent)]
    Render(#[from] RenderError),
    /// The learned cues' models failed on this image.
    #[error(transparent)]
    Learned(#[from] init::learned::LearnedError),
}

/// Fixed part of [`memory_estimate`], bytes.
pub const MEMORY_BASE_BYTES: u64 = 16 << 20;
/// Bytes per input pixel of [`memory_estimate`]: a fit at full resolution (the working
/// resolution's guard can keep a fine-lined scan there) of dense line art, with room to spare.
pub const MEMORY_BYTES_PER_PIXEL: u64 = 96;

/// The most memory a [`vectorize`] of a `width × height` image takes beyond the program's own:
/// [`MEMORY_BASE_BYTES`] + [`MEMORY_BYTES_PER_PIXEL`] per pixel. Measured peaks (CPU renderer,
/// docs/benchmarks.md "Scans") stay under it: 77 MB at 1 MP (dense: 92 MB), 289 MB for a
/// 4.2 MP fit at full resolution, 226 MB for an A4 page at 300 dpi at its working resolution.
/// The decoded upload and the encoded results come on top.
pub fn memory_estimate(width: u32, height: u32) -> u64 {
    MEMORY_BASE_BYTES + MEMORY_BYTES_PER_PIXEL * u64::from(width) * u64::from(height)
}

/// Whether the image looks textured.
pub fn detect_mode(img: &GrayImage) -> Mode {
    mode_of(&init::analyse(img))
}

/// The mode an image's analysis calls for.
fn mode_of(analysis: &Analysis) -> Mode {
    if analysis.textured {
        Mode::Textured
    } else {
        Mode::Clean
    }
}

/// Vectorizes `img`: initialise (or resume from `opts.init`), then fit. A large drawing is
/// initialised and fitted at a working resolution, then refined at its own (module docs).
pub fn vectorize(
    img: &GrayImage,
    opts: &VectorizeOptions,
    renderer: &dyn Renderer,
    on_progress: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<Outcome, VectorizeError> {
    let start = Instant::now();
    if img.width == 0 || img.height == 0 {
        return Err(VectorizeError::EmptyImage);
    }
    let analysis = opts.init.is_none().then(|| init::analyse(img));
    if let Some(a) = &analysis {
        let levels = if opts.full_resolution {
            0
        } else {
            init::scale::working_levels(img, &a.levels)
        };
        if levels > 0 {
            return vectorize_scaled(img, levels, a, opts, renderer, on_progress, start);
        }
    }
    vectorize_at(img, analysis, opts, renderer, on_progress, start)
}

/// [`vectorize`] at a working resolution `levels` halvings below `img`'s, then
/// [`fit::refine`] at full resolution. The mode is judged on the full image (`analysis`),
/// where grain is still grain.
fn vectorize_scaled(
    img: &GrayImage,
    levels: u32,
    analysis: &Analysis,
    opts: &VectorizeOptions,
    renderer: &dyn Renderer,
    on_progress: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
    start: Instant,
) -> Result<Outcome, VectorizeError> {
    let mut small = fit::downsample2(img);
    for _ in 1..levels {
        small = fit::downsample2(&small);
    }
    let f = f64::from(1u32 << levels);
    let mut inner = opts.clone();
    if inner.mode == ModeChoice::Auto {
        inner.mode = if mode_of(analysis) == Mode::Textured {
            ModeChoice::Textured
        } else {
            ModeChoice::Clean
        };
    }
    // Previews in the input's coordinates, as at full resolution.
    let mut up = |p: &Progress| {
        let mut q = p.clone();
        q.preview = p
            .preview
            .as_ref()
            .map(|d| fit::scale_drawing(d, f, img.width, img.height));
        on_progress(&q)
    };
    let working = vectorize_at(&small, None, &inner, renderer, &mut up, start)?;
    let mode = working.report.mode;
    let mut drawing = fit::scale_drawing(&working.drawing, f, img.width, img.height);
    let mut fit_report = working.report.fit;
    // The time limit caps the fitting, as at full resolution: the refinement gets what the
    // working resolution's fit left of it.
    let left = opts
        .time_limit
        .map(|t| t.saturating_sub(fit_report.elapsed));
    let iterations = opts
        .iterations
        .map_or(fit::REFINE_ITERATIONS, |n| n.min(fit::REFINE_ITERATIONS));
    let refine = fit_report.stopped == fit::StopReason::Done
        && iterations > 0
        && left.is_none_or(|t| !t.is_zero());
    if refine {
        let mut fo = fit_options(mode, img, opts);
        fo.time_limit = left;
        let r = fit::refine(&mut drawing, img, renderer, &fo, iterations, on_progress).map_err(
            |e| match e {
                fit::FitError::Render(r) => VectorizeError::Render(r),
            },
        )?;
        fit_report.refine_iterations = r.refine_iterations;
        fit_report.loss = r.loss;
        fit_report.stopped = r.stopped;
    } else {
        fit_report.loss = mse(&renderer.render(&drawing)?, img);
    }
    fit_report.elapsed = start.elapsed();
    let psnr = metrics::raster::psnr_from_mse(fit_report.loss);
    let report = Report {
        mode,
        init: working.report.init,
        fit: fit_report,
        strokes: drawing.strokes.len(),
        psnr,
        elapsed: start.elapsed(),
        working_scale: 1.0 / f,
    };
    Ok(Outcome { drawing, report })
}

/// The fit's options for `mode` on `img`, with the job's overrides.
fn fit_options(mode: Mode, img: &GrayImage, opts: &VectorizeOptions) -> FitOptions {
    let mut fo = FitOptions::for_input(mode, img.width, img.height);
    fo.seed = opts.seed;
    fo.time_limit = opts.time_limit;
    if let Some(k) = opts.relayout_every {
        fo.relayout_every = k.max(1);
    }
    if let Some(n) = opts.width_degree {
        fo.width_degree = n.min(init::width_fit::MAX_WIDTH_DEGREE);
    }
    if let Some(n) = opts.iterations {
        fo.geometry_iterations = n;
        if mode == Mode::Textured {
            fo.texture_iterations = n;
        }
    }
    fo
}

/// [`vectorize`] at `img`'s own resolution; `analysis` is `img`'s when the caller made it.
fn vectorize_at(
    img: &GrayImage,
    analysis: Option<Analysis>,
    opts: &VectorizeOptions,
    renderer: &dyn Renderer,
    on_progress: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
    start: Instant,
) -> Result<Outcome, VectorizeError> {
    let (mut drawing, init_report) = match &opts.init {
        Some(d) => {
            if (d.width, d.height) != (img.width, img.height) {
                return Err(VectorizeError::InitSize {
                    dw: d.width,
                    dh: d.height,
                    iw: img.width,
                    ih: img.height,
                });
            }
            d.validate().map_err(VectorizeError::InvalidInit)?;
            crate::engine::splat::budget::check(d).map_err(VectorizeError::InvalidInit)?;
            (d.clone(), None)
        }
        None => {
            // The initialisation's analysis also gives the mode (its report's `textured`).
            let analysis = analysis.unwrap_or_else(|| init::analyse(img));
            let (d, r) = init::try_initialise_analysed(img, Some(&analysis), &opts.init_options)?;
            (d, Some(r))
        }
    };
    for &id in &opts.frozen_strokes {
        let s = drawing
            .strokes
            .iter_mut()
            .find(|s| s.id == id)
            .ok_or(VectorizeError::UnknownStroke(id))?;
        s.freeze.stroke = true;
    }
    drawing.freeze.points |= opts.freeze.points;
    drawing.freeze.width |= opts.freeze.width;
    drawing.freeze.texture |= opts.freeze.texture;
    let mode = match opts.mode {
        ModeChoice::Clean => Mode::Clean,
        ModeChoice::Textured => Mode::Textured,
        ModeChoice::Auto => match &init_report {
            Some(r) if r.textured => Mode::Textured,
            Some(_) => Mode::Clean,
            // A resumed job has no initialisation: the image is analysed for its mode alone.
            None => mode_of(&init::analyse(img)),
        },
    };
    let fo = fit_options(mode, img, opts);
    let first = Progress {
        stage: Stage::Init,
        iteration: 0,
        iterations: 0,
        loss: mse(&renderer.render(&drawing)?, img),
        strokes: drawing.strokes.len(),
        elapsed: start.elapsed(),
        preview: Some(drawing.clone()),
    };
    let cancelled = on_progress(&first).is_break();
    let fit_report = if cancelled || opts.iterations == Some(0) {
        FitReport::skipped(mode, first.loss, cancelled)
    } else {
        fit::fit(&mut drawing, img, renderer, &fo, on_progress).map_err(|e| match e {
            fit::FitError::Render(r) => VectorizeError::Render(r),
        })?
    };
    // The fit's final loss is the MSE of the final drawing: no second render for the PSNR.
    let psnr = metrics::raster::psnr_from_mse(fit_report.loss);
    let report = Report {
        mode,
        init: init_report,
        fit: fit_report,
        strokes: drawing.strokes.len(),
        psnr,
        elapsed: start.elapsed(),
        working_scale: 1.0,
    };
    Ok(Outcome { drawing, report })
}

/// Mean squared error of a rendering against the input (their sizes match by construction;
/// a mismatch reads as an infinite error rather than a panic).
pub(crate) fn mse(rendered: &GrayImage, input: &GrayImage) -> f64 {
    metrics::mse(rendered, input).unwrap_or(f64::INFINITY)
}
