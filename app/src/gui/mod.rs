//! The desktop app (`p2pt app`): open an episode or a dataset folder, watch it in the 3D view
//! and the camera panels with overlays on one timeline, plot its signals, verify clips, and run
//! the simulator's collection and evaluation (or watch a rollout live) on worker threads.
//!
//! Panels call the same engine functions as the CLI (`collect`, `evaluate`, `set_verification`,
//! the Rerun logger); later issues add their panels (pipeline, training, inference, teleop) the
//! same way: a [`jobs::Job`] for the work, a panel for its controls and results.

mod browser;
mod camera;
#[cfg(test)]
mod glyphs;
mod jobs;
mod live;
mod panels;
mod report;
mod runner;
mod teleop;
mod verification;
mod view3d;

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::anyhow;
use clap::Args;
use p2pt_engine::episode::dataset::Dataset;
use p2pt_viewer::camera::OrbitCamera;

use crate::cli::Failure;
use crate::playback::Playback;
use crate::scene3d::{Layers, SceneBuilder};
use jobs::{Job, OpenedRecording, Outcome, QcFlag};
use live::LiveRollout;

/// Arguments of `p2pt app`.
#[derive(Debug, Args)]
pub struct AppArgs {
    /// An episode (`.mcap`) or a folder of episodes to open; repeat it to open a folder and
    /// one of its episodes.
    #[arg(long)]
    pub open: Vec<PathBuf>,
    /// Start playing the opened episode.
    #[arg(long)]
    pub play: bool,
    /// Run this many frames, print the frame-time figures and quit (with `--screenshot`, save
    /// the window first).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Save a screenshot of the window to this PNG after `--frames` frames (default 60).
    #[arg(long)]
    pub screenshot: Option<PathBuf>,
    /// Window size, WIDTHxHEIGHT.
    #[arg(long, default_value = "1600x900")]
    pub size: String,
    /// Start collecting this many expert hammer demonstrations (into the runner's folder) on
    /// a worker thread at start-up: with `--frames`, the frame times are measured while a job runs.
    #[arg(long)]
    pub collect: Option<usize>,
    /// Connect the teleop panel to the simulated UR10e for this task at start-up, the keyboard
    /// armed (hammer, cup, brush, screwdriver, knife or spoon).
    #[arg(long)]
    pub teleop: Option<String>,
    /// Watch this policy act live at start-up: `expert`, `replay:<folder>` or a
    /// `p2pt train policy` run folder (which runs through the real-time executor).
    #[arg(long)]
    pub watch: Option<String>,
    /// The task `--watch` runs.
    #[arg(long, default_value = "hammer", requires = "watch")]
    pub watch_task: String,
}

