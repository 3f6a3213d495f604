//! `p2pt paper ablation`: the paper's Table II in the simulator, end to end from a fresh data
//! set. Expert robot demonstrations and synthetic human clips are collected; pixels to poses
//! tracks both (the human clips for Stage 1, the robot demonstrations for Stage 2: no stage trains
//! on the simulator's poses); the world model trains on the tracked clips; each policy variant
//! trains on the tracked robot demonstrations with the same steps, batch and seed; each is
//! evaluated on scenes no demonstration was collected in, acting on the online tracker's pose.
//! The report (`report.md`, `report.json`, `success.svg`, `horizon.svg`) gives success per task
//! with 95 % intervals, the pooled intervals and whether they separate, the world model's
//! pose-prediction error over the horizon against its baselines, and every stage's budget.
//!
//! The folder is the run's: a rerun with the same settings continues where the last one stopped
//! (finished stages are skipped, training resumes from its checkpoint, tracking skips the clips
//! it finished); other settings are refused rather than mixed in.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::anyhow;
use clap::{Args, Subcommand};
use serde::{Deserialize, Serialize};

use p2pt_engine::model::expert::PoseConditioning;
use p2pt_engine::sim::eval::wilson_interval;

use super::output::{Failure, bad_input, other, print_json};

/// `p2pt paper …`.
#[derive(Debug, Subcommand)]
pub enum PaperCommand {
    /// Table II: P2P-T against its ablations (DP-style pooled latents, current pose only, no
    /// pose), trained on the same tracked data with the same budget and evaluated on fresh
    /// scenes; writes a markdown report with plots. Resumable.
    Ablation(AblationArgs),
}

/// Arguments of `paper ablation`.
#[derive(Debug, Clone, Args)]
pub struct AblationArgs {
    /// The run's folder: a rerun with the same settings continues it.
    #[arg(short, long, default_value = "recordings/ablation")]
    pub out: PathBuf,
    /// Seed of the data, the training and (plus 1000) the evaluation scenes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Expert robot demonstrations per task.
    #[arg(long, default_value_t = 10)]
    pub demos: usize,
    /// Synthetic human clips for the world model.
    #[arg(long, default_value_t = 24)]
    pub clips: usize,
    /// Training steps of the (tiny) world model.
    #[arg(long, default_value_t = 300)]
    pub wm_steps: usize,
    /// Training steps of each (tiny) policy variant.
    #[arg(long, default_value_t = 600)]
    pub policy_steps: usize,
    /// Evaluation trials per task and variant.
    #[arg(long, default_value_t = 10)]
    pub trials: usize,
    /// Longest evaluation trial (simulated s).
    #[arg(long, default_value_t = 30.0)]
    pub max_seconds: f64,
    /// Variants, comma-separated: p2pt, dp, current-pose, none.
    #[arg(long, default_value = "p2pt,dp,current-pose,none")]
    pub variants: String,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// What makes two ablation runs the same run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Settings {
    pub(crate) seed: u64,
    pub(crate) demos: usize,
    pub(crate) clips: usize,
    pub(crate) wm_steps: usize,
    pub(crate) policy_steps: usize,
    pub(crate) trials: usize,
    pub(crate) max_seconds: f64,
}

/// One task's row of a variant's evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct TaskRow {
    pub(crate) task: String,
    pub(crate) successes: usize,
    pub(crate) trials: usize,
    pub(crate) ci95: (f64, f64),
    /// Median tracked-pose error against the simulator's (cm).
    pub(crate) pose_error_cm: Option<f64>,
}

/// A variant: its training and its evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct VariantResult {
    pub(crate) variant: String,
    pub(crate) policy: String,
    pub(crate) parameters: i64,
    pub(crate) train_steps: usize,
    pub(crate) train_wall_s: f64,
    pub(crate) train_episodes: usize,
    pub(crate) tasks: Vec<TaskRow>,
    pub(crate) successes: usize,
    pub(crate) trials: usize,
    /// Mean of the per-task success rates (the paper's average).
    pub(crate) average: f64,
    /// Pooled over every trial.
    pub(crate) pooled_ci95: (f64, f64),
    pub(crate) execution_rate_hz: f64,
    pub(crate) policy_latency_p50_ms: f64,
    pub(crate) eval_wall_s: f64,
}

