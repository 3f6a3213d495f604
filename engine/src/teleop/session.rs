//! The recording workflow operators know from LeRobot's `record`, without its waits: episodes
//! with an instruction, a countdown, a fixed or open length, a reset period, end early,
//! re-record (the last take is moved aside, never deleted), auto-numbered files, each episode
//! streamed to the episode format and complete the moment it ends.
//!
//! [`Workflow`] is the state machine alone (no clock, no files), so the CLI, the app and the
//! tests drive the same logic; [`SimTeleop`] is the operator's rig on the simulator: keys →
//! [`TeleopController`] → [`SafetyLayer`] → [`SimDriver`], recording through
//! [`EpisodeRecorder`].

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Serialize;

use crate::episode::{EpisodeMeta, Record, Source, WriterOptions};
use crate::sim::collect::{EpisodeRecorder, RecordOptions, step_records};
use crate::sim::eval::quantile;
use crate::sim::{Action, SimAssets, SimConfig, TaskInstance, TaskKind, Thresholds, World};

use super::TeleopError;
use super::camera::CameraSource;
use super::control::{KeyState, TeleopConfig, TeleopController, TeleopInput, TeleopKey};
use super::driver::{DriverState, RobotDriver, SimDriver};
use super::input::AnalogInput;
use super::safety::{SafetyConfig, SafetyLayer, Verdict};
use super::ur::UrDriver;

/// Settings of a recording session.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorkflowConfig {
    /// Episodes to keep.
    pub episodes: usize,
    /// Length of an episode (s); `None`: open, it ends on [`WorkflowCommand::EndEarly`].
    pub episode_s: Option<f64>,
    /// Countdown before each episode (s).
    pub countdown_s: f64,
    /// Reset period after each episode (s); [`WorkflowCommand::Next`] cuts it short.
    pub reset_s: f64,
}

impl WorkflowConfig {
    /// Checks the values; the error names the field.
    pub fn validate(&self) -> Result<(), TeleopError> {
        let bad = |field: &str, value: f64| TeleopError::Config {
            origin: "recording".into(),
            message: format!("field '{field}' must be ≥ 0 and finite, got {value}"),
        };
        if self.episodes == 0 {
            return Err(TeleopError::Config {
                origin: "recording".into(),
                message: "field 'episodes' must be at least 1".into(),
            });
        }
        if let Some(s) = self.episode_s
            && !(s.is_finite() && s > 0.0)
        {
            return Err(bad("episode_s", s));
        }
        for (field, v) in [("countdown_s", self.countdown_s), ("reset_s", self.reset_s)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, v));
            }
        }
        Ok(())
    }
}

/// Where the workflow is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "phase", rename_all = "snake_case")]
pub enum Phase {
    /// Counting down to episode `episode` (0-based among those kept).
    Countdown {
        /// The episode about to start.
        episode: usize,
        /// Seconds left.
        remaining: f64,
    },
    /// Recording episode `episode`.
    Recording {
        /// The episode.
        episode: usize,
        /// Seconds recorded.
        elapsed: f64,
    },
    /// The reset period after an episode.
    Reset {
        /// Seconds left.
        remaining: f64,
    },
    /// The session is over.
    Done,
}

/// What the operator asks of the workflow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum WorkflowCommand {
    /// Start now (skip the countdown) or end the reset period.
    Next,
    /// End the episode now and keep it.
    EndEarly,
    /// End the episode now, discard it and record it again.
    ReRecord,
    /// End the session (the episode under way is kept).
    Quit,
}

impl WorkflowCommand {
    /// The command of a key, if it is a recording key.
    pub fn from_key(key: TeleopKey) -> Option<Self> {
        match key {
            TeleopKey::Next => Some(Self::Next),
            TeleopKey::EndEarly => Some(Self::EndEarly),
            TeleopKey::ReRecord => Some(Self::ReRecord),
            TeleopKey::Quit => Some(Self::Quit),
            _ => None,
        }
    }
}

/// What the rig must do after a workflow step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Transition {
    /// Set up episode `k` (a new scene): the countdown to it began.
    Prepare(usize),
    /// Start recording episode `k`.
    Start(usize),
    /// Finish the episode under way; `keep: false` moves it aside.
    End {
        /// Keep it.
        keep: bool,
    },
    /// The session is over.
    Finished,
}

