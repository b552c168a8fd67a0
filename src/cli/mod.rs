//! The `linesplat` command line: the flags of every command (clap) and the dispatch to the
//! command's module.
//!
//! - `vectorize` ([`vectorize`]): a raster drawing to fitted strokes, as SVG (and JSON, brush PNG);
//! - `video` ([`video`]): a clip of frames to one set of tracked strokes;
//! - `render` ([`render`]): a drawing (or one frame of a clip) to a grey PNG;
//! - `eval` ([`eval`]): scores predictions against ground truth in the benchmark's format;
//! - `serve`, `keys` and `healthcheck` (feature `service`): the HTTP service, its API keys and
//!   its readiness probe, in the library's `linesplat::service`.
//!
//! Bad input ends with a message naming the file and the problem, and exit code 2; an I/O
//! failure writing an output is exit code 1 ([`Failure`]).

mod eval;
mod learned_args;
mod output;
mod render;
mod vectorize;
mod video;

pub use output::Failure;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "linesplat",
    version,
    about = "Raster line art to editable Bézier strokes"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Vectorize a raster drawing (PNG, JPEG, WebP, BMP, TIFF, GIF) into strokes, as SVG.
    Vectorize(vectorize::VectorizeCmd),
    /// Run the HTTP service: vectorization jobs, progress over SSE, stored results (see
    /// docs/service.md; every flag also reads a LINESPLAT_* environment variable).
    #[cfg(feature = "service")]
    Serve(linesplat::service::ServeArgs),
    /// API keys of the service: add (prints the token once), list, revoke.
    #[cfg(feature = "service")]
    #[command(subcommand)]
    Keys(linesplat::service::keys::KeysCommand),
    /// Ask a running service on this machine whether it is ready (GET /readyz): exit 0 when
    /// it answers 200, else 1 (the container image's health probe).
    #[cfg(feature = "service")]
    Healthcheck(linesplat::service::healthcheck::HealthcheckArgs),
    /// Vectorize a clip (a folder of frames, several images, or an animated GIF, APNG or
    /// WebP) into one set of strokes with stable ids that moves through it.
    Video(video::VideoCmd),
    /// Render a drawing (linesplat JSON, or an SVG of stroked paths) to a grey PNG.
    Render(render::RenderCmd),
    /// Score predictions (NAME.svg, optionally NAME.json) against ground truth in the
    /// benchmark's format (NAME.json, NAME.png, optionally NAME.ref.png).
    Eval(eval::EvalCmd),
}

/// Runs the command the line names.
pub fn run(cli: &Cli) -> Result<(), Failure> {
    match &cli.command {
        Command::Vectorize(cmd) => vectorize::run(cmd),
        Command::Video(cmd) => video::run(cmd),
        Command::Render(cmd) => render::run(cmd),
        Command::Eval(cmd) => eval::run(cmd),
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
        #[cfg(feature = "service")]
        Command::Healthcheck(args) => {
            linesplat::service::healthcheck::run_cli(args).map_err(|e| Failure {
                code: e.exit_code(),
                message: e.to_string(),
            })
        }
    }
}
