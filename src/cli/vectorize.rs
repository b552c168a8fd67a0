//! `linesplat vectorize INPUT -o OUT.svg [--json OUT.json] [--brush OUT.png] ...`: a raster
//! drawing to fitted strokes (the initialisation from the skeleton graph, or an `--init`
//! drawing, then the fit), with a progress bar on a terminal and a one-line summary naming the
//! backend.
//!
//! Every output path is checked before the work (its folder exists, it is not a folder, it is
//! not the input, the `--init` drawing or another output), so a fit is never lost on a write
//! that was bound to fail. Bad input is exit code 2, naming the file; a failed write exit code 1.
//!
//! Limits: one image per call; the drawing is written only once the fit has ended (at its time
//! limit, when one is given).

use super::learned_args::LearnedArgs;
use super::output::{check_output, input_error, same_file, write_file, Failure};
use linesplat::engine::export;
use linesplat::engine::fit::{Progress, Stage};
use linesplat::engine::input::{decode_image, InputLimits};
use linesplat::engine::pipeline::{self, GroupFreeze, ModeChoice, VectorizeOptions};
use linesplat::engine::render::backend::{self, BackendChoice};
use linesplat::engine::splat::budget::MAX_CANVAS_PIXELS;
use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::PathBuf;

/// The flags of `linesplat vectorize`.
#[derive(clap::Args)]
pub struct VectorizeCmd {
    /// The raster drawing.
    input: PathBuf,
    /// Where to write the SVG (with the drawing's JSON embedded).
    #[arg(short, long)]
    output: PathBuf,
    /// Also write the drawing as linesplat JSON v1.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also write the brush textures of textured strokes as a PNG atlas.
    #[arg(long)]
    brush: Option<PathBuf>,
    /// How the SVG draws textured strokes: `mask` (the texture baked into a grey PNG mask
    /// per stroke, drawn as `linesplat render` draws it) or `mean` (flat, at the texture's
    /// mean opacity: smaller files).
    #[arg(long, default_value = "mask")]
    svg_texture: SvgTextureArg,
    /// Input kind: `auto` (detected from the image), `clean` or `textured`.
    #[arg(long, default_value = "auto")]
    mode: ModeChoice,
    /// Iteration cap per fitting stage (0: the initialisation alone). Default: the mode's
    /// schedule, which also stops early once the loss has converged.
    #[arg(long)]
    iterations: Option<u32>,
    /// Start from this drawing (linesplat JSON, or an SVG linesplat wrote, possibly edited
    /// in a vector editor) instead of the initialisation, and continue fitting it.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Parameter groups to hold fixed for every stroke: a comma list of points, width,
    /// texture.
    #[arg(long, default_value = "")]
    freeze: GroupFreeze,
    /// Ids of strokes (of the --init drawing) to hold entirely fixed; repeatable.
    #[arg(long = "freeze-stroke", value_name = "ID")]
    freeze_stroke: Vec<u64>,
    /// Seed of the fit's random choices (the jitter of fresh texture cells).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Stop fitting after this many seconds (the drawing so far is written).
    #[arg(long, value_name = "SECONDS")]
    time_limit: Option<f64>,
    /// Keep each stroke's sample layout for N fitting iterations (default 1). Faster per
    /// iteration (most of all on the GPU backend), slightly worse strokes: docs/benchmarks.md
    /// has the figures.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    relayout_every: Option<u32>,
    /// Highest degree of the width polynomial along each stroke on clean input (default 5;
    /// 0: one constant width per stroke, as centerline tracers draw). Each stroke keeps the
    /// lowest degree its ink needs, constant where the width does not change.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(0..=8))]
    width_degree: Option<u8>,
    /// Initialise and fit a large drawing at its own resolution. By default a drawing over
    /// 1024 × 1024 px is halved (while its thin strokes stay 2 px wide or more), initialised
    /// and fitted there, then refined at its own resolution: faster on scans, and the same
    /// strokes at any dpi.
    #[arg(long)]
    full_resolution: bool,
    /// Largest accepted image, in pixels (width × height; at most 2^28, the largest canvas
    /// a render draws).
    #[arg(long, default_value_t = InputLimits::default().max_pixels,
          value_parser = clap::value_parser!(u64).range(1..=MAX_CANVAS_PIXELS))]
    max_pixels: u64,
    /// Renderer: `auto` (the GPU when an adapter exists, else the CPU), `gpu` or `cpu`.
    #[arg(long, default_value = "auto")]
    backend: BackendChoice,
    /// Print nothing but errors.
    #[arg(long)]
    quiet: bool,
    /// The junction affinity: learned models and weights.
    #[command(flatten)]
    cues: Box<LearnedArgs>,
}

