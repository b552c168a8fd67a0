//! The `linesplat` command line.
//!
//! `linesplat vectorize INPUT -o OUT.svg [--json OUT.json] [--brush OUT.png] [--svg-texture mask|mean] [--mode ..]
//! [--iterations N] [--init FILE] [--freeze ..] [--seed N] [--relayout-every N] [--backend auto|gpu|cpu] [--quiet]`
//! turns a raster drawing into fitted strokes (initialisation from the skeleton graph, then the
//! fit), with a progress bar on a terminal and a one-line summary naming the backend. `linesplat render DRAWING -o OUT.png` draws a
//! drawing (our JSON, or any SVG of stroked paths) with the CPU renderer. `linesplat serve`
//! runs the HTTP service (library module `linesplat::service`). Bad input ends with a
//! message naming the file and the problem, and exit code 2; an I/O failure writing the output
//! is exit code 1.

mod eval_cmd;
mod learned_args;

use clap::{Parser, Subcommand};
use linesplat::engine::export;
use linesplat::engine::fit::{Progress, Stage};
use linesplat::engine::input::{decode_image, InputLimits};
use linesplat::engine::pipeline::{self, GroupFreeze, ModeChoice, VectorizeOptions};
use linesplat::engine::render::backend::{self, BackendChoice};
use linesplat::engine::render::cpu::{CpuRenderer, ReferenceRenderer};
use linesplat::engine::render::Renderer;
use linesplat::engine::splat::budget::MAX_CANVAS_PIXELS;
use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "linesplat",
    version,
    about = "Raster line art to editable Bézier strokes"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Vectorize a raster drawing (PNG, JPEG, WebP, BMP, TIFF, GIF) into strokes, as SVG.
    Vectorize {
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
        /// iteration (most of all on the GPU backend), slightly worse strokes: the README's
        /// "Kept sample layouts" has the figures.
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
        relayout_every: Option<u32>,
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
        cues: Box<learned_args::LearnedArgs>,
    },
    /// Run the HTTP service: vectorization jobs, progress over SSE, stored results (see the
    /// README's "Service" section; every flag also reads a LINESPLAT_* environment variable).
    #[cfg(feature = "service")]
    Serve(linesplat::service::ServeArgs),
    /// API keys of the service: add (prints the token once), list, revoke.
    #[cfg(feature = "service")]
    #[command(subcommand)]
    Keys(linesplat::service::keys::KeysCommand),
    /// Render a drawing (linesplat JSON, or an SVG of stroked paths) to a grey PNG.
    Render {
        /// The drawing: `.json` (linesplat v1 or the benchmark's stroke JSON) or `.svg`.
        drawing: PathBuf,
        /// Where to write the PNG.
        #[arg(short, long)]
        output: PathBuf,
        /// Use the slow f64 reference renderer instead of the fast CPU path.
        #[arg(long)]
        reference: bool,
        /// Largest canvas rendered, in pixels (width × height; at most 16384 px a side and
        /// 2^28 pixels, the largest canvas a render draws).
        #[arg(long, default_value_t = InputLimits::default().max_pixels,
              value_parser = clap::value_parser!(u64).range(1..=MAX_CANVAS_PIXELS))]
        max_pixels: u64,
    },
    /// Score predictions (NAME.svg, optionally NAME.json) against ground truth in the
    /// benchmark's format (NAME.json, NAME.png, optionally NAME.ref.png).
    Eval {
        /// Folder of predictions.
        #[arg(long)]
        pred: PathBuf,
        /// Folder of ground-truth items.
        #[arg(long)]
        gt: PathBuf,
        /// Also write the means and per-image rows as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

/// A failure with the exit code it maps to.
struct Failure {
    code: u8,
    message: String,
}

/// Refuses an output path that cannot be written before the work that fills it (a fit can
/// take minutes, and it was lost when the write failed at the end): its folder must exist, and
/// the path must not be a folder. Permissions are left to the write itself.
fn check_output(path: &std::path::Path) -> Result<(), Failure> {
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => std::path::Path::new("."),
    };
    let problem = if path.is_dir() {
        "is a folder, not a file to write".to_string()
    } else if !folder.is_dir() {
        format!(
            "cannot be written: the folder {} does not exist",
            folder.display()
        )
    } else {
        return Ok(());
    };
    Err(Failure {
        code: 2,
        message: format!("{}: {problem}", path.display()),
    })
}