/// Settings kept between runs (eframe storage).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Settings {
    /// Recently opened files and folders, newest first.
    pub recent: Vec<PathBuf>,
    /// 3D layers.
    pub layers: Layers,
    /// Playback speed.
    pub speed: f64,
    /// Loop at the end.
    pub looping: bool,
    /// Frame-time overlay.
    pub debug_overlay: bool,
    /// Camera overlays: tool silhouette.
    pub overlay_silhouette: bool,
    /// Camera overlays: segmentation mask.
    pub overlay_mask: bool,
    /// Camera overlays: predicted poses.
    pub overlay_predicted: bool,
    /// Runner: folder for collected demos.
    pub collect_dir: String,
    /// Runner: demos per task.
    pub collect_episodes: usize,
    /// Runner: trials per task.
    pub eval_trials: usize,
    /// Runner: policy (`expert` or `replay:<folder>`).
    pub policy: String,
    /// World model: the run folder trained into and predicted with.
    pub world_model_run: String,
    /// World model: training steps.
    pub world_model_steps: usize,
    /// World model: also train on clips nobody has reviewed.
    pub world_model_unreviewed: bool,
    /// Teleop: the recording folder.
    pub teleop_dir: String,
    /// Teleop: episodes to keep.
    pub teleop_episodes: usize,
    /// Teleop: episode length (s, 0 = open).
    pub teleop_episode_s: f64,
    /// Teleop: countdown (s).
    pub teleop_countdown_s: f64,
    /// Teleop: reset period (s).
    pub teleop_reset_s: f64,
    /// Teleop: record the camera views.
    pub teleop_cameras: bool,
    /// Teleop: drive with a SpaceMouse too (its `hidraw` device or `auto`; empty: none).
    pub teleop_spacemouse: String,
    /// Teleop: drive with the first gamepad too.
    pub teleop_gamepad: bool,
    /// Teleop: connect to a UR controller over RTDE (a real UR10e or `p2pt ursim`) instead of
    /// the simulator.
    pub teleop_ur: bool,
    /// Teleop: the controller's address.
    pub teleop_ur_host: String,
    /// Teleop: its ports, RTDE, Dashboard, secondary interface, gripper (0: no gripper).
    pub teleop_ur_ports: [u16; 4],
    /// Teleop: the UR rig's cameras, comma-separated `NAME=DIR` (an image folder) or
    /// `NAME=FILE.json` (a V4L2 device's settings), as `p2pt record` takes them.
    pub teleop_ur_cameras: String,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            recent: Vec::new(),
            layers: Layers::default(),
            speed: 1.0,
            looping: true,
            debug_overlay: false,
            overlay_silhouette: true,
            overlay_mask: true,
            overlay_predicted: true,
            collect_dir: "recordings/collected".into(),
            collect_episodes: 4,
            eval_trials: 5,
            policy: "expert".into(),
            world_model_run: "recordings/train/world_model".into(),
            world_model_steps: 1500,
            world_model_unreviewed: true,
            teleop_dir: "recordings/teleop".into(),
            teleop_episodes: 5,
            teleop_episode_s: 30.0,
            teleop_countdown_s: 3.0,
            teleop_reset_s: 5.0,
            teleop_cameras: true,
            teleop_spacemouse: String::new(),
            teleop_gamepad: false,
            teleop_ur: false,
            teleop_ur_host: "127.0.0.1".into(),
            teleop_ur_ports: [30004, 29999, 30002, 63352],
            teleop_ur_cameras: String::new(),
        }
    }
}

/// The episode on screen.
pub struct Opened {
    /// Its records.
    pub playback: Playback,
    /// Its scene builder.
    pub builder: SceneBuilder,
}

/// A dataset folder on screen.
pub struct OpenedDataset {
    /// The index.
    pub dataset: Dataset,
    /// QC flag per file.
    pub qc: std::collections::HashMap<String, QcFlag>,
}

/// Frame times measured inside the app.
#[derive(Debug, Default)]
pub struct FrameStats {
    /// Time spent building the UI per frame (ms).
    pub ui_ms: VecDeque<f64>,
    /// Time between frames (ms), present included.
    pub interval_ms: VecDeque<f64>,
    last: Option<Instant>,
    /// Frames so far.
    pub frames: u64,
    /// Every frame's (ui, interval) when `--frames` asks for figures.
    pub all: Vec<(f64, f64)>,
}

/// p50 and p99 (ms) of a sample.
pub fn percentiles(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let mut v: Vec<f64> = values.collect();
    if v.is_empty() {
        return (0.0, 0.0);
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.99))
}

impl FrameStats {
    fn begin(&mut self) {
        let now = Instant::now();
        if let Some(last) = self.last {
            push(&mut self.interval_ms, (now - last).as_secs_f64() * 1e3);
        }
        self.last = Some(now);
    }

    fn end(&mut self, started: Instant, keep_all: bool) {
        let ui = started.elapsed().as_secs_f64() * 1e3;
        push(&mut self.ui_ms, ui);
        if keep_all && self.frames > 0 {
            let interval = self.interval_ms.back().copied().unwrap_or(0.0);
            self.all.push((ui, interval));
        }
        self.frames += 1;
    }
}

fn push(q: &mut VecDeque<f64>, v: f64) {
    if q.len() >= 600 {
        q.pop_front();
    }
    q.push_back(v);
}

/// Which plot the bottom panel shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlotTab {
    /// Tool pose components.
    #[default]
    Pose,
    /// Quality values.
    Quality,
    /// Joint positions.
    Joints,
    /// Executed actions and the current chunk.
    Actions,
    /// The world model's predicted horizon at the playhead: error per step ahead.
    Prediction,
    /// The world model's training curves.
    Training,
    /// A trained policy's plan times and missed deadlines, live.
    Plans,
}

/// A screenshot in flight.
enum Shot {
    None,
    Requested(std::sync::mpsc::Receiver<Arc<egui::ColorImage>>),
    Done,
}

