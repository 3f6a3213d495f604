//! A trained Stage-2 policy as an [`engine::sim::policy::Policy`](crate::sim::policy::Policy):
//! camera images → frozen features; tool pose → the frozen world model → pose latents; the
//! action expert samples a chunk with DPM-Solver++; the chunk is de-normalized to joint targets
//! and gripper commands. `p2pt eval --policy <run>` and the app's runner serve it unchanged.
//!
//! The tool pose it acts on is the pixels-to-poses tracker's, run online on the first training
//! camera's images at every plan ([`PoseInput::Tracked`], the way a robot gets it); the
//! simulator's exact pose is the labelled comparison ([`PoseInput::Oracle`]). The world model's
//! pose history is read from the poses seen so far by time, interpolated between them.
//!
//! Each plan is kept ([`PlanTrace`]): the world model's predicted future tool poses, the chunk,
//! and every denoising iteration, for the app's live view and its step-through.

use std::collections::VecDeque;
use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

use super::ModelError;
use super::diffusion::Scheduler;
use super::encoder::RgbFrame;
use super::expert::PoseConditioning;
use super::policy::{TrainedPolicy, gaussian, sample_chunks};
use super::policy_data::{PolicyBatch, PoseSource, ROBOT_DIM};
use crate::perception::PerceptionError;
use crate::perception::mesh::{MeshSource, ToolModel};
use crate::perception::online::{OnlineTracker, RobotSelfFilter, RobotView};
use crate::perception::pipeline::PipelineConfig;
use crate::pose::Pose;
use crate::sim::SimError;
use crate::sim::policy::{ActionChunk, Observation, Policy, PoseTracking};
use crate::sim::task::TaskInstance;
use crate::sim::world::{Action, RobotState, SimAssets};

/// One plan: what the policy saw and produced at one replanning step.
#[derive(Debug, Clone)]
pub struct PlanTrace {
    /// Simulation time of the observation (s).
    pub t: f64,
    /// The tool pose the policy used (world frame).
    pub pose: Pose,
    /// The simulator's tool pose at the observation, for the error display only (the policy
    /// never reads it unless it runs on [`PoseInput::Oracle`]).
    pub truth: Pose,
    /// The online tracker's state at this plan ([`PoseInput::Tracked`] only).
    pub tracking: Option<TrackingTrace>,
    /// The world model's predicted future tool poses (empty for variants without it).
    pub predicted: Vec<Pose>,
    /// The sampled chunk (joint targets + gripper), de-normalized.
    pub chunk: Vec<[f64; ROBOT_DIM]>,
    /// The clean-chunk estimate at every denoising iteration, de-normalized.
    pub denoising: Vec<Vec<[f64; ROBOT_DIM]>>,
    /// Wall time of the plan (s).
    pub latency_s: f64,
}

/// The online tracker at one plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingTrace {
    /// Render-and-compare confidence (0–1).
    pub confidence: f64,
    /// The track was lost at this frame.
    pub lost: bool,
    /// The frame was registered afresh.
    pub registered: bool,
    /// Wall time of the tracking (s), part of [`PlanTrace::latency_s`].
    pub latency_s: f64,
}

/// Where the tool pose a policy acts on comes from.
#[derive(Clone)]
pub enum PoseInput {
    /// The pixels-to-poses tracker on the camera images, online (the robot's assets give the
    /// tool templates and the robot's own pixels).
    Tracked(Arc<SimAssets>),
    /// The simulator's exact pose: a comparison, labelled "oracle" wherever it is reported.
    Oracle,
}

impl std::fmt::Debug for PoseInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl PoseInput {
    /// `tracked` or `oracle`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Tracked(_) => "tracked",
            Self::Oracle => "oracle",
        }
    }
}

/// The online tracker of a tracked policy, rebuilt per episode for its tool.
struct OnlinePose {
    assets: Arc<SimAssets>,
    config: PipelineConfig,
    tool: Option<ToolModel>,
    tracker: Option<OnlineTracker>,
}

impl OnlinePose {
    fn new(assets: Arc<SimAssets>) -> Result<Self, PerceptionError> {
        Ok(Self {
            assets,
            config: PipelineConfig::shipped()?,
            tool: None,
            tracker: None,
        })
    }

    fn reset(&mut self, instance: &TaskInstance) -> Result<(), PerceptionError> {
        self.tool = Some(MeshSource::Template(None).load(&self.assets.library, instance.tool)?);
        // Built again at the first plan, for this episode's tool and camera.
        self.tracker = None;
        Ok(())
    }