/// The recording workflow's state machine.
#[derive(Debug, Clone)]
pub struct Workflow {
    config: WorkflowConfig,
    phase: Phase,
    kept: usize,
    discarded: usize,
    started: bool,
    /// An episode was started by a command this step: its clock starts with the next step.
    started_now: bool,
    /// Steps the rig has recorded of the take under way (it records one after every step).
    take_steps: usize,
}

impl Workflow {
    /// A workflow counting down to its first episode.
    pub fn new(config: WorkflowConfig) -> Result<Self, TeleopError> {
        config.validate()?;
        let countdown = config.countdown_s;
        Ok(Self {
            config,
            phase: Phase::Countdown {
                episode: 0,
                remaining: countdown,
            },
            kept: 0,
            discarded: 0,
            started: false,
            started_now: false,
            take_steps: 0,
        })
    }

    /// The phase now.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Episodes kept so far.
    pub fn kept(&self) -> usize {
        self.kept
    }

    /// Takes discarded so far.
    pub fn discarded(&self) -> usize {
        self.discarded
    }

    /// Whether an episode is being recorded.
    pub fn recording(&self) -> bool {
        matches!(self.phase, Phase::Recording { .. })
    }

    /// Advances by `dt` seconds after applying `commands`; returns what the rig must do, in order.
    pub fn step(&mut self, dt: f64, commands: &[WorkflowCommand]) -> Vec<Transition> {
        let mut out = Vec::new();
        if !self.started {
            self.started = true;
            out.push(Transition::Prepare(0));
        }
        self.started_now = false;
        if self.recording() {
            self.take_steps += 1;
        }
        for command in commands {
            self.apply(*command, &mut out);
        }
        let dt = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
        if self.started_now {
            return out;
        }
        match &mut self.phase {
            Phase::Countdown { episode, remaining } => {
                *remaining -= dt;
                if *remaining <= 0.0 {
                    let k = *episode;
                    self.phase = Phase::Recording {
                        episode: k,
                        elapsed: 0.0,
                    };
                    self.take_steps = 0;
                    out.push(Transition::Start(k));
                }
            }
            Phase::Recording { elapsed, .. } => {
                *elapsed += dt;
                if self.config.episode_s.is_some_and(|limit| *elapsed >= limit - 1e-9) {
                    self.end(true, &mut out);
                }
            }
            Phase::Reset { remaining } => {
                *remaining -= dt;
                if *remaining <= 0.0 {
                    self.next_countdown(&mut out);
                }
            }
            Phase::Done => {}
        }
        out
    }

    fn apply(&mut self, command: WorkflowCommand, out: &mut Vec<Transition>) {
        match (command, self.phase) {
            (WorkflowCommand::Quit, Phase::Recording { .. }) => {
                // A take that has not recorded a step is not kept.
                let keep = self.take_steps > 0;
                out.push(Transition::End { keep });
                if keep {
                    self.kept += 1;
                } else {
                    self.discarded += 1;
                }
                self.finish(out);
            }
            (WorkflowCommand::Quit, Phase::Done) => {}
            (WorkflowCommand::Quit, _) => self.finish(out),
            (WorkflowCommand::Next, Phase::Countdown { episode, .. }) => {
                self.phase = Phase::Recording { episode, elapsed: 0.0 };
                self.started_now = true;
                self.take_steps = 0;
                out.push(Transition::Start(episode));
            }
            (WorkflowCommand::Next, Phase::Reset { .. }) => self.next_countdown(out),
            (WorkflowCommand::EndEarly, Phase::Recording { .. }) => self.end(self.take_steps > 0, out),
            (WorkflowCommand::ReRecord, Phase::Recording { .. }) => self.end(false, out),
            _ => {}
        }
    }

    fn end(&mut self, keep: bool, out: &mut Vec<Transition>) {
        out.push(Transition::End { keep });
        if keep {
            self.kept += 1;
        } else {
            self.discarded += 1;
        }
        if self.kept >= self.config.episodes {
            self.finish(out);
        } else {
            self.phase = Phase::Reset {
                remaining: self.config.reset_s,
            };
        }
    }

