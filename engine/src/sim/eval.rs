//! Closed-loop evaluation like the paper's Table I: every task × N trials, in parallel, each a
//! fresh randomized episode; per-task success with a 95% Wilson interval, the average, the
//! achieved execution rate and per-step latency.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::episode::{Record, Source};
use crate::progress::Progress;

use super::SimError;
use super::collect::{EpisodeRecorder, RecordOptions};
use super::policy::{ActionChunk, Observation, Policy, PolicyFactory};
use super::task::{TaskInstance, TaskKind, TaskStatus, Thresholds};
use super::world::{Action, RobotState, SimAssets, SimConfig, World, WorldCounters};

/// How long a rollout may run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RolloutOptions {
    /// Longest episode (simulated s).
    pub max_seconds: f64,
    /// Stop this long after the success test passes (`None`: run until the policy is done).
    pub stop_after_success_s: Option<f64>,
}

impl Default for RolloutOptions {
    fn default() -> Self {
        Self {
            max_seconds: 40.0,
            stop_after_success_s: Some(0.5),
        }
    }
}

/// The outcome of one trial.
#[derive(Debug, Clone, Serialize)]
pub struct TrialResult {
    /// Task.
    pub task: TaskKind,
    /// Episode seed.
    pub seed: u64,
    /// Whether the success test passed.
    pub success: bool,
    /// Whether the tool started in an awkward pose.
    pub awkward_start: bool,
    /// The success test's final message.
    pub message: String,
    /// Its measured values.
    pub values: Vec<(String, f64)>,
    /// Control steps run.
    pub steps: usize,
    /// Simulated seconds.
    pub sim_seconds: f64,
    /// Wall-clock seconds of the loop.
    pub wall_seconds: f64,
    /// Wall-clock seconds of each control step (observation, policy, simulation).
    pub step_latencies: Vec<f64>,
    /// Wall-clock seconds of each policy call.
    pub policy_latencies: Vec<f64>,
    /// Simulator counters.
    pub counters: WorldCounters,
    /// The policy's own tool-pose estimates against the simulator's, when it makes any.
    pub pose_tracking: Option<super::policy::PoseTracking>,
    /// Where the trial was saved, if it was.
    pub episode: Option<PathBuf>,
}

/// One control step as a rollout observer sees it, just before the action is applied.
#[derive(Debug)]
pub struct StepView<'a> {
    /// The world (its state is `state`'s).
    pub world: &'a World,
    /// The robot and tool now.
    pub state: &'a RobotState,
    /// The action about to be applied.
    pub action: &'a Action,
    /// The chunk the policy just predicted, on steps where it predicted one.
    pub chunk: Option<&'a ActionChunk>,
    /// The success test now.
    pub status: &'a TaskStatus,
    /// Control period (s).
    pub control_dt: f64,
    /// What the policy reported of its own at a new chunk: the tool pose it estimated
    /// (`/tool/pose`) and the future poses it predicted (`/tool/predicted`), world frame.
    pub policy_records: &'a [Record],
}

/// The policy's own records at a new chunk (see [`StepView::policy_records`]).
fn policy_records(policy: &dyn Policy, t: f64) -> Vec<Record> {
    estimate_records(
        t,
        policy.tool_estimate(),
        policy.predicted_tool_poses().unwrap_or_default(),
    )
}

/// What a policy estimated itself at time `t`, in the world frame: the tool pose it tracked
/// (`/tool/pose`, when it tracked one) and the future poses it predicted (`/tool/predicted`,
/// when there are any).
pub fn estimate_records(t: f64, tool: Option<crate::pose::Pose>, predicted: Vec<crate::pose::Pose>) -> Vec<Record> {
    let mut out = Vec::new();
    if let Some(pose) = tool {
        out.push(Record::ToolPose {
            t,
            frame: "world".into(),
            frame_from_tool: pose,
            ground_truth: false,
        });
    }
    if !predicted.is_empty() {
        out.push(Record::PredictedPoses {
            t,
            frame: "world".into(),
            poses: predicted,
        });
    }
    out
}

