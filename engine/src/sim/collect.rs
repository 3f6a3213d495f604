//! Robot demonstrations as episodes: the scripted expert runs in the simulator and every
//! control step is recorded — both camera views (JPEG) with depth, joint state, gripper, the
//! action (next joint targets + gripper command), the action chunk, and the simulator's tool
//! pose on the ground-truth channel. Episodes run in parallel (rayon), each deterministic in
//! its seed: the same seed writes the same file, byte for byte.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::Serialize;

use crate::episode::{
    EpisodeMeta, EpisodeWriter, ImageFormat, Record, Source, Verification, WriterOptions, WriterStats,
};
use crate::pose::Pose;
use crate::progress::Progress;
use crate::render::Frame;

use super::SimError;
use super::eval::{RolloutOptions, TrialResult, rollout};
use super::policy::{ActionChunk, ExpertPolicy};
use super::task::{TaskInstance, TaskKind, Thresholds};
use super::world::{Action, RobotState, SimAssets, SimConfig, World};

/// What the recorder writes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordOptions {
    /// Render and write the camera views (JPEG) and depth.
    pub images: bool,
    /// JPEG quality (1–100).
    pub jpeg_quality: u8,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            images: true,
            jpeg_quality: 90,
        }
    }
}

/// Writes one simulated episode while it runs.
pub struct EpisodeRecorder {
    writer: EpisodeWriter,
    path: PathBuf,
    options: RecordOptions,
    calibrated: bool,
}

impl std::fmt::Debug for EpisodeRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeRecorder").field("path", &self.path).finish()
    }
}

/// Seconds since the Unix epoch are not recorded in simulated episodes: their start time is
/// this fixed value, so that files depend only on the seed.
pub const SIM_START_UNIX_NS: u64 = 0;

impl EpisodeRecorder {
    /// Creates `path` for the episode of `world` (never overwriting).
    pub fn create(path: &Path, world: &World, source: Source, options: RecordOptions) -> Result<Self, SimError> {
        let instance = world.instance();
        let mut meta = EpisodeMeta::new(
            instance.task.name(),
            instance.tool,
            instance.instruction.clone(),
            source,
            world.config().control_hz,
        );
        meta.seed = Some(instance.seed);
        meta.start_unix_ns = SIM_START_UNIX_NS;
        meta.verification = Verification::Accepted;
        meta.note = "simulated: poses are ground truth".into();
        Self::with_meta(path, &meta, WriterOptions::deterministic(), options)
    }

    /// Creates `path` with the metadata `meta` (never overwriting).
    pub fn with_meta(
        path: &Path,
        meta: &EpisodeMeta,
        writer_options: WriterOptions,
        options: RecordOptions,
    ) -> Result<Self, SimError> {
        let writer = EpisodeWriter::create(path, meta, writer_options)?;
        writer.write(Record::Transform {
            t: 0.0,
            parent: "world".into(),
            child: "base".into(),
            parent_from_child: Pose::identity(),
        })?;
        Ok(Self {
            writer,
            path: path.to_owned(),
            options,
            calibrated: false,
        })
    }

    /// Whether the recorder wants rendered images each step.
    pub fn wants_images(&self) -> bool {
        self.options.images
    }

    /// Records the state at `state.t`, the rendered views, and the action about to be applied
    /// (with the chunk it came from, when a new chunk was just predicted).
    pub fn record(
        &mut self,
        state: &RobotState,
        images: &[(String, crate::render::Camera, Frame)],
        action: &Action,
        chunk: Option<&ActionChunk>,
        control_dt: f64,
    ) -> Result<(), SimError> {
        self.record_step(state.t, images, step_records(state, action, chunk, control_dt))
    }

    /// Records one step at time `t`: the views (JPEG) with depth, then `records` (joint state,
    /// gripper, action … as the robot reports them).
    pub fn record_step(
        &mut self,
        t: f64,
        images: &[(String, crate::render::Camera, Frame)],
        records: Vec<Record>,
    ) -> Result<(), SimError> {
        let views = view_records(t, images, !self.calibrated, self.options.jpeg_quality)?;
        self.calibrated |= !images.is_empty();
        for record in views.into_iter().chain(records) {
            self.writer.write(record)?;
        }
        Ok(())
    }

