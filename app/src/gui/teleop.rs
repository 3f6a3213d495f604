//! The teleop panel: connect the simulated UR10e, drive it by keyboard through the safety layer
//! and record episodes with the same workflow as `p2pt record` (countdown, fixed or open length,
//! reset period, end early, re-record). The robot runs on its own control thread at the
//! simulator's rate; the UI sends the keys it holds every frame (when the window loses focus,
//! egui releases them), and when those messages stop (the UI froze) the safety layer's
//! watchdog stops the arm.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};
use std::time::{Duration, Instant};

use p2pt_engine::episode::{EpisodeMeta, Record};
use p2pt_engine::sim::collect::RecordOptions;
use p2pt_engine::sim::world::default_cameras;
use p2pt_engine::sim::{SimAssets, SimConfig, TaskKind, Thresholds};
use p2pt_engine::teleop::session::SavedEpisode;
use p2pt_engine::teleop::{
    Phase, SafetyConfig, SimTeleop, SimTeleopConfig, TeleopConfig, TeleopKey, Transition, TwistFrame, Workflow,
    WorkflowCommand, WorkflowConfig,
};

use super::Workstation;
use crate::playback::Playback;
use crate::scene3d::SceneBuilder;

/// What the UI sends the control thread.
enum ToControl {
    /// The motion keys held now (also the UI's heartbeat).
    Held(Vec<TeleopKey>),
    /// A one-shot key (gripper, frame, speed, e-stop, recording keys).
    Press(TeleopKey),
    /// Disconnect (the episode under way is kept).
    Stop,
}

/// The control thread's state, for the panel.
#[derive(Debug, Clone)]
pub struct TeleopStatus {
    /// The workflow's phase.
    pub phase: Phase,
    /// Speed scale.
    pub speed: f64,
    /// Twist frame.
    pub frame: TwistFrame,
    /// Gripper opening asked for (m).
    pub gripper: f64,
    /// E-stop engaged.
    pub estop: bool,
    /// What the safety layer did last: the limit that stopped or shaped the command.
    pub safety: String,
    /// Work of the last period (ms): input → IK → safety → command (→ render, record).
    pub work_ms: f64,
    /// Largest work of a period so far (ms).
    pub work_max_ms: f64,
    /// The control period (ms).
    pub period_ms: f64,
    /// Periods run, periods overrun, watchdog stops.
    pub periods: u64,
    /// Periods whose work overran the period.
    pub overruns: u64,
    /// Periods the watchdog stopped.
    pub watchdog: u64,
}

/// What the control thread sends the UI.
enum FromControl {
    /// A new scene (a new episode's task instance).
    Scene(Box<EpisodeMeta>),
    /// One control period's records.
    Step(Vec<Record>),
    /// The state, a few times a second.
    Status(Box<TeleopStatus>),
    /// An episode was written.
    Saved(SavedEpisode),
    /// The session ended (the line says why).
    Ended(String),
    /// An input device went away (its name).
    Lost(String),
}

/// The motion keys and the egui keys that hold them.
const HELD: [(egui::Key, TeleopKey); 13] = [
    (egui::Key::W, TeleopKey::XPlus),
    (egui::Key::S, TeleopKey::XMinus),
    (egui::Key::A, TeleopKey::YPlus),
    (egui::Key::D, TeleopKey::YMinus),
    (egui::Key::R, TeleopKey::ZPlus),
    (egui::Key::F, TeleopKey::ZMinus),
    (egui::Key::L, TeleopKey::RollPlus),
    (egui::Key::J, TeleopKey::RollMinus),
    (egui::Key::I, TeleopKey::PitchPlus),
    (egui::Key::K, TeleopKey::PitchMinus),
    (egui::Key::U, TeleopKey::YawPlus),
    (egui::Key::O, TeleopKey::YawMinus),
    (egui::Key::H, TeleopKey::Home),
];

/// One-shot keys.
const PRESSED: [(egui::Key, TeleopKey); 11] = [
    (egui::Key::Space, TeleopKey::Gripper),
    (egui::Key::T, TeleopKey::Frame),
    (egui::Key::Plus, TeleopKey::Faster),
    (egui::Key::Equals, TeleopKey::Faster),
    (egui::Key::Minus, TeleopKey::Slower),
    (egui::Key::X, TeleopKey::EStop),
    (egui::Key::Escape, TeleopKey::EStop),
    (egui::Key::Z, TeleopKey::Release),
    (egui::Key::N, TeleopKey::Next),
    (egui::Key::E, TeleopKey::EndEarly),
    (egui::Key::B, TeleopKey::ReRecord),
];

