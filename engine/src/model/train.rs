//! Training the world model: data preparation over cached features, AdamW with warm-up and
//! cosine decay, gradient clipping, optional EMA, checkpoints that resume exactly (the
//! optimizer's moments are saved too), scalars to CSV and to whoever observes the run.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor, nn};

use super::ModelError;
use super::data::{Selection, TrackedClip, is_validation, select};
use super::encoder::{EncoderSpec, image_encoder, text_encoder};
use super::features::{Encoders, episode_features};
use super::optim::AdamW;
use super::store::{LoadOptions, load_tensors_strict, metadata_json, read_tensors};
use super::world::{
    InputShape, Normalization, PoseLoss, PoseMetric, WorldInput, WorldModel, WorldModelConfig, parameter_count,
    pose_input, surface_moments,
};
use crate::progress::Progress;

/// Format tag of world-model checkpoints.
pub const FORMAT: &str = "p2pt-world-model/2";

/// Settings of a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Optimizer steps.
    pub steps: usize,
    /// Samples per step.
    pub batch_size: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Linear warm-up steps (then cosine decay to 10 % of the peak).
    pub warmup_steps: usize,
    /// AdamW decoupled weight decay.
    pub weight_decay: f64,
    /// Largest gradient norm (clipped above).
    pub grad_clip: f64,
    /// EMA decay of the weights kept for evaluation (`None`: no EMA).
    pub ema: Option<f64>,
    /// Seed of initialisation, sampling and augmentation.
    pub seed: u64,
    /// Share of clips held out for validation (by clip, never by frame).
    pub val_fraction: f64,
    /// Steps between validation losses.
    pub val_every: usize,
    /// Steps between checkpoints.
    pub checkpoint_every: usize,
    /// Augmentation: standard deviation of the noise added to the normalized current pose (the
    /// same offset to the whole history, so the motion it shows stays exact).
    pub pose_noise: f64,
    /// Augmentation: probability that the image features come from a neighbouring frame.
    pub frame_jitter: f64,
    /// What the pose loss (and so the validation loss that picks the best step) measures.
    pub pose_loss: PoseLoss,
    /// Before the first step of a new run (with a pose history), fit the motion gains robustly
    /// to the training windows ([`WorldModel::fit_motion_prior`]), so that training starts from
    /// a linear extrapolation of the pose history instead of the constant pose and that start is
    /// the first candidate for the best validation step; and leave out of training and
    /// validation the windows that prior marks as tracker jumps.
    pub motion_prior: bool,
    /// After training, fit per future step how much of the trained model's change to the
    /// motion prior's prediction to keep (`poses = prior + blend ⊙ change`, a grid of 21
    /// values in [0, 1]) to the validation windows — the lowest mean surface-point distance —
    /// and save the best weights with it: at the steps where the transformer does not beat
    /// the prior on clips it never trained on, the model falls back on the prior. Needs a
    /// validation split; off (or without one) the weights are kept as trained (blend 1).
    pub blend: bool,
    /// Mixed precision on CUDA: the forward pass and the loss under float16 autocast
    /// (`tch::autocast`), the backward pass with dynamic loss scaling
    /// ([`super::optim::LossScale`]). No effect on the CPU (libtorch's CPU autocast is not worth
    /// it at these sizes); not yet run on a GPU by the project.
    pub autocast: bool,
    /// Clip selection.
    pub selection: Selection,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            steps: 2000,
            batch_size: 64,
            lr: 5e-4,
            warmup_steps: 100,
            weight_decay: 0.01,
            grad_clip: 1.0,
            ema: None,
            seed: 0,
            val_fraction: 0.15,
            val_every: 100,
            checkpoint_every: 500,
            pose_noise: 0.02,
            frame_jitter: 0.2,
            pose_loss: PoseLoss::default(),
            motion_prior: true,
            blend: true,
            autocast: false,
            selection: Selection::default(),
        }
    }
}

impl TrainConfig {
    /// Learning rate at `step`.
    pub fn lr_at(&self, step: usize) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let span = self.steps.saturating_sub(self.warmup_steps).max(1) as f64;
        let progress = ((step - self.warmup_steps) as f64 / span).min(1.0);
        let floor = 0.1 * self.lr;
        floor + (self.lr - floor) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
    }

    /// Checks the fields; the error names the one at fault.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field: &str, value: String, reason: &str| {
            Err(ModelError::Config {
                origin: "training config".into(),
                field: field.into(),
                value,
                reason: reason.into(),
            })
        };
        if self.steps == 0 || self.batch_size == 0 {
            return bad(
                "steps/batch_size",
                format!("{}/{}", self.steps, self.batch_size),
                "must be at least 1",
            );
        }
        if !(self.lr > 0.0 && self.lr < 1.0) {
            return bad("lr", self.lr.to_string(), "must be in (0, 1)");
        }
        if let Some(d) = self.ema
            && !(0.0..1.0).contains(&d)
        {
            return bad("ema", d.to_string(), "must be in [0, 1)");
        }
        if !(0.0..1.0).contains(&self.weight_decay) {
            return bad("weight_decay", self.weight_decay.to_string(), "must be in [0, 1)");
        }
        if !(0.0..0.9).contains(&self.val_fraction) {
            return bad("val_fraction", self.val_fraction.to_string(), "must be in [0, 0.9)");
        }
        Ok(())
    }
}

