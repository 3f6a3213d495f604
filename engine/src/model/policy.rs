//! Training and running the Stage-2 policy: the action expert on robot demonstrations, with
//! the frozen world model's pose latents, on the same machinery as Stage 1 (AdamW, warm-up +
//! cosine, clipping, optional EMA, safetensors checkpoints with config and normalization that
//! resume exactly, scalars to CSV and to an observer).
//!
//! Training is DDPM with sample prediction: a chunk `x_0`, a timestep `t ~ U{0 … T−1}` and
//! noise give `x_t`; the expert outputs `x̂_0` and the loss is `‖x̂_0 − x_0‖²`. Validation
//! samples chunks with the run's sampler (DPM-Solver++, 5 steps) from fixed noise and scores
//! them against the demonstrated chunks: what the robot would execute, not the denoising loss.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor, nn};

use super::ModelError;
use super::data::{is_validation, select};
use super::diffusion::{BetaSchedule, DpmSolverPp, NoiseSchedule, Scheduler, sample};
use super::encoder::EncoderSpec;
use super::expert::{ActionExpert, ExpertConfig, ExpertInput, ExpertShape, PoseConditioning};
use super::features::Encoders;
use super::optim::AdamW;
use super::policy_data::{PolicyBatch, PolicyData, PolicyNormalization, PoseSource, prepare_policy_data};
use super::predict::WorldModelRunner;
use super::store::{LoadOptions, load_tensors_strict, metadata_json, read_tensors};
use super::train::{TrainConfig, build_encoders};
use super::world::parameter_count;
use crate::progress::Progress;

/// Format tag of policy checkpoints.
pub const POLICY_FORMAT: &str = "p2pt-policy/1";

/// The diffusion settings of a policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiffusionConfig {
    /// Training timesteps T (RDT: 1000).
    pub train_timesteps: usize,
    /// β schedule (RDT: `squaredcos_cap_v2`).
    pub beta_schedule: BetaSchedule,
    /// DPM-Solver++ steps at inference (RDT: 5).
    pub inference_steps: usize,
}

impl Default for DiffusionConfig {
    fn default() -> Self {
        Self {
            train_timesteps: 1000,
            beta_schedule: BetaSchedule::SquaredcosCapV2,
            inference_steps: 5,
        }
    }
}

impl DiffusionConfig {
    /// The noise schedule.
    pub fn schedule(&self) -> Result<NoiseSchedule, ModelError> {
        NoiseSchedule::new(self.train_timesteps, self.beta_schedule)
    }

    /// The inference sampler.
    pub fn sampler(&self) -> Result<DpmSolverPp, ModelError> {
        if self.inference_steps < 1 || self.inference_steps > self.train_timesteps {
            return Err(ModelError::Config {
                origin: "diffusion config".into(),
                field: "inference_steps".into(),
                value: self.inference_steps.to_string(),
                reason: format!("must be 1 to the {} training timesteps", self.train_timesteps),
            });
        }
        Ok(DpmSolverPp::new(self.schedule()?, self.inference_steps))
    }
}

/// Everything a policy run records about itself (checkpoint metadata and `run.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyRunInfo {
    /// Checkpoint format.
    pub format: String,
    /// Expert config (the variant is its `conditioning`).
    pub config: ExpertConfig,
    /// Condition shapes.
    pub shape: ExpertShape,
    /// Diffusion settings.
    pub diffusion: DiffusionConfig,
    /// Where the tool pose comes from (`oracle` runs are labelled so in every report).
    pub pose_source: PoseSource,
    /// The frozen world model's run folder (P2P-T and DP-style variants).
    pub world_model: Option<PathBuf>,
    /// Fingerprint of the world model's weights file.
    pub world_model_fingerprint: Option<String>,
    /// Image encoder specs.
    pub image_encoders: Vec<EncoderSpec>,
    /// Text encoder spec.
    pub text_encoder: EncoderSpec,
    /// Patch grid of the image tokens.
    pub grid: i64,
    /// Cameras, in token order.
    pub cameras: Vec<String>,
    /// Control rate of the training episodes (Hz): the frequency token at inference.
    pub control_hz: f64,
    /// Training settings.
    pub train: TrainConfig,
    /// Dataset folder.
    pub data: PathBuf,
    /// CRC-32 over the training files' names and fingerprints.
    pub data_hash: String,
    /// Training episodes (file names).
    pub train_episodes: Vec<String>,
    /// Validation episodes.
    pub val_episodes: Vec<String>,
    /// Steps taken.
    pub step: usize,
    /// Trainable parameters (expert + adaptor).
    pub parameters: i64,
    /// Wall time spent training so far (s).
    pub wall_s: f64,
    /// Lowest validation chunk error so far (normalized MSE of sampled chunks).
    pub best_val_loss: Option<f64>,
    /// The step of `model.safetensors`' weights.
    pub best_step: usize,
}