/// The app.
pub struct Workstation {
    settings: Settings,
    episode: Option<Opened>,
    dataset: Option<OpenedDataset>,
    live: Option<LiveRollout>,
    /// The teleop session, while connected (and after, until the next one).
    teleop: Option<teleop::LiveTeleop>,
    recording: Option<OpenedRecording>,
    jobs: Vec<Job>,
    orbit: OrbitCamera,
    time: f64,
    playing: bool,
    last_tick: Option<Instant>,
    messages: VecDeque<(String, bool)>,
    open_text: String,
    note_text: String,
    plot_tab: PlotTab,
    stats: FrameStats,
    args_frames: Option<u64>,
    screenshot: Option<PathBuf>,
    shot: Shot,
    /// The pipeline's discard table of the clips just tracked.
    last_report: Option<String>,
    /// An evaluation's or an ablation's success table, and whether its window is open.
    success_table: Option<report::SuccessTable>,
    show_success_table: bool,
    /// Runner choices.
    runner_task: usize,
    live_seed: u64,
    /// Teleop panel: the task chosen.
    teleop_task: usize,
    textures: panels::Textures,
    has_wgpu: bool,
    browser_filter: browser::BrowserFilter,
    /// Where `--frames` leaves its figures for [`run`] to print after the window closes.
    figures: Arc<std::sync::Mutex<Option<String>>>,
    /// The scalars of the world-model training shown (live while its job runs).
    training: Arc<std::sync::Mutex<Vec<p2pt_engine::model::train::Scalars>>>,
    /// Time between the predicted horizon's steps (s).
    prediction_dt: f64,
    /// The denoising iteration stepped to in the live view's plan at the playhead.
    denoise: Option<live::DenoiseStep>,
}

/// Runs the app (blocks until the window closes).
pub fn run(args: AppArgs) -> Result<(), Failure> {
    let size = parse_window_size(&args.size).map_err(crate::cli::bad_input)?;
    if let Some(path) = args.open.iter().find(|p| !p.exists()) {
        return Err(crate::cli::bad_input(anyhow!(
            "{}: no such file or folder",
            path.display()
        )));
    }
    let ephemeral = args.frames.is_some() || args.screenshot.is_some();
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_inner_size(size)
            .with_title("P2P-T workstation"),
        renderer: eframe::Renderer::Wgpu,
        // `--frames` runs (CI, figures, screenshots) get the asked size and default settings,
        // whatever an earlier interactive session saved: their own, empty storage folder.
        persist_window: !ephemeral,
        persistence_path: ephemeral.then(|| std::env::temp_dir().join(format!("p2pt-app-{}", std::process::id()))),
        ..Default::default()
    };
    let figures = Arc::new(std::sync::Mutex::new(None::<String>));
    let out = figures.clone();
    let result = eframe::run_native(
        "p2pt",
        options,
        Box::new(move |cc| Ok(Box::new(Workstation::new(cc, args, out)))),
    );
    if let Ok(text) = figures.lock()
        && let Some(text) = text.as_ref()
    {
        println!("{text}");
    }
    if ephemeral {
        let _ = std::fs::remove_dir_all(std::env::temp_dir().join(format!("p2pt-app-{}", std::process::id())));
    }
    result.map_err(|e| crate::cli::other(anyhow!("the window could not run: {e}")))
}

/// Whether two paths name the same folder (after resolving links and `..`).
pub fn same_folder(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}

fn parse_window_size(text: &str) -> anyhow::Result<[f32; 2]> {
    let [w, h] = crate::cli::parse_size(text, 200..=8192).map_err(|e| anyhow!("--size: {e}"))?;
    Ok([w as f32, h as f32])
}

impl Workstation {
    fn new(cc: &eframe::CreationContext<'_>, args: AppArgs, figures: Arc<std::sync::Mutex<Option<String>>>) -> Self {
        let ephemeral = args.frames.is_some() || args.screenshot.is_some();
        let settings: Settings = cc
            .storage
            .filter(|_| !ephemeral)
            .and_then(|s| eframe::get_value(s, eframe::APP_KEY))
            .unwrap_or_default();
        let has_wgpu = if let Some(rs) = cc.wgpu_render_state.as_ref() {
            // 4× MSAA on a GPU; one sample on a software rasterizer, where MSAA costs ~3× the frame.
            let software = rs.adapter.get_info().device_type == egui_wgpu::wgpu::DeviceType::Cpu;
            p2pt_viewer::egui_view::install(rs, if software { 1 } else { 4 });
            true
        } else {
            false
        };
        Self::with_settings(&cc.egui_ctx, settings, has_wgpu, args, figures)
    }

