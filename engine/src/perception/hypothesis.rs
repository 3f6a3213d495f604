//! Model-backed refinement and scoring of registration hypotheses (FoundationPose-like): the
//! tracker cuts a square crop around each hypothesis from the frame and from the hypothesis'
//! render, a [`PoseRefiner`] moves the hypotheses and a [`PoseScorer`] ranks them.
//!
//! The crop of a hypothesis is centred on the projection of the tool's centre at that pose and
//! reaches [`CROP_RATIO`] times the tool's projected radius each way (the whole tool and some of
//! what is around it),
//! resampled to `size × size` pixels (nearest neighbour; a frame pixel's centre is at its integer
//! coordinates, as the engine projects). Point maps are in the camera frame,
//! relative to the tool's centre at the hypothesis, so that a network sees the same numbers for
//! the same misfit wherever the tool is.

use nalgebra::{Point3, UnitQuaternion, Vector3};

use super::PerceptionError;
use super::clip::Observation;
use super::segment::Mask;
use crate::episode::Intrinsics;
use crate::pose::Pose;

/// Half the crop's side over the tool's projected radius.
pub const CROP_RATIO: f64 = 1.4;

/// Channels of [`PoseCrop::observed`]: RGB in `[0, 1]`, the observed point (x, y, z in metres,
/// relative to the hypothesis' tool centre; 0 without depth), and the segment stage's candidate
/// mask.
pub const OBSERVED_CHANNELS: usize = 7;

/// Channels of [`PoseCrop::rendered`]: the rendered point (x, y, z in metres, relative to the
/// tool's centre; 0 off the tool) and the rendered silhouette (1 on the tool).
pub const RENDERED_CHANNELS: usize = 4;

/// One hypothesis' crop pair, channel-major (`channels × size × size`, row-major within each).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseCrop {
    /// Side of the crop (px).
    pub size: usize,
    /// The observation: [`OBSERVED_CHANNELS`] channels.
    pub observed: Vec<f32>,
    /// The hypothesis' render: [`RENDERED_CHANNELS`] channels.
    pub rendered: Vec<f32>,
    /// The tool's centre at the hypothesis, in the camera frame (m).
    pub centre: Point3<f64>,
}

/// Where a crop lies in the frame: its top-left corner and the frame pixels per crop pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CropWindow {
    /// Left edge (px, frame).
    pub u0: f64,
    /// Top edge (px, frame).
    pub v0: f64,
    /// Frame pixels per crop pixel.
    pub step: f64,
    /// Side of the crop (px).
    pub size: usize,
}

impl CropWindow {
    /// The window around a tool of `radius_m` whose centre is at `centre` (camera frame), or
    /// `None` when the centre is not in front of the camera.
    pub fn around(centre: &Point3<f64>, radius_m: f64, intrinsics: &Intrinsics, size: usize) -> Option<Self> {
        if !(centre.z > 1e-3 && size > 0) {
            return None;
        }
        let u = intrinsics.fx * centre.x / centre.z + intrinsics.cx;
        let v = intrinsics.fy * centre.y / centre.z + intrinsics.cy;
        let half = CROP_RATIO * radius_m * intrinsics.fx.max(intrinsics.fy) / centre.z;
        let half = half.max(2.0);
        Some(Self {
            u0: u - half,
            v0: v - half,
            step: 2.0 * half / size as f64,
            size,
        })
    }

    /// The frame pixel under crop pixel `(i, j)` (column, row), when it is inside the frame.
    fn pixel(&self, i: usize, j: usize, width: usize, height: usize) -> Option<(usize, usize)> {
        // A frame pixel's centre is at its integer coordinates (the engine's projection rounds).
        let u = (self.u0 + (i as f64 + 0.5) * self.step).round();
        let v = (self.v0 + (j as f64 + 0.5) * self.step).round();
        (u >= 0.0 && v >= 0.0 && (u as usize) < width && (v as usize) < height).then_some((u as usize, v as usize))
    }
}

