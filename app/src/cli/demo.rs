//! `p2pt demo`: the end-to-end demo in the simulator, and `p2pt robot demo`: the scripted
//! pick-and-move on the UR10e + 2F-140.

use std::path::PathBuf;

use anyhow::{Context, anyhow};
use clap::Args;
use serde::Serialize;

use p2pt_engine::demo::{self, DemoConfig, DemoError};
use p2pt_engine::robot::RobotModel;
use p2pt_engine::tool::{ToolCategory, ToolLibrary};

use super::output::{Failure, bad_input, fmt_numbers, other, print_json};

/// Arguments of `demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// TOML settings (default: assets/configs/demo.toml; missing fields take built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Tool to pick (overrides the config), e.g. hammer, spoon, screwdriver.
    #[arg(long)]
    pub tool: Option<ToolCategory>,
    /// Write every control step (time, joints, TCP and tool poses) as JSON to this file.
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// Folder the episode is recorded into.
    #[arg(long, default_value = "recordings")]
    pub out_dir: PathBuf,
    /// Do not record an episode (nor its Rerun .rrd).
    #[arg(long)]
    pub no_record: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

fn load_config(path: Option<&PathBuf>) -> Result<DemoConfig, Failure> {
    let default_path = p2pt_engine::assets::asset_path("configs/demo.toml");
    let path = match path {
        Some(p) => p.clone(),
        None if default_path.is_file() => default_path,
        None => return Ok(DemoConfig::default()),
    };
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read demo config {}", path.display()))
        .map_err(bad_input)?;
    toml::from_str(&text).map_err(|e| bad_input(anyhow!("demo config {}: {e}", path.display())))
}

/// Runs the demo and prints its summary.
pub fn run(args: DemoArgs, quiet: bool) -> Result<(), Failure> {
    let mut config = load_config(args.config.as_ref())?;
    if let Some(tool) = args.tool {
        config.tool = tool;
    }
    let model = RobotModel::from_urdf_file(p2pt_engine::assets::ur10e_urdf()).map_err(other)?;
    let library = ToolLibrary::builtin();
    tracing::info!(tool = %config.tool, "running the demo");
    let progress = super::progress::TerminalProgress::new(quiet || args.json);
    let report = demo::run(&config, &model, &library, &progress).map_err(|e| match e {
        DemoError::Config { .. } | DemoError::UnknownTool(_) => bad_input(e),
        e => other(e),
    })?;
    if let Some(path) = &args.trajectory {
        let text = serde_json::to_string(&report.steps).map_err(other)?;
        std::fs::write(path, text)
            .with_context(|| format!("writing {}", path.display()))
            .map_err(other)?;
    }
    let episode = if args.no_record {
        None
    } else {
        let (path, stats) = demo::write_episode(&report, &config, &args.out_dir).map_err(other)?;
        tracing::info!(path = %path.display(), messages = stats.written, "episode written");
        let rrd = path.with_extension("rrd");
        crate::rerun_log::log_path(&path, Some(&rrd), None).map_err(other)?;
        Some((path, rrd))
    };
    let first = report.steps.first().map(|s| s.tool).unwrap_or_default();
    let last = report.steps.last().map(|s| s.tool).unwrap_or_default();
    if args.json {
        #[derive(Serialize)]
        struct Out<'a> {
            tool: ToolCategory,
            steps: usize,
            duration_s: f64,
            phases: &'a [(String, f64)],
            max_speed_fraction: f64,
            min_clearance_m: f64,
            min_clearance_between: &'a (String, String),
            tool_path_length_m: f64,
            grasp_width_m: f64,
            tool_start: [f64; 16],
            tool_end: [f64; 16],
            episode: Option<&'a std::path::Path>,
            rrd: Option<&'a std::path::Path>,
        }
        return print_json(&Out {
            tool: report.tool,
            steps: report.steps.len(),
            duration_s: report.duration(),
            phases: &report.phases,
            max_speed_fraction: report.max_speed_fraction,
            min_clearance_m: report.min_clearance,
            min_clearance_between: &report.min_clearance_between,
            tool_path_length_m: report.tool_path_length,
            grasp_width_m: report.grasp_width,
            tool_start: first.to_vec16(),
            tool_end: last.to_vec16(),
            episode: episode.as_ref().map(|(e, _)| e.as_path()),
            rrd: episode.as_ref().map(|(_, r)| r.as_path()),
        });
    }
    println!("UR10e + Robotiq 2F-140 picks the {} and carries it", report.tool);
    println!(
        "  {} steps at {:.0} Hz, {:.2} s",
        report.steps.len(),
        config.rate_hz,
        report.duration()
    );
    for (name, duration) in &report.phases {
        println!("    {name:<10} {duration:6.2} s");
    }
    println!("  grasp width        {:.1} mm", report.grasp_width * 1e3);
    println!(
        "  peak joint speed   {:.0}% of its limit",
        report.max_speed_fraction * 100.0
    );
    println!(
        "  min clearance      {:.1} mm ({} - {})",
        report.min_clearance * 1e3,
        report.min_clearance_between.0,
        report.min_clearance_between.1
    );
    println!("  tool path          {:.3} m", report.tool_path_length);
    println!(
        "  tool start xyz     {} m",
        fmt_numbers(first.translation().as_slice(), 3)
    );
    println!(
        "  tool end xyz       {} m",
        fmt_numbers(last.translation().as_slice(), 3)
    );
    if let Some(path) = &args.trajectory {
        println!("  trajectory         {}", path.display());
    }
    if let Some((path, rrd)) = &episode {
        println!("  episode            {}", path.display());
        println!("  rerun recording    {}", rrd.display());
    }
    Ok(())
}

