//! Engine work on worker threads: each job reports progress through [`JobProgress`] (the
//! engine's `Progress`, with cancel), sends its outcome over a channel, and wakes the UI. The UI
//! thread only polls; it never waits on a job.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

use p2pt_engine::episode::Record;
use p2pt_engine::episode::dataset::Dataset;
use p2pt_engine::model::train::{RunRequest, Scalars, TrainConfig, TrainObserver, TrainReport};
use p2pt_engine::perception::pipeline::{self, PipelineConfig, PipelineReport, RunOptions};
use p2pt_engine::progress::Progress;
use p2pt_engine::sim::SimAssets;
use p2pt_engine::sim::collect::{CollectConfig, CollectReport, collect};
use p2pt_engine::sim::eval::{EvalConfig, EvalReport, evaluate};
use p2pt_engine::sim::policy::PolicySpec;

use crate::playback::Playback;
use crate::scene3d::SceneBuilder;

use super::live::LiveRollout;

/// The simulator's assets (robot model, meshes, tools), loaded once per process.
pub fn assets() -> Result<Arc<SimAssets>, String> {
    static ASSETS: OnceLock<Result<Arc<SimAssets>, String>> = OnceLock::new();
    ASSETS
        .get_or_init(|| SimAssets::load().map_err(|e| e.to_string()))
        .clone()
}

/// The thread pool jobs run their parallel work in: all cores but one.
fn job_pool() -> Option<&'static rayon::ThreadPool> {
    static POOL: OnceLock<Option<rayon::ThreadPool>> = OnceLock::new();
    POOL.get_or_init(|| {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        rayon::ThreadPoolBuilder::new()
            .num_threads(cores.saturating_sub(1).max(1))
            .thread_name(|i| format!("p2pt-job-{i}"))
            .build()
            .ok()
    })
    .as_ref()
}

/// Progress of a job, shared between its thread and the UI.
pub struct JobProgress {
    stage: Mutex<String>,
    total: AtomicU64,
    done: AtomicU64,
    cancel: AtomicBool,
    ctx: egui::Context,
}

impl JobProgress {
    fn new(ctx: egui::Context) -> Arc<Self> {
        Arc::new(Self {
            stage: Mutex::new(String::new()),
            total: AtomicU64::new(0),
            done: AtomicU64::new(0),
            cancel: AtomicBool::new(false),
            ctx,
        })
    }

    /// The stage's name and the fraction done (0–1; `None` before the first stage).
    pub fn fraction(&self) -> (String, Option<f32>) {
        let stage = self.stage.lock().map(|s| s.clone()).unwrap_or_default();
        let total = self.total.load(Ordering::Relaxed);
        let done = self.done.load(Ordering::Relaxed);
        (stage, (total > 0).then(|| (done as f32 / total as f32).min(1.0)))
    }

    /// Asks the job to stop at its next check.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }
}

impl Progress for JobProgress {
    fn begin(&self, stage: &str, total: u64) {
        if let Ok(mut s) = self.stage.lock() {
            *s = stage.to_owned();
        }
        self.total.store(total, Ordering::Relaxed);
        self.done.store(0, Ordering::Relaxed);
        self.ctx.request_repaint();
    }

    fn advance(&self, units: u64) {
        self.done.fetch_add(units, Ordering::Relaxed);
        self.ctx.request_repaint();
    }

    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
}

/// What a job produced.
pub enum Outcome {
    /// An episode, ready to view.
    Episode(Box<(Playback, SceneBuilder)>),
    /// A dataset folder, indexed, with a QC flag per episode file.
    Dataset(Box<Dataset>, Vec<(String, QcFlag)>),
    /// Demonstrations collected.
    Collected(CollectReport, PathBuf),
    /// An evaluation.
    Evaluated(Box<EvalReport>),
    /// A Rerun recording written; with `true`, open it in Rerun's viewer.
    Rrd(PathBuf, bool),
    /// A live rollout, started.
    Live(Box<LiveRollout>),
    /// A Rerun recording, read for the 3D view.
    Recording(Box<OpenedRecording>),
    /// Clips tracked by the pixels-to-poses pipeline into the folder.
    Tracked(Box<PipelineReport>, PathBuf),
    /// A world model trained into the run folder (`None`: stopped; its checkpoint is saved).
    Trained(Option<Box<TrainReport>>, PathBuf),
    /// World-model predictions for every frame of the episode: (time, frame, future poses), and
    /// the time between predicted steps (s).
    Predicted(PathBuf, Vec<(f64, String, Vec<p2pt_engine::pose::Pose>)>, f64),
    /// It failed (the message names the file or value).
    Failed(String),
}

