//! The pipeline over episodes: segment, mesh, track and QC each clip, write the tracked episode,
//! a BOP `scene_gt`-style JSON and a summary per clip, and decide accept / review / reject.
//!
//! Per input clip `<stem>.mcap`, the output folder gets:
//! - `<stem>.mcap`: every record of the input (the source media, and the ground truth when the
//!   simulator wrote one) plus, per frame, `/camera/<name>/mask` (the tool's visible silhouette
//!   at the tracked pose), `/tool/pose` and `/quality` ([`FrameQuality`]);
//! - `<stem>.scene_gt.json`: BOP's layout, `{"<frame>": [{"obj_id", "cam_R_m2c" (row-major),
//!   "cam_t_m2c" (mm)}]}`, so the BOP toolkit can score it;
//! - `<stem>.tool.obj`: the mesh that was tracked, in metres;
//! - `<stem>.pipeline.json`: the clip's [`ClipOutcome`], written last: a rerun skips clips that
//!   have it, and redoes the others (an interrupted clip leaves no summary).
//!
//! The decision goes into the output folder's `verification.json` (the dataset's verification
//! record) for the clips processed in this run; a clip a person has reviewed since keeps that
//! review.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::episode::{EpisodeReader, EpisodeWriter, Record, Verification, WriterOptions};
use crate::metrics::{self, PoseErrors};
use crate::pose::Pose;
use crate::progress::Progress;
use crate::symmetry::Symmetry;
use crate::tool::{ToolCategory, ToolLibrary};

use super::PerceptionError;
use super::clip::{Clip, Observation};
use super::fit::{MeshFitConfig, ScaleFit, fit_scale, scaled};
use super::hypothesis::{PoseRefiner, PoseScorer};
use super::import::{
    ImportSettings, Imported, InputKind, Pinhole, bop_scenes, import_bop_scene, import_image_folder, import_video,
    is_video, to_bop,
};
use super::mesh::{MeshSource, ToolModel, checked};
use super::online::OnlineConfig;
use super::qc::{ClipQuality, FrameQuality, QcThresholds, fill_jitter, fill_jumps, median};
use super::rgb::{RgbTracker, RgbTrackerConfig};
use super::segment::{
    ColourSegmenter, ColourSegmenterConfig, DepthSegmenter, DepthSegmenterConfig, Mask, MaskFolder, Segmenter,
};
use super::torchscript::{TorchScriptMesher, TorchScriptRefiner, TorchScriptScorer, TorchScriptSegmenter};
use super::track::{Comparison, FrameEstimate, TrackFrame, Tracker, TrackerConfig, select_tracks};

/// Settings of the whole pipeline (`assets/configs/pipeline.toml`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// The built-in segmenter (RGB-D).
    pub segment: DepthSegmenterConfig,
    /// The built-in segmenter for clips without depth.
    pub segment_rgb: ColourSegmenterConfig,
    /// The tracker (RGB-D).
    pub track: TrackerConfig,
    /// The RGB-only tracker (clips without depth, or `--rgb-only`).
    pub track_rgb: RgbTrackerConfig,
    /// The automatic decision.
    pub qc: QcThresholds,
    /// The mesh stage's fit of the template to the footage.
    pub mesh: MeshFitConfig,
    /// The online tracker's narrower registration search (a policy's view of the tool).
    pub online: OnlineConfig,
}

impl PipelineConfig {
    /// Reads a TOML file; unknown keys and values out of range are errors naming them.
    pub fn from_file(path: &Path) -> Result<Self, PerceptionError> {
        let text = std::fs::read_to_string(path).map_err(|source| PerceptionError::Io {
            path: path.to_owned(),
            source,
        })?;
        let config: Self = toml::from_str(&text).map_err(|e| PerceptionError::BadInput {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// The shipped config (`assets/configs/pipeline.toml`), or the built-in defaults when the
    /// assets are not installed.
    pub fn shipped() -> Result<Self, PerceptionError> {
        let path = crate::assets::asset_path("configs/pipeline.toml");
        if path.is_file() {
            Self::from_file(&path)
        } else {
            Ok(Self::default())
        }
    }

    /// Checks every section.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        self.segment.validate()?;
        self.segment_rgb.validate()?;
        self.track.validate()?;
        self.track_rgb.validate()?;
        self.mesh.validate()?;
        self.online.validate()?;
        self.qc.validate()
    }
}

/// What to run on which inputs.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Where the tool mesh comes from.
    pub mesh: MeshSource,
    /// The camera to track in (the first with images when `None`).
    pub camera: Option<String>,
    /// Masks made elsewhere (`<dir>/<frame name>.png`: `<index:06>` for an episode's frames, the
    /// source image's name for imported ones) instead of the built-in segmenter.
    pub mask_from: Option<PathBuf>,
    /// How BOP scenes and image folders are imported.
    pub import: ImportOptions,
    /// Ignore depth even where the clip has it: track with the RGB-only tracker.
    pub rgb_only: bool,
    /// An exported segmenter (TorchScript, [`super::torchscript`]) instead of the built-in one.
    pub segment_model: Option<PathBuf>,
    /// An exported mesh stage (TorchScript, [`super::torchscript::TorchScriptMesher`]) instead of
    /// `mesh`: it reconstructs the tool from one frame of each clip.
    pub mesh_model: Option<PathBuf>,
    /// Exported refiner and scorer of the registration's hypotheses.
    pub track_models: TrackModels,
}

/// Exported models of the track stage (TorchScript, [`super::hypothesis`]): a refiner that moves
/// every refined registration hypothesis and a scorer that orders them in place of the
/// render-and-compare rank (clips with depth; the frame-to-frame steps stay built in).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrackModels {
    /// [`super::torchscript::TorchScriptRefiner`]'s file.
    pub refiner: Option<PathBuf>,
    /// [`super::torchscript::TorchScriptScorer`]'s file.
    pub scorer: Option<PathBuf>,
}

impl TrackModels {
    /// Loads both into `tracker` (each refused, naming its file, when it is not a TorchScript
    /// module).
    fn install(&self, tracker: &mut Tracker) -> Result<(), PerceptionError> {
        let refiner = match &self.refiner {
            Some(path) => Some(Box::new(TorchScriptRefiner::load(path)?) as Box<dyn PoseRefiner>),
            None => None,
        };
        let scorer = match &self.scorer {
            Some(path) => Some(Box::new(TorchScriptScorer::load(path)?) as Box<dyn PoseScorer>),
            None => None,
        };
        tracker.set_models(refiner, scorer);
        Ok(())
    }

    /// Loads both once to refuse a bad file before any clip is tracked.
    fn check(&self) -> Result<(), PerceptionError> {
        if let Some(path) = &self.refiner {
            TorchScriptRefiner::load(path)?;
        }
        if let Some(path) = &self.scorer {
            TorchScriptScorer::load(path)?;
        }
        Ok(())
    }

    /// Whether there is a model.
    pub fn any(&self) -> bool {
        self.refiner.is_some() || self.scorer.is_some()
    }
}

impl Default for RunOptions {
    /// Each clip's own category template, the first camera, the built-in segmenter, depth used.
    fn default() -> Self {
        Self {
            mesh: MeshSource::Template(None),
            camera: None,
            mask_from: None,
            import: ImportOptions::default(),
            rgb_only: false,
            segment_model: None,
            mesh_model: None,
            track_models: TrackModels::default(),
        }
    }
}

/// How inputs other than episodes (BOP scenes, image folders) are imported
/// ([`super::import`]); they are written to `<out>/imported/<name>.mcap` first.
#[derive(Debug, Clone, Default)]
pub struct ImportOptions {
    /// The tool category their episodes record (required: such inputs name none).
    pub tool: Option<ToolCategory>,
    /// Frame rate (Hz; 30 when `None`).
    pub fps: Option<f64>,
    /// The tool's BOP object id (the scene's only object when `None`).
    pub object_id: Option<u32>,
    /// An image folder's intrinsics.
    pub intrinsics: Option<Pinhole>,
}

/// One input of a run.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// An episode.
    Episode(PathBuf),
    /// A BOP scene or an image folder, imported before it is tracked.
    Import {
        /// The folder.
        source: PathBuf,
        /// Which of the two.
        kind: InputKind,
    },
}

impl Input {
    /// The file or folder the user named.
    pub fn source(&self) -> &Path {
        match self {
            Input::Episode(path) => path,
            Input::Import { source, .. } => source,
        }
    }

    /// The episode the stages read: the input itself, or where its import goes in `out_dir`.
    pub fn episode(&self, out_dir: &Path) -> PathBuf {
        match self {
            Input::Episode(path) => path.clone(),
            Input::Import { source, .. } => out_dir.join("imported").join(format!("{}.mcap", folder_name(source))),
        }
    }
}

fn folder_name(path: &Path) -> String {
    let path = std::path::absolute(path).unwrap_or_else(|_| path.to_owned());
    path.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into())
}

/// Seconds each stage took on a clip.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimes {
    /// Frames.
    pub frames: usize,
    /// Reading and decoding the clip (s).
    pub read_s: f64,
    /// Segmenting (s).
    pub segment_s: f64,
    /// Registering and tracking (s).
    pub track_s: f64,
    /// Writing the outputs (s).
    pub write_s: f64,
}