/// Arguments of `demo`.
#[derive(Debug, Args)]
pub struct PipelineArgs {
    /// Output folder (robot/, human/, eval/ inside).
    #[arg(long, default_value = "recordings/demo")]
    pub out: PathBuf,
    /// Expert demonstrations collected per task.
    #[arg(long, default_value_t = 2)]
    pub demos: usize,
    /// Synthetic human clips.
    #[arg(long, default_value_t = 12)]
    pub clips: usize,
    /// Evaluation trials per task.
    #[arg(long, default_value_t = 5)]
    pub trials: usize,
    /// Seed of everything.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Training steps of the tiny world model on the tracked clips (0: no world model).
    #[arg(long, default_value_t = 300)]
    pub wm_steps: usize,
    /// Training steps of the tiny P2P-T policy on the robot demonstrations (0: no policy; it
    /// needs the world model).
    #[arg(long, default_value_t = 300)]
    pub policy_steps: usize,
    /// Evaluation trials per task of the trained policy.
    #[arg(long, default_value_t = 1)]
    pub policy_trials: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Stage 1 in the demo: a tiny world model trained briefly on the tracked clips (accepted and
/// unreviewed ones; the simulator's ground truth is never read for training), evaluated on the
/// clips its split held out.
#[derive(Debug, Serialize)]
pub(super) struct DemoWorld {
    pub(super) train: p2pt_engine::model::train::TrainReport,
    pub(super) eval: Option<p2pt_engine::model::eval::EvalReport>,
    pub(super) skipped_eval: Option<String>,
}

/// Trains the tiny world model on `tracked` into `out` (continuing its checkpoint with
/// `resume`) and evaluates it on the clips its split held out.
pub(super) fn demo_world_model(
    tracked: &std::path::Path,
    out: &std::path::Path,
    steps: usize,
    seed: u64,
    quiet: bool,
    resume: bool,
) -> Result<DemoWorld, String> {
    use p2pt_engine::model::{data::Selection, encoder::EncoderSpec, eval::evaluate_files, train};
    let config = p2pt_engine::model::world::WorldModelConfig::preset("tiny").map_err(|e| e.to_string())?;
    let request = train::RunRequest {
        data: tracked.to_owned(),
        out: out.to_owned(),
        config,
        train: train::TrainConfig {
            steps,
            seed,
            val_fraction: 0.25,
            warmup_steps: (steps / 10).max(1),
            val_every: steps.max(1),
            // Checkpoints along the way, so that an interrupted run (the ablation's) resumes.
            checkpoint_every: (steps / 10).max(1),
            selection: Selection {
                include_unreviewed: true,
            },
            // The demo evaluates on its validation clips: a blend fitted on them would be
            // scored on the clips it was chosen on.
            blend: false,
            ..train::TrainConfig::default()
        },
        image_encoders: vec![EncoderSpec::Tiny],
        text_encoder: EncoderSpec::Tiny,
        grid: 4,
        device: p2pt_engine::external::tch::Device::Cpu,
        resume,
    };
    struct Quiet;
    impl train::TrainObserver for Quiet {
        fn scalars(&self, _: &train::Scalars) {}
    }
    let progress = super::progress::TerminalProgress::new(quiet);
    let report = train::train(&request, &progress, &Quiet).map_err(|e| e.to_string())?;
    let held_out: Vec<PathBuf> = report.info.val_clips.iter().map(|f| tracked.join(f)).collect();
    let (eval, skipped_eval) = if held_out.is_empty() {
        (None, Some("no clip fell in the held-out split".to_owned()))
    } else {
        match evaluate_files(
            out,
            &held_out,
            tracked,
            p2pt_engine::external::tch::Device::Cpu,
            &progress,
        ) {
            Ok(e) => (Some(e), None),
            Err(e) => (None, Some(e.to_string())),
        }
    };
    Ok(DemoWorld {
        train: report,
        eval,
        skipped_eval,
    })
}

/// What [`demo_policy`] trains: on which data, with which world model, into which folder.
#[derive(Debug, Clone, Copy)]
pub(super) struct PolicyJob<'a> {
    /// The tracked robot demonstrations.
    pub(super) robot: &'a std::path::Path,
    /// The frozen world model's run (variants that use one).
    pub(super) world_model: Option<&'a std::path::Path>,
    /// The variant.
    pub(super) variant: p2pt_engine::model::expert::PoseConditioning,
    /// The run folder.
    pub(super) out: &'a std::path::Path,
    /// Training steps.
    pub(super) steps: usize,
    /// Seed.
    pub(super) seed: u64,
}

/// Stage 2 in the demo: the tiny P2P-T policy trained briefly on the tracked robot
/// demonstrations (`robot`: the pipeline's output, tool poses from pixels, never the
/// simulator's) with the demo's frozen world model.
pub(super) fn demo_policy(
    job: &PolicyJob<'_>,
    quiet: bool,
    resume: bool,
) -> Result<p2pt_engine::model::policy::PolicyTrainReport, String> {
    let PolicyJob {
        robot,
        world_model,
        variant,
        out,
        steps,
        seed,
    } = *job;
    use p2pt_engine::model::{data::Selection, encoder::EncoderSpec, expert, policy, policy_data, train};
    let config = expert::ExpertConfig::preset("tiny", variant).map_err(|e| e.to_string())?;
    let request = policy::PolicyRequest {
        data: robot.to_owned(),
        out: out.to_owned(),
        config,
        train: train::TrainConfig {
            steps,
            seed,
            batch_size: 32,
            lr: 3e-4,
            pose_noise: 0.0,
            val_fraction: 0.0,
            warmup_steps: (steps / 10).max(1),
            val_every: steps.max(1),
            // Checkpoints along the way, so that an interrupted run (the ablation's) resumes.
            checkpoint_every: (steps / 10).max(1),
            // As for the world model: nobody reviews the demo's clips; the rejected stay out.
            selection: Selection {
                include_unreviewed: true,
            },
            ..train::TrainConfig::default()
        },
        diffusion: policy::DiffusionConfig::default(),
        world_model: world_model.map(std::path::Path::to_owned),
        image_encoders: vec![EncoderSpec::Tiny],
        text_encoder: EncoderSpec::Tiny,
        grid: 4,
        pose_source: policy_data::PoseSource::Tracked,
        device: p2pt_engine::external::tch::Device::Cpu,
        resume,
    };
    struct Quiet;
    impl policy::PolicyObserver for Quiet {
        fn scalars(&self, _: &policy::PolicyScalars) {}
    }
    let progress = super::progress::TerminalProgress::new(quiet);
    policy::train_policy(&request, &progress, &Quiet).map_err(|e| e.to_string())
}

/// `demos` expert demonstrations of every task into `out` (320×240, seeds from `seed`; with
/// `overwrite`, episodes of those seeds already there are made again): the files kept.
pub(super) fn collect_every_task(
    out: &std::path::Path,
    demos: usize,
    seed: u64,
    overwrite: bool,
    quiet: bool,
) -> Result<Vec<PathBuf>, Failure> {
    let mut files = Vec::new();
    for task in p2pt_engine::sim::TaskKind::ALL {
        let collect = super::sim::CollectArgs {
            task: task.name().into(),
            episodes: demos,
            out: out.to_owned(),
            seed,
            size: "320x240".into(),
            no_images: false,
            keep_failures: false,
            thresholds: None,
            overwrite,
            json: true,
        };
        files.extend(super::sim::collect_report(&collect, quiet)?.files);
    }
    Ok(files)
}

/// Runs the end-to-end demo.
pub fn run_pipeline(args: PipelineArgs, quiet: bool) -> Result<(), Failure> {
    // A fresh folder per run: recordings are never overwritten, and a rerun never collides.
    let out = p2pt_engine::outputs::new_run_folder(&args.out).map_err(super::output::output_failure)?;
    let robot_files = collect_every_task(&out.join("robot"), args.demos, args.seed, false, quiet || args.json)?;
    let human = super::sim::HumanArgs {
        clips: args.clips,
        out: out.join("human"),
        seed: args.seed,
        mix: None,
        size: "320x240".into(),
        depth_noise: None,
        overwrite: false,
        json: true,
    };
    let human_files = super::sim::human_report(&human, quiet || args.json)?.files;
    // Pixels to poses on the human clips: what later stages train on (never the ground truth,
    // which only scores the tracking here).
    let tracking = super::pipeline::RunArgs::defaults(out.join("human"), out.join("tracked"));
    let (tracked, _) = super::pipeline::pipeline_report(&tracking, quiet || args.json)?;
    // And on the robot demonstrations (the robot's own pixels filtered out at the recorded
    // joint angles): the policy trains on these tracked poses.
    let robot_tracking = super::pipeline::RunArgs::defaults(out.join("robot"), out.join("robot_tracked"));
    let (robot_tracked, _) = super::pipeline::pipeline_report(&robot_tracking, quiet || args.json)?;
    let robot_clips: Vec<_> = robot_tracked.clips().collect();
    let (_, robot_all) = p2pt_engine::perception::pipeline::category_table(&robot_clips).map_err(other)?;
    let tracked_clips: Vec<_> = tracked.clips().collect();
    let (categories, all) = p2pt_engine::perception::pipeline::category_table(&tracked_clips).map_err(other)?;
    let world = (args.wm_steps > 0).then(|| {
        demo_world_model(
            &out.join("tracked"),
            &out.join("world_model"),
            args.wm_steps,
            args.seed,
            quiet || args.json,
            false,
        )
    });
    let policy = match &world {
        Some(Ok(_)) if args.policy_steps > 0 => Some(demo_policy(
            &PolicyJob {
                robot: &out.join("robot_tracked"),
                world_model: Some(&out.join("world_model")),
                variant: p2pt_engine::model::expert::PoseConditioning::LatentTokens,
                out: &out.join("policy"),
                steps: args.policy_steps,
                seed: args.seed,
            },
            quiet || args.json,
            false,
        )),
        _ if args.policy_steps > 0 => Some(Err("no world model was trained".to_owned())),
        _ => None,
    };
    let policy_eval = match &policy {
        Some(Ok(_)) => {
            let eval = super::sim::EvalArgs {
                policy: out.join("policy").display().to_string(),
                oracle_pose: false,
                task: "all".into(),
                trials: args.policy_trials.max(1),
                seed: args.seed + 1000,
                out: Some(out.join("eval_policy")),
                overwrite: false,
                save: 1,
                thresholds: None,
                max_seconds: 20.0,
                json: true,
                what: None,
            };
            Some(super::sim::eval_report(&eval, quiet || args.json)?.0)
        }
        _ => None,
    };
    let eval = super::sim::EvalArgs {
        policy: "expert".into(),
        oracle_pose: false,
        task: "all".into(),
        trials: args.trials,
        seed: args.seed,
        out: Some(out.join("eval")),
        overwrite: false,
        save: 1,
        thresholds: None,
        max_seconds: 40.0,
        json: true,
        what: None,
    };
    let (report, _) = super::sim::eval_report(&eval, quiet || args.json)?;
    if args.json {
        #[derive(Serialize)]
        struct Out<'a> {
            folder: &'a std::path::Path,
            robot_demos: &'a [PathBuf],
            human_clips: &'a [PathBuf],
            tracking: &'a p2pt_engine::perception::pipeline::PipelineReport,
            tracking_categories: &'a [p2pt_engine::perception::pipeline::CategoryRow],
            tracking_total: &'a p2pt_engine::perception::pipeline::CategoryRow,
            robot_tracking: &'a p2pt_engine::perception::pipeline::PipelineReport,
            robot_tracking_total: &'a p2pt_engine::perception::pipeline::CategoryRow,
            world_model: serde_json::Value,
            policy: serde_json::Value,
            policy_eval: Option<&'a p2pt_engine::sim::eval::EvalReport>,
            eval: &'a p2pt_engine::sim::eval::EvalReport,
        }
        let policy = match &policy {
            None => serde_json::Value::Null,
            Some(Ok(p)) => serde_json::to_value(p).map_err(other)?,
            Some(Err(reason)) => serde_json::json!({ "skipped": reason }),
        };
        let world_model = match &world {
            None => serde_json::Value::Null,
            Some(Ok(w)) => serde_json::to_value(w).map_err(other)?,
            Some(Err(reason)) => serde_json::json!({ "skipped": reason }),
        };
        return print_json(&Out {
            folder: &out,
            robot_demos: &robot_files,
            human_clips: &human_files,
            tracking: &tracked,
            tracking_categories: &categories,
            tracking_total: &all,
            robot_tracking: &robot_tracked,
            robot_tracking_total: &robot_all,
            world_model,
            policy,
            policy_eval: policy_eval.as_ref(),
            eval: &report,
        });
    }
    println!("P2P-T demo in {}", out.display());
    println!(
        "  {} expert robot demonstrations in {}",
        robot_files.len(),
        out.join("robot").display()
    );
    println!(
        "  {} synthetic human clips in {}",
        human_files.len(),
        out.join("human").display()
    );
    println!(
        "  pixels to poses on the human clips ({} tracked, {} failed) in {}: ADD-S AUC {} (0-10 cm, against the simulator's ground truth)",
        tracked.processed.len() + tracked.skipped.len(),
        tracked.failed.len(),
        out.join("tracked").display(),
        all.add_s_auc.map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".into())
    );
    print!(
        "{}",
        p2pt_engine::perception::pipeline::category_table_text(&categories, &all)
    );
    for failure in &tracked.failed {
        println!("  tracking failed: {}", failure.error);
    }
    println!(
        "  pixels to poses on the robot demonstrations ({} tracked, {} failed; {} accepted, {} to review, {} rejected) in {}: ADD-S AUC {}",
        robot_tracked.processed.len() + robot_tracked.skipped.len(),
        robot_tracked.failed.len(),
        robot_all.accepted,
        robot_all.review,
        robot_all.rejected,
        out.join("robot_tracked").display(),
        robot_all
            .add_s_auc
            .map(|x| format!("{x:.3}"))
            .unwrap_or_else(|| "-".into())
    );
    for failure in &robot_tracked.failed {
        println!("  tracking failed: {}", failure.error);
    }
    match &world {
        None => {}
        Some(Err(reason)) => println!("\n  world model: not trained ({reason})"),
        Some(Ok(w)) => {
            println!(
                "\n  world model (tiny, {} steps, {:.0} s, seed {}) trained on {} tracked clips in {}",
                w.train.info.step,
                w.train.info.wall_s,
                args.seed,
                w.train.info.train_clips.len(),
                out.join("world_model").display()
            );
            match (&w.eval, &w.skipped_eval) {
                (Some(e), _) => super::train::print_eval(e),
                (None, Some(reason)) => println!("  not evaluated: {reason}"),
                (None, None) => {}
            }
        }
    }
    match (&policy, &policy_eval) {
        (None, _) => {}
        (Some(Err(reason)), _) => println!("\n  policy: not trained ({reason})"),
        (Some(Ok(p)), e) => {
            println!(
                "\n  P2P-T policy (tiny, {} trainable parameters, {} steps, {:.0} s, seed {}) trained on {} robot demonstrations in {}; tool poses tracked from pixels (online in the evaluation)",
                p.info.parameters,
                p.info.step,
                p.info.wall_s,
                args.seed,
                p.info.train_episodes.len(),
                out.join("policy").display()
            );
            if let Some(e) = e {
                println!(
                    "  its evaluation ({} trial(s) per task, 20 s each at most):\n",
                    args.policy_trials.max(1)
                );
                print!("{}", e.table());
            }
        }
    }
    println!("\n  expert evaluation ({} trials per task):\n", args.trials);
    print!("{}", report.table());
    println!("\n  report {}", out.join("eval").join("eval.json").display());
    for t in &report.trials {
        if let Some(path) = &t.episode {
            println!(
                "  rollout {} ({}): {} and .rrd",
                t.task,
                if t.success { "success" } else { "failure" },
                path.display()
            );
        }
    }
    Ok(())
}