/// A running (or finished) job.
pub struct Job {
    /// What it does, for the list.
    pub name: String,
    /// Its progress.
    pub progress: Arc<JobProgress>,
    /// When it started.
    pub started: Instant,
    receiver: Receiver<Outcome>,
}

impl Job {
    /// Starts `work` on a new thread.
    pub fn spawn(
        ctx: &egui::Context,
        name: String,
        work: impl FnOnce(&JobProgress) -> Outcome + Send + 'static,
    ) -> Self {
        let progress = JobProgress::new(ctx.clone());
        let (sender, receiver) = channel();
        let shared = progress.clone();
        let ctx = ctx.clone();
        std::thread::spawn(move || {
            // Parallel engine work (rayon) runs in a pool that leaves one core to the UI and
            // its renderer (software rasterizers need it).
            let outcome = match job_pool() {
                Some(pool) => pool.install(|| work(&shared)),
                None => work(&shared),
            };
            let _ = sender.send(outcome);
            ctx.request_repaint();
        });
        Self {
            name,
            progress,
            started: Instant::now(),
            receiver,
        }
    }

    /// The outcome, once it is there (a worker that died without one is a failure).
    pub fn poll(&self) -> Option<Outcome> {
        match self.receiver.try_recv() {
            Ok(outcome) => Some(outcome),
            Err(std::sync::mpsc::TryRecvError::Empty) => None,
            Err(std::sync::mpsc::TryRecvError::Disconnected) => Some(Outcome::Failed(
                "the worker stopped without a result (see the log)".into(),
            )),
        }
    }
}

/// Loads an episode and prepares its scene builder.
pub fn load_episode(path: PathBuf) -> impl FnOnce(&JobProgress) -> Outcome + Send + 'static {
    move |progress| {
        progress.begin("reading", 2);
        let playback = match Playback::open(&path) {
            Ok(p) => p,
            Err(e) => return Outcome::Failed(format!("{e:#}")),
        };
        progress.advance(1);
        let assets = match assets() {
            Ok(a) => a,
            Err(e) => return Outcome::Failed(format!("loading the robot and tools: {e}")),
        };
        let builder = SceneBuilder::new(assets, &playback);
        progress.advance(1);
        Outcome::Episode(Box::new((playback, builder)))
    }
}

/// A Rerun recording open in the app: its 3D content on one of its timelines.
pub struct OpenedRecording {
    /// The file.
    pub file: p2pt_viewer::rrd::RrdFile,
    /// The timeline the playhead runs on (`time` when there is one, else the first).
    pub timeline: p2pt_viewer::rrd::TimelineInfo,
}

impl OpenedRecording {
    /// Timeline units per second of playback (sequence timelines play at 30 steps a second).
    pub fn units_per_second(&self) -> f64 {
        match self.timeline.kind {
            p2pt_viewer::rrd::TimelineKind::Sequence => 30.0,
            _ => 1.0,
        }
    }

    /// Playback length (s).
    pub fn duration(&self) -> f64 {
        ((self.timeline.max - self.timeline.min) / self.units_per_second()).max(0.0)
    }

    /// The timeline value at playback time `t` (s).
    pub fn value_at(&self, t: f64) -> f64 {
        self.timeline.min + t * self.units_per_second()
    }
}