    fn track(
        &mut self,
        camera: &crate::render::Camera,
        frame: &crate::render::Frame,
        robot: &RobotState,
    ) -> Result<(Pose, TrackingTrace), PerceptionError> {
        if self.tracker.as_ref().is_none_or(|t| t.camera() != camera) {
            let tool = self.tool.as_ref().ok_or_else(|| PerceptionError::Config {
                field: "online",
                value: "tool".into(),
                reason: "no episode started (reset) before the first plan",
            })?;
            let filter = RobotSelfFilter::new(self.assets.clone())?;
            self.tracker = Some(OnlineTracker::new(tool, camera, &self.config, Some(filter))?);
        }
        let tracker = self.tracker.as_mut().ok_or_else(|| PerceptionError::Config {
            field: "online",
            value: "tracker".into(),
            reason: "not built",
        })?;
        let view = RobotView {
            q: robot.q,
            finger: robot.finger,
            world_from_tcp: robot.tcp,
        };
        // Timed from here: building the tracker (once per episode) is not tracking.
        let started = std::time::Instant::now();
        let e = tracker.update(robot.t, frame.rgb(), frame.depth(), Some(&view))?;
        Ok((
            e.world_from_tool,
            TrackingTrace {
                confidence: e.confidence,
                lost: e.lost,
                registered: e.registered,
                latency_s: started.elapsed().as_secs_f64(),
            },
        ))
    }
}

/// The pose at time `t` from time-stamped poses (oldest first): interpolated between the two
/// around it, the oldest before them all (as in training, where a pose before the episode's
/// first is its first), the newest after them all.
fn pose_at(poses: &VecDeque<(f64, Pose)>, t: f64) -> Option<Pose> {
    let (t0, p0) = *poses.front()?;
    if t <= t0 {
        return Some(p0);
    }
    let later = poses.iter().position(|(s, _)| *s >= t);
    match later {
        None => poses.back().map(|(_, p)| *p),
        Some(i) => {
            let (ta, pa) = poses[i - 1];
            let (tb, pb) = poses[i];
            let f = if tb > ta { (t - ta) / (tb - ta) } else { 1.0 };
            Some(pa.interpolate(&pb, f.clamp(0.0, 1.0)))
        }
    }
}

/// A trained policy ready to act in the simulator.
pub struct DiffusionPolicy {
    trained: TrainedPolicy,
    scheduler: Box<dyn Scheduler>,
    execute: usize,
    instruction: String,
    text: Option<(Tensor, Tensor)>,
    /// Tool poses seen so far with their times (s), oldest first.
    poses: VecDeque<(f64, Pose)>,
    online: Option<OnlinePose>,
    /// This episode's tracked-pose errors against the simulator's (m), and lost plans.
    tracking_errors: Vec<f64>,
    tracking_lost: usize,
    rng: ChaCha8Rng,
    /// The most recent plans, newest last (at most 64).
    pub plans: VecDeque<PlanTrace>,
}

impl std::fmt::Debug for DiffusionPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DiffusionPolicy")
            .field("variant", &self.trained.info.config.conditioning)
            .field("execute", &self.execute)
            .finish()
    }
}

impl DiffusionPolicy {
    /// Wraps a trained policy; each chunk's first `execute` actions (at most the chunk) run
    /// before the next plan; the tool pose comes from `pose`.
    pub fn new(trained: TrainedPolicy, execute: usize, pose: PoseInput) -> Result<Self, ModelError> {
        let uses_pose = trained.info.config.conditioning != PoseConditioning::None;
        let online = match pose {
            PoseInput::Tracked(assets) if uses_pose => {
                if trained.info.cameras.is_empty() {
                    return Err(ModelError::Data {
                        path: "policy".into(),
                        message: "the policy was trained without cameras: nothing to track the tool in".into(),
                    });
                }
                Some(OnlinePose::new(assets).map_err(tracking_error)?)
            }
            _ => None,
        };
        if online.is_none() && uses_pose && trained.info.pose_source == PoseSource::Tracked {
            tracing::info!("a policy trained on tracked poses acts on the simulator's pose (oracle)");
        }
        let scheduler = Box::new(trained.info.diffusion.sampler()?);
        // Never more than a chunk, never none.
        let execute = execute.clamp(1, (trained.info.config.chunk as usize).max(1));
        Ok(Self {
            trained,
            scheduler,
            execute,
            instruction: String::new(),
            text: None,
            poses: VecDeque::new(),
            online,
            tracking_errors: Vec::new(),
            tracking_lost: 0,
            rng: ChaCha8Rng::seed_from_u64(0),
            plans: VecDeque::new(),
        })
    }