/// The world model's pose-prediction error at one horizon step (ADD-S, cm).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct HorizonRow {
    pub(crate) ahead_s: f64,
    pub(crate) model_cm: f64,
    pub(crate) constant_pose_cm: f64,
    pub(crate) constant_velocity_cm: f64,
}

/// Everything the run has done so far (`report.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct State {
    pub(crate) settings: Settings,
    /// Finished stages and their wall time (s).
    pub(crate) stages: BTreeMap<String, f64>,
    pub(crate) robot_demos: usize,
    pub(crate) robot_tracking_add_s_auc: Option<f64>,
    pub(crate) human_clips: usize,
    pub(crate) human_tracking_add_s_auc: Option<f64>,
    pub(crate) world_model_steps: usize,
    pub(crate) world_model_clips: usize,
    pub(crate) horizon: Vec<HorizonRow>,
    pub(crate) horizon_against: String,
    /// Why the world model was not evaluated, when it was not.
    pub(crate) horizon_skipped: Option<String>,
    pub(crate) variants: BTreeMap<String, VariantResult>,
    pub(crate) threads: usize,
}

/// Reads the record of an ablation run (`report.json` in `dir`), for the app.
pub(crate) fn read_report(dir: &Path) -> anyhow::Result<State> {
    let path = state_path(dir);
    let text = std::fs::read_to_string(&path).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| anyhow!("{}: not an ablation record: {e}", path.display()))
}

/// Runs `p2pt paper`.
pub fn run(cmd: PaperCommand, quiet: bool) -> Result<(), Failure> {
    match cmd {
        PaperCommand::Ablation(args) => ablation(&args, quiet),
    }
}

fn parse_variants(s: &str) -> Result<Vec<PoseConditioning>, Failure> {
    let mut out = Vec::new();
    for name in s.split(',').map(str::trim).filter(|n| !n.is_empty()) {
        let v = PoseConditioning::parse(name).map_err(bad_input)?;
        if !out.contains(&v) {
            out.push(v);
        }
    }
    if out.is_empty() {
        return Err(bad_input(anyhow!("--variants names none")));
    }
    Ok(out)
}

fn state_path(out: &Path) -> PathBuf {
    out.join("report.json")
}

fn save(out: &Path, state: &State) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(state).map_err(other)?;
    p2pt_engine::outputs::write_atomic(&state_path(out), text.as_bytes()).map_err(super::output::output_failure)
}

/// Runs the stage `name` unless it finished in an earlier run; records its wall time.
fn stage(
    out: &Path,
    state: &mut State,
    name: &str,
    quiet: bool,
    work: impl FnOnce(&mut State) -> Result<(), Failure>,
) -> Result<(), Failure> {
    if state.stages.contains_key(name) {
        if !quiet {
            eprintln!("ablation: {name}: done in an earlier run");
        }
        return Ok(());
    }
    if !quiet {
        eprintln!("ablation: {name}");
    }
    let started = Instant::now();
    work(state)?;
    state.stages.insert(name.to_owned(), started.elapsed().as_secs_f64());
    save(out, state)
}

/// Tracks the clips of `input` into `output` with the built-in stages; their ADD-S AUC against
/// the simulator's ground truth. A tracking stage with clips that failed (or were cut off) is
/// not done: the rerun tracks them again (the finished ones are skipped) rather than training
/// on a partial set.
fn track(input: &Path, output: &Path, quiet: bool) -> Result<Option<f64>, Failure> {
    let args = super::pipeline::RunArgs::defaults(input.to_owned(), output.to_owned());
    let (report, _) = super::pipeline::pipeline_report(&args, quiet)?;
    let Some(first) = report.failed.first() else {
        let clips: Vec<_> = report.clips().collect();
        let (_, all) = p2pt_engine::perception::pipeline::category_table(&clips).map_err(other)?;
        return Ok(all.add_s_auc);
    };
    Err(other(anyhow!(
        "{} clip(s) could not be tracked (first: {}: {}); run the ablation again to retry them, or remove the clip from its folder to go on without it",
        report.failed.len(),
        first.input.display(),
        first.error
    )))
}