/// The result of one clip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipOutcome {
    /// The input episode.
    pub input: PathBuf,
    /// The tracked episode.
    pub output: PathBuf,
    /// The tool category (from the episode's metadata).
    pub category: ToolCategory,
    /// Where the tracked mesh came from.
    pub mesh: String,
    /// Tracked from colour alone (no depth on every frame, or `--rgb-only`).
    #[serde(default)]
    pub rgb_only: bool,
    /// The template's fitted scale (`[mesh] fit_scale`), when it was fitted; the outputs use the
    /// scaled template when `mesh` says so.
    #[serde(default)]
    pub scale_fit: Option<ScaleFit>,
    /// Quality without ground truth.
    pub quality: ClipQuality,
    /// The automatic decision and why.
    pub decision: Verification,
    /// The decision's reason.
    pub note: String,
    /// Errors against the simulator's ground truth, when the clip has it.
    pub errors: Option<ClipErrors>,
    /// Stage timings.
    pub times: StageTimes,
}

/// A clip's errors against its ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipErrors {
    /// Per-frame errors and AUCs (0–10 cm).
    pub errors: PoseErrors,
    /// Mean ADD-S (m).
    pub mean_add_s_m: f64,
    /// Median symmetry-aware rotation error (deg).
    pub median_rotation_error_sym_deg: f64,
    /// Median symmetry-aware translation error (m).
    pub median_translation_error_m: f64,
    /// With a mesh model's mesh: its mean distance from the template's surface once aligned
    /// ([`score_aligned`], m); `None` for the template or a mesh file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh_error_m: Option<f64>,
}

/// A clip that failed, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipFailure {
    /// The input.
    pub input: PathBuf,
    /// The error, naming the file and what is wrong.
    pub error: String,
    /// Whether the input is at fault (rather than the machine).
    pub bad_input: bool,
}

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PipelineReport {
    /// Clips processed in this run.
    pub processed: Vec<ClipOutcome>,
    /// Clips whose outputs were there from an earlier run (their summaries, read back).
    pub skipped: Vec<ClipOutcome>,
    /// Clips that failed; the others finished.
    pub failed: Vec<ClipFailure>,
    /// Wall time (s).
    pub wall_s: f64,
}

impl PipelineReport {
    /// Every finished clip, processed now or before.
    pub fn clips(&self) -> impl Iterator<Item = &ClipOutcome> {
        self.processed.iter().chain(&self.skipped)
    }
}

/// The poses and quality of a tracked clip.
#[derive(Debug, Clone)]
pub struct TrackedClip {
    /// `camera_from_tool` per frame.
    pub camera_from_tool: Vec<Pose>,
    /// Quality per frame.
    pub quality: Vec<FrameQuality>,
    /// The tool's visible silhouette per frame.
    pub masks: Vec<Mask>,
    /// The segment stage's candidate mask per frame.
    pub candidates: Vec<Mask>,
    /// Stage timings.
    pub times: StageTimes,
}

/// The depth tracker on clips with depth, the RGB-only one on clips without.
enum AnyTracker {
    Depth(Box<Tracker>),
    Rgb(Box<RgbTracker>),
}

impl AnyTracker {
    /// Up to `most` distinct registered poses with their confidence, best first (the RGB-only
    /// tracker gives its best alone).
    fn register(&mut self, frame: &Observation, mask: &Mask, most: usize) -> Result<Vec<(Pose, f64)>, PerceptionError> {
        match self {
            Self::Depth(t) => Ok(t
                .register_hypotheses(frame, mask)?
                .into_iter()
                .take(most.max(1))
                .map(|(p, c)| (p, c.confidence()))
                .collect()),
            Self::Rgb(t) => t.register(frame, mask).map(|(p, s)| vec![(p, s.confidence())]),
        }
    }

    fn step(&mut self, frame: &Observation, mask: &Mask) -> Result<FrameEstimate, PerceptionError> {
        match self {
            Self::Depth(t) => t.step(frame, mask),
            Self::Rgb(t) => t.step(frame, mask),
        }
    }

    fn start_from(&mut self, pose: Pose) {
        match self {
            Self::Depth(t) => t.start_from(pose),
            Self::Rgb(t) => t.start_from(pose),
        }
    }
}

/// Segments and tracks every frame of `clip`: with the depth tracker when every frame has depth
/// (its registrations with `models` when given), else with the RGB-only tracker.
pub fn track_clip(
    clip: &Clip,
    tool: &ToolModel,
    segmenter: &mut dyn Segmenter,
    config: &PipelineConfig,
    models: &TrackModels,
    cancelled: &dyn Fn() -> bool,
) -> Result<TrackedClip, PerceptionError> {
    let mut tracker = if clip.has_depth() {
        let mut tracker = Tracker::new(tool, &clip.intrinsics, config.track.clone())?;
        models.install(&mut tracker)?;
        AnyTracker::Depth(Box::new(tracker))
    } else if models.any() {
        return Err(PerceptionError::BadInput {
            path: clip.path.clone(),
            message: "a refiner or scorer model runs with the depth tracker: this clip is tracked without depth".into(),
        });
    } else {
        AnyTracker::Rgb(Box::new(RgbTracker::new(
            tool,
            &clip.intrinsics,
            config.track_rgb.clone(),
        )?))
    };
    let (w, h) = (clip.width(), clip.height());
    let mut out = TrackedClip {
        camera_from_tool: Vec::with_capacity(clip.frames.len()),
        quality: Vec::with_capacity(clip.frames.len()),
        masks: Vec::with_capacity(clip.frames.len()),
        candidates: Vec::new(),
        times: StageTimes {
            frames: clip.frames.len(),
            ..StageTimes::default()
        },
    };
    segmenter.prepare(&clip.frames, &clip.intrinsics)?;
    let n = clip.frames.len();
    let mut candidates = Vec::with_capacity(n);
    for (index, frame) in clip.frames.iter().enumerate() {
        if cancelled() {
            return Err(PerceptionError::Cancelled);
        }
        let started = Instant::now();
        candidates.push(segmenter.segment(index, frame, &clip.intrinsics)?.0);
        out.times.segment_s += started.elapsed().as_secs_f64();
    }
    // The anchor: of a few evenly spaced frames, the one whose registration is most confident
    // (the tool is often most hidden at the start, when the hand closes on it). The track runs
    // forward from it to the end, then backward from it to the start.
    let started = Instant::now();
    let tries = config.track.anchor_frames.clamp(1, n.max(1));
    // Each anchor frame's best registration, and every hypothesis followed as an anchor track.
    let mut anchors: Vec<(usize, Pose, f64)> = Vec::new();
    let mut hypotheses: Vec<(usize, Pose)> = Vec::new();
    for k in 0..tries {
        let index = k * n / tries;
        let (Some(frame), Some(mask)) = (clip.frames.get(index), candidates.get(index)) else {
            continue;
        };
        let registered = tracker.register(frame, mask, config.track.anchor_hypotheses)?;
        if let Some(&(pose, confidence)) = registered.first() {
            anchors.push((index, pose, confidence));
        }
        hypotheses.extend(registered.into_iter().map(|(pose, _)| (index, pose)));
    }
    // The most confident; the earliest of equals.
    let anchor = anchors
        .iter()
        .copied()
        .reduce(|best, a| if a.2 > best.2 { a } else { best });
    let mut estimates: Vec<Option<FrameEstimate>> = vec![None; n];
    if let Some((start, pose, _)) = anchor {
        let order = (start..n)
            .map(|i| (i, i == start))
            .chain((0..start).rev().map(|i| (i, i + 1 == start)));
        for (index, restart) in order {
            if cancelled() {
                return Err(PerceptionError::Cancelled);
            }
            if restart {
                tracker.start_from(pose);
            }
            let (Some(frame), Some(mask)) = (clip.frames.get(index), candidates.get(index)) else {
                continue;
            };
            let mut estimate = tracker.step(frame, mask)?;
            estimate.registered |= index == start;
            estimates[index] = Some(estimate);
        }
    }
    if let AnyTracker::Depth(depth) = &mut tracker
        && config.track.anchor_tracks
        && hypotheses.len() > 1
    {
        choose_among_anchor_tracks(depth, clip, &candidates, &hypotheses, &mut estimates, cancelled)?;
    }
    out.times.track_s += started.elapsed().as_secs_f64();
    // The neighbourhood of the silhouette in which the mask IoU is measured.
    let window = (w.max(h) / 40).max(2);
    for (estimate, candidates) in estimates.into_iter().zip(&candidates) {
        let Some(estimate) = estimate else { continue };
        let near = estimate.silhouette.dilated(window);
        let observed = Mask {
            width: w,
            height: h,
            data: candidates.data.iter().zip(&near.data).map(|(&c, &n)| c && n).collect(),
        };
        let c = &estimate.comparison;
        out.quality.push(FrameQuality {
            confidence: estimate.confidence,
            mask_iou: estimate.visible.iou(&observed),
            depth_residual_mm: c.depth_residual_m * 1e3,
            inlier_fraction: c.inlier_fraction(),
            occluded_fraction: if c.rendered == 0 {
                0.0
            } else {
                c.occluded as f64 / c.rendered as f64
            },
            lost: f64::from(u8::from(estimate.lost)),
            registered: f64::from(u8::from(estimate.registered)),
            ..FrameQuality::default()
        });
        out.camera_from_tool.push(estimate.camera_from_tool);
        out.masks.push(estimate.visible);
    }
    let dt = clip.frame_spacing();
    fill_jitter(&out.camera_from_tool, dt, &mut out.quality);
    if let Some(centroid) = tool.mesh.surface_centroid() {
        fill_jumps(&out.camera_from_tool, &centroid, dt, &config.qc, &mut out.quality);
    }
    out.candidates = candidates;
    Ok(out)
}

