//! `p2pt record`: teleoperate the robot from the terminal and record demonstrations.
//!
//! Keys come from the terminal in raw mode (a reader thread that also sends a heartbeat, so a
//! stalled reader trips the safety layer's watchdog), or from a script (`--keys FILE`, lines
//! `<seconds> <key>`), which runs as fast as it can unless `--realtime`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::anyhow;
use clap::Args;
use serde::Serialize;

use p2pt_engine::sim::SimConfig;
use p2pt_engine::sim::collect::RecordOptions;
use p2pt_engine::sim::eval::quantile;
use p2pt_engine::sim::world::default_cameras;
use p2pt_engine::teleop::session::SavedEpisode;
use p2pt_engine::teleop::{
    Phase, SafetyConfig, SimTeleop, SimTeleopConfig, TeleopConfig, TeleopError, TeleopKey, Workflow, WorkflowConfig,
};

use super::output::{Failure, bad_input, other, print_json};
use super::sim::{parse_size, sim_error, thresholds};

/// Arguments of `record`.
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// The robot: `sim` (the simulated UR10e + 2F-140) or `ur` (a UR10e over RTDE at
    /// `--host`, or `p2pt ursim`; its episodes hold what the controller reports and the frames
    /// of its `--camera-folder` cameras).
    #[arg(long, default_value = "sim")]
    pub driver: String,
    /// Task: hammer, cup, brush, screwdriver, knife or spoon.
    #[arg(long)]
    pub task: String,
    /// With `--driver ur`: where the controller is.
    #[command(flatten)]
    pub endpoint: super::ursim::UrEndpoint,
    /// With `--driver ur`: a camera played from an image folder, `NAME=DIR` (PNG/JPEG sorted by
    /// name, `intrinsics.json` with fx, fy, cx, cy and optionally world_from_camera; depth PNGs
    /// in mm under `depth/`); repeat for several cameras.
    #[arg(long = "camera-folder", value_name = "NAME=DIR")]
    pub camera_folders: Vec<String>,
    /// With `--driver ur`: a live V4L2 camera (UVC webcam, a RealSense node) described by a
    /// settings file (device, size, rate, intrinsics, pose: docs/teleop.md); repeatable.
    #[arg(long = "camera-device", value_name = "NAME=FILE.json")]
    pub camera_devices: Vec<String>,
    /// Episodes to keep.
    #[arg(long, default_value_t = 1)]
    pub episodes: usize,
    /// Length of an episode (s); 0: open, end it with `e`.
    #[arg(long, default_value_t = 30.0)]
    pub episode_s: f64,
    /// Countdown before each episode (s); `n` skips it.
    #[arg(long, default_value_t = 3.0)]
    pub countdown_s: f64,
    /// Reset period after each episode (s); `n` ends it.
    #[arg(long, default_value_t = 5.0)]
    pub reset_s: f64,
    /// Output folder (episodes are numbered on from what is there).
    #[arg(short, long, default_value = "recordings/teleop")]
    pub out: PathBuf,
    /// Seed of the first episode's scene (episode k: seed + k).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Camera resolution WIDTHxHEIGHT (two D435 views).
    #[arg(long, default_value = "640x480")]
    pub size: String,
    /// Do not render or store camera views.
    #[arg(long)]
    pub no_images: bool,
    /// The instruction stored with each episode (default: the task's).
    #[arg(long)]
    pub instruction: Option<String>,
    /// Safety settings (default: assets/configs/safety.toml).
    #[arg(long)]
    pub safety: Option<PathBuf>,
    /// Speed scaling at the start (0.05–1; `+`/`-` change it).
    #[arg(long, default_value_t = 0.5)]
    pub speed: f64,
    /// Keys from a file instead of the terminal: one `<seconds> <key>` per line, the key a
    /// character (`w`, `space`) or a name (`x_plus`, `gripper`, `end_early`); `#` comments. The
    /// session stops 5 s after the last key.
    #[arg(long)]
    pub keys: Option<PathBuf>,
    /// With `--keys`: pace the control loop in real time (default: as fast as it runs).
    #[arg(long)]
    pub realtime: bool,
    /// Also drive with a 3Dconnexion SpaceMouse: its `hidraw` device (e.g. /dev/hidraw3), or
    /// `auto` for the first one plugged in. Left button: gripper; right button: home (held).
    #[arg(long, value_name = "DEVICE|auto")]
    pub spacemouse: Option<String>,
    /// Also drive with the first gamepad connected (layout in docs/teleop.md).
    #[arg(long)]
    pub gamepad: bool,
    /// Watch the episodes live in Rerun: a viewer's address (`host:port`, as `rerun` prints
    /// it, or a `rerun+http://` URL) or an `.rrd` file to write as they are recorded. One
    /// recording per episode: the robot, the tool and the plots (camera images stay in the
    /// episode files).
    #[arg(long, value_name = "ADDR|FILE.rrd")]
    pub rerun: Option<String>,
    /// Success thresholds (default: assets/configs/tasks.toml).
    #[arg(long)]
    pub thresholds: Option<PathBuf>,
    /// Print JSON at the end.
    #[arg(long)]
    pub json: bool,
}