/// Scalars of one logged step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Scalars {
    /// Step (1-based: after this many optimizer steps).
    pub step: usize,
    /// Total training loss.
    pub loss: f64,
    /// Pose loss.
    pub pose_loss: f64,
    /// Frame loss.
    pub frame_loss: f64,
    /// Learning rate.
    pub lr: f64,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Training samples per second (this step).
    pub samples_per_s: f64,
    /// Validation pose loss, on the steps it is measured.
    pub val_pose_loss: Option<f64>,
}

/// Receives the scalars of a run as it goes (a terminal bar, a Rerun stream, the app's plot).
pub trait TrainObserver {
    /// Called after every step.
    fn scalars(&self, scalars: &Scalars);
}

/// A trained model with what it needs to run: encoders, normalization, config.
pub struct Trained {
    /// The model.
    pub model: WorldModel,
    /// Its parameters.
    pub vs: nn::VarStore,
    /// Normalization statistics.
    pub normalization: Normalization,
    /// Encoder specs.
    pub encoders: Vec<EncoderSpec>,
    /// Device.
    pub device: Device,
}

impl std::fmt::Debug for Trained {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trained").field("config", &self.model.config).finish()
    }
}

/// The run's data in tensors: every usable frame of every clip, concatenated.
#[derive(Debug)]
pub struct Prepared {
    /// The clips.
    pub clips: Vec<TrackedClip>,
    /// `[F, N, D]` image tokens.
    pub image: Tensor,
    /// `[F, 16]` normalized tracked poses.
    pub pose: Tensor,
    /// `[F, D]` normalized pooled features (frame-head targets).
    pub pooled: Tensor,
    /// `[C, L, Dt]` text tokens per clip.
    pub text: Tensor,
    /// `[C, L]` text masks.
    pub text_mask: Tensor,
    /// `[C, 12]` each clip's tool surface moments ([`surface_moments`]), for the point loss.
    pub moments: Tensor,
    /// `[16]` the normalization's pose standard deviations.
    pub pose_std: Tensor,
    /// First frame index of each clip in the concatenation.
    pub offsets: Vec<usize>,
    /// Windows `(clip, first frame within clip)` whose whole horizon is tracked (no lost frame).
    pub windows: Vec<(usize, usize)>,
    /// Frames newly encoded (not read from the cache).
    pub encoded_clips: usize,
}

/// Reads clips and their features; frames of all clips are concatenated.
pub fn prepare(
    files: &[PathBuf],
    encoders: &Encoders,
    config: &WorldModelConfig,
    normalization: Option<&Normalization>,
    progress: &dyn Progress,
) -> Result<(Prepared, Normalization), ModelError> {
    progress.begin("features", files.len() as u64);
    let mut clips = Vec::new();
    let mut images = Vec::new();
    let mut texts = Vec::new();
    let mut masks = Vec::new();
    let mut encoded = 0;
    for file in files {
        if progress.cancelled() {
            return Err(ModelError::Cancelled);
        }
        let clip = TrackedClip::read(file)?;
        let f = episode_features(encoders, file, &clip.camera, &clip.instruction, clip.len())?;
        encoded += usize::from(f.computed);
        images.push(f.image);
        texts.push(f.text);
        masks.push(f.text_mask);
        clips.push(clip);
        progress.advance(1);
    }
    progress.end();
    let image = Tensor::cat(&images, 0);
    let raw_pose: Vec<f64> = clips
        .iter()
        .flat_map(|c| c.poses.iter().flat_map(|p| p.to_vec16()))
        .collect();
    let raw_pose = Tensor::from_slice(&raw_pose).view([-1, 16]).to_kind(Kind::Float);
    let pooled = image.select(1, 0);
    let normalization = match normalization {
        Some(n) => n.clone(),
        None => {
            let stats = |t: &Tensor| -> (Vec<f64>, Vec<f64>) {
                let mean = t.mean_dim(0, false, Kind::Double);
                let std = t.to_kind(Kind::Double).std_dim(0, false, false);
                let std = std.where_self(&std.gt(1e-6), &std.ones_like());
                (
                    Vec::<f64>::try_from(mean).unwrap_or_default(),
                    Vec::<f64>::try_from(std).unwrap_or_default(),
                )
            };
            let (pose_mean, pose_std) = stats(&raw_pose);
            let (feature_mean, feature_std) = stats(&pooled);
            Normalization {
                pose_mean,
                pose_std,
                feature_mean,
                feature_std,
            }
        }
    };
    let (pm, ps) = normalization.pose();
    let (fm, fs) = normalization.features();
    let pose = (raw_pose - pm) / &ps;
    let pooled = (pooled - fm) / fs;
    // Text tokens padded to one length.
    let len = texts.iter().map(|t| t.size()[0]).max().unwrap_or(1);
    let pad = |t: &Tensor, dims: usize| {
        let missing = len - t.size()[0];
        if dims == 2 {
            t.constant_pad_nd([0, 0, 0, missing])
        } else {
            t.constant_pad_nd([0, missing])
        }
    };
    let text = Tensor::stack(&texts.iter().map(|t| pad(t, 2)).collect::<Vec<_>>(), 0);
    let text_mask = Tensor::stack(&masks.iter().map(|t| pad(t, 1)).collect::<Vec<_>>(), 0);
    // Each category's surface moments once (the library has a tool of every category).
    let library = crate::tool::ToolLibrary::builtin();
    let mut by_category: BTreeMap<crate::tool::ToolCategory, [f64; 12]> = BTreeMap::new();
    let mut moments = Vec::with_capacity(12 * clips.len());
    for clip in &clips {
        let m = match by_category.entry(clip.category) {
            std::collections::btree_map::Entry::Occupied(known) => *known.get(),
            std::collections::btree_map::Entry::Vacant(new) => {
                let tool = library.get(clip.category).ok_or_else(|| ModelError::Data {
                    path: clip.path.clone(),
                    message: format!("no tool of category {} in the library", clip.category),
                })?;
                *new.insert(surface_moments(&tool.mesh.sample_surface(2000, 0)))
            }
        };
        moments.extend(m);
    }
    let moments = Tensor::from_slice(&moments).view([-1, 12]).to_kind(Kind::Float);
    let span = (config.steps() * config.stride) as usize;
    let past = ((config.history - 1) * config.stride) as usize;
    let mut offsets = Vec::with_capacity(clips.len());
    let mut windows = Vec::new();
    let mut offset = 0;
    for (c, clip) in clips.iter().enumerate() {
        offsets.push(offset);
        offset += clip.len();
        for t in past..clip.len().saturating_sub(span) {
            if !clip.lost[t - past..=t + span].iter().any(|&l| l) {
                windows.push((c, t));
            }
        }
    }
    Ok((
        Prepared {
            clips,
            image,
            pose,
            pooled,
            text,
            text_mask,
            moments,
            pose_std: ps,
            offsets,
            windows,
            encoded_clips: encoded,
        },
        normalization,
    ))
}