/// Follows every anchor hypothesis (a frame and a pose registered there) through the clip
/// (forward from its frame to the end, backward to the start; tracking only) and replaces each
/// frame's estimate of the main track with the one [`select_tracks`] chooses among the main
/// track and these.
fn choose_among_anchor_tracks(
    tracker: &mut Tracker,
    clip: &Clip,
    candidates: &[Mask],
    anchors: &[(usize, Pose)],
    estimates: &mut [Option<FrameEstimate>],
    cancelled: &dyn Fn() -> bool,
) -> Result<(), PerceptionError> {
    let n = estimates.len();
    let k = anchors.len();
    let mut followed: Vec<Vec<Option<(Pose, Comparison)>>> = vec![vec![None; n]; k];
    // Each track's last pose and the one of the frame before it (for the motion guess).
    let mut poses: Vec<Option<(Pose, Option<Pose>)>> = vec![None; k];
    // Forward: each track from its anchor frame on; then backward from the frame before it.
    let order = (0..n).map(|t| (t, true)).chain((0..n).rev().map(|t| (t, false)));
    for (t, forward) in order {
        if cancelled() {
            return Err(PerceptionError::Cancelled);
        }
        let mut active = Vec::new();
        for (a, &(index, pose)) in anchors.iter().enumerate() {
            let here = if forward { t >= index } else { t < index };
            if !here {
                continue;
            }
            if t == index || (!forward && t + 1 == index) {
                poses[a] = Some((pose, None));
            }
            if let Some(p) = poses[a] {
                active.push((a, p));
            }
        }
        if active.is_empty() {
            continue;
        }
        let (Some(frame), Some(mask)) = (clip.frames.get(t), candidates.get(t)) else {
            continue;
        };
        let starts: Vec<(Pose, Option<Pose>)> = active.iter().map(|&(_, p)| p).collect();
        for ((a, (last, _)), (pose, comparison)) in active.into_iter().zip(tracker.follow(frame, mask, &starts)?) {
            poses[a] = Some((pose, Some(last)));
            followed[a][t] = Some((pose, comparison));
        }
    }
    let mut tracks: Vec<Vec<Option<TrackFrame>>> = Vec::with_capacity(k + 1);
    tracks.push(
        estimates
            .iter()
            .map(|e| {
                e.as_ref().map(|e| TrackFrame {
                    pose: e.camera_from_tool,
                    rank: e.comparison.rank(),
                })
            })
            .collect(),
    );
    for track in &followed {
        tracks.push(
            track
                .iter()
                .map(|f| f.map(|(pose, c)| TrackFrame { pose, rank: c.rank() }))
                .collect(),
        );
    }
    let centroid = tracker.centroid();
    let dt = clip.frame_spacing();
    let (leap_cost, leap_m) = (tracker.config().leap_cost, tracker.config().leap_m_s * dt);
    let leap = |before: &Pose, after: &Pose| {
        let step = (after.transform_point(&centroid) - before.transform_point(&centroid)).norm();
        if step > leap_m { leap_cost } else { 0.0 }
    };
    let chosen = select_tracks(
        &tracks,
        tracker.config().switch_cost,
        &|a, b| tracker.pose_distance(a, b),
        &leap,
    );
    // Re-express each stretch of one track in the symmetric equivalent nearest the frame
    // before it, so that a switch does not flip a symmetric tool.
    let mut symmetry = Pose::identity();
    let mut last: Option<Pose> = None;
    for t in 0..n {
        let s = chosen[t];
        let switched = t > 0 && chosen[t - 1] != s;
        if switched {
            symmetry = Pose::identity();
        }
        let (pose, comparison) = if s == 0 {
            let Some(e) = estimates[t].as_ref() else { continue };
            (e.camera_from_tool, e.comparison)
        } else {
            let Some(f) = followed[s - 1][t] else { continue };
            f
        };
        if switched && let Some(previous) = last {
            symmetry = tracker.closest_symmetry(&pose, &previous);
        }
        let pose = pose * symmetry;
        last = Some(pose);
        if s == 0 && symmetry == Pose::identity() {
            continue;
        }
        let (Some(frame), Some(_)) = (clip.frames.get(t), candidates.get(t)) else {
            continue;
        };
        let registered = s > 0 && anchors[s - 1].0 == t;
        estimates[t] = Some(tracker.estimate_at(frame, pose, comparison, registered)?);
    }
    Ok(())
}

/// Scores a tracked clip against its ground truth (`None` without one). Errors are measured in
/// the camera frame over 1000 surface points of the mesh; the AUCs run from 0 to 10 cm.
pub fn score(clip: &Clip, tracked: &TrackedClip, tool: &ToolModel) -> Result<Option<ClipErrors>, PerceptionError> {
    let (preds, gts) = scored_frames(clip, tracked);
    if preds.is_empty() {
        return Ok(None);
    }
    let points = tool.mesh.sample_surface(1000, 11);
    errors_of(&preds, &gts, &points, &symmetries_of(tool)?).map(Some)
}

/// [`score`] for a mesh in a frame of its own (a mesh model's), against ground truth that is
/// of `truth_model` (the category's template): the one rigid transform that best aligns the
/// clip's tracked poses with the truth (least squares over the mesh's points on every frame, as a
/// trajectory is aligned before its absolute error is taken) carries the tracked poses into the
/// template's frame, and they are scored there on the template's points and symmetries. The
/// aligned mesh's distance from the template's surface is [`ClipErrors::mesh_error_m`]: the
/// alignment takes out any error the same on every frame, the shape's included, so the ADD-S
/// alone would not see a wrong mesh; the mesh is laid onto the template's surface from that
/// alignment ([`fit_surface`]) before its distance is taken.
pub fn score_aligned(
    clip: &Clip,
    tracked: &TrackedClip,
    tool: &ToolModel,
    truth_model: &ToolModel,
) -> Result<Option<ClipErrors>, PerceptionError> {
    let (preds, gts) = scored_frames(clip, tracked);
    if preds.is_empty() {
        return Ok(None);
    }
    let points = tool.mesh.sample_surface(1000, 11);
    let truth_from_tool = align_frames(&preds, &gts, &points);
    let tool_from_truth = truth_from_tool.inverse();
    let preds: Vec<Pose> = preds.iter().map(|p| *p * tool_from_truth).collect();
    let truth_points = truth_model.mesh.sample_surface(1000, 11);
    let mut errors = errors_of(&preds, &gts, &truth_points, &symmetries_of(truth_model)?)?;
    // The shape: the mesh laid onto the template from the clip's alignment, so that the
    // tracking's errors do not count in it.
    let fitted = fit_surface(&points, &truth_points, truth_from_tool);
    let aligned: Vec<nalgebra::Point3<f64>> = points.iter().map(|p| fitted.transform_point(p)).collect();
    errors.mesh_error_m = Some(surface_distance(&aligned, &truth_points));
    Ok(Some(errors))
}

/// The symmetric mean distance between two point samples of surfaces (m): each point's distance
/// to the nearest of the other sample, averaged over both.
pub fn surface_distance(a: &[nalgebra::Point3<f64>], b: &[nalgebra::Point3<f64>]) -> f64 {
    let one_way = |from: &[nalgebra::Point3<f64>], to: &[nalgebra::Point3<f64>]| {
        from.iter()
            .map(|p| {
                to.iter()
                    .map(|q| (p - q).norm_squared())
                    .fold(f64::INFINITY, f64::min)
                    .sqrt()
            })
            .sum::<f64>()
            / from.len().max(1) as f64
    };
    if a.is_empty() || b.is_empty() {
        return f64::NAN;
    }
    0.5 * (one_way(a, b) + one_way(b, a))
}

/// The transforms that leave `tool` looking the same, at 1° steps about continuous axes.
fn symmetries_of(tool: &ToolModel) -> Result<Vec<Pose>, PerceptionError> {
    tool.symmetry
        .transformations(1f64.to_radians())
        .map_err(|e| PerceptionError::Mesh {
            origin: tool.origin.clone(),
            message: format!("symmetry: {e}"),
        })
}

/// The tracked and true `camera_from_tool` of every frame with ground truth.
fn scored_frames(clip: &Clip, tracked: &TrackedClip) -> (Vec<Pose>, Vec<Pose>) {
    if clip.ground_truth.is_empty() {
        return (Vec::new(), Vec::new());
    }
    tracked
        .camera_from_tool
        .iter()
        .enumerate()
        .filter_map(|(index, pred)| Some((*pred, clip.ground_truth_in_camera(index)?)))
        .unzip()
}