    /// The trained policy.
    pub fn trained(&self) -> &TrainedPolicy {
        &self.trained
    }

    /// Whether the tool pose comes from the online tracker (else from the simulator, or the
    /// variant reads none).
    pub fn tracks(&self) -> bool {
        self.online.is_some()
    }

    /// Keeps what the world model's history reaches back to (and one pose before it).
    fn trim_poses(&mut self, now: f64) {
        let span = self.trained.world_model.as_ref().map_or(0.0, |w| {
            (w.info.config.history.max(1) - 1) as f64 * w.info.config.stride.max(1) as f64
                / self.trained.info.control_hz.max(1e-9)
        });
        while self.poses.len() > 2 && self.poses.get(1).is_some_and(|(t, _)| *t <= now - span - 1e-9) {
            self.poses.pop_front();
        }
    }

    fn policy_error(&self, e: impl std::fmt::Display) -> SimError {
        SimError::Policy {
            policy: self.name(),
            message: e.to_string(),
        }
    }

    /// Plans one chunk from an observation (the work of [`Policy::act`]).
    pub fn plan(&mut self, observation: &Observation<'_>) -> Result<PlanTrace, ModelError> {
        let started = std::time::Instant::now();
        let info = &self.trained.info;
        let device = self.trained.device;
        // Image tokens of every camera, in the order of training.
        let mut views = Vec::with_capacity(info.cameras.len());
        for camera in &info.cameras {
            let frame = observation
                .images
                .iter()
                .find(|(n, _, _)| n == camera)
                .map(|(_, _, f)| f)
                .ok_or_else(|| ModelError::Data {
                    path: "observation".into(),
                    message: format!(
                        "no image from camera '{camera}' (the policy was trained on {:?}; got {:?})",
                        info.cameras,
                        observation.images.iter().map(|(n, _, _)| n).collect::<Vec<_>>()
                    ),
                })?;
            let rgb = RgbFrame {
                width: frame.width(),
                height: frame.height(),
                pixels: frame.rgb(),
            };
            views.push(self.trained.encoders.encode_images(&[rgb])?);
        }
        if self.text.is_none() || self.instruction != observation.instruction {
            self.instruction = observation.instruction.to_owned();
            self.text = Some(self.trained.encoders.text.encode(&[observation.instruction])?);
        }
        let (text, text_mask) = self
            .text
            .as_ref()
            .map(|(t, m)| (t.shallow_clone(), m.shallow_clone()))
            .ok_or_else(|| ModelError::Data {
                path: "observation".into(),
                message: "no instruction".into(),
            })?;
        let now = observation.robot.t;
        let (pose, tracking) = match self.online.as_mut() {
            Some(online) => {
                let camera = &info.cameras[0];
                let (_, cam, frame) =
                    observation
                        .images
                        .iter()
                        .find(|(n, _, _)| n == camera)
                        .ok_or_else(|| ModelError::Data {
                            path: "observation".into(),
                            message: format!("no image from camera '{camera}' to track the tool in"),
                        })?;
                let (pose, trace) = online.track(cam, frame, observation.robot).map_err(tracking_error)?;
                self.poses.push_back((now, pose));
                (pose, Some(trace))
            }
            None => (observation.robot.tool, None),
        };
        self.trim_poses(now);
        let info = &self.trained.info;
        let mut predicted = Vec::new();
        let latents = match (&self.trained.world_model, info.config.conditioning.uses_world_model()) {
            (Some(wm), true) => {
                let step = wm.info.config.stride as f64 / info.control_hz.max(1e-9);
                let history: Vec<Pose> = (0..wm.info.config.history as usize)
                    .map(|j| pose_at(&self.poses, now - j as f64 * step).unwrap_or(pose))
                    .collect();
                let mut out = wm.predict_features(
                    views[0].shallow_clone(),
                    text.shallow_clone(),
                    text_mask.shallow_clone(),
                    &[history],
                )?;
                let p = out.pop().ok_or_else(|| ModelError::Data {
                    path: "world model".into(),
                    message: "no prediction".into(),
                })?;
                predicted = p.poses;
                Some(p.latents.unsqueeze(0))
            }
            _ => None,
        };
        let n = &self.trained.normalization;
        let (sm, ss) = n.state();
        let (am, as_) = n.action();
        let (pm, ps) = n.pose();
        let mut state = [0.0; ROBOT_DIM];
        state[..6].copy_from_slice(&observation.robot.q);
        state[6] = observation.robot.gripper_width;
        let state = (Tensor::from_slice(&state).to_kind(Kind::Float) - sm) / ss;
        let pose_t = (Tensor::from_slice(&pose.to_vec16()).to_kind(Kind::Float) - pm) / ps;
        let batch = PolicyBatch {
            actions: Tensor::zeros([1], (Kind::Float, Device::Cpu)),
            state: state.unsqueeze(0).to_device(device),
            pose: pose_t.unsqueeze(0).to_device(device),
            latents: latents.map(|l| l.to_device(device)),
            image: Tensor::cat(&views, 1).to_device(device),
            text: text.to_device(device),
            text_mask: text_mask.to_device(device),
            frequency: Tensor::from_slice(&[info.control_hz as f32]).to_device(device),
        };
        let chunk = info.config.chunk;
        let dim = info.config.action_dim;
        let noise = gaussian(&mut self.rng, (chunk * dim) as usize);
        let noise = Tensor::from_slice(&noise).view([1, chunk, dim]).to_device(device);
        let denorm = |x: &Tensor| -> Vec<[f64; ROBOT_DIM]> {
            let raw = (x.to_device(Device::Cpu).squeeze_dim(0) * &as_ + &am).to_kind(Kind::Double);
            let flat = Vec::<f64>::try_from(raw.reshape([-1])).unwrap_or_default();
            flat.chunks(ROBOT_DIM)
                .map(|c| {
                    let mut a = [0.0; ROBOT_DIM];
                    a.copy_from_slice(c);
                    a
                })
                .collect()
        };
        let mut denoising = Vec::new();
        let out = sample_chunks(
            &self.trained.expert,
            self.scheduler.as_mut(),
            &batch,
            noise,
            |_, _, x0| denoising.push(denorm(x0)),
        )?;
        Ok(PlanTrace {
            t: observation.robot.t,
            pose,
            truth: observation.robot.tool,
            tracking,
            predicted,
            chunk: denorm(&out),
            denoising,
            latency_s: started.elapsed().as_secs_f64(),
        })
    }
}

