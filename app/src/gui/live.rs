//! Watching a policy act in the simulator, live.
//!
//! Scripted policies (the expert, replay) run step by step, paced to real time × the playback
//! speed. A trained Stage-2 policy runs the way it runs on a robot: through the receding-horizon
//! executor at 30 Hz, planning on its own thread from the cameras (online tracker → world model
//! → DPM-Solver), so what the view shows (plan time, missed deadlines) is what the robot would
//! get. Each plan keeps its denoising iterations, which the episode panel steps through.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::{Duration, Instant};

use p2pt_engine::episode::{EpisodeMeta, Record, Source};
use p2pt_engine::model::executor::{ControlTarget, ExecutorConfig, Tick, run_executor};
use p2pt_engine::model::policy::load_policy;
use p2pt_engine::model::run_policy::{DiffusionPolicy, PlanTrace, PoseInput, TrackingTrace};
use p2pt_engine::progress::Progress;
use p2pt_engine::render::{Camera, Frame};
use p2pt_engine::sim::collect::{step_records, view_records};
use p2pt_engine::sim::eval::{RolloutOptions, estimate_records, rollout_observed};
use p2pt_engine::sim::policy::{LEARNED_EXECUTE, Policy, PolicySpec};
use p2pt_engine::sim::task::TaskStatus;
use p2pt_engine::sim::world::{Action, RobotState, default_cameras};
use p2pt_engine::sim::{SimAssets, SimConfig, SimError, TaskInstance, TaskKind, Thresholds, World};

use super::jobs::{JobProgress, Outcome, assets};
use crate::playback::Playback;
use crate::scene3d::SceneBuilder;

/// Longest live rollout (simulated seconds).
const MAX_SECONDS: f64 = 60.0;
/// How long a rollout goes on after its success test first passes (s).
const AFTER_SUCCESS_S: f64 = 1.0;
/// Camera resolution a trained policy sees live, as in `p2pt eval` and `p2pt bench policy`.
pub(super) const POLICY_CAMERA: (u32, u32) = (320, 240);

/// Camera views: (name, camera, frame).
type Views = Vec<(String, Camera, Frame)>;

/// What a live rollout sends the UI: a control step's records, or a plan.
pub struct LiveStep {
    /// The records (joint state, gripper, tool pose, action; at a plan, its chunk, tracked
    /// pose and predicted horizon; the camera views a plan was made from).
    pub records: Vec<Record>,
    /// The success test after the step.
    pub status: Option<TaskStatus>,
    /// The executor's counts after the step (trained policies only).
    pub tick: Option<Tick>,
    /// A plan that arrived (trained policies only).
    pub plan: Option<LivePlan>,
}

/// One plan of a trained policy, as the runner shows it.
#[derive(Debug, Clone)]
pub struct LivePlan {
    /// Simulation time of the observation it was planned from (s).
    pub t: f64,
    /// Wall time of the plan: tracker, world model and sampler (ms).
    pub latency_ms: f64,
    /// The online tracker at this plan (`None` on the oracle pose).
    pub tracking: Option<TrackingTrace>,
    /// Distance of the pose the policy used from the simulator's (cm; 0 on the oracle pose).
    pub pose_error_cm: f64,
    /// The clean-chunk estimate after each denoising iteration (the last is the chunk sent).
    pub denoising: Vec<Vec<Vec<f64>>>,
}

/// A chunk as the playback keeps it: a row of joint targets then the gripper per step.
fn rows(chunk: &[[f64; 7]]) -> Vec<Vec<f64>> {
    chunk.iter().map(|a| a.to_vec()).collect()
}

impl LivePlan {
    fn of(trace: &PlanTrace) -> Self {
        Self {
            t: trace.t,
            latency_ms: trace.latency_s * 1e3,
            tracking: trace.tracking,
            pose_error_cm: trace.pose.translation_distance(&trace.truth) * 100.0,
            denoising: trace.denoising.iter().map(|c| rows(c)).collect(),
        }
    }
}

