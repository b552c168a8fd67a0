//! Using linesplat as a library: one raster drawing in, its fitted strokes out as SVG (with the
//! drawing's JSON embedded) and, optionally, as linesplat JSON v1.
//!
//! The same steps as `linesplat vectorize`, without the command line's checks and progress
//! bar: decode the image within the input limits, pick the renderer (the GPU when one is there,
//! else the CPU), run [`pipeline::vectorize`] (the initialisation from the skeleton graph, then
//! the fit), and write the formats of [`export`].
//!
//! Run: `cargo run --release --example vectorize -- IN.png OUT.svg [OUT.json]`.

use linesplat::engine::export;
use linesplat::engine::fit::Progress;
use linesplat::engine::input::{decode_image, InputLimits};
use linesplat::engine::pipeline::{self, VectorizeOptions};
use linesplat::engine::render::backend::{self, BackendChoice};
use std::ops::ControlFlow;
use std::process::ExitCode;

fn run(input: &str, svg: &str, json: Option<&str>) -> Result<(), String> {
    let bytes = std::fs::read(input).map_err(|e| format!("{input}: {e}"))?;
    let image =
        decode_image(&bytes, &InputLimits::default()).map_err(|e| format!("{input}: {e}"))?;
    let renderer = backend::select(BackendChoice::Auto)?.renderer;
    // The default options are those of `linesplat vectorize` with no flags: the mode detected
    // from the image and its schedule of iterations.
    let options = VectorizeOptions::default();
    // The progress callback sees every iteration; returning `ControlFlow::Break` stops the fit
    // and keeps the drawing so far.
    let mut progress = |_: &Progress| ControlFlow::Continue(());
    let outcome = pipeline::vectorize(&image, &options, renderer.as_ref(), &mut progress)
        .map_err(|e| format!("{input}: {e}"))?;
    std::fs::write(svg, export::to_svg(&outcome.drawing)).map_err(|e| format!("{svg}: {e}"))?;
    if let Some(json) = json {
        std::fs::write(json, export::to_json(&outcome.drawing))
            .map_err(|e| format!("{json}: {e}"))?;
    }
    let r = &outcome.report;
    println!(
        "{svg}: {} strokes, {} mode, PSNR {:.2} dB, {:.2} s",
        r.strokes,
        r.mode.as_str(),
        r.psnr,
        r.elapsed.as_secs_f64()
    );
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (input, svg, json) = match args.as_slice() {
        [i, s] => (i, s, None),
        [i, s, j] => (i, s, Some(j.as_str())),
        _ => {
            eprintln!("usage: vectorize IN.png OUT.svg [OUT.json]");
            return ExitCode::from(2);
        }
    };
    match run(input, svg, json) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vectorize: {e}");
            ExitCode::from(2)
        }
    }
}
