//! `p2pt info`, `p2pt recover`, `p2pt verify`: episodes and datasets on disk.

use std::path::PathBuf;

use anyhow::anyhow;
use clap::{Args, ValueEnum};
use serde::Serialize;

use p2pt_engine::episode::dataset::{Dataset, Filter, set_verification};
use p2pt_engine::episode::recover::recover;
use p2pt_engine::episode::{EpisodeReader, Source, Verification};
use p2pt_engine::tool::ToolCategory;

use super::output::{Failure, bad_input, print_json};

/// Arguments of `info`.
#[derive(Debug, Args)]
pub struct InfoArgs {
    /// An episode (.mcap) or a folder of episodes (a dataset).
    pub path: PathBuf,
    /// Only episodes of this task (datasets).
    #[arg(long)]
    pub task: Option<String>,
    /// Only episodes of this tool category (datasets).
    #[arg(long)]
    pub tool: Option<ToolCategory>,
    /// Only episodes from this source (datasets).
    #[arg(long, value_enum)]
    pub source: Option<SourceArg>,
    /// Only episodes with this verification status (datasets).
    #[arg(long, value_enum)]
    pub status: Option<StatusArg>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Episode sources on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SourceArg {
    /// Human demonstration clips.
    Human,
    /// Robot demonstrations.
    Robot,
    /// Policy rollouts.
    Rollout,
}

impl From<SourceArg> for Source {
    fn from(s: SourceArg) -> Self {
        match s {
            SourceArg::Human => Source::Human,
            SourceArg::Robot => Source::Robot,
            SourceArg::Rollout => Source::Rollout,
        }
    }
}

/// Verification statuses on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum StatusArg {
    /// Kept for training.
    Accepted,
    /// Discarded (the file stays on disk).
    Rejected,
    /// Not reviewed yet.
    NeedsReview,
}

impl From<StatusArg> for Verification {
    fn from(s: StatusArg) -> Self {
        match s {
            StatusArg::Accepted => Verification::Accepted,
            StatusArg::Rejected => Verification::Rejected,
            StatusArg::NeedsReview => Verification::NeedsReview,
        }
    }
}

/// Prints what a recording or dataset holds.
pub fn info(args: InfoArgs) -> Result<(), Failure> {
    if args.path.is_dir() {
        return dataset_info(args);
    }
    let reader = EpisodeReader::open(&args.path).map_err(bad_input)?;
    let info = reader.info().map_err(bad_input)?;
    if args.json {
        return print_json(&info);
    }
    let m = &info.meta;
    println!(
        "{}  ({:.1} MB, {} chunks)",
        info.path.display(),
        info.bytes as f64 / 1e6,
        info.chunks
    );
    println!(
        "  task         {} ({}), source {:?}, seed {:?}",
        m.task, m.tool, m.source, m.seed
    );
    println!("  instruction  {}", m.instruction);
    println!("  verification {:?} {}", m.verification, m.note);
    println!(
        "  duration     {:.2} s at {:.1} fps, {} messages, written by p2pt {}",
        info.duration, m.fps, info.messages, m.software_version
    );
    println!("  {:<32} {:<26} {:>8} {:>9}", "topic", "schema", "count", "rate Hz");
    for c in &info.channels {
        println!("  {:<32} {:<26} {:>8} {:>9.2}", c.topic, c.schema, c.count, c.rate_hz());
    }
    Ok(())
}

fn dataset_info(args: InfoArgs) -> Result<(), Failure> {
    let ds = Dataset::open(&args.path).map_err(bad_input)?;
    let filter = Filter {
        task: args.task.clone(),
        tool: args.tool,
        source: args.source.map(Into::into),
        verification: args.status.map(Into::into),
    };
    let entries: Vec<_> = ds.filter(&filter).collect();
    let stats = ds.stats();
    if args.json {
        #[derive(Serialize)]
        struct Out<'a> {
            root: &'a std::path::Path,
            stats: &'a p2pt_engine::episode::dataset::DatasetStats,
            episodes: Vec<&'a p2pt_engine::episode::dataset::DatasetEntry>,
            bad: &'a [p2pt_engine::episode::dataset::BadEpisode],
        }
        return print_json(&Out {
            root: &ds.root,
            stats: &stats,
            episodes: entries,
            bad: &ds.bad,
        });
    }
    println!(
        "{}: {} episodes, {:.1} s, {} unreadable",
        ds.root.display(),
        stats.episodes,
        stats.total_duration_s,
        stats.bad_files
    );
    println!(
        "  {:<40} {:<12} {:<8} {:>8} {:<13} note",
        "file", "tool", "source", "dur s", "status"
    );
    for e in &entries {
        println!(
            "  {:<40} {:<12} {:<8} {:>8.2} {:<13} {}",
            e.file,
            e.info.meta.tool.to_string(),
            format!("{:?}", e.info.meta.source).to_lowercase(),
            e.info.duration,
            format!("{:?}", e.verification),
            e.note
        );
    }
    println!("  discarded per category (rejected / reviewed):");
    for (tool, (rejected, reviewed)) in &stats.discard_per_tool {
        if *reviewed > 0 {
            println!(
                "    {tool:<12} {rejected}/{reviewed} ({:.0}%)",
                100.0 * *rejected as f64 / *reviewed as f64
            );
        }
    }
    for b in &ds.bad {
        println!("  unreadable: {}", b.error);
    }
    Ok(())
}

/// Arguments of `recover`.
#[derive(Debug, Args)]
pub struct RecoverArgs {
    /// The damaged recording (it is not modified).
    pub file: PathBuf,
    /// Where to write the restored copy (default: `<file stem>.recovered.mcap` beside it).
    #[arg(short, long)]
    pub out: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Restores a crashed recording.
pub fn run_recover(args: RecoverArgs) -> Result<(), Failure> {
    let out = args.out.clone().unwrap_or_else(|| {
        let stem = args
            .file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "episode".into());
        args.file.with_file_name(format!("{stem}.recovered.mcap"))
    });
    let report = recover(&args.file, &out).map_err(bad_input)?;
    if args.json {
        return print_json(&report);
    }
    println!(
        "restored {} messages ({} chunks, {} metadata records) from {} into {}",
        report.messages,
        report.chunks,
        report.metadata,
        report.input.display(),
        report.output.display()
    );
    if let Some(why) = &report.stopped {
        println!("  the rest of the input was unreadable: {why}");
    }
    Ok(())
}

/// Arguments of `verify`.
#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// The episode (inside its dataset folder).
    pub file: PathBuf,
    /// New status.
    #[arg(long, value_enum)]
    pub status: StatusArg,
    /// Reviewer's note.
    #[arg(long, default_value = "")]
    pub note: String,
}

/// Sets an episode's verification in its dataset's sidecar (the media is not rewritten).
pub fn verify(args: VerifyArgs) -> Result<(), Failure> {
    let root = args
        .file
        .parent()
        .map(|p| {
            if p.as_os_str().is_empty() {
                std::path::Path::new(".")
            } else {
                p
            }
        })
        .unwrap_or(std::path::Path::new("."));
    let name = args
        .file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| bad_input(anyhow!("{} names no file", args.file.display())))?;
    set_verification(root, &name, args.status.into(), &args.note).map_err(bad_input)?;
    println!(
        "{name}: {:?} (in {})",
        Verification::from(args.status),
        root.join(p2pt_engine::episode::dataset::SIDECAR).display()
    );
    Ok(())
}