/// The records of a plan: its chunk, and when the policy made them, the pose it tracked and
/// the world model's horizon (world frame), all at the observation's time.
fn plan_records(trace: &PlanTrace, control_dt: f64) -> Vec<Record> {
    let mut out = vec![Record::ActionChunk {
        t: trace.t,
        dt: control_dt,
        actions: rows(&trace.chunk),
    }];
    let tracked = trace.tracking.map(|_| trace.pose);
    out.extend(estimate_records(trace.t, tracked, trace.predicted.clone()));
    out
}

/// A rollout running in the simulator while the UI watches.
pub struct LiveRollout {
    /// What the UI shows (records appended as they arrive).
    pub playback: Playback,
    /// Its scene builder (props of the task instance).
    pub builder: SceneBuilder,
    /// The success test's latest state.
    pub status: Option<TaskStatus>,
    /// Set when finished: the result line (taken by the UI to show it once).
    pub finished: Option<String>,
    /// The rollout has ended (finished, failed or stopped): the recording stays to scrub.
    pub ended: bool,
    /// The plans so far, in time order (trained policies only).
    pub plans: Vec<LivePlan>,
    /// The executor's counts after the latest step.
    pub tick: Option<Tick>,
    /// Seconds between plans and seconds of actions per chunk, when it runs through the
    /// real-time executor (a trained policy).
    pub timing: Option<(f64, f64)>,
    /// Simulation times of the steps that missed their deadline.
    pub missed_at: Vec<f64>,
    receiver: Receiver<LiveStep>,
    done: Receiver<String>,
    cancel: Arc<AtomicBool>,
}

/// The simulator as the executor's target, sending every step to the UI and ending the run
/// when the task fails, shortly after success, or when the UI stops it.
struct LiveTarget {
    world: World,
    sender: Sender<LiveStep>,
    stop: Arc<AtomicBool>,
    ctx: egui::Context,
    control_dt: f64,
    /// The step's records, sent with its tick.
    pending: Vec<Record>,
    success_at: Option<f64>,
    /// The success test said the task failed (at the last tick).
    failed: bool,
    /// The views each plan is made from, to the encoder thread (JPEG costs the control loop
    /// nothing there).
    views: Sender<(f64, Views)>,
}

impl ControlTarget for LiveTarget {
    fn state(&mut self) -> RobotState {
        self.world.state()
    }

    fn images(&mut self) -> Result<Views, SimError> {
        let views = self.world.render()?;
        let _ = self.views.send((self.world.state().t, views.clone()));
        Ok(views)
    }

    fn instruction(&self) -> String {
        self.world.instance().instruction.clone()
    }

    fn apply(&mut self, action: &Action) -> Result<(), SimError> {
        let state = self.world.state();
        self.pending = step_records(&state, action, None, self.control_dt);
        self.world.step(action)
    }

    fn status(&self) -> TaskStatus {
        self.world.status()
    }

    fn ticked(&mut self, tick: &Tick) {
        let status = self.world.status();
        if status.success && self.success_at.is_none() {
            self.success_at = Some(self.world.state().t);
        }
        self.failed = status.failed;
        let sent = self.sender.send(LiveStep {
            records: std::mem::take(&mut self.pending),
            status: Some(status),
            tick: Some(*tick),
            plan: None,
        });
        if sent.is_err() {
            // The view is gone: end the run.
            self.stop.store(true, Ordering::Relaxed);
        }
        self.ctx.request_repaint();
    }

    fn finished(&mut self) -> bool {
        let t = self.world.state().t;
        self.stop.load(Ordering::Relaxed) || self.failed || self.success_at.is_some_and(|s| t >= s + AFTER_SUCCESS_S)
    }
}

