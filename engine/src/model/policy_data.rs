//! Stage 2's data: robot demonstrations (`p2pt sim collect`, or teleoperated episodes) as
//! training samples for the action expert.
//!
//! Each control step of an episode is a sample: the images of every camera at that step
//! (frozen features, from the same cache as Stage 1), the instruction, the robot state (six arm
//! joints and the gripper opening), the next `C` actions (joint targets and gripper command;
//! past the episode's end the last action repeats, as RDT pads) and the tool pose the policy
//! sees. That pose comes from the pixels-to-poses tracker (`/tool/pose`, written by
//! `p2pt pipeline run`) unless the run is labelled [`PoseSource::Oracle`], which reads the
//! simulator's ground truth.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use super::ModelError;
use super::features::{Encoders, episode_features};
use super::predict::WorldModelRunner;
use crate::episode::{EpisodeReader, Record};
use crate::perception::clip::at_time;
use crate::pose::Pose;
use crate::progress::Progress;

/// Numbers per robot state and per action: six UR10e joints and the gripper.
pub const ROBOT_DIM: usize = 7;

/// Where the tool pose the policy sees comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseSource {
    /// The pixels-to-poses tracker (`/tool/pose`), as a real deployment has it.
    Tracked,
    /// The simulator's exact pose (`/tool/pose_ground_truth`): an oracle, for comparison only.
    Oracle,
}

impl PoseSource {
    /// Parses `tracked` or `oracle`.
    pub fn parse(name: &str) -> Result<Self, ModelError> {
        match name {
            "tracked" => Ok(Self::Tracked),
            "oracle" => Ok(Self::Oracle),
            other => Err(ModelError::Config {
                origin: "--pose-source".into(),
                field: "pose_source".into(),
                value: other.into(),
                reason: "expected tracked or oracle".into(),
            }),
        }
    }

    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Tracked => "tracked",
            Self::Oracle => "oracle",
        }
    }
}

/// One robot demonstration, step by step.
#[derive(Debug, Clone)]
pub struct RobotEpisode {
    /// File name in its dataset.
    pub file: String,
    /// The episode.
    pub path: PathBuf,
    /// Task name.
    pub task: String,
    /// The instruction.
    pub instruction: String,
    /// Control rate (Hz).
    pub control_hz: f64,
    /// Cameras, sorted by name (the first one is the world model's view).
    pub cameras: Vec<String>,
    /// Step times (s): the first camera's image times.
    pub times: Vec<f64>,
    /// Joint positions and gripper opening (m) per step.
    pub states: Vec<[f64; ROBOT_DIM]>,
    /// Joint targets and gripper command (m) per step.
    pub actions: Vec<[f64; ROBOT_DIM]>,
    /// The tool pose the policy sees per step (world frame).
    pub poses: Vec<Pose>,
}

fn nearest<T: Copy>(items: &[(f64, T)], t: f64) -> Option<T> {
    let i = items.partition_point(|(s, _)| *s < t);
    let mut best: Option<(f64, T)> = None;
    for j in [i.wrapping_sub(1), i] {
        if let Some(&(s, v)) = items.get(j) {
            let d = (s - t).abs();
            if d < 1e-3 && best.is_none_or(|(b, _)| d < b) {
                best = Some((d, v));
            }
        }
    }
    best.map(|(_, v)| v)
}