/// Runs `linesplat vectorize`: the flags checked and turned into [`VectorizeOptions`].
pub fn run(cmd: &VectorizeCmd) -> Result<(), Failure> {
    let VectorizeCmd {
        input,
        output,
        json,
        brush,
        svg_texture,
        mode,
        iterations,
        init,
        freeze,
        freeze_stroke,
        seed,
        time_limit,
        relayout_every,
        width_degree,
        full_resolution,
        max_pixels,
        backend,
        quiet,
        cues,
    } = cmd;
    let init_options = cues.init_options()?;
    let limit = time_limit
        .map(std::time::Duration::try_from_secs_f64)
        .transpose()
        .map_err(|_| Failure {
            code: 2,
            message: format!(
                "--time-limit {}: not a valid number of seconds",
                time_limit.unwrap_or(0.0)
            ),
        })?;
    vectorize(VectorizeArgs {
        input,
        svg: export::SvgOptions {
            texture: (*svg_texture).into(),
        },
        output,
        json: json.as_ref(),
        brush: brush.as_ref(),
        options: VectorizeOptions {
            mode: *mode,
            iterations: *iterations,
            time_limit: limit,
            seed: *seed,
            freeze: *freeze,
            frozen_strokes: freeze_stroke.clone(),
            init_options,
            relayout_every: *relayout_every,
            width_degree: width_degree.map(usize::from),
            full_resolution: *full_resolution,
            ..VectorizeOptions::default()
        },
        init: init.as_ref(),
        max_pixels: *max_pixels,
        backend: *backend,
        quiet: *quiet,
    })
}

/// `--svg-texture`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum SvgTextureArg {
    Mask,
    Mean,
}

impl From<SvgTextureArg> for export::SvgTexture {
    fn from(a: SvgTextureArg) -> Self {
        match a {
            SvgTextureArg::Mask => export::SvgTexture::Mask,
            SvgTextureArg::Mean => export::SvgTexture::MeanOpacity,
        }
    }
}

struct VectorizeArgs<'a> {
    input: &'a PathBuf,
    svg: export::SvgOptions,
    output: &'a PathBuf,
    json: Option<&'a PathBuf>,
    brush: Option<&'a PathBuf>,
    options: VectorizeOptions,
    init: Option<&'a PathBuf>,
    max_pixels: u64,
    backend: BackendChoice,
    quiet: bool,
}

/// A progress bar on a terminal (stage, iteration, loss, strokes); nothing otherwise.
fn progress_bar(enabled: bool) -> impl FnMut(&Progress) -> ControlFlow<()> {
    let bar = (enabled && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(0);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix:>8} [{bar:30}] {pos}/{len} {msg} ({elapsed})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b
    });
    let mut last_stage = None;
    move |p: &Progress| {
        if let Some(b) = &bar {
            if last_stage != Some(p.stage) {
                last_stage = Some(p.stage);
                b.set_prefix(p.stage.as_str());
                b.set_length(p.iterations as u64);
            }
            b.set_position(p.iteration as u64);
            b.set_message(format!("loss {:.5}, {} strokes", p.loss, p.strokes));
            if p.stage != Stage::Init && p.iteration >= p.iterations {
                b.finish_and_clear();
            }
        }
        ControlFlow::Continue(())
    }
}