/// One batch: inputs and normalized targets.
#[derive(Debug)]
pub struct Batch {
    /// Inputs.
    pub input: WorldInput,
    /// `[B, H−1, 16]`.
    pub poses: Tensor,
    /// `[B, H−1, D]`.
    pub frames: Tensor,
    /// `[B, 12]` each sample's tool surface moments.
    pub moments: Tensor,
}

impl Prepared {
    /// The batch of `windows` (indices into [`Prepared::windows`]), with augmentation when `rng`
    /// is given.
    pub fn batch(
        &self,
        windows: &[usize],
        config: &WorldModelConfig,
        augment: Option<(&mut ChaCha8Rng, &TrainConfig)>,
        device: Device,
    ) -> Batch {
        let steps = config.steps();
        let stride = config.stride as usize;
        let mut now = Vec::with_capacity(windows.len());
        let mut image_at = Vec::with_capacity(windows.len());
        let mut clip_of = Vec::with_capacity(windows.len());
        let mut future = Vec::with_capacity(windows.len() * steps as usize);
        let mut rng_cfg = augment;
        for &w in windows {
            let (c, t) = self.windows[w];
            let base = self.offsets[c] + t;
            now.push(base as i64);
            let mut shown = base;
            if let Some((rng, cfg)) = rng_cfg.as_mut()
                && rng.random::<f64>() < cfg.frame_jitter
            {
                let len = self.clips[c].len();
                shown = if rng.random::<bool>() && t + 1 < len {
                    base + 1
                } else {
                    base.saturating_sub(usize::from(t > 0))
                };
            }
            image_at.push(shown as i64);
            clip_of.push(c as i64);
            for k in 1..=steps as usize {
                future.push((base + k * stride) as i64);
            }
        }
        let idx = |v: &[i64]| Tensor::from_slice(v);
        let b = windows.len() as i64;
        let current = self.pose.index_select(0, &idx(&now));
        let earlier: Vec<Tensor> = (1..config.history)
            .map(|j| {
                let back: Vec<i64> = now.iter().map(|&g| g - j * config.stride).collect();
                self.pose.index_select(0, &idx(&back))
            })
            .collect();
        let mut pose = pose_input(&current, &earlier);
        if let Some((rng, cfg)) = rng_cfg.as_mut()
            && cfg.pose_noise > 0.0
        {
            // One offset for the whole pose history: the current pose moves, the differences
            // from the earlier poses (the motion) stay exact. Noise on the differences would
            // be as large as one frame's motion and teach the model to distrust it.
            let noise: Vec<f32> = (0..b * 16)
                .map(|_| {
                    let u: f64 = rng.random::<f64>().max(1e-12);
                    let v: f64 = rng.random();
                    ((-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos() * cfg.pose_noise) as f32
                })
                .collect();
            let offset = Tensor::from_slice(&noise).view([b, 16]);
            let rest = pose.size()[1] - 16;
            let offset = if rest > 0 {
                Tensor::cat(&[offset, Tensor::zeros([b, rest], (Kind::Float, Device::Cpu))], 1)
            } else {
                offset
            };
            pose += offset;
        }
        let clip_idx = idx(&clip_of);
        let future = idx(&future);
        Batch {
            input: WorldInput {
                image: self.image.index_select(0, &idx(&image_at)).to_device(device),
                text: self.text.index_select(0, &clip_idx).to_device(device),
                text_mask: self.text_mask.index_select(0, &clip_idx).to_device(device),
                pose: pose.to_device(device),
            },
            poses: self
                .pose
                .index_select(0, &future)
                .view([b, steps, 16])
                .to_device(device),
            frames: self
                .pooled
                .index_select(0, &future)
                .view([b, steps, -1])
                .to_device(device),
            moments: self.moments.index_select(0, &clip_idx).to_device(device),
        }
    }

    /// The pose metric of `batch` under `loss`.
    pub fn metric(&self, batch: &Batch, loss: PoseLoss) -> PoseMetric {
        match loss {
            PoseLoss::Entries => PoseMetric::Entries,
            PoseLoss::Points => PoseMetric::Points {
                std: self.pose_std.shallow_clone(),
                moments: batch.moments.shallow_clone(),
            },
        }
    }
}

/// Builds the encoders of `specs` (the last one is the text encoder).
pub fn build_encoders(
    image: &[EncoderSpec],
    text: &EncoderSpec,
    grid: i64,
    device: Device,
) -> Result<Encoders, ModelError> {
    let image = image
        .iter()
        .map(|s| image_encoder(s, grid, device))
        .collect::<Result<Vec<_>, _>>()?;
    if image.is_empty() {
        return Err(ModelError::Config {
            origin: "encoders".into(),
            field: "image".into(),
            value: "[]".into(),
            reason: "at least one image encoder is needed".into(),
        });
    }
    Ok(Encoders {
        image,
        text: text_encoder(text, device)?,
    })
}

/// Everything a run records about itself (checkpoint metadata and `run.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// Checkpoint format.
    pub format: String,
    /// Model config.
    pub config: WorldModelConfig,
    /// Input shapes.
    pub shape: InputShape,
    /// Image encoder specs, then the text encoder's.
    pub image_encoders: Vec<EncoderSpec>,
    /// Text encoder spec.
    pub text_encoder: EncoderSpec,
    /// Patch-token grid side of the image encoders.
    pub grid: i64,
    /// Feature cache key.
    pub features_key: String,
    /// Training settings.
    pub train: TrainConfig,
    /// Dataset folder.
    pub data: PathBuf,
    /// CRC-32 over the training files' names and contents' fingerprints.
    pub data_hash: String,
    /// Training clips (file names).
    pub train_clips: Vec<String>,
    /// Validation clips.
    pub val_clips: Vec<String>,
    /// Steps taken.
    pub step: usize,
    /// Trainable parameters of the world model.
    pub parameters: i64,
    /// Wall time spent training so far (s).
    pub wall_s: f64,
    /// Lowest validation pose loss so far; `model.safetensors` holds the weights of that step.
    #[serde(default)]
    pub best_val_pose_loss: Option<f64>,
    /// The step of those weights (without a validation split: the last saved step).
    #[serde(default)]
    pub best_step: usize,
    /// The fitted motion prior's pose loss (entries' MSE) on the training windows, when fitted.
    #[serde(default)]
    pub prior_fit_loss: Option<f64>,
    /// The fitted motion prior's validation pose loss (step 0), when fitted and validated.
    #[serde(default)]
    pub prior_val_pose_loss: Option<f64>,
    /// Training and validation windows the motion prior marked as tracker jumps and left out
    /// ([`super::world::MotionFit::jumps`]).
    #[serde(default)]
    pub jump_windows: (usize, usize),
    /// The per-step blend fitted on the validation windows after training
    /// ([`TrainConfig::blend`]), saved in `model.safetensors`.
    #[serde(default)]
    pub blend: Option<Vec<f64>>,
    /// The validation pose loss of the best weights with that blend.
    #[serde(default)]
    pub blended_val_pose_loss: Option<f64>,
    /// The mean surface-point distance (cm, [`PoseMetric::distance_per_step`]) of the best
    /// weights on the validation windows, unblended and blended: what the blend minimises.
    #[serde(default)]
    pub val_distance_cm: Option<(f64, f64)>,
}

