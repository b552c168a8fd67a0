//! `linesplat render DRAWING -o OUT.png`: draws a drawing (linesplat JSON, the benchmark's stroke
//! JSON, or any SVG of stroked paths) to a grey PNG with the fast CPU renderer, or the f64
//! reference renderer with `--reference`; `--frame N` renders one frame of a clip.
//!
//! Limits: the canvas is checked against `--max-pixels` before it is allocated; the GPU backend
//! is not used here.

use super::output::{check_output, input_error, same_file, Failure};
use linesplat::engine::input::InputLimits;
use linesplat::engine::render::cpu::{CpuRenderer, ReferenceRenderer};
use linesplat::engine::render::Renderer;
use linesplat::engine::splat::budget::MAX_CANVAS_PIXELS;
use linesplat::engine::{clip, export};
use std::path::PathBuf;

/// The flags of `linesplat render`.
#[derive(clap::Args)]
pub struct RenderCmd {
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
    /// For a clip (linesplat-clip JSON): the frame to render, from 0.
    #[arg(long)]
    frame: Option<usize>,
}

/// Runs `linesplat render`.
pub fn run(cmd: &RenderCmd) -> Result<(), Failure> {
    render(
        &cmd.drawing,
        &cmd.output,
        cmd.reference,
        cmd.max_pixels,
        cmd.frame,
    )
}

/// The drawing in `bytes`: a drawing, or frame `frame` of a clip.
fn read(bytes: &[u8], frame: Option<usize>) -> Result<linesplat::engine::Drawing, String> {
    let text = std::str::from_utf8(bytes).ok();
    let is_clip = text.is_some_and(|t| t.contains("\"linesplat-clip\""));
    match (is_clip, frame) {
        (true, Some(f)) => {
            let c = clip::format::from_json(text.unwrap_or_default()).map_err(|e| e.to_string())?;
            if f >= c.frames.len() {
                return Err(format!(
                    "--frame {f}: the clip has {} frames (0 to {})",
                    c.frames.len(),
                    c.frames.len() - 1
                ));
            }
            Ok(c.frame(f))
        }
        (true, None) => Err("is a clip: say which frame to render with --frame N".into()),
        (false, Some(_)) => {
            Err("--frame is for clips (linesplat-clip JSON); this is a drawing".into())
        }
        (false, None) => export::read_drawing(bytes).map_err(|e| e.to_string()),
    }
}

fn render(
    drawing: &PathBuf,
    output: &PathBuf,
    reference: bool,
    max_pixels: u64,
    frame: Option<usize>,
) -> Result<(), Failure> {
    check_output(output)?;
    if same_file(drawing, output) {
        return Err(input_error(
            output,
            "is also the drawing to render; give the PNG its own file",
        ));
    }
    let bytes = std::fs::read(drawing).map_err(|e| input_error(drawing, e))?;
    let d = read(&bytes, frame).map_err(|e| input_error(drawing, e))?;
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