/// Scalars of one logged policy step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PolicyScalars {
    /// Step (1-based).
    pub step: usize,
    /// Denoising loss (MSE of the clean-chunk estimate).
    pub loss: f64,
    /// Learning rate.
    pub lr: f64,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Training samples per second (this step).
    pub samples_per_s: f64,
    /// Validation: MSE of sampled chunks against the demonstrations (normalized units).
    pub val_loss: Option<f64>,
}

/// Receives a policy run's scalars as it goes.
pub trait PolicyObserver {
    /// Called after every step.
    fn scalars(&self, scalars: &PolicyScalars);
}

/// Where a policy run is and what it needs.
#[derive(Debug, Clone)]
pub struct PolicyRequest {
    /// Folder of robot episodes.
    pub data: PathBuf,
    /// Run folder.
    pub out: PathBuf,
    /// Expert config (with the variant).
    pub config: ExpertConfig,
    /// Training settings.
    pub train: TrainConfig,
    /// Diffusion settings.
    pub diffusion: DiffusionConfig,
    /// The frozen world model's run (needed by the variants that read its latents; the others
    /// take its encoders when given).
    pub world_model: Option<PathBuf>,
    /// Encoders when no world model is given.
    pub image_encoders: Vec<EncoderSpec>,
    /// Text encoder when no world model is given.
    pub text_encoder: EncoderSpec,
    /// Patch grid when no world model is given.
    pub grid: i64,
    /// Tool-pose source.
    pub pose_source: PoseSource,
    /// Device.
    pub device: Device,
    /// Continue from the run folder's checkpoint.
    pub resume: bool,
}

/// What [`train_policy`] reports at the end.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyTrainReport {
    /// The run folder.
    pub run: PathBuf,
    /// The run's record.
    pub info: PolicyRunInfo,
    /// Scalars of the last step.
    pub last: Option<PolicyScalars>,
    /// Steps resumed from.
    pub resumed_from: usize,
    /// Training and validation samples (control steps).
    pub samples: (usize, usize),
    /// Rejected and unreviewed episodes left out.
    pub left_out: (usize, usize),
    /// The validation error of repeating the current state's joints as every action (the level
    /// a policy must get below).
    pub val_hold_loss: f64,
}

/// A trained policy with what it needs to run.
pub struct TrainedPolicy {
    /// The expert.
    pub expert: ActionExpert,
    /// Its parameters.
    pub vs: nn::VarStore,
    /// Normalization.
    pub normalization: PolicyNormalization,
    /// The run's record.
    pub info: PolicyRunInfo,
    /// The frozen world model (variants that use one).
    pub world_model: Option<WorldModelRunner>,
    /// The encoders.
    pub encoders: Encoders,
    /// Device.
    pub device: Device,
}

impl std::fmt::Debug for TrainedPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrainedPolicy")
            .field("config", &self.info.config)
            .finish()
    }
}

/// The checkpoint a policy run resumes from.
pub fn checkpoint_path(run: &Path) -> PathBuf {
    run.join("checkpoint.safetensors")
}

/// The inference weights of a policy run (lowest validation error).
pub fn model_path(run: &Path) -> PathBuf {
    run.join("model.safetensors")
}

/// The expert's input for a batch, with `noisy` as the chunk.
pub fn expert_input(
    batch: &PolicyBatch,
    noisy: Tensor,
    timesteps: Tensor,
    conditioning: PoseConditioning,
) -> ExpertInput {
    let pose = match conditioning {
        PoseConditioning::LatentTokens | PoseConditioning::PooledLatents => {
            batch.latents.as_ref().map(Tensor::shallow_clone)
        }
        PoseConditioning::CurrentPose => Some(batch.pose.shallow_clone()),
        PoseConditioning::None => None,
    };
    ExpertInput {
        noisy_actions: noisy,
        timesteps,
        frequency: batch.frequency.shallow_clone(),
        state: batch.state.shallow_clone(),
        pose,
        image: batch.image.shallow_clone(),
        text: batch.text.shallow_clone(),
        text_mask: batch.text_mask.shallow_clone(),
    }
}

