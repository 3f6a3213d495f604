//! The receding-horizon executor: actions go out at the control rate (30 Hz) from a control
//! loop that never waits for the network, while plans are made on a thread of their own.
//!
//! Every `replan_every` steps the control loop sends the planner a fresh observation (the
//! camera images, the robot state, the tool pose) and carries on with the current chunk. When a
//! plan comes back it was made for the step its observation was taken at; the executor drops
//! the actions whose time has passed and cross-fades from the old chunk to the new one over
//! `blend` steps (linear weights), so joint targets do not jump. The executor counts a missed
//! deadline whenever a control tick goes out later than half a period after its time, or the
//! chunk runs dry before a new plan arrives (it then holds the last target).
//!
//! The loop drives a [`ControlTarget`]: the simulator now ([`SimTarget`]), the real-robot
//! driver later, through the same trait.

use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde::Serialize;

use super::ModelError;
use super::run_policy::{DiffusionPolicy, PlanTrace};
use crate::render::{Camera, Frame};
use crate::sim::SimError;
use crate::sim::policy::{Observation, Policy};
use crate::sim::task::TaskStatus;
use crate::sim::world::{Action, RobotState, World};

/// What the executor drives.
pub trait ControlTarget {
    /// The current state.
    fn state(&mut self) -> RobotState;
    /// Camera frames `(name, camera, frame)` for a plan (may take time: called only when
    /// replanning).
    fn images(&mut self) -> Result<Vec<(String, Camera, Frame)>, SimError>;
    /// The instruction.
    fn instruction(&self) -> String;
    /// Sends one action; for the simulator this advances physics by one control period.
    fn apply(&mut self, action: &Action) -> Result<(), SimError>;
    /// The task state (for the report; the policy never sees it).
    fn status(&self) -> TaskStatus;
    /// Sees every tick right after its action was applied, with the executor's counts so far
    /// (a live view shows missed deadlines as they happen). The default does nothing.
    fn ticked(&mut self, _tick: &Tick) {}
    /// Whether the run ends now, before its step budget (an operator stopped it, or the
    /// episode is over); asked before every tick. The default never ends early.
    fn finished(&mut self) -> bool {
        false
    }
}

/// One tick of the control loop, as [`ControlTarget::ticked`] sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Tick {
    /// The step just sent (0 for the first).
    pub step: usize,
    /// It went out more than half a period after its time.
    pub late: bool,
    /// The chunk had run dry: the last target was held.
    pub starved: bool,
    /// Missed deadlines so far, this tick included (late or starved ticks, each once).
    pub missed_so_far: usize,
    /// Plans received so far (the first, before the loop, included).
    pub plans: usize,
}

/// What makes plans on the planner thread: a trained policy ([`DiffusionPolicy`]), or
/// anything else that turns an observation into a chunk.
pub trait Planner: Send + 'static {
    /// Sees the state of every observation sent, before [`Planner::plan`].
    fn observe(&mut self, state: &RobotState);
    /// One chunk from an observation.
    fn plan(&mut self, observation: &Observation<'_>) -> Result<PlanTrace, ModelError>;
}

impl Planner for DiffusionPolicy {
    fn observe(&mut self, state: &RobotState) {
        Policy::observe(self, state);
    }

    fn plan(&mut self, observation: &Observation<'_>) -> Result<PlanTrace, ModelError> {
        DiffusionPolicy::plan(self, observation)
    }
}

/// A planner that holds the current joints and gripper opening: the executor's baseline (what
/// the loop costs without a network).
#[derive(Debug, Clone, Copy)]
pub struct HoldPlanner {
    /// Chunk length.
    pub chunk: usize,
}

impl Planner for HoldPlanner {
    fn observe(&mut self, _: &RobotState) {}

    fn plan(&mut self, observation: &Observation<'_>) -> Result<PlanTrace, ModelError> {
        let started = Instant::now();
        let r = observation.robot;
        let hold = [r.q[0], r.q[1], r.q[2], r.q[3], r.q[4], r.q[5], r.gripper_width];
        Ok(PlanTrace {
            t: r.t,
            pose: r.tool,
            truth: r.tool,
            tracking: None,
            predicted: Vec::new(),
            chunk: vec![hold; self.chunk.max(1)],
            denoising: Vec::new(),
            latency_s: started.elapsed().as_secs_f64(),
        })
    }
}

