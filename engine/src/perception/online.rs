//! Pixels to poses online: the tool's pose from each new camera frame as it arrives, the way a
//! policy running on a robot gets it (no look-ahead, no background model made from the whole
//! clip, no anchor frame chosen in hindsight).
//!
//! Each frame is segmented by the depth segmenter (everything standing above the table plane;
//! see [`super::segment`]), minus the pixels the robot itself explains ([`RobotSelfFilter`]: the
//! arm and gripper rendered at the measured joint angles, as ROS's robot self-filter does), then
//! tracked by the depth [`Tracker`] from the previous frame's pose. When the robot's state is
//! given, the previous pose carried along by the gripper's motion since then is a second
//! starting point, so a tool held in the gripper is followed even when frames are far apart (a
//! policy looks every few hundred milliseconds); the better-scored of the two is kept. The first
//! frame is registered afresh, and so is a frame after a lost track (while it stays lost, every
//! other frame).

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::pose::Pose;
use crate::render::{Camera, Frame, ObjectId, Renderer, Scene};
use crate::sim::world::SimAssets;

use super::PerceptionError;
use super::clip::Observation;
use super::mesh::ToolModel;
use super::pipeline::PipelineConfig;
use super::segment::{DepthSegmenter, Mask, Segmenter};
use super::track::Tracker;
use crate::episode::Intrinsics;

/// The robot's own pixels in a depth image: the arm and gripper rendered at their measured
/// joint angles from the camera's calibrated pose.
pub struct RobotSelfFilter {
    assets: Arc<SimAssets>,
    scene: Scene,
    links: Vec<(usize, ObjectId)>,
    renderer: Renderer,
    frame: Frame,
    /// An observed depth no nearer than the rendered robot by more than this is the robot (or
    /// hidden behind it) (m).
    pub tolerance_m: f32,
}

impl std::fmt::Debug for RobotSelfFilter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotSelfFilter")
            .field("links", &self.links.len())
            .field("tolerance_m", &self.tolerance_m)
            .finish()
    }
}

/// What the online tracker knows of the robot at a frame (its own measurements, never the
/// tool's pose).
#[derive(Debug, Clone, Copy)]
pub struct RobotView {
    /// Arm joint angles (rad).
    pub q: [f64; 6],
    /// Gripper driven-joint angle (rad).
    pub finger: f64,
    /// `world_from_tcp` by forward kinematics.
    pub world_from_tcp: Pose,
}

impl RobotSelfFilter {
    /// A filter for the robot of `assets` (its visual meshes per link).
    pub fn new(assets: Arc<SimAssets>) -> Result<Self, PerceptionError> {
        let mut scene = Scene::new();
        let mut links = Vec::new();
        for (k, (link, mesh, colour)) in assets.link_meshes().iter().enumerate() {
            let id = scene.add(mesh, Pose::identity(), 10 + k as u16, *colour)?;
            links.push((*link, id));
        }
        Ok(Self {
            assets,
            scene,
            links,
            renderer: Renderer::new(),
            frame: Frame::default(),
            tolerance_m: 0.015,
        })
    }

    /// The pixels of `depth` (m, row-major, the camera's size) that the robot explains at arm
    /// angles `q` and gripper angle `finger` (rad).
    pub fn mask(&mut self, camera: &Camera, q: &[f64; 6], finger: f64, depth: &[f32]) -> Result<Mask, PerceptionError> {
        let (w, h) = (camera.intrinsics.width as usize, camera.intrinsics.height as usize);
        if depth.len() != w * h {
            return Err(PerceptionError::Config {
                field: "online",
                value: format!("{} depth values", depth.len()),
                reason: "the depth image must have the camera's size",
            });
        }
        let configuration = self.assets.full_configuration(q, finger);
        let poses = self
            .assets
            .model
            .forward_kinematics(&configuration)
            .map_err(|e| PerceptionError::Mesh {
                origin: "robot".into(),
                message: e.to_string(),
            })?;
        for (link, object) in &self.links {
            if let Some(p) = poses.get(*link) {
                self.scene.set_pose(*object, *p)?;
            }
        }
        if (self.frame.width(), self.frame.height()) != (w, h) {
            self.frame = Frame::new(w as u32, h as u32);
        }
        self.renderer.render_depth_mask(&self.scene, camera, &mut self.frame)?;
        let tol = self.tolerance_m;
        let data = self
            .frame
            .depth()
            .iter()
            .zip(depth)
            .map(|(&r, &d)| r > 0.0 && (d <= 0.0 || d >= r - tol))
            .collect();
        Ok(Mask {
            width: w,
            height: h,
            data,
        })
    }
}

