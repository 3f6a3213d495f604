//! The object-centric world model (paper Sec. III-B).
//!
//! Inputs: the frozen image tokens of the current frame (DINOv2 + SigLIP, or the tiny encoder),
//! the instruction's text tokens (T5), and the current tool pose `p_t = vec(P)` ∈ R¹⁶. Each is
//! projected to the model width and tagged with a learnable modality embedding; learnable fusion
//! tokens join them. After the context come `H − 1` pose queries and `H − 1` visual queries,
//! one of each per future step with a step embedding. One transformer runs over the whole
//! sequence with a block-causal mask: context tokens see the context; the queries of step k see
//! the context and the queries of steps ≤ k — the autoregressive structure over the horizon in a
//! single pass. The pose queries' outputs are the pose latents `Z^pose_{t+1..t+H−1}` the policy
//! reads; the visual queries' outputs are `Z^vis`.
//!
//! Heads: `D_pose` decodes each pose latent to the normalized 16-vector as a change from the
//! current pose (so an untrained model starts at the constant-pose prediction), decoded to a
//! rigid pose by the SO(3) projection when used. With a pose history (`history = n ≥ 2`) the
//! change also has a learned linear term over the past motion,
//! `k · Σ_j g_{k,j} ⊙ (p_t − p_{t−j·s})` for j = 1 … n − 1, per step k and pose entry (g starts
//! at 0): how far the tool carries on, and how the earlier poses smooth out the tracker's noise
//! in that motion, is learned per step; the transformer adds the rest. The prediction is
//! `prior + blend ⊙ change`: `prior` the motion prior as fitted before training (its gains kept
//! apart, untrained), `change` all that training changed in it, `blend` one weight per step, 1 in
//! training and fitted on the validation clips afterwards. `D_frame` predicts the
//! *frozen feature* of the
//! future frame (the image encoders' pooled tokens), not its pixels: it is what the cache holds,
//! it is what the paper's frame head supervises the latents with, and it costs a few hundred
//! numbers instead of an image per step. Loss `L_pose + λ·L_frame` (λ = 0.01), each a mean over
//! the horizon.

use serde::{Deserialize, Serialize};
use tch::nn;
use tch::{Kind, Tensor};

use super::ModelError;

fn one() -> i64 {
    1
}

/// The motion gains are stored divided by this: their updates are that many times larger than
/// the other parameters' (a per-parameter learning-rate multiplier; the gains are numbers of
/// order 1 that the optimizer would otherwise move by at most `lr` per step).
pub const VELOCITY_GAIN_SCALE: f64 = 10.0;

/// Reweighted least-squares solves of the motion prior's robust fit ([`WorldModel::fit_motion_prior`]).
const ROBUST_ROUNDS: usize = 8;

/// Scale of the Cauchy weights over the residuals' robust standard deviation (95 % efficiency
/// on Gaussian residuals).
const CAUCHY_C: f64 = 2.385;

/// Size of a world model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldModelConfig {
    /// Preset name (`tiny`, `small`, `base`, `large`) or `custom`.
    pub name: String,
    /// Token width.
    pub width: i64,
    /// Transformer blocks.
    pub layers: i64,
    /// Attention heads.
    pub heads: i64,
    /// MLP width over token width.
    pub mlp_ratio: f64,
    /// Learnable fusion tokens.
    pub fusion_tokens: i64,
    /// Horizon H: the model predicts steps t+1 … t+H−1.
    pub horizon: i64,
    /// Frames between horizon steps (1: every frame at the clip's rate).
    pub stride: i64,
    /// Poses the model sees: 1 = the current pose only (the paper's input); `n` > 1 adds the
    /// differences from the poses `stride`, …, `(n − 1)·stride` frames earlier, which carry the
    /// tool's velocity (a single frame does not show it).
    #[serde(default = "one")]
    pub history: i64,
    /// Weight λ of the frame loss.
    pub frame_weight: f64,
    /// Dropout in attention outputs and MLPs while training.
    pub dropout: f64,
}

impl WorldModelConfig {
    /// A preset: `tiny` (CPU), `small`, `base`, `large`.
    pub fn preset(name: &str) -> Result<Self, ModelError> {
        let (width, layers, heads) = match name {
            "tiny" => (128, 3, 4),
            "small" => (768, 12, 12),
            "base" => (1024, 24, 16),
            "large" => (1536, 32, 24),
            other => {
                return Err(ModelError::Config {
                    origin: "--config".into(),
                    field: "config".into(),
                    value: other.into(),
                    reason: "expected tiny, small, base or large".into(),
                });
            }
        };
        Ok(Self {
            name: name.into(),
            width,
            layers,
            heads,
            mlp_ratio: 4.0,
            fusion_tokens: 4,
            horizon: 16,
            stride: 1,
            history: 2,
            frame_weight: 0.01,
            dropout: 0.1,
        })
    }