    /// Records what a policy reported of its own (its estimated tool pose on `/tool/pose`
    /// beside the simulator's on `/tool/pose_ground_truth`, its predicted future poses).
    pub fn record_extra(&mut self, records: &[Record]) -> Result<(), SimError> {
        for r in records {
            self.writer.write(r.clone())?;
        }
        Ok(())
    }

    /// Writes the success test's values and closes the file.
    pub fn finish(self, t: f64, result: &TrialResult) -> Result<PathBuf, SimError> {
        let mut values = vec![("success".to_owned(), f64::from(u8::from(result.success)))];
        values.extend(result.values.iter().cloned());
        Ok(self.finish_with(t, values)?.path)
    }

    /// Writes `values` (name, value) as the episode's quality record and closes the file.
    /// Values not measured (NaN, e.g. the face angle before any strike) are left out.
    pub fn finish_with(self, t: f64, values: Vec<(String, f64)>) -> Result<WriterStats, SimError> {
        let values = values.into_iter().filter(|(_, v)| v.is_finite()).collect();
        self.writer.write(Record::Quality { t, values })?;
        Ok(self.writer.finish()?)
    }
}

/// Settings of a collection run.
#[derive(Debug, Clone)]
pub struct CollectConfig {
    /// Task.
    pub task: TaskKind,
    /// Number of episodes.
    pub episodes: usize,
    /// First seed; episode `k` uses `seed + k`.
    pub seed: u64,
    /// Simulator settings (cameras and their resolution).
    pub sim: SimConfig,
    /// Success thresholds.
    pub thresholds: Thresholds,
    /// What to record.
    pub record: RecordOptions,
    /// Keep episodes whose success test failed (marked rejected) instead of dropping them.
    pub keep_failures: bool,
}

impl CollectConfig {
    /// The episode file of `seed` in `dir`: `<task>_<seed:06>.mcap`.
    pub fn episode_path(&self, dir: &Path, seed: u64) -> PathBuf {
        dir.join(format!("{}_{seed:06}.mcap", self.task))
    }

    /// Every file a run into `dir` may write (one per seed), for [`crate::outputs::claim`].
    pub fn planned_files(&self, dir: &Path) -> Vec<PathBuf> {
        (0..self.episodes)
            .map(|k| self.episode_path(dir, self.seed + k as u64))
            .collect()
    }
}

/// What a collection run did.
#[derive(Debug, Clone, Serialize)]
pub struct CollectReport {
    /// Task.
    pub task: TaskKind,
    /// Episodes written.
    pub files: Vec<PathBuf>,
    /// Episodes attempted.
    pub attempted: usize,
    /// Episodes whose success test passed.
    pub succeeded: usize,
    /// Seeds whose plan or rollout failed, with the reason.
    pub failures: Vec<(u64, String)>,
    /// Simulated seconds.
    pub sim_seconds: f64,
    /// Wall-clock seconds.
    pub wall_seconds: f64,
}

/// The records of one control step (without images): joint state (6 arm joints +
/// `finger_joint`), gripper, the simulator's tool pose on the ground-truth channel, the action,
/// and the chunk when one was just predicted. What [`EpisodeRecorder::record`] writes and what
/// a live view of a rollout shows.
pub fn step_records(state: &RobotState, action: &Action, chunk: Option<&ActionChunk>, control_dt: f64) -> Vec<Record> {
    let t = state.t;
    let mut positions = state.q.to_vec();
    positions.push(state.finger);
    let mut velocities = state.qd.to_vec();
    velocities.push(0.0);
    let mut records = vec![
        Record::JointState {
            t,
            positions,
            velocities,
        },
        Record::Gripper {
            t,
            width: state.gripper_width,
            angle: state.finger,
        },
        Record::ToolPose {
            t,
            frame: "world".into(),
            frame_from_tool: state.tool,
            ground_truth: true,
        },
        Record::Action {
            t,
            joint_targets: action.joint_targets.to_vec(),
            gripper: action.gripper,
        },
    ];
    if let Some(chunk) = chunk {
        records.push(Record::ActionChunk {
            t,
            dt: control_dt,
            actions: chunk
                .actions
                .iter()
                .map(|a| a.joint_targets.iter().copied().chain([a.gripper]).collect())
                .collect(),
        });
    }
    records
}