/// Samples normalized chunks `[B, C, 7]` for a batch's conditions, starting from `noise`.
/// `on_step(i, x_t, x̂_0)` sees every denoising iteration.
pub fn sample_chunks(
    expert: &ActionExpert,
    scheduler: &mut dyn Scheduler,
    batch: &PolicyBatch,
    noise: Tensor,
    on_step: impl FnMut(usize, &Tensor, &Tensor),
) -> Result<Tensor, ModelError> {
    let b = noise.size()[0];
    let device = noise.device();
    let conditioning = expert.config.conditioning;
    let mut failure = None;
    let out = tch::no_grad(|| {
        sample(
            scheduler,
            noise,
            |x, t| {
                let ts = Tensor::full([b], t as i64, (Kind::Int64, device));
                match expert.forward(&expert_input(batch, x.shallow_clone(), ts, conditioning)) {
                    Ok(x0) => x0,
                    Err(e) => {
                        failure.get_or_insert(e);
                        x.zeros_like()
                    }
                }
            },
            on_step,
        )
    });
    match failure {
        Some(e) => Err(e),
        None => Ok(out),
    }
}

/// `n` standard normal numbers from `rng` (Box–Muller).
pub fn gaussian(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let u: f64 = rng.random::<f64>().max(1e-12);
            let v: f64 = rng.random();
            ((-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()) as f32
        })
        .collect()
}

/// Validation: sampled chunks (fixed noise) against the demonstrated ones, normalized MSE over
/// at most 256 evenly spaced samples.
fn validate(
    expert: &ActionExpert,
    diffusion: &DiffusionConfig,
    data: &PolicyData,
    samples: &[(usize, usize)],
    device: Device,
) -> Result<f64, ModelError> {
    if samples.is_empty() {
        return Ok(f64::NAN);
    }
    let step = (samples.len() / 256).max(1);
    let chosen: Vec<(usize, usize)> = samples.iter().step_by(step).copied().collect();
    let chunk = expert.config.chunk;
    let mut scheduler = diffusion.sampler()?;
    // The same noise at every validation, so that the figures compare across steps.
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
    let mut total = 0.0;
    let mut n = 0.0;
    for part in chosen.chunks(64) {
        let batch = data.batch(part, chunk as usize, device);
        let shape = [part.len() as i64, chunk, expert.config.action_dim];
        let noise = gaussian(&mut rng, shape.iter().product::<i64>() as usize);
        let noise = Tensor::from_slice(&noise).view(shape).to_device(device);
        let out = sample_chunks(expert, &mut scheduler, &batch, noise, |_, _, _| {})?;
        total += out.mse_loss(&batch.actions, tch::Reduction::Mean).double_value(&[]) * part.len() as f64;
        n += part.len() as f64;
    }
    Ok(total / n)
}

/// The hold baseline on validation: every action = the current joints and gripper.
fn hold_loss(data: &PolicyData, samples: &[(usize, usize)], chunk: usize) -> f64 {
    if samples.is_empty() {
        return f64::NAN;
    }
    let step = (samples.len() / 256).max(1);
    let chosen: Vec<(usize, usize)> = samples.iter().step_by(step).copied().collect();
    let batch = data.batch(&chosen, chunk, Device::Cpu);
    let (sm, ss) = data.normalization.state();
    let (am, as_) = data.normalization.action();
    // State → raw → action-normalized.
    let held = ((&batch.state * ss + sm) - am) / as_;
    held.unsqueeze(1)
        .expand_as(&batch.actions)
        .mse_loss(&batch.actions, tch::Reduction::Mean)
        .double_value(&[])
}

/// The frozen world model of a run argument, or a clear error naming it.
fn load_world_model(path: &Path, device: Device) -> Result<WorldModelRunner, ModelError> {
    WorldModelRunner::load(path, device).map_err(|e| match e {
        ModelError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => ModelError::Data {
            path: path.to_owned(),
            message: "no world model here (expected a `p2pt train world-model` run folder with model.safetensors)"
                .into(),
        },
        other => other,
    })
}