/// Whether two paths name one file, whether or not it exists yet (outputs need not): their
/// folders resolved, then the file names compared.
fn same_file(a: &std::path::Path, b: &std::path::Path) -> bool {
    let resolve = |p: &std::path::Path| {
        let folder = match p.parent() {
            Some(f) if !f.as_os_str().is_empty() => f,
            _ => std::path::Path::new("."),
        };
        let name = p.file_name()?;
        let real = std::fs::canonicalize(p).ok();
        real.or_else(|| Some(std::fs::canonicalize(folder).ok()?.join(name)))
    };
    match (resolve(a), resolve(b)) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

fn input_error(path: &std::path::Path, problem: impl std::fmt::Display) -> Failure {
    Failure {
        code: 2,
        message: format!("{}: {problem}", path.display()),
    }
}

fn render(
    drawing: &PathBuf,
    output: &PathBuf,
    reference: bool,
    max_pixels: u64,
) -> Result<(), Failure> {
    check_output(output)?;
    if same_file(drawing, output) {
        return Err(input_error(
            output,
            "is also the drawing to render; give the PNG its own file",
        ));
    }
    let bytes = std::fs::read(drawing).map_err(|e| input_error(drawing, e))?;
    let d = export::read_drawing(&bytes).map_err(|e| input_error(drawing, e))?;
    // The canvas is allocated as a raster: refuse one that would not fit before it is.
    let limits = InputLimits {
        max_pixels,
        ..InputLimits::default()
    };
    if !limits.allows(d.width, d.height) {
        return Err(input_error(
            drawing,
            format!(
                "the canvas is {}x{}, larger than the limit of {} px a side or {} pixels \
                 (--max-pixels)",
                d.width, d.height, limits.max_side, limits.max_pixels
            ),
        ));
    }
    let img = if reference {
        ReferenceRenderer.render(&d)
    } else {
        CpuRenderer::new().render(&d)
    }
    .map_err(|e| input_error(drawing, e))?;
    let png = img.to_png().map_err(|e| Failure {
        code: 1,
        message: format!("encoding PNG: {e}"),
    })?;
    std::fs::write(output, png).map_err(|e| Failure {
        code: 1,
        message: format!("{}: {e}", output.display()),
    })?;
    eprintln!(
        "rendered {} strokes at {}x{} to {}",
        d.strokes.len(),
        d.width,
        d.height,
        output.display()
    );
    Ok(())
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

fn write_file(path: &PathBuf, bytes: &[u8]) -> Result<(), Failure> {
    std::fs::write(path, bytes).map_err(|e| Failure {
        code: 1,
        message: format!("{}: {e}", path.display()),
    })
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
        eprintln!(
            "{}: {} strokes, {}x{} {}, {} iterations{}, {cues}, PSNR {:.2} dB, {:.2} s, {}",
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

fn main() -> ExitCode {
    // Probing for a GPU adapter (`--backend auto`) loads Mesa's Vulkan drivers, whose Wayland
    // code makes libwayland print "error: XDG_RUNTIME_DIR is invalid or not set" on a headless
    // machine, which would break `--quiet`. Pointing the variable at the temp dir (no socket
    // there, so the connection fails quietly) keeps stderr clean. Set before any thread starts.
    #[cfg(unix)]
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Vectorize {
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
            max_pixels,
            backend,
            quiet,
            cues,
        } => match cues.init_options().and_then(|init_options| {
            time_limit
                .map(std::time::Duration::try_from_secs_f64)
                .transpose()
                .map(|l| (l, init_options))
                .map_err(|_| Failure {
                    code: 2,
                    message: format!(
                        "--time-limit {}: not a valid number of seconds",
                        time_limit.unwrap_or(0.0)
                    ),
                })
        }) {
            Err(f) => Err(f),
            Ok((limit, init_options)) => vectorize(VectorizeArgs {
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
                    ..VectorizeOptions::default()
                },
                init: init.as_ref(),
                max_pixels: *max_pixels,
                backend: *backend,
                quiet: *quiet,
            }),
        },
        Command::Render {
            drawing,
            output,
            reference,
            max_pixels,
        } => render(drawing, output, *reference, *max_pixels),
        Command::Eval { pred, gt, json } => eval_cmd::eval(eval_cmd::EvalArgs {
            pred,
            gt,
            json: json.as_deref(),
        }),
        #[cfg(feature = "service")]
        Command::Serve(args) => linesplat::service::run_cli(args).map_err(|e| Failure {
            code: e.exit_code(),
            message: e.to_string(),
        }),
        #[cfg(feature = "service")]
        Command::Keys(cmd) => linesplat::service::keys::run_cli(cmd).map_err(|e| Failure {
            code: e.exit_code(),
            message: e.to_string(),
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("linesplat: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