impl LiveRollout {
    /// A job starting `policy` on `task` with `seed` (loading assets and the policy happens on
    /// the worker, not the UI thread).
    pub fn job(
        task: TaskKind,
        seed: u64,
        spec: PolicySpec,
        speed: f64,
        ctx: egui::Context,
    ) -> impl FnOnce(&JobProgress) -> Outcome + Send + 'static {
        move |progress| {
            progress.begin("starting the rollout", 1);
            match Self::start(&ctx, task, seed, spec, speed) {
                Ok(live) => Outcome::Live(Box::new(live)),
                Err(e) => Outcome::Failed(e),
            }
        }
    }

    /// Starts `policy` on `task` with `seed`; `speed` paces scripted policies (a trained one
    /// always runs in real time, through the executor).
    pub fn start(ctx: &egui::Context, task: TaskKind, seed: u64, spec: PolicySpec, speed: f64) -> Result<Self, String> {
        let assets = assets()?;
        let thresholds = Thresholds::shipped().map_err(|e| e.to_string())?;
        let tool = assets.tool(task.tool()).map_err(|e| e.to_string())?.clone();
        let instance = TaskInstance::generate(task, seed, &tool, &thresholds).map_err(|e| e.to_string())?;
        let executor = matches!(spec, PolicySpec::Learned(_));
        let config = SimConfig {
            // A trained policy sees the cameras it was trained on; scripted ones see none.
            cameras: if executor {
                default_cameras(POLICY_CAMERA.0, POLICY_CAMERA.1)
            } else {
                Vec::new()
            },
            ..SimConfig::default()
        };
        let mut meta = EpisodeMeta::new(
            task.name(),
            task.tool(),
            instance.instruction.clone(),
            Source::Rollout,
            config.control_hz,
        );
        meta.seed = Some(seed);
        let playback = Playback::live(&format!("live {} seed {seed}", task.name()), meta);
        let builder = SceneBuilder::new(assets.clone(), &playback);
        let (sender, receiver): (Sender<LiveStep>, _) = channel();
        let (done_sender, done) = channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let stop = cancel.clone();
        let ctx = ctx.clone();
        let mut timing = None;
        match &spec {
            PolicySpec::Learned(run) => {
                let (policy, replan_every, chunk) = trained_policy(run, &assets, &instance)?;
                timing = Some((
                    replan_every as f64 / config.control_hz,
                    chunk as f64 / config.control_hz,
                ));
                let world = World::new(assets, config.clone(), instance, p2pt_engine::sim::expert::HOME)
                    .map_err(|e| e.to_string())?;
                std::thread::spawn(move || {
                    let line = run_trained(policy, replan_every, world, &config, sender, stop, &ctx);
                    let _ = done_sender.send(line);
                    ctx.request_repaint();
                });
            }
            _ => {
                let factory = spec
                    .factory(&assets, config.control_hz, false)
                    .map_err(|e| e.to_string())?;
                let world =
                    World::new(assets, config, instance, p2pt_engine::sim::expert::HOME).map_err(|e| e.to_string())?;
                std::thread::spawn(move || {
                    let mut policy = factory.make();
                    let line = run_scripted(policy.as_mut(), world, speed, sender, stop, &ctx);
                    let _ = done_sender.send(line);
                    ctx.request_repaint();
                });
            }
        }
        Ok(Self {
            playback,
            builder,
            status: None,
            finished: None,
            ended: false,
            plans: Vec::new(),
            tick: None,
            timing,
            missed_at: Vec::new(),
            receiver,
            done,
            cancel,
        })
    }

    /// Takes what arrived; returns whether anything did.
    pub fn poll(&mut self) -> bool {
        let mut any = self.drain();
        if !self.ended {
            match self.done.try_recv() {
                Ok(line) => {
                    self.finished = Some(line);
                    self.ended = true;
                    any = true;
                }
                Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                    self.finished = Some("the rollout thread stopped".into());
                    self.ended = true;
                    any = true;
                }
                Err(std::sync::mpsc::TryRecvError::Empty) => {}
            }
            // What was sent before the end line (the thread sends it last).
            any |= self.ended && self.drain();
        }
        any
    }

    /// Takes the steps that arrived; returns whether any did.
    fn drain(&mut self) -> bool {
        let mut any = false;
        while let Ok(step) = self.receiver.try_recv() {
            let t = step.records.first().map(Record::time);
            for record in step.records {
                self.playback.add(record);
            }
            if let Some(status) = step.status {
                self.status = Some(status);
            }
            if let Some(tick) = step.tick {
                if tick.late || tick.starved {
                    self.missed_at.extend(t);
                }
                self.tick = Some(tick);
            }
            if let Some(plan) = step.plan {
                self.plans.push(plan);
            }
            any = true;
        }
        any
    }

    /// Whether it runs through the real-time executor (a trained policy).
    pub fn executor(&self) -> bool {
        self.timing.is_some()
    }

    /// The index of the plan the chunk at `t` came from (the latest planned at or before it).
    pub fn plan_at(&self, t: f64) -> Option<usize> {
        self.plans.partition_point(|p| p.t <= t + 1e-9).checked_sub(1)
    }

    /// Stops the rollout.
    pub fn stop(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }
}