fn ablation(args: &AblationArgs, quiet: bool) -> Result<(), Failure> {
    let variants = parse_variants(&args.variants)?;
    if args.demos == 0 || args.trials == 0 || args.policy_steps == 0 {
        return Err(bad_input(anyhow!(
            "--demos, --trials and --policy-steps must be at least 1"
        )));
    }
    if variants.iter().any(|v| v.uses_world_model()) && (args.wm_steps == 0 || args.clips == 0) {
        return Err(bad_input(anyhow!(
            "--wm-steps and --clips must be at least 1: the variants {} need the world model",
            args.variants
        )));
    }
    let settings = Settings {
        seed: args.seed,
        demos: args.demos,
        clips: args.clips,
        wm_steps: args.wm_steps,
        policy_steps: args.policy_steps,
        trials: args.trials,
        max_seconds: args.max_seconds,
    };
    let out = &args.out;
    std::fs::create_dir_all(out).map_err(|source| {
        super::output::output_failure(p2pt_engine::outputs::OutputError::Io {
            path: out.clone(),
            source,
        })
    })?;
    let mut state = match std::fs::read_to_string(state_path(out)) {
        Ok(text) => {
            let state: State = serde_json::from_str(&text)
                .map_err(|e| bad_input(anyhow!("{}: not an ablation record: {e}", state_path(out).display())))?;
            if state.settings != settings {
                return Err(bad_input(anyhow!(
                    "{} holds an ablation with other settings ({:?}); continue it with those, or give another --out",
                    out.display(),
                    state.settings
                )));
            }
            state
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => State {
            settings: settings.clone(),
            stages: BTreeMap::new(),
            robot_demos: 0,
            robot_tracking_add_s_auc: None,
            human_clips: 0,
            human_tracking_add_s_auc: None,
            world_model_steps: 0,
            world_model_clips: 0,
            horizon: Vec::new(),
            horizon_against: String::new(),
            horizon_skipped: None,
            variants: BTreeMap::new(),
            threads: 0,
        },
        Err(source) => {
            return Err(super::output::output_failure(p2pt_engine::outputs::OutputError::Io {
                path: state_path(out),
                source,
            }));
        }
    };
    state.threads = rayon::current_num_threads();
    let inner_quiet = quiet || args.json;

    stage(out, &mut state, "collect robot demonstrations", quiet, |state| {
        // A stage cut off halfway left some of its episodes: they are made again.
        let files = super::demo::collect_every_task(&out.join("robot"), args.demos, args.seed, true, inner_quiet)?;
        state.robot_demos = files.len();
        Ok(())
    })?;
    let needs_world_model = variants.iter().any(|v| v.uses_world_model());
    if needs_world_model {
        stage(out, &mut state, "generate human clips", quiet, |state| {
            let human = super::sim::HumanArgs {
                clips: args.clips,
                out: out.join("human"),
                seed: args.seed,
                mix: None,
                size: "320x240".into(),
                depth_noise: None,
                overwrite: true,
                json: true,
            };
            state.human_clips = super::sim::human_report(&human, inner_quiet)?.files.len();
            Ok(())
        })?;
        stage(out, &mut state, "track human clips", quiet, |state| {
            state.human_tracking_add_s_auc = track(&out.join("human"), &out.join("tracked"), inner_quiet)?;
            Ok(())
        })?;
    }
    stage(out, &mut state, "track robot demonstrations", quiet, |state| {
        state.robot_tracking_add_s_auc = track(&out.join("robot"), &out.join("robot_tracked"), inner_quiet)?;
        Ok(())
    })?;
    if needs_world_model {
        stage(out, &mut state, "train the world model", quiet, |state| {
            let dir = out.join("world_model");
            let resume = dir.join("checkpoint.safetensors").is_file();
            let world = super::demo::demo_world_model(
                &out.join("tracked"),
                &dir,
                args.wm_steps,
                args.seed,
                inner_quiet,
                resume,
            )
            .map_err(|e| other(anyhow!("world model: {e}")))?;
            state.world_model_steps = world.train.info.step;
            state.world_model_clips = world.train.info.train_clips.len();
            state.horizon_skipped = world.skipped_eval.clone();
            if let Some(e) = &world.eval {
                state.horizon_against = e.against.clone();
                state.horizon = e
                    .steps
                    .iter()
                    .map(|s| HorizonRow {
                        ahead_s: s.ahead_s,
                        model_cm: s.model.add_s_cm,
                        constant_pose_cm: s.constant_pose.add_s_cm,
                        constant_velocity_cm: s.constant_velocity.add_s_cm,
                    })
                    .collect();
            }
            Ok(())
        })?;
    }
    for &variant in &variants {
        let name = variant.name().to_owned();
        let run = out.join(format!("policy_{name}"));
        stage(out, &mut state, &format!("train {name}"), quiet, |state| {
            let resume = run.join("checkpoint.safetensors").is_file();
            let world_model = variant.uses_world_model().then(|| out.join("world_model"));
            let job = super::demo::PolicyJob {
                robot: &out.join("robot_tracked"),
                world_model: world_model.as_deref(),
                variant,
                out: &run,
                steps: args.policy_steps,
                seed: args.seed,
            };
            let report = super::demo::demo_policy(&job, inner_quiet, resume)
                .map_err(|e| other(anyhow!("policy {name}: {e}")))?;
            state.variants.insert(
                name.clone(),
                VariantResult {
                    variant: name.clone(),
                    policy: String::new(),
                    parameters: report.info.parameters,
                    train_steps: report.info.step,
                    train_wall_s: report.info.wall_s,
                    train_episodes: report.info.train_episodes.len(),
                    tasks: Vec::new(),
                    successes: 0,
                    trials: 0,
                    average: 0.0,
                    pooled_ci95: (0.0, 1.0),
                    execution_rate_hz: 0.0,
                    policy_latency_p50_ms: 0.0,
                    eval_wall_s: 0.0,
                },
            );
            Ok(())
        })?;
        stage(out, &mut state, &format!("evaluate {name}"), quiet, |state| {
            let eval = super::sim::EvalArgs {
                policy: run.display().to_string(),
                oracle_pose: false,
                task: "all".into(),
                trials: args.trials,
                // Scenes no demonstration was collected in (collection used seeds from `seed`).
                seed: args.seed.saturating_add(1000),
                out: Some(out.join(format!("eval_{name}"))),
                overwrite: true,
                save: 1,
                thresholds: None,
                max_seconds: args.max_seconds,
                json: true,
                what: None,
            };
            let (report, _) = super::sim::eval_report(&eval, inner_quiet)?;
            let v = state
                .variants
                .get_mut(&name)
                .ok_or_else(|| other(anyhow!("{name}: evaluated before it was trained")))?;
            v.policy = report.policy.clone();
            v.tasks = report
                .tasks
                .iter()
                .map(|t| TaskRow {
                    task: t.task.name().to_owned(),
                    successes: t.successes,
                    trials: t.trials,
                    ci95: t.ci95,
                    pose_error_cm: t.pose_error_cm,
                })
                .collect();
            v.successes = report.tasks.iter().map(|t| t.successes).sum();
            v.trials = report.tasks.iter().map(|t| t.trials).sum();
            v.average = report.average;
            v.pooled_ci95 = wilson_interval(v.successes, v.trials);
            v.execution_rate_hz = report.execution_rate_hz;
            v.policy_latency_p50_ms = report.policy_latency_p50_ms;
            v.eval_wall_s = report.wall_seconds;
            Ok(())
        })?;
    }
    save(out, &state)?;
    let order: Vec<String> = variants.iter().map(|v| v.name().to_owned()).collect();
    std::fs::write(out.join("report.md"), markdown(&state, &order)).map_err(|source| {
        super::output::output_failure(p2pt_engine::outputs::OutputError::Io {
            path: out.join("report.md"),
            source,
        })
    })?;
    let plot_failure = |path: PathBuf, e: Box<dyn std::error::Error>| other(anyhow!("{}: {e}", path.display()));
    plot_success(&out.join("success.svg"), &state, &order).map_err(|e| plot_failure(out.join("success.svg"), e))?;
    if !state.horizon.is_empty() {
        plot_horizon(&out.join("horizon.svg"), &state).map_err(|e| plot_failure(out.join("horizon.svg"), e))?;
    }
    if args.json {
        return print_json(&state);
    }
    print!("{}", markdown(&state, &order));
    println!("\nreport in {}", out.join("report.md").display());
    Ok(())
}

/// Whether `a`'s pooled interval lies wholly above `b`'s.
fn separates(a: &VariantResult, b: &VariantResult) -> bool {
    a.pooled_ci95.0 > b.pooled_ci95.1
}

fn markdown(state: &State, order: &[String]) -> String {
    let s = &state.settings;
    let mut md = String::from("# P2P-T ablation in simulation (the paper's Table II)\n\n");
    md.push_str(&format!(
        "Seed {}; {} expert demonstrations per task ({} kept), {} human clips; tiny world model {} steps, each policy {} steps; {} trials per task and variant on evaluation seed {} (scenes no demonstration was collected in), at most {} s each. Every variant trains on the robot demonstrations' tracked tool poses and acts on the online tracker's; none reads the simulator's pose. {} threads.\n\n",
        s.seed,
        s.demos,
        state.robot_demos,
        s.clips,
        s.wm_steps,
        s.policy_steps,
        s.trials,
        s.seed.saturating_add(1000),
        s.max_seconds,
        state.threads
    ));
    let Some(first) = order.iter().find_map(|n| state.variants.get(n)) else {
        md.push_str("No variant evaluated yet.\n");
        return md;
    };
    md.push_str("| variant |");
    let mut rule = String::from("|---|");
    for t in &first.tasks {
        md.push_str(&format!(" {} |", t.task));
        rule.push_str("---|");
    }
    md.push_str(" average | pooled 95% CI | Hz |\n");
    rule.push_str("---|---|---|\n");
    md.push_str(&rule);
    for name in order {
        let Some(v) = state.variants.get(name) else { continue };
        md.push_str(&format!("| {} |", v.variant));
        for t in &v.tasks {
            md.push_str(&format!(
                " {:.0}% ({}/{}) |",
                100.0 * t.successes as f64 / t.trials.max(1) as f64,
                t.successes,
                t.trials
            ));
        }
        md.push_str(&format!(
            " {:.1}% | {:.0}–{:.0}% | {:.0} |\n",
            v.average * 100.0,
            v.pooled_ci95.0 * 100.0,
            v.pooled_ci95.1 * 100.0,
            v.execution_rate_hz
        ));
    }
    md.push_str("\n![success per task](success.svg)\n\n");
    if let Some(p2pt) = state.variants.get("p2pt") {
        let others: Vec<&VariantResult> = order
            .iter()
            .filter(|n| n.as_str() != "p2pt")
            .filter_map(|n| state.variants.get(n))
            .collect();
        let above: Vec<&str> = others
            .iter()
            .filter(|o| separates(p2pt, o))
            .map(|o| o.variant.as_str())
            .collect();
        let best = !others.is_empty() && others.iter().all(|o| p2pt.average > o.average);
        let intervals = if above.is_empty() {
            "its pooled 95% interval lies above no other variant's".to_owned()
        } else {
            format!("its pooled 95% interval lies above those of {}", above.join(", "))
        };
        md.push_str(&format!(
            "P2P-T's average is {} the other variants'; {intervals}.\n\n",
            if best { "above all of" } else { "not above all of" },
        ));
    }
    md.push_str("| variant | parameters | training | episodes | policy call p50 | tracked-pose error (median per task, cm) |\n|---|---|---|---|---|---|\n");
    for name in order {
        let Some(v) = state.variants.get(name) else { continue };
        let errors: Vec<String> = v
            .tasks
            .iter()
            .map(|t| t.pose_error_cm.map_or("–".into(), |e| format!("{e:.1}")))
            .collect();
        md.push_str(&format!(
            "| {} | {} | {} steps, {:.0} s | {} | {:.0} ms | {} |\n",
            v.policy,
            v.parameters,
            v.train_steps,
            v.train_wall_s,
            v.train_episodes,
            v.policy_latency_p50_ms,
            errors.join(" / ")
        ));
    }
    md.push_str(&format!(
        "\nPixels to poses: ADD-S AUC {} on the robot demonstrations, {} on the human clips (against the simulator's ground truth, which no stage trains on).\n",
        state.robot_tracking_add_s_auc.map_or("–".into(), |x| format!("{x:.3}")),
        state.human_tracking_add_s_auc.map_or("–".into(), |x| format!("{x:.3}"))
    ));
    if !state.horizon.is_empty() {
        md.push_str(&format!(
            "\nWorld model ({} steps, {} training clips), pose-prediction ADD-S on its held-out clips against {} (cm):\n\n| ahead (s) | world model | constant pose | constant velocity |\n|---|---|---|---|\n",
            state.world_model_steps, state.world_model_clips, state.horizon_against
        ));
        for h in &state.horizon {
            md.push_str(&format!(
                "| {:.2} | {:.2} | {:.2} | {:.2} |\n",
                h.ahead_s, h.model_cm, h.constant_pose_cm, h.constant_velocity_cm
            ));
        }
        md.push_str("\n![pose-prediction error over the horizon](horizon.svg)\n");
    } else if let Some(reason) = &state.horizon_skipped {
        md.push_str(&format!(
            "\nWorld model ({} steps, {} training clips): not evaluated ({reason}).\n",
            state.world_model_steps, state.world_model_clips
        ));
    }
    md.push_str("\nStage wall times (s):");
    for (name, wall) in &state.stages {
        md.push_str(&format!(" {name} {wall:.0};"));
    }
    md.push('\n');
    md
}

const COLOURS: [plotters::style::RGBColor; 4] = [
    plotters::style::RGBColor(200, 60, 60),
    plotters::style::RGBColor(60, 120, 200),
    plotters::style::RGBColor(90, 170, 90),
    plotters::style::RGBColor(150, 150, 150),
];

fn plot_success(path: &Path, state: &State, order: &[String]) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    let variants: Vec<&VariantResult> = order.iter().filter_map(|n| state.variants.get(n)).collect();
    let Some(first) = variants.first() else {
        return Ok(());
    };
    let mut groups: Vec<String> = first.tasks.iter().map(|t| t.task.clone()).collect();
    groups.push("average".into());
    let root = SVGBackend::new(path, (900, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("Success rate per task", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(0f64..groups.len() as f64, 0f64..1f64)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(groups.len() * 2 + 1)
        .x_label_formatter(&|x| {
            let i = x.floor() as usize;
            if (x - i as f64 - 0.5).abs() < 1e-6 {
                groups.get(i).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc("success rate")
        .draw()?;
    let width = 0.8 / variants.len() as f64;
    for (k, v) in variants.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let mut rates: Vec<f64> = v
            .tasks
            .iter()
            .map(|t| t.successes as f64 / t.trials.max(1) as f64)
            .collect();
        rates.push(v.average);
        chart
            .draw_series(rates.iter().enumerate().map(|(i, &r)| {
                let x0 = i as f64 + 0.1 + k as f64 * width;
                Rectangle::new([(x0, 0.0), (x0 + width * 0.9, r)], colour.filled())
            }))?
            .label(v.variant.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled()));
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()?;
    root.present()?;
    Ok(())
}

/// A line of the horizon plot: its name, its value per row, its colour.
type Series = (&'static str, fn(&HorizonRow) -> f64, plotters::style::RGBColor);

fn plot_horizon(path: &Path, state: &State) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    let h = &state.horizon;
    let x_max = h.iter().map(|r| r.ahead_s).fold(0.0, f64::max).max(1e-3);
    let y_max = h
        .iter()
        .flat_map(|r| [r.model_cm, r.constant_pose_cm, r.constant_velocity_cm])
        .fold(0.0, f64::max)
        .max(1e-3)
        * 1.1;
    let root = SVGBackend::new(path, (720, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "World model: pose-prediction error over the horizon",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(0f64..x_max, 0f64..y_max)?;
    chart.configure_mesh().x_desc("ahead (s)").y_desc("ADD-S (cm)").draw()?;
    let series: [Series; 3] = [
        ("world model", |r| r.model_cm, COLOURS[0]),
        ("constant pose", |r| r.constant_pose_cm, COLOURS[3]),
        ("constant velocity", |r| r.constant_velocity_cm, COLOURS[1]),
    ];
    for (name, value, colour) in series {
        chart
            .draw_series(LineSeries::new(
                h.iter().map(|r| (r.ahead_s, value(r))),
                colour.stroke_width(2),
            ))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()?;
    root.present()?;
    Ok(())
}