/// Runs `policy` in `world` until it is done, the task fails, time runs out, or (optionally)
/// shortly after success; records every step when a recorder is given.
pub fn rollout(
    world: &mut World,
    policy: &mut dyn Policy,
    options: &RolloutOptions,
    recorder: Option<&mut EpisodeRecorder>,
) -> Result<TrialResult, SimError> {
    rollout_observed(world, policy, options, recorder, &mut |_| true)
}

/// [`rollout`] calling `observer` at every control step (e.g. to watch it live); the observer
/// returning `false` stops the rollout with [`SimError::Cancelled`].
pub fn rollout_observed(
    world: &mut World,
    policy: &mut dyn Policy,
    options: &RolloutOptions,
    mut recorder: Option<&mut EpisodeRecorder>,
    observer: &mut dyn FnMut(&StepView<'_>) -> bool,
) -> Result<TrialResult, SimError> {
    let started = Instant::now();
    policy.reset(world.instance())?;
    let control_dt = world.config().control_dt();
    let max_steps = (options.max_seconds / control_dt).ceil() as usize;
    let mut queue = VecDeque::new();
    let mut done = false;
    let mut success_at: Option<f64> = None;
    let mut steps = 0;
    let mut step_latencies = Vec::with_capacity(max_steps);
    let mut policy_latencies = Vec::new();
    let render = policy.wants_images() || recorder.as_ref().is_some_and(|r| r.wants_images());
    while steps < max_steps {
        let step_started = Instant::now();
        let state = world.state();
        policy.observe(&state);
        let status = world.status();
        let rendered = if render { world.render()? } else { Vec::new() };
        let mut new_chunk = None;
        if queue.is_empty() {
            if done {
                break;
            }
            let images: &[(String, crate::render::Camera, crate::render::Frame)] =
                if policy.wants_images() { &rendered } else { &[] };
            let observation = Observation {
                robot: &state,
                instruction: &world.instance().instruction,
                images,
                status: &status,
            };
            let t0 = Instant::now();
            let chunk = policy.act(&observation)?;
            policy_latencies.push(t0.elapsed().as_secs_f64());
            if chunk.actions.is_empty() {
                return Err(SimError::Policy {
                    policy: policy.name(),
                    message: "returned an empty chunk".into(),
                });
            }
            queue.extend(chunk.actions.iter().take(chunk.execute.max(1)).copied());
            done = chunk.done;
            new_chunk = Some(chunk);
        }
        let Some(action) = queue.pop_front() else { break };
        let own = if new_chunk.is_some() {
            policy_records(policy, state.t)
        } else {
            Vec::new()
        };
        if let Some(r) = recorder.as_deref_mut() {
            r.record(&state, &rendered, &action, new_chunk.as_ref(), control_dt)?;
            r.record_extra(&own)?;
        }
        let keep_going = observer(&StepView {
            world,
            state: &state,
            action: &action,
            chunk: new_chunk.as_ref(),
            status: &status,
            control_dt,
            policy_records: &own,
        });
        if !keep_going {
            return Err(SimError::Cancelled);
        }
        world.step(&action)?;
        steps += 1;
        step_latencies.push(step_started.elapsed().as_secs_f64());
        let status = world.status();
        if status.failed {
            break;
        }
        if status.success && success_at.is_none() {
            success_at = Some(world.time());
        }
        if let (Some(at), Some(after)) = (success_at, options.stop_after_success_s)
            && world.time() >= at + after
        {
            break;
        }
    }
    let status = world.status();
    Ok(TrialResult {
        task: world.instance().task,
        seed: world.instance().seed,
        success: status.success,
        awkward_start: world.instance().awkward_start,
        message: status.message,
        values: status.values,
        steps,
        sim_seconds: world.time(),
        wall_seconds: started.elapsed().as_secs_f64(),
        step_latencies,
        policy_latencies,
        counters: world.counters(),
        pose_tracking: policy.pose_tracking(),
        episode: None,
    })
}

/// Settings of an evaluation.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// Tasks to evaluate.
    pub tasks: Vec<TaskKind>,
    /// Trials per task.
    pub trials: usize,
    /// Seed of the evaluation; trial `k` of a task uses episode seed `seed · 1000 + k`.
    pub seed: u64,
    /// Simulator settings.
    pub sim: SimConfig,
    /// Success thresholds.
    pub thresholds: Thresholds,
    /// Rollout limits.
    pub rollout: RolloutOptions,
    /// Trials per task saved as episodes (the first ones), into `save_dir`.
    pub save_trials: usize,
    /// Where saved trials go.
    pub save_dir: Option<PathBuf>,
}