/// What a session did.
#[derive(Debug, Serialize)]
pub struct RecordReport {
    /// Episodes written, kept and discarded.
    pub episodes: Vec<SavedEpisode>,
    /// Control periods run.
    pub periods: u64,
    /// Periods whose work (input, IK, safety, render, record) overran the period.
    pub overruns: u64,
    /// Periods whose request a safety limit shaped (clamped, scaled).
    pub limited: u64,
    /// Refused.
    pub stopped: u64,
    /// Times the watchdog stopped the arm.
    pub watchdog: u64,
    /// Work per period, p50 / p99 (ms).
    pub work_ms: [f64; 2],
    /// The control period (ms).
    pub period_ms: f64,
}

/// A scripted session stops this long after its last key (s).
const SCRIPT_GRACE_S: f64 = 5.0;

fn teleop_failure(e: TeleopError) -> Failure {
    match e {
        TeleopError::Config { .. } => bad_input(e),
        TeleopError::Sim(s) => sim_error(s),
        other_error => other(other_error),
    }
}

/// One scripted key press.
#[derive(Debug, Clone, Copy)]
struct ScriptedKey {
    at: f64,
    key: TeleopKey,
}

fn parse_key(word: &str) -> Option<TeleopKey> {
    match word {
        "space" => return Some(TeleopKey::Gripper),
        "plus" => return Some(TeleopKey::Faster),
        "minus" => return Some(TeleopKey::Slower),
        _ => {}
    }
    let mut chars = word.chars();
    if let (Some(c), None) = (chars.next(), chars.next()) {
        return TeleopKey::from_char(c);
    }
    serde_json::from_value(serde_json::Value::String(word.to_owned())).ok()
}

fn read_script(path: &Path) -> Result<Vec<ScriptedKey>, Failure> {
    let text = std::fs::read_to_string(path).map_err(|e| bad_input(anyhow!("--keys {}: {e}", path.display())))?;
    let mut keys = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let where_ = || format!("{} line {}", path.display(), n + 1);
        let (at, word) = line
            .split_once(char::is_whitespace)
            .ok_or_else(|| bad_input(anyhow!("{}: expected '<seconds> <key>', got '{line}'", where_())))?;
        let at: f64 = at
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| bad_input(anyhow!("{}: '{at}' is not a time in seconds", where_())))?;
        let word = word.trim();
        let key = parse_key(word).ok_or_else(|| {
            let names: Vec<String> = TeleopKey::ALL.iter().map(|k| format!("{:?}", k.char())).collect();
            bad_input(anyhow!(
                "{}: unknown key '{word}' (keys: {})",
                where_(),
                names.join(" ")
            ))
        })?;
        keys.push(ScriptedKey { at, key });
    }
    keys.sort_by(|a, b| a.at.total_cmp(&b.at));
    Ok(keys)
}

/// Messages of the terminal reader thread.
enum TerminalInput {
    /// A press (or auto-repeat).
    Key(char),
    /// A release (terminals with the keyboard enhancement protocol only).
    Up(char),
    Heartbeat,
}

/// Raw mode while alive (and key releases where the terminal reports them); restored on drop,
/// also on errors.
struct RawMode {
    enhanced: bool,
}

impl RawMode {
    fn enable() -> Result<Self, Failure> {
        use crossterm::event::{KeyboardEnhancementFlags, PushKeyboardEnhancementFlags};
        crossterm::terminal::enable_raw_mode().map_err(|e| other(anyhow!("terminal raw mode: {e}")))?;
        let enhanced = crossterm::terminal::supports_keyboard_enhancement().unwrap_or(false)
            && crossterm::execute!(
                std::io::stderr(),
                PushKeyboardEnhancementFlags(KeyboardEnhancementFlags::REPORT_EVENT_TYPES)
            )
            .is_ok();
        Ok(Self { enhanced })
    }
}