impl Drop for LiveRollout {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Which denoising iteration of which plan the 3D view draws instead of the chunk sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DenoiseStep {
    /// The plan (index into [`LiveRollout::plans`]).
    pub plan: usize,
    /// The iteration (0-based; the last is the chunk sent).
    pub iteration: usize,
}

impl super::Workstation {
    /// The live rollout's executor and planner: missed deadlines, plan times and the tracker so
    /// far; then the plan at the playhead, whose denoising iterations can be stepped through
    /// (the 3D view draws the selected one as the chunk).
    pub(super) fn live_plans_ui(&mut self, ui: &mut egui::Ui) {
        let time = self.time;
        let Some(live) = &self.live else { return };
        if !live.executor() {
            return;
        }
        ui.label(egui::RichText::new("Executor (real time, 30 Hz)").strong());
        if let Some(tick) = &live.tick {
            let colour = if tick.missed_so_far == 0 {
                egui::Color32::LIGHT_GREEN
            } else {
                egui::Color32::from_rgb(255, 170, 60)
            };
            ui.colored_label(
                colour,
                format!("{} missed deadlines in {} steps", tick.missed_so_far, tick.step + 1),
            )
            .on_hover_text(
                "a step sent more than half a period late, or with the chunk run dry (the last target held)",
            );
        }
        if !live.plans.is_empty() {
            let (p50, p99) = super::percentiles(live.plans.iter().map(|p| p.latency_ms));
            let last = live.plans.last().map(|p| p.latency_ms).unwrap_or(0.0);
            ui.label(format!(
                "{} plans · plan time p50 {p50:.0} ms, p99 {p99:.0} ms, last {last:.0} ms",
                live.plans.len()
            ))
            .on_hover_text("tracker + world model + DPM-Solver, on the planner thread");
            let tracked: Vec<&TrackingTrace> = live.plans.iter().filter_map(|p| p.tracking.as_ref()).collect();
            if let Some(latest) = tracked.last() {
                let lost = tracked.iter().filter(|t| t.lost).count();
                let registered = tracked.iter().filter(|t| t.registered).count();
                ui.label(format!(
                    "tracker: confidence {:.2} · {lost} lost · {registered} registered",
                    latest.confidence
                ));
            }
        }
        let Some(index) = live.plan_at(time) else { return };
        let plan = &live.plans[index];
        ui.separator();
        ui.label(egui::RichText::new("Plan at the playhead").strong());
        ui.label(format!(
            "plan {} of {}: observed at {:.2} s, {:.0} ms",
            index + 1,
            live.plans.len(),
            plan.t,
            plan.latency_ms
        ));
        if plan.tracking.is_some() {
            ui.label(format!(
                "tracked pose {:.1} cm from the simulator's",
                plan.pose_error_cm
            ));
        }
        let iterations = plan.denoising.len();
        if iterations == 0 {
            return;
        }
        let mut k = match self.denoise {
            Some(d) if d.plan == index => d.iteration.min(iterations - 1),
            _ => iterations - 1,
        };
        ui.horizontal(|ui| {
            ui.label("denoising");
            if ui.button("<").on_hover_text("previous iteration").clicked() {
                k = k.saturating_sub(1);
            }
            let mut shown = k + 1;
            ui.add(egui::Slider::new(&mut shown, 1..=iterations).suffix(format!(" of {iterations}")));
            k = shown.saturating_sub(1).min(iterations - 1);
            if ui.button(">").on_hover_text("next iteration").clicked() {
                k = (k + 1).min(iterations - 1);
            }
        });
        let final_chunk = &plan.denoising[iterations - 1];
        let change_deg = plan.denoising[k]
            .iter()
            .zip(final_chunk)
            .flat_map(|(a, b)| a.iter().zip(b).take(6).map(|(x, y)| (x - y).abs()))
            .fold(0.0_f64, f64::max)
            .to_degrees();
        ui.label(if k + 1 == iterations {
            "the chunk sent (the solver's last step)".to_owned()
        } else {
            format!(
                "the clean-chunk estimate after {} solver steps: up to {change_deg:.1}° from the chunk sent",
                k + 1
            )
        });
        self.denoise = Some(DenoiseStep {
            plan: index,
            iteration: k,
        });
    }

