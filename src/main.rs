//! The `linesplat` command line.
//!
//! `linesplat render DRAWING -o OUT.png` draws a drawing (our JSON, or any SVG of stroked paths)
//! with the CPU renderer. Bad input ends with a message naming the file and the problem, and
//! exit code 2; an I/O failure writing the output is exit code 1.

use clap::{Parser, Subcommand};
use linesplat::core::export;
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Render {
            drawing,
            output,
            reference,
        } => render(drawing, output, *reference),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("linesplat: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
