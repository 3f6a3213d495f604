//! Running a trained world model on observations: the API the policy (Stage 2) and the app use.
//!
//! [`WorldModelRunner::pose_latents`] gives `Z^pose` (`[H − 1, width]`), the latents the policy's
//! adaptor reads; [`WorldModelRunner::predict_poses`] decodes the same forward pass to `H − 1`
//! rigid poses (SO(3) projection). [`WorldModelRunner::predict_clip`] runs it on every frame of a
//! tracked clip, from the tracked pose (never the ground truth).

use std::path::Path;

use tch::{Device, Kind, Tensor};

use super::ModelError;
use super::data::TrackedClip;
use super::encoder::RgbFrame;
use super::features::{Encoders, episode_features};
use super::train::{RunInfo, Trained, build_encoders, load};
use super::world::WorldInput;
use crate::pose::{DecodeTolerance, Pose};

/// One observation: the current frame, the instruction and the current tool pose.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// The camera frame.
    pub frame: RgbFrame<'a>,
    /// The instruction.
    pub instruction: &'a str,
    /// The current tool pose (in the frame the model was trained in).
    pub pose: &'a Pose,
    /// Earlier tracked poses, `stride`, `2·stride`, … frames before, nearest first, for a model
    /// with a pose history; missing ones count as the current pose (no motion).
    pub earlier: &'a [Pose],
}

/// A trained world model with its frozen encoders, ready to run.
pub struct WorldModelRunner {
    /// Model, normalization, device.
    pub trained: Trained,
    /// The run's record.
    pub info: RunInfo,
    /// The encoders it was trained with.
    pub encoders: Encoders,
}

impl std::fmt::Debug for WorldModelRunner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorldModelRunner")
            .field("config", &self.info.config)
            .finish()
    }
}

/// The predictions of one frame.
#[derive(Debug)]
pub struct Prediction {
    /// `[H − 1, width]` pose latents.
    pub latents: Tensor,
    /// The decoded future poses, `stride` frames apart.
    pub poses: Vec<Pose>,
}

impl WorldModelRunner {
    /// Loads a run folder (or checkpoint) and its encoders.
    pub fn load(run: &Path, device: Device) -> Result<Self, ModelError> {
        let (trained, info) = load(run, device)?;
        let encoders = build_encoders(&info.image_encoders, &info.text_encoder, info.grid, Device::Cpu)?;
        Ok(Self {
            trained,
            info,
            encoders,
        })
    }

    /// Forward pass on a batch of cached features: `image [B, N, D]`, `text [B, L, Dt]`,
    /// `text_mask [B, L]`; `poses[i]` is sample i's current pose then its earlier ones
    /// (nearest first).
    pub fn predict_features(
        &self,
        image: Tensor,
        text: Tensor,
        text_mask: Tensor,
        poses: &[Vec<Pose>],
    ) -> Result<Vec<Prediction>, ModelError> {
        let (mean, std) = self.trained.normalization.pose();
        let history = self.trained.model.config.history as usize;
        let normalized = |j: usize| {
            let raw: Vec<f64> = poses
                .iter()
                .flat_map(|h| h.get(j).or(h.first()).map(Pose::to_vec16).unwrap_or([0.0; 16]))
                .collect();
            (Tensor::from_slice(&raw).view([-1, 16]).to_kind(Kind::Float) - &mean) / &std
        };
        let earlier: Vec<Tensor> = (1..history).map(normalized).collect();
        let pose = super::world::pose_input(&normalized(0), &earlier);
        let device = self.trained.device;
        let input = WorldInput {
            image: image.to_device(device),
            text: text.to_device(device),
            text_mask: text_mask.to_device(device),
            pose: pose.to_device(device),
        };
        let out = tch::no_grad(|| self.trained.model.forward(&input, false));
        let decoded = (out.poses.to_device(Device::Cpu) * &std + &mean).to_kind(Kind::Double);
        let steps = self.trained.model.config.steps() as usize;
        let values = Vec::<f64>::try_from(decoded.reshape([-1]))?;
        let mut predictions = Vec::with_capacity(poses.len());
        for (row, history) in poses.iter().enumerate() {
            let current = history.first().copied().unwrap_or_default();
            let mut out_poses = Vec::with_capacity(steps);
            for k in 0..steps {
                let offset = (row * steps + k) * 16;
                let pose = Pose::from_vec16_projected(&values[offset..offset + 16], DecodeTolerance::PREDICTION)
                    .map(|d| d.pose)
                    .unwrap_or(current);
                out_poses.push(pose);
            }
            predictions.push(Prediction {
                latents: out.pose_latents.get(row as i64).to_device(Device::Cpu),
                poses: out_poses,
            });
        }
        Ok(predictions)
    }

    /// Forward pass on one observation.
    pub fn predict(&self, observation: &Observation<'_>) -> Result<Prediction, ModelError> {
        let image = self.encoders.encode_images(&[observation.frame])?;
        let (text, mask) = self.encoders.text.encode(&[observation.instruction])?;
        let mut history = vec![*observation.pose];
        history.extend_from_slice(observation.earlier);
        self.predict_features(image, text, mask, &[history])?
            .pop()
            .ok_or_else(|| ModelError::Data {
                path: "observation".into(),
                message: "no prediction".into(),
            })
    }

    /// `Z^pose` of one observation: `[H − 1, width]`.
    pub fn pose_latents(&self, observation: &Observation<'_>) -> Result<Tensor, ModelError> {
        Ok(self.predict(observation)?.latents)
    }

    /// The `H − 1` predicted future poses of one observation.
    pub fn predict_poses(&self, observation: &Observation<'_>) -> Result<Vec<Pose>, ModelError> {
        Ok(self.predict(observation)?.poses)
    }

    /// Predictions from every frame of a tracked clip: `(time, frame the poses are in, poses)`.
    /// Uses (and fills) the clip's feature cache.
    pub fn predict_clip(&self, path: &Path) -> Result<Vec<(f64, String, Vec<Pose>)>, ModelError> {
        let clip = TrackedClip::read(path)?;
        let f = episode_features(&self.encoders, path, &clip.camera, &clip.instruction, clip.len())?;
        let mut out = Vec::with_capacity(clip.len());
        for start in (0..clip.len()).step_by(64) {
            let n = (clip.len() - start).min(64);
            let image = f.image.narrow(0, start as i64, n as i64);
            let text = f.text.unsqueeze(0).repeat([n as i64, 1, 1]);
            let mask = f.text_mask.unsqueeze(0).repeat([n as i64, 1]);
            let stride = self.info.config.stride as usize;
            let history = self.info.config.history as usize;
            let poses: Vec<Vec<Pose>> = (start..start + n)
                .map(|t| (0..history).map(|j| clip.poses[t.saturating_sub(j * stride)]).collect())
                .collect();
            let predictions = self.predict_features(image, text, mask, &poses)?;
            for (i, p) in predictions.into_iter().enumerate() {
                out.push((clip.times[start + i], clip.frame.clone(), p.poses));
            }
        }
        Ok(out)
    }
}