    /// The app on `ctx` with `settings`, without eframe's storage or render state (`has_wgpu`
    /// false: the 3D view says it has no renderer). Tests drive it frame by frame with
    /// [`Workstation::frame_ui`].
    fn with_settings(
        ctx: &egui::Context,
        settings: Settings,
        has_wgpu: bool,
        args: AppArgs,
        figures: Arc<std::sync::Mutex<Option<String>>>,
    ) -> Self {
        let mut app = Self {
            settings,
            episode: None,
            dataset: None,
            live: None,
            teleop: None,
            recording: None,
            jobs: Vec::new(),
            orbit: OrbitCamera::default(),
            time: 0.0,
            playing: args.play,
            last_tick: None,
            messages: VecDeque::new(),
            open_text: String::new(),
            note_text: String::new(),
            plot_tab: PlotTab::default(),
            stats: FrameStats::default(),
            args_frames: args.frames.or(args.screenshot.as_ref().map(|_| 60)),
            screenshot: args.screenshot,
            shot: Shot::None,
            last_report: None,
            success_table: None,
            show_success_table: false,
            runner_task: 0,
            live_seed: 0,
            teleop_task: 0,
            textures: panels::Textures::default(),
            has_wgpu,
            browser_filter: browser::BrowserFilter::default(),
            figures,
            training: Arc::default(),
            prediction_dt: 1.0 / 30.0,
            denoise: None,
        };
        for path in &args.open {
            app.open(ctx, path);
        }
        if let Some(task) = &args.teleop {
            match task.parse::<p2pt_engine::sim::TaskKind>() {
                Ok(task) => {
                    app.teleop_task = p2pt_engine::sim::TaskKind::ALL
                        .iter()
                        .position(|t| *t == task)
                        .unwrap_or(0);
                    app.connect_teleop(ctx);
                }
                Err(e) => app.say(format!("--teleop: {e}"), true),
            }
        }
        if let Some(policy) = &args.watch {
            let spec: Result<p2pt_engine::sim::policy::PolicySpec, _> = policy.parse();
            match (spec, args.watch_task.parse::<p2pt_engine::sim::TaskKind>()) {
                (Ok(spec), Ok(task)) => {
                    app.settings.policy = policy.clone();
                    app.runner_task = p2pt_engine::sim::TaskKind::ALL
                        .iter()
                        .position(|t| *t == task)
                        .unwrap_or(0);
                    app.watch_live(ctx, task, spec);
                }
                (Err(e), _) => app.say(format!("--watch: {e}"), true),
                (_, Err(e)) => app.say(format!("--watch-task: {e}"), true),
            }
        }
        if let Some(n) = args.collect {
            app.settings.collect_episodes = n.max(1);
            app.start_collect(ctx, p2pt_engine::sim::TaskKind::Hammer);
        }
        app
    }

    /// Says something in the status bar (and the log).
    fn say(&mut self, text: impl Into<String>, error: bool) {
        let text = text.into();
        if error {
            tracing::error!("{text}");
        } else {
            tracing::info!("{text}");
        }
        self.messages.push_back((text, error));
        while self.messages.len() > 6 {
            self.messages.pop_front();
        }
    }

    /// Opens the window of a success table.
    fn show_table(&mut self, table: report::SuccessTable) {
        self.success_table = Some(table);
        self.show_success_table = true;
    }