impl RobotEpisode {
    /// Reads a robot episode; the error names the file and the missing channel.
    pub fn read(path: &Path, source: PoseSource) -> Result<Self, ModelError> {
        let reader = EpisodeReader::open(path)?;
        let bad = |message: String| ModelError::Data {
            path: path.to_owned(),
            message,
        };
        let mut cameras: Vec<String> = reader
            .topics()
            .iter()
            .filter_map(|t| t.strip_prefix("/camera/")?.strip_suffix("/image"))
            .map(str::to_owned)
            .collect();
        cameras.sort();
        cameras.dedup();
        let first = cameras
            .first()
            .cloned()
            .ok_or_else(|| bad("no camera images (/camera/<name>/image): the policy needs them".into()))?;
        let mut times = Vec::new();
        let mut joints: Vec<(f64, [f64; 6])> = Vec::new();
        let mut gripper: Vec<(f64, f64)> = Vec::new();
        let mut actions: Vec<(f64, [f64; ROBOT_DIM])> = Vec::new();
        let mut poses: Vec<(f64, Pose)> = Vec::new();
        let want_truth = source == PoseSource::Oracle;
        for record in reader.records() {
            match record? {
                Record::Image { t, camera, .. } if camera == first => times.push(t),
                Record::JointState { t, positions, .. } if positions.len() >= 6 => {
                    let mut q = [0.0; 6];
                    q.copy_from_slice(&positions[..6]);
                    joints.push((t, q));
                }
                Record::Gripper { t, width, .. } => gripper.push((t, width)),
                Record::Action {
                    t,
                    joint_targets,
                    gripper: g,
                } if joint_targets.len() == 6 => {
                    let mut a = [0.0; ROBOT_DIM];
                    a[..6].copy_from_slice(&joint_targets);
                    a[6] = g;
                    actions.push((t, a));
                }
                Record::ToolPose {
                    t,
                    frame_from_tool,
                    ground_truth,
                    ..
                } if ground_truth == want_truth => poses.push((t, frame_from_tool)),
                _ => {}
            }
        }
        if times.is_empty() {
            return Err(bad(format!("/camera/{first}/image has no frames")));
        }
        let channel = |name: &str, empty: bool| {
            if empty {
                Err(bad(format!("no {name}: not a robot demonstration")))
            } else {
                Ok(())
            }
        };
        channel("/robot/joint_state", joints.is_empty())?;
        channel("/robot/gripper", gripper.is_empty())?;
        channel("/action", actions.is_empty())?;
        if poses.is_empty() {
            return Err(bad(match source {
                PoseSource::Tracked => "no tracked tool poses on /tool/pose: run `p2pt pipeline run` on the episodes first, or train with --pose-source oracle (labelled oracle: the simulator's exact pose)".into(),
                PoseSource::Oracle => "no /tool/pose_ground_truth: the oracle pose needs simulated episodes".into(),
            }));
        }
        joints.sort_by(|a, b| a.0.total_cmp(&b.0));
        gripper.sort_by(|a, b| a.0.total_cmp(&b.0));
        actions.sort_by(|a, b| a.0.total_cmp(&b.0));
        poses.sort_by(|a, b| a.0.total_cmp(&b.0));
        times.sort_by(f64::total_cmp);
        let mut states = Vec::with_capacity(times.len());
        let mut acts = Vec::with_capacity(times.len());
        let mut seen = Vec::with_capacity(times.len());
        for &t in &times {
            let missing = |what: &str| bad(format!("no {what} at the image of t = {t:.3} s"));
            let q = nearest(&joints, t).ok_or_else(|| missing("/robot/joint_state"))?;
            let g = nearest(&gripper, t).ok_or_else(|| missing("/robot/gripper"))?;
            let a = nearest(&actions, t).ok_or_else(|| missing("/action"))?;
            let p = at_time(&poses, t).ok_or_else(|| missing("tool pose"))?;
            let mut s = [0.0; ROBOT_DIM];
            s[..6].copy_from_slice(&q);
            s[6] = g;
            states.push(s);
            acts.push(a);
            seen.push(p);
        }
        let meta = reader.meta();
        Ok(Self {
            file: path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            path: path.to_owned(),
            task: meta.task.clone(),
            instruction: meta.instruction.clone(),
            control_hz: meta.fps,
            cameras,
            times,
            states,
            actions: acts,
            poses: seen,
        })
    }

    /// Steps.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether it has no steps.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }
}

/// Normalization statistics of a policy's training data, saved with its checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyNormalization {
    /// Mean of each state entry.
    pub state_mean: Vec<f64>,
    /// Its standard deviation (floored).
    pub state_std: Vec<f64>,
    /// Mean of each action entry.
    pub action_mean: Vec<f64>,
    /// Its standard deviation (floored).
    pub action_std: Vec<f64>,
    /// Mean of each of the 16 tool-pose entries (the current-pose variant's input).
    pub pose_mean: Vec<f64>,
    /// Its standard deviation (1 where constant).
    pub pose_std: Vec<f64>,
}