    fn next_countdown(&mut self, out: &mut Vec<Transition>) {
        self.phase = Phase::Countdown {
            episode: self.kept,
            remaining: self.config.countdown_s,
        };
        out.push(Transition::Prepare(self.kept));
    }

    fn finish(&mut self, out: &mut Vec<Transition>) {
        self.phase = Phase::Done;
        out.push(Transition::Finished);
    }
}

/// The next free episode number in `dir` for files named `<prefix>_<NNNNNN>.mcap` (also
/// counting takes moved to `discarded/`, so numbers never repeat).
pub fn next_episode_number(dir: &Path, prefix: &str) -> usize {
    let mut next = 0;
    for folder in [dir.to_owned(), dir.join(DISCARDED_DIR)] {
        let Ok(entries) = std::fs::read_dir(&folder) else {
            continue;
        };
        for entry in entries.flatten() {
            let name = entry.file_name();
            let Some(stem) = name.to_str().and_then(|n| n.strip_suffix(".mcap")) else {
                continue;
            };
            if let Some(n) = stem
                .strip_prefix(prefix)
                .and_then(|r| r.strip_prefix('_'))
                .and_then(|r| r.parse::<usize>().ok())
            {
                next = next.max(n + 1);
            }
        }
    }
    next
}

/// Where discarded takes go, inside the recording folder (the dataset browser does not list
/// them; nothing recorded is deleted).
pub const DISCARDED_DIR: &str = "discarded";

/// One period for the recorder thread: its time, the views and the step's records.
type RecordedStep = Box<(f64, RenderedViews, Vec<Record>)>;

/// What the recorder thread hands back: the recorder and its seconds per period.
type Recorded = (EpisodeRecorder, Vec<f64>);

/// Records an episode on its own thread, so that encoding the views (JPEG, depth) never delays
/// the control loop: the loop hands each period over through a bounded queue (one second of
/// periods; it waits only when the recorder falls that far behind, so nothing is dropped).
struct BackgroundRecorder {
    sender: Option<std::sync::mpsc::SyncSender<RecordedStep>>,
    thread: Option<std::thread::JoinHandle<Result<Recorded, TeleopError>>>,
    path: PathBuf,
    steps: usize,
    images: bool,
    depth: Arc<std::sync::atomic::AtomicUsize>,
    max_depth: usize,
}

impl BackgroundRecorder {
    fn start(recorder: EpisodeRecorder, path: PathBuf, capacity: usize) -> Self {
        let images = recorder.wants_images();
        let (sender, receiver) = std::sync::mpsc::sync_channel::<RecordedStep>(capacity.max(1));
        let depth = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let shared = depth.clone();
        let thread = std::thread::spawn(move || {
            let mut recorder = recorder;
            let mut encode = Vec::new();
            for step in receiver {
                shared.fetch_sub(1, std::sync::atomic::Ordering::Relaxed);
                let (t, views, records) = *step;
                let started = std::time::Instant::now();
                recorder.record_step(t, &views, records)?;
                encode.push(started.elapsed().as_secs_f64());
            }
            Ok((recorder, encode))
        });
        Self {
            sender: Some(sender),
            thread: Some(thread),
            path,
            steps: 0,
            images,
            depth,
            max_depth: 0,
        }
    }

    fn record(&mut self, step: RecordedStep) -> Result<(), TeleopError> {
        let depth = self.depth.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        self.max_depth = self.max_depth.max(depth);
        let sent = self.sender.as_ref().is_some_and(|s| s.send(step).is_ok());
        if !sent {
            // The recorder thread stopped: its error says why.
            return Err(self.join().err().unwrap_or_else(|| TeleopError::Config {
                origin: self.path.display().to_string(),
                message: "the recorder stopped".into(),
            }));
        }
        self.steps += 1;
        Ok(())
    }

