//! Frame-to-frame tracking from a known start, set up so that another tracker can be run on the
//! very same input: `p2pt pipeline bench-track` and `scripts/bench_track_open3d.py` (Open3D's
//! point-to-plane ICP side by side with the built-in tracker).
//!
//! A clip with ground truth is segmented by the built-in depth segmenter; the built-in tracker
//! starts at the first frame's ground truth and follows the clip with
//! [`Tracker::step`](super::track::Tracker::step) alone (no re-registration: `lost_confidence`
//! 0), each step timed. [`TrackFromTruth::write_exchange`] writes what another tracker needs to
//! do the same — every frame's observed points (the candidate mask's pixels with depth,
//! back-projected into the camera frame), the tool's surface points with their normals, the start
//! and the ground truth — and what this tracker did, as one safetensors file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Point3;

use super::PerceptionError;
use super::clip::Clip;
use super::mesh::{MeshSource, ToolModel};
use super::pipeline::PipelineConfig;
use super::segment::{DepthSegmenter, Segmenter, back_project};
use super::track::Tracker;
use crate::metrics;
use crate::pose::Pose;
use crate::tool::{ToolCategory, ToolLibrary};

/// Surface points scored by ADD-S (the same count and seed as the tracking criterion bench).
const EVAL_POINTS: (usize, u64) = (500, 3);
/// Surface points with normals handed to another tracker as its model.
const MODEL_POINTS: (usize, u64) = (2000, 11);

/// One clip tracked from its first frame's ground truth.
#[derive(Debug, Clone)]
pub struct TrackFromTruth {
    /// The episode.
    pub clip: PathBuf,
    /// The tool's category.
    pub category: ToolCategory,
    /// The tracked model.
    pub tool: ToolModel,
    /// Image size (px).
    pub size: (usize, usize),
    /// The ground truth, camera from tool, per frame.
    pub ground_truth: Vec<Pose>,
    /// The built-in tracker's pose per frame.
    pub tracked: Vec<Pose>,
    /// Wall time of each `Tracker::step` (s).
    pub step_s: Vec<f64>,
    /// ADD-S of each tracked pose (m).
    pub add_s_m: Vec<f64>,
    /// Each frame's observed points in the camera frame (m).
    pub observed: Vec<Vec<Point3<f32>>>,
}

impl TrackFromTruth {
    /// ADD-S AUC (0–10 cm) over the clip's frames.
    pub fn add_s_auc(&self) -> Result<f64, PerceptionError> {
        Ok(metrics::auc(&self.add_s_m, 0.1)?)
    }

    /// Mean time of a step (s).
    pub fn mean_step_s(&self) -> f64 {
        self.step_s.iter().sum::<f64>() / self.step_s.len().max(1) as f64
    }

    /// Writes the exchange file: tensors `ground_truth`, `tracked` (F×4×4, camera from tool),
    /// `step_s` (F), `add_s_m` (F), `eval_points` (the points ADD-S is computed on, tool frame),
    /// `model_points` and `model_normals` (M×3, tool frame), `observed` (P×3, camera frame, all
    /// frames' points one after another) and `observed_offsets` (F+1, int64: frame `i`'s points are
    /// rows `offsets[i]..offsets[i+1]`), all in metres and float32; metadata `clip`, `category`,
    /// `width`, `height`.
    pub fn write_exchange(&self, path: &Path) -> Result<(), PerceptionError> {
        use tch::Tensor;
        let poses = |poses: &[Pose]| {
            let flat: Vec<f32> = poses.iter().flat_map(|p| p.to_vec16().map(|x| x as f32)).collect();
            Tensor::from_slice(&flat).view([poses.len() as i64, 4, 4])
        };
        let points = |points: &[Point3<f64>]| {
            let flat: Vec<f32> = points
                .iter()
                .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32])
                .collect();
            Tensor::from_slice(&flat).view([points.len() as i64, 3])
        };
        let scalars = |v: &[f64]| Tensor::from_slice(&v.iter().map(|&x| x as f32).collect::<Vec<_>>());
        let samples = self
            .tool
            .mesh
            .sample_surface_with_normals(MODEL_POINTS.0, MODEL_POINTS.1);
        let model: Vec<Point3<f64>> = samples.iter().map(|s| s.point).collect();
        let normals: Vec<Point3<f64>> = samples.iter().map(|s| Point3::from(s.normal)).collect();
        let mut offsets = vec![0i64];
        let mut observed = Vec::new();
        let mut rows = 0i64;
        for frame in &self.observed {
            observed.extend(frame.iter().flat_map(|p| [p.x, p.y, p.z]));
            rows += frame.len() as i64;
            offsets.push(rows);
        }
        let tensors = vec![
            ("ground_truth".to_owned(), poses(&self.ground_truth)),
            ("tracked".to_owned(), poses(&self.tracked)),
            ("step_s".to_owned(), scalars(&self.step_s)),
            ("add_s_m".to_owned(), scalars(&self.add_s_m)),
            ("eval_points".to_owned(), points(&eval_points(&self.tool))),
            ("model_points".to_owned(), points(&model)),
            ("model_normals".to_owned(), points(&normals)),
            ("observed".to_owned(), Tensor::from_slice(&observed).view([rows, 3])),
            ("observed_offsets".to_owned(), Tensor::from_slice(&offsets)),
        ];
        let metadata = BTreeMap::from([
            ("clip".to_owned(), self.clip.display().to_string()),
            ("category".to_owned(), self.category.to_string()),
            ("width".to_owned(), self.size.0.to_string()),
            ("height".to_owned(), self.size.1.to_string()),
        ]);
        crate::model::store::write_tensors(path, &tensors, &metadata).map_err(|e| PerceptionError::BadInput {
            path: path.to_owned(),
            message: format!("writing the exchange file: {e}"),
        })
    }
}

