//! Command-line definitions and dispatch.

mod bench;
mod demo;
mod doctor;
mod episode;
mod log_rerun;
mod output;
pub(crate) mod paper;
mod pipeline;
mod progress;
mod record;
mod render;
mod robot;
mod sim;
mod tools;
mod train;
mod train_policy;
mod ursim;

use clap::{Parser, Subcommand};

pub use output::{Failure, bad_input, find_on_path, other, parse_size};

/// P2P-T workstation: learn robot tool use from the tool's 6D pose trajectory.
#[derive(Debug, Parser)]
#[command(name = "p2pt", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    /// More logging (-v info, -vv debug, -vvv trace); RUST_LOG overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// Only errors on stderr.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Robot model: forward/inverse kinematics, limits and collision checks, the URDF.
    #[command(subcommand)]
    Robot(robot::RobotCommand),
    /// The tool library: the 17 tool categories of the P2P-T corpus.
    #[command(subcommand)]
    Tools(tools::ToolsCommand),
    /// The end-to-end demo on built-in defaults: expert robot demonstrations and synthetic
    /// human clips are collected, the human clips tracked (pixels to poses), a tiny world model
    /// and a tiny P2P-T policy trained, the policy and the expert evaluated on all six tasks,
    /// and the tables and recordings (.mcap + .rrd) written.
    Demo(demo::PipelineArgs),
    /// Check the installation: assets, libtorch (runs a tiny training loop), threads.
    Doctor(doctor::DoctorArgs),
    /// What a recording holds (channels, counts, duration, fps, metadata), or a dataset summary.
    Info(episode::InfoArgs),
    /// Restore a crashed recording: every message up to the last completed chunk.
    Recover(episode::RecoverArgs),
    /// Accept, reject or mark an episode for review (written to the dataset's sidecar).
    Verify(episode::VerifyArgs),
    /// Log episodes to Rerun: write an .rrd or stream to a running viewer.
    LogRerun(log_rerun::LogRerunArgs),
    /// Simulator: collect expert robot demonstrations, generate synthetic human clips.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Pixels to poses: track the tool through demonstration clips (masks, poses, quality, an
    /// automatic accept / review / reject), and its accuracy on clips with ground truth.
    #[command(subcommand)]
    Pipeline(pipeline::PipelineCommand),
    /// Train the learned models: `world-model` (Stage 1) and `policy` (Stage 2).
    #[command(subcommand)]
    Train(train::TrainCommand),
    /// The paper's experiments in the simulator: `ablation` (Table II, end to end from a fresh
    /// data set, resumable, a markdown report with plots).
    #[command(subcommand)]
    Paper(paper::PaperCommand),
    /// Evaluate a policy in the simulator on the six tasks (like the paper's Table I), or a
    /// trained world model on held-out clips (`eval world-model`).
    #[command(args_conflicts_with_subcommands = true)]
    Eval(sim::EvalArgs),
    /// Teleoperate the robot from the terminal and record demonstrations (countdown, fixed or
    /// open length, reset period, end early, re-record), every command through the safety layer.
    Record(record::RecordArgs),
    /// A UR controller emulator backed by the simulator: RTDE (30004), Dashboard (29999),
    /// secondary interface (30002) and the Robotiq socket (63352), for the real-robot driver.
    Ursim(ursim::UrsimArgs),
    /// Render an episode or a Rerun recording to PNG (or video) without a window or GPU.
    Render(render::RenderArgs),
    /// The desktop app: inspect, verify, collect and evaluate (`--screenshot` for CI).
    App(crate::gui::AppArgs),
    /// Benchmarks on this machine (each against a baseline measured in the same run).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// Sets up `tracing` on stderr.
pub fn init_tracing(verbose: u8, quiet: bool) {
    use tracing_subscriber::EnvFilter;
    let level = if quiet {
        "error"
    } else {
        match verbose {
            0 => "warn",
            1 => "info",
            2 => "debug",
            _ => "trace",
        }
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(level));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Robot(cmd) => robot::run(cmd, cli.quiet),
        Command::Tools(cmd) => tools::run(cmd),
        Command::Demo(args) => demo::run_pipeline(args, cli.quiet),
        Command::Doctor(args) => doctor::run(args),
        Command::Info(args) => episode::info(args),
        Command::Recover(args) => episode::run_recover(args),
        Command::Verify(args) => episode::verify(args),
        Command::LogRerun(args) => log_rerun::run(args),
        Command::Sim(cmd) => sim::run(cmd, cli.quiet),
        Command::Pipeline(cmd) => pipeline::run(cmd, cli.quiet),
        Command::Train(cmd) => train::run(cmd, cli.quiet),
        Command::Paper(cmd) => paper::run(cmd, cli.quiet),
        Command::Eval(args) => sim::run_eval(args, cli.quiet),
        Command::Record(args) => record::run(args, cli.quiet),
        Command::Ursim(args) => ursim::run(args, cli.quiet),
        Command::Render(args) => render::run(args, cli.quiet),
        Command::App(args) => crate::gui::run(args),
        Command::Bench(cmd) => bench::run(cmd),
    }
}