/// The crop pair of one hypothesis in `window`: `frame` and its `candidates`, and the
/// hypothesis' rendered depth and tool pixels (`tool(i)`) of the same size as the frame, points
/// relative to `centre`.
pub fn crop(
    frame: &Observation,
    candidates: &Mask,
    rendered_depth: &[f32],
    tool: &dyn Fn(usize) -> bool,
    intrinsics: &Intrinsics,
    window: &CropWindow,
    centre: Point3<f64>,
) -> PoseCrop {
    let size = window.size;
    let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
    let plane = size * size;
    let mut observed = vec![0f32; OBSERVED_CHANNELS * plane];
    let mut rendered = vec![0f32; RENDERED_CHANNELS * plane];
    let point = |u: usize, v: usize, z: f32| {
        let z = f64::from(z);
        Vector3::new(
            (u as f64 - intrinsics.cx) * z / intrinsics.fx,
            (v as f64 - intrinsics.cy) * z / intrinsics.fy,
            z,
        ) - centre.coords
    };
    for j in 0..size {
        for i in 0..size {
            let Some((u, v)) = window.pixel(i, j, w, h) else {
                continue;
            };
            let (k, p) = (j * size + i, v * w + u);
            if let Some(rgb) = frame.rgb.get(p) {
                for (c, &value) in rgb.iter().enumerate() {
                    observed[c * plane + k] = f32::from(value) / 255.0;
                }
            }
            if let Some(z) = frame.depth_at(w, u, v) {
                let x = point(u, v, z);
                for c in 0..3 {
                    observed[(3 + c) * plane + k] = x[c] as f32;
                }
            }
            if candidates.data.get(p).copied().unwrap_or(false) {
                observed[6 * plane + k] = 1.0;
            }
            let z = rendered_depth.get(p).copied().unwrap_or(0.0);
            if tool(p) && z > 0.0 {
                let x = point(u, v, z);
                for c in 0..3 {
                    rendered[c * plane + k] = x[c] as f32;
                }
                rendered[3 * plane + k] = 1.0;
            }
        }
    }
    PoseCrop {
        size,
        observed,
        rendered,
        centre,
    }
}

/// A pose update of a refiner, in the camera frame: a turn about the tool's centre (rotation
/// vector, rad) and a move (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseUpdate {
    /// Rotation vector about the tool's centre (rad, camera frame).
    pub rotation: Vector3<f64>,
    /// Translation (m, camera frame).
    pub translation: Vector3<f64>,
}

impl PoseUpdate {
    /// `camera_from_tool` moved by the update, the tool turned about `centre` (its centre at
    /// that pose, camera frame).
    pub fn apply(&self, camera_from_tool: &Pose, centre: &Point3<f64>) -> Pose {
        let turn = UnitQuaternion::from_scaled_axis(self.rotation);
        let about = Pose::from_translation(centre.x, centre.y, centre.z);
        let moved = Pose::from_parts(self.translation, turn);
        about * moved * about.inverse() * *camera_from_tool
    }
}

/// A model that moves hypotheses toward the observation, one step per call.
pub trait PoseRefiner: Send {
    /// A short name for reports.
    fn name(&self) -> &str;
    /// One update per crop.
    fn refine(&mut self, crops: &[PoseCrop]) -> Result<Vec<PoseUpdate>, PerceptionError>;
}

/// A model that scores hypotheses: the higher, the better the pose explains the observation.
pub trait PoseScorer: Send {
    /// A short name for reports.
    fn name(&self) -> &str;
    /// One score per crop.
    fn score(&mut self, crops: &[PoseCrop]) -> Result<Vec<f64>, PerceptionError>;
}

/// The model-backed stages a tracker's registration runs, when any: the refiner on every refined
/// hypothesis `iterations` times, then the scorer to order them.
#[derive(Default)]
pub struct HypothesisModels {
    /// Moves each hypothesis before it is scored.
    pub refiner: Option<Box<dyn PoseRefiner>>,
    /// Orders the hypotheses in place of the render-and-compare rank.
    pub scorer: Option<Box<dyn PoseScorer>>,
    /// Refiner steps per hypothesis.
    pub iterations: usize,
    /// Side of the crops (px).
    pub crop_px: usize,
}