impl Drop for RawMode {
    fn drop(&mut self) {
        if self.enhanced {
            let _ = crossterm::execute!(std::io::stderr(), crossterm::event::PopKeyboardEnhancementFlags);
        }
        let _ = crossterm::terminal::disable_raw_mode();
    }
}

fn spawn_terminal_reader() -> mpsc::Receiver<TerminalInput> {
    use crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        loop {
            let message = match event::poll(Duration::from_millis(20)) {
                Ok(true) => match event::read() {
                    Ok(Event::Key(k)) if k.kind == KeyEventKind::Release => match k.code {
                        KeyCode::Char(c) => TerminalInput::Up(c),
                        _ => TerminalInput::Heartbeat,
                    },
                    Ok(Event::Key(k)) => match k.code {
                        KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => TerminalInput::Key('q'),
                        KeyCode::Char(c) => TerminalInput::Key(c),
                        KeyCode::Esc => TerminalInput::Key('x'),
                        _ => TerminalInput::Heartbeat,
                    },
                    Ok(_) => TerminalInput::Heartbeat,
                    Err(_) => return,
                },
                Ok(false) => TerminalInput::Heartbeat,
                Err(_) => return,
            };
            if tx.send(message).is_err() {
                return;
            }
        }
    });
    rx
}

fn print_help() {
    let mut out = std::io::stderr();
    let _ = write!(out, "keys:\r\n");
    for key in TeleopKey::ALL {
        let c = match key.char() {
            ' ' => "space".to_owned(),
            c => c.to_string(),
        };
        let _ = write!(out, "  {c:>5}  {}\r\n", key.help());
    }
}

/// The `q`-quantile of `seconds` (0 when there are none), by [`quantile`].
fn percentile(seconds: &[f64], q: f64) -> f64 {
    if seconds.is_empty() { 0.0 } else { quantile(seconds, q) }
}