    /// Checks the fields; the error names the one at fault.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field: &str, value: String, reason: &str| {
            Err(ModelError::Config {
                origin: format!("world model config '{}'", self.name),
                field: field.into(),
                value,
                reason: reason.into(),
            })
        };
        if self.width <= 0 || self.heads <= 0 || self.width % self.heads != 0 {
            return bad("width", self.width.to_string(), "must be a positive multiple of heads");
        }
        if self.layers <= 0 {
            return bad("layers", self.layers.to_string(), "must be at least 1");
        }
        if self.horizon < 2 {
            return bad(
                "horizon",
                self.horizon.to_string(),
                "must be at least 2 (it predicts H − 1 steps)",
            );
        }
        if self.stride < 1 {
            return bad("stride", self.stride.to_string(), "must be at least 1");
        }
        if !(1..=16).contains(&self.history) {
            return bad(
                "history",
                self.history.to_string(),
                "must be 1 (current pose only) to 16",
            );
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout", self.dropout.to_string(), "must be in [0, 1)");
        }
        if !(self.frame_weight >= 0.0 && self.frame_weight.is_finite()) {
            return bad(
                "frame_weight",
                self.frame_weight.to_string(),
                "must be a finite number ≥ 0",
            );
        }
        Ok(())
    }

    /// Future steps predicted (H − 1).
    pub fn steps(&self) -> i64 {
        self.horizon - 1
    }
}

/// Shapes of the model's inputs, fixed by the encoders.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputShape {
    /// Image tokens per frame.
    pub image_tokens: i64,
    /// Image token width.
    pub image_width: i64,
    /// Text token width.
    pub text_width: i64,
}

/// Normalization statistics of the training data, saved with the checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// Mean of each of the 16 pose entries.
    pub pose_mean: Vec<f64>,
    /// Standard deviation of each (1 where the entry is constant, e.g. the bottom row).
    pub pose_std: Vec<f64>,
    /// Mean of each pooled image-feature channel (the frame head's target).
    pub feature_mean: Vec<f64>,
    /// Its standard deviation.
    pub feature_std: Vec<f64>,
}

impl Normalization {
    /// `[16]` tensors (mean, std).
    pub fn pose(&self) -> (Tensor, Tensor) {
        (
            Tensor::from_slice(&self.pose_mean).to_kind(Kind::Float),
            Tensor::from_slice(&self.pose_std).to_kind(Kind::Float),
        )
    }

    /// `[D]` tensors (mean, std).
    pub fn features(&self) -> (Tensor, Tensor) {
        (
            Tensor::from_slice(&self.feature_mean).to_kind(Kind::Float),
            Tensor::from_slice(&self.feature_std).to_kind(Kind::Float),
        )
    }
}

#[derive(Debug)]
struct Block {
    norm1: nn::LayerNorm,
    qkv: nn::Linear,
    out: nn::Linear,
    norm2: nn::LayerNorm,
    fc1: nn::Linear,
    fc2: nn::Linear,
}

/// A batch of inputs (normalized pose, features as cached).
#[derive(Debug)]
pub struct WorldInput {
    /// `[B, N, Di]` image tokens.
    pub image: Tensor,
    /// `[B, L, Dt]` text tokens.
    pub text: Tensor,
    /// `[B, L]` text mask (1 = token).
    pub text_mask: Tensor,
    /// `[B, 16·history]`: the normalized current pose, then its differences from the earlier
    /// poses ([`pose_input`]).
    pub pose: Tensor,
}

/// What the model outputs for a batch.
#[derive(Debug)]
pub struct WorldOutput {
    /// `[B, H−1, width]` pose latents Z^pose.
    pub pose_latents: Tensor,
    /// `[B, H−1, 16]` normalized predicted poses: `prior + blend ⊙ change`.
    pub poses: Tensor,
    /// `[B, H−1, 16]` the fitted motion prior's prediction alone (with its gains as fitted,
    /// before training; the constant pose without one).
    pub prior: Tensor,
    /// `[B, H−1, 16]` what the trained model changes in it (the transformer's correction and
    /// the gains' drift in training), before the per-step [blend](WorldModel::set_blend).
    pub change: Tensor,
    /// `[B, H−1, Di]` normalized predicted frozen features of the future frames.
    pub frames: Tensor,
}

