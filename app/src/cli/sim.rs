//! `p2pt sim collect|human` and `p2pt eval`: robot demonstrations, synthetic human clips and
//! closed-loop evaluation in the simulator.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::anyhow;
use clap::{Args, Subcommand};

use p2pt_engine::sim::collect::{CollectConfig, CollectReport, RecordOptions, collect};
use p2pt_engine::sim::depth_noise::StereoDepthNoise;
use p2pt_engine::sim::eval::{EvalConfig, EvalReport, RolloutOptions, evaluate};
use p2pt_engine::sim::human::{self, HumanClipConfig};
use p2pt_engine::sim::policy::{PolicySpec, parse_tasks};
use p2pt_engine::sim::world::default_cameras;
use p2pt_engine::sim::{SimAssets, SimConfig, SimError, TaskKind, Thresholds};
use p2pt_engine::tool::ToolLibrary;

use p2pt_engine::outputs::{self, Overwrite};

use super::output::{Failure, bad_input, other, output_failure, print_json};
use super::progress::TerminalProgress;

/// `p2pt sim …`.
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Record scripted-expert robot demonstrations of a task as episodes.
    Collect(CollectArgs),
    /// Generate synthetic human demonstration clips (the Stage-1 corpus).
    Human(HumanArgs),
}

/// Arguments of `sim collect`.
#[derive(Debug, Args)]
pub struct CollectArgs {
    /// Task: hammer, cup, brush, screwdriver, knife or spoon.
    #[arg(long)]
    pub task: String,
    /// Number of episodes.
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Output folder.
    #[arg(short, long)]
    pub out: PathBuf,
    /// First seed (episode k uses seed + k).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Camera resolution WIDTHxHEIGHT (D435 intrinsics scaled).
    #[arg(long, default_value = "320x240")]
    pub size: String,
    /// Do not render or store camera views (states and actions only).
    #[arg(long)]
    pub no_images: bool,
    /// Keep episodes whose success test failed instead of dropping them.
    #[arg(long)]
    pub keep_failures: bool,
    /// Success thresholds (default: assets/configs/tasks.toml).
    #[arg(long)]
    pub thresholds: Option<PathBuf>,
    /// Replace episodes of these seeds that exist in the output folder already (without it the
    /// command refuses before it starts and lists them).
    #[arg(long)]
    pub overwrite: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `sim human`.
#[derive(Debug, Args)]
pub struct HumanArgs {
    /// Number of clips (split over the categories like the paper's corpus, or as `--mix`).
    #[arg(long, default_value_t = 20)]
    pub clips: usize,
    /// A category mix in the layout of `assets/configs/human_corpus.toml` instead of the
    /// paper's (`assets/configs/human_corpus_balanced.toml`: every category alike, so that
    /// `--clips 34` holds two clips of each of the 17).
    #[arg(long, value_name = "FILE")]
    pub mix: Option<PathBuf>,
    /// Output folder.
    #[arg(short, long)]
    pub out: PathBuf,
    /// Corpus seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Image resolution WIDTHxHEIGHT.
    #[arg(long, default_value = "320x240")]
    pub size: String,
    /// Depth like a stereo camera's instead of the renderer's exact depth: `d435` (disparity
    /// noise, about 1 mm at 0.5 m and 3.6 mm at 1 m, the stereo shadow, 1 mm steps) or a TOML
    /// file of `p2pt_engine::sim::depth_noise::StereoDepthNoise` settings (missing keys: the
    /// D435's).
    #[arg(long, value_name = "d435|FILE")]
    pub depth_noise: Option<String>,
    /// Replace clips of this corpus that exist in the output folder already (without it the
    /// command refuses before it starts and lists them).
    #[arg(long)]
    pub overwrite: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Policy: `expert`, `replay:<folder of demonstrations>` or a `p2pt train policy` run
    /// folder.
    #[arg(long, default_value = "expert")]
    pub policy: String,
    /// A learned policy acts on the simulator's exact tool pose instead of the online
    /// tracker's (reported as "oracle pose", for comparison only).
    #[arg(long)]
    pub oracle_pose: bool,
    /// Tasks: `all` or a comma-separated list.
    #[arg(long, default_value = "all")]
    pub task: String,
    /// Trials per task.
    #[arg(long, default_value_t = 50)]
    pub trials: usize,
    /// Evaluation seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder: the report (eval.json, eval.md) and the saved trials (default: a new
    /// folder recordings/eval/run_<UTC date-time> per run).
    #[arg(short, long)]
    pub out: Option<PathBuf>,
    /// Replace the report and saved trials that exist in the output folder already (without it
    /// the command refuses before it starts and lists them).
    #[arg(long)]
    pub overwrite: bool,
    /// Trials per task saved as episodes (.mcap and .rrd).
    #[arg(long, default_value_t = 1)]
    pub save: usize,
    /// Success thresholds (default: assets/configs/tasks.toml).
    #[arg(long)]
    pub thresholds: Option<PathBuf>,
    /// Longest trial (simulated seconds).
    #[arg(long, default_value_t = 40.0)]
    pub max_seconds: f64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Evaluate something other than a policy.
    #[command(subcommand)]
    pub what: Option<EvalWhat>,
}

/// What `eval` evaluates besides a policy.
#[derive(Debug, clap::Subcommand)]
pub enum EvalWhat {
    /// A trained world model: future-pose error per horizon step on held-out tracked clips,
    /// against the constant-pose and constant-velocity baselines.
    WorldModel(super::train::EvalWorldModelArgs),
}

pub(crate) fn sim_error(e: SimError) -> Failure {
    match e {
        SimError::Config { .. }
        | SimError::Thresholds { .. }
        | SimError::UnknownTask(_)
        | SimError::UnknownTool(_)
        | SimError::Policy { .. } => bad_input(e),
        e => other(e),
    }
}

/// Parses `WIDTHxHEIGHT`.
pub fn parse_size(text: &str) -> Result<(u32, u32), Failure> {
    let [w, h] = super::output::parse_size(text, 1..=4096).map_err(|e| bad_input(anyhow!("--size: {e}")))?;
    Ok((w, h))
}

pub(crate) fn thresholds(path: Option<&Path>) -> Result<Thresholds, Failure> {
    match path {
        // Whatever is wrong with the user's file is bad input, unreadable included.
        Some(p) => Thresholds::from_file(p).map_err(bad_input),
        None => {
            let shipped = p2pt_engine::assets::asset_path("configs/tasks.toml");
            if shipped.is_file() {
                Thresholds::from_file(&shipped).map_err(sim_error)
            } else {
                Thresholds::shipped().map_err(sim_error)
            }
        }
    }
}

fn assets() -> Result<Arc<SimAssets>, Failure> {
    SimAssets::load().map_err(other)
}

/// Runs a `sim` subcommand.
pub fn run(command: SimCommand, quiet: bool) -> Result<(), Failure> {
    match command {
        SimCommand::Collect(args) => run_collect(args, quiet),
        SimCommand::Human(args) => run_human(args, quiet),
    }
}

fn run_collect(args: CollectArgs, quiet: bool) -> Result<(), Failure> {
    let report = collect_report(&args, quiet)?;
    if args.json {
        return print_json(&report);
    }
    println!(
        "{}: {} of {} expert demonstrations succeeded; {} episodes in {}",
        report.task,
        report.succeeded,
        report.attempted,
        report.files.len(),
        args.out.display()
    );
    println!(
        "  {:.1} s simulated in {:.1} s wall ({:.1}x real time)",
        report.sim_seconds,
        report.wall_seconds,
        report.sim_seconds / report.wall_seconds.max(1e-9)
    );
    for (seed, why) in &report.failures {
        println!("  seed {seed}: {why}");
    }
    Ok(())
}

/// Runs `sim collect` and returns its report.
pub fn collect_report(args: &CollectArgs, quiet: bool) -> Result<CollectReport, Failure> {
    let task: TaskKind = args.task.parse().map_err(sim_error)?;
    let (width, height) = parse_size(&args.size)?;
    let config = CollectConfig {
        task,
        episodes: args.episodes,
        seed: args.seed,
        sim: SimConfig {
            cameras: if args.no_images {
                Vec::new()
            } else {
                default_cameras(width, height)
            },
            ..SimConfig::default()
        },
        thresholds: thresholds(args.thresholds.as_deref())?,
        record: RecordOptions {
            images: !args.no_images,
            ..RecordOptions::default()
        },
        keep_failures: args.keep_failures,
    };
    outputs::claim(&config.planned_files(&args.out), Overwrite::allowed(args.overwrite)).map_err(output_failure)?;
    let progress = TerminalProgress::new(quiet || args.json);
    collect(&assets()?, &config, &args.out, &progress).map_err(sim_error)
}

fn run_human(args: HumanArgs, quiet: bool) -> Result<(), Failure> {
    let report = human_report(&args, quiet)?;
    if args.json {
        return print_json(&report);
    }
    println!(
        "{} human clips in {} ({} frames, {:.1} s of footage, {} egocentric)",
        report.files.len(),
        args.out.display(),
        report.frames,
        report.seconds,
        report.egocentric
    );
    for (category, count) in report.per_category.iter().filter(|(_, n)| *n > 0) {
        println!("  {category:<12} {count}");
    }
    Ok(())
}

/// Runs `sim human` and returns its report.
pub fn human_report(args: &HumanArgs, quiet: bool) -> Result<human::CorpusReport, Failure> {
    let (width, height) = parse_size(&args.size)?;
    let depth_noise = match args.depth_noise.as_deref() {
        None => None,
        Some("d435") => Some(StereoDepthNoise::default()),
        Some(file) => {
            let path = Path::new(file);
            let text = std::fs::read_to_string(path)
                .map_err(|e| bad_input(anyhow!("--depth-noise {}: {e}", path.display())))?;
            Some(toml::from_str(&text).map_err(|e| bad_input(anyhow!("--depth-noise {}: {e}", path.display())))?)
        }
    };
    let config = HumanClipConfig {
        width,
        height,
        depth_noise,
        ..HumanClipConfig::default()
    };
    let library = ToolLibrary::try_builtin().map_err(other)?;
    let mix = match &args.mix {
        Some(path) => human::CorpusMix::load(path).map_err(bad_input)?,
        None => human::CorpusMix::paper().map_err(other)?,
    };
    let planned = human::planned_files(&mix, args.clips, args.seed, &args.out);
    outputs::claim(&planned, Overwrite::allowed(args.overwrite)).map_err(output_failure)?;
    let progress = TerminalProgress::new(quiet || args.json);
    human::generate_corpus_with(&library, &mix, args.clips, args.seed, &config, &args.out, &progress).map_err(|e| {
        match e {
            human::HumanError::Config { .. } | human::HumanError::Exists { .. } => bad_input(e),
            e => other(e),
        }
    })
}

/// Runs `eval`.
pub fn run_eval(mut args: EvalArgs, quiet: bool) -> Result<(), Failure> {
    if let Some(EvalWhat::WorldModel(what)) = args.what.take() {
        return super::train::run_eval(what, quiet);
    }
    let (report, out) = eval_report(&args, quiet)?;
    if args.json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            folder: &'a Path,
            #[serde(flatten)]
            report: &'a EvalReport,
        }
        return print_json(&Out {
            folder: &out,
            report: &report,
        });
    }
    print!("{}", report.table());
    println!("report: {}", out.join("eval.json").display());
    for t in report.trials.iter().filter(|t| t.episode.is_some()) {
        if let Some(path) = &t.episode {
            println!(
                "  {} seed {} ({}): {}",
                t.task,
                t.seed,
                if t.success { "success" } else { "failure" },
                path.display()
            );
        }
    }
    Ok(())
}