    /// Waits for everything queued to be recorded and returns the recorder and the seconds
    /// each period took to encode and queue to the writer.
    fn join(&mut self) -> Result<Recorded, TeleopError> {
        self.sender = None;
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(TeleopError::Config {
                origin: self.path.display().to_string(),
                message: "the recorder thread panicked".into(),
            }),
            None => Err(TeleopError::Config {
                origin: self.path.display().to_string(),
                message: "the recorder was finished already".into(),
            }),
        }
    }
}

impl Drop for BackgroundRecorder {
    fn drop(&mut self) {
        // Whatever was queued is recorded; the writer then closes the file when the recorder
        // it returns is dropped.
        if self.thread.is_some() {
            let _ = self.join();
        }
    }
}

/// What one control period of the rig did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TickReport {
    /// The measured state before the command.
    pub state: DriverState,
    /// What the safety layer sent.
    pub verdict: Verdict,
    /// Seconds from the period's start to the command reaching the driver.
    pub compute_s: f64,
    /// Seconds spent rendering the camera views (simulated cameras).
    pub render_s: f64,
    /// Seconds spent handing the period to the recorder thread (which encodes and writes).
    pub record_s: f64,
    /// Faults the driver reported this period.
    pub faults: Vec<String>,
    /// The period's records (what is recorded, and what a live view shows).
    #[serde(skip)]
    pub records: Vec<Record>,
}

/// Settings of a simulated teleop rig and its recordings.
#[derive(Debug, Clone)]
pub struct SimTeleopConfig {
    /// The task.
    pub task: TaskKind,
    /// Seed of the first episode's scene; episode `k` uses `seed + k` (re-recorded takes keep
    /// their scene).
    pub seed: u64,
    /// The simulator (cameras, control rate).
    pub sim: SimConfig,
    /// Success thresholds.
    pub thresholds: Thresholds,
    /// The safety layer.
    pub safety: SafetyConfig,
    /// The teleop controller.
    pub teleop: TeleopConfig,
    /// What to record.
    pub record: RecordOptions,
    /// The instruction stored with each episode (default: the task's).
    pub instruction: Option<String>,
}

/// An episode written by the rig.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SavedEpisode {
    /// The file (in `discarded/` when discarded).
    pub path: PathBuf,
    /// Whether it was kept.
    pub kept: bool,
    /// Control steps recorded.
    pub steps: usize,
    /// Whether the task's success test passed.
    pub success: bool,
    /// Records written to the file.
    pub records: u64,
    /// Deepest the recorder's queues got, in periods or records (the period queue holds one
    /// second, the writer's 256 records; recording waits beyond).
    pub max_queue_depth: usize,
    /// Time the recorder thread took per period to encode the views (JPEG, depth) and queue
    /// the records to the writer, p50 and p99 (ms).
    pub encode_ms: [f64; 2],
}

/// The robot a rig drives.
enum Robot {
    /// The simulator: scenes, rendered cameras, the tool's ground-truth pose, the success test.
    Sim(Box<SimDriver>),
    /// The real UR10e (or `p2pt ursim`): what the controller reports, and its cameras.
    Ur(Box<UrDriver>, Vec<Box<dyn CameraSource>>),
}

impl Robot {
    fn driver(&mut self) -> &mut dyn RobotDriver {
        match self {
            Self::Sim(d) => d.as_mut(),
            Self::Ur(d, _) => d.as_mut(),
        }
    }

    fn period(&self) -> f64 {
        match self {
            Self::Sim(d) => d.period(),
            Self::Ur(d, _) => d.period(),
        }
    }
}

/// The operator's rig: keys → controller → safety layer → robot (the simulated UR10e or a real
/// one over RTDE), and the episode recorder.
pub struct SimTeleop {
    assets: Arc<SimAssets>,
    config: SimTeleopConfig,
    robot: Robot,
    safety: SafetyLayer,
    controller: TeleopController,
    /// Keys held.
    pub keys: KeyState,
    recorder: Option<BackgroundRecorder>,
    dir: PathBuf,
    next_number: usize,
    saved: Vec<SavedEpisode>,
    /// Views rendered after the last command, for the next period's record (time, views).
    pending_images: Option<(f64, RenderedViews)>,
    /// Continuous input devices (SpaceMouse, gamepad) beside the keys.
    inputs: Vec<Box<dyn AnalogInput>>,
    /// Their summed twist at the last poll.
    analog_twist: [f64; 6],
}