/// The world model's parameters (on a [`nn::VarStore`]).
#[derive(Debug)]
pub struct WorldModel {
    /// Its config.
    pub config: WorldModelConfig,
    /// Its input shapes.
    pub shape: InputShape,
    image_proj: nn::Linear,
    text_proj: nn::Linear,
    pose_proj: nn::Sequential,
    modality: Tensor,
    fusion: Tensor,
    pose_queries: Tensor,
    vis_queries: Tensor,
    step: Tensor,
    blocks: Vec<Block>,
    norm: nn::LayerNorm,
    pose_head: nn::Sequential,
    frame_head: nn::Sequential,
    velocity_gain: Option<Tensor>,
    prior_gain: Option<Tensor>,
    blend: Tensor,
}

impl WorldModel {
    /// Builds the parameters under `p`.
    pub fn new(p: &nn::Path<'_>, config: WorldModelConfig, shape: InputShape) -> Result<Self, ModelError> {
        config.validate()?;
        let d = config.width;
        let steps = config.steps();
        let small = nn::Init::Randn { mean: 0.0, stdev: 0.02 };
        let lin = |path: nn::Path<'_>, i: i64, o: i64| nn::linear(path, i, o, Default::default());
        let image_proj = lin(p / "image_proj", shape.image_width, d);
        let text_proj = lin(p / "text_proj", shape.text_width, d);
        let pose_proj = nn::seq()
            .add(lin(p / "pose_proj" / 0, 16 * config.history, d))
            .add_fn(|x| x.gelu("tanh"))
            .add(lin(p / "pose_proj" / 2, d, d));
        let modality = p.var("modality", &[3, d], small);
        let fusion = p.var("fusion", &[config.fusion_tokens.max(1), d], small);
        let pose_queries = p.var("pose_queries", &[1, d], small);
        let vis_queries = p.var("vis_queries", &[1, d], small);
        let step = p.var("step", &[steps, d], small);
        let hidden = (d as f64 * config.mlp_ratio) as i64;
        let blocks = (0..config.layers)
            .map(|i| {
                let b = p / "blocks" / i;
                Block {
                    norm1: nn::layer_norm(&b / "norm1", vec![d], Default::default()),
                    qkv: lin(&b / "qkv", d, 3 * d),
                    out: lin(&b / "out", d, d),
                    norm2: nn::layer_norm(&b / "norm2", vec![d], Default::default()),
                    fc1: lin(&b / "fc1", d, hidden),
                    fc2: lin(&b / "fc2", hidden, d),
                }
            })
            .collect();
        let norm = nn::layer_norm(p / "norm", vec![d], Default::default());
        let zero = nn::LinearConfig {
            ws_init: nn::Init::Const(0.0),
            bs_init: Some(nn::Init::Const(0.0)),
            bias: true,
        };
        let pose_head = nn::seq()
            .add(lin(p / "pose_head" / 0, d, d))
            .add_fn(|x| x.gelu("tanh"))
            .add(nn::linear(p / "pose_head" / 2, d, 16, zero));
        let frame_head = nn::seq()
            .add(lin(p / "frame_head" / 0, d, d))
            .add_fn(|x| x.gelu("tanh"))
            .add(lin(p / "frame_head" / 2, d, shape.image_width));
        // With a pose history: per step k, earlier pose j and pose entry a learned gain g_{k,j}
        // on the motion since that pose, p_t + k·Σ_j g_{k,j} ⊙ (p_t − p_{t−j·s}), under the
        // transformer's correction; zero at the start (the constant pose). Per entry, because
        // translation carries on while the rotation entries' differences are mostly tracking
        // noise; over several earlier poses, because one difference carries all of the
        // tracker's noise. Stored `[steps, 16·(n − 1)]` (earlier pose major).
        let velocity_gain = (config.history >= 2).then(|| {
            p.var(
                "velocity_gain",
                &[steps, 16 * (config.history - 1)],
                nn::Init::Const(0.0),
            )
        });
        // The gains as the motion prior fitted them, kept apart (not trained), and the per-step
        // weight of the trained model against that prior, 1 in training and fitted afterwards
        // on the validation windows ([`WorldModel::set_blend`]).
        let prior_gain =
            (config.history >= 2).then(|| p.zeros_no_train("prior_gain", &[steps, 16 * (config.history - 1)]));
        let blend = p.ones_no_train("blend", &[steps]);
        Ok(Self {
            velocity_gain,
            prior_gain,
            blend,
            config,
            shape,
            image_proj,
            text_proj,
            pose_proj,
            modality,
            fusion,
            pose_queries,
            vis_queries,
            step,
            blocks,
            norm,
            pose_head,
            frame_head,
        })
    }