/// The online tracker's estimate at one frame.
#[derive(Debug, Clone)]
pub struct OnlineEstimate {
    /// `world_from_tool`.
    pub world_from_tool: Pose,
    /// `camera_from_tool` (optical frame).
    pub camera_from_tool: Pose,
    /// Render-and-compare confidence (0–1).
    pub confidence: f64,
    /// Below the tracker's lost threshold.
    pub lost: bool,
    /// Registered afresh at this frame (first frame or after a lost track).
    pub registered: bool,
    /// The segment stage's candidates, less the robot.
    pub candidates: Mask,
}

/// Follows one tool through one camera's frames as they come.
pub struct OnlineTracker {
    tracker: Tracker,
    segmenter: DepthSegmenter,
    filter: Option<RobotSelfFilter>,
    camera: Camera,
    /// The last estimate and the gripper's pose then.
    last: Option<(Pose, Option<Pose>)>,
    started: Option<f64>,
}

/// `mask` less `own`. What is left is kept however small: the pieces of a held tool between the
/// fingers are small (dropping regions under the segment stage's minimum after the cut lost the
/// held knife of `engine/tests/online.rs` in every frame).
fn without(mask: &Mask, own: &Mask) -> Mask {
    Mask {
        width: mask.width,
        height: mask.height,
        data: mask.data.iter().zip(&own.data).map(|(&m, &o)| m && !o).collect(),
    }
}

/// The online tracker's own settings (`[online]`): its registrations happen between a policy's
/// plans, so their search is narrower than the offline pipeline's (`[track]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OnlineConfig {
    /// Registration seed points in the candidate mask (replaces `track.seeds`).
    pub seeds: usize,
    /// Registration hypotheses rendered, refined and scored in full (replaces `track.refine_top`).
    pub refine_top: usize,
    /// The tight occluder refinement beside the default (replaces `track.tight_occluder_m`; 0:
    /// off). Off by default: with it, the knife of `engine/tests/online.rs`, first registered on
    /// a prop, is not found again once the gripper lifts it (docs/pipeline.md).
    pub tight_occluder_m: f64,
}

impl Default for OnlineConfig {
    fn default() -> Self {
        Self {
            seeds: 6,
            refine_top: 24,
            tight_occluder_m: 0.0,
        }
    }
}

impl OnlineConfig {
    /// Checks the fields; the error names the one out of range.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        for (field, value) in [("online.seeds", self.seeds), ("online.refine_top", self.refine_top)] {
            if value == 0 {
                return Err(PerceptionError::Config {
                    field,
                    value: value.to_string(),
                    reason: "must be at least 1",
                });
            }
        }
        if !(self.tight_occluder_m >= 0.0 && self.tight_occluder_m < 0.2) {
            return Err(PerceptionError::Config {
                field: "online.tight_occluder_m",
                value: self.tight_occluder_m.to_string(),
                reason: "must be in [0, 0.2) m (0: off)",
            });
        }
        Ok(())
    }
}

impl std::fmt::Debug for OnlineTracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnlineTracker")
            .field("camera", &self.camera)
            .field("filter", &self.filter)
            .finish()
    }
}

impl OnlineTracker {
    /// A tracker for `tool` in `camera`'s frames (intrinsics and calibrated pose), with the
    /// pipeline's segment and track settings; `filter` removes the robot from the candidates.
    pub fn new(
        tool: &ToolModel,
        camera: &Camera,
        config: &PipelineConfig,
        filter: Option<RobotSelfFilter>,
    ) -> Result<Self, PerceptionError> {
        config.validate()?;
        // Frames come a plan apart (half a second), not a camera frame apart: a lost track is
        // registered again at the next frame but one, not ten frames (five seconds) later.
        let mut track = config.track.clone();
        track.retry_after_frames = track.retry_after_frames.min(1);
        // A registration must fit between two plans: the narrower search of `[online]`.
        track.seeds = config.online.seeds;
        track.refine_top = config.online.refine_top;
        track.tight_occluder_m = config.online.tight_occluder_m;
        Ok(Self {
            tracker: Tracker::new(tool, &camera.intrinsics, track)?,
            segmenter: DepthSegmenter::new(config.segment.clone())?,
            filter,
            camera: camera.clone(),
            last: None,
            started: None,
        })
    }