/// The folder `eval` writes into when `-o` is not given: a new run folder per run.
pub const DEFAULT_EVAL_FOLDER: &str = "recordings/eval";

/// Runs an evaluation as `eval` does and writes its report and saved trials; returns the report
/// and the folder it is in. Everything that could stop the run at its end (an existing file
/// without `--overwrite`, a folder that cannot be made) is checked before it starts.
pub fn eval_report(args: &EvalArgs, quiet: bool) -> Result<(EvalReport, PathBuf), Failure> {
    let spec: PolicySpec = args.policy.parse().map_err(sim_error)?;
    let tasks = parse_tasks(&args.task).map_err(sim_error)?;
    if args.trials == 0 {
        return Err(bad_input(anyhow!("--trials must be at least 1")));
    }
    if !(args.max_seconds.is_finite() && args.max_seconds > 0.0) {
        return Err(bad_input(anyhow!(
            "--max-seconds must be positive, got {}",
            args.max_seconds
        )));
    }
    let assets = assets()?;
    let sim = SimConfig {
        cameras: default_cameras(320, 240),
        ..SimConfig::default()
    };
    // The policy's own files (a folder of demonstrations) are the user's input.
    let factory = spec
        .factory(&assets, sim.control_hz, args.oracle_pose)
        .map_err(bad_input)?;
    let out = match &args.out {
        Some(dir) => {
            std::fs::create_dir_all(dir).map_err(|source| {
                output_failure(outputs::OutputError::Io {
                    path: dir.clone(),
                    source,
                })
            })?;
            dir.clone()
        }
        None => outputs::new_run_folder(Path::new(DEFAULT_EVAL_FOLDER)).map_err(output_failure)?,
    };
    let config = EvalConfig {
        tasks,
        trials: args.trials,
        seed: args.seed,
        sim,
        thresholds: thresholds(args.thresholds.as_deref())?,
        rollout: RolloutOptions {
            max_seconds: args.max_seconds,
            ..RolloutOptions::default()
        },
        save_trials: args.save,
        save_dir: Some(out.join("episodes")),
    };
    let episodes = config.planned_files();
    let mut planned = vec![out.join("eval.json"), out.join("eval.md")];
    planned.extend(episodes.iter().map(|p| p.with_extension("rrd")));
    planned.extend(episodes);
    outputs::claim(&planned, Overwrite::allowed(args.overwrite)).map_err(output_failure)?;
    let progress = TerminalProgress::new(quiet || args.json);
    let report = evaluate(&assets, &factory, &config, &progress).map_err(sim_error)?;
    report.write_json(&out.join("eval.json")).map_err(other)?;
    outputs::write_atomic(&out.join("eval.md"), report.table().as_bytes()).map_err(other)?;
    for t in &report.trials {
        if let Some(path) = &t.episode {
            crate::rerun_log::log_path(path, Some(&path.with_extension("rrd")), None).map_err(other)?;
        }
    }
    Ok((report, out))
}