    /// Attention mask `[B, 1, S, S]` (true = may attend): context sees context (not text
    /// padding); the queries of step k see the context and the queries of steps ≤ k.
    fn mask(&self, text_mask: &Tensor, n_image: i64, device: tch::Device) -> Tensor {
        let b = text_mask.size()[0];
        let l = text_mask.size()[1];
        let steps = self.config.steps();
        let context = n_image + l + 1 + self.config.fusion_tokens.max(1);
        let total = context + 2 * steps;
        // Step index of each position: -1 for context; queries are laid out step by step
        // (pose k, vis k).
        let mut step_of = vec![-1i64; total as usize];
        for k in 0..steps {
            step_of[(context + 2 * k) as usize] = k;
            step_of[(context + 2 * k + 1) as usize] = k;
        }
        let mut allowed = vec![false; (total * total) as usize];
        for (i, &si) in step_of.iter().enumerate() {
            for (j, &sj) in step_of.iter().enumerate() {
                allowed[i * total as usize + j] = if si < 0 { sj < 0 } else { sj <= si };
            }
        }
        let base = Tensor::from_slice(&allowed)
            .view([1, 1, total, total])
            .to_device(device);
        // Keys that are text padding are hidden from everyone.
        let keys = Tensor::ones([b, total], (Kind::Bool, device));
        let text_keep = text_mask.to_device(device).to_kind(Kind::Bool);
        let keys = Tensor::cat(
            &[
                keys.narrow(1, 0, n_image),
                text_keep,
                keys.narrow(1, n_image + l, total - n_image - l),
            ],
            1,
        );
        base.logical_and(&keys.view([b, 1, 1, total]))
    }

    /// Runs the model.
    pub fn forward(&self, input: &WorldInput, train: bool) -> WorldOutput {
        let d = self.config.width;
        let b = input.pose.size()[0];
        let device = input.pose.device();
        let steps = self.config.steps();
        let n_image = input.image.size()[1];
        let image = input.image.apply(&self.image_proj) + self.modality.get(0);
        let text = input.text.apply(&self.text_proj) + self.modality.get(1);
        let pose = input.pose.apply(&self.pose_proj).unsqueeze(1) + self.modality.get(2);
        let fusion = self.fusion.unsqueeze(0).expand([b, -1, d], false);
        // Queries interleaved per step: [pose_1, vis_1, pose_2, vis_2, …].
        let pose_q = &self.pose_queries + &self.step; // [steps, d]
        let vis_q = &self.vis_queries + &self.step;
        let queries = Tensor::stack(&[pose_q, vis_q], 1)
            .reshape([1, 2 * steps, d])
            .expand([b, -1, d], false);
        let mut x = Tensor::cat(&[image, text, pose, fusion, queries], 1);
        let mask = self.mask(&input.text_mask, n_image, device);
        let heads = self.config.heads;
        let dropout = if train { self.config.dropout } else { 0.0 };
        let s = x.size()[1];
        for block in &self.blocks {
            let h = x
                .apply(&block.norm1)
                .apply(&block.qkv)
                .view([b, s, 3, heads, d / heads]);
            let h = h.permute([2, 0, 3, 1, 4]);
            let (q, k, v) = (h.get(0), h.get(1), h.get(2));
            let a = Tensor::scaled_dot_product_attention(&q, &k, &v, Some(&mask), 0.0, false, None, false);
            let a = a.transpose(1, 2).contiguous().view([b, s, d]).apply(&block.out);
            x = &x + a.dropout(dropout, train);
            let h = x.apply(&block.norm2).apply(&block.fc1).gelu("tanh").apply(&block.fc2);
            x = &x + h.dropout(dropout, train);
        }
        let x = x.apply(&self.norm);
        let context = s - 2 * steps;
        let queries = x.narrow(1, context, 2 * steps).view([b, steps, 2, d]);
        let pose_latents = queries.select(2, 0);
        let vis_latents = queries.select(2, 1);
        let current = input.pose.narrow(1, 0, 16).unsqueeze(1);
        // The motion since each earlier pose and the step numbers, once for both gain sets.
        let earlier = self.config.history - 1;
        let motion = input.pose.narrow(1, 16, 16 * earlier).unsqueeze(1); // [B, 1, 16·(n−1)]
        let k = Tensor::arange_start(1, steps + 1, (Kind::Float, device)).view([steps, 1]) * VELOCITY_GAIN_SCALE;
        let carried = |gain: &Option<Tensor>| -> Option<Tensor> {
            let gain = gain.as_ref()?;
            Some(
                ((&k * gain).unsqueeze(0) * &motion)
                    .view([b, steps, earlier, 16])
                    .sum_dim_intlist(2, false, Kind::Float),
            )
        };
        let prior = match carried(&self.prior_gain) {
            Some(c) => &current + c,
            None => current.expand([b, steps, 16], false),
        };
        let mut full = &current + pose_latents.apply(&self.pose_head);
        if let Some(c) = carried(&self.velocity_gain) {
            full += c;
        }
        let change = full - &prior;
        let poses = &prior + &change * self.blend.view([1, steps, 1]);
        let frames = vis_latents.apply(&self.frame_head);
        WorldOutput {
            pose_latents,
            poses,
            prior,
            change,
            frames,
        }
    }

