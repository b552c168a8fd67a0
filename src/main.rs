//! The `linesplat` command line.
//!
//! `linesplat vectorize INPUT -o OUT.svg [--json OUT.json] --iterations 0` turns a raster
//! drawing into initial strokes (skeleton graph initialisation; the fitting iterations come with
//! the fitting issue and are refused until then). `linesplat render DRAWING -o OUT.png` draws a
//! drawing (our JSON, or any SVG of stroked paths) with the CPU renderer. Bad input ends with a
//! message naming the file and the problem, and exit code 2; an I/O failure writing the output
//! is exit code 1.

mod eval_cmd;

use clap::{Parser, Subcommand};
use linesplat::core::export;
use linesplat::core::init::{initialise, InitOptions};
use linesplat::core::input::{decode_image, InputLimits};
use linesplat::core::render::cpu::{CpuRenderer, ReferenceRenderer};
use linesplat::core::render::Renderer;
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
        /// Fitting iterations after the initialisation. Only 0 (the initialisation alone) is
        /// available so far.
        #[arg(long, default_value_t = 0)]
        iterations: u32,
        /// Largest accepted image, in pixels (width × height).
        #[arg(long, default_value_t = InputLimits::default().max_pixels)]
        max_pixels: u64,
        /// Print nothing but errors.
        #[arg(long)]
        quiet: bool,
    },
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

fn input_error(path: &std::path::Path, problem: impl std::fmt::Display) -> Failure {
    Failure {
        code: 2,
        message: format!("{}: {problem}", path.display()),
    }
}

fn render(drawing: &PathBuf, output: &PathBuf, reference: bool) -> Result<(), Failure> {
    let bytes = std::fs::read(drawing).map_err(|e| input_error(drawing, e))?;
    let d = export::read_drawing(&bytes).map_err(|e| input_error(drawing, e))?;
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

struct VectorizeArgs<'a> {
    input: &'a PathBuf,
    output: &'a PathBuf,
    json: Option<&'a PathBuf>,
    iterations: u32,
    max_pixels: u64,
    quiet: bool,
}

fn write_file(path: &PathBuf, bytes: &[u8]) -> Result<(), Failure> {
    std::fs::write(path, bytes).map_err(|e| Failure {
        code: 1,
        message: format!("{}: {e}", path.display()),
    })
}

fn vectorize(a: VectorizeArgs) -> Result<(), Failure> {
    if a.iterations > 0 {
        return Err(Failure {
            code: 2,
            message: format!(
                "--iterations {}: the fitting iterations are not implemented yet; \
                 use --iterations 0 for the initialisation alone",
                a.iterations
            ),
        });
    }
    let start = std::time::Instant::now();
    let bytes = std::fs::read(a.input).map_err(|e| input_error(a.input, e))?;
    let limits = InputLimits {
        max_pixels: a.max_pixels,
        ..InputLimits::default()
    };
    let img = decode_image(&bytes, &limits).map_err(|e| input_error(a.input, e))?;
    let (drawing, report) = initialise(&img, &InitOptions::default());
    write_file(a.output, export::to_svg(&drawing).as_bytes())?;
    if let Some(j) = a.json {
        write_file(j, export::to_json(&drawing).as_bytes())?;
    }
    if !a.quiet {
        eprintln!(
            "{}: {} strokes, {}x{}{}, typical width {:.1} px, cues: {}, {:.0} ms",
            a.output.display(),
            report.strokes,
            img.width,
            img.height,
            if report.textured { " textured" } else { "" },
            report.typical_width,
            report.cues.join("+"),
            start.elapsed().as_secs_f64() * 1e3
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Vectorize {
            input,
            output,
            json,
            iterations,
            max_pixels,
            quiet,
        } => vectorize(VectorizeArgs {
            input,
            output,
            json: json.as_ref(),
            iterations: *iterations,
            max_pixels: *max_pixels,
            quiet: *quiet,
        }),
        Command::Render {
            drawing,
            output,
            reference,
        } => render(drawing, output, *reference),
        Command::Eval { pred, gt, json } => eval_cmd::eval(eval_cmd::EvalArgs {
            pred,
            gt,
            json: json.as_deref(),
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