/// Runs `record`.
pub fn run(args: RecordArgs, quiet: bool) -> Result<(), Failure> {
    if args.driver != "sim" && args.driver != "ur" {
        return Err(bad_input(anyhow!("--driver '{}': 'sim' or 'ur'", args.driver)));
    }
    let task = args.task.parse().map_err(sim_error)?;
    let (width, height) = parse_size(&args.size)?;
    if !(args.episode_s.is_finite() && args.episode_s >= 0.0) {
        return Err(bad_input(anyhow!(
            "--episode-s {}: must be ≥ 0 (0: open length)",
            args.episode_s
        )));
    }
    if !(args.speed.is_finite() && args.speed > 0.0 && args.speed <= 1.0) {
        return Err(bad_input(anyhow!("--speed {}: must be in (0, 1]", args.speed)));
    }
    let safety = match &args.safety {
        Some(p) => SafetyConfig::from_file(p).map_err(bad_input)?,
        None => SafetyConfig::shipped().map_err(teleop_failure)?,
    };
    let workflow_config = WorkflowConfig {
        episodes: args.episodes,
        episode_s: (args.episode_s > 0.0).then_some(args.episode_s),
        countdown_s: args.countdown_s,
        reset_s: args.reset_s,
    };
    let mut workflow = Workflow::new(workflow_config).map_err(teleop_failure)?;
    let script = args.keys.as_deref().map(read_script).transpose()?;
    let interactive = script.is_none();
    if interactive && !std::io::IsTerminal::is_terminal(&std::io::stdin()) {
        return Err(bad_input(anyhow!(
            "record needs a terminal for its keys, or --keys FILE with scripted keys"
        )));
    }
    let assets = p2pt_engine::sim::SimAssets::load().map_err(sim_error)?;
    let config = SimTeleopConfig {
        task,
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
        safety,
        teleop: TeleopConfig {
            speed_scale: args.speed,
            ..TeleopConfig::default()
        },
        record: RecordOptions {
            images: !args.no_images,
            ..RecordOptions::default()
        },
        instruction: args.instruction.clone(),
    };
    let on_ur = args.driver == "ur";
    let live_cameras = !args.camera_folders.is_empty() || !args.camera_devices.is_empty();
    if !on_ur && live_cameras {
        return Err(bad_input(anyhow!(
            "--camera-folder and --camera-device need --driver ur (the simulator renders its own cameras)"
        )));
    }
    let mut rig = if on_ur {
        let e = &args.endpoint;
        let ur = p2pt_engine::teleop::ur::UrConfig {
            host: e.host.clone(),
            rtde_port: e.rtde_port,
            dashboard_port: e.dashboard_port,
            secondary_port: e.secondary_port,
            gripper_port: (e.gripper_port != 0).then_some(e.gripper_port),
            ..p2pt_engine::teleop::ur::UrConfig::default()
        };
        let mut cameras: Vec<Box<dyn p2pt_engine::teleop::camera::CameraSource>> = Vec::new();
        for spec in &args.camera_folders {
            let (name, dir) = p2pt_engine::teleop::camera::named_path(spec)
                .ok_or_else(|| bad_input(anyhow!("--camera-folder '{spec}': expected NAME=DIR")))?;
            let camera = p2pt_engine::teleop::camera::ImageFolderCamera::open(name, dir).map_err(bad_input)?;
            cameras.push(Box::new(camera));
        }
        for spec in &args.camera_devices {
            let (name, file) = p2pt_engine::teleop::camera::named_path(spec)
                .ok_or_else(|| bad_input(anyhow!("--camera-device '{spec}': expected NAME=FILE.json")))?;
            let camera = p2pt_engine::teleop::v4l2::DeviceCamera::open(name, file).map_err(bad_input)?;
            cameras.push(Box::new(camera));
        }
        let driver = p2pt_engine::teleop::ur::UrDriver::connect(ur).map_err(other)?;
        SimTeleop::with_ur(assets, config, driver, cameras, &args.out).map_err(teleop_failure)?
    } else {
        SimTeleop::new(assets, config, &args.out).map_err(teleop_failure)?
    };
    if let Some(spec) = &args.spacemouse {
        let mouse = p2pt_engine::teleop::input::open_spacemouse(spec).map_err(bad_input)?;
        rig.add_input(Box::new(mouse));
    }
    if args.gamepad {
        let pad = p2pt_engine::teleop::gamepad::Gamepad::open().map_err(bad_input)?;
        rig.add_input(Box::new(pad));
    }
    if !quiet {
        for name in rig.input_names() {
            eprintln!("input device: {name}");
        }
    }
    let mut live = match &args.rerun {
        Some(spec) => {
            let destination = if spec.ends_with(".rrd") {
                crate::rerun_log::Destination::File(PathBuf::from(spec))
            } else {
                crate::rerun_log::Destination::Viewer(crate::rerun_log::viewer_url(spec))
            };
            Some(crate::rerun_log::LiveView::open(destination).map_err(other)?)
        }
        None => None,
    };
    // The episode the live view waits to begin (set when a take starts).
    let mut live_pending: Option<usize> = None;
    let period = rig.period();
    // A real controller runs in real time: so must the loop that drives it.
    let realtime = interactive || args.realtime || on_ur;
    let raw = if interactive { Some(RawMode::enable()?) } else { None };
    let releases = raw.as_ref().is_some_and(|r| r.enhanced);
    let reader = interactive.then(spawn_terminal_reader);
    if interactive && !quiet {
        print_help();
    }
    // A script's session ends a while after its last key, whatever the episode length.
    let script_end = script.as_ref().and_then(|s| s.last()).map(|k| k.at + SCRIPT_GRACE_S);
    let mut script = script.unwrap_or_default().into_iter().peekable();
    let start = Instant::now();
    let mut work = Vec::new();
    let mut overruns = 0;
    let mut clock = 0.0;
    let mut last_status = -1.0;
    let mut last_heard = 0.0;
    while workflow.phase() != Phase::Done {
        let tick_start = Instant::now();
        let now = if realtime { start.elapsed().as_secs_f64() } else { clock };
        let mut commands = Vec::new();
        let mut heard = false;
        if let Some(rx) = &reader {
            loop {
                match rx.try_recv() {
                    Ok(TerminalInput::Key(c)) => {
                        heard = true;
                        if let Some(key) = TeleopKey::from_char(c) {
                            if releases && key.is_motion() {
                                rig.keys.set(key, true);
                            } else {
                                commands.extend(rig.press(key, now));
                            }
                        }
                    }
                    Ok(TerminalInput::Up(c)) => {
                        heard = true;
                        if let Some(key) = TeleopKey::from_char(c).filter(|k| k.is_motion()) {
                            rig.keys.set(key, false);
                        }
                    }
                    Ok(TerminalInput::Heartbeat) => heard = true,
                    Err(mpsc::TryRecvError::Empty) => break,
                    Err(mpsc::TryRecvError::Disconnected) => {
                        // The terminal is gone: nothing can stop the session any more but this.
                        commands.push(p2pt_engine::teleop::WorkflowCommand::Quit);
                        break;
                    }
                }
            }
        } else {
            if script_end.is_none_or(|end| now > end) {
                commands.push(p2pt_engine::teleop::WorkflowCommand::Quit);
            }
            heard = true;
            while let Some(k) = script.next_if(|k| k.at <= now) {
                commands.extend(rig.press(k.key, now));
            }
        }
        // The SpaceMouse and gamepad: their buttons' commands, and a device whose input is current
        // keeps the input alive (a puck held still sends nothing, and still means it).
        let poll = rig.poll_inputs(now);
        commands.extend(poll.commands);
        for name in &poll.lost {
            eprintln!("\r\ninput device lost: {name} (the arm stops unless the keys drive it)");
        }
        heard |= poll.current > 0;
        if heard {
            last_heard = now;
        }
        // A silent input source for a whole period: no fresh command (the watchdog counts).
        let alive = heard || now - last_heard < period;
        for transition in workflow.step(period, &commands) {
            rig.apply(transition).map_err(teleop_failure)?;
            match transition {
                p2pt_engine::teleop::Transition::Start(k) => live_pending = Some(k),
                p2pt_engine::teleop::Transition::End { .. } => {
                    if let Some(view) = &mut live {
                        view.end().map_err(other)?;
                    }
                }
                _ => {}
            }
        }
        if workflow.phase() == Phase::Done {
            break;
        }
        let report = rig.tick(now, alive).map_err(teleop_failure)?;
        if let Some(view) = &mut live
            && workflow.recording()
        {
            match live_pending.take() {
                Some(k) => {
                    let name = format!("{} episode {}", args.task, k + 1);
                    view.begin(&name, &rig.episode_meta(), &report.records).map_err(other)?;
                }
                None => view.send(&report.records),
            }
        }
        let spent = tick_start.elapsed().as_secs_f64();
        work.push(spent);
        if spent > period {
            overruns += 1;
        }
        if !quiet && (now - last_status >= 0.1 || last_status < 0.0) && interactive {
            last_status = now;
            let phase = match workflow.phase() {
                Phase::Countdown { episode, remaining } => format!("episode {} in {remaining:.1} s", episode + 1),
                Phase::Recording { episode, elapsed } => format!("● REC {} {elapsed:5.1} s", episode + 1),
                Phase::Reset { remaining } => format!("reset {remaining:.1} s (n: next)"),
                Phase::Done => "done".into(),
            };
            let limit = report
                .verdict
                .stopped
                .as_ref()
                .map(|l| format!("STOP: {l}"))
                .or_else(|| report.verdict.limited.first().map(|l| format!("limited: {l}")))
                .unwrap_or_default();
            let _ = write!(
                std::io::stderr(),
                "\r\x1b[2K{phase} | speed {:.0}% {:?} | gripper {:.0} mm | {:.1} ms | {limit}",
                rig.controller().config.speed_scale * 100.0,
                rig.keys.frame,
                rig.controller().gripper() * 1e3,
                report.compute_s * 1e3,
            );
        }
        clock += period;
        if realtime {
            let next = start + Duration::from_secs_f64(clock);
            match next.checked_duration_since(Instant::now()) {
                Some(wait) => std::thread::sleep(wait),
                // More than a period behind (a stall): carry on from now instead of running the
                // missed periods back to back.
                None if Instant::now() > next + Duration::from_secs_f64(period) => {
                    clock = start.elapsed().as_secs_f64();
                }
                None => {}
            }
        }
    }
    drop(raw);
    if interactive && !quiet {
        eprintln!();
    }
    if let Some(view) = live {
        let (destination, dropped) = (view.destination().to_string(), view.dropped);
        view.close().map_err(other)?;
        if !quiet {
            eprintln!("live view: {destination} ({dropped} periods left out of the view)");
        }
    }
    let counters = rig.safety().counters();
    let report = RecordReport {
        episodes: rig.saved().to_vec(),
        periods: counters.periods,
        overruns,
        limited: counters.limited,
        stopped: counters.stopped,
        watchdog: counters.watchdog,
        work_ms: [percentile(&work, 0.5) * 1e3, percentile(&work, 0.99) * 1e3],
        period_ms: period * 1e3,
    };
    if args.json {
        return print_json(&report);
    }
    for e in &report.episodes {
        println!(
            "{} {} ({} steps, success {})",
            if e.kept { "saved" } else { "discarded" },
            e.path.display(),
            e.steps,
            if e.success { "yes" } else { "no" }
        );
    }
    println!(
        "{} periods of {:.1} ms: work p50 {:.1} ms, p99 {:.1} ms, {} overran; safety: {} limited, {} stopped ({} by the watchdog)",
        report.periods,
        report.period_ms,
        report.work_ms[0],
        report.work_ms[1],
        report.overruns,
        report.limited,
        report.stopped,
        report.watchdog
    );
    Ok(())
}