impl EvalConfig {
    /// The episode seed of trial `k` of a task: `seed · 1000 + k`.
    pub fn trial_seed(&self, k: usize) -> u64 {
        self.seed * 1000 + k as u64
    }

    /// Where trial `k` of `task` is saved, when it is: `<save_dir>/eval_<task>_<seed:06>.mcap`.
    pub fn saved_episode(&self, task: TaskKind, k: usize) -> Option<PathBuf> {
        match &self.save_dir {
            Some(dir) if k < self.save_trials => Some(dir.join(format!("eval_{task}_{:06}.mcap", self.trial_seed(k)))),
            _ => None,
        }
    }

    /// Every episode the evaluation saves, for [`crate::outputs::claim`].
    pub fn planned_files(&self) -> Vec<PathBuf> {
        self.tasks
            .iter()
            .flat_map(|&task| (0..self.trials).filter_map(move |k| self.saved_episode(task, k)))
            .collect()
    }
}

/// Per-task figures.
#[derive(Debug, Clone, Serialize)]
pub struct TaskSummary {
    /// Task.
    pub task: TaskKind,
    /// Trials run.
    pub trials: usize,
    /// Successes.
    pub successes: usize,
    /// Success rate.
    pub success_rate: f64,
    /// 95% Wilson score interval of the rate.
    pub ci95: (f64, f64),
    /// Mean episode length (s).
    pub mean_seconds: f64,
    /// Median over the trials of the policy's median tool-pose error against the simulator's
    /// (cm), when the policy tracks the tool itself.
    pub pose_error_cm: Option<f64>,
}

/// The whole evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// Policy name.
    pub policy: String,
    /// Evaluation seed.
    pub seed: u64,
    /// Trials per task.
    pub trials_per_task: usize,
    /// Per task.
    pub tasks: Vec<TaskSummary>,
    /// Mean success rate over tasks.
    pub average: f64,
    /// Control steps per wall-clock second in one rollout loop (median over the trials not
    /// saved as episodes; includes observation, policy and simulation).
    pub execution_rate_hz: f64,
    /// Control-step latency, median (ms).
    pub step_latency_p50_ms: f64,
    /// Control-step latency, 99th percentile (ms).
    pub step_latency_p99_ms: f64,
    /// Policy call latency, median (ms).
    pub policy_latency_p50_ms: f64,
    /// Policy call latency, 99th percentile (ms).
    pub policy_latency_p99_ms: f64,
    /// Wall-clock seconds of the whole evaluation.
    pub wall_seconds: f64,
    /// Every trial (latency lists left out).
    pub trials: Vec<TrialResult>,
}

/// 95% Wilson score interval for `k` successes in `n` trials.
pub fn wilson_interval(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let n_f = n as f64;
    let p = k as f64 / n_f;
    let denominator = 1.0 + z * z / n_f;
    let centre = (p + z * z / (2.0 * n_f)) / denominator;
    let half = z * (p * (1.0 - p) / n_f + z * z / (4.0 * n_f * n_f)).sqrt() / denominator;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// The `q`-quantile (0–1) of `values` by linear interpolation; NaN when empty.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let (a, b) = (v[lo], v[hi.min(v.len() - 1)]);
    a + (b - a) * (pos - lo as f64)
}