fn errors_of(
    preds: &[Pose],
    gts: &[Pose],
    points: &[nalgebra::Point3<f64>],
    symmetries: &[Pose],
) -> Result<ClipErrors, PerceptionError> {
    let errors = metrics::evaluate_sequence(preds, gts, points, symmetries, 0.1)?;
    let median = |v: &[f64]| median(v.to_vec()).unwrap_or(f64::NAN);
    Ok(ClipErrors {
        mesh_error_m: None,
        mean_add_s_m: errors.add_s_m.iter().sum::<f64>() / errors.add_s_m.len() as f64,
        median_rotation_error_sym_deg: median(&errors.rotation_error_sym_deg),
        median_translation_error_m: median(&errors.translation_error_sym_m),
        errors,
    })
}

/// The rigid `truth_from_tool` that minimises `Σ_i Σ_p |preds[i]·p − truths[i]·X·p|²` over the
/// `points` of the tool (Kabsch on every `truths[i]⁻¹·preds[i]·p` against `p`): how a frame of
/// its own sits in the ground truth's frame, judged by the whole clip.
pub fn align_frames(preds: &[Pose], truths: &[Pose], points: &[nalgebra::Point3<f64>]) -> Pose {
    let moved = || {
        preds.iter().zip(truths).flat_map(move |(p, t)| {
            let truth_from_pred = t.inverse() * *p;
            points
                .iter()
                .map(move |x| (x.coords, truth_from_pred.transform_point(x).coords))
        })
    };
    kabsch(moved)
}

/// The rigid transform `T` that minimises `Σ |T·p − q|²` over the pairs `(p, q)` (given twice by
/// `pairs`, once for the centres and once for the cross-covariance); the identity for none.
fn kabsch<I>(pairs: impl Fn() -> I) -> Pose
where
    I: Iterator<Item = (nalgebra::Vector3<f64>, nalgebra::Vector3<f64>)>,
{
    use nalgebra::{Matrix3, Vector3};
    let (sum_p, sum_q, n) = pairs().fold((Vector3::zeros(), Vector3::zeros(), 0usize), |(a, b, n), (p, q)| {
        (a + p, b + q, n + 1)
    });
    if n == 0 {
        return Pose::identity();
    }
    let (mean_p, mean_q) = (sum_p / n as f64, sum_q / n as f64);
    let cross = pairs().fold(Matrix3::zeros(), |h, (p, q)| {
        h + (p - mean_p) * (q - mean_q).transpose()
    });
    let svd = cross.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Pose::identity();
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let rotation = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    let translation = mean_q - rotation * mean_p;
    Pose::from_rotation_matrix(translation, &rotation)
}

/// `points` laid onto the surface sampled by `target` from `start` (point-to-point ICP on the
/// nearest target point, 30 steps): `start` refined.
pub fn fit_surface(points: &[nalgebra::Point3<f64>], target: &[nalgebra::Point3<f64>], start: Pose) -> Pose {
    let nearest = |p: &nalgebra::Point3<f64>| {
        target
            .iter()
            .min_by(|a, b| (*a - p).norm_squared().total_cmp(&(*b - p).norm_squared()))
            .copied()
    };
    let mut pose = start;
    for _ in 0..30 {
        let pairs: Vec<_> = points
            .iter()
            .filter_map(|p| {
                let moved = pose.transform_point(p);
                nearest(&moved).map(|q| (p.coords, q.coords))
            })
            .collect();
        let next = kabsch(|| pairs.iter().copied());
        let change = (next.inverse() * pose).translation().norm() + (next.inverse() * pose).rotation().angle() * 0.1;
        pose = next;
        if change < 1e-7 {
            break;
        }
    }
    pose
}

/// The inputs named by `inputs`: files as episodes; a folder by its episodes (`*.mcap`,
/// sorted), else as a BOP scene (`scene_camera.json` and `rgb/`), else by the BOP scenes in it
/// (a BOP split such as `test/`), else as a folder of images.
pub fn expand_inputs(inputs: &[PathBuf]) -> Result<Vec<Input>, PerceptionError> {
    let mut out = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(input)
                .map_err(|source| PerceptionError::Io {
                    path: input.clone(),
                    source,
                })?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "mcap") && p.is_file())
                .collect();
            files.sort();
            if !files.is_empty() {
                out.extend(files.into_iter().map(Input::Episode));
                continue;
            }
            let import = |source: PathBuf, kind| Input::Import { source, kind };
            match InputKind::of(input) {
                Some(kind @ (InputKind::BopScene | InputKind::ImageFolder)) => out.push(import(input.clone(), kind)),
                _ => {
                    let scenes = bop_scenes(input);
                    if scenes.is_empty() {
                        return Err(PerceptionError::BadInput {
                            path: input.clone(),
                            message:
                                "no episodes (*.mcap), BOP scenes (scene_camera.json and rgb/) or images in this folder"
                                    .into(),
                        });
                    }
                    out.extend(scenes.into_iter().map(|s| import(s, InputKind::BopScene)));
                }
            }
        } else if input.is_file() && is_video(input) {
            out.push(Input::Import {
                source: input.clone(),
                kind: InputKind::Video,
            });
        } else if input.is_file() {
            out.push(Input::Episode(input.clone()));
        } else {
            return Err(PerceptionError::BadInput {
                path: input.clone(),
                message: "no such file or folder".into(),
            });
        }
    }
    Ok(out)
}

fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "clip".into())
}

/// The output file `<stem of input><suffix>` in `out_dir` (`.mcap`, `.scene_gt.json`, …).
fn output_file(out_dir: &Path, input: &Path, suffix: &str) -> PathBuf {
    out_dir.join(format!("{}{suffix}", stem(input)))
}

/// The summary file of the clip `input` in `out_dir`.
pub fn summary_path(out_dir: &Path, input: &Path) -> PathBuf {
    output_file(out_dir, input, ".pipeline.json")
}

/// Runs the pipeline on every episode of `inputs` into `out_dir`, in parallel over clips (one
/// unit of `progress` per clip). A clip that fails is reported and the others finish; clips
/// finished by an earlier run are skipped.
pub fn run(
    inputs: &[PathBuf],
    options: &RunOptions,
    config: &PipelineConfig,
    library: &ToolLibrary,
    out_dir: &Path,
    progress: &dyn Progress,
) -> Result<PipelineReport, PerceptionError> {
    config.validate()?;
    if options.segment_model.is_some() && options.mask_from.is_some() {
        return Err(PerceptionError::BadInput {
            path: options.mask_from.clone().unwrap_or_default(),
            message: "masks from a folder and a segmenter model are two segment stages: give one".into(),
        });
    }
    if let Some(model) = &options.segment_model {
        // Refused once, naming the file, rather than once per clip.
        TorchScriptSegmenter::load(model)?;
    }
    if let Some(model) = &options.mesh_model {
        if let MeshSource::File { path, .. } = &options.mesh {
            return Err(PerceptionError::BadInput {
                path: path.clone(),
                message: "a mesh file and a mesh model are two mesh stages: give one".into(),
            });
        }
        TorchScriptMesher::load(model)?;
    }
    options.track_models.check()?;
    let started = Instant::now();
    let files = expand_inputs(inputs)?;
    std::fs::create_dir_all(out_dir).map_err(|source| PerceptionError::Io {
        path: out_dir.to_owned(),
        source,
    })?;
    let mut names = BTreeMap::new();
    for f in &files {
        if let Some(earlier) = names.insert(stem(&f.episode(out_dir)), f.source().to_owned()) {
            return Err(PerceptionError::BadInput {
                path: f.source().to_owned(),
                message: format!(
                    "has the same name as {}: their outputs would collide",
                    earlier.display()
                ),
            });
        }
    }
    progress.begin("pixels to poses", files.len() as u64);
    let stop = AtomicBool::new(false);
    // Each clip's decision goes into the record as soon as the clip is done (one writer at a
    // time: the record is one file), so a run that is interrupted keeps the decisions of the
    // clips it finished; a clip read back from an earlier run gets its decision if the record
    // lacks it.
    let record = std::sync::Mutex::new(());
    let results: Vec<(PathBuf, ClipResult)> = files
        .par_iter()
        .map(|input| {
            let cancelled = || progress.cancelled() || stop.load(Ordering::Relaxed);
            let result = if cancelled() {
                Err(PerceptionError::Cancelled)
            } else {
                process_or_skip(input, options, config, library, out_dir, &cancelled)
            };
            let result = result.and_then(|(outcome, skipped)| {
                let _one = record.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                record_decision(out_dir, &outcome, skipped)?;
                Ok((outcome, skipped))
            });
            if matches!(result, Err(PerceptionError::Cancelled)) {
                stop.store(true, Ordering::Relaxed);
            }
            progress.advance(1);
            (input.source().to_owned(), result)
        })
        .collect();
    progress.end();
    let mut report = PipelineReport::default();
    for (input, result) in results {
        match result {
            Ok((outcome, true)) => report.skipped.push(outcome),
            Ok((outcome, false)) => report.processed.push(outcome),
            Err(e) => report.failed.push(ClipFailure {
                input,
                bad_input: e.is_bad_input(),
                error: e.to_string(),
            }),
        }
    }
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}