/// Reads a Rerun recording.
pub fn load_recording(path: PathBuf) -> impl FnOnce(&JobProgress) -> Outcome + Send + 'static {
    move |progress| {
        progress.begin("reading", 1);
        let file = match p2pt_viewer::rrd::RrdFile::open(&path) {
            Ok(f) => f,
            Err(e) => return Outcome::Failed(e.to_string()),
        };
        let timelines = file.timelines();
        let Some(timeline) = timelines
            .iter()
            .find(|t| t.name == crate::rerun_log::TIME_TIMELINE)
            .or(timelines.first())
            .cloned()
        else {
            return Outcome::Failed(format!("{}: the recording has no timeline", path.display()));
        };
        Outcome::Recording(Box::new(OpenedRecording { file, timeline }))
    }
}

/// A dataset episode's quality-control flag, from its `/quality` record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum QcFlag {
    /// No quality values recorded.
    None,
    /// Passed (success 1, mask IoU ≥ 0.5 where recorded).
    Pass,
    /// Failed or below the limits.
    Fail,
}

impl QcFlag {
    /// A short label.
    pub fn label(self) -> &'static str {
        match self {
            QcFlag::None => "—",
            QcFlag::Pass => "ok",
            QcFlag::Fail => "flag",
        }
    }
}

/// The flag of one episode's quality values.
pub fn qc_flag(values: &[(String, f64)]) -> QcFlag {
    if values.is_empty() {
        return QcFlag::None;
    }
    let bad = values.iter().any(|(name, v)| match name.as_str() {
        "success" => *v < 0.5,
        n if n.contains("iou") => *v < 0.5,
        _ => false,
    });
    if bad { QcFlag::Fail } else { QcFlag::Pass }
}

/// Indexes a folder of episodes and reads their quality values.
pub fn load_dataset(root: PathBuf) -> impl FnOnce(&JobProgress) -> Outcome + Send + 'static {
    move |progress| {
        progress.begin("indexing", 1);
        let dataset = match Dataset::open(&root) {
            Ok(d) => d,
            Err(e) => return Outcome::Failed(e.to_string()),
        };
        progress.begin("reading QC values", dataset.entries.len() as u64);
        // An episode is flagged when any of its quality records fails (any frame below the
        // limits, or the final `success` 0): the browser points the reviewer at it.
        let mut flags = Vec::new();
        for entry in &dataset.entries {
            if progress.cancelled() {
                break;
            }
            let path = root.join(&entry.file);
            let mut values_seen = Vec::new();
            if let Ok(reader) = p2pt_engine::episode::reader::EpisodeReader::open(&path) {
                for record in reader.records_on(p2pt_engine::episode::topics::QUALITY).flatten() {
                    if let Record::Quality { values, .. } = record {
                        values_seen.extend(values);
                    }
                }
            }
            flags.push((entry.file.clone(), qc_flag(&values_seen)));
            progress.advance(1);
        }
        Outcome::Dataset(Box::new(dataset), flags)
    }
}

/// Collects expert demonstrations (`p2pt sim collect`'s engine call).
pub fn collect_demos(config: CollectConfig, dir: PathBuf) -> impl FnOnce(&JobProgress) -> Outcome + Send + 'static {
    move |progress| {
        let assets = match assets() {
            Ok(a) => a,
            Err(e) => return Outcome::Failed(e),
        };
        match collect(&assets, &config, &dir, progress) {
            Ok(report) => Outcome::Collected(report, dir),
            Err(e) => Outcome::Failed(e.to_string()),
        }
    }
}

/// Tracks every clip of `input` into `out` (`p2pt pipeline run`'s engine call), with the
/// shipped settings and each clip's own tool template.
pub fn track_clips(input: PathBuf, out: PathBuf) -> impl FnOnce(&JobProgress) -> Outcome + Send + 'static {
    move |progress| {
        let config = match PipelineConfig::shipped() {
            Ok(c) => c,
            Err(e) => return Outcome::Failed(e.to_string()),
        };
        let library = match p2pt_engine::tool::ToolLibrary::try_builtin() {
            Ok(l) => l,
            Err(e) => return Outcome::Failed(e.to_string()),
        };
        let options = RunOptions::default();
        match pipeline::run(&[input], &options, &config, &library, &out, progress) {
            Ok(report) => Outcome::Tracked(Box::new(report), out),
            Err(e) => Outcome::Failed(e.to_string()),
        }
    }
}