/// What [`train`] reports at the end.
#[derive(Debug, Clone, Serialize)]
pub struct TrainReport {
    /// The run folder.
    pub run: PathBuf,
    /// The run's record.
    pub info: RunInfo,
    /// Scalars of the last step.
    pub last: Option<Scalars>,
    /// Steps resumed from (0 for a fresh run).
    pub resumed_from: usize,
    /// Training windows and validation windows.
    pub windows: (usize, usize),
    /// Rejected and unreviewed clips left out.
    pub left_out: (usize, usize),
    /// The constant pose's pose loss on the validation windows (what the model's validation
    /// loss is to be compared with).
    pub val_constant_pose_loss: f64,
}

/// Where a run is and what it needs.
#[derive(Debug, Clone)]
pub struct RunRequest {
    /// Dataset folder.
    pub data: PathBuf,
    /// Run folder.
    pub out: PathBuf,
    /// Model config.
    pub config: WorldModelConfig,
    /// Training settings.
    pub train: TrainConfig,
    /// Image encoders.
    pub image_encoders: Vec<EncoderSpec>,
    /// Text encoder.
    pub text_encoder: EncoderSpec,
    /// Patch grid of the image tokens.
    pub grid: i64,
    /// Device.
    pub device: Device,
    /// Continue from the run folder's checkpoint.
    pub resume: bool,
}

/// The checkpoint a run folder resumes from.
pub fn checkpoint_path(run: &Path) -> PathBuf {
    run.join("checkpoint.safetensors")
}

/// The inference weights of a run folder (EMA weights when EMA is on), from the step with the
/// lowest validation pose loss.
pub fn model_path(run: &Path) -> PathBuf {
    run.join("model.safetensors")
}

/// The fitted motion prior alone, before any training step (a world-model checkpoint like
/// [`model_path`]'s, for `p2pt eval world-model --run <run>/prior.safetensors`).
pub fn prior_path(run: &Path) -> PathBuf {
    run.join("prior.safetensors")
}

/// The constant-pose prediction's pose loss over (at most 512 of) `windows`: the level a model
/// must get below to predict anything.
fn constant_pose_loss(data: &Prepared, windows: &[usize], config: &WorldModelConfig, loss: PoseLoss) -> f64 {
    if windows.is_empty() {
        return f64::NAN;
    }
    let step = (windows.len() / 512).max(1);
    let chosen: Vec<usize> = windows.iter().step_by(step).copied().collect();
    let batch = data.batch(&chosen, config, None, Device::Cpu);
    let current = batch.input.pose.narrow(1, 0, 16).unsqueeze(1).expand_as(&batch.poses);
    data.metric(&batch, loss).loss(&current, &batch.poses).double_value(&[])
}