    /// `L_pose + λ·L_frame` and its parts, against normalized targets `[B, H−1, 16]` and
    /// `[B, H−1, Di]`, the pose part measured by `metric`.
    pub fn loss(
        &self,
        output: &WorldOutput,
        poses: &Tensor,
        frames: &Tensor,
        metric: &PoseMetric,
    ) -> (Tensor, Tensor, Tensor) {
        let pose = metric.loss(&output.poses, poses);
        let frame = output.frames.mse_loss(frames, tch::Reduction::Mean);
        let total = &pose + &frame * self.config.frame_weight;
        (total, pose, frame)
    }

    /// Fits the motion gains `g_{k,j}` to `pose_inputs` (`[N, 16·history]`, as
    /// [`WorldInput::pose`]) and their normalized targets (`[N, H−1, 16]`), for a new model,
    /// whose pose head (and so the transformer's correction) starts at zero. The gains
    /// are separable per step and pose entry, so this is one `(n−1)`-unknown regression per step
    /// and entry, robust: iteratively reweighted least squares with Cauchy weights, started at
    /// constant velocity. Plain least
    /// squares is not enough on tracked poses: a tracker's occasional jump (a re-registration, a
    /// flip between symmetric poses) is a huge "motion" that the future does not continue, and a
    /// few of them outweigh thousands of ordinary windows and pull every gain towards zero (on
    /// the tracked clips of docs/world-model.md the least-squares prior extrapolated translation
    /// so little that constant velocity beat it at every step up to k = 7). A small ridge (10⁻⁴
    /// of the normal matrix's mean diagonal) keeps entries that never move (the pose's last row)
    /// at 0. The fitted predictor is a robust linear extrapolation from the pose history, a
    /// family both baselines are near members of (constant pose: all gains 0; constant velocity:
    /// `g_{k,1} = 1`); the transformer then learns what it misses.
    ///
    /// Returns the fit (set it with [`WorldModel::set_motion_prior`]), or `None` without a pose
    /// history (`history = 1`: no gains to fit).
    pub fn fit_motion_prior(&self, pose_inputs: &Tensor, targets: &Tensor) -> Result<Option<MotionFit>, ModelError> {
        if self.velocity_gain.is_none() {
            return Ok(None);
        }
        let steps = self.config.steps() as usize;
        let earlier = (self.config.history - 1) as usize;
        let n = pose_inputs.size()[0] as usize;
        let shape_error = |what: &str, got: Vec<i64>, want: String| ModelError::Config {
            origin: "motion prior".into(),
            field: what.into(),
            value: format!("{got:?}"),
            reason: format!("expected shape {want}"),
        };
        if pose_inputs.size() != [n as i64, 16 * self.config.history] {
            return Err(shape_error(
                "pose inputs",
                pose_inputs.size(),
                format!("[N, {}]", 16 * self.config.history),
            ));
        }
        if targets.size() != [n as i64, steps as i64, 16] {
            return Err(shape_error("targets", targets.size(), format!("[{n}, {steps}, 16]")));
        }
        if n == 0 {
            return Ok(Some(MotionFit {
                gains: vec![0.0; steps * 16 * earlier],
                scale: vec![0.0; steps * 16],
                mse: f64::NAN,
                steps,
                earlier,
            }));
        }
        // What the gains must explain: the target minus the current pose (the transformer's
        // correction is zero on a new model, whose pose head starts at zero).
        let residual = targets - pose_inputs.narrow(1, 0, 16).unsqueeze(1);
        let motion = doubles(&pose_inputs.narrow(1, 16, 16 * earlier as i64)); // [N, (n−1)·16]
        let residual = doubles(&residual); // [N, steps, 16]
        let width = 16 * earlier;
        let mut gains = vec![0f64; steps * width];
        let mut scales = vec![0f64; steps * 16];
        let mut sse = 0.0;
        let mut weights = vec![1.0f64; n];
        let mut abs = vec![0.0f64; n];
        for a in 0..16 {
            let x = |s: usize, j: usize| motion[s * width + j * 16 + a];
            for k in 0..steps {
                let kk = (k + 1) as f64;
                let y = |s: usize| residual[(s * steps + k) * 16 + a];
                // Start at constant velocity (g_1 = 1): there a tracker's jump, a motion the
                // future does not continue, has a large residual and gets a small weight.
                // (Least squares as a start would not see it: the jumps pull its gains to
                // zero, where their residuals look ordinary.)
                let residuals = |g: &nalgebra::DVector<f64>, out: &mut [f64]| {
                    for (s, r) in out.iter_mut().enumerate() {
                        *r = (y(s) - (0..earlier).map(|j| kk * g[j] * x(s, j)).sum::<f64>()).abs();
                    }
                };
                let mut g = nalgebra::DVector::<f64>::zeros(earlier);
                g[0] = 1.0;
                for _ in 0..ROBUST_ROUNDS {
                    // Cauchy weights at the residuals' robust scale (1.4826 · median |r|).
                    residuals(&g, &mut abs);
                    let median = crate::perception::qc::median(abs.clone()).unwrap_or(0.0);
                    let scale = 1.4826 * median * CAUCHY_C + 1e-12;
                    for (w, r) in weights.iter_mut().zip(&abs) {
                        *w = 1.0 / (1.0 + (r / scale).powi(2));
                    }
                    // Weighted normal equations of y ≈ k·Σ_j g_j x_j.
                    let mut lhs = nalgebra::DMatrix::<f64>::zeros(earlier, earlier);
                    let mut rhs = nalgebra::DVector::<f64>::zeros(earlier);
                    for (s, &w) in weights.iter().enumerate() {
                        for i in 0..earlier {
                            rhs[i] += w * kk * x(s, i) * y(s);
                            for j in 0..earlier {
                                lhs[(i, j)] += w * kk * kk * x(s, i) * x(s, j);
                            }
                        }
                    }
                    let ridge = 1e-4 * lhs.trace() / earlier as f64 + 1e-12;
                    for j in 0..earlier {
                        lhs[(j, j)] += ridge;
                    }
                    g = lhs.cholesky().map(|c| c.solve(&rhs)).unwrap_or_else(|| rhs * 0.0);
                }
                residuals(&g, &mut abs);
                sse += abs.iter().map(|r| r * r).sum::<f64>();
                let mut sorted = abs.clone();
                sorted.sort_by(f64::total_cmp);
                scales[k * 16 + a] = sorted[(n * 9) / 10];
                for j in 0..earlier {
                    gains[k * width + j * 16 + a] = g[j];
                }
            }
        }
        Ok(Some(MotionFit {
            gains,
            scale: scales,
            mse: sse / (n * steps * 16) as f64,
            steps,
            earlier,
        }))
    }