/// Writes a clip's automatic decision into the folder's verification record: never over a
/// person's review; for a clip read back from an earlier run (`skipped`) only when the record
/// has no entry for it.
fn record_decision(out_dir: &Path, outcome: &ClipOutcome, skipped: bool) -> Result<(), PerceptionError> {
    let Some(name) = outcome.output.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return Ok(());
    };
    let existing = crate::episode::dataset::read_sidecar(out_dir)?;
    match existing.get(&name) {
        Some(_) if skipped => return Ok(()),
        Some(entry) if !entry.note.starts_with("auto:") => return Ok(()),
        _ => {}
    }
    crate::episode::dataset::set_verification(out_dir, &name, outcome.decision, &outcome.note)?;
    Ok(())
}

/// Decides every clip of the pipeline output folder `out_dir` again under `config`'s `[qc]`
/// thresholds, without tracking it again: each `<stem>.pipeline.json` with its episode's
/// `/tool/pose` and `/quality` records and its `<stem>.tool.obj` (the jumps are found anew from
/// the poses, the rest of the quality read back). The summaries and the folder's verification
/// record are rewritten; a person's review is never overwritten. Clips that cannot be read are
/// reported in `failed` and the others are decided.
pub fn redecide(out_dir: &Path, config: &PipelineConfig) -> Result<PipelineReport, PerceptionError> {
    config.validate()?;
    let started = Instant::now();
    let entries = std::fs::read_dir(out_dir).map_err(|source| PerceptionError::Io {
        path: out_dir.to_owned(),
        source,
    })?;
    let mut summaries: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().ends_with(".pipeline.json"))
        .collect();
    summaries.sort();
    if summaries.is_empty() {
        return Err(PerceptionError::BadInput {
            path: out_dir.to_owned(),
            message: "no <clip>.pipeline.json here: not a `p2pt pipeline run` output folder".into(),
        });
    }
    let mut report = PipelineReport::default();
    for summary in summaries {
        match redecide_clip(out_dir, &summary, config) {
            Ok(outcome) => report.processed.push(outcome),
            Err(e) => report.failed.push(ClipFailure {
                input: summary.clone(),
                error: e.to_string(),
                bad_input: e.is_bad_input(),
            }),
        }
    }
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}

fn redecide_clip(out_dir: &Path, summary: &Path, config: &PipelineConfig) -> Result<ClipOutcome, PerceptionError> {
    let bad = |path: &Path, message: String| PerceptionError::BadInput {
        path: path.to_owned(),
        message,
    };
    let text = std::fs::read_to_string(summary).map_err(|source| PerceptionError::Io {
        path: summary.to_owned(),
        source,
    })?;
    let mut outcome: ClipOutcome =
        serde_json::from_str(&text).map_err(|e| bad(summary, format!("not a clip summary: {e}")))?;
    let name = summary
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = name.trim_end_matches(".pipeline.json");
    let episode = out_dir.join(format!("{stem}.mcap"));
    let reader = EpisodeReader::open(&episode)?;
    let mut poses: Vec<(f64, Pose)> = Vec::new();
    let mut frames: Vec<(f64, FrameQuality)> = Vec::new();
    for record in reader.records() {
        match record? {
            Record::ToolPose {
                t,
                frame_from_tool,
                ground_truth: false,
                ..
            } => poses.push((t, frame_from_tool)),
            Record::Quality { t, values } => frames.push((t, FrameQuality::from_values(&values))),
            _ => {}
        }
    }
    // An episode's own `/quality` (a robot episode's success values) comes after its last frame
    // and has no pose: only the per-frame records at a pose's time are the tracker's.
    let at_pose = |t: f64| poses.iter().any(|(s, _)| (s - t).abs() < 5e-4);
    frames.retain(|(t, _)| at_pose(*t));
    if poses.is_empty() || frames.len() != poses.len() {
        return Err(bad(
            &episode,
            format!(
                "{} tracked poses on /tool/pose and {} /quality records at their times: not a pipeline output",
                poses.len(),
                frames.len()
            ),
        ));
    }
    poses.sort_by(|a, b| a.0.total_cmp(&b.0));
    frames.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mesh_path = out_dir.join(format!("{stem}.tool.obj"));
    let mesh = crate::mesh::load_mesh(&mesh_path, crate::mesh::LengthUnit::Metre)?;
    let centroid = mesh
        .surface_centroid()
        .ok_or_else(|| bad(&mesh_path, "the tracked mesh has no area".into()))?;
    let dt = median(poses.windows(2).map(|w| w[1].0 - w[0].0).collect()).unwrap_or(1.0 / 30.0);
    let pose_list: Vec<Pose> = poses.iter().map(|(_, p)| *p).collect();
    let mut quality: Vec<FrameQuality> = frames.into_iter().map(|(_, q)| q).collect();
    fill_jumps(&pose_list, &centroid, dt, &config.qc, &mut quality);
    outcome.quality = ClipQuality::of(&quality);
    (outcome.decision, outcome.note) = decide(config, &outcome.quality, outcome.rgb_only);
    let text = serde_json::to_string_pretty(&outcome).map_err(|e| bad(summary, e.to_string()))?;
    crate::outputs::write_atomic(summary, text.as_bytes())?;
    record_decision(out_dir, &outcome, false)?;
    Ok(outcome)
}

/// The automatic decision on a clip's quality: `[qc]`'s, and without depth never an acceptance.
fn decide(config: &PipelineConfig, quality: &ClipQuality, rgb_only: bool) -> (Verification, String) {
    let (mut decision, mut note) = config.qc.decide(quality);
    if rgb_only && decision == Verification::Accepted {
        // The RGB-only tracker's confidence (an outline on image edges) is high on wrong poses
        // too: without depth no clip is accepted unseen.
        decision = Verification::NeedsReview;
        note = format!("{note}; RGB-only: a person reviews it");
    }
    (decision, note)
}

/// A clip's outcome and whether it was read back from an earlier run, or its error.
type ClipResult = Result<(ClipOutcome, bool), PerceptionError>;

/// The clip's outcome: read back when an earlier run finished it (`true`), else processed
/// (imported first when it is not an episode).
fn process_or_skip(
    input: &Input,
    options: &RunOptions,
    config: &PipelineConfig,
    library: &ToolLibrary,
    out_dir: &Path,
    cancelled: &dyn Fn() -> bool,
) -> ClipResult {
    let episode = input.episode(out_dir);
    let summary = summary_path(out_dir, &episode);
    let output = output_file(out_dir, &episode, ".mcap");
    if summary.is_file() && output.is_file() {
        let text = std::fs::read_to_string(&summary).map_err(|source| PerceptionError::Io {
            path: summary.clone(),
            source,
        })?;
        if let Ok(outcome) = serde_json::from_str::<ClipOutcome>(&text) {
            return Ok((outcome, true));
        }
        tracing::warn!(path = %summary.display(), "unreadable summary: the clip is processed again");
    }
    // An interrupted earlier run may have left a partial episode: it is redone.
    for stale in [&output, &summary] {
        if stale.exists() {
            std::fs::remove_file(stale).map_err(|source| PerceptionError::Io {
                path: stale.to_path_buf(),
                source,
            })?;
        }
    }
    let imported = match input {
        Input::Episode(_) => None,
        Input::Import { source, kind } => Some(import(source, *kind, options, &episode)?),
    };
    let result = process(
        &episode,
        imported.as_ref(),
        options,
        config,
        library,
        out_dir,
        cancelled,
    );
    if result.is_err() && output.exists() {
        let _ = std::fs::remove_file(&output);
    }
    Ok((result?, false))
}

/// The segment stage `options` and `config` ask for on `clip`: masks from a folder, an exported
/// model, or the built-in segmenter of depth (colour without depth); on a robot episode with the
/// built-in one, the robot's own pixels are left out.
fn segmenter_for(
    input: &Path,
    clip: &Clip,
    frame_names: &[String],
    options: &RunOptions,
    config: &PipelineConfig,
) -> Result<Box<dyn Segmenter>, PerceptionError> {
    let mut segmenter: Box<dyn Segmenter> = match (&options.mask_from, &options.segment_model) {
        (Some(dir), _) => Box::new(MaskFolder::new(dir, frame_names.to_vec())?),
        (None, Some(model)) => Box::new(TorchScriptSegmenter::load(model)?),
        (None, None) if !clip.has_depth() => Box::new(ColourSegmenter::new(config.segment_rgb.clone())?),
        (None, None) => Box::new(DepthSegmenter::new(config.segment.clone())?),
    };
    // A robot episode: the arm and gripper, rendered at the recorded joint angles, are not the
    // tool (the built-in segmenter would take them for it; masks given are the user's).
    if clip.robot.iter().any(Option::is_some) && options.mask_from.is_none() && options.segment_model.is_none() {
        let assets = crate::sim::world::SimAssets::load().map_err(|e| PerceptionError::BadInput {
            path: input.to_owned(),
            message: format!("a robot episode, but the robot's model cannot be loaded to filter it out: {e}"),
        })?;
        let filter = super::online::RobotSelfFilter::new(assets)?;
        segmenter = Box::new(super::online::WithoutRobot::new(segmenter, filter, clip.robot.clone()));
    }
    Ok(segmenter)
}