impl std::fmt::Debug for HypothesisModels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HypothesisModels")
            .field("refiner", &self.refiner.as_ref().map(|r| r.name().to_owned()))
            .field("scorer", &self.scorer.as_ref().map(|s| s.name().to_owned()))
            .field("iterations", &self.iterations)
            .field("crop_px", &self.crop_px)
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_update_turns_about_the_centre_and_then_moves() {
        let pose = Pose::from_parts(
            Vector3::new(0.1, -0.05, 0.6),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.2, 0.1, -0.3)),
        );
        let centre = pose.transform_point(&Point3::new(0.02, 0.0, 0.01));
        let update = PoseUpdate {
            rotation: Vector3::new(0.0, 0.0, 0.5),
            translation: Vector3::new(0.01, 0.0, -0.02),
        };
        let moved = update.apply(&pose, &centre);
        // The centre only moves by the translation; the orientation turns by the rotation.
        let centre_after = moved.transform_point(&Point3::new(0.02, 0.0, 0.01));
        assert!((centre_after - (centre + update.translation)).norm() < 1e-12);
        let turn = moved.rotation() * pose.rotation().inverse();
        assert!((turn.scaled_axis() - update.rotation).norm() < 1e-12);
    }

    #[test]
    fn a_crop_holds_the_tool_at_its_centre_in_both_views() {
        let k = Intrinsics::d435(64, 48);
        let (w, h) = (64usize, 48usize);
        // A flat square 0.5 m away, 4 cm across, straight ahead of the principal point.
        let centre = Point3::new(0.0, 0.0, 0.5);
        let inside = |u: usize, v: usize| {
            let x = (u as f64 - k.cx) * 0.5 / k.fx;
            let y = (v as f64 - k.cy) * 0.5 / k.fy;
            x.abs() < 0.02 && y.abs() < 0.02
        };
        let depth: Vec<f32> = (0..w * h)
            .map(|p| if inside(p % w, p / w) { 0.5 } else { 0.9 })
            .collect();
        let frame = Observation {
            t: 0.0,
            rgb: vec![[255, 0, 0]; w * h],
            depth: Some(depth.clone()),
            world_from_camera: None,
        };
        let candidates = Mask {
            width: w,
            height: h,
            data: (0..w * h).map(|p| inside(p % w, p / w)).collect(),
        };
        let rendered: Vec<f32> = (0..w * h)
            .map(|p| if inside(p % w, p / w) { 0.5 } else { 0.0 })
            .collect();
        let tool = |p: usize| rendered[p] > 0.0;
        let size = 16;
        let window = CropWindow::around(&centre, 0.02 * 2f64.sqrt(), &k, size).unwrap();
        let c = crop(&frame, &candidates, &rendered, &tool, &k, &window, centre);
        let plane = size * size;
        assert_eq!(c.observed.len(), OBSERVED_CHANNELS * plane);
        assert_eq!(c.rendered.len(), RENDERED_CHANNELS * plane);
        // The square covers the middle of the crop, not its corners (1.4 × its radius).
        let mid = (size / 2) * size + size / 2;
        assert_eq!(c.rendered[3 * plane + mid], 1.0);
        assert_eq!(c.observed[6 * plane + mid], 1.0);
        assert_eq!(c.rendered[3 * plane], 0.0);
        assert_eq!(c.observed[6 * plane], 0.0);
        // Relative points: z is 0 on the square (at the centre's depth), 0.4 behind it; red.
        assert!(c.observed[5 * plane + mid].abs() < 1e-6);
        assert!((c.observed[5 * plane] - 0.4).abs() < 1e-6);
        assert!(c.rendered[2 * plane + mid].abs() < 1e-6);
        assert_eq!(c.observed[mid], 1.0);
        assert_eq!(c.observed[plane + mid], 0.0);
        // Offsets in x grow to the right, in y downward, symmetric about the centre.
        let x = |i: usize| c.rendered[(size / 2) * size + i];
        assert!(x(size / 2 + 2) > 0.0 && x(size / 2 - 3) < 0.0);
        assert!((x(size / 2 + 2) + x(size / 2 - 3)).abs() < 1e-3);
        let y = |j: usize| c.rendered[plane + j * size + size / 2];
        assert!(y(size / 2 + 2) > 0.0 && y(size / 2 - 3) < 0.0);
        // Behind the camera there is no window.
        assert!(CropWindow::around(&Point3::new(0.0, 0.0, -0.5), 0.02, &k, size).is_none());
    }
}