    /// The camera it tracks in.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Forgets the track (a new episode).
    pub fn reset(&mut self) {
        self.tracker.reset();
        self.last = None;
        self.started = None;
    }

    /// The tool's pose in a new frame taken at `t` (s): `rgb` and `depth` (m, 0 = none) of the
    /// camera's size, and the robot's state at that time when there is a robot in view.
    pub fn update(
        &mut self,
        t: f64,
        rgb: &[[u8; 3]],
        depth: &[f32],
        robot: Option<&RobotView>,
    ) -> Result<OnlineEstimate, PerceptionError> {
        let k = &self.camera.intrinsics;
        let n = (k.width * k.height) as usize;
        if rgb.len() != n || depth.len() != n {
            return Err(PerceptionError::Config {
                field: "online",
                value: format!(
                    "{} colour and {} depth values for {}×{}",
                    rgb.len(),
                    depth.len(),
                    k.width,
                    k.height
                ),
                reason: "frames must have the camera's size",
            });
        }
        let started = *self.started.get_or_insert(t);
        let observation = Observation {
            t: t - started,
            rgb: rgb.to_vec(),
            depth: Some(depth.to_vec()),
            world_from_camera: Some(self.camera.world_from_camera),
        };
        let (mut candidates, _) = self.segmenter.segment(0, &observation, k)?;
        if let (Some(filter), Some(robot)) = (self.filter.as_mut(), robot) {
            let own = filter.mask(&self.camera, &robot.q, robot.finger, depth)?;
            candidates = without(&candidates, &own);
        }
        let world_from_camera = self.camera.world_from_camera;
        let mut guesses = Vec::new();
        if let (Some((previous, Some(tcp_then))), Some(robot)) = (self.last, robot) {
            let moved = robot.world_from_tcp * tcp_then.inverse();
            if moved.translation_distance(&Pose::identity()) > 1e-3
                || moved.rotation_distance_deg(&Pose::identity()) > 0.5
            {
                guesses.push(world_from_camera.inverse() * moved * world_from_camera * previous);
            }
        }
        let estimate = self.tracker.step_from(&observation, &candidates, &guesses)?;
        self.last = Some((estimate.camera_from_tool, robot.map(|r| r.world_from_tcp)));
        Ok(OnlineEstimate {
            world_from_tool: world_from_camera * estimate.camera_from_tool,
            camera_from_tool: estimate.camera_from_tool,
            confidence: estimate.confidence,
            lost: estimate.lost,
            registered: estimate.registered,
            candidates,
        })
    }
}

/// A segment stage whose candidates leave out the robot's own pixels: the inner stage's mask
/// less what [`RobotSelfFilter`] explains at each frame's recorded joint angles (for robot
/// episodes, whose arm moves through the view; frames without joint angles, depth or a
/// calibrated camera pose pass unchanged).
pub struct WithoutRobot {
    inner: Box<dyn Segmenter>,
    filter: RobotSelfFilter,
    robot: Vec<Option<([f64; 6], f64)>>,
}

impl WithoutRobot {
    /// `inner` with the robot of `filter` taken out, at `robot[index]` for frame `index`.
    pub fn new(inner: Box<dyn Segmenter>, filter: RobotSelfFilter, robot: Vec<Option<([f64; 6], f64)>>) -> Self {
        Self { inner, filter, robot }
    }
}

impl Segmenter for WithoutRobot {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn prepare(&mut self, frames: &[Observation], intrinsics: &Intrinsics) -> Result<(), PerceptionError> {
        self.inner.prepare(frames, intrinsics)
    }

    fn segment(
        &mut self,
        index: usize,
        frame: &Observation,
        intrinsics: &Intrinsics,
    ) -> Result<(Mask, f64), PerceptionError> {
        let (mask, score) = self.inner.segment(index, frame, intrinsics)?;
        if let (Some(Some((q, finger))), Some(depth), Some(pose)) =
            (self.robot.get(index), frame.depth.as_ref(), frame.world_from_camera)
        {
            let camera = Camera::new(intrinsics.clone(), pose);
            let own = self.filter.mask(&camera, q, *finger, depth)?;
            return Ok((without(&mask, &own), score));
        }
        Ok((mask, score))
    }
}