fn stats(rows: impl Iterator<Item = Vec<f64>>, floor: f64) -> (Vec<f64>, Vec<f64>) {
    let rows: Vec<Vec<f64>> = rows.collect();
    let d = rows.first().map_or(0, Vec::len);
    let n = rows.len().max(1) as f64;
    let mut mean = vec![0.0; d];
    for r in &rows {
        for (m, v) in mean.iter_mut().zip(r) {
            *m += v / n;
        }
    }
    let mut var = vec![0.0; d];
    for r in &rows {
        for ((s, v), m) in var.iter_mut().zip(r).zip(&mean) {
            *s += (v - m).powi(2) / n;
        }
    }
    let std = var
        .into_iter()
        .map(|v| {
            let s = v.sqrt();
            if s < floor { 1.0f64.max(floor) } else { s }
        })
        .collect();
    (mean, std)
}

impl PolicyNormalization {
    /// Statistics of `episodes`.
    pub fn of(episodes: &[RobotEpisode]) -> Self {
        let (state_mean, state_std) = stats(episodes.iter().flat_map(|e| e.states.iter().map(|s| s.to_vec())), 1e-3);
        let (action_mean, action_std) = stats(episodes.iter().flat_map(|e| e.actions.iter().map(|s| s.to_vec())), 1e-3);
        let (pose_mean, pose_std) = stats(
            episodes
                .iter()
                .flat_map(|e| e.poses.iter().map(|p| p.to_vec16().to_vec())),
            1e-6,
        );
        Self {
            state_mean,
            state_std,
            action_mean,
            action_std,
            pose_mean,
            pose_std,
        }
    }

    fn tensors(mean: &[f64], std: &[f64]) -> (Tensor, Tensor) {
        (
            Tensor::from_slice(mean).to_kind(Kind::Float),
            Tensor::from_slice(std).to_kind(Kind::Float),
        )
    }

    /// `(mean, std)` of the state, `[7]`.
    pub fn state(&self) -> (Tensor, Tensor) {
        Self::tensors(&self.state_mean, &self.state_std)
    }

    /// `(mean, std)` of the actions, `[7]`.
    pub fn action(&self) -> (Tensor, Tensor) {
        Self::tensors(&self.action_mean, &self.action_std)
    }

    /// `(mean, std)` of the pose, `[16]`.
    pub fn pose(&self) -> (Tensor, Tensor) {
        Self::tensors(&self.pose_mean, &self.pose_std)
    }
}

/// Rows of `[f64; N]`-like vectors as a `[F, N]` float tensor.
pub(crate) fn rows_tensor<const N: usize>(rows: &[[f64; N]]) -> Tensor {
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    Tensor::from_slice(&flat)
        .view([rows.len() as i64, N as i64])
        .to_kind(Kind::Float)
}

/// The world model's pose latents for every step of `episode`, from the features of its first
/// camera and the poses it sees: `[T, H − 1, width]`.
pub fn episode_latents(
    runner: &WorldModelRunner,
    episode: &RobotEpisode,
    image: &Tensor,
    text: &Tensor,
    text_mask: &Tensor,
) -> Result<Tensor, ModelError> {
    let stride = runner.info.config.stride as usize;
    let history = runner.info.config.history as usize;
    let mut parts = Vec::new();
    for start in (0..episode.len()).step_by(128) {
        let n = (episode.len() - start).min(128);
        let poses: Vec<Vec<Pose>> = (start..start + n)
            .map(|t| {
                (0..history)
                    .map(|j| episode.poses[t.saturating_sub(j * stride)])
                    .collect()
            })
            .collect();
        let img = image.narrow(0, start as i64, n as i64);
        let txt = text.unsqueeze(0).repeat([n as i64, 1, 1]);
        let mask = text_mask.unsqueeze(0).repeat([n as i64, 1]);
        let predictions = runner.predict_features(img, txt, mask, &poses)?;
        parts.push(Tensor::stack(
            &predictions
                .iter()
                .map(|p| p.latents.shallow_clone())
                .collect::<Vec<_>>(),
            0,
        ));
    }
    Ok(Tensor::cat(&parts, 0))
}