/// The mesh stage of an exported model: of the first `frames` frames of `clip`, the one with the
/// most tool pixels goes to the model with its mask, and the mesh it gives in that frame's camera
/// frame is moved to its surface centroid (the camera's axes kept) to be the tool frame. No
/// symmetry is known of it.
pub fn model_mesh(
    model: &Path,
    clip: &Clip,
    segmenter: &mut dyn Segmenter,
    frames: usize,
) -> Result<ToolModel, PerceptionError> {
    let mut mesher = TorchScriptMesher::load(model)?;
    let count = frames.clamp(1, clip.frames.len().max(1));
    let keyframes = clip.frames.get(..count).unwrap_or(&clip.frames);
    segmenter.prepare(&clip.frames, &clip.intrinsics)?;
    let mut best: Option<(usize, Mask, usize)> = None;
    for (index, frame) in keyframes.iter().enumerate() {
        let (mask, _) = segmenter.segment(index, frame, &clip.intrinsics)?;
        let area = mask.data.iter().filter(|&&m| m).count();
        if area > best.as_ref().map_or(0, |b| b.2) {
            best = Some((index, mask, area));
        }
    }
    let Some((index, mask, _)) = best else {
        return Err(PerceptionError::BadInput {
            path: clip.path.clone(),
            message: format!(
                "no tool pixels on the first {count} frames ([mesh] model_frames): the mesh model has nothing to reconstruct"
            ),
        });
    };
    if mask.data.len() != clip.width() * clip.height() {
        return Err(PerceptionError::BadInput {
            path: clip.path.clone(),
            message: format!(
                "frame {index}: the segment stage's mask has {} pixels, the frame {}×{}",
                mask.data.len(),
                clip.width(),
                clip.height()
            ),
        });
    }
    let in_camera = mesher.mesh(index, &clip.frames[index], &mask, &clip.intrinsics)?;
    let bad = |message: String| PerceptionError::Mesh {
        origin: model.display().to_string(),
        message,
    };
    let centroid = in_camera
        .surface_centroid()
        .ok_or_else(|| bad(format!("frame {index}: the mesh has no area")))?;
    if centroid.z <= 0.0 {
        return Err(bad(format!(
            "frame {index}: the mesh's centre is at z = {:.3} m, behind the camera (the contract is the frame's camera frame: x right, y down, z forward, metres)",
            centroid.z
        )));
    }
    let camera_from_tool = Pose::from_translation(centroid.x, centroid.y, centroid.z);
    let mesh = in_camera.transformed(&camera_from_tool.inverse());
    checked(ToolModel {
        origin: format!("{} (frame {index})", mesher.name()),
        category: None,
        mesh,
        symmetry: Symmetry::none(),
    })
}