/// What polling the input devices gave.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct InputPoll {
    /// Recording commands from their buttons.
    pub commands: Vec<WorkflowCommand>,
    /// Devices that went away since the last poll (named; they are dropped, and what they held
    /// is let go).
    pub lost: Vec<String>,
    /// Devices still connected.
    pub connected: usize,
    /// Devices whose input is current ([`super::input::AnalogSample::current`]): with one, the
    /// operator's input is alive even when no key came.
    pub current: usize,
}

/// Rendered camera views: (name, camera, frame).
type RenderedViews = Vec<(String, crate::render::Camera, crate::render::Frame)>;

impl std::fmt::Debug for SimTeleop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimTeleop")
            .field("task", &self.config.task)
            .field("dir", &self.dir)
            .finish()
    }
}

impl SimTeleop {
    /// A rig at home in the scene of `config.seed`, recording into `dir`.
    pub fn new(assets: Arc<SimAssets>, config: SimTeleopConfig, dir: &Path) -> Result<Self, TeleopError> {
        let world = Self::world(&assets, &config, 0)?;
        let env = world.environment().clone();
        Self::build(assets, config, Robot::Sim(Box::new(SimDriver::new(world))), env, dir)
    }

    /// A rig on a real UR10e (or `p2pt ursim`) through `driver`, among the table's obstacles,
    /// recording into `dir` what the controller reports and the frames of `cameras` (no tool
    /// pose). `config.sim` is not used.
    pub fn with_ur(
        assets: Arc<SimAssets>,
        config: SimTeleopConfig,
        driver: UrDriver,
        cameras: Vec<Box<dyn CameraSource>>,
        dir: &Path,
    ) -> Result<Self, TeleopError> {
        let env = crate::sim::world::table_environment(assets.root_link());
        Self::build(assets, config, Robot::Ur(Box::new(driver), cameras), env, dir)
    }

    /// The rig on `robot`, its safety layer among the obstacles of `env`, recording into `dir`.
    fn build(
        assets: Arc<SimAssets>,
        config: SimTeleopConfig,
        robot: Robot,
        env: crate::collision::Environment,
        dir: &Path,
    ) -> Result<Self, TeleopError> {
        let safety = SafetyLayer::new(assets.clone(), env, config.safety.clone())?;
        let controller = TeleopController::new(assets.ik, assets.gripper.stroke, config.teleop.clone());
        std::fs::create_dir_all(dir).map_err(|source| TeleopError::Io {
            path: dir.to_owned(),
            source,
        })?;
        let next_number = next_episode_number(dir, config.task.name());
        Ok(Self {
            robot,
            assets,
            config,
            safety,
            controller,
            keys: KeyState::default(),
            recorder: None,
            dir: dir.to_owned(),
            next_number,
            saved: Vec::new(),
            pending_images: None,
            inputs: Vec::new(),
            analog_twist: [0.0; 6],
        })
    }

    /// Adds a continuous input device: its twist adds to the keys', its buttons act as keys.
    pub fn add_input(&mut self, device: Box<dyn AnalogInput>) {
        self.inputs.push(device);
    }

    /// The input devices' names.
    pub fn input_names(&self) -> Vec<String> {
        self.inputs.iter().map(|d| d.name().to_owned()).collect()
    }

    /// Polls the input devices at `now` (s), once per period before [`SimTeleop::tick`]: their
    /// held buttons hold keys, the others act as presses; returns the recording commands among
    /// them and the devices lost.
    pub fn poll_inputs(&mut self, now: f64) -> InputPoll {
        let mut poll = InputPoll::default();
        let mut twist = [0.0; 6];
        let mut samples = Vec::with_capacity(self.inputs.len());
        for device in &mut self.inputs {
            samples.push((device.name().to_owned(), device.poll()));
        }
        let mut lost = Vec::new();
        for (i, (name, sample)) in samples.into_iter().enumerate() {
            for key in sample.released {
                if key.is_motion() {
                    self.keys.set(key, false);
                }
            }
            if !sample.alive {
                lost.push(i);
                poll.lost.push(name);
                continue;
            }
            poll.current += usize::from(sample.current);
            for (t, v) in twist.iter_mut().zip(sample.twist) {
                *t += if v.is_finite() { v } else { 0.0 };
            }
            for key in sample.pressed {
                if key.is_motion() {
                    self.keys.set(key, true);
                } else {
                    poll.commands.extend(self.press(key, now));
                }
            }
        }
        for i in lost.into_iter().rev() {
            self.inputs.remove(i);
        }
        poll.connected = self.inputs.len();
        self.analog_twist = twist.map(|t| t.clamp(-1.0, 1.0));
        poll
    }