impl Policy for DiffusionPolicy {
    fn name(&self) -> String {
        let info = &self.trained.info;
        let pose = if info.config.conditioning == PoseConditioning::None {
            ""
        } else if self.online.is_some() {
            " (tracked pose)"
        } else {
            " (oracle pose)"
        };
        format!("{}-{}{pose}", info.config.conditioning.name(), info.config.name)
    }

    fn reset(&mut self, instance: &TaskInstance) -> Result<(), SimError> {
        self.poses.clear();
        self.plans.clear();
        self.tracking_errors.clear();
        self.tracking_lost = 0;
        self.rng = ChaCha8Rng::seed_from_u64(instance.seed ^ 0xD1FF);
        if let Some(online) = self.online.as_mut() {
            online.reset(instance).map_err(|e| SimError::Policy {
                policy: self.name(),
                message: tracking_error(e).to_string(),
            })?;
        }
        Ok(())
    }

    fn observe(&mut self, state: &RobotState) {
        // The simulator's pose feeds the history only when the policy runs on it; a tracked
        // policy records its tracker's poses as it plans.
        if self.online.is_none() {
            self.poses.push_back((state.t, state.tool));
            self.trim_poses(state.t);
        }
    }

    fn act(&mut self, observation: &Observation<'_>) -> Result<ActionChunk, SimError> {
        let trace = self.plan(observation).map_err(|e| self.policy_error(e))?;
        if let Some(t) = trace.tracking {
            self.tracking_errors.push(trace.pose.translation_distance(&trace.truth));
            self.tracking_lost += usize::from(t.lost);
        }
        let actions = trace
            .chunk
            .iter()
            .map(|a| Action {
                joint_targets: [a[0], a[1], a[2], a[3], a[4], a[5]],
                gripper: a[6].clamp(0.0, 0.14),
            })
            .collect();
        self.plans.push_back(trace);
        if self.plans.len() > 64 {
            self.plans.pop_front();
        }
        Ok(ActionChunk {
            actions,
            execute: self.execute,
            done: false,
        })
    }

    fn wants_images(&self) -> bool {
        true
    }

    fn tool_estimate(&self) -> Option<Pose> {
        self.plans.back().filter(|p| p.tracking.is_some()).map(|p| p.pose)
    }

    fn pose_tracking(&self) -> Option<PoseTracking> {
        PoseTracking::of(&self.tracking_errors, self.tracking_lost)
    }

    fn predicted_tool_poses(&self) -> Option<Vec<Pose>> {
        self.plans.back().map(|p| p.predicted.clone())
    }
}

/// A tracker failure as the policy reports it.
fn tracking_error(e: PerceptionError) -> ModelError {
    ModelError::Data {
        path: "online tracker".into(),
        message: e.to_string(),
    }
}