/// The pose inputs `[N, 16·history]` and normalized pose targets `[N, H−1, 16]` of `windows`,
/// without augmentation, on the CPU.
fn training_poses(data: &Prepared, windows: &[usize], config: &WorldModelConfig) -> (Tensor, Tensor) {
    if windows.is_empty() {
        let f = (Kind::Float, Device::Cpu);
        return (
            Tensor::zeros([0, 16 * config.history], f),
            Tensor::zeros([0, config.steps(), 16], f),
        );
    }
    let (inputs, targets): (Vec<Tensor>, Vec<Tensor>) = windows
        .chunks(512)
        .map(|chunk| {
            let batch = data.batch(chunk, config, None, Device::Cpu);
            (batch.input.pose, batch.poses)
        })
        .unzip();
    (Tensor::cat(&inputs, 0), Tensor::cat(&targets, 0))
}

/// The validation windows scored: every `⌊len / 512⌋`-th of `windows` (all of them below 1,024).
fn validation_subset(windows: &[usize]) -> Vec<usize> {
    let step = (windows.len() / 512).max(1);
    windows.iter().step_by(step).copied().collect()
}

/// Validation pose loss over [`validation_subset`] of `windows`.
fn validate(
    model: &WorldModel,
    data: &Prepared,
    windows: &[usize],
    config: &WorldModelConfig,
    loss: PoseLoss,
    device: Device,
) -> f64 {
    if windows.is_empty() {
        return f64::NAN;
    }
    let chosen = validation_subset(windows);
    let mut total = 0.0;
    let mut n = 0.0;
    tch::no_grad(|| {
        for chunk in chosen.chunks(128) {
            let batch = data.batch(chunk, config, None, device);
            let out = model.forward(&batch.input, false);
            let (_, pose, _) = model.loss(&out, &batch.poses, &batch.frames, &data.metric(&batch, loss));
            total += pose.double_value(&[]) * chunk.len() as f64;
            n += chunk.len() as f64;
        }
    });
    total / n
}

/// Intervals of the grid over [0, 1] (21 points) the per-step blend [`fit_blend`] searches.
const BLEND_GRID: usize = 20;

/// The per-step blend of `model`'s change to its motion prior (`prior + a·change`, `a` on a
/// grid over [0, 1]) with the lowest mean surface-point distance on the [`validation_subset`] of
/// `windows` ([`PoseMetric::distance_per_step`]), and the pose loss (`loss`) with it. The distance, not
/// the squared loss training minimises: in the squared loss the few windows with large errors
/// decide, where the transformer's correction helps most, while ADD's mean, what evaluation
/// reports, counts every window by its distance.
fn fit_blend(
    model: &WorldModel,
    data: &Prepared,
    windows: &[usize],
    config: &WorldModelConfig,
    loss: PoseLoss,
    device: Device,
) -> Result<BlendFit, ModelError> {
    let steps = config.steps() as usize;
    let cells = (BLEND_GRID + 1) * steps;
    // Per grid point and step: summed distance, summed pose loss.
    let (mut distance, mut pose) = (vec![0.0; cells], vec![0.0; cells]);
    let mut n = 0.0;
    let values = |t: Tensor| -> Result<Vec<f64>, ModelError> {
        let v = super::world::doubles(&t);
        if v.len() == steps {
            Ok(v)
        } else {
            Err(ModelError::Config {
                origin: "world-model blend".into(),
                field: "steps".into(),
                value: v.len().to_string(),
                reason: format!("the per-step errors have {} values, the model {steps} steps", v.len()),
            })
        }
    };
    tch::no_grad(|| -> Result<(), ModelError> {
        for chunk in validation_subset(windows).chunks(128) {
            let batch = data.batch(chunk, config, None, device);
            let out = model.forward(&batch.input, false);
            let points = data.metric(&batch, PoseLoss::Points);
            let metric = data.metric(&batch, loss);
            let w = chunk.len() as f64;
            for g in 0..=BLEND_GRID {
                let pred = &out.prior + &out.change * (g as f64 / BLEND_GRID as f64);
                let d = values(points.distance_per_step(&pred, &batch.poses))?;
                let p = values(metric.per_step(&pred, &batch.poses))?;
                for k in 0..steps {
                    distance[g * steps + k] += d[k] * w;
                    pose[g * steps + k] += p[k] * w;
                }
            }
            n += w;
        }
        Ok(())
    })?;
    let n = n.max(1.0);
    let mean = |v: &[f64], g: usize| (0..steps).map(|k| v[g * steps + k]).sum::<f64>() / (n * steps.max(1) as f64);
    let chosen: Vec<usize> = (0..steps)
        .map(|k| {
            (0..=BLEND_GRID)
                .min_by(|&a, &b| distance[a * steps + k].total_cmp(&distance[b * steps + k]))
                .unwrap_or(BLEND_GRID)
        })
        .collect();
    let at =
        |v: &[f64]| chosen.iter().enumerate().map(|(k, &g)| v[g * steps + k]).sum::<f64>() / (n * steps.max(1) as f64);
    Ok(BlendFit {
        blend: chosen.iter().map(|&g| g as f64 / BLEND_GRID as f64).collect(),
        pose_loss: at(&pose),
        distance_cm: at(&distance),
        unblended_distance_cm: mean(&distance, BLEND_GRID),
    })
}