    fn world(assets: &Arc<SimAssets>, config: &SimTeleopConfig, episode: usize) -> Result<World, TeleopError> {
        let tool = assets.tool(config.task.tool())?;
        let mut instance = TaskInstance::generate(config.task, config.seed + episode as u64, tool, &config.thresholds)?;
        if let Some(text) = &config.instruction {
            instance.instruction = text.clone();
        }
        Ok(World::new(
            assets.clone(),
            config.sim.clone(),
            instance,
            config.teleop.home,
        )?)
    }

    /// The metadata of an episode of the scene now (task, tool, instruction, seed, rate).
    pub fn episode_meta(&self) -> EpisodeMeta {
        let world = match &self.robot {
            Robot::Sim(d) => d.world(),
            Robot::Ur(d, _) => {
                let instruction = self.config.instruction.clone().unwrap_or_else(|| {
                    self.assets
                        .tool(self.config.task.tool())
                        .ok()
                        .and_then(|tool| {
                            TaskInstance::generate(self.config.task, self.config.seed, tool, &self.config.thresholds)
                                .ok()
                        })
                        .map(|i| i.instruction)
                        .unwrap_or_default()
                });
                let mut meta = EpisodeMeta::new(
                    self.config.task.name(),
                    self.config.task.tool(),
                    instruction,
                    Source::Robot,
                    1.0 / d.period(),
                );
                meta.note = format!("teleoperated on the {}", d.name());
                return meta;
            }
        };
        let instance = world.instance();
        let mut meta = EpisodeMeta::new(
            instance.task.name(),
            instance.tool,
            instance.instruction.clone(),
            Source::Robot,
            world.config().control_hz,
        );
        meta.seed = Some(instance.seed);
        meta
    }

    /// The simulated robot (and through it the world), when the rig drives the simulator.
    pub fn sim(&self) -> Option<&SimDriver> {
        match &self.robot {
            Robot::Sim(d) => Some(d.as_ref()),
            Robot::Ur(..) => None,
        }
    }

    /// The simulated robot, mutably (fault injection in tests).
    pub fn sim_mut(&mut self) -> Option<&mut SimDriver> {
        match &mut self.robot {
            Robot::Sim(d) => Some(d.as_mut()),
            Robot::Ur(..) => None,
        }
    }

    /// The driver.
    pub fn driver_mut(&mut self) -> &mut dyn RobotDriver {
        self.robot.driver()
    }

    /// The safety layer.
    pub fn safety(&self) -> &SafetyLayer {
        &self.safety
    }

    /// The teleop controller.
    pub fn controller(&self) -> &TeleopController {
        &self.controller
    }

    /// Episodes written so far.
    pub fn saved(&self) -> &[SavedEpisode] {
        &self.saved
    }

    /// The control period (s).
    pub fn period(&self) -> f64 {
        self.robot.period()
    }

    /// A key pressed at `now` (s): motion keys are held, the others act at once (a toggle key
    /// repeated within [`super::control::DEBOUNCE_S`] is auto-repeat and ignored). Returns the
    /// recording command it stands for, if any.
    pub fn press(&mut self, key: TeleopKey, now: f64) -> Option<WorkflowCommand> {
        if !self.keys.debounce(key, now) {
            return None;
        }
        match self.keys.press(key, now) {
            TeleopKey::Gripper => self.controller.toggle_gripper(),
            TeleopKey::Faster => self.controller.scale_speed(1.25),
            TeleopKey::Slower => self.controller.scale_speed(0.8),
            TeleopKey::EStop => {
                self.safety.engage_estop();
                self.keys.release_all();
            }
            TeleopKey::Release => self.safety.release_estop(),
            _ => {}
        }
        WorkflowCommand::from_key(key)
    }

