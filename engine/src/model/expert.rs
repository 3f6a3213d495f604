//! The Stage-2 action expert: an RDT-style diffusion transformer over action chunks,
//! conditioned on the frozen world model's pose latents (paper Sec. III-C).
//!
//! Token sequence, as RDT-1B with P2P-T's insertion:
//! `[diffusion timestep, control frequency, U^pose_{t+1} … U^pose_{t+H−1}, robot state,
//! a_1 … a_C]`, where `U^pose = adaptor(Z^pose)` — one shared trainable MLP over each of the
//! world model's pose latents, in time order, before the state token. A learned position
//! embedding is added over the sequence. The image tokens (the image encoder over every
//! camera view) and the language tokens enter by cross-attention, language in even blocks and
//! images in odd ones (RDT's alternation). Blocks are pre-norm: RMSNorm → self-attention
//! (QK-norm) → RMSNorm → cross-attention (QK-norm) → RMSNorm → GELU-tanh MLP. The final layer
//! (RMSNorm + MLP) reads the action tokens and outputs the clean chunk (sample prediction).
//!
//! [`PoseConditioning`] selects the paper's variants on one network: the pose-aware tokens
//! (P2P-T), the latents pooled into a global condition added to the timestep token (the
//! DP-style ablation), the current tool pose as one token (RDT + current pose, no world model),
//! or no pose at all (vision-language only).

use serde::{Deserialize, Serialize};
use tch::nn;
use tch::{Kind, Tensor};

use super::ModelError;

/// How the tool's pose enters the expert.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseConditioning {
    /// P2P-T: the adapted pose latents as tokens before the state token.
    LatentTokens,
    /// The adapted pose latents averaged into one global condition, added to the timestep
    /// token (diffusion-policy style; no pose-aware tokens).
    PooledLatents,
    /// The current tool pose (16 numbers) as one token before the state token; no world model.
    CurrentPose,
    /// No pose: images, language and robot state only.
    None,
}

impl PoseConditioning {
    /// Whether the world model runs for this variant.
    pub fn uses_world_model(self) -> bool {
        matches!(self, Self::LatentTokens | Self::PooledLatents)
    }

    /// Parses `p2pt`, `dp`, `current-pose` or `none` (the names the CLI and reports use).
    pub fn parse(name: &str) -> Result<Self, ModelError> {
        Ok(match name {
            "p2pt" | "latent-tokens" => Self::LatentTokens,
            "dp" | "pooled-latents" => Self::PooledLatents,
            "current-pose" => Self::CurrentPose,
            "none" | "vl" => Self::None,
            other => {
                return Err(ModelError::Config {
                    origin: "--variant".into(),
                    field: "variant".into(),
                    value: other.into(),
                    reason: "expected p2pt, dp, current-pose or none".into(),
                });
            }
        })
    }

    /// The short name reports use.
    pub fn name(self) -> &'static str {
        match self {
            Self::LatentTokens => "p2pt",
            Self::PooledLatents => "dp",
            Self::CurrentPose => "current-pose",
            Self::None => "none",
        }
    }
}

/// Size and shape of an action expert.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpertConfig {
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
    /// Actions per chunk (64 at 30 Hz by default).
    pub chunk: i64,
    /// Numbers per action (UR10e joint targets + gripper opening: 7).
    pub action_dim: i64,
    /// Numbers in the robot state (joint positions + gripper opening: 7).
    pub state_dim: i64,
    /// How the pose enters.
    pub conditioning: PoseConditioning,
}

impl ExpertConfig {
    /// A preset: `tiny` (CPU), `small`, `base`, `large` (RDT-1B's 2048 × 28).
    pub fn preset(name: &str, conditioning: PoseConditioning) -> Result<Self, ModelError> {
        let (width, layers, heads) = match name {
            "tiny" => (128, 4, 4),
            "small" => (1024, 14, 16),
            "base" => (1536, 20, 24),
            "large" => (2048, 28, 32),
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
            chunk: 64,
            action_dim: 7,
            state_dim: 7,
            conditioning,
        })
    }

    /// Checks the fields; the error names the one at fault.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field: &str, value: String, reason: &str| {
            Err(ModelError::Config {
                origin: format!("action expert config '{}'", self.name),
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
        if self.chunk < 1 {
            return bad("chunk", self.chunk.to_string(), "must be at least 1");
        }
        if self.action_dim < 1 || self.state_dim < 1 {
            return bad(
                "action_dim",
                format!("{}/{}", self.action_dim, self.state_dim),
                "action and state need at least one number",
            );
        }
        Ok(())
    }
}