/// Imports a BOP scene or image folder into `episode` (over a partial earlier import).
fn import(source: &Path, kind: InputKind, options: &RunOptions, episode: &Path) -> Result<Imported, PerceptionError> {
    let what = match kind {
        InputKind::BopScene => "a BOP scene",
        InputKind::Video => "a video",
        _ => "a folder of images",
    };
    let tool = match (options.import.tool, &options.mesh) {
        (Some(tool), _) | (None, &MeshSource::Template(Some(tool))) => tool,
        (None, _) => {
            return Err(PerceptionError::BadInput {
                path: source.to_owned(),
                message: format!(
                    "{what} names no tool category: give --tool or --prompt (the categories are {})",
                    ToolCategory::ALL
                        .iter()
                        .map(|c| c.name())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            });
        }
    };
    let settings = ImportSettings {
        tool,
        instruction: String::new(),
        fps: options.import.fps.unwrap_or(30.0),
        object_id: options.import.object_id,
        intrinsics: options.import.intrinsics,
    };
    if let Some(dir) = episode.parent() {
        std::fs::create_dir_all(dir).map_err(|source| PerceptionError::Io {
            path: dir.to_owned(),
            source,
        })?;
    }
    if episode.exists() {
        std::fs::remove_file(episode).map_err(|source| PerceptionError::Io {
            path: episode.to_owned(),
            source,
        })?;
    }
    let result = match kind {
        InputKind::BopScene => import_bop_scene(source, &settings, episode),
        InputKind::Video => import_video(source, &settings, episode),
        _ => import_image_folder(source, &settings, episode),
    };
    if result.is_err() && episode.exists() {
        let _ = std::fs::remove_file(episode);
    }
    result
}

fn process(
    input: &Path,
    imported: Option<&Imported>,
    options: &RunOptions,
    config: &PipelineConfig,
    library: &ToolLibrary,
    out_dir: &Path,
    cancelled: &dyn Fn() -> bool,
) -> Result<ClipOutcome, PerceptionError> {
    let started = Instant::now();
    let mut clip = Clip::read(input, options.camera.as_deref())?;
    let read_s = started.elapsed().as_secs_f64();
    if options.rgb_only || !clip.has_depth() {
        // Depth on some frames only is not used either: one tracker follows the whole clip.
        for frame in &mut clip.frames {
            frame.depth = None;
        }
    }
    let frame_names = match imported {
        Some(i) if i.frame_names.len() == clip.frames.len() => i.frame_names.clone(),
        _ => MaskFolder::numbered(clip.frames.len()),
    };
    let mut segmenter = segmenter_for(input, &clip, &frame_names, options, config)?;
    let template = match &options.mesh_model {
        Some(model) => {
            // A segmenter of its own: the track's sees the clip from its first frame.
            let mut keyframe_segmenter = segmenter_for(input, &clip, &frame_names, options, config)?;
            model_mesh(model, &clip, keyframe_segmenter.as_mut(), config.mesh.model_frames)?
        }
        None => options.mesh.load(library, clip.meta.tool)?,
    };
    let mut tool = template.clone();
    let mut tracked = track_clip(
        &clip,
        &tool,
        segmenter.as_mut(),
        config,
        &options.track_models,
        cancelled,
    )?;
    // The mesh stage's fit: the template's scale from the first pass's depth, then a second pass
    // with the scaled template, kept when it tracks at least as confidently.
    let mut scale_fit = None;
    if config.mesh.fit_scale && clip.has_depth() && tool.category.is_some() {
        let confidence: Vec<f64> = tracked.quality.iter().map(|q| q.confidence).collect();
        scale_fit = fit_scale(
            &clip.frames,
            &clip.intrinsics,
            &tool,
            &tracked.camera_from_tool,
            &confidence,
            &tracked.candidates,
            &config.track,
            &config.mesh,
        )?;
        if let Some(fit) = scale_fit.filter(|f| (f.scale - 1.0).abs() > config.mesh.min_change) {
            let resized = scaled(&tool, fit.scale);
            let mut again = track_clip(
                &clip,
                &resized,
                segmenter.as_mut(),
                config,
                &options.track_models,
                cancelled,
            )?;
            let mean =
                |t: &TrackedClip| t.quality.iter().map(|q| q.confidence).sum::<f64>() / t.quality.len().max(1) as f64;
            again.times.segment_s += tracked.times.segment_s;
            again.times.track_s += tracked.times.track_s;
            if mean(&again) >= mean(&tracked) {
                tracked = again;
                tool = resized;
            } else {
                tracked.times = again.times;
            }
        }
    }
    tracked.times.read_s = read_s;
    // Scored on the mesh the ground truth is of: a scaled template's points would scale the
    // errors with it. A model's mesh is in a frame of its own: its ground truth is the
    // template's, moved by the one rigid transform that best aligns the clip.
    let errors = match options.mesh_model {
        Some(_) if !clip.ground_truth.is_empty() => {
            let truth_model = MeshSource::Template(None).load(library, clip.meta.tool)?;
            score_aligned(&clip, &tracked, &template, &truth_model)?
        }
        Some(_) => None,
        None => score(&clip, &tracked, &template)?,
    };
    let started = Instant::now();
    let output = output_file(out_dir, input, ".mcap");
    write_episode(&clip, &tracked, &output)?;
    // BOP keys are frame ids: the frame's name when it is a number (an imported BOP scene's own
    // ids, an episode's `<index:06>`), else its index.
    let keys: Vec<u64> = frame_names
        .iter()
        .enumerate()
        .map(|(i, name)| name.parse().unwrap_or(i as u64))
        .collect();
    write_scene_gt(
        &output_file(out_dir, input, ".scene_gt.json"),
        &keys,
        imported.and_then(|i| i.object_id).unwrap_or(1),
        &tracked.camera_from_tool,
    )?;
    crate::mesh::write_obj(&tool.mesh, output_file(out_dir, input, ".tool.obj"))?;
    tracked.times.write_s = started.elapsed().as_secs_f64();
    let quality = ClipQuality::of(&tracked.quality);
    let (decision, note) = decide(config, &quality, !clip.has_depth());
    let outcome = ClipOutcome {
        input: input.to_owned(),
        output,
        category: clip.meta.tool,
        mesh: tool.origin.clone(),
        rgb_only: !clip.has_depth(),
        scale_fit,
        quality,
        decision,
        note,
        errors,
        times: tracked.times,
    };
    let text = serde_json::to_string_pretty(&outcome).map_err(|e| PerceptionError::BadInput {
        path: input.to_owned(),
        message: e.to_string(),
    })?;
    crate::outputs::write_atomic(&summary_path(out_dir, input), text.as_bytes())?;
    Ok(outcome)
}

/// Writes the input's records plus the tracked mask, pose and quality of each frame, in time
/// order, to `output` (which must not exist).
pub fn write_episode(clip: &Clip, tracked: &TrackedClip, output: &Path) -> Result<(), PerceptionError> {
    let reader = EpisodeReader::open(&clip.path)?;
    let mut meta = reader.meta().clone();
    meta.verification = Verification::NeedsReview;
    let writer = EpisodeWriter::create(output, &meta, WriterOptions::deterministic())?;
    let image_topic = format!("/camera/{}/image", clip.camera);
    let mut next = 0usize;
    for record in reader.records() {
        let record = record?;
        let is_frame = record.topic() == image_topic;
        let t = record.time();
        // Records the pipeline writes itself are not copied (a clip tracked twice).
        let ours = matches!(
            &record,
            Record::ToolPose {
                ground_truth: false,
                ..
            } | Record::Quality { .. }
        ) || matches!(&record, Record::Mask { camera, .. } if *camera == clip.camera);
        if !ours {
            writer.write(record)?;
        }
        if is_frame
            && let Some(frame) = clip.frames.get(next)
            && (frame.t - t).abs() < 1e-9
        {
            write_frame(clip, tracked, next, &writer)?;
            next += 1;
        }
    }
    writer.finish()?;
    Ok(())
}

fn write_frame(
    clip: &Clip,
    tracked: &TrackedClip,
    index: usize,
    writer: &EpisodeWriter,
) -> Result<(), PerceptionError> {
    let (Some(frame), Some(pose), Some(quality), Some(mask)) = (
        clip.frames.get(index),
        tracked.camera_from_tool.get(index),
        tracked.quality.get(index),
        tracked.masks.get(index),
    ) else {
        return Ok(());
    };
    let t = frame.t;
    let png = mask.to_png().map_err(|e| PerceptionError::BadInput {
        path: clip.path.clone(),
        message: format!("mask PNG: {e}"),
    })?;
    writer.write(Record::Mask {
        t,
        camera: clip.camera.clone(),
        png,
    })?;
    let (frame_id, frame_from_tool) = match &frame.world_from_camera {
        Some(world_from_camera) => ("world".to_owned(), world_from_camera * pose),
        None => (format!("{}_optical", clip.camera), *pose),
    };
    writer.write(Record::ToolPose {
        t,
        frame: frame_id,
        frame_from_tool,
        ground_truth: false,
    })?;
    writer.write(Record::Quality {
        t,
        values: quality.values(),
    })?;
    Ok(())
}

/// One BOP `scene_gt` entry.
#[derive(Debug, Serialize)]
struct SceneGt {
    obj_id: u32,
    #[serde(rename = "cam_R_m2c")]
    cam_r_m2c: [f64; 9],
    cam_t_m2c: [f64; 3],
}

/// Writes `camera_from_tool` per frame in BOP's `scene_gt.json` layout, keyed by `frame_ids`
/// (one per pose), as object `obj_id`.
pub fn write_scene_gt(
    path: &Path,
    frame_ids: &[u64],
    obj_id: u32,
    camera_from_tool: &[Pose],
) -> Result<(), PerceptionError> {
    let mut entries = BTreeMap::new();
    for (&i, pose) in frame_ids.iter().zip(camera_from_tool) {
        let (cam_r_m2c, cam_t_m2c) = to_bop(pose);
        let entry = SceneGt {
            obj_id,
            cam_r_m2c,
            cam_t_m2c,
        };
        entries.insert(i, vec![entry]);
    }
    // BOP keys are frame ids as strings, in numeric order.
    let map: serde_json::Map<String, serde_json::Value> = entries
        .into_iter()
        .map(|(i, e)| (i.to_string(), serde_json::to_value(e).unwrap_or_default()))
        .collect();
    let text = serde_json::to_string(&map).map_err(|e| PerceptionError::BadInput {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    crate::outputs::write_atomic(path, text.as_bytes())?;
    Ok(())
}

/// Per category: clips, decisions and (with ground truth) the ADD-S / ADD AUC over all frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CategoryRow {
    /// Category; `None` in the row of all clips.
    pub category: Option<ToolCategory>,
    /// Clips.
    pub clips: usize,
    /// Accepted automatically.
    pub accepted: usize,
    /// Left for review.
    pub review: usize,
    /// Rejected automatically.
    pub rejected: usize,
    /// Rejected over clips.
    pub discard_rate: f64,
    /// The paper's discard rate for this category, where it gives one.
    pub paper_discard_rate: Option<f64>,
    /// ADD-S AUC 0–10 cm over the category's frames (with ground truth).
    pub add_s_auc: Option<f64>,
    /// ADD AUC 0–10 cm.
    pub add_auc: Option<f64>,
    /// Median symmetry-aware rotation error (deg).
    pub median_rotation_error_deg: Option<f64>,
    /// Median translation error (cm).
    pub median_translation_error_cm: Option<f64>,
}

/// The paper's discard rate of a category: 27% overall, cups 19%, screwdrivers 37.9%.
pub fn paper_discard_rate(category: Option<ToolCategory>) -> Option<f64> {
    match category {
        None => Some(0.27),
        Some(ToolCategory::Cup) => Some(0.19),
        Some(ToolCategory::Screwdriver) => Some(0.379),
        Some(_) => None,
    }
}

/// The rows of the discard / accuracy table, one per category present, and the total.
pub fn category_table(clips: &[&ClipOutcome]) -> Result<(Vec<CategoryRow>, CategoryRow), PerceptionError> {
    let mut by: BTreeMap<usize, Vec<&ClipOutcome>> = BTreeMap::new();
    for c in clips {
        let index = ToolCategory::ALL.iter().position(|k| *k == c.category).unwrap_or(0);
        by.entry(index).or_default().push(c);
    }
    let mut rows = Vec::new();
    for (index, group) in &by {
        let category = ToolCategory::ALL.get(*index).copied().unwrap_or(ToolCategory::Hammer);
        rows.push(row(Some(category), group, paper_discard_rate(Some(category)))?);
    }
    let total = row(None, clips, paper_discard_rate(None))?;
    Ok((rows, total))
}

fn row(
    category: Option<ToolCategory>,
    clips: &[&ClipOutcome],
    paper: Option<f64>,
) -> Result<CategoryRow, PerceptionError> {
    let count = |s: Verification| clips.iter().filter(|c| c.decision == s).count();
    let mut add_s = Vec::new();
    let mut add = Vec::new();
    let mut rot = Vec::new();
    let mut trans = Vec::new();
    for c in clips {
        if let Some(e) = &c.errors {
            add_s.extend(&e.errors.add_s_m);
            add.extend(&e.errors.add_m);
            rot.extend(&e.errors.rotation_error_sym_deg);
            // Symmetry-aware where the report has it (older reports have only the plain one).
            if e.errors.translation_error_sym_m.is_empty() {
                trans.extend(&e.errors.translation_error_m);
            } else {
                trans.extend(&e.errors.translation_error_sym_m);
            }
        }
    }
    let rejected = count(Verification::Rejected);
    Ok(CategoryRow {
        category,
        clips: clips.len(),
        accepted: count(Verification::Accepted),
        review: count(Verification::NeedsReview),
        rejected,
        discard_rate: if clips.is_empty() {
            0.0
        } else {
            rejected as f64 / clips.len() as f64
        },
        paper_discard_rate: paper,
        add_s_auc: if add_s.is_empty() {
            None
        } else {
            Some(metrics::auc(&add_s, 0.1)?)
        },
        add_auc: if add.is_empty() {
            None
        } else {
            Some(metrics::auc(&add, 0.1)?)
        },
        median_rotation_error_deg: median(rot),
        median_translation_error_cm: median(trans).map(|m| m * 100.0),
    })
}

/// One line per clip.
pub fn clip_table(report: &PipelineReport) -> String {
    let mut s = String::from(
        "clip                                   category     frames  decision      conf  lost%  ADD-S AUC  track fps\n",
    );
    for (c, skipped) in report
        .processed
        .iter()
        .map(|c| (c, false))
        .chain(report.skipped.iter().map(|c| (c, true)))
    {
        let name = c
            .input
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let auc = c
            .errors
            .as_ref()
            .map(|e| format!("{:.3}", e.errors.auc_add_s))
            .unwrap_or_else(|| "-".into());
        let fps = if c.times.track_s > 0.0 {
            c.times.frames as f64 / c.times.track_s
        } else {
            0.0
        };
        s.push_str(&format!(
            "{name:<38} {:<12} {:>6}  {:<12} {:>5.2} {:>6.1} {:>10} {:>10.1}{}\n",
            c.category.name(),
            c.quality.frames,
            decision_name(c.decision),
            c.quality.mean_confidence,
            100.0 * c.quality.lost_fraction,
            auc,
            fps,
            if skipped { "  (earlier run)" } else { "" }
        ));
    }
    for f in &report.failed {
        s.push_str(&format!("FAILED {}\n", f.error));
    }
    s
}

fn decision_name(v: Verification) -> &'static str {
    match v {
        Verification::Accepted => "accepted",
        Verification::NeedsReview => "needs-review",
        Verification::Rejected => "rejected",
    }
}

/// The per-category table: decisions, discard rate next to the paper's, accuracy.
pub fn category_table_text(rows: &[CategoryRow], total: &CategoryRow) -> String {
    let mut s = String::from(
        "\ncategory     clips  accept  review  reject  discard  paper   ADD-S AUC  ADD AUC  rot° (med)  trans cm (med)\n",
    );
    let opt = |v: Option<f64>, p: usize| v.map(|x| format!("{x:.p$}")).unwrap_or_else(|| "-".into());
    let line = |name: &str, r: &CategoryRow| {
        format!(
            "{name:<12} {:>5} {:>7} {:>7} {:>7} {:>7.0}% {:>6} {:>10} {:>8} {:>11} {:>15}\n",
            r.clips,
            r.accepted,
            r.review,
            r.rejected,
            100.0 * r.discard_rate,
            r.paper_discard_rate
                .map(|p| format!("{:.0}%", 100.0 * p))
                .unwrap_or_else(|| "-".into()),
            opt(r.add_s_auc, 3),
            opt(r.add_auc, 3),
            opt(r.median_rotation_error_deg, 1),
            opt(r.median_translation_error_cm, 2),
        )
    };
    for r in rows {
        s.push_str(&line(r.category.map_or("all", ToolCategory::name), r));
    }
    s.push_str(&line("all", total));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_surface_distance_is_zero_on_one_surface_and_grows_with_a_shift() {
        let mesh = crate::mesh::primitives::box_mesh([0.2, 0.03, 0.02]).unwrap();
        let a = mesh.sample_surface(800, 1);
        let b = mesh.sample_surface(800, 2);
        let same = surface_distance(&a, &a);
        let resampled = surface_distance(&a, &b);
        let shifted: Vec<_> = b.iter().map(|p| p + nalgebra::Vector3::new(0.0, 0.0, 0.01)).collect();
        let off = surface_distance(&a, &shifted);
        assert_eq!(same, 0.0);
        assert!(resampled < 0.003, "{resampled}");
        assert!(off > 0.004 && off < 0.011, "{off}");
        assert!(surface_distance(&a, &[]).is_nan());
        // Laid back onto the surface, the shifted sample is as near as a resampling.
        let fitted = fit_surface(&shifted, &a, Pose::identity());
        let back: Vec<_> = shifted.iter().map(|p| fitted.transform_point(p)).collect();
        let refit = surface_distance(&back, &a);
        assert!(refit < resampled + 0.0005, "{refit} against {resampled}");
        assert!(
            (fitted.translation().z + 0.01).abs() < 0.002,
            "{:?}",
            fitted.translation()
        );
    }

    #[test]
    fn the_frames_of_a_clip_are_aligned_by_the_one_transform_between_them() {
        use nalgebra::{UnitQuaternion, Vector3};
        // A mesh frame of its own: truth_from_tool, tracked with a little noise per frame.
        let truth_from_tool = Pose::from_parts(
            Vector3::new(0.03, -0.05, 0.11),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.4, -1.9, 0.7)),
        );
        let points: Vec<nalgebra::Point3<f64>> = (0..50)
            .map(|i| {
                let f = f64::from(i);
                nalgebra::Point3::new(0.1 * (f * 0.37).sin(), 0.02 * (f * 1.3).cos(), 0.01 * (f * 0.7).sin())
            })
            .collect();
        let truths: Vec<Pose> = (0..20)
            .map(|i| {
                let f = f64::from(i);
                Pose::from_parts(
                    Vector3::new(0.1 * f.sin(), 0.05 * f, 0.6 + 0.01 * f),
                    UnitQuaternion::from_scaled_axis(Vector3::new(0.1 * f, 0.3, -0.05 * f)),
                )
            })
            .collect();
        let noise = |i: usize| {
            let f = i as f64;
            Pose::from_parts(
                Vector3::new(
                    0.001 * (3.0 * f).sin(),
                    0.001 * (5.0 * f).cos(),
                    -0.001 * (7.0 * f).sin(),
                ),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.004 * (2.0 * f).cos(), 0.0, 0.003 * f.sin())),
            )
        };
        let preds: Vec<Pose> = truths
            .iter()
            .enumerate()
            .map(|(i, t)| *t * truth_from_tool * noise(i))
            .collect();
        let found = align_frames(&preds, &truths, &points);
        let off = found.inverse() * truth_from_tool;
        assert!(off.translation().norm() < 1e-3, "{:?}", off.translation());
        assert!(off.rotation().angle() < 3e-3, "{}", off.rotation().angle());
        // Exact poses give the transform exactly; a turned frame is not mistaken for a mirror.
        let exact: Vec<Pose> = truths.iter().map(|t| *t * truth_from_tool).collect();
        let found = align_frames(&exact, &truths, &points);
        let off = found.inverse() * truth_from_tool;
        assert!(off.translation().norm() < 1e-9 && off.rotation().angle() < 1e-7);
        assert!(found.rotation_matrix().determinant() > 0.0);
    }

    #[test]
    fn the_shipped_config_holds_the_defaults_and_names_a_bad_online_value() {
        let path = crate::assets::asset_path("configs/pipeline.toml");
        let shipped = PipelineConfig::from_file(&path).unwrap();
        assert_eq!(
            shipped,
            PipelineConfig::default(),
            "{} and the defaults differ",
            path.display()
        );
        // The online tracker's search is narrower than the pipeline's, and a zero is refused by name.
        assert!(shipped.online.seeds < shipped.track.seeds && shipped.online.refine_top < shipped.track.refine_top);
        let bad: PipelineConfig = toml::from_str("[online]\nrefine_top = 0\n").unwrap();
        let message = bad.validate().unwrap_err().to_string();
        assert!(message.contains("online.refine_top"), "{message}");
        let bad: PipelineConfig = toml::from_str("[online]\ntight_occluder_m = 0.5\n").unwrap();
        let message = bad.validate().unwrap_err().to_string();
        assert!(message.contains("online.tight_occluder_m"), "{message}");
        let bad: PipelineConfig = toml::from_str("[track]\noccluder_gate_fraction = 2.0\n").unwrap();
        let message = bad.validate().unwrap_err().to_string();
        assert!(message.contains("track.occluder_gate_fraction"), "{message}");
        let bad: PipelineConfig = toml::from_str("[track]\ntight_occluder_m = -0.001\n").unwrap();
        let message = bad.validate().unwrap_err().to_string();
        assert!(message.contains("track.tight_occluder_m"), "{message}");
        let bad: PipelineConfig = toml::from_str("[track]\nborder_floor = 1.5\n").unwrap();
        let message = bad.validate().unwrap_err().to_string();
        assert!(message.contains("track.border_floor"), "{message}");
        let bad: PipelineConfig = toml::from_str("[track]\nseed_spacing_m = 0.0\n").unwrap();
        let message = bad.validate().unwrap_err().to_string();
        assert!(message.contains("track.seed_spacing_m"), "{message}");
        // The paper-mix config is the shipped one with the tracker's three settings its figures
        // were measured with, and the segment and seed settings of that day pinned
        // (docs/pipeline.md).
        let paper_mix =
            PipelineConfig::from_file(&crate::assets::asset_path("configs/pipeline_paper_mix.toml")).unwrap();
        let mut expected = PipelineConfig::default();
        expected.track.motion_guess = true;
        expected.track.occluder_m = 0.0065;
        expected.track.occluder_gate_fraction = 0.0;
        expected.segment.diagonal_neighbours = false;
        expected.segment.background_quantile = 0.9;
        expected.track.seeds = 12;
        expected.track.seed_spacing_m = 1.0;
        expected.track.tight_occluder_m = 0.0;
        expected.track.flip_top = 0;
        expected.track.leap_cost = 0.0;
        assert_eq!(paper_mix, expected);
        // The all-categories config is the shipped one with the residual weighting and three
        // hypotheses per anchor frame.
        let all =
            PipelineConfig::from_file(&crate::assets::asset_path("configs/pipeline_all_categories.toml")).unwrap();
        let mut expected = PipelineConfig::default();
        expected.track.match_sigma_m = 0.003;
        expected.track.anchor_hypotheses = 3;
        expected.track.tight_occluder_m = 0.0;
        expected.track.flip_top = 0;
        expected.track.leap_cost = 0.0;
        assert_eq!(all, expected);
        for (toml, field) in [
            ("[track]\nmatch_sigma_m = 0.02\n", "track.match_sigma_m"),
            ("[track]\nanchor_hypotheses = 0\n", "track.anchor_hypotheses"),
        ] {
            let bad: PipelineConfig = toml::from_str(toml).unwrap();
            let message = bad.validate().unwrap_err().to_string();
            assert!(message.contains(field), "{message}");
        }
    }
}