    /// Sets the motion gains, and the prior's own copy of them, to a fit's (of this model's config).
    pub fn set_motion_prior(&self, fit: &MotionFit) -> Result<(), ModelError> {
        let Some(gain) = &self.velocity_gain else {
            return Ok(());
        };
        if fit.steps as i64 != self.config.steps() || fit.earlier as i64 != self.config.history - 1 {
            return Err(ModelError::Config {
                origin: "motion prior".into(),
                field: "steps/history".into(),
                value: format!("{}/{}", fit.steps, fit.earlier + 1),
                reason: format!(
                    "the model has {} steps and history {}",
                    self.config.steps(),
                    self.config.history
                ),
            });
        }
        let stored: Vec<f32> = fit.gains.iter().map(|g| (g / VELOCITY_GAIN_SCALE) as f32).collect();
        let values = Tensor::from_slice(&stored)
            .view([fit.steps as i64, 16 * fit.earlier as i64])
            .to_device(gain.device());
        tch::no_grad(|| {
            for t in [Some(gain), self.prior_gain.as_ref()].into_iter().flatten() {
                t.shallow_clone().copy_(&values);
            }
        });
        Ok(())
    }

    /// The per-step weight of the trained model against the motion prior,
    /// `poses = prior + blend ⊙ change` (1 everywhere in training).
    pub fn blend(&self) -> Vec<f64> {
        doubles(&self.blend)
    }