    /// The success table's window, while open.
    fn success_table_ui(&mut self, ctx: &egui::Context) {
        let Some(table) = &self.success_table else { return };
        egui::Window::new(table.title.clone())
            .id(egui::Id::unique("p2pt success table"))
            .open(&mut self.show_success_table)
            .default_width(640.0)
            .default_height(720.0)
            .show(ctx, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| table.ui(ui));
            });
    }

    /// Opens an episode or a folder (on a worker thread).
    fn open(&mut self, ctx: &egui::Context, path: &Path) {
        if !path.exists() {
            self.say(format!("{}: no such file or folder", path.display()), true);
            return;
        }
        self.settings.recent.retain(|p| p != path);
        self.settings.recent.insert(0, path.to_owned());
        self.settings.recent.truncate(12);
        if path.is_dir() {
            // An evaluation run (`p2pt eval -o DIR`): its table, and its saved trials as the dataset.
            let mut folder = path.to_owned();
            // An ablation run (`p2pt paper ablation -o DIR`): its report, and the saved trials of
            // its P2P-T variant (or of the first variant evaluated) as the dataset.
            if path.join("report.md").is_file() && path.join("report.json").is_file() {
                match report::SuccessTable::read_ablation(path) {
                    Ok(table) => self.show_table(table),
                    Err(e) => self.say(e, true),
                }
                let trials = std::iter::once(path.join("eval_p2pt/episodes"))
                    .chain(["dp", "current-pose", "none"].map(|v| path.join(format!("eval_{v}/episodes"))));
                if let Some(episodes) = trials.into_iter().find(|d| d.is_dir()) {
                    folder = episodes;
                }
            }
            if path.join("eval.json").is_file() {
                match report::SuccessTable::read_eval(&path.join("eval.json")) {
                    Ok(table) => self.show_table(table),
                    Err(e) => self.say(e, true),
                }
                if path.join("episodes").is_dir() {
                    folder = path.join("episodes");
                }
            }
            self.jobs.push(Job::spawn(
                ctx,
                format!("open {}", folder.display()),
                jobs::load_dataset(folder),
            ));
        } else if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("rrd")) {
            self.jobs.push(Job::spawn(
                ctx,
                format!("open {}", path.display()),
                jobs::load_recording(path.to_owned()),
            ));
        } else {
            self.jobs.push(Job::spawn(
                ctx,
                format!("open {}", path.display()),
                jobs::load_episode(path.to_owned()),
            ));
        }
    }

    /// Takes finished jobs' outcomes.
    fn poll_jobs(&mut self, ctx: &egui::Context) {
        self.poll_teleop(ctx);
        let mut finished = Vec::new();
        for (i, job) in self.jobs.iter().enumerate() {
            if let Some(outcome) = job.poll() {
                finished.push((i, outcome));
            }
        }
        for (i, outcome) in finished.into_iter().rev() {
            let job = self.jobs.remove(i);
            let seconds = job.started.elapsed().as_secs_f64();
            match outcome {
                Outcome::Episode(boxed) => {
                    let (playback, builder) = *boxed;
                    self.say(format!("opened {} ({seconds:.1} s)", playback.title()), false);
                    self.note_text = self.current_note(&playback);
                    self.time = 0.0;
                    self.textures = panels::Textures::default();
                    self.live = None;
                    self.recording = None;
                    self.episode = Some(Opened { playback, builder });
                }
                Outcome::Recording(recording) => {
                    self.say(
                        format!(
                            "opened {} (3D content on timeline '{}', {:.1} s)",
                            recording.file.path().display(),
                            recording.timeline.name,
                            recording.duration()
                        ),
                        false,
                    );
                    self.time = 0.0;
                    self.live = None;
                    self.episode = None;
                    self.textures = panels::Textures::default();
                    self.recording = Some(*recording);
                }
                Outcome::Dataset(dataset, flags) => {
                    self.say(
                        format!(
                            "opened {} ({} episodes, {} unreadable)",
                            dataset.root.display(),
                            dataset.entries.len(),
                            dataset.bad.len()
                        ),
                        false,
                    );
                    for bad in &dataset.bad {
                        self.say(format!("{}: {}", bad.file, bad.error), true);
                    }
                    self.dataset = Some(OpenedDataset {
                        dataset: *dataset,
                        qc: flags.into_iter().collect(),
                    });
                }
                Outcome::Collected(report, dir) => {
                    self.say(
                        format!(
                            "{}: {} of {} demos succeeded in {:.0} s, into {}",
                            report.task,
                            report.succeeded,
                            report.attempted,
                            report.wall_seconds,
                            dir.display()
                        ),
                        false,
                    );
                    for (seed, why) in report.failures.iter().take(3) {
                        self.say(format!("seed {seed}: {why}"), true);
                    }
                }
                Outcome::Evaluated(report) => {
                    self.say(
                        format!("evaluated {}: average {:.1}%", report.policy, 100.0 * report.average),
                        false,
                    );
                    self.show_table(report::SuccessTable::from_eval(&report));
                }
                Outcome::Rrd(path, open) => {
                    self.say(format!("wrote {}", path.display()), false);
                    if open {
                        self.open_in_rerun(&path);
                    }
                }
                Outcome::Trained(report, run) => match report {
                    Some(r) => {
                        let val = r
                            .last
                            .and_then(|s| s.val_pose_loss)
                            .map(|v| format!(", validation pose loss {v:.4}"))
                            .unwrap_or_default();
                        self.say(
                            format!(
                                "world model trained to step {} in {:.0} s on {} clips{val}, into {}",
                                r.info.step,
                                r.info.wall_s,
                                r.info.train_clips.len(),
                                run.display()
                            ),
                            false,
                        );
                    }
                    None => self.say(
                        format!(
                            "training stopped; its checkpoint is in {} (Train resumes it)",
                            run.display()
                        ),
                        false,
                    ),
                },
                Outcome::Predicted(episode, predictions, dt) => match self.episode.as_mut() {
                    Some(opened) if opened.playback.path == episode => {
                        let n = predictions.len();
                        opened.playback.predicted_horizons.0 = predictions
                            .into_iter()
                            .map(|(t, frame, poses)| (t, (frame, poses)))
                            .collect();
                        opened.playback.predicted_horizons.sort();
                        self.prediction_dt = dt;
                        self.plot_tab = PlotTab::Prediction;
                        self.say(
                            format!("world-model predictions for {n} frames ({seconds:.1} s)"),
                            false,
                        );
                    }
                    _ => self.say("the predictions are for an episode no longer open", true),
                },
                Outcome::Tracked(report, out) => {
                    self.say(
                        format!(
                            "tracked {} clips ({} from an earlier run, {} failed) in {:.0} s, into {}",
                            report.processed.len() + report.skipped.len(),
                            report.skipped.len(),
                            report.failed.len(),
                            report.wall_s,
                            out.display()
                        ),
                        report.failed.is_empty(),
                    );
                    for failure in &report.failed {
                        self.say(failure.error.clone(), true);
                    }
                    let clips: Vec<_> = report.clips().collect();
                    if let Ok((rows, total)) = p2pt_engine::perception::pipeline::category_table(&clips) {
                        self.last_report = Some(p2pt_engine::perception::pipeline::category_table_text(&rows, &total));
                    }
                    // The tracked clips, with their automatic decisions, to review.
                    self.open(ctx, &out);
                }
                Outcome::Live(live) => {
                    self.live = Some(*live);
                    self.textures = panels::Textures::default();
                    // Playing follows the rollout as it goes; pausing holds the view on a step.
                    self.playing = true;
                    self.time = 0.0;
                    self.denoise = None;
                }
                Outcome::Failed(message) => self.say(format!("{}: {message}", job.name), true),
            }
        }
        if let Some(live) = &mut self.live
            && !live.ended
            && live.poll()
        {
            if self.playing {
                self.time = live.playback.duration;
            }
            if let Some(line) = live.finished.take() {
                // Hold the view on the end (playing on would loop back to the start).
                self.playing = false;
                self.say(line, false);
            }
        }
    }

    /// The open dataset's entry for an episode file, when the episode lies in that folder.
    fn dataset_entry(&self, path: &Path) -> Option<&p2pt_engine::episode::dataset::DatasetEntry> {
        let d = self.dataset.as_ref()?;
        let file = path.file_name()?.to_string_lossy().into_owned();
        let root = path.parent()?;
        if !same_folder(root, &d.dataset.root) {
            return None;
        }
        d.dataset.entries.iter().find(|e| e.file == file)
    }

    /// The verification note of an episode (sidecar first).
    fn current_note(&self, playback: &Playback) -> String {
        self.dataset_entry(&playback.path)
            .map(|e| e.note.clone())
            .unwrap_or_else(|| playback.meta.note.clone())
    }

    /// Advances the playhead.
    fn tick(&mut self, ctx: &egui::Context) {
        let now = Instant::now();
        let dt = self.last_tick.map(|l| (now - l).as_secs_f64()).unwrap_or(0.0);
        self.last_tick = Some(now);
        if self.live.as_ref().is_some_and(|l| !l.ended) || self.teleop.as_ref().is_some_and(|t| t.ended.is_none()) {
            return;
        }
        let Some((duration, _)) = self.span() else {
            return;
        };
        if self.playing {
            self.time += dt.min(0.1) * self.settings.speed;
            if self.time > duration {
                if self.settings.looping {
                    self.time = 0.0;
                } else {
                    self.time = duration;
                    self.playing = false;
                }
            }
            ctx.request_repaint();
        }
    }

    /// Length (s) and frame rate of what is on screen: live rollout, episode or recording.
    fn span(&mut self) -> Option<(f64, f64)> {
        if self.live.is_none()
            && self.teleop.as_ref().is_none_or(|t| t.ended.is_some())
            && let Some(r) = &self.recording
        {
            return Some((r.duration(), 30.0));
        }
        self.shown().map(|(p, _)| (p.duration, p.fps()))
    }

    /// The playback on screen: the live rollout when one runs, else the opened episode.
    fn shown(&mut self) -> Option<(&Playback, &mut SceneBuilder)> {
        if let Some(t) = &mut self.teleop
            && t.ended.is_none()
        {
            return Some((&t.playback, &mut t.builder));
        }
        if let Some(live) = &mut self.live {
            return Some((&live.playback, &mut live.builder));
        }
        self.episode.as_mut().map(|e| (&e.playback, &mut e.builder))
    }

    fn frame_limits(&mut self, ctx: &egui::Context) {
        let Some(limit) = self.args_frames else {
            return;
        };
        ctx.request_repaint();
        // Wait for what `--open` asked for before counting down (loading is not a frame);
        // other jobs (`--collect`) keep running while the frames are measured.
        let loading = self.jobs.iter().any(|j| j.name.starts_with("open "));
        if loading && self.stats.frames < limit * 50 {
            self.stats.all.clear();
            return;
        }
        match &self.shot {
            Shot::None if self.stats.all.len() as u64 >= limit => {
                if self.screenshot.is_some() {
                    let (sender, receiver) = std::sync::mpsc::channel();
                    ctx.request_screenshot(move |image| {
                        let _ = sender.send(image);
                    });
                    self.shot = Shot::Requested(receiver);
                } else {
                    self.shot = Shot::Done;
                }
            }
            Shot::Requested(receiver) => {
                if let Ok(image) = receiver.try_recv() {
                    if let Some(path) = &self.screenshot {
                        let [w, h] = image.size;
                        let bytes: Vec<u8> = image.pixels.iter().flat_map(|c| c.to_array()).collect();
                        match image::RgbaImage::from_raw(w as u32, h as u32, bytes).map(|img| img.save(path)) {
                            Some(Ok(())) => println!("screenshot: {} ({w}x{h})", path.display()),
                            Some(Err(e)) => eprintln!("error: writing {}: {e}", path.display()),
                            None => eprintln!("error: the screenshot has the wrong size"),
                        }
                    }
                    self.shot = Shot::Done;
                }
            }
            Shot::Done => {
                let (ui50, ui99) = percentiles(self.stats.all.iter().map(|f| f.0));
                let (fr50, fr99) = percentiles(self.stats.all.iter().map(|f| f.1));
                let text = format!(
                    "frames: {}  ui work p50 {ui50:.2} ms p99 {ui99:.2} ms  frame interval p50 {fr50:.2} ms p99 {fr99:.2} ms ({:.1} fps)",
                    self.stats.all.len(),
                    if fr50 > 0.0 { 1000.0 / fr50 } else { 0.0 }
                );
                if let Ok(mut slot) = self.figures.lock() {
                    *slot = Some(text);
                }
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
            Shot::None => {}
        }
    }
}