/// A teleop session on the simulator, driven from the panel.
pub struct LiveTeleop {
    /// What the 3D view shows (the robot as it moves).
    pub playback: Playback,
    /// Its scene builder.
    pub builder: SceneBuilder,
    /// The latest state.
    pub status: Option<TeleopStatus>,
    /// Episodes written.
    pub saved: Vec<SavedEpisode>,
    /// Why it ended, once it has.
    pub ended: Option<String>,
    /// Whether the keyboard drives the robot (the app's own shortcuts pause meanwhile).
    pub armed: bool,
    /// The recording folder.
    pub dir: PathBuf,
    /// The Home button is held down.
    pub home_held: bool,
    /// Input devices beside the keys (SpaceMouse, gamepad), and whether each is still there.
    pub devices: Vec<(String, bool)>,
    /// The on-screen pad the mouse drags (a twist the control thread polls).
    pub pad: p2pt_engine::teleop::input::SharedTwist,
    assets: Arc<SimAssets>,
    to: Sender<ToControl>,
    from: Receiver<FromControl>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// What [`LiveTeleop::poll`] found.
#[derive(Debug, Default, Clone, Copy)]
pub struct Polled {
    /// Anything arrived.
    pub any: bool,
    /// An episode was saved.
    pub saved: bool,
}

/// Settings of a session started from the panel.
#[derive(Debug, Clone)]
pub struct TeleopRun {
    /// The task.
    pub task: TaskKind,
    /// Seed of the first scene.
    pub seed: u64,
    /// Where episodes go.
    pub dir: PathBuf,
    /// The workflow.
    pub workflow: WorkflowConfig,
    /// Record the two camera views (640×480).
    pub cameras: bool,
    /// A SpaceMouse to drive with too (`hidraw` device or `auto`).
    pub spacemouse: Option<String>,
    /// Drive with the first gamepad too.
    pub gamepad: bool,
    /// A UR controller over RTDE instead of the simulator.
    pub ur: Option<p2pt_engine::teleop::ur::UrConfig>,
    /// The UR rig's cameras: (name, image folder or V4L2 settings file `*.json`).
    pub ur_cameras: Vec<(String, PathBuf)>,
}

impl LiveTeleop {
    /// Connects: builds the rig and starts its control thread.
    pub fn connect(ctx: &egui::Context, run: TeleopRun) -> Result<Self, String> {
        let assets = super::jobs::assets()?;
        let mut workflow = Workflow::new(run.workflow.clone()).map_err(|e| e.to_string())?;
        let config = SimTeleopConfig {
            task: run.task,
            seed: run.seed,
            sim: SimConfig {
                cameras: if run.cameras {
                    default_cameras(640, 480)
                } else {
                    Vec::new()
                },
                ..SimConfig::default()
            },
            thresholds: Thresholds::shipped().map_err(|e| e.to_string())?,
            safety: SafetyConfig::shipped().map_err(|e| e.to_string())?,
            teleop: TeleopConfig::default(),
            record: RecordOptions {
                images: if run.ur.is_some() {
                    !run.ur_cameras.is_empty()
                } else {
                    run.cameras
                },
                ..RecordOptions::default()
            },
            instruction: None,
        };
        let mut rig = match &run.ur {
            // The real robot's rig: what the controller reports, and the frames of its cameras.
            Some(ur) => {
                let mut cameras: Vec<Box<dyn p2pt_engine::teleop::camera::CameraSource>> = Vec::new();
                for (name, path) in &run.ur_cameras {
                    if path.extension().is_some_and(|e| e == "json") {
                        let camera =
                            p2pt_engine::teleop::v4l2::DeviceCamera::open(name, path).map_err(|e| e.to_string())?;
                        cameras.push(Box::new(camera));
                    } else {
                        let camera = p2pt_engine::teleop::camera::ImageFolderCamera::open(name, path)
                            .map_err(|e| e.to_string())?;
                        cameras.push(Box::new(camera));
                    }
                }
                let driver = p2pt_engine::teleop::ur::UrDriver::connect(ur.clone()).map_err(|e| e.to_string())?;
                SimTeleop::with_ur(assets.clone(), config, driver, cameras, &run.dir).map_err(|e| e.to_string())?
            }
            None => SimTeleop::new(assets.clone(), config, &run.dir).map_err(|e| e.to_string())?,
        };
        if let Some(spec) = &run.spacemouse {
            let mouse = p2pt_engine::teleop::input::open_spacemouse(spec).map_err(|e| e.to_string())?;
            rig.add_input(Box::new(mouse));
        }
        if run.gamepad {
            let pad = p2pt_engine::teleop::gamepad::Gamepad::open().map_err(|e| e.to_string())?;
            rig.add_input(Box::new(pad));
        }
        let devices = rig.input_names().into_iter().map(|n| (n, true)).collect();
        let pad = p2pt_engine::teleop::input::SharedTwist::new("on-screen pad");
        rig.add_input(Box::new(pad.clone()));
        let meta = rig.episode_meta();
        let playback = Playback::live(&format!("teleop {}", run.task.name()), meta);
        let builder = SceneBuilder::new(assets.clone(), &playback);
        let (to, to_rx) = channel();
        let (from_tx, from) = channel();
        let ctx = ctx.clone();
        let thread = std::thread::spawn(move || {
            let line = match control_loop(&mut rig, &mut workflow, &to_rx, &from_tx, &ctx) {
                Ok(line) => line,
                Err(e) => format!("teleop stopped: {e}"),
            };
            // The rig finishes a take still under way as it goes (moved to discarded/).
            drop(rig);
            let _ = from_tx.send(FromControl::Ended(line));
            ctx.request_repaint();
        });
        Ok(Self {
            playback,
            builder,
            status: None,
            saved: Vec::new(),
            ended: None,
            armed: true,
            dir: run.dir,
            home_held: false,
            devices,
            pad,
            assets,
            to,
            from,
            thread: Some(thread),
        })
    }