/// Evaluates the policies `factory` makes on every task of `config`.
pub fn evaluate(
    assets: &Arc<SimAssets>,
    factory: &PolicyFactory,
    config: &EvalConfig,
    progress: &dyn Progress,
) -> Result<EvalReport, SimError> {
    config.sim.validate()?;
    if let Some(dir) = &config.save_dir {
        std::fs::create_dir_all(dir).map_err(|source| SimError::Io {
            path: dir.clone(),
            source,
        })?;
    }
    let started = Instant::now();
    let jobs: Vec<(TaskKind, usize)> = config
        .tasks
        .iter()
        .flat_map(|&t| (0..config.trials).map(move |k| (t, k)))
        .collect();
    progress.begin("evaluating", jobs.len() as u64);
    let name = factory.make().name();
    let results: Vec<Result<TrialResult, SimError>> = jobs
        .par_iter()
        .map(|&(task, k)| {
            if progress.cancelled() {
                return Err(SimError::Cancelled);
            }
            let out = run_trial(assets, factory, config, task, k);
            progress.advance(1);
            out
        })
        .collect();
    progress.end();
    let mut trials = Vec::with_capacity(results.len());
    for r in results {
        trials.push(r?);
    }
    let mut report = summarize(name, config, trials);
    report.wall_seconds = started.elapsed().as_secs_f64();
    Ok(report)
}

fn run_trial(
    assets: &Arc<SimAssets>,
    factory: &PolicyFactory,
    config: &EvalConfig,
    task: TaskKind,
    k: usize,
) -> Result<TrialResult, SimError> {
    let seed = config.trial_seed(k);
    let tool = assets.tool(task.tool())?;
    let instance = TaskInstance::generate(task, seed, tool, &config.thresholds)?;
    let mut world = World::new(assets.clone(), config.sim.clone(), instance, super::expert::HOME)?;
    let mut policy = factory.make();
    let save = config.saved_episode(task, k);
    let mut recorder = match &save {
        Some(path) => Some(EpisodeRecorder::create(
            path,
            &world,
            Source::Rollout,
            RecordOptions::default(),
        )?),
        None => None,
    };
    let result = rollout(&mut world, policy.as_mut(), &config.rollout, recorder.as_mut());
    let mut result = match result {
        Ok(r) => r,
        // A policy that cannot act (e.g. the expert finding no plan) fails the trial.
        Err(e @ (SimError::Plan { .. } | SimError::Policy { .. })) => TrialResult {
            task,
            seed,
            success: false,
            awkward_start: world.instance().awkward_start,
            message: e.to_string(),
            values: Vec::new(),
            steps: 0,
            sim_seconds: world.time(),
            wall_seconds: 0.0,
            step_latencies: Vec::new(),
            policy_latencies: Vec::new(),
            counters: world.counters(),
            pose_tracking: policy.pose_tracking(),
            episode: None,
        },
        Err(e) => return Err(e),
    };
    if let Some(r) = recorder {
        result.episode = Some(r.finish(world.time(), &result)?);
    }
    Ok(result)
}