/// Arguments of `p2pt bench teleop`.
#[derive(Debug, Args)]
pub struct TeleopBenchArgs {
    /// Seconds of recording, with the cameras and without (the baseline).
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Camera resolution WIDTHxHEIGHT (two views).
    #[arg(long, default_value = "640x480")]
    pub size: String,
    /// Watchdog trials (the input source falls silent once per trial).
    #[arg(long, default_value_t = 20)]
    pub trials: usize,
    /// Key presses timed from the input thread to the joint target.
    #[arg(long, default_value_t = 200)]
    pub presses: usize,
    /// JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Latency figures (ms).
#[derive(Debug, Serialize)]
pub struct Spread {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
    /// Samples.
    pub n: usize,
}

impl Spread {
    fn of(seconds: Vec<f64>) -> Self {
        Self {
            p50: percentile(&seconds, 0.5) * 1e3,
            p99: percentile(&seconds, 0.99) * 1e3,
            max: seconds.iter().copied().fold(0.0, f64::max) * 1e3,
            n: seconds.len(),
        }
    }
}

/// One real-time recording run.
#[derive(Debug, Serialize)]
pub struct RecordingRun {
    /// Cameras recorded.
    pub cameras: usize,
    /// Periods run.
    pub periods: usize,
    /// Periods whose work overran the period (a frame late or lost).
    pub overruns: usize,
    /// Whole work per period.
    pub work: Spread,
    /// Rendering the simulated cameras per period.
    pub render: Spread,
    /// Handing the period to the recorder thread (it encodes and writes).
    pub record: Spread,
    /// Images in the file per camera (all periods recorded: equals `periods`).
    pub images_per_camera: usize,
    /// Deepest the recorder's queues got.
    pub max_queue_depth: usize,
    /// The recorder thread's encoding and queueing per period, p50 / p99 (ms): what recording
    /// costs beside the control loop (with real cameras, rendering is not needed).
    pub encode_ms: [f64; 2],
    /// The period less the p99 work (ms): the margin.
    pub margin_ms: f64,
}

/// What `p2pt bench teleop` measured.
#[derive(Debug, Serialize)]
pub struct TeleopBench {
    /// The control period (ms).
    pub period_ms: f64,
    /// The configured watchdog (ms).
    pub watchdog_ms: f64,
    /// From the input source's last message to the period whose command the watchdog stopped.
    pub watchdog_trip: Spread,
    /// From the last message to zero commanded speed.
    pub watchdog_standstill: Spread,
    /// From a key press leaving the input thread to the joint target reaching the driver.
    pub input_to_target: Spread,
    /// Recording with two cameras.
    pub recording: RecordingRun,
    /// The same loop without cameras (baseline).
    pub baseline: RecordingRun,
}

fn bench_rig(size: (u32, u32), cameras: bool, dir: &Path) -> Result<SimTeleop, Failure> {
    let assets = p2pt_engine::sim::SimAssets::load().map_err(sim_error)?;
    let config = SimTeleopConfig {
        task: p2pt_engine::sim::TaskKind::Hammer,
        seed: 0,
        sim: SimConfig {
            cameras: if cameras {
                default_cameras(size.0, size.1)
            } else {
                Vec::new()
            },
            ..SimConfig::default()
        },
        thresholds: thresholds(None)?,
        safety: SafetyConfig::shipped().map_err(teleop_failure)?,
        teleop: TeleopConfig::default(),
        record: RecordOptions {
            images: cameras,
            ..RecordOptions::default()
        },
        instruction: None,
    };
    SimTeleop::new(assets, config, dir).map_err(teleop_failure)
}

/// Paces `f` at the rig's period for `periods` periods; `f` gets the period index and its
/// start, returns whether to go on.
fn paced(
    period: f64,
    periods: usize,
    mut f: impl FnMut(usize, Instant) -> Result<bool, Failure>,
) -> Result<(), Failure> {
    let start = Instant::now();
    for k in 0..periods {
        let due = start + Duration::from_secs_f64(k as f64 * period);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        if !f(k, Instant::now())? {
            break;
        }
    }
    Ok(())
}

fn recording_run(args: &TeleopBenchArgs, cameras: bool) -> Result<RecordingRun, Failure> {
    let size = parse_size(&args.size)?;
    let dir = tempfile::tempdir().map_err(other)?;
    let mut rig = bench_rig(size, cameras, dir.path())?;
    let period = rig.period();
    let periods = (args.seconds / period).round().max(1.0) as usize;
    rig.apply(p2pt_engine::teleop::Transition::Prepare(0))
        .map_err(teleop_failure)?;
    rig.apply(p2pt_engine::teleop::Transition::Start(0))
        .map_err(teleop_failure)?;
    let (mut work, mut render, mut record) = (Vec::new(), Vec::new(), Vec::new());
    let mut overruns = 0;
    paced(period, periods, |k, started| {
        let now = k as f64 * period;
        if k % 10 == 0 {
            rig.press(
                if (k / 60) % 2 == 0 {
                    TeleopKey::ZPlus
                } else {
                    TeleopKey::ZMinus
                },
                now,
            );
        }
        let report = rig.tick(now, true).map_err(teleop_failure)?;
        let spent = started.elapsed().as_secs_f64();
        if spent > period {
            overruns += 1;
        }
        work.push(spent);
        render.push(report.render_s);
        record.push(report.record_s);
        Ok(true)
    })?;
    rig.apply(p2pt_engine::teleop::Transition::End { keep: true })
        .map_err(teleop_failure)?;
    let saved = rig
        .saved()
        .last()
        .cloned()
        .ok_or_else(|| other(anyhow!("no episode was saved")))?;
    let reader = p2pt_engine::episode::EpisodeReader::open(&saved.path).map_err(other)?;
    let mut per_camera = std::collections::BTreeMap::<String, usize>::new();
    for r in reader.records() {
        if let p2pt_engine::episode::Record::Image { camera, .. } = r.map_err(other)? {
            *per_camera.entry(camera).or_default() += 1;
        }
    }
    let work = Spread::of(work);
    Ok(RecordingRun {
        cameras: per_camera.len(),
        periods: saved.steps,
        overruns,
        margin_ms: period * 1e3 - work.p99,
        work,
        render: Spread::of(render),
        record: Spread::of(record),
        images_per_camera: per_camera.values().copied().min().unwrap_or(0),
        max_queue_depth: saved.max_queue_depth,
        encode_ms: saved.encode_ms,
    })
}

/// Messages of the bench's input thread: a key press and when it left the thread.
struct Stamped {
    key: Option<TeleopKey>,
    sent: Instant,
}

/// Runs `p2pt bench teleop`.
pub fn bench(args: TeleopBenchArgs) -> Result<(), Failure> {
    if !(args.seconds.is_finite() && args.seconds > 0.0) || args.trials == 0 || args.presses == 0 {
        return Err(bad_input(anyhow!("--seconds, --trials and --presses must be positive")));
    }
    let dir = tempfile::tempdir().map_err(other)?;
    let mut rig = bench_rig((64, 48), false, dir.path())?;
    let period = rig.period();
    let watchdog_ms = rig.safety().config().watchdog_s * 1e3;
    rig.apply(p2pt_engine::teleop::Transition::Prepare(0))
        .map_err(teleop_failure)?;
    // Watchdog: an input thread streams presses every 10 ms, then falls silent.
    let (mut trips, mut stills) = (Vec::new(), Vec::new());
    for trial in 0..args.trials {
        rig.apply(p2pt_engine::teleop::Transition::Prepare(trial % 3))
            .map_err(teleop_failure)?;
        let (tx, rx) = mpsc::channel::<Stamped>();
        let talk = Duration::from_millis(400 + (trial as u64 * 37) % 200);
        let source = std::thread::spawn(move || {
            let begin = Instant::now();
            while begin.elapsed() < talk {
                let _ = tx.send(Stamped {
                    key: Some(TeleopKey::ZPlus),
                    sent: Instant::now(),
                });
                std::thread::sleep(Duration::from_millis(10));
            }
        });
        let mut last_sent: Option<Instant> = None;
        let (mut tripped, mut still) = (None, None);
        let periods = ((talk.as_secs_f64() + 1.5) / period) as usize;
        let origin = Instant::now();
        paced(period, periods, |_, started| {
            let mut heard = false;
            while let Ok(m) = rx.try_recv() {
                heard = true;
                last_sent = Some(m.sent);
                if let Some(key) = m.key {
                    rig.press(key, m.sent.duration_since(origin).as_secs_f64());
                }
            }
            let now = started.duration_since(origin).as_secs_f64();
            let report = rig.tick(now, heard).map_err(teleop_failure)?;
            let sent_at = started + Duration::from_secs_f64(report.compute_s);
            if let Some(last) = last_sent {
                let since = sent_at.duration_since(last).as_secs_f64();
                if tripped.is_none()
                    && matches!(
                        report.verdict.stopped,
                        Some(p2pt_engine::teleop::Limit::Watchdog { .. })
                    )
                {
                    tripped = Some(since);
                }
                if tripped.is_some() && still.is_none() && report.verdict.velocity.iter().all(|v| *v == 0.0) {
                    still = Some(since);
                }
            }
            Ok(still.is_none())
        })?;
        let _ = source.join();
        trips.extend(tripped);
        stills.extend(still);
    }
    // Input to target: presses at irregular times; each is timed to the command that carries it.
    let (tx, rx) = mpsc::channel::<Stamped>();
    let presses = args.presses;
    let source = std::thread::spawn(move || {
        for k in 0..presses {
            std::thread::sleep(Duration::from_millis(40 + (k as u64 * 53) % 90));
            let key = [TeleopKey::XPlus, TeleopKey::XMinus, TeleopKey::YPlus, TeleopKey::YMinus][k % 4];
            if tx
                .send(Stamped {
                    key: Some(key),
                    sent: Instant::now(),
                })
                .is_err()
            {
                return;
            }
        }
    });
    rig.apply(p2pt_engine::teleop::Transition::Prepare(0))
        .map_err(teleop_failure)?;
    let mut latencies = Vec::new();
    let origin = Instant::now();
    let mut open = true;
    paced(period, usize::MAX, |_, started| {
        let mut pending = Vec::new();
        loop {
            match rx.try_recv() {
                Ok(m) => {
                    if let Some(key) = m.key {
                        rig.press(key, started.duration_since(origin).as_secs_f64());
                    }
                    pending.push(m.sent);
                }
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => {
                    open = false;
                    break;
                }
            }
        }
        let report = rig
            .tick(started.duration_since(origin).as_secs_f64(), true)
            .map_err(teleop_failure)?;
        let sent_at = started + Duration::from_secs_f64(report.compute_s);
        latencies.extend(pending.iter().map(|p| sent_at.duration_since(*p).as_secs_f64()));
        Ok(open)
    })?;
    let _ = source.join();
    let bench = TeleopBench {
        period_ms: period * 1e3,
        watchdog_ms,
        watchdog_trip: Spread::of(trips),
        watchdog_standstill: Spread::of(stills),
        input_to_target: Spread::of(latencies),
        recording: recording_run(&args, true)?,
        baseline: recording_run(&args, false)?,
    };
    if args.json {
        return print_json(&bench);
    }
    let line = |name: &str, s: &Spread| {
        println!(
            "  {name:<34} p50 {:7.2} ms  p99 {:7.2} ms  max {:7.2} ms  (n = {})",
            s.p50, s.p99, s.max, s.n
        )
    };
    println!(
        "teleop on the simulated UR10e, control period {:.1} ms, watchdog {watchdog_ms:.0} ms",
        bench.period_ms
    );
    line("watchdog: last input → stop", &bench.watchdog_trip);
    line("watchdog: last input → standstill", &bench.watchdog_standstill);
    line("key press → joint target", &bench.input_to_target);
    for (name, run) in [
        ("recording, 2 cameras", &bench.recording),
        ("baseline, no cameras", &bench.baseline),
    ] {
        println!(
            "  {name}: {} periods, {} overran, {} images per camera, queues ≤ {}, margin {:.1} ms; recorder thread p50 {:.1} ms p99 {:.1} ms",
            run.periods,
            run.overruns,
            run.images_per_camera,
            run.max_queue_depth,
            run.margin_ms,
            run.encode_ms[0],
            run.encode_ms[1]
        );
        line("  work per period", &run.work);
        line("  render", &run.render);
        line("  hand-over to the recorder", &run.record);
    }
    Ok(())
}