/// Trains a policy (or continues one with [`PolicyRequest::resume`]).
pub fn train_policy(
    request: &PolicyRequest,
    progress: &dyn Progress,
    observer: &dyn PolicyObserver,
) -> Result<PolicyTrainReport, ModelError> {
    request.config.validate()?;
    request.train.validate()?;
    let device = request.device;
    let cfg = &request.config;
    let tc = &request.train;
    let diffusion = &request.diffusion;
    let schedule = diffusion.schedule()?;
    diffusion.sampler()?;
    let uses_wm = cfg.conditioning.uses_world_model();
    if uses_wm && request.world_model.is_none() {
        return Err(ModelError::Config {
            origin: "--world-model".into(),
            field: "world_model".into(),
            value: "none".into(),
            reason: format!(
                "the {} variant reads the frozen world model's pose latents: pass --world-model <run>",
                cfg.conditioning.name()
            ),
        });
    }
    let world_model = match &request.world_model {
        Some(p) => Some(load_world_model(p, Device::Cpu)?),
        None => None,
    };
    let (image_encoders, text_encoder, grid) = match &world_model {
        Some(w) => (w.info.image_encoders.clone(), w.info.text_encoder.clone(), w.info.grid),
        None => (
            request.image_encoders.clone(),
            request.text_encoder.clone(),
            request.grid,
        ),
    };
    let encoders = build_encoders(&image_encoders, &text_encoder, grid, Device::Cpu)?;
    let selected = select(&request.data, &tc.selection)?;
    let checkpoint = checkpoint_path(&request.out);
    let resumed = if request.resume && checkpoint.is_file() {
        let (tensors, meta) = read_tensors(&checkpoint)?;
        let info: PolicyRunInfo = metadata_json(&checkpoint, &meta, "run")?;
        let normalization: PolicyNormalization = metadata_json(&checkpoint, &meta, "normalization")?;
        if info.config != *cfg {
            return Err(ModelError::Config {
                origin: checkpoint.display().to_string(),
                field: "config".into(),
                value: format!("{} ({})", info.config.name, info.config.conditioning.name()),
                reason: "the run was started with another config or variant; resume with the same one".into(),
            });
        }
        let wm_now = if uses_wm { request.world_model.clone() } else { None };
        let changed = [
            ("diffusion", info.diffusion != *diffusion),
            ("pose_source", info.pose_source != request.pose_source),
            ("world_model", info.world_model != wm_now),
        ];
        if let Some((field, _)) = changed.iter().find(|(_, c)| *c) {
            return Err(ModelError::Config {
                origin: checkpoint.display().to_string(),
                field: (*field).into(),
                value: "changed".into(),
                reason: "the run was started with another setting; resume with the same one".into(),
            });
        }
        Some((tensors, info, normalization))
    } else {
        None
    };
    let data = prepare_policy_data(
        &selected.files,
        request.pose_source,
        &encoders,
        if uses_wm { world_model.as_ref() } else { None },
        resumed.as_ref().map(|(_, _, n)| n),
        &|file| !is_validation(file, tc.val_fraction, tc.seed),
        progress,
    )?;
    let (mut train_s, mut val_s) = (Vec::new(), Vec::new());
    for s in data.samples() {
        if is_validation(&data.episodes[s.0].file, tc.val_fraction, tc.seed) {
            val_s.push(s);
        } else {
            train_s.push(s);
        }
    }
    if train_s.is_empty() {
        return Err(ModelError::Data {
            path: request.data.clone(),
            message: format!(
                "no training samples: {} episodes, all in the validation split",
                data.episodes.len()
            ),
        });
    }
    let latents = data.latents.as_ref().map(|l| l.size());
    let shape = ExpertShape {
        image_width: data.image.size()[2],
        text_width: data.text.size()[2],
        pose_tokens: latents.as_ref().map_or(0, |s| s[1]),
        latent_width: latents.as_ref().map_or(0, |s| s[2]),
    };
    tch::manual_seed(tc.seed as i64);
    let mut vs = nn::VarStore::new(device);
    let expert = ActionExpert::new(&vs.root(), cfg.clone(), shape)?;
    let mut opt = AdamW::new(&vs, tc.ema);
    let names = |set: &[(usize, usize)]| -> Vec<String> {
        let mut v: Vec<String> = set.iter().map(|s| data.episodes[s.0].file.clone()).collect();
        v.dedup();
        v
    };
    let mut info = PolicyRunInfo {
        format: POLICY_FORMAT.into(),
        config: cfg.clone(),
        shape,
        diffusion: diffusion.clone(),
        pose_source: request.pose_source,
        world_model: if uses_wm { request.world_model.clone() } else { None },
        world_model_fingerprint: match (&request.world_model, uses_wm) {
            (Some(p), true) => Some(super::encoder::file_fingerprint(&super::train::resolve_model(p))?),
            _ => None,
        },
        image_encoders,
        text_encoder,
        grid,
        cameras: data.episodes.first().map(|e| e.cameras.clone()).unwrap_or_default(),
        control_hz: data.frequency.first().copied().unwrap_or(30.0),
        train: tc.clone(),
        data: request.data.clone(),
        data_hash: super::optim::data_hash(&selected.files)?,
        train_episodes: names(&train_s),
        val_episodes: names(&val_s),
        step: 0,
        parameters: parameter_count(&vs),
        wall_s: 0.0,
        best_val_loss: None,
        best_step: 0,
    };
    let mut resumed_from = 0;
    if let Some((tensors, old, _)) = resumed {
        let weights = super::optim::weights_only(&tensors);
        load_tensors_strict(&mut vs, &checkpoint, weights, &LoadOptions::default())?;
        opt.restore(&tensors, &checkpoint)?;
        resumed_from = old.step;
        info.step = old.step;
        info.wall_s = old.wall_s;
        info.best_val_loss = old.best_val_loss;
        info.best_step = old.best_step;
    }
    std::fs::create_dir_all(&request.out).map_err(ModelError::io(&request.out))?;
    let (mut csv, csv_path) = super::optim::scalars_csv(
        &request.out,
        "step,loss,lr,grad_norm,samples_per_s,val_loss",
        resumed_from,
    )?;
    let normalization = data.normalization.clone();
    let metadata = |info: &PolicyRunInfo| {
        let mut meta = BTreeMap::new();
        meta.insert("format".to_owned(), POLICY_FORMAT.to_owned());
        meta.insert("run".to_owned(), serde_json::to_string(info).unwrap_or_default());
        meta.insert(
            "normalization".to_owned(),
            serde_json::to_string(&normalization).unwrap_or_default(),
        );
        meta
    };
    let save = |info: &PolicyRunInfo, opt: &AdamW, vs: &nn::VarStore, inference: bool| -> Result<(), ModelError> {
        let json = serde_json::to_string_pretty(info).unwrap_or_default();
        super::optim::save_run(&request.out, vs, opt, &metadata(info), inference, &json)
    };
    let mut best_val = info.best_val_loss.unwrap_or(f64::INFINITY);
    let mut rng = ChaCha8Rng::seed_from_u64(tc.seed ^ (resumed_from as u64).wrapping_mul(0x9E37_79B9));
    let start = Instant::now();
    let wall_before = info.wall_s;
    let mut last = None;
    let chunk = cfg.chunk as usize;
    let steps_t = schedule.steps as i64;
    progress.begin("train policy", tc.steps.saturating_sub(resumed_from) as u64);
    for step in resumed_from..tc.steps {
        if progress.cancelled() {
            info.step = step;
            info.wall_s = wall_before + start.elapsed().as_secs_f64();
            save(&info, &opt, &vs, val_s.is_empty())?;
            progress.end();
            return Err(ModelError::Cancelled);
        }
        let t0 = Instant::now();
        let chosen: Vec<(usize, usize)> = (0..tc.batch_size)
            .map(|_| train_s[rng.random_range(0..train_s.len())])
            .collect();
        let mut batch = data.batch(&chosen, chunk, device);
        if tc.pose_noise > 0.0 {
            batch.pose = &batch.pose + batch.pose.randn_like() * tc.pose_noise;
        }
        let b = chosen.len() as i64;
        // Timesteps and noise from the run's own generator (reseeded on resume), not libtorch's.
        let ts: Vec<i64> = (0..b).map(|_| rng.random_range(0..steps_t)).collect();
        let timesteps = Tensor::from_slice(&ts).to_device(device);
        let noise = Tensor::from_slice(&gaussian(&mut rng, batch.actions.numel()))
            .view(batch.actions.size().as_slice())
            .to_device(device);
        let noisy = schedule.add_noise(&batch.actions, &noise, &timesteps);
        let x0 = expert.forward(&expert_input(&batch, noisy, timesteps, cfg.conditioning))?;
        let loss = x0.mse_loss(&batch.actions, tch::Reduction::Mean);
        opt.zero_grad();
        loss.backward();
        let grad_norm = opt.clip(tc.grad_clip);
        let lr = tc.lr_at(step);
        opt.step(step, lr, tc.weight_decay);
        let done = step + 1;
        let val = if done % tc.val_every.max(1) == 0 || done == tc.steps {
            // The weights validated are the ones saved (the EMA's, when on).
            Some(opt.with_inference(|| validate(&expert, diffusion, &data, &val_s, device))?)
        } else {
            None
        };
        let scalars = PolicyScalars {
            step: done,
            loss: loss.double_value(&[]),
            lr,
            grad_norm,
            samples_per_s: tc.batch_size as f64 / t0.elapsed().as_secs_f64().max(1e-9),
            val_loss: val,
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
            "{},{:.6e},{:.6e},{:.4},{:.1},{}",
            done,
            scalars.loss,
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
                info.best_val_loss = Some(v);
                info.best_step = done;
                true
            }
            _ => false,
        };
        if improved || done % tc.checkpoint_every.max(1) == 0 || done == tc.steps {
            info.step = done;
            info.wall_s = wall_before + start.elapsed().as_secs_f64();
            save(&info, &opt, &vs, improved || val_s.is_empty())?;
        }
    }
    progress.end();
    if resumed_from >= tc.steps {
        info.step = resumed_from;
        save(&info, &opt, &vs, false)?;
    }
    Ok(PolicyTrainReport {
        run: request.out.clone(),
        info,
        last,
        resumed_from,
        samples: (train_s.len(), val_s.len()),
        left_out: (selected.rejected, selected.unreviewed),
        val_hold_loss: hold_loss(&data, &val_s, chunk),
    })
}

