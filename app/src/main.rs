//! `p2pt`: the P2P-T workstation's command line (and, in later releases, the desktop app).
//!
//! Every subcommand is a thin layer over an engine function. Results print for people by
//! default and as JSON with `--json`; exit code 0 on success, 2 on bad input or arguments,
//! 1 on other failures.

mod cli;
mod rerun_log;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    cli::init_tracing(args.verbose, args.quiet);
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("error: {:#}", failure.error());
            ExitCode::from(failure.exit_code())
        }
    }
}