/// A policy's data in tensors: every step of every episode, concatenated.
#[derive(Debug)]
pub struct PolicyData {
    /// The episodes.
    pub episodes: Vec<RobotEpisode>,
    /// First step index of each episode in the concatenation.
    pub offsets: Vec<usize>,
    /// `[F, N·cameras, D]` image tokens of every camera.
    pub image: Tensor,
    /// `[E, L, Dt]` instruction tokens per episode.
    pub text: Tensor,
    /// `[E, L]` their masks.
    pub text_mask: Tensor,
    /// `[F, 7]` normalized states.
    pub state: Tensor,
    /// `[F, 7]` normalized actions.
    pub action: Tensor,
    /// `[F, 16]` normalized tool poses.
    pub pose: Tensor,
    /// `[F, H − 1, width]` world-model pose latents (when a world model is used).
    pub latents: Option<Tensor>,
    /// `[E]` control rate per episode (Hz).
    pub frequency: Vec<f64>,
    /// The normalization in use.
    pub normalization: PolicyNormalization,
}

/// Reads `files`, their features for every camera (cached), and with a world model its pose
/// latents; normalizes with `normalization` (a resumed run's) or the statistics of the episodes
/// whose file name `for_statistics` accepts (the training split).
pub fn prepare_policy_data(
    files: &[PathBuf],
    source: PoseSource,
    encoders: &Encoders,
    world_model: Option<&WorldModelRunner>,
    normalization: Option<&PolicyNormalization>,
    for_statistics: &dyn Fn(&str) -> bool,
    progress: &dyn Progress,
) -> Result<PolicyData, ModelError> {
    let mut episodes = Vec::with_capacity(files.len());
    progress.begin("read episodes", files.len() as u64);
    for f in files {
        episodes.push(RobotEpisode::read(f, source)?);
        progress.advance(1);
    }
    progress.end();
    let cameras = episodes.first().map(|e| e.cameras.clone()).unwrap_or_default();
    for e in &episodes {
        if e.cameras != cameras {
            return Err(ModelError::Data {
                path: e.path.clone(),
                message: format!(
                    "cameras {:?}, while {} has {:?}: a policy needs the same views in every episode",
                    e.cameras, episodes[0].file, cameras
                ),
            });
        }
    }
    let normalization = match normalization {
        Some(n) => n.clone(),
        None => {
            let chosen: Vec<RobotEpisode> = episodes.iter().filter(|e| for_statistics(&e.file)).cloned().collect();
            // With no episode chosen the run fails later, naming the split; statistics of all
            // of them keep the tensors well-formed until then.
            PolicyNormalization::of(if chosen.is_empty() { &episodes } else { &chosen })
        }
    };
    let mut image = Vec::new();
    let mut text = Vec::new();
    let mut masks = Vec::new();
    let mut latents = Vec::new();
    let mut offsets = Vec::new();
    let mut total = 0;
    progress.begin("features", episodes.len() as u64);
    for e in &episodes {
        offsets.push(total);
        total += e.len();
        let mut views = Vec::new();
        let mut txt = None;
        for camera in &cameras {
            let f = episode_features(encoders, &e.path, camera, &e.instruction, e.len())?;
            views.push(f.image);
            txt = Some((f.text, f.text_mask));
        }
        let (t, m) = txt.ok_or_else(|| ModelError::Data {
            path: e.path.clone(),
            message: "no cameras".into(),
        })?;
        if let Some(runner) = world_model {
            latents.push(episode_latents(runner, e, &views[0], &t, &m)?);
        }
        image.push(Tensor::cat(&views, 1));
        text.push(t);
        masks.push(m);
        progress.advance(1);
    }
    progress.end();
    // Text lengths differ between instructions: pad to the longest.
    let longest = text.iter().map(|t| t.size()[0]).max().unwrap_or(1);
    let text: Vec<Tensor> = text
        .iter()
        .map(|t| t.constant_pad_nd([0, 0, 0, longest - t.size()[0]]))
        .collect();
    let masks: Vec<Tensor> = masks
        .iter()
        .map(|m| m.constant_pad_nd([0, longest - m.size()[0]]))
        .collect();
    let (sm, ss) = normalization.state();
    let (am, as_) = normalization.action();
    let (pm, ps) = normalization.pose();
    let states: Vec<[f64; ROBOT_DIM]> = episodes.iter().flat_map(|e| e.states.iter().copied()).collect();
    let actions: Vec<[f64; ROBOT_DIM]> = episodes.iter().flat_map(|e| e.actions.iter().copied()).collect();
    let poses: Vec<[f64; 16]> = episodes
        .iter()
        .flat_map(|e| e.poses.iter().map(Pose::to_vec16))
        .collect();
    Ok(PolicyData {
        frequency: episodes.iter().map(|e| e.control_hz).collect(),
        offsets,
        image: Tensor::cat(&image, 0).to_kind(Kind::Float).to_device(Device::Cpu),
        text: Tensor::stack(&text, 0).to_kind(Kind::Float),
        text_mask: Tensor::stack(&masks, 0),
        state: (rows_tensor(&states) - sm) / ss,
        action: (rows_tensor(&actions) - am) / as_,
        pose: (rows_tensor(&poses) - pm) / ps,
        latents: (!latents.is_empty()).then(|| Tensor::cat(&latents, 0)),
        episodes,
        normalization,
    })
}