    /// Takes what the control thread sent.
    pub fn poll(&mut self) -> Polled {
        let mut polled = Polled::default();
        loop {
            match self.from.try_recv() {
                Ok(message) => {
                    polled.any = true;
                    match message {
                        FromControl::Scene(meta) => {
                            self.playback = Playback::live(&format!("teleop {}", meta.task), *meta);
                            self.builder = SceneBuilder::new(self.assets.clone(), &self.playback);
                        }
                        FromControl::Step(records) => {
                            for r in records {
                                self.playback.add(r);
                            }
                        }
                        FromControl::Status(status) => self.status = Some(*status),
                        FromControl::Saved(saved) => {
                            self.saved.push(saved);
                            polled.saved = true;
                        }
                        FromControl::Ended(line) => {
                            self.ended = Some(line);
                            self.armed = false;
                        }
                        FromControl::Lost(name) => {
                            for (device, alive) in &mut self.devices {
                                if *device == name {
                                    *alive = false;
                                }
                            }
                        }
                    }
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    if self.ended.is_none() {
                        self.ended = Some("the teleop thread stopped".into());
                        polled.any = true;
                    }
                    break;
                }
            }
        }
        polled
    }

    /// Sends the keys the UI holds (every frame: it is also the heartbeat) and the one-shot
    /// keys pressed this frame.
    pub fn keys(&self, ctx: &egui::Context) {
        let (mut held, pressed) = ctx.input(|i| {
            let held: Vec<TeleopKey> = HELD.iter().filter(|(k, _)| i.key_down(*k)).map(|(_, t)| *t).collect();
            // New presses only: a held key's auto-repeat must not toggle again.
            let pressed: Vec<TeleopKey> = i
                .events
                .iter()
                .filter_map(|e| match e {
                    egui::Event::Key {
                        key,
                        pressed: true,
                        repeat: false,
                        ..
                    } => PRESSED.iter().find(|(k, _)| k == key).map(|(_, t)| *t),
                    _ => None,
                })
                .collect();
            (held, pressed)
        });
        if self.home_held {
            held.push(TeleopKey::Home);
        }
        let _ = self.to.send(ToControl::Held(held));
        for key in pressed {
            let _ = self.to.send(ToControl::Press(key));
        }
    }

    /// Presses a key from a button.
    pub fn press(&self, key: TeleopKey) {
        let _ = self.to.send(ToControl::Press(key));
    }

    /// Sends the UI's heartbeat without keys (the panel is shown but the keyboard is not armed).
    pub fn heartbeat(&self) {
        let held = if self.home_held {
            vec![TeleopKey::Home]
        } else {
            Vec::new()
        };
        let _ = self.to.send(ToControl::Held(held));
    }