/// Shapes of the expert's conditions, fixed by the encoders and the world model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExpertShape {
    /// Image token width.
    pub image_width: i64,
    /// Text token width.
    pub text_width: i64,
    /// Pose latents per sample (the world model's H − 1; 0 without a world model).
    pub pose_tokens: i64,
    /// Their width (the world model's width; 0 without one).
    pub latent_width: i64,
}

/// A batch of inputs.
#[derive(Debug)]
pub struct ExpertInput {
    /// `[B, C, A]` noisy normalized action chunk x_t.
    pub noisy_actions: Tensor,
    /// `[B]` diffusion timesteps (int64).
    pub timesteps: Tensor,
    /// `[B]` control frequency (Hz).
    pub frequency: Tensor,
    /// `[B, S]` normalized robot state.
    pub state: Tensor,
    /// `[B, P, Dl]` pose latents (P2P-T, DP-style) or `[B, 16]` the normalized current pose
    /// (current-pose variant); unused without pose.
    pub pose: Option<Tensor>,
    /// `[B, N, Di]` image tokens of every view.
    pub image: Tensor,
    /// `[B, L, Dt]` language tokens.
    pub text: Tensor,
    /// `[B, L]` 1 for tokens, 0 for padding.
    pub text_mask: Tensor,
}

#[derive(Debug)]
struct Attention {
    q: nn::Linear,
    kv: nn::Linear,
    out: nn::Linear,
    q_norm: Tensor,
    k_norm: Tensor,
}

#[derive(Debug)]
struct Block {
    norm1: Tensor,
    attn: Attention,
    norm2: Tensor,
    cross: Attention,
    norm3: Tensor,
    fc1: nn::Linear,
    fc2: nn::Linear,
}

/// RMSNorm over the last axis with a learned scale.
fn rms(x: &Tensor, weight: &Tensor) -> Tensor {
    let d = x.size()[x.dim() - 1];
    x.rms_norm([d], Some(weight), 1e-6)
}

impl Attention {
    fn new(p: &nn::Path<'_>, d: i64, kv_width: i64, heads: i64) -> Self {
        let lin = |path: nn::Path<'_>, i: i64, o: i64| nn::linear(path, i, o, Default::default());
        Self {
            q: lin(p / "q", d, d),
            kv: lin(p / "kv", kv_width, 2 * d),
            out: lin(p / "out", d, d),
            q_norm: p.var("q_norm", &[d / heads], nn::Init::Const(1.0)),
            k_norm: p.var("k_norm", &[d / heads], nn::Init::Const(1.0)),
        }
    }

    /// `x [B, S, d]` attends to `context [B, L, Dk]` (itself for self-attention); `mask`
    /// broadcastable to `[B, heads, S, L]` (true = may attend).
    fn forward(&self, x: &Tensor, context: &Tensor, mask: Option<&Tensor>, heads: i64) -> Tensor {
        let (b, s, d) = x.size3().unwrap_or((0, 0, 0));
        let l = context.size()[1];
        let hd = d / heads;
        let q = x.apply(&self.q).view([b, s, heads, hd]).transpose(1, 2);
        let kv = context
            .apply(&self.kv)
            .view([b, l, 2, heads, hd])
            .permute([2, 0, 3, 1, 4]);
        let (k, v) = (kv.get(0), kv.get(1));
        let q = rms(&q, &self.q_norm);
        let k = rms(&k, &self.k_norm);
        let a = Tensor::scaled_dot_product_attention(&q, &k, &v, mask, 0.0, false, None, false);
        a.transpose(1, 2).contiguous().view([b, s, d]).apply(&self.out)
    }
}

/// Sinusoidal features of `values [B]` at `dim` frequencies (as DiT/RDT's timestep embedding).
pub fn sinusoidal(values: &Tensor, dim: i64, max_period: f64) -> Tensor {
    let half = dim / 2;
    let device = values.device();
    let freqs = (Tensor::arange(half, (Kind::Float, device)) * (-(max_period.ln()) / half as f64)).exp();
    let args = values.to_kind(Kind::Float).unsqueeze(1) * freqs.unsqueeze(0);
    Tensor::cat(&[args.cos(), args.sin()], 1)
}