fn summarize(policy: String, config: &EvalConfig, mut trials: Vec<TrialResult>) -> EvalReport {
    let mut tasks = Vec::new();
    for &task in &config.tasks {
        let of: Vec<&TrialResult> = trials.iter().filter(|t| t.task == task).collect();
        let successes = of.iter().filter(|t| t.success).count();
        let n = of.len();
        tasks.push(TaskSummary {
            task,
            trials: n,
            successes,
            success_rate: if n == 0 { 0.0 } else { successes as f64 / n as f64 },
            ci95: wilson_interval(successes, n),
            mean_seconds: if n == 0 {
                0.0
            } else {
                of.iter().map(|t| t.sim_seconds).sum::<f64>() / n as f64
            },
            pose_error_cm: {
                let errors: Vec<f64> = of
                    .iter()
                    .filter_map(|t| t.pose_tracking.as_ref().map(|p| p.median_error_cm))
                    .collect();
                (!errors.is_empty()).then(|| quantile(&errors, 0.5))
            },
        });
    }
    let average = if tasks.is_empty() {
        0.0
    } else {
        tasks.iter().map(|t| t.success_rate).sum::<f64>() / tasks.len() as f64
    };
    // Timing from the trials that were not recorded (rendering and writing an episode is not
    // part of the control loop), unless every trial was.
    let timed: Vec<&TrialResult> = if trials.iter().any(|t| t.episode.is_none()) {
        trials.iter().filter(|t| t.episode.is_none()).collect()
    } else {
        trials.iter().collect()
    };
    let step: Vec<f64> = timed.iter().flat_map(|t| t.step_latencies.iter().copied()).collect();
    let calls: Vec<f64> = timed.iter().flat_map(|t| t.policy_latencies.iter().copied()).collect();
    let rates: Vec<f64> = timed
        .iter()
        .filter(|t| t.wall_seconds > 0.0 && t.steps > 0)
        .map(|t| t.steps as f64 / t.wall_seconds)
        .collect();
    for t in &mut trials {
        t.step_latencies = Vec::new();
        t.policy_latencies = Vec::new();
    }
    EvalReport {
        policy,
        seed: config.seed,
        trials_per_task: config.trials,
        tasks,
        average,
        execution_rate_hz: quantile(&rates, 0.5),
        step_latency_p50_ms: quantile(&step, 0.5) * 1e3,
        step_latency_p99_ms: quantile(&step, 0.99) * 1e3,
        policy_latency_p50_ms: quantile(&calls, 0.5) * 1e3,
        policy_latency_p99_ms: quantile(&calls, 0.99) * 1e3,
        wall_seconds: 0.0,
        trials,
    }
}

impl EvalReport {
    /// The report as a table shaped like the paper's Table I (success rate per task, average,
    /// execution rate), with the 95% intervals and latencies below.
    pub fn table(&self) -> String {
        let mut header = String::from("| method |");
        let mut rule = String::from("|---|");
        let mut row = format!("| {} |", self.policy);
        let mut ci = String::from("| 95% CI |");
        for t in &self.tasks {
            header.push_str(&format!(" {} |", t.task));
            rule.push_str("---|");
            row.push_str(&format!(
                " {:.0}% ({}/{}) |",
                t.success_rate * 100.0,
                t.successes,
                t.trials
            ));
            ci.push_str(&format!(" {:.0}–{:.0}% |", t.ci95.0 * 100.0, t.ci95.1 * 100.0));
        }
        header.push_str(" average | execution rate |");
        rule.push_str("---|---|");
        row.push_str(&format!(
            " {:.1}% | {:.0} Hz |",
            self.average * 100.0,
            self.execution_rate_hz
        ));
        ci.push_str(" | |");
        let mut tracking = String::new();
        if self.tasks.iter().any(|t| t.pose_error_cm.is_some()) {
            let (lost, plans) = self
                .trials
                .iter()
                .filter_map(|t| t.pose_tracking.as_ref())
                .fold((0, 0), |(l, n), p| (l + p.lost, n + p.plans));
            tracking.push_str("| tracked tool pose, median error |");
            for t in &self.tasks {
                match t.pose_error_cm {
                    Some(e) => tracking.push_str(&format!(" {e:.1} cm |")),
                    None => tracking.push_str(" – |"),
                }
            }
            tracking.push_str(&format!(" {lost} of {plans} plans lost | |\n"));
        }
        format!(
            "{header}\n{rule}\n{row}\n{ci}\n{tracking}\ncontrol step latency p50 {:.2} ms, p99 {:.2} ms; policy call p50 {:.3} ms, p99 {:.3} ms; {} trials per task, seed {}, {:.1} s wall\n",
            self.step_latency_p50_ms,
            self.step_latency_p99_ms,
            self.policy_latency_p50_ms,
            self.policy_latency_p99_ms,
            self.trials_per_task,
            self.seed,
            self.wall_seconds
        )
    }

    /// Writes the report as pretty JSON (atomically: the old report or the new one, never half).
    pub fn write_json(&self, path: &Path) -> Result<(), SimError> {
        let text = serde_json::to_string_pretty(self).map_err(|e| SimError::Policy {
            policy: self.policy.clone(),
            message: e.to_string(),
        })?;
        crate::outputs::write_atomic(path, text.as_bytes()).map_err(SimError::Output)
    }
}