/// What [`fit_blend`] found.
struct BlendFit {
    blend: Vec<f64>,
    pose_loss: f64,
    distance_cm: f64,
    unblended_distance_cm: f64,
}

/// Trains a world model (or continues one with [`RunRequest::resume`]).
pub fn train(
    request: &RunRequest,
    progress: &dyn Progress,
    observer: &dyn TrainObserver,
) -> Result<TrainReport, ModelError> {
    request.config.validate()?;
    request.train.validate()?;
    let device = request.device;
    let cfg = &request.config;
    let tc = &request.train;
    let selected = select(&request.data, &tc.selection)?;
    for bad in &selected.unreadable {
        tracing::warn!("left out, unreadable: {bad}");
    }
    let encoders = build_encoders(
        &request.image_encoders,
        &request.text_encoder,
        request.grid,
        Device::Cpu,
    )?;
    let checkpoint = checkpoint_path(&request.out);
    let resumed = if request.resume && checkpoint.is_file() {
        check_checkpoint(&checkpoint)?;
        let (tensors, meta) = read_tensors(&checkpoint)?;
        let info: RunInfo = metadata_json(&checkpoint, &meta, "run")?;
        let normalization: Normalization = metadata_json(&checkpoint, &meta, "normalization")?;
        if info.config != *cfg {
            return Err(ModelError::Config {
                origin: checkpoint.display().to_string(),
                field: "config".into(),
                value: info.config.name.clone(),
                reason: "the run was started with another model config; resume with the same one".into(),
            });
        }
        Some((tensors, info, normalization))
    } else {
        None
    };
    let (data, normalization) = prepare(
        &selected.files,
        &encoders,
        cfg,
        resumed.as_ref().map(|(_, _, n)| n),
        progress,
    )?;
    let (mut train_w, mut val_w) = (Vec::new(), Vec::new());
    for (i, &(c, _)) in data.windows.iter().enumerate() {
        if is_validation(&data.clips[c].file, tc.val_fraction, tc.seed) {
            val_w.push(i);
        } else {
            train_w.push(i);
        }
    }
    if train_w.is_empty() {
        return Err(ModelError::Data {
            path: request.data.clone(),
            message: format!(
                "no training windows: {} clips, none with {} tracked frames in a row outside the validation split",
                data.clips.len(),
                cfg.steps() * cfg.stride + 1
            ),
        });
    }
    let shape = InputShape {
        image_tokens: data.image.size()[1],
        image_width: data.image.size()[2],
        text_width: data.text.size()[2],
    };
    tch::manual_seed(tc.seed as i64);
    let mut vs = nn::VarStore::new(device);
    let model = WorldModel::new(&vs.root(), cfg.clone(), shape)?;
    let mut opt = AdamW::new(&vs, tc.ema);
    let names = |set: &[usize]| -> Vec<String> {
        let mut v: Vec<String> = set
            .iter()
            .map(|&i| data.clips[data.windows[i].0].file.clone())
            .collect();
        v.dedup();
        v
    };
    let mut info = RunInfo {
        format: FORMAT.into(),
        config: cfg.clone(),
        shape,
        image_encoders: request.image_encoders.clone(),
        text_encoder: request.text_encoder.clone(),
        grid: request.grid,
        features_key: encoders.key(),
        train: tc.clone(),
        data: request.data.clone(),
        data_hash: super::optim::data_hash(&selected.files)?,
        train_clips: names(&train_w),
        val_clips: names(&val_w),
        step: 0,
        parameters: parameter_count(&vs),
        wall_s: 0.0,
        best_val_pose_loss: None,
        best_step: 0,
        prior_fit_loss: None,
        prior_val_pose_loss: None,
        jump_windows: (0, 0),
        blend: None,
        blended_val_pose_loss: None,
        val_distance_cm: None,
    };
    let mut resumed_from = 0;
    if let Some((tensors, old, _)) = resumed {
        if old.data_hash != info.data_hash {
            tracing::warn!(
                "the dataset changed since the run started (data hash {} → {}): resuming on the new data",
                old.data_hash,
                info.data_hash
            );
        }
        let weights = super::optim::weights_only(&tensors);
        load_tensors_strict(&mut vs, &checkpoint, weights, &LoadOptions::default())?;
        opt.restore(&tensors, &checkpoint)?;
        resumed_from = old.step;
        info.step = old.step;
        info.wall_s = old.wall_s;
        info.best_val_pose_loss = old.best_val_pose_loss;
        info.best_step = old.best_step;
        info.prior_fit_loss = old.prior_fit_loss;
        info.prior_val_pose_loss = old.prior_val_pose_loss;
        // What model.safetensors holds until a better step replaces it.
        info.blend = old.blend;
        info.blended_val_pose_loss = old.blended_val_pose_loss;
        info.val_distance_cm = old.val_distance_cm;
    }
    std::fs::create_dir_all(&request.out).map_err(ModelError::io(&request.out))?;
    let (mut csv, csv_path) = super::optim::scalars_csv(
        &request.out,
        "step,loss,pose_loss,frame_loss,lr,grad_norm,samples_per_s,val_pose_loss",
        resumed_from,
    )?;
    let metadata = |info: &RunInfo| {
        let mut meta = BTreeMap::new();
        meta.insert("format".to_owned(), FORMAT.to_owned());
        meta.insert("run".to_owned(), serde_json::to_string(info).unwrap_or_default());
        meta.insert(
            "normalization".to_owned(),
            serde_json::to_string(&normalization).unwrap_or_default(),
        );
        meta
    };
    // The checkpoint to resume from; the inference weights are written apart, when the
    // validation loss is the best so far (or at every save without a validation split).
    let save = |info: &RunInfo, opt: &AdamW, vs: &nn::VarStore, inference: bool| -> Result<(), ModelError> {
        let json = serde_json::to_string_pretty(info).unwrap_or_default();
        super::optim::save_run(&request.out, vs, opt, &metadata(info), inference, &json)
    };
    let mut best_val = info.best_val_pose_loss.unwrap_or(f64::INFINITY);
    if tc.motion_prior {
        // The fit is a function of the data alone, so a resumed run finds the same jumps.
        let (inputs, targets) = training_poses(&data, &train_w, cfg);
        if let Some(fit) = model.fit_motion_prior(&inputs, &targets)? {
            let (val_inputs, val_targets) = training_poses(&data, &val_w, cfg);
            let keep = |set: &[usize], jumps: &[bool]| -> Vec<usize> {
                set.iter().zip(jumps).filter(|(_, j)| !**j).map(|(w, _)| *w).collect()
            };
            let kept_train = keep(&train_w, &fit.jumps(&inputs, &targets));
            let kept_val = keep(&val_w, &fit.jumps(&val_inputs, &val_targets));
            info.jump_windows = (train_w.len() - kept_train.len(), val_w.len() - kept_val.len());
            if kept_train.is_empty() {
                return Err(ModelError::Data {
                    path: request.data.clone(),
                    message: format!(
                        "all {} training windows look like tracker jumps to the motion prior",
                        train_w.len()
                    ),
                });
            }
            (train_w, val_w) = (kept_train, kept_val);
            tracing::info!(
                "motion prior fitted on {} training windows (pose loss {:.4e}); left out as tracker jumps: {} training, {} validation windows",
                inputs.size()[0],
                fit.mse,
                info.jump_windows.0,
                info.jump_windows.1
            );
            if resumed_from == 0 {
                model.set_motion_prior(&fit)?;
                opt.resync_ema();
                info.prior_fit_loss = Some(fit.mse);
                if !val_w.is_empty() {
                    let v = validate(&model, &data, &val_w, cfg, tc.pose_loss, device);
                    info.prior_val_pose_loss = Some(v);
                    best_val = v;
                    info.best_val_pose_loss = Some(v);
                    info.best_step = 0;
                    save(&info, &opt, &vs, true)?;
                }
                // The prior alone, so that evaluation can show what the transformer adds to it.
                super::store::write_tensors(&prior_path(&request.out), &opt.inference(), &metadata(&info))?;
            }
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(tc.seed ^ (resumed_from as u64).wrapping_mul(0x9E37_79B9));
    let autocast = tc.autocast && device.is_cuda();
    if tc.autocast && !autocast {
        tracing::warn!("autocast needs a CUDA device: training on {device:?} in float32");
    }
    let mut loss_scale = super::optim::LossScale::new(autocast);
    let start = Instant::now();
    let wall_before = info.wall_s;
    let mut last = None;
    progress.begin("train", (tc.steps.saturating_sub(resumed_from)) as u64);
    for step in resumed_from..tc.steps {
        if progress.cancelled() {
            info.step = step;
            info.wall_s = wall_before + start.elapsed().as_secs_f64();
            save(&info, &opt, &vs, val_w.is_empty())?;
            progress.end();
            return Err(ModelError::Cancelled);
        }
        let t0 = Instant::now();
        let chosen: Vec<usize> = (0..tc.batch_size)
            .map(|_| train_w[rng.random_range(0..train_w.len())])
            .collect();
        let batch = data.batch(&chosen, cfg, Some((&mut rng, tc)), device);
        let metric = data.metric(&batch, tc.pose_loss);
        let (loss, pose_loss, frame_loss) = tch::autocast(autocast, || {
            let out = model.forward(&batch.input, true);
            model.loss(&out, &batch.poses, &batch.frames, &metric)
        });
        opt.zero_grad();
        if autocast {
            (&loss * loss_scale.scale()).backward();
        } else {
            loss.backward();
        }
        let finite = loss_scale.unscale(opt.params());
        let grad_norm = opt.clip(tc.grad_clip);
        let lr = tc.lr_at(step);
        if finite {
            opt.step(step, lr, tc.weight_decay);
        } else {
            tracing::debug!(
                "step {step} skipped: gradients overflowed at loss scale {}",
                loss_scale.scale() * 2.0
            );
        }
        let done = step + 1;
        let val = (done % tc.val_every.max(1) == 0 || done == tc.steps)
            .then(|| opt.with_inference(|| validate(&model, &data, &val_w, cfg, tc.pose_loss, device)));
        let scalars = Scalars {
            step: done,
            loss: loss.double_value(&[]),
            pose_loss: pose_loss.double_value(&[]),
            frame_loss: frame_loss.double_value(&[]),
            lr,
            grad_norm,
            samples_per_s: tc.batch_size as f64 / t0.elapsed().as_secs_f64().max(1e-9),
            val_pose_loss: val,
        };
        if !scalars.loss.is_finite() {
            return Err(ModelError::Data {
                path: request.data.clone(),
                message: format!(
                    "the loss became {} at step {done} (lower the learning rate?)",
                    scalars.loss
                ),
            });
        }
        writeln!(
            csv,
            "{},{:.6e},{:.6e},{:.6e},{:.6e},{:.4},{:.1},{}",
            done,
            scalars.loss,
            scalars.pose_loss,
            scalars.frame_loss,
            lr,
            grad_norm,
            scalars.samples_per_s,
            val.map(|v| format!("{v:.6e}")).unwrap_or_default()
        )
        .map_err(ModelError::io(&csv_path))?;
        observer.scalars(&scalars);
        last = Some(scalars);
        progress.advance(1);
        let improved = match val {
            Some(v) if v < best_val => {
                best_val = v;
                info.best_val_pose_loss = Some(v);
                info.best_step = done;
                // The new best weights are saved unblended (the blend is fitted at the end).
                (info.blend, info.blended_val_pose_loss, info.val_distance_cm) = (None, None, None);
                true
            }
            _ => false,
        };
        if improved || done % tc.checkpoint_every.max(1) == 0 || done == tc.steps {
            info.step = done;
            info.wall_s = wall_before + start.elapsed().as_secs_f64();
            save(&info, &opt, &vs, improved || val_w.is_empty())?;
        }
    }
    progress.end();
    if resumed_from >= tc.steps {
        info.step = resumed_from;
        save(&info, &opt, &vs, false)?;
    }
    // The best weights, blended per step with their motion prior on the validation windows
    // (or, with `blend` off or no validation split, kept as trained: blend 1, also over a blend
    // an earlier run of the same folder fitted).
    let path = model_path(&request.out);
    if path.is_file() {
        let (tensors, meta) = read_tensors(&path)?;
        // The file's own record (the step of its weights), with the blend added.
        let mut saved: RunInfo = metadata_json(&path, &meta, "run")?;
        let mut best_vs = nn::VarStore::new(device);
        let best = WorldModel::new(&best_vs.root(), cfg.clone(), shape)?;
        load_tensors_strict(&mut best_vs, &path, tensors, &LoadOptions::default())?;
        if tc.blend && !val_w.is_empty() {
            let fit = fit_blend(&best, &data, &val_w, cfg, tc.pose_loss, device)?;
            best.set_blend(&fit.blend)?;
            tracing::info!(
                "blend with the motion prior per step: {:?} (validation distance {:.4} cm, unblended {:.4} cm)",
                fit.blend,
                fit.distance_cm,
                fit.unblended_distance_cm
            );
            info.blend = Some(fit.blend);
            info.blended_val_pose_loss = Some(fit.pose_loss);
            info.val_distance_cm = Some((fit.unblended_distance_cm, fit.distance_cm));
        } else {
            best.set_blend(&vec![1.0; cfg.steps() as usize])?;
            (info.blend, info.blended_val_pose_loss, info.val_distance_cm) = (None, None, None);
        }
        (saved.blend, saved.blended_val_pose_loss, saved.val_distance_cm) =
            (info.blend.clone(), info.blended_val_pose_loss, info.val_distance_cm);
        let mut weights: Vec<(String, Tensor)> = best_vs.variables().into_iter().collect();
        weights.sort_by(|a, b| a.0.cmp(&b.0));
        super::store::write_tensors(&path, &weights, &metadata(&saved))?;
        // The checkpoint and run.json record the blend too (a resumed run starts from them).
        save(&info, &opt, &vs, false)?;
    }
    Ok(TrainReport {
        run: request.out.clone(),
        info,
        last,
        resumed_from,
        windows: (train_w.len(), val_w.len()),
        left_out: (selected.rejected, selected.unreviewed),
        val_constant_pose_loss: constant_pose_loss(&data, &val_w, cfg, tc.pose_loss),
    })
}

/// The inference weights a run argument names: the file itself when it is a `.safetensors`,
/// else the run folder's `model.safetensors`.
pub fn resolve_model(run: &Path) -> PathBuf {
    if run.extension().is_some_and(|e| e == "safetensors") {
        run.to_owned()
    } else {
        model_path(run)
    }
}

/// Refuses a file that is not a world-model checkpoint (by its metadata), naming it.
pub fn check_checkpoint(path: &Path) -> Result<(), ModelError> {
    let meta = super::store::read_metadata(path)?;
    if meta.get("format").map(String::as_str) != Some(FORMAT) {
        return Err(ModelError::Weights {
            path: path.to_owned(),
            message: format!(
                "not a world-model checkpoint (format {:?}, expected {FORMAT})",
                meta.get("format")
            ),
        });
    }
    Ok(())
}

/// Loads a run's inference weights (`model.safetensors`) with its config, normalization and
/// encoder specs; a file that is not such a checkpoint, or does not match its own config, is an
/// error naming it.
pub fn load(run: &Path, device: Device) -> Result<(Trained, RunInfo), ModelError> {
    let path = resolve_model(run);
    let (tensors, meta) = read_tensors(&path)?;
    if meta.get("format").map(String::as_str) != Some(FORMAT) {
        return Err(ModelError::Weights {
            path,
            message: format!(
                "not a world-model checkpoint (format {:?}, expected {FORMAT})",
                meta.get("format")
            ),
        });
    }
    let info: RunInfo = metadata_json(&path, &meta, "run")?;
    let normalization: Normalization = metadata_json(&path, &meta, "normalization")?;
    let mut vs = nn::VarStore::new(device);
    let model = WorldModel::new(&vs.root(), info.config.clone(), info.shape)?;
    load_tensors_strict(&mut vs, &path, tensors, &LoadOptions::default())?;
    vs.freeze();
    Ok((
        Trained {
            model,
            vs,
            normalization,
            encoders: info
                .image_encoders
                .iter()
                .cloned()
                .chain([info.text_encoder.clone()])
                .collect(),
            device,
        },
        info,
    ))
}