/// The points ADD-S is scored on.
fn eval_points(tool: &ToolModel) -> Vec<Point3<f64>> {
    tool.mesh.sample_surface(EVAL_POINTS.0, EVAL_POINTS.1)
}

/// Tracks the episode at `path` from its first frame's ground truth with the built-in depth
/// segmenter and the built-in tracker without re-registration. Clips without depth or with a
/// frame that lacks ground truth are refused, naming the clip and the frame.
pub fn track_from_truth(
    path: &Path,
    library: &ToolLibrary,
    config: &PipelineConfig,
) -> Result<TrackFromTruth, PerceptionError> {
    let clip = Clip::read(path, None)?;
    let bad = |message: String| PerceptionError::BadInput {
        path: path.to_owned(),
        message,
    };
    if !clip.has_depth() {
        return Err(bad("no depth: tracking is compared on RGB-D clips".into()));
    }
    let ground_truth = (0..clip.frames.len())
        .map(|i| {
            clip.ground_truth_in_camera(i)
                .ok_or_else(|| bad(format!("frame {i} has no ground truth (/tool/pose_ground_truth)")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let tool = MeshSource::Template(None).load(library, clip.meta.tool)?;
    let mut segmenter = DepthSegmenter::new(config.segment.clone())?;
    segmenter.prepare(&clip.frames, &clip.intrinsics)?;
    let mut track = config.track.clone();
    track.lost_confidence = 0.0;
    let mut tracker = Tracker::new(&tool, &clip.intrinsics, track)?;
    tracker.start_from(ground_truth[0]);
    let points = eval_points(&tool);
    let (width, height) = (clip.intrinsics.width as usize, clip.intrinsics.height as usize);
    let n = clip.frames.len();
    let mut run = TrackFromTruth {
        clip: path.to_owned(),
        category: clip.meta.tool,
        tool: tool.clone(),
        size: (width, height),
        ground_truth: ground_truth.clone(),
        tracked: Vec::with_capacity(n),
        step_s: Vec::with_capacity(n),
        add_s_m: Vec::with_capacity(n),
        observed: Vec::with_capacity(n),
    };
    for (i, (frame, gt)) in clip.frames.iter().zip(&ground_truth).enumerate() {
        let (mask, _) = segmenter.segment(i, frame, &clip.intrinsics)?;
        let started = Instant::now();
        let estimate = tracker.step(frame, &mask)?;
        run.step_s.push(started.elapsed().as_secs_f64());
        run.add_s_m
            .push(metrics::add_s(&estimate.camera_from_tool, gt, &points)?);
        run.tracked.push(estimate.camera_from_tool);
        let mut observed = Vec::new();
        for v in 0..height {
            for u in 0..width {
                if mask.data[v * width + u]
                    && let Some(z) = frame.depth_at(width, u, v)
                {
                    let p = back_project(&clip.intrinsics, u, v, f64::from(z));
                    observed.push(Point3::new(p.x as f32, p.y as f32, p.z as f32));
                }
            }
        }
        run.observed.push(observed);
    }
    Ok(run)
}