impl eframe::App for Workstation {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.frame_ui(ui);
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        if self.args_frames.is_none() {
            eframe::set_value(storage, eframe::APP_KEY, &self.settings);
        }
    }
}

impl Workstation {
    /// One frame of the whole window.
    fn frame_ui(&mut self, ui: &mut egui::Ui) {
        let started = Instant::now();
        self.stats.begin();
        let ctx = ui.ctx().clone();
        self.poll_jobs(&ctx);
        self.tick(&ctx);
        self.handle_input(&ctx);
        self.menu_bar_ui(ui);
        self.status_bar_ui(ui);
        self.timeline_and_plots_ui(ui);
        self.side_panels_ui(ui);
        self.update_chunk_override();
        self.central_ui(ui);
        self.success_table_ui(&ctx);
        if self.settings.debug_overlay {
            self.debug_overlay_ui(&ctx);
        }
        self.stats.end(started, self.args_frames.is_some());
        self.frame_limits(&ctx);
        if !self.jobs.is_empty() || self.live.is_some() {
            ctx.request_repaint_after(std::time::Duration::from_millis(100));
        }
        if self.teleop.as_ref().is_some_and(|t| t.ended.is_none()) {
            // The keys the UI holds are the robot's heartbeat: keep the frames coming.
            ctx.request_repaint_after(std::time::Duration::from_millis(20));
        }
    }
}