/// Loads a policy run folder (or its `.safetensors`), with its frozen world model and
/// encoders. A file of another format, a config that does not match the weights, or a missing
/// world model is an error naming the file.
pub fn load_policy(run: &Path, device: Device) -> Result<TrainedPolicy, ModelError> {
    let path = if run.extension().is_some_and(|e| e == "safetensors") {
        run.to_owned()
    } else {
        model_path(run)
    };
    let (tensors, meta) = read_tensors(&path)?;
    if meta.get("format").map(String::as_str) != Some(POLICY_FORMAT) {
        return Err(ModelError::Weights {
            path,
            message: format!(
                "not a policy checkpoint (format {:?}, expected {POLICY_FORMAT}): train one with `p2pt train policy`",
                meta.get("format")
            ),
        });
    }
    let info: PolicyRunInfo = metadata_json(&path, &meta, "run")?;
    let normalization: PolicyNormalization = metadata_json(&path, &meta, "normalization")?;
    let world_model = match (&info.world_model, info.config.conditioning.uses_world_model()) {
        (Some(wm), true) => Some(load_world_model(wm, Device::Cpu)?),
        (None, true) => {
            return Err(ModelError::Data {
                path,
                message: "the policy reads a world model's latents, but its run names none".into(),
            });
        }
        _ => None,
    };
    if let (Some(_), Some(want)) = (&world_model, &info.world_model_fingerprint) {
        let file = super::train::resolve_model(info.world_model.as_deref().unwrap_or(Path::new(".")));
        let have = super::encoder::file_fingerprint(&file)?;
        if &have != want {
            tracing::warn!(
                "the world model {} changed since the policy was trained (fingerprint {want} → {have}); its latents may differ",
                file.display()
            );
        }
    }
    let encoders = build_encoders(&info.image_encoders, &info.text_encoder, info.grid, Device::Cpu)?;
    let mut vs = nn::VarStore::new(device);
    let expert = ActionExpert::new(&vs.root(), info.config.clone(), info.shape)?;
    let weights: BTreeMap<String, Tensor> = tensors
        .into_iter()
        .filter(|(k, _)| !k.starts_with("optim.") && !k.starts_with("ema."))
        .collect();
    load_tensors_strict(&mut vs, &path, weights, &LoadOptions::default())?;
    Ok(TrainedPolicy {
        expert,
        vs,
        normalization,
        info,
        world_model,
        encoders,
        device,
    })
}
