//! `p2pt`: the P2P-T workstation's command line (and, in later releases, the desktop app).
//!
//! Every subcommand is a thin layer over an engine function. Results print for people by
//! default and as JSON with `--json`; exit code 0 on success, 2 on bad input or arguments,
//! 1 on other failures.

mod cli;
mod gui;
mod playback;
mod rerun_log;
mod scene3d;

use std::process::ExitCode;

use clap::Parser;

/// Vulkan's loader and Mesa complain on stderr when `XDG_RUNTIME_DIR` is unset (headless
/// machines, CI): point it at a private temporary folder before anything else runs.
fn ensure_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    let dir = std::env::temp_dir().join("p2pt-xdg-runtime");
    if std::fs::create_dir_all(&dir).is_ok() {
        // SAFETY: called first thing in `main`, before any thread exists, so no other code can
        // read the environment concurrently.
        #[allow(unsafe_code)]
        unsafe {
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
}

fn main() -> ExitCode {
    ensure_runtime_dir();
    let args = cli::Cli::parse();
    cli::init_tracing(args.verbose, args.quiet);
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("error: {}", failure.message());
            ExitCode::from(failure.exit_code())
        }
    }
}