fn vectorize(mut a: VectorizeArgs) -> Result<(), Failure> {
    let start = std::time::Instant::now();
    let outputs: Vec<&PathBuf> = [Some(a.output), a.json, a.brush]
        .into_iter()
        .flatten()
        .collect();
    for path in &outputs {
        check_output(path)?;
    }
    // An output over the input image or the --init drawing would destroy it; two outputs
    // on one file would leave only the last.
    let inputs = [Some(a.input), a.init].into_iter().flatten();
    for (i, out) in outputs.iter().enumerate() {
        let earlier = inputs.clone().chain(outputs[..i].iter().copied());
        if let Some(other) = earlier.into_iter().find(|p| same_file(p, out)) {
            return Err(Failure {
                code: 2,
                message: format!(
                    "{}: is also {} on this command line; give each output its own file",
                    out.display(),
                    other.display()
                ),
            });
        }
    }
    let bytes = std::fs::read(a.input).map_err(|e| input_error(a.input, e))?;
    let limits = InputLimits {
        max_pixels: a.max_pixels,
        ..InputLimits::default()
    };
    let img = decode_image(&bytes, &limits).map_err(|e| input_error(a.input, e))?;
    if let Some(path) = a.init {
        let b = std::fs::read(path).map_err(|e| input_error(path, e))?;
        let d = export::read_drawing(&b).map_err(|e| input_error(path, e))?;
        a.options.init = Some(d);
    }
    let init_path = a.init;
    let selected = backend::select(a.backend).map_err(|e| Failure {
        code: 2,
        message: format!("--backend {}: {e}", a.backend.as_str()),
    })?;
    let renderer = selected.renderer.as_ref();
    if !a.quiet {
        eprintln!(
            "linesplat: backend {} ({})",
            renderer.name(),
            selected.detail
        );
    }
    let mut bar = progress_bar(!a.quiet);
    let out = pipeline::vectorize(&img, &a.options, renderer, &mut bar).map_err(|e| {
        match (init_path, &e) {
            (Some(p), pipeline::VectorizeError::InitSize { .. })
            | (Some(p), pipeline::VectorizeError::InvalidInit(_))
            | (Some(p), pipeline::VectorizeError::UnknownStroke(_)) => input_error(p, e),
            _ => input_error(a.input, e),
        }
    })?;
    let d = &out.drawing;
    write_file(a.output, export::to_svg_with(d, &a.svg).as_bytes())?;
    if let Some(j) = a.json {
        write_file(j, export::to_json(d).as_bytes())?;
    }
    if let Some(b) = a.brush {
        match export::brush_png(d) {
            Ok(Some(png)) => write_file(b, &png)?,
            Ok(None) => {
                if !a.quiet {
                    eprintln!(
                        "linesplat: no textured strokes, so no brush PNG was written to {}",
                        b.display()
                    );
                }
            }
            Err(e) => {
                return Err(Failure {
                    code: 1,
                    message: format!("{}: {e}", b.display()),
                })
            }
        }
    }
    if !a.quiet {
        let r = &out.report;
        let cues = r.init.as_ref().map_or_else(
            || "resumed".to_string(),
            |i| format!("cues {}", i.cues.join("+")),
        );
        let working = if r.working_scale < 1.0 {
            format!(
                " (fitted at {}x{})",
                working_side(img.width, r.working_scale),
                working_side(img.height, r.working_scale)
            )
        } else {
            String::new()
        };
        eprintln!(
            "{}: {} strokes, {}x{}{working} {}, {} iterations{}, {cues}, PSNR {:.2} dB, {:.2} s, {}",
            a.output.display(),
            r.strokes,
            img.width,
            img.height,
            r.mode.as_str(),
            r.fit.total_iterations(),
            match r.fit.stopped {
                linesplat::engine::fit::StopReason::Done => "",
                linesplat::engine::fit::StopReason::TimeLimit => " (time limit)",
                linesplat::engine::fit::StopReason::Cancelled => " (stopped)",
            },
            r.psnr,
            start.elapsed().as_secs_f64(),
            renderer.name()
        );
    }
    Ok(())
}

/// A side at the working scale (a power of two below 1: each halving rounds up).
fn working_side(side: u32, scale: f64) -> u32 {
    let mut s = side;
    let mut f = 1.0;
    while f > scale {
        s = s.div_ceil(2);
        f *= 0.5;
    }
    s
}