/// The simulator as a control target.
#[derive(Debug)]
pub struct SimTarget<'a> {
    /// The world.
    pub world: &'a mut World,
}

impl ControlTarget for SimTarget<'_> {
    fn state(&mut self) -> RobotState {
        self.world.state()
    }

    fn images(&mut self) -> Result<Vec<(String, Camera, Frame)>, SimError> {
        self.world.render()
    }

    fn instruction(&self) -> String {
        self.world.instance().instruction.clone()
    }

    fn apply(&mut self, action: &Action) -> Result<(), SimError> {
        self.world.step(action)
    }

    fn status(&self) -> TaskStatus {
        self.world.status()
    }
}

/// Executor settings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExecutorConfig {
    /// Action rate (Hz).
    pub control_hz: f64,
    /// Steps between plans (each plan starts from a fresh observation).
    pub replan_every: usize,
    /// Steps over which an arriving chunk is cross-faded in.
    pub blend: usize,
    /// Run in wall-clock time (sleeping to each tick); `false` runs as fast as the target
    /// goes, with the planner still on its own thread (for tests).
    pub real_time: bool,
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        Self {
            control_hz: 30.0,
            replan_every: 16,
            blend: 8,
            real_time: true,
        }
    }
}

/// Percentiles of a set of durations (ms).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Latency {
    /// Median.
    pub p50_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
    /// Largest.
    pub max_ms: f64,
}

impl Latency {
    /// Of `seconds`.
    pub fn of(seconds: &[f64]) -> Self {
        if seconds.is_empty() {
            return Self::default();
        }
        let mut v: Vec<f64> = seconds.iter().map(|s| s * 1e3).collect();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        Self {
            p50_ms: at(0.5),
            p99_ms: at(0.99),
            max_ms: v[v.len() - 1],
        }
    }
}

/// What a run of the executor did.
#[derive(Debug, Clone, Serialize)]
pub struct ExecutorReport {
    /// Settings.
    pub config: ExecutorConfig,
    /// Actions sent (fewer than asked for when the target finished early).
    pub steps: usize,
    /// Plans made (the first, before the loop starts, included).
    pub plans: usize,
    /// Ticks sent more than half a period late.
    pub late_ticks: usize,
    /// Ticks at which the chunk had run dry (the last target was held).
    pub starved_ticks: usize,
    /// Missed deadlines: ticks that were late, starved or both (each counted once).
    pub missed_deadlines: usize,
    /// Plan latency: observation sent → chunk back (ms).
    pub plan_latency: Latency,
    /// Steps between a plan's observation and its chunk's arrival.
    pub plan_delay_steps_max: usize,
    /// Time the control loop spent per tick, without sleeping (ms).
    pub tick_work: Latency,
    /// Actions per second achieved over the run.
    pub achieved_hz: f64,
    /// Wall time of the loop (s).
    pub wall_s: f64,
    /// Whether the task's success test passed at the end.
    pub success: bool,
}

struct Request {
    step: usize,
    /// The states since the previous request (the planner's pose history), oldest first.
    recent: Vec<RobotState>,
    state: RobotState,
    images: Vec<(String, Camera, Frame)>,
    instruction: String,
    status: TaskStatus,
    sent: Instant,
}

struct Reply {
    step: usize,
    trace: Result<PlanTrace, ModelError>,
    sent: Instant,
}

fn to_actions(chunk: &[[f64; 7]]) -> Vec<Action> {
    chunk
        .iter()
        .map(|a| Action {
            joint_targets: [a[0], a[1], a[2], a[3], a[4], a[5]],
            gripper: a[6].clamp(0.0, 0.14),
        })
        .collect()
}

fn lerp(a: &Action, b: &Action, w: f64) -> Action {
    let mut joint_targets = [0.0; 6];
    for (j, t) in joint_targets.iter_mut().enumerate() {
        *t = a.joint_targets[j] * (1.0 - w) + b.joint_targets[j] * w;
    }
    Action {
        joint_targets,
        gripper: a.gripper * (1.0 - w) + b.gripper * w,
    }
}

