//! A trained Stage-2 policy as an [`engine::sim::policy::Policy`](crate::sim::policy::Policy):
//! camera images → frozen features; tool pose → the frozen world model → pose latents; the
//! action expert samples a chunk with DPM-Solver++; the chunk is de-normalized to joint targets
//! and gripper commands. `p2pt eval --policy <run>` and the app's runner serve it unchanged.
//!
//! Each plan is kept ([`PlanTrace`]): the world model's predicted future tool poses, the chunk,
//! and every denoising iteration, for the app's live view and its step-through.

use std::collections::VecDeque;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

use super::ModelError;
use super::diffusion::Scheduler;
use super::encoder::RgbFrame;
use super::expert::PoseConditioning;
use super::policy::{TrainedPolicy, gaussian, sample_chunks};
use super::policy_data::{PolicyBatch, PoseSource, ROBOT_DIM};
use crate::pose::Pose;
use crate::sim::SimError;
use crate::sim::policy::{ActionChunk, Observation, Policy};
use crate::sim::task::TaskInstance;
use crate::sim::world::{Action, RobotState};

/// One plan: what the policy saw and produced at one replanning step.
#[derive(Debug, Clone)]
pub struct PlanTrace {
    /// Simulation time of the observation (s).
    pub t: f64,
    /// The tool pose the policy used (world frame).
    pub pose: Pose,
    /// The world model's predicted future tool poses (empty for variants without it).
    pub predicted: Vec<Pose>,
    /// The sampled chunk (joint targets + gripper), de-normalized.
    pub chunk: Vec<[f64; ROBOT_DIM]>,
    /// The clean-chunk estimate at every denoising iteration, de-normalized.
    pub denoising: Vec<Vec<[f64; ROBOT_DIM]>>,
    /// Wall time of the plan (s).
    pub latency_s: f64,
}

/// A trained policy ready to act in the simulator.
pub struct DiffusionPolicy {
    trained: TrainedPolicy,
    scheduler: Box<dyn Scheduler>,
    execute: usize,
    instruction: String,
    text: Option<(Tensor, Tensor)>,
    poses: VecDeque<Pose>,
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
    /// before the next plan.
    pub fn new(trained: TrainedPolicy, execute: usize) -> Result<Self, ModelError> {
        if trained.info.pose_source == PoseSource::Tracked {
            tracing::warn!(
                "the policy was trained on tracked poses; in the simulator it is given the simulator's pose (the online tracker is not wired into the executor yet)"
            );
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
            rng: ChaCha8Rng::seed_from_u64(0),
            plans: VecDeque::new(),
        })
    }

    /// The trained policy.
    pub fn trained(&self) -> &TrainedPolicy {
        &self.trained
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
                .find(|(n, _)| n == camera)
                .map(|(_, f)| f)
                .ok_or_else(|| ModelError::Data {
                    path: "observation".into(),
                    message: format!(
                        "no image from camera '{camera}' (the policy was trained on {:?}; got {:?})",
                        info.cameras,
                        observation.images.iter().map(|(n, _)| n).collect::<Vec<_>>()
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
        let pose = observation.robot.tool;
        let mut predicted = Vec::new();
        let latents = match (&self.trained.world_model, info.config.conditioning.uses_world_model()) {
            (Some(wm), true) => {
                let stride = wm.info.config.stride as usize;
                // As in training: a pose from before the episode's first is its first.
                let oldest = self.poses.front().copied().unwrap_or(pose);
                let history: Vec<Pose> = (0..wm.info.config.history as usize)
                    .map(|j| {
                        self.poses
                            .len()
                            .checked_sub(1 + j * stride)
                            .and_then(|i| self.poses.get(i))
                            .copied()
                            .unwrap_or(oldest)
                    })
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
        // In the simulator the pose comes from the simulator (the online tracker is not wired
        // into the executor yet): any variant that reads a pose runs as an oracle.
        let oracle = if info.config.conditioning != PoseConditioning::None {
            " (oracle pose)"
        } else {
            ""
        };
        format!("{}-{}{oracle}", info.config.conditioning.name(), info.config.name)
    }

    fn reset(&mut self, instance: &TaskInstance) -> Result<(), SimError> {
        self.poses.clear();
        self.plans.clear();
        self.rng = ChaCha8Rng::seed_from_u64(instance.seed ^ 0xD1FF);
        Ok(())
    }

    fn observe(&mut self, state: &RobotState) {
        self.poses.push_back(state.tool);
        // Keep what the world model's history reaches back to.
        let keep = self.trained.world_model.as_ref().map_or(1, |w| {
            (w.info.config.history.max(1) as usize - 1) * w.info.config.stride.max(1) as usize + 1
        });
        while self.poses.len() > keep {
            self.poses.pop_front();
        }
    }

    fn act(&mut self, observation: &Observation<'_>) -> Result<ActionChunk, SimError> {
        let trace = self.plan(observation).map_err(|e| self.policy_error(e))?;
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
}

/// A learned policy named by its run folder, loaded at its first episode (so that a factory
/// can hand one to every evaluation worker without sharing tensors between threads).
#[derive(Debug)]
pub struct LearnedPolicy {
    run: std::path::PathBuf,
    name: String,
    execute: usize,
    inner: Option<DiffusionPolicy>,
}

impl LearnedPolicy {
    /// The policy of `run`, executing `execute` actions of each chunk, reported as `name`
    /// (what [`LearnedPolicy::check`] returned).
    pub fn new(run: &std::path::Path, execute: usize, name: &str) -> Self {
        Self {
            run: run.to_owned(),
            name: name.to_owned(),
            execute,
            inner: None,
        }
    }

    /// Loads now (what [`Policy::reset`] does the first time), so that a bad run folder is
    /// reported before any rollout starts.
    pub fn check(run: &std::path::Path, execute: usize) -> Result<String, ModelError> {
        let policy = DiffusionPolicy::new(super::policy::load_policy(run, Device::Cpu)?, execute)?;
        Ok(policy.name())
    }

    fn loaded(&mut self) -> Result<&mut DiffusionPolicy, SimError> {
        if self.inner.is_none() {
            let policy = super::policy::load_policy(&self.run, Device::Cpu)
                .and_then(|t| DiffusionPolicy::new(t, self.execute))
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
}