/// Receives a training run's scalars for the app's live plot.
struct PlotFeed {
    scalars: Arc<Mutex<Vec<Scalars>>>,
    ctx: egui::Context,
}

impl TrainObserver for PlotFeed {
    fn scalars(&self, s: &Scalars) {
        if let Ok(mut all) = self.scalars.lock() {
            all.push(*s);
        }
        self.ctx.request_repaint();
    }
}

/// Trains the tiny world model on the tracked clips of `data` into `run` for `steps` steps
/// (`p2pt train world-model`'s engine call), continuing the run when it has a checkpoint; every
/// step's scalars go to `scalars`. Cancel stops it after saving a checkpoint.
pub fn train_world_model(
    data: PathBuf,
    run: PathBuf,
    steps: usize,
    include_unreviewed: bool,
    scalars: Arc<Mutex<Vec<Scalars>>>,
    ctx: egui::Context,
) -> impl FnOnce(&JobProgress) -> Outcome + Send + 'static {
    move |progress| {
        let config = match p2pt_engine::model::world::WorldModelConfig::preset("tiny") {
            Ok(c) => c,
            Err(e) => return Outcome::Failed(e.to_string()),
        };
        let resume = p2pt_engine::model::train::checkpoint_path(&run).is_file();
        let request = RunRequest {
            data,
            out: run.clone(),
            config,
            train: TrainConfig {
                steps,
                selection: p2pt_engine::model::data::Selection { include_unreviewed },
                ..TrainConfig::default()
            },
            image_encoders: vec![p2pt_engine::model::encoder::EncoderSpec::Tiny],
            text_encoder: p2pt_engine::model::encoder::EncoderSpec::Tiny,
            grid: 4,
            device: p2pt_engine::external::tch::Device::Cpu,
            resume,
        };
        let feed = PlotFeed { scalars, ctx };
        match p2pt_engine::model::train::train(&request, progress, &feed) {
            Ok(report) => Outcome::Trained(Some(Box::new(report)), run),
            Err(p2pt_engine::model::ModelError::Cancelled) => Outcome::Trained(None, run),
            Err(e) => Outcome::Failed(e.to_string()),
        }
    }
}

/// The world model of `run` on every frame of `episode` (from its tracked poses).
pub fn predict_world_model(run: PathBuf, episode: PathBuf) -> impl FnOnce(&JobProgress) -> Outcome + Send + 'static {
    move |progress| {
        progress.begin("load the world model", 2);
        let runner =
            match p2pt_engine::model::predict::WorldModelRunner::load(&run, p2pt_engine::external::tch::Device::Cpu) {
                Ok(r) => r,
                Err(e) => return Outcome::Failed(e.to_string()),
            };
        progress.advance(1);
        match runner.predict_clip(&episode) {
            Ok(predictions) => {
                let frame_dt = match predictions.as_slice() {
                    [a, b, ..] => b.0 - a.0,
                    _ => 1.0 / 30.0,
                };
                let dt = runner.info.config.stride as f64 * frame_dt;
                Outcome::Predicted(episode, predictions, dt)
            }
            Err(e) => Outcome::Failed(e.to_string()),
        }
    }
}

/// Evaluates a policy (`p2pt eval`'s engine call).
pub fn evaluate_policy(spec: PolicySpec, config: EvalConfig) -> impl FnOnce(&JobProgress) -> Outcome + Send + 'static {
    move |progress| {
        let assets = match assets() {
            Ok(a) => a,
            Err(e) => return Outcome::Failed(e),
        };
        let factory = match spec.factory(&assets, config.sim.control_hz, false) {
            Ok(f) => f,
            Err(e) => return Outcome::Failed(e.to_string()),
        };
        match evaluate(&assets, &factory, &config, progress) {
            Ok(report) => Outcome::Evaluated(Box::new(report)),
            Err(e) => Outcome::Failed(e.to_string()),
        }
    }
}