    /// One control period at input time `now` (s): `input_alive` says whether the operator's
    /// input source is still sending (a stalled source leaves the safety layer without fresh
    /// commands, and its watchdog stops the arm). Records the step when an episode is under way.
    pub fn tick(&mut self, now: f64, input_alive: bool) -> Result<TickReport, TeleopError> {
        let started = std::time::Instant::now();
        let dt = self.robot.period();
        let state = self.robot.driver().state()?;
        let mut input: TeleopInput = self.keys.input(now);
        for (t, a) in input.twist.iter_mut().zip(self.analog_twist) {
            *t = (*t + a).clamp(-1.0, 1.0);
        }
        let request = input_alive.then(|| {
            let from = self.safety.reference().unwrap_or(state.q);
            self.controller.request(&from, &input, dt)
        });
        let verdict = self.safety.filter(state.t, request.as_ref(), &state, dt);
        let action = Action {
            joint_targets: verdict.command.q,
            gripper: verdict.command.gripper,
        };
        // What is recorded of this period: the simulator's full state (with the tool's
        // ground-truth pose), or what the controller reports.
        let records = match &self.robot {
            Robot::Sim(d) => step_records(&d.world().state(), &action, None, dt),
            Robot::Ur(..) => driver_records(&state, &action, &self.assets),
        };
        let record_t = state.t;
        let wants_images = self.recorder.as_ref().is_some_and(|r| r.images);
        // The views of this state were rendered at the end of the last period (off the command
        // path); only the first period of an episode renders them here.
        let mut render_s = 0.0;
        let images = match (self.pending_images.take(), &mut self.robot) {
            (Some((t, images)), Robot::Sim(d)) if wants_images && t == d.world().time() => images,
            (_, Robot::Sim(d)) if wants_images => {
                let t0 = std::time::Instant::now();
                let images = d.world_mut().render()?;
                render_s += t0.elapsed().as_secs_f64();
                images
            }
            // A real rig's cameras: the newest frame of each.
            (_, Robot::Ur(_, cameras)) if wants_images => {
                let t0 = std::time::Instant::now();
                let mut views = Vec::with_capacity(cameras.len());
                for c in cameras.iter_mut() {
                    let frame = c.grab()?;
                    views.push((c.name().to_owned(), c.camera().clone(), frame));
                }
                render_s += t0.elapsed().as_secs_f64();
                views
            }
            _ => Vec::new(),
        };
        self.robot.driver().command(&verdict.command)?;
        let compute_s = started.elapsed().as_secs_f64();
        if verdict.gripper_refused {
            // The fingers would have collided: the operator's gripper command is taken back.
            self.controller.set_gripper_width(verdict.command.gripper);
        }
        let faults = self.robot.driver().take_faults();
        let t0 = std::time::Instant::now();
        if let Some(recorder) = &mut self.recorder {
            recorder.record(Box::new((record_t, images, records.clone())))?;
        }
        let record_s = t0.elapsed().as_secs_f64();
        if wants_images && let Robot::Sim(d) = &mut self.robot {
            let t0 = std::time::Instant::now();
            let t = d.world().time();
            self.pending_images = Some((t, d.world_mut().render()?));
            render_s += t0.elapsed().as_secs_f64();
        }
        Ok(TickReport {
            state,
            verdict,
            compute_s,
            render_s,
            record_s,
            faults,
            records,
        })
    }