    /// Sets the per-step blend ([`WorldModel::blend`]); one finite value per future step.
    pub fn set_blend(&self, values: &[f64]) -> Result<(), ModelError> {
        if values.len() as i64 != self.config.steps() || values.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::Config {
                origin: "world-model blend".into(),
                field: "blend".into(),
                value: format!("{values:?}"),
                reason: format!("needs {} finite values, one per future step", self.config.steps()),
            });
        }
        let stored: Vec<f32> = values.iter().map(|&v| v as f32).collect();
        let values = Tensor::from_slice(&stored).to_device(self.blend.device());
        tch::no_grad(|| self.blend.shallow_clone().copy_(&values));
        Ok(())
    }
}

/// A tensor's values, flattened, as f64 on the CPU (empty when it cannot be read).
pub(crate) fn doubles(t: &Tensor) -> Vec<f64> {
    Vec::<f64>::try_from(
        t.to_device(tch::Device::Cpu)
            .to_kind(Kind::Double)
            .contiguous()
            .view([-1]),
    )
    .unwrap_or_default()
}

/// Residuals beyond this many times the 90th percentile of the motion prior's |residual| (at
/// that step and entry) mark a window as a tracker's jump ([`MotionFit::jumps`]). Not a multiple
/// of the median: on tracked clips the tool rests in most windows, and ten medians flagged half
/// of them, every window with a real change of speed.
pub const JUMP_SPREADS: f64 = 5.0;

/// A fitted motion prior ([`WorldModel::fit_motion_prior`]).
#[derive(Debug, Clone, PartialEq)]
pub struct MotionFit {
    /// Gains `g_{k,j}` per step, earlier pose and entry, `[steps, n−1, 16]` (not divided by
    /// [`VELOCITY_GAIN_SCALE`]).
    pub gains: Vec<f64>,
    /// The 90th percentile of the fit's |residual| per step and entry, `[steps, 16]`,
    /// normalized units.
    pub scale: Vec<f64>,
    /// The fit's mean squared residual over the normalized entries.
    pub mse: f64,
    steps: usize,
    earlier: usize,
}

impl MotionFit {
    /// Which windows the prior cannot explain at all: some step and entry off its prediction by
    /// more than [`JUMP_SPREADS`] times the 90th percentile of the residuals there. On tracked
    /// poses these are the tracker's jumps (a re-registration, a flip between symmetric poses, a
    /// slip for a few frames) in the history or in the future: tracking errors, not tool motion,
    /// which a pose loss of squares would otherwise spend itself on.
    pub fn jumps(&self, pose_inputs: &Tensor, targets: &Tensor) -> Vec<bool> {
        let n = pose_inputs.size()[0] as usize;
        let width = 16 * self.earlier;
        let current = doubles(&pose_inputs.narrow(1, 0, 16));
        let motion = doubles(&pose_inputs.narrow(1, 16, width as i64));
        let target = doubles(targets);
        if current.len() != n * 16 || motion.len() != n * width || target.len() != n * self.steps * 16 {
            return vec![false; n];
        }
        (0..n)
            .map(|s| {
                (0..self.steps).any(|k| {
                    let kk = (k + 1) as f64;
                    (0..16).any(|a| {
                        let predicted = current[s * 16 + a]
                            + (0..self.earlier)
                                .map(|j| kk * self.gains[k * width + j * 16 + a] * motion[s * width + j * 16 + a])
                                .sum::<f64>();
                        let r = (target[(s * self.steps + k) * 16 + a] - predicted).abs();
                        r > JUMP_SPREADS * self.scale[k * 16 + a] + 1e-6
                    })
                })
            })
            .collect()
    }
}

/// What the pose loss measures (a training setting: the model is the same either way).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseLoss {
    /// Mean squared error over the 16 normalized entries (the paper's).
    #[default]
    Entries,
    /// Mean squared distance (cm²) between the tool's surface points moved by the predicted and
    /// by the target pose: the error ADD measures, so translation and rotation are weighed as
    /// the tool's size makes them matter (a rotation error moves a long tool's tip far).
    Points,
}

impl std::str::FromStr for PoseLoss {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "entries" => Ok(Self::Entries),
            "points" => Ok(Self::Points),
            other => Err(format!("unknown pose loss {other:?}: expected entries or points")),
        }
    }
}

impl std::fmt::Display for PoseLoss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Entries => "entries",
            Self::Points => "points",
        })
    }
}

/// The pose loss of one batch, with what [`PoseLoss::Points`] needs.
#[derive(Debug)]
pub enum PoseMetric {
    /// MSE over the normalized entries.
    Entries,
    /// Squared point distance in cm².
    Points {
        /// `[16]` standard deviations of the normalization (normalized → metres).
        std: Tensor,
        /// `[B, 12]` each sample's tool moments: the mean surface point `m` (3) and the second
        /// moment `E[x xᵀ]` (9, row-major), in the tool frame, metres.
        moments: Tensor,
    },
}