/// One batch for the expert: conditions and the normalized target chunk.
#[derive(Debug)]
pub struct PolicyBatch {
    /// `[B, C, 7]` normalized target actions.
    pub actions: Tensor,
    /// `[B, 7]` normalized state.
    pub state: Tensor,
    /// `[B, 16]` normalized tool pose.
    pub pose: Tensor,
    /// `[B, H − 1, width]` pose latents.
    pub latents: Option<Tensor>,
    /// `[B, N, D]` image tokens.
    pub image: Tensor,
    /// `[B, L, Dt]`.
    pub text: Tensor,
    /// `[B, L]`.
    pub text_mask: Tensor,
    /// `[B]` control rate.
    pub frequency: Tensor,
}

impl PolicyData {
    /// `(episode, step)` of every sample.
    pub fn samples(&self) -> Vec<(usize, usize)> {
        self.episodes
            .iter()
            .enumerate()
            .flat_map(|(e, ep)| (0..ep.len()).map(move |t| (e, t)))
            .collect()
    }

    /// The batch of `samples` with chunks of `chunk` actions (the last action repeats past the
    /// episode's end).
    pub fn batch(&self, samples: &[(usize, usize)], chunk: usize, device: Device) -> PolicyBatch {
        let mut now = Vec::with_capacity(samples.len());
        let mut future = Vec::with_capacity(samples.len() * chunk);
        let mut episode = Vec::with_capacity(samples.len());
        let mut frequency = Vec::with_capacity(samples.len());
        for &(e, t) in samples {
            let base = self.offsets[e];
            let len = self.episodes[e].len();
            now.push((base + t) as i64);
            episode.push(e as i64);
            frequency.push(self.frequency[e] as f32);
            for k in 0..chunk {
                future.push((base + (t + k).min(len - 1)) as i64);
            }
        }
        let idx = |v: &[i64]| Tensor::from_slice(v);
        let b = samples.len() as i64;
        let now_t = idx(&now);
        let ep = idx(&episode);
        PolicyBatch {
            actions: self
                .action
                .index_select(0, &idx(&future))
                .view([b, chunk as i64, ROBOT_DIM as i64])
                .to_device(device),
            state: self.state.index_select(0, &now_t).to_device(device),
            pose: self.pose.index_select(0, &now_t).to_device(device),
            latents: self
                .latents
                .as_ref()
                .map(|l| l.index_select(0, &now_t).to_device(device)),
            image: self.image.index_select(0, &now_t).to_device(device),
            text: self.text.index_select(0, &ep).to_device(device),
            text_mask: self.text_mask.index_select(0, &ep).to_device(device),
            frequency: Tensor::from_slice(&frequency).to_device(device),
        }
    }
}

/// Counts of episodes per task (for reports).
pub fn tasks_of(episodes: &[RobotEpisode]) -> BTreeMap<String, usize> {
    let mut out = BTreeMap::new();
    for e in episodes {
        *out.entry(e.task.clone()).or_insert(0) += 1;
    }
    out
}