/// The actions from step `now` on: `old` (starting at step `old_start`) cross-faded over
/// `blend` steps into `new` (planned for step `new_start`).
pub fn merge_chunks(
    old: &[Action],
    old_start: usize,
    new: &[Action],
    new_start: usize,
    now: usize,
    blend: usize,
) -> Vec<Action> {
    let skip = now.saturating_sub(new_start);
    let fresh = new.get(skip..).unwrap_or(&[]);
    fresh
        .iter()
        .enumerate()
        .map(|(j, n)| {
            let old_index = (now + j).checked_sub(old_start);
            match old_index.and_then(|i| old.get(i)) {
                Some(o) if j < blend => lerp(o, n, (j + 1) as f64 / (blend + 1) as f64),
                _ => *n,
            }
        })
        .collect()
}

/// Runs `policy` on `target` for `steps` control steps, or until the target says it has
/// [finished](ControlTarget::finished).
pub fn run_executor(
    policy: impl Planner,
    target: &mut dyn ControlTarget,
    config: &ExecutorConfig,
    steps: usize,
    on_plan: &mut dyn FnMut(&PlanTrace),
) -> Result<ExecutorReport, SimError> {
    let error = |message: String| SimError::Policy {
        policy: "executor".into(),
        message,
    };
    if config.control_hz.is_nan() || config.control_hz <= 0.0 || config.replan_every == 0 {
        return Err(error(format!(
            "control_hz {} and replan_every {} must be positive",
            config.control_hz, config.replan_every
        )));
    }
    let period = Duration::from_secs_f64(1.0 / config.control_hz);
    let (to_planner, requests) = mpsc::channel::<Request>();
    let (to_control, replies) = mpsc::channel::<Reply>();
    let planner = std::thread::Builder::new()
        .name("p2pt-planner".into())
        .spawn(move || {
            let mut policy = policy;
            while let Ok(r) = requests.recv() {
                // Only the newest observation matters: skip any that queued up meanwhile.
                let mut r = r;
                while let Ok(newer) = requests.try_recv() {
                    r = newer;
                }
                for s in &r.recent {
                    policy.observe(s);
                }
                let observation = Observation {
                    robot: &r.state,
                    instruction: &r.instruction,
                    images: &r.images,
                    status: &r.status,
                };
                let trace = policy.plan(&observation);
                if to_control
                    .send(Reply {
                        step: r.step,
                        trace,
                        sent: r.sent,
                    })
                    .is_err()
                {
                    break;
                }
            }
        })
        .map_err(|e| error(format!("cannot start the planner thread: {e}")))?;
    let request = |target: &mut dyn ControlTarget, step: usize, recent: Vec<RobotState>| -> Result<Request, SimError> {
        let state = target.state();
        Ok(Request {
            step,
            recent,
            images: target.images()?,
            instruction: target.instruction(),
            status: target.status(),
            state,
            sent: Instant::now(),
        })
    };
    let mut latencies = Vec::new();
    let mut delay_max = 0;
    let plans = std::cell::Cell::new(0);
    let mut receive = |reply: Reply, now: usize| -> Result<(Vec<Action>, usize), SimError> {
        latencies.push(reply.sent.elapsed().as_secs_f64());
        delay_max = delay_max.max(now.saturating_sub(reply.step));
        plans.set(plans.get() + 1);
        let trace = reply.trace.map_err(|e| error(e.to_string()))?;
        on_plan(&trace);
        Ok((to_actions(&trace.chunk), reply.step))
    };
    // The first plan, before the clock starts.
    to_planner
        .send({
            let first = vec![target.state()];
            request(target, 0, first)?
        })
        .map_err(|_| error("the planner stopped".into()))?;
    let first = replies
        .recv()
        .map_err(|_| error("the planner stopped before its first plan".into()))?;
    let (mut chunk, mut chunk_start) = receive(first, 0)?;
    let mut last = chunk.first().copied().ok_or_else(|| error("empty chunk".into()))?;
    let mut late = 0;
    let mut starved = 0;
    let mut missed = 0;
    let mut work = Vec::with_capacity(steps);
    let start = Instant::now();
    let mut outstanding = false;
    let mut recent = Vec::new();
    let mut sent = 0;
    for step in 0..steps {
        if target.finished() {
            break;
        }
        let due = start + period * step as u32;
        let mut late_here = false;
        if config.real_time {
            let now = Instant::now();
            if now < due {
                std::thread::sleep(due - now);
            } else if now - due > period / 2 {
                late += 1;
                late_here = true;
            }
        }
        let tick = Instant::now();
        loop {
            match replies.try_recv() {
                Ok(reply) => {
                    outstanding = false;
                    let (new, new_start) = receive(reply, step)?;
                    chunk = merge_chunks(&chunk, chunk_start, &new, new_start, step, config.blend);
                    chunk_start = step;
                }
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => {
                    return Err(error("the planner thread stopped (it panicked?)".into()));
                }
            }
        }
        let (action, starved_here) = match chunk.get(step - chunk_start) {
            Some(a) => (*a, false),
            None => {
                starved += 1;
                (last, true)
            }
        };
        missed += usize::from(late_here || starved_here);
        target.apply(&action)?;
        sent += 1;
        target.ticked(&Tick {
            step,
            late: late_here,
            starved: starved_here,
            missed_so_far: missed,
            plans: plans.get(),
        });
        last = action;
        recent.push(target.state());
        if (step + 1) % config.replan_every == 0 && step + 1 < steps && !outstanding {
            to_planner
                .send(request(target, step + 1, std::mem::take(&mut recent))?)
                .map_err(|_| error("the planner stopped".into()))?;
            outstanding = true;
        }
        work.push(tick.elapsed().as_secs_f64());
        // Without a clock, wait for an outstanding plan when the next step would find the chunk
        // dry, so that a test sees the same schedule whatever the machine's speed.
        if !config.real_time && outstanding && step + 1 - chunk_start >= chunk.len() {
            let reply = replies
                .recv()
                .map_err(|_| error("the planner thread stopped (it panicked?)".into()))?;
            outstanding = false;
            let (new, new_start) = receive(reply, step + 1)?;
            chunk = merge_chunks(&chunk, chunk_start, &new, new_start, step + 1, config.blend);
            chunk_start = step + 1;
        }
    }
    let wall_s = start.elapsed().as_secs_f64();
    drop(to_planner);
    if planner.join().is_err() {
        return Err(error("the planner thread panicked".into()));
    }
    let status = target.status();
    Ok(ExecutorReport {
        config: config.clone(),
        steps: sent,
        plans: plans.get(),
        late_ticks: late,
        starved_ticks: starved,
        missed_deadlines: missed,
        plan_latency: Latency::of(&latencies),
        plan_delay_steps_max: delay_max,
        tick_work: Latency::of(&work),
        achieved_hz: sent as f64 / wall_s.max(1e-9),
        wall_s,
        success: status.success,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn a(v: f64) -> Action {
        Action {
            joint_targets: [v; 6],
            gripper: 0.0,
        }
    }

    #[test]
    fn merge_drops_the_past_and_cross_fades_into_the_new_chunk() {
        let old: Vec<Action> = (0..10).map(|i| a(i as f64)).collect(); // starts at step 0
        let new: Vec<Action> = (0..10).map(|_| a(100.0)).collect(); // planned for step 4
        let merged = merge_chunks(&old, 0, &new, 4, 6, 3);
        // From step 6: the new chunk's entries 2.. (8 of them).
        assert_eq!(merged.len(), 8);
        // Weights 1/4, 2/4, 3/4 over the old chunk's steps 6, 7, 8, then the new one alone.
        assert!((merged[0].joint_targets[0] - (6.0 * 0.75 + 100.0 * 0.25)).abs() < 1e-12);
        assert!((merged[1].joint_targets[0] - (7.0 * 0.5 + 100.0 * 0.5)).abs() < 1e-12);
        assert!((merged[2].joint_targets[0] - (8.0 * 0.25 + 100.0 * 0.75)).abs() < 1e-12);
        assert_eq!(merged[3].joint_targets[0], 100.0);
    }

    #[test]
    fn latency_percentiles() {
        let l = Latency::of(&[0.001, 0.002, 0.003, 0.004, 0.1]);
        assert_eq!(l.p50_ms, 3.0);
        assert_eq!(l.max_ms, 100.0);
    }
}

#[cfg(test)]
mod accounting {
    use super::*;
    use crate::pose::Pose;

    /// A planner whose chunks are `len` long, each action's targets the step it was planned for.
    struct Fixed {
        len: usize,
    }

    impl Planner for Fixed {
        fn observe(&mut self, _: &RobotState) {}

        fn plan(&mut self, observation: &Observation<'_>) -> Result<PlanTrace, ModelError> {
            Ok(PlanTrace {
                t: observation.robot.t,
                pose: Pose::identity(),
                truth: Pose::identity(),
                tracking: None,
                predicted: Vec::new(),
                chunk: (0..self.len).map(|_| [observation.robot.t; 7]).collect(),
                denoising: Vec::new(),
                latency_s: 0.0,
            })
        }
    }

    struct Recorder {
        step: usize,
        sent: Vec<Action>,
        ticks: Vec<Tick>,
        /// Ends the run before this step, when set.
        end_at: Option<usize>,
    }

    impl Recorder {
        fn new() -> Self {
            Self {
                step: 0,
                sent: Vec::new(),
                ticks: Vec::new(),
                end_at: None,
            }
        }
    }

    impl ControlTarget for Recorder {
        fn state(&mut self) -> RobotState {
            RobotState {
                t: self.step as f64,
                q: [0.0; 6],
                qd: [0.0; 6],
                finger: 0.0,
                gripper_width: 0.0,
                tcp: Pose::identity(),
                tool: Pose::identity(),
                holding: false,
            }
        }
        fn images(&mut self) -> Result<Vec<(String, Camera, Frame)>, SimError> {
            Ok(Vec::new())
        }
        fn instruction(&self) -> String {
            String::new()
        }
        fn apply(&mut self, action: &Action) -> Result<(), SimError> {
            self.sent.push(*action);
            self.step += 1;
            Ok(())
        }
        fn status(&self) -> TaskStatus {
            TaskStatus::default()
        }
        fn ticked(&mut self, tick: &Tick) {
            self.ticks.push(*tick);
        }
        fn finished(&mut self) -> bool {
            self.end_at.is_some_and(|end| self.step >= end)
        }
    }

    #[test]
    fn chunks_shorter_than_the_replanning_period_starve_and_are_counted() {
        // Chunks of 2 with a plan every 4 steps: steps 2 and 3 of every 4 hold the last target.
        let config = ExecutorConfig {
            control_hz: 30.0,
            replan_every: 4,
            blend: 0,
            real_time: false,
        };
        let mut target = Recorder::new();
        let report = run_executor(Fixed { len: 2 }, &mut target, &config, 12, &mut |_| {}).unwrap();
        assert_eq!(report.steps, 12);
        assert_eq!(report.starved_ticks, 6, "{report:?}");
        assert_eq!(report.late_ticks, 0);
        assert_eq!(report.missed_deadlines, 6);
        assert_eq!(report.plans, 3);
        // What went out: each plan's targets for its two steps, then the last one held.
        let sent: Vec<f64> = target.sent.iter().map(|a| a.joint_targets[0]).collect();
        assert_eq!(sent, [0.0, 0.0, 0.0, 0.0, 4.0, 4.0, 4.0, 4.0, 8.0, 8.0, 8.0, 8.0]);
        // The target saw every tick as it happened, with the counts so far.
        let starved: Vec<usize> = target.ticks.iter().filter(|t| t.starved).map(|t| t.step).collect();
        assert_eq!(starved, [2, 3, 6, 7, 10, 11]);
        assert!(target.ticks.iter().all(|t| !t.late));
        let last = target.ticks.last().unwrap();
        assert_eq!((last.step, last.missed_so_far, last.plans), (11, 6, 3));
        assert_eq!(target.ticks[4].plans, 2, "the second plan arrives at step 4");
        // Chunks as long as the period never starve.
        let mut target = Recorder::new();
        let report = run_executor(Fixed { len: 64 }, &mut target, &config, 40, &mut |_| {}).unwrap();
        assert_eq!(report.missed_deadlines, 0, "{report:?}");
    }

    #[test]
    fn a_target_that_finishes_ends_the_run_early() {
        let config = ExecutorConfig {
            real_time: false,
            ..ExecutorConfig::default()
        };
        let mut target = Recorder {
            end_at: Some(10),
            ..Recorder::new()
        };
        let report = run_executor(Fixed { len: 64 }, &mut target, &config, 100, &mut |_| {}).unwrap();
        assert_eq!(report.steps, 10, "{report:?}");
        assert_eq!(target.sent.len(), 10);
        assert_eq!(target.ticks.len(), 10);
    }
}