    /// Disconnects (the episode under way is kept).
    pub fn stop(&self) {
        let _ = self.to.send(ToControl::Stop);
    }
}

impl Drop for LiveTeleop {
    fn drop(&mut self) {
        // The control thread ends the take under way and closes its file before the app goes.
        self.stop();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The mouse pad: dragging from its centre moves the TCP in x (up) and y (left), the wheel
/// over it in z; let go, it rests. Set every frame, so a window that stops drawing stops it.
fn pad_ui(ui: &mut egui::Ui, pad: &p2pt_engine::teleop::input::SharedTwist) {
    let mut twist = [0.0; 6];
    ui.horizontal(|ui| {
        let side = 96.0;
        let (rect, response) = ui.allocate_exact_size(egui::vec2(side, side), egui::Sense::drag());
        let painter = ui.painter_at(rect);
        let stroke = ui.visuals().widgets.inactive.fg_stroke;
        painter.rect_stroke(rect, 6.0, stroke, egui::StrokeKind::Inside);
        painter.line_segment([rect.center_top(), rect.center_bottom()], stroke);
        painter.line_segment([rect.left_center(), rect.right_center()], stroke);
        if response.dragged()
            && let Some(p) = response.interact_pointer_pos()
        {
            let d = (p - rect.center()) / (0.5 * side);
            twist[0] = f64::from(-d.y);
            twist[1] = f64::from(-d.x);
            painter.circle_filled(p, 6.0, ui.visuals().selection.bg_fill);
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            twist[2] = f64::from(scroll / 20.0);
        }
        ui.label("mouse pad: drag for x/y\n(up = +x, left = +y),\nwheel over it for z");
    });
    pad.set(twist);
}

/// The control thread: one period after another in real time until the workflow is done or
/// the UI disconnects.
fn control_loop(
    rig: &mut SimTeleop,
    workflow: &mut Workflow,
    to: &Receiver<ToControl>,
    from: &Sender<FromControl>,
    ctx: &egui::Context,
) -> Result<String, String> {
    let period = rig.period();
    let start = Instant::now();
    let mut last_heard = 0.0;
    let mut work_max: f64 = 0.0;
    let mut overruns = 0;
    let mut anchor = start;
    let mut behind = 0u64;
    for k in 0u64.. {
        let due = anchor + Duration::from_secs_f64((k - behind) as f64 * period);
        match due.checked_duration_since(Instant::now()) {
            Some(wait) => std::thread::sleep(wait),
            // More than a period late (a stall): carry on from now, no burst of missed periods.
            None if Instant::now() > due + Duration::from_secs_f64(period) => {
                anchor = Instant::now();
                behind = k;
            }
            None => {}
        }
        let tick = Instant::now();
        let now = start.elapsed().as_secs_f64();
        let mut commands = Vec::new();
        let mut heard = false;
        loop {
            match to.try_recv() {
                Ok(ToControl::Held(keys)) => {
                    heard = true;
                    for (_, key) in HELD {
                        rig.keys.set(key, keys.contains(&key));
                    }
                }
                Ok(ToControl::Press(key)) => {
                    heard = true;
                    commands.extend(rig.press(key, now));
                }
                Ok(ToControl::Stop) | Err(TryRecvError::Disconnected) => {
                    commands.push(WorkflowCommand::Quit);
                    break;
                }
                Err(TryRecvError::Empty) => break,
            }
        }
        // SpaceMouse, gamepad, the mouse pad: a device whose input is current keeps the input
        // alive; the pad goes stale when the window stops drawing, and the watchdog trips.
        let poll = rig.poll_inputs(now);
        commands.extend(poll.commands);
        for name in poll.lost {
            let _ = from.send(FromControl::Lost(name));
        }
        heard |= poll.current > 0;
        if heard {
            last_heard = now;
        }
        let alive = heard || now - last_heard < period;
        for transition in workflow.step(period, &commands) {
            rig.apply(transition).map_err(|e| e.to_string())?;
            match transition {
                Transition::Prepare(_) => {
                    let _ = from.send(FromControl::Scene(Box::new(rig.episode_meta())));
                }
                Transition::End { .. } => {
                    if let Some(saved) = rig.saved().last() {
                        let _ = from.send(FromControl::Saved(saved.clone()));
                    }
                }
                _ => {}
            }
        }
        if workflow.phase() == Phase::Done {
            let kept = rig.saved().iter().filter(|s| s.kept).count();
            return Ok(format!("teleop ended: {kept} episodes kept"));
        }
        let report = rig.tick(now, alive).map_err(|e| e.to_string())?;
        let work = tick.elapsed().as_secs_f64();
        work_max = work_max.max(work);
        if work > period {
            overruns += 1;
        }
        if from.send(FromControl::Step(report.records.clone())).is_err() {
            // The app went: end the session as a quit would (the take under way is kept).
            for transition in workflow.step(0.0, &[WorkflowCommand::Quit]) {
                rig.apply(transition).map_err(|e| e.to_string())?;
            }
            return Ok("the app closed".into());
        }
        if k % 3 == 0 {
            let counters = rig.safety().counters();
            let safety = report
                .verdict
                .stopped
                .as_ref()
                .map(|l| format!("stopped: {l}"))
                .or_else(|| report.verdict.limited.first().map(|l| format!("limited: {l}")))
                .unwrap_or_else(|| "ok".into());
            let status = TeleopStatus {
                phase: workflow.phase(),
                speed: rig.controller().config.speed_scale,
                frame: rig.keys.frame,
                gripper: rig.controller().gripper(),
                estop: rig.safety().estopped(),
                safety,
                work_ms: work * 1e3,
                work_max_ms: work_max * 1e3,
                period_ms: period * 1e3,
                periods: counters.periods,
                overruns,
                watchdog: counters.watchdog,
            };
            let _ = from.send(FromControl::Status(Box::new(status)));
        }
        ctx.request_repaint();
    }
    Ok(String::new())
}

impl Workstation {
    /// Routes the keyboard to the robot while teleop is armed; returns whether it did (the
    /// app's own shortcuts then pause).
    pub(super) fn teleop_input(&mut self, ctx: &egui::Context) -> bool {
        let Some(t) = &self.teleop else { return false };
        if t.ended.is_some() {
            return false;
        }
        if t.armed && !ctx.egui_wants_keyboard_input() {
            t.keys(ctx);
            true
        } else {
            t.heartbeat();
            false
        }
    }

    /// Takes what the teleop thread sent; refreshes the dataset browser when an episode was saved.
    pub(super) fn poll_teleop(&mut self, ctx: &egui::Context) {
        let Some(t) = &mut self.teleop else { return };
        let polled = t.poll();
        if polled.any {
            self.time = t.playback.duration;
        }
        let dir = t.dir.clone();
        let ended = t.ended.clone();
        if polled.saved {
            // The dataset browser lists what was recorded.
            self.open(ctx, &dir);
        }
        if polled.any
            && let Some(line) = ended
        {
            self.say(line, false);
        }
    }

    /// The teleop panel.
    pub(super) fn teleop_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Teleop");
        let tasks = TaskKind::ALL;
        if self.teleop.as_ref().is_none_or(|t| t.ended.is_some()) {
            ui.horizontal(|ui| {
                ui.label("task");
                let task = tasks[self.teleop_task.min(tasks.len() - 1)];
                egui::ComboBox::from_id_salt("teleop task")
                    .selected_text(task.name())
                    .show_ui(ui, |ui| {
                        for (i, t) in tasks.iter().enumerate() {
                            ui.selectable_value(&mut self.teleop_task, i, t.name());
                        }
                    });
                ui.label("episodes");
                ui.add(egui::DragValue::new(&mut self.settings.teleop_episodes).range(1..=1000));
            });
            ui.horizontal(|ui| {
                ui.label("length s (0 = open)");
                ui.add(egui::DragValue::new(&mut self.settings.teleop_episode_s).range(0.0..=600.0));
                ui.label("countdown");
                ui.add(egui::DragValue::new(&mut self.settings.teleop_countdown_s).range(0.0..=30.0));
                ui.label("reset");
                ui.add(egui::DragValue::new(&mut self.settings.teleop_reset_s).range(0.0..=120.0));
            });
            ui.horizontal(|ui| {
                ui.label("into");
                ui.text_edit_singleline(&mut self.settings.teleop_dir);
            });
            ui.checkbox(&mut self.settings.teleop_cameras, "record both camera views (640×480)");
            ui.horizontal(|ui| {
                ui.label("SpaceMouse")
                    .on_hover_text("its hidraw device (/dev/hidrawN) or auto; empty for none");
                ui.text_edit_singleline(&mut self.settings.teleop_spacemouse);
                ui.checkbox(&mut self.settings.teleop_gamepad, "gamepad");
            });
            ui.horizontal(|ui| {
                ui.radio_value(&mut self.settings.teleop_ur, false, "simulated UR10e");
                ui.radio_value(&mut self.settings.teleop_ur, true, "UR10e over RTDE at");
                ui.add_enabled(
                    self.settings.teleop_ur,
                    egui::TextEdit::singleline(&mut self.settings.teleop_ur_host).desired_width(110.0),
                );
            });
            if self.settings.teleop_ur {
                ui.horizontal(|ui| {
                    let ports = &mut self.settings.teleop_ur_ports;
                    for (label, port) in ["RTDE", "dashboard", "secondary", "gripper (0: none)"]
                        .into_iter()
                        .zip(ports.iter_mut())
                    {
                        ui.label(label);
                        ui.add(egui::DragValue::new(port));
                    }
                });
                ui.horizontal(|ui| {
                    ui.label("cameras").on_hover_text(
                        "comma-separated NAME=DIR (an image folder) or NAME=FILE.json (a V4L2 device's settings)",
                    );
                    ui.text_edit_singleline(&mut self.settings.teleop_ur_cameras);
                });
            }
            let label = if self.settings.teleop_ur {
                "Connect the UR10e"
            } else {
                "Connect the simulated UR10e"
            };
            if ui.button(label).clicked() {
                let ctx = ui.ctx().clone();
                self.connect_teleop(&ctx);
            }
            return;
        }
        let Some(t) = &mut self.teleop else { return };
        for (device, alive) in &t.devices {
            if *alive {
                ui.label(format!("input: {device}"));
            } else {
                ui.colored_label(egui::Color32::from_rgb(220, 80, 60), format!("input lost: {device}"));
            }
        }
        pad_ui(ui, &t.pad);
        ui.checkbox(&mut t.armed, "keyboard drives the robot")
            .on_hover_text("W/S A/D R/F move, I/K J/L U/O turn, Space grips, H home, T frame, +/- speed, X or Esc e-stop, Z releases it; N start, E end early, B re-record");
        if let Some(s) = &t.status {
            let phase = match s.phase {
                Phase::Countdown { episode, remaining } => format!("episode {} in {remaining:.1} s", episode + 1),
                Phase::Recording { episode, elapsed } => format!("REC episode {} — {elapsed:.1} s", episode + 1),
                Phase::Reset { remaining } => format!("reset, {remaining:.1} s"),
                Phase::Done => "done".into(),
            };
            egui::Grid::new("teleop status").num_columns(2).show(ui, |ui| {
                let rows = [
                    ("phase", phase),
                    ("speed", format!("{:.0}% ({:?} frame)", s.speed * 100.0, s.frame)),
                    ("gripper", format!("{:.0} mm", s.gripper * 1e3)),
                    ("e-stop", if s.estop { "ENGAGED".into() } else { "released".into() }),
                    ("safety", s.safety.clone()),
                    (
                        "latency",
                        format!(
                            "{:.1} ms (max {:.1}) of {:.1} ms",
                            s.work_ms, s.work_max_ms, s.period_ms
                        ),
                    ),
                    (
                        "periods",
                        format!("{} ({} overran, {} watchdog stops)", s.periods, s.overruns, s.watchdog),
                    ),
                ];
                for (k, v) in rows {
                    ui.label(k);
                    if k == "e-stop" && s.estop {
                        ui.colored_label(egui::Color32::RED, v);
                    } else {
                        ui.label(v);
                    }
                    ui.end_row();
                }
            });
        } else {
            ui.label("connecting …");
        }
        ui.horizontal(|ui| {
            let buttons = [
                ("Start now", TeleopKey::Next),
                ("End early", TeleopKey::EndEarly),
                ("Re-record", TeleopKey::ReRecord),
            ];
            for (label, key) in buttons {
                if ui.button(label).clicked() {
                    t.press(key);
                }
            }
        });
        ui.horizontal(|ui| {
            let home = ui.button("Home (hold)");
            t.home_held = home.is_pointer_button_down_on();
            if ui.button("Slower").clicked() {
                t.press(TeleopKey::Slower);
            }
            if ui.button("Faster").clicked() {
                t.press(TeleopKey::Faster);
            }
            let estop = egui::Button::new(egui::RichText::new("E-STOP").color(egui::Color32::WHITE))
                .fill(egui::Color32::from_rgb(180, 20, 20));
            if ui.add(estop).clicked() {
                t.press(TeleopKey::EStop);
            }
            if t.status.as_ref().is_some_and(|s| s.estop) && ui.button("Release").clicked() {
                t.press(TeleopKey::Release);
            }
        });
        for s in &t.saved {
            ui.label(format!(
                "{} {} — {} steps{}",
                if s.kept { "saved" } else { "discarded" },
                s.path.file_name().unwrap_or_default().to_string_lossy(),
                s.steps,
                if s.success { ", success" } else { "" }
            ));
        }
        if ui.button("Disconnect").clicked() {
            t.stop();
        }
    }

    /// Connects the teleop panel with its settings.
    pub(super) fn connect_teleop(&mut self, ctx: &egui::Context) {
        let tasks = TaskKind::ALL;
        let mut ur_cameras = Vec::new();
        if self.settings.teleop_ur {
            for spec in self
                .settings
                .teleop_ur_cameras
                .split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
            {
                match p2pt_engine::teleop::camera::named_path(spec) {
                    Some((name, path)) => {
                        ur_cameras.push((name.trim().to_owned(), PathBuf::from(path.to_string_lossy().trim())))
                    }
                    None => {
                        self.say(
                            format!("teleop: camera '{spec}': expected NAME=DIR or NAME=FILE.json"),
                            true,
                        );
                        return;
                    }
                }
            }
        }
        let run = TeleopRun {
            task: tasks[self.teleop_task.min(tasks.len() - 1)],
            seed: 0,
            dir: PathBuf::from(&self.settings.teleop_dir),
            workflow: WorkflowConfig {
                episodes: self.settings.teleop_episodes.max(1),
                episode_s: (self.settings.teleop_episode_s > 0.0).then_some(self.settings.teleop_episode_s),
                countdown_s: self.settings.teleop_countdown_s,
                reset_s: self.settings.teleop_reset_s,
            },
            cameras: self.settings.teleop_cameras,
            spacemouse: Some(self.settings.teleop_spacemouse.trim().to_owned()).filter(|s| !s.is_empty()),
            gamepad: self.settings.teleop_gamepad,
            ur: self.settings.teleop_ur.then(|| {
                let [rtde, dashboard, secondary, gripper] = self.settings.teleop_ur_ports;
                p2pt_engine::teleop::ur::UrConfig {
                    host: self.settings.teleop_ur_host.trim().to_owned(),
                    rtde_port: rtde,
                    dashboard_port: dashboard,
                    secondary_port: secondary,
                    gripper_port: (gripper != 0).then_some(gripper),
                    ..p2pt_engine::teleop::ur::UrConfig::default()
                }
            }),
            ur_cameras,
        };
        match LiveTeleop::connect(ctx, run) {
            Ok(t) => {
                self.teleop = Some(t);
                self.textures = super::panels::Textures::default();
                self.playing = false;
                self.time = 0.0;
            }
            Err(e) => self.say(format!("teleop: {e}"), true),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

    use super::super::{AppArgs, Settings, Workstation};
    use std::sync::Arc;

    fn key(key: egui::Key, pressed: bool) -> egui::Event {
        egui::Event::Key {
            key,
            physical_key: None,
            pressed,
            repeat: false,
            modifiers: egui::Modifiers::default(),
        }
    }

    /// The panel drives the simulated robot by keyboard (egui key events, as the window
    /// delivers them) and the recorded episode appears in the dataset browser.
    #[test]
    fn keyboard_teleop_records_an_episode_the_browser_lists() {
        let dir = tempfile::tempdir().unwrap();
        drive_and_record(dir.path(), |s| s);
    }

    /// The same through the panel's UR path: RTDE to the controller emulator (`p2pt ursim`'s
    /// engine), which the keys drive through the safety layer.
    #[test]
    fn the_panel_drives_a_ur_controller_over_rtde() {
        let sim = p2pt_engine::teleop::ursim::Ursim::start(
            super::super::jobs::assets().unwrap(),
            &p2pt_engine::teleop::ursim::UrsimConfig::ephemeral(),
        )
        .unwrap();
        let p = sim.ports();
        let dir = tempfile::tempdir().unwrap();
        // A camera played from an image folder.
        let pictures = dir.path().join("front");
        std::fs::create_dir_all(&pictures).unwrap();
        for k in 0..2u8 {
            image::RgbImage::from_pixel(32, 24, image::Rgb([90 * k, 100, 200]))
                .save(pictures.join(format!("{k:04}.png")))
                .unwrap();
        }
        std::fs::write(
            pictures.join("intrinsics.json"),
            r#"{"fx": 30, "fy": 30, "cx": 16, "cy": 12}"#,
        )
        .unwrap();
        let saved = drive_and_record(dir.path(), |s| Settings {
            teleop_ur: true,
            teleop_ur_host: "127.0.0.1".into(),
            teleop_ur_ports: [p.rtde, p.dashboard, p.secondary, p.gripper],
            teleop_ur_cameras: format!("front={}", pictures.display()),
            ..s
        });
        let reader = p2pt_engine::episode::EpisodeReader::open(&saved).unwrap();
        assert!(
            reader.records_on("/camera/front/image").count() >= 40,
            "the camera's pictures are in the episode"
        );
    }

    /// Connects the panel with `settings` at start-up, holds R (up) through one 1.5 s take and
    /// checks the take: listed by the browser, the TCP rose.
    fn drive_and_record(dir: &std::path::Path, settings: impl FnOnce(Settings) -> Settings) -> std::path::PathBuf {
        let out = dir.join("teleop");
        let ctx = egui::Context::default();
        let settings = settings(Settings {
            teleop_dir: out.display().to_string(),
            teleop_episodes: 1,
            teleop_episode_s: 1.5,
            teleop_countdown_s: 30.0,
            teleop_reset_s: 0.0,
            teleop_cameras: false,
            ..Settings::default()
        });
        let args = AppArgs {
            open: Vec::new(),
            play: false,
            frames: None,
            screenshot: None,
            size: "1600x900".into(),
            collect: None,
            teleop: Some("hammer".into()),
            watch: None,
            watch_task: "hammer".into(),
        };
        let mut app = Workstation::with_settings(&ctx, settings, false, args, Arc::default());
        assert!(app.teleop.is_some(), "--teleop connects the panel");
        let frame = |app: &mut Workstation, events: Vec<egui::Event>| {
            let input = egui::RawInput {
                screen_rect: Some(egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(1600.0, 900.0))),
                events,
                ..Default::default()
            };
            let mut output = ctx.run_ui(input, |ui| app.frame_ui(ui));
            output.textures_delta.clear();
            std::thread::sleep(std::time::Duration::from_millis(15));
        };
        // N skips the 30 s countdown; R (up) is held for the whole take.
        frame(
            &mut app,
            vec![
                key(egui::Key::N, true),
                key(egui::Key::N, false),
                key(egui::Key::R, true),
            ],
        );
        let started = std::time::Instant::now();
        while app.dataset.is_none() && started.elapsed().as_secs() < 60 {
            frame(&mut app, Vec::new());
        }
        frame(&mut app, vec![key(egui::Key::R, false)]);
        let t = app.teleop.as_ref().unwrap();
        assert_eq!(t.saved.len(), 1, "{:?}", t.ended);
        let saved = &t.saved[0];
        assert!(saved.kept && saved.steps >= 40, "{saved:?}");
        let status = t.status.as_ref().expect("status arrived");
        assert!(status.periods > 40);
        let listed: Vec<&str> = app
            .dataset
            .as_ref()
            .unwrap()
            .dataset
            .entries
            .iter()
            .map(|e| e.file.as_str())
            .collect();
        assert_eq!(listed, ["hammer_000000.mcap"]);
        // The arm went up while R was held.
        let reader = p2pt_engine::episode::EpisodeReader::open(&saved.path).unwrap();
        let joints: Vec<Vec<f64>> = reader
            .records()
            .filter_map(|r| match r.unwrap() {
                p2pt_engine::episode::Record::JointState { positions, .. } => Some(positions),
                _ => None,
            })
            .collect();
        let ik = super::super::jobs::assets().unwrap().ik;
        let z = |q: &Vec<f64>| ik.forward_kinematics(&std::array::from_fn(|i| q[i])).translation().z;
        let rise = z(joints.last().unwrap()) - z(&joints[0]);
        assert!(rise > 0.02, "the TCP rose {rise} m");
        saved.path.clone()
    }
}
