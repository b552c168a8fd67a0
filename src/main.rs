//! The `linesplat` binary: parses the command line and hands it to [`cli::run`]; the commands
//! live in `src/cli/`, the work in the library (`linesplat::engine`, `linesplat::service`).

mod cli;

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    // Probing for a GPU adapter (`--backend auto`) loads Mesa's Vulkan drivers, whose Wayland
    // code makes libwayland print "error: XDG_RUNTIME_DIR is invalid or not set" on a headless
    // machine, which would break `--quiet`. Pointing the variable at the temp dir (no socket
    // there, so the connection fails quietly) keeps stderr clean. Set before any thread starts.
    #[cfg(unix)]
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    let cli = cli::Cli::parse();
    match cli::run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("linesplat: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