impl PoseMetric {
    /// The loss of `pred` against `target` (both `[B, S, 16]`, normalized): the mean of
    /// [`PoseMetric::per_step`].
    pub fn loss(&self, pred: &Tensor, target: &Tensor) -> Tensor {
        self.per_step(pred, target).mean(Kind::Float)
    }

    /// The loss of each of the `S` steps, `[S]` (a mean over the batch).
    pub fn per_step(&self, pred: &Tensor, target: &Tensor) -> Tensor {
        match self {
            Self::Entries => (pred - target).square().mean_dim([0, 2].as_slice(), false, Kind::Float),
            Self::Points { .. } => self.squared_distance(pred, target).mean_dim(0, false, Kind::Float),
        }
    }

    /// Per step, `[S]`, the mean over the batch of each sample's root-mean-square distance (cm)
    /// between the tool's surface points moved by `pred` and by `target`: an error on the scale
    /// of ADD's, in which every sample counts by its distance rather than by its square.
    /// [`PoseMetric::Entries`] has no tool to measure with: its root-mean-square entry error.
    pub fn distance_per_step(&self, pred: &Tensor, target: &Tensor) -> Tensor {
        let squared = match self {
            Self::Entries => (pred - target).square().mean_dim(-1, false, Kind::Float),
            Self::Points { .. } => self.squared_distance(pred, target),
        };
        squared.clamp_min(0.0).sqrt().mean_dim(0, false, Kind::Float)
    }

    /// `[B, S]` each sample's mean squared surface-point distance (cm²); zeros for
    /// [`PoseMetric::Entries`].
    fn squared_distance(&self, pred: &Tensor, target: &Tensor) -> Tensor {
        let size = pred.size();
        let (b, s) = (size[0], size[1]);
        let Self::Points { std, moments } = self else {
            return Tensor::zeros([b, s], (Kind::Float, pred.device()));
        };
        // With ΔR, Δt the error of the pose in metres, the squared distance of a point x is
        // |ΔR x + Δt|²; over the surface it averages to |Δt|² + 2 Δt·(ΔR m) + tr(ΔR M ΔRᵀ),
        // exactly, from the moments m and M.
        let d = ((pred - target) * std.to_device(pred.device())).view([b, s, 4, 4]);
        let rows = d.narrow(2, 0, 3);
        let dr = rows.narrow(3, 0, 3);
        let dt = rows.select(3, 3);
        let moments = moments.to_device(pred.device());
        let m = moments.narrow(1, 0, 3).view([b, 1, 3, 1]);
        let second = moments.narrow(1, 3, 9).view([b, 1, 3, 3]);
        let drm = dr.matmul(&m).squeeze_dim(-1);
        let quad = (dr.matmul(&second) * &dr).sum_dim_intlist([-1, -2].as_slice(), false, Kind::Float);
        let err = (&dt * &dt).sum_dim_intlist(-1, false, Kind::Float)
            + (&dt * drm).sum_dim_intlist(-1, false, Kind::Float) * 2.0
            + quad;
        err * 1e4
    }
}

/// A tool's surface moments `[12]` for [`PoseMetric::Points`]: the mean point and `E[x xᵀ]`.
pub fn surface_moments(points: &[nalgebra::Point3<f64>]) -> [f64; 12] {
    let mut out = [0.0; 12];
    if points.is_empty() {
        return out;
    }
    let n = points.len() as f64;
    for p in points {
        let x = [p.x, p.y, p.z];
        for i in 0..3 {
            out[i] += x[i] / n;
            for j in 0..3 {
                out[3 + 3 * i + j] += x[i] * x[j] / n;
            }
        }
    }
    out
}

/// The pose input from normalized poses: `current [B, 16]` and `earlier`, the poses `stride`,
/// `2·stride`, … frames before (each `[B, 16]`, nearest first) → `[B, 16·(1 + earlier.len())]`.
pub fn pose_input(current: &Tensor, earlier: &[Tensor]) -> Tensor {
    let mut parts = vec![current.shallow_clone()];
    parts.extend(earlier.iter().map(|e| current - e));
    Tensor::cat(&parts, 1)
}

/// Parameters of a store (all of them).
pub fn parameter_count(vs: &nn::VarStore) -> i64 {
    vs.trainable_variables()
        .iter()
        .map(Tensor::numel)
        .map(|n| n as i64)
        .sum()
}