    /// Carries out one workflow transition: a new scene, start or end a recording.
    pub fn apply(&mut self, transition: Transition) -> Result<(), TeleopError> {
        match transition {
            Transition::Prepare(k) => {
                match &mut self.robot {
                    Robot::Sim(d) => {
                        let world = Self::world(&self.assets, &self.config, k)?;
                        self.safety.set_environment(world.environment().clone());
                        d.replace_world(world);
                    }
                    // The operator resets the real scene; the rig starts from where the arm is.
                    Robot::Ur(..) => self.safety.reset(),
                }
                self.pending_images = None;
                self.controller.set_gripper_open(true);
                self.keys.release_all();
            }
            Transition::Start(_) => {
                let name = format!("{}_{:06}.mcap", self.config.task.name(), self.next_number);
                self.next_number += 1;
                let path = self.dir.join(name);
                let mut meta = self.episode_meta();
                if matches!(self.robot, Robot::Sim(_)) {
                    meta.note = "teleoperated in the simulator: tool poses are ground truth".into();
                }
                let recorder =
                    EpisodeRecorder::with_meta(&path, &meta, WriterOptions::default(), self.config.record.clone())?;
                let dt = self.robot.period();
                let capacity = (1.0 / dt).ceil() as usize;
                self.recorder = Some(BackgroundRecorder::start(recorder, path, capacity));
            }
            Transition::End { keep } => self.end_take(keep)?,
            Transition::Finished => {}
        }
        Ok(())
    }

    /// Finishes the take under way: kept in the folder, or moved to `discarded/` (an empty take
    /// is never kept).
    fn end_take(&mut self, keep: bool) -> Result<(), TeleopError> {
        self.pending_images = None;
        let Some(mut background) = self.recorder.take() else {
            return Ok(());
        };
        let (recorder, encode) = background.join()?;
        let ms = |q: f64| {
            if encode.is_empty() {
                0.0
            } else {
                quantile(&encode, q) * 1e3
            }
        };
        let encode_ms = [ms(0.5), ms(0.99)];
        let (path, steps) = (background.path.clone(), background.steps);
        let keep = keep && steps > 0;
        // The success test where there is one (the simulator); a real take is judged by its
        // operator.
        let (t, success, values) = match &mut self.robot {
            Robot::Sim(d) => {
                let status = d.world().status();
                let mut values = vec![("success".to_owned(), f64::from(u8::from(status.success)))];
                values.extend(status.values.iter().cloned());
                (d.world().time(), status.success, values)
            }
            Robot::Ur(d, _) => (d.state().map(|s| s.t).unwrap_or(0.0), false, Vec::new()),
        };
        let stats = recorder.finish_with(t, values)?;
        let path = if keep {
            path
        } else {
            let aside = self.dir.join(DISCARDED_DIR);
            std::fs::create_dir_all(&aside).map_err(|source| TeleopError::Io {
                path: aside.clone(),
                source,
            })?;
            let to = aside.join(path.file_name().unwrap_or_default());
            std::fs::rename(&path, &to).map_err(|source| TeleopError::Io {
                path: path.clone(),
                source,
            })?;
            to
        };
        self.saved.push(SavedEpisode {
            path,
            kept: keep,
            steps,
            success,
            records: stats.written,
            max_queue_depth: stats.max_queue_depth.max(background.max_depth),
            encode_ms,
        });
        Ok(())
    }
}

impl Drop for SimTeleop {
    fn drop(&mut self) {
        // A take still under way when the rig goes (an error, the app closing) is finished —
        // complete, with its footer — and moved aside: nothing recorded is lost, and nothing
        // unfinished passes for a kept episode.
        if self.recorder.is_some()
            && let Err(e) = self.end_take(false)
        {
            tracing::error!("teleop: the take under way could not be finished: {e}");
        }
    }
}

/// The records of one period as a robot controller reports it: joint state (6 arm joints and
/// the gripper's driven joint), gripper, and the action sent; no tool pose.
pub fn driver_records(state: &DriverState, action: &Action, assets: &SimAssets) -> Vec<Record> {
    let finger = assets.gripper.angle_for_width(state.gripper_width);
    let mut positions = state.q.to_vec();
    positions.push(finger);
    let mut velocities = state.qd.to_vec();
    velocities.push(0.0);
    vec![
        Record::JointState {
            t: state.t,
            positions,
            velocities,
        },
        Record::Gripper {
            t: state.t,
            width: state.gripper_width,
            angle: finger,
        },
        Record::Action {
            t: state.t,
            joint_targets: action.joint_targets.to_vec(),
            gripper: action.gripper,
        },
    ]
}