/// The action expert and its pose adaptor (on a [`nn::VarStore`]).
#[derive(Debug)]
pub struct ActionExpert {
    /// Its config.
    pub config: ExpertConfig,
    /// Its condition shapes.
    pub shape: ExpertShape,
    time_mlp: nn::Sequential,
    freq_mlp: nn::Sequential,
    state_proj: nn::Sequential,
    action_proj: nn::Sequential,
    adaptor: Option<nn::Sequential>,
    current_pose: Option<nn::Sequential>,
    image_proj: nn::Linear,
    text_proj: nn::Linear,
    position: Tensor,
    blocks: Vec<Block>,
    final_norm: Tensor,
    head: nn::Sequential,
}

/// Frequency features of the timestep and control-frequency embeddings.
const EMBED_FEATURES: i64 = 128;

impl ActionExpert {
    /// Builds the parameters under `p` (the adaptor under `p / "adaptor"`).
    pub fn new(p: &nn::Path<'_>, config: ExpertConfig, shape: ExpertShape) -> Result<Self, ModelError> {
        config.validate()?;
        if config.conditioning.uses_world_model() && (shape.pose_tokens < 1 || shape.latent_width < 1) {
            return Err(ModelError::Config {
                origin: format!("action expert config '{}'", config.name),
                field: "conditioning".into(),
                value: config.conditioning.name().into(),
                reason: "this variant reads the world model's pose latents, and none were given".into(),
            });
        }
        let d = config.width;
        let lin = |path: nn::Path<'_>, i: i64, o: i64| nn::linear(path, i, o, Default::default());
        let mlp = |path: nn::Path<'_>, i: i64| {
            nn::seq()
                .add(lin(&path / 0, i, d))
                .add_fn(|x| x.gelu("tanh"))
                .add(lin(&path / 2, d, d))
        };
        let time_mlp = mlp(p / "time_mlp", EMBED_FEATURES);
        let freq_mlp = mlp(p / "freq_mlp", EMBED_FEATURES);
        let state_proj = mlp(p / "state_proj", config.state_dim);
        let action_proj = mlp(p / "action_proj", config.action_dim);
        let adaptor = config
            .conditioning
            .uses_world_model()
            .then(|| mlp(p / "adaptor", shape.latent_width));
        let current_pose = (config.conditioning == PoseConditioning::CurrentPose).then(|| mlp(p / "pose_proj", 16));
        let image_proj = lin(p / "image_proj", shape.image_width, d);
        let text_proj = lin(p / "text_proj", shape.text_width, d);
        let length = Self::sequence_length(&config, &shape);
        let position = p.var("position", &[length, d], nn::Init::Randn { mean: 0.0, stdev: 0.02 });
        let hidden = (d as f64 * config.mlp_ratio) as i64;
        let ones = nn::Init::Const(1.0);
        let blocks = (0..config.layers)
            .map(|i| {
                let b = p / "blocks" / i;
                Block {
                    norm1: b.var("norm1", &[d], ones),
                    attn: Attention::new(&(&b / "attn"), d, d, config.heads),
                    norm2: b.var("norm2", &[d], ones),
                    cross: Attention::new(&(&b / "cross"), d, d, config.heads),
                    norm3: b.var("norm3", &[d], ones),
                    fc1: lin(&b / "fc1", d, hidden),
                    fc2: lin(&b / "fc2", hidden, d),
                }
            })
            .collect();
        let final_norm = p.var("final_norm", &[d], ones);
        let head = nn::seq()
            .add(lin(p / "head" / 0, d, d))
            .add_fn(|x| x.gelu("tanh"))
            .add(lin(p / "head" / 2, d, config.action_dim));
        Ok(Self {
            config,
            shape,
            time_mlp,
            freq_mlp,
            state_proj,
            action_proj,
            adaptor,
            current_pose,
            image_proj,
            text_proj,
            position,
            blocks,
            final_norm,
            head,
        })
    }

    /// Pose tokens in the sequence (before the state token).
    pub fn pose_token_count(config: &ExpertConfig, shape: &ExpertShape) -> i64 {
        match config.conditioning {
            PoseConditioning::LatentTokens => shape.pose_tokens,
            PoseConditioning::CurrentPose => 1,
            PoseConditioning::PooledLatents | PoseConditioning::None => 0,
        }
    }

    /// Tokens in the sequence: timestep, frequency, pose tokens, state, the chunk.
    pub fn sequence_length(config: &ExpertConfig, shape: &ExpertShape) -> i64 {
        3 + Self::pose_token_count(config, shape) + config.chunk
    }

    /// Index of the state token (the pose tokens sit right before it).
    pub fn state_index(&self) -> i64 {
        2 + Self::pose_token_count(&self.config, &self.shape)
    }

    /// The token sequence before the transformer, `[B, S, d]` (position embedding added).
    pub fn tokens(&self, input: &ExpertInput) -> Result<Tensor, ModelError> {
        let b = input.noisy_actions.size()[0];
        let mut time = sinusoidal(&input.timesteps, EMBED_FEATURES, 10_000.0).apply(&self.time_mlp);
        let freq = sinusoidal(&input.frequency, EMBED_FEATURES, 10_000.0).apply(&self.freq_mlp);
        let need_pose = || {
            input.pose.as_ref().ok_or_else(|| ModelError::Config {
                origin: "action expert".into(),
                field: "pose".into(),
                value: "none".into(),
                reason: format!("the {} variant needs a pose input", self.config.conditioning.name()),
            })
        };
        let mut parts = Vec::new();
        let pose_tokens = match self.config.conditioning {
            PoseConditioning::LatentTokens => {
                let z = need_pose()?;
                self.adaptor.as_ref().map(|a| z.apply(a))
            }
            PoseConditioning::PooledLatents => {
                let z = need_pose()?;
                if let Some(a) = &self.adaptor {
                    time = &time + z.apply(a).mean_dim(1, false, Kind::Float);
                }
                None
            }
            PoseConditioning::CurrentPose => {
                let p = need_pose()?;
                self.current_pose.as_ref().map(|m| p.apply(m).unsqueeze(1))
            }
            PoseConditioning::None => None,
        };
        parts.push(time.unsqueeze(1));
        parts.push(freq.unsqueeze(1));
        if let Some(u) = pose_tokens {
            parts.push(u);
        }
        parts.push(input.state.apply(&self.state_proj).unsqueeze(1));
        parts.push(input.noisy_actions.apply(&self.action_proj));
        let x = Tensor::cat(&parts, 1);
        let expected = Self::sequence_length(&self.config, &self.shape);
        if x.size()[1] != expected {
            return Err(ModelError::Config {
                origin: "action expert".into(),
                field: "tokens".into(),
                value: x.size()[1].to_string(),
                reason: format!(
                    "expected {expected} tokens (pose latents {} × {}, chunk {}); the inputs have another shape",
                    self.shape.pose_tokens, self.shape.latent_width, self.config.chunk
                ),
            });
        }
        let _ = b;
        Ok(x + self.position.unsqueeze(0))
    }

    /// The clean chunk estimate `[B, C, A]` (normalized) from the noisy one.
    pub fn forward(&self, input: &ExpertInput) -> Result<Tensor, ModelError> {
        let heads = self.config.heads;
        let mut x = self.tokens(input)?;
        let image = input.image.apply(&self.image_proj);
        let text = input.text.apply(&self.text_proj);
        let b = text.size()[0];
        let text_mask = input.text_mask.to_kind(Kind::Bool).view([b, 1, 1, text.size()[1]]);
        for (i, block) in self.blocks.iter().enumerate() {
            let h = rms(&x, &block.norm1);
            x = &x + block.attn.forward(&h, &h, None, heads);
            let h = rms(&x, &block.norm2);
            // Language in even blocks, images in odd ones.
            let c = if i % 2 == 0 {
                block.cross.forward(&h, &text, Some(&text_mask), heads)
            } else {
                block.cross.forward(&h, &image, None, heads)
            };
            x = &x + c;
            let h = rms(&x, &block.norm3).apply(&block.fc1).gelu("tanh").apply(&block.fc2);
            x = &x + h;
        }
        let chunk = self.config.chunk;
        let s = x.size()[1];
        let actions = x.narrow(1, s - chunk, chunk);
        Ok(rms(&actions, &self.final_norm).apply(&self.head))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variants_parse_by_their_report_names() {
        for v in [
            PoseConditioning::LatentTokens,
            PoseConditioning::PooledLatents,
            PoseConditioning::CurrentPose,
            PoseConditioning::None,
        ] {
            assert_eq!(PoseConditioning::parse(v.name()).ok(), Some(v));
        }
        assert!(PoseConditioning::parse("rdt").is_err());
    }
}
