//! `p2pt log-rerun`: episodes to Rerun, as an `.rrd` file or streamed to a running viewer.

use std::path::PathBuf;

use clap::Args;

use p2pt_engine::episode::EpisodeError;

use super::output::{Failure, bad_input, other, print_json};
use crate::rerun_log::{self, DEFAULT_CONNECT_ADDR, Destination, InputError};

/// Arguments of `log-rerun`.
#[derive(Debug, Args)]
pub struct LogRerunArgs {
    /// An episode (.mcap), or a folder: every *.mcap directly inside it, one recording each.
    pub input: PathBuf,
    /// Write this .rrd file (default: `<input stem>.rrd` in the current folder).
    #[arg(short, long, value_name = "FILE", conflicts_with = "connect")]
    pub output: Option<PathBuf>,
    /// Stream to a running Rerun viewer instead: host:port or a rerun+http:// URL.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_CONNECT_ADDR)]
    pub connect: Option<String>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Bad input (exit 2) when the episode or the arguments are at fault, other failures (exit 1)
/// when writing or streaming failed.
fn classify(error: anyhow::Error) -> Failure {
    if error.downcast_ref::<EpisodeError>().is_some() || error.downcast_ref::<InputError>().is_some() {
        bad_input(error)
    } else {
        other(error)
    }
}

/// Logs the episodes and prints what went where.
pub fn run(args: LogRerunArgs) -> Result<(), Failure> {
    let log = rerun_log::log_path(&args.input, args.output.as_deref(), args.connect).map_err(classify)?;
    if args.json {
        return print_json(&log);
    }
    for episode in &log.episodes {
        let s = episode.summary;
        println!(
            "{}: {} frames, {} messages, {} entities (recording {})",
            episode.file.display(),
            s.frames,
            s.messages,
            s.entities,
            episode.recording_id
        );
    }
    match &log.destination {
        Destination::File(path) => println!("wrote {}", path.display()),
        Destination::Viewer(url) => println!("streamed to {url}"),
    }
    Ok(())
}