/// Where the app writes the Rerun recording of an episode or folder: next to the episode
/// (`<stem>.rrd`), inside the folder (`<folder name>.rrd`).
pub fn rrd_path_for(input: &std::path::Path) -> PathBuf {
    if input.is_dir() {
        let name = input
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "dataset".into());
        input.join(format!("{name}.rrd"))
    } else {
        input.with_extension("rrd")
    }
}

/// Writes an episode or folder as a Rerun recording (then, with `open`, asks for the viewer).
pub fn save_rrd(input: PathBuf, output: PathBuf, open: bool) -> impl FnOnce(&JobProgress) -> Outcome + Send + 'static {
    move |progress| {
        progress.begin("writing .rrd", 1);
        match crate::rerun_log::log_path(&input, Some(&output), None) {
            Ok(_) => Outcome::Rrd(output, open),
            Err(e) => Outcome::Failed(format!("{e:#}")),
        }
    }
}

/// Waits for `job` (tests), failing after five minutes.
#[cfg(test)]
#[allow(clippy::panic)]
pub(super) fn wait_for(job: &Job) -> Outcome {
    let started = Instant::now();
    loop {
        if let Some(outcome) = job.poll() {
            return outcome;
        }
        assert!(
            started.elapsed() < std::time::Duration::from_secs(300),
            "job '{}' did not finish",
            job.name
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use p2pt_engine::sim::{SimConfig, TaskKind, Thresholds};

    #[test]
    fn a_cancelled_collection_stops_early_and_says_so() {
        let ctx = egui::Context::default();
        let dir = std::env::temp_dir().join(format!("p2pt-cancel-{}", std::process::id()));
        let config = CollectConfig {
            task: TaskKind::Hammer,
            episodes: 40,
            seed: 0,
            sim: SimConfig {
                cameras: Vec::new(),
                ..SimConfig::default()
            },
            thresholds: Thresholds::shipped().unwrap(),
            record: p2pt_engine::sim::collect::RecordOptions {
                images: false,
                ..Default::default()
            },
            keep_failures: false,
        };
        let job = Job::spawn(&ctx, "collect".into(), collect_demos(config, dir.clone()));
        job.progress.cancel();
        let Outcome::Collected(report, _) = wait_for(&job) else {
            panic!("no report");
        };
        let cancelled = report.failures.iter().filter(|(_, why)| why == "cancelled").count();
        assert!(cancelled > 30, "{} of 40 cancelled", cancelled);
        assert_eq!(report.succeeded + report.failures.len(), 40, "every seed accounted for");
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn world_model_jobs_say_what_is_wrong() {
        let ctx = egui::Context::default();
        let empty = std::env::temp_dir().join(format!("p2pt-wm-empty-{}", std::process::id()));
        std::fs::create_dir_all(&empty).unwrap();
        let scalars = Arc::new(Mutex::new(Vec::new()));
        let job = Job::spawn(
            &ctx,
            "train world model".into(),
            train_world_model(empty.clone(), empty.join("run"), 5, true, scalars.clone(), ctx.clone()),
        );
        let Outcome::Failed(message) = wait_for(&job) else {
            panic!("training on an empty folder did not fail");
        };
        assert!(message.contains("no usable clips"), "{message}");
        assert!(scalars.lock().unwrap().is_empty());
        let job = Job::spawn(
            &ctx,
            "predict".into(),
            predict_world_model(empty.join("no-run"), empty.join("clip.mcap")),
        );
        let Outcome::Failed(message) = wait_for(&job) else {
            panic!("predicting without a model did not fail");
        };
        assert!(message.contains("model.safetensors"), "{message}");
        let _ = std::fs::remove_dir_all(empty);
    }

    #[test]
    fn qc_flags_follow_the_values() {
        assert_eq!(qc_flag(&[]), QcFlag::None);
        assert_eq!(qc_flag(&[("success".into(), 1.0)]), QcFlag::Pass);
        assert_eq!(qc_flag(&[("success".into(), 0.0)]), QcFlag::Fail);
        assert_eq!(
            qc_flag(&[("mask_iou".into(), 0.9), ("mask_iou".into(), 0.3)]),
            QcFlag::Fail
        );
        assert_eq!(qc_flag(&[("depth_residual".into(), 9.0)]), QcFlag::Pass);
    }
}