/// A learned policy named by its run folder, loaded at its first episode (so that a factory
/// can hand one to every evaluation worker without sharing tensors between threads).
#[derive(Debug)]
pub struct LearnedPolicy {
    run: std::path::PathBuf,
    name: String,
    execute: usize,
    pose: PoseInput,
    inner: Option<DiffusionPolicy>,
}

impl LearnedPolicy {
    /// The policy of `run`, executing `execute` actions of each chunk, its tool pose from
    /// `pose`, reported as `name` (what [`LearnedPolicy::check`] returned).
    pub fn new(run: &std::path::Path, execute: usize, pose: PoseInput, name: &str) -> Self {
        Self {
            run: run.to_owned(),
            name: name.to_owned(),
            execute,
            pose,
            inner: None,
        }
    }

    /// Loads now (what [`Policy::reset`] does the first time), so that a bad run folder is
    /// reported before any rollout starts.
    pub fn check(run: &std::path::Path, execute: usize, pose: PoseInput) -> Result<String, ModelError> {
        let policy = DiffusionPolicy::new(super::policy::load_policy(run, Device::Cpu)?, execute, pose)?;
        Ok(policy.name())
    }

    fn loaded(&mut self) -> Result<&mut DiffusionPolicy, SimError> {
        if self.inner.is_none() {
            let policy = super::policy::load_policy(&self.run, Device::Cpu)
                .and_then(|t| DiffusionPolicy::new(t, self.execute, self.pose.clone()))
                .map_err(|e| SimError::Policy {
                    policy: self.run.display().to_string(),
                    message: e.to_string(),
                })?;
            self.inner = Some(policy);
        }
        self.inner.as_mut().ok_or_else(|| SimError::Policy {
            policy: self.run.display().to_string(),
            message: "not loaded".into(),
        })
    }
}

impl Policy for LearnedPolicy {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn reset(&mut self, instance: &TaskInstance) -> Result<(), SimError> {
        self.loaded()?.reset(instance)
    }

    fn observe(&mut self, state: &RobotState) {
        if let Some(p) = self.inner.as_mut() {
            p.observe(state);
        }
    }

    fn act(&mut self, observation: &Observation<'_>) -> Result<ActionChunk, SimError> {
        self.loaded()?.act(observation)
    }

    fn wants_images(&self) -> bool {
        true
    }

    fn tool_estimate(&self) -> Option<Pose> {
        self.inner.as_ref().and_then(Policy::tool_estimate)
    }

    fn pose_tracking(&self) -> Option<PoseTracking> {
        self.inner.as_ref().and_then(Policy::pose_tracking)
    }

    fn predicted_tool_poses(&self) -> Option<Vec<Pose>> {
        self.inner.as_ref().and_then(Policy::predicted_tool_poses)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_pose_history_is_read_by_time_between_the_poses_seen() {
        let mut poses = VecDeque::new();
        assert!(pose_at(&poses, 1.0).is_none());
        poses.push_back((1.0, Pose::from_translation(0.0, 0.0, 0.0)));
        poses.push_back((1.5, Pose::from_translation(0.1, 0.0, 0.0)));
        poses.push_back((2.0, Pose::from_translation(0.1, 0.2, 0.0)));
        let x = |t: f64| pose_at(&poses, t).unwrap().translation();
        // Before the first: the first (as in training); after the last: the last.
        assert_eq!(x(0.2).x, 0.0);
        assert!((x(9.0).y - 0.2).abs() < 1e-12);
        // At a pose: that pose; between two: linear in time.
        assert!((x(1.5).x - 0.1).abs() < 1e-12);
        assert!((x(1.25).x - 0.05).abs() < 1e-12);
        let mid = x(1.75);
        assert!((mid.x - 0.1).abs() < 1e-12 && (mid.y - 0.1).abs() < 1e-12, "{mid:?}");
    }

    #[test]
    fn tracking_figures_are_medians_and_90th_percentiles_in_centimetres() {
        assert!(PoseTracking::of(&[], 0).is_none());
        let errors: Vec<f64> = (1..=10).map(|k| f64::from(k) * 0.01).collect();
        let t = PoseTracking::of(&errors, 2).unwrap();
        assert_eq!((t.plans, t.lost), (10, 2));
        // Ten values 1…10 cm: the median rounds to the 6th, the 90th percentile to the 9th.
        assert!((t.median_error_cm - 6.0).abs() < 1e-9, "{t:?}");
        assert!((t.p90_error_cm - 9.0).abs() < 1e-9, "{t:?}");
    }
}