    /// The actions the 3D view draws as the chunk at the playhead: a denoising iteration
    /// chosen in [`Self::live_plans_ui`], while the playhead is on its plan.
    pub(super) fn update_chunk_override(&mut self) {
        let time = self.time;
        let denoise = self.denoise;
        let Some(live) = &mut self.live else { return };
        let chosen = denoise.filter(|d| live.plan_at(time) == Some(d.plan)).and_then(|d| {
            let plan = live.plans.get(d.plan)?;
            // The final iteration is the recorded chunk: no override needed.
            (d.iteration + 1 < plan.denoising.len()).then(|| plan.denoising[d.iteration].clone())
        });
        live.builder.chunk_override = chosen;
    }

    /// The Plans plot: each plan's time (and its tracker's) against the replanning period,
    /// with the steps that missed their deadline marked.
    pub(super) fn plans_plot_ui(&mut self, ui: &mut egui::Ui) {
        use egui_plot::{HLine, Line, Plot, PlotPoints, Points, VLine};
        let time = self.time;
        let Some(live) = self.live.as_ref().filter(|l| l.executor()) else {
            ui.label("plan times show while a trained policy runs live (runner: policy = a run folder, Watch live)");
            return;
        };
        let plan: Vec<[f64; 2]> = live.plans.iter().map(|p| [p.t, p.latency_ms]).collect();
        let tracker: Vec<[f64; 2]> = live
            .plans
            .iter()
            .filter_map(|p| p.tracking.map(|t| [p.t, t.latency_s * 1e3]))
            .collect();
        let (period_ms, chunk_ms) = live.timing.map_or((f64::NAN, f64::NAN), |(p, c)| (p * 1e3, c * 1e3));
        let missed: Vec<[f64; 2]> = live.missed_at.iter().map(|t| [*t, 0.0]).collect();
        Plot::new("plans")
            .legend(egui_plot::Legend::default())
            .allow_scroll(false)
            .x_axis_label("s")
            .y_axis_label("ms")
            .show(ui, |plot| {
                plot.line(Line::new("plan time (ms)", PlotPoints::from(plan)));
                if !tracker.is_empty() {
                    plot.line(Line::new("of which tracking (ms)", PlotPoints::from(tracker)));
                }
                if period_ms.is_finite() {
                    plot.hline(
                        HLine::new("replanning period: a slower plan delays the next", period_ms)
                            .color(egui::Color32::GRAY)
                            .style(egui_plot::LineStyle::dashed_loose()),
                    );
                }
                if chunk_ms > period_ms {
                    // A plan asked for at a replan must arrive before the chunk in use runs out.
                    plot.hline(
                        HLine::new(
                            "chunk left at a replan: a slower plan starves the robot",
                            chunk_ms - period_ms,
                        )
                        .color(egui::Color32::LIGHT_RED)
                        .style(egui_plot::LineStyle::dashed_loose()),
                    );
                }
                if !missed.is_empty() {
                    plot.points(
                        Points::new("missed deadlines", PlotPoints::from(missed))
                            .color(egui::Color32::LIGHT_RED)
                            .radius(3.0),
                    );
                }
                plot.vline(VLine::new("now", time).color(egui::Color32::WHITE));
            });
    }
}

/// The trained policy of `run` on the online tracker, reset for `instance`, the steps between
/// its plans and its chunk length.
fn trained_policy(
    run: &Path,
    assets: &Arc<SimAssets>,
    instance: &TaskInstance,
) -> Result<(DiffusionPolicy, usize, usize), String> {
    let failed = |e: &dyn std::fmt::Display| format!("{}: {e}", run.display());
    let trained = load_policy(run, p2pt_engine::external::tch::Device::Cpu).map_err(|e| failed(&e))?;
    let chunk = trained.info.config.chunk as usize;
    let execute = LEARNED_EXECUTE.min(chunk).max(1);
    let mut policy =
        DiffusionPolicy::new(trained, execute, PoseInput::Tracked(assets.clone())).map_err(|e| failed(&e))?;
    Policy::reset(&mut policy, instance).map_err(|e| failed(&e))?;
    Ok((policy, execute, chunk))
}

/// Runs a trained policy through the real-time executor; returns the result line.
fn run_trained(
    policy: DiffusionPolicy,
    replan_every: usize,
    world: World,
    config: &SimConfig,
    sender: Sender<LiveStep>,
    stop: Arc<AtomicBool>,
    ctx: &egui::Context,
) -> String {
    let name = Policy::name(&policy);
    let control_dt = 1.0 / config.control_hz;
    let executor = ExecutorConfig {
        control_hz: config.control_hz,
        replan_every,
        ..ExecutorConfig::default()
    };
    let plans = sender.clone();
    // The policy's camera views, encoded off the control thread for the camera panels.
    let (views, encode) = channel::<(f64, Views)>();
    let pictures = sender.clone();
    let repaint = ctx.clone();
    let encoder = std::thread::spawn(move || {
        let mut calibrate = true;
        while let Ok((t, frames)) = encode.recv() {
            match view_records(t, &frames, calibrate, 80) {
                Ok(records) => {
                    calibrate = false;
                    let step = LiveStep {
                        records,
                        status: None,
                        tick: None,
                        plan: None,
                    };
                    if pictures.send(step).is_err() {
                        break;
                    }
                    repaint.request_repaint();
                }
                Err(e) => tracing::warn!("live camera views: {e}"),
            }
        }
    });
    let mut target = LiveTarget {
        world,
        sender,
        stop,
        ctx: ctx.clone(),
        control_dt,
        pending: Vec::new(),
        success_at: None,
        failed: false,
        views,
    };
    let steps = (MAX_SECONDS * config.control_hz).round() as usize;
    let result = run_executor(policy, &mut target, &executor, steps, &mut |trace| {
        let _ = plans.send(LiveStep {
            records: plan_records(trace, control_dt),
            status: None,
            tick: None,
            plan: Some(LivePlan::of(trace)),
        });
        ctx.request_repaint();
    });
    let line = match result {
        Ok(r) => {
            let status = target.world.status();
            let outcome = if r.success {
                "success".to_owned()
            } else if status.failed {
                format!("failure ({})", status.message)
            } else if target.stop.load(Ordering::Relaxed) {
                "stopped".to_owned()
            } else {
                format!("failure (no success in {MAX_SECONDS:.0} s)")
            };
            format!(
                "{name}: {outcome} after {:.1} s — {} plans, plan p50 {:.0} ms / p99 {:.0} ms, {} missed deadlines in {} steps ({:.1} Hz)",
                target.world.state().t,
                r.plans,
                r.plan_latency.p50_ms,
                r.plan_latency.p99_ms,
                r.missed_deadlines,
                r.steps,
                r.achieved_hz
            )
        }
        Err(e) => format!("{name} stopped: {e}"),
    };
    // The last views are encoded and sent before the end line.
    drop(target);
    let _ = encoder.join();
    line
}

/// Runs a scripted policy step by step, paced to real time × `speed`; returns the result line.
fn run_scripted(
    policy: &mut dyn Policy,
    mut world: World,
    speed: f64,
    sender: Sender<LiveStep>,
    stop: Arc<AtomicBool>,
    ctx: &egui::Context,
) -> String {
    let started = Instant::now();
    let mut observer = |step: &p2pt_engine::sim::eval::StepView<'_>| {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        // Real-time pacing: wait until the wall clock catches up with the simulation.
        let due = Duration::from_secs_f64((step.state.t / speed.max(0.05)).max(0.0));
        if let Some(wait) = due.checked_sub(started.elapsed()) {
            std::thread::sleep(wait.min(Duration::from_millis(200)));
        }
        let mut records = step_records(step.state, step.action, step.chunk, step.control_dt);
        records.extend(step.policy_records.iter().cloned());
        let ok = sender
            .send(LiveStep {
                records,
                status: Some(step.status.clone()),
                tick: None,
                plan: None,
            })
            .is_ok();
        ctx.request_repaint();
        ok
    };
    let options = RolloutOptions {
        max_seconds: MAX_SECONDS,
        stop_after_success_s: Some(AFTER_SUCCESS_S),
    };
    match rollout_observed(&mut world, policy, &options, None, &mut observer) {
        Ok(result) => format!(
            "{}: {} after {:.1} s — {}",
            result.task,
            if result.success { "success" } else { "failure" },
            result.sim_seconds,
            result.message
        ),
        Err(e) => format!("stopped: {e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gui::jobs::{Job, wait_for};

    fn run_to_end(live: &mut LiveRollout) {
        let started = Instant::now();
        while !live.ended {
            live.poll();
            assert!(started.elapsed() < Duration::from_secs(300), "the rollout did not end");
            std::thread::sleep(Duration::from_millis(20));
        }
        live.poll();
    }

    #[test]
    fn a_live_rollout_streams_the_episode_and_the_success_test() {
        let ctx = egui::Context::default();
        let job = Job::spawn(
            &ctx,
            "live".into(),
            LiveRollout::job(TaskKind::Hammer, 0, PolicySpec::Expert, 50.0, ctx.clone()),
        );
        let Outcome::Live(mut live) = wait_for(&job) else {
            panic!("no live rollout");
        };
        run_to_end(&mut live);
        let line = live.finished.take().unwrap();
        assert!(line.contains("success"), "{line}");
        assert!(live.status.as_ref().is_some_and(|s| s.success), "{:?}", live.status);
        assert!(!live.executor() && live.plans.is_empty() && live.tick.is_none());
        // The view has the robot, the tool and the chunks of the whole rollout, in time order.
        let p = &live.playback;
        assert!(p.joints.0.len() > 100 && p.tool_ground_truth.0.len() == p.joints.0.len());
        assert!(!p.chunks.0.is_empty());
        assert!(p.joints.0.windows(2).all(|w| w[0].0 <= w[1].0));
        assert!(p.world_from_tool(p.duration).is_some());
    }

    /// A trained policy (the current-pose variant, a few steps on one expert demonstration)
    /// runs live through the executor: its plans arrive with their time, tracker state and
    /// denoising iterations, the last of which is the chunk drawn; every step carries the
    /// executor's counts; stopping ends it.
    #[test]
    fn a_trained_policy_runs_live_through_the_executor_with_its_plans() {
        use p2pt_engine::model::encoder::EncoderSpec;
        use p2pt_engine::model::expert::{ExpertConfig, PoseConditioning};
        use p2pt_engine::model::policy::{DiffusionConfig, PolicyObserver, PolicyRequest, PolicyScalars, train_policy};
        use p2pt_engine::model::policy_data::PoseSource;
        use p2pt_engine::model::train::TrainConfig;
        use p2pt_engine::sim::collect::{CollectConfig, RecordOptions, collect};
        struct Quiet;
        impl PolicyObserver for Quiet {
            fn scalars(&self, _: &PolicyScalars) {}
        }
        let dir = tempfile::tempdir().unwrap();
        let (data, run) = (dir.path().join("robot"), dir.path().join("policy"));
        let assets = assets().unwrap();
        let collected = collect(
            &assets,
            &CollectConfig {
                task: TaskKind::Knife,
                episodes: 1,
                seed: 0,
                sim: SimConfig {
                    cameras: default_cameras(POLICY_CAMERA.0, POLICY_CAMERA.1),
                    ..SimConfig::default()
                },
                thresholds: Thresholds::shipped().unwrap(),
                record: RecordOptions::default(),
                keep_failures: false,
            },
            &data,
            &p2pt_engine::progress::NoProgress,
        )
        .unwrap();
        assert_eq!(collected.succeeded, 1, "{:?}", collected.failures);
        let request = PolicyRequest {
            data,
            out: run.clone(),
            config: ExpertConfig {
                chunk: 16,
                ..ExpertConfig::preset("tiny", PoseConditioning::CurrentPose).unwrap()
            },
            train: TrainConfig {
                steps: 2,
                batch_size: 4,
                warmup_steps: 1,
                val_every: 2,
                checkpoint_every: 2,
                ..TrainConfig::default()
            },
            diffusion: DiffusionConfig::default(),
            world_model: None,
            image_encoders: vec![EncoderSpec::Tiny],
            text_encoder: EncoderSpec::Tiny,
            grid: 2,
            pose_source: PoseSource::Oracle,
            device: p2pt_engine::external::tch::Device::Cpu,
            resume: false,
        };
        train_policy(&request, &p2pt_engine::progress::NoProgress, &Quiet).unwrap();

        let ctx = egui::Context::default();
        let job = Job::spawn(
            &ctx,
            "live".into(),
            LiveRollout::job(TaskKind::Knife, 3, PolicySpec::Learned(run), 1.0, ctx.clone()),
        );
        let mut live = match wait_for(&job) {
            Outcome::Live(live) => live,
            Outcome::Failed(e) => panic!("{e}"),
            _ => panic!("no live rollout"),
        };
        assert!(live.executor());
        let started = Instant::now();
        while live.plans.len() < 3 && !live.ended {
            live.poll();
            assert!(started.elapsed() < Duration::from_secs(120), "no third plan");
            std::thread::sleep(Duration::from_millis(20));
        }
        live.stop();
        run_to_end(&mut live);
        let line = live.finished.take().unwrap();
        assert!(
            line.contains("stopped after") && line.contains("missed deadlines"),
            "{line}"
        );
        assert!(live.plans.len() >= 3, "{line}");
        let solver = DiffusionConfig::default().inference_steps;
        let p = &live.playback;
        for (i, plan) in live.plans.iter().enumerate() {
            assert_eq!(plan.denoising.len(), solver, "plan {i}");
            assert!(plan.latency_ms > 0.0 && plan.tracking.is_some(), "plan {i}: {plan:?}");
            // The last iteration is the chunk that was recorded (and drawn) for the plan.
            let chunk = p.chunks.at(plan.t).unwrap();
            assert_eq!(plan.denoising.last(), Some(&chunk.actions), "plan {i}");
            assert_eq!(live.plan_at(plan.t + 0.01), Some(i));
        }
        // Plans are 16 steps apart, planned from the observation at their step.
        let times: Vec<f64> = live.plans.iter().map(|p| p.t).collect();
        assert!((times[1] - times[0] - 16.0 / 30.0).abs() <= 1.0 / 500.0, "{times:?}");
        let tick = live.tick.unwrap();
        assert_eq!(tick.step + 1, p.joints.0.len(), "a tick per recorded step");
        assert_eq!(tick.missed_so_far, live.missed_at.len());
        assert!(tick.plans >= 3);
        // The tracked pose the policy used is drawn beside the simulator's, over the views it
        // was tracked in.
        assert!(p.tool.0.len() >= 3, "{}", p.tool.0.len());
        let front = p.cameras.values().next().expect("the policy's camera views");
        assert!(front.images.0.len() >= 3 && front.intrinsics.0.len() == 1);
        assert!(front.images.0.iter().zip(&live.plans).all(|(i, plan)| i.0 == plan.t));
    }
}