/// The records of camera views at time `t`: with `calibrate`, each camera's intrinsics and
/// `world → <name>_optical` transform first; then each view as JPEG (`jpeg_quality`) and, for a
/// camera with depth (not all 0), its depth in millimetres.
pub fn view_records(
    t: f64,
    images: &[(String, crate::render::Camera, Frame)],
    calibrate: bool,
    jpeg_quality: u8,
) -> Result<Vec<Record>, SimError> {
    let mut out = Vec::new();
    if calibrate {
        for (name, camera, _) in images {
            out.push(Record::Calibration {
                t,
                camera: name.clone(),
                intrinsics: camera.intrinsics.clone(),
            });
            out.push(Record::Transform {
                t,
                parent: "world".into(),
                child: format!("{name}_optical"),
                parent_from_child: camera.world_from_camera,
            });
        }
    }
    for (name, _, frame) in images {
        out.push(Record::Image {
            t,
            camera: name.clone(),
            format: ImageFormat::Jpeg,
            data: frame.encode_jpeg(jpeg_quality).map_err(|e| SimError::Prop {
                name: "jpeg encoder".into(),
                message: e.to_string(),
            })?,
        });
        // A camera without depth (all 0): no depth record.
        if !frame.depth().iter().any(|d| *d > 0.0) {
            continue;
        }
        out.push(Record::Depth {
            t,
            camera: name.clone(),
            width: frame.width() as u32,
            height: frame.height() as u32,
            millimetres: frame.depth_millimetres(),
        });
    }
    Ok(out)
}

/// One collected episode: its file (none when dropped) and result, or the seed and why it failed.
type EpisodeOutcome = Result<(Option<PathBuf>, TrialResult), (u64, String)>;

/// Runs the expert for `config.episodes` seeds in parallel and writes each episode to
/// `<dir>/<task>_<seed:06>.mcap`.
pub fn collect(
    assets: &Arc<SimAssets>,
    config: &CollectConfig,
    dir: &Path,
    progress: &dyn Progress,
) -> Result<CollectReport, SimError> {
    config.sim.validate()?;
    std::fs::create_dir_all(dir).map_err(|source| SimError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let started = std::time::Instant::now();
    let tool = assets.tool(config.task.tool())?;
    progress.begin(&format!("collecting {} demos", config.task), config.episodes as u64);
    let done = AtomicUsize::new(0);
    let results: Vec<EpisodeOutcome> = (0..config.episodes)
        .into_par_iter()
        .map(|k| {
            let seed = config.seed + k as u64;
            if progress.cancelled() {
                return Err((seed, SimError::Cancelled.to_string()));
            }
            let run = || -> Result<(Option<PathBuf>, TrialResult), SimError> {
                let instance = TaskInstance::generate(config.task, seed, tool, &config.thresholds)?;
                let mut world = World::new(assets.clone(), config.sim.clone(), instance, super::expert::HOME)?;
                let path = config.episode_path(dir, seed);
                let mut recorder = EpisodeRecorder::create(&path, &world, Source::Robot, config.record.clone())?;
                let mut policy = ExpertPolicy::new(assets.clone(), config.sim.control_hz);
                let options = RolloutOptions {
                    max_seconds: 60.0,
                    stop_after_success_s: None,
                };
                let result = rollout(&mut world, &mut policy, &options, Some(&mut recorder))?;
                let path = recorder.finish(world.time(), &result)?;
                if !result.success && !config.keep_failures {
                    std::fs::remove_file(&path).map_err(|source| SimError::Io {
                        path: path.clone(),
                        source,
                    })?;
                    return Ok((None, result));
                }
                Ok((Some(path), result))
            };
            let out = run().map_err(|e| (seed, e.to_string()));
            done.fetch_add(1, Ordering::Relaxed);
            progress.advance(1);
            out
        })
        .collect();
    progress.end();
    let mut report = CollectReport {
        task: config.task,
        files: Vec::new(),
        attempted: config.episodes,
        succeeded: 0,
        failures: Vec::new(),
        sim_seconds: 0.0,
        wall_seconds: 0.0,
    };
    for r in results {
        match r {
            Ok((file, result)) => {
                report.sim_seconds += result.sim_seconds;
                if result.success {
                    report.succeeded += 1;
                } else {
                    report.failures.push((result.seed, result.message.clone()));
                }
                report.files.extend(file);
            }
            Err(failure) => report.failures.push(failure),
        }
    }
    report.wall_seconds = started.elapsed().as_secs_f64();
    Ok(report)
}
