//! The SigLIP vision tower (HuggingFace `SiglipVisionModel`), natively, loading the publisher's
//! `safetensors` by its own parameter names (`vision_model.embeddings.patch_embedding.weight`,
//! `vision_model.encoder.layers.{i}.self_attn.q_proj.weight`, …; a full `SiglipModel` checkpoint
//! works too, its text tower skipped) and the `vision_config` of its `config.json`.
//!
//! Patch embedding, learned position embeddings (one per patch, no class token), pre-norm
//! blocks with tanh-GELU MLPs, a post-LayerNorm, and the multi-head attention pooling head: a
//! learned probe attends over the tokens, then a residual MLP; the pooled output is the probe's
//! token.

use std::path::Path;

use serde::{Deserialize, Serialize};
use tch::Tensor;
use tch::nn::{self, Module};

use super::ModelError;
use super::dinov2::{activation, self_attention};

/// The vision part of a SigLIP `config.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SiglipVisionConfig {
    /// Token width.
    pub hidden_size: i64,
    /// MLP width.
    pub intermediate_size: i64,
    /// Transformer blocks.
    pub num_hidden_layers: i64,
    /// Attention heads.
    pub num_attention_heads: i64,
    /// Input channels.
    #[serde(default = "channels")]
    pub num_channels: i64,
    /// Image side (px); position embeddings are for `(image_size / patch_size)²` patches.
    pub image_size: i64,
    /// Patch side (px).
    pub patch_size: i64,
    /// MLP activation.
    #[serde(default = "act")]
    pub hidden_act: String,
    /// LayerNorm epsilon.
    #[serde(default = "eps")]
    pub layer_norm_eps: f64,
    /// Whether the attention-pooling head is present.
    #[serde(default = "yes")]
    pub vision_use_head: bool,
}

fn channels() -> i64 {
    3
}
fn act() -> String {
    "gelu_pytorch_tanh".into()
}
fn eps() -> f64 {
    1e-6
}
fn yes() -> bool {
    true
}

impl SiglipVisionConfig {
    /// Reads `config.json`: a vision config, or a full SigLIP config with `vision_config`.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path).map_err(ModelError::io(path))?;
        let bad = |e: serde_json::Error| ModelError::Weights {
            path: path.to_owned(),
            message: format!("not a SigLIP config: {e}"),
        };
        let value: serde_json::Value = serde_json::from_str(&text).map_err(bad)?;
        let vision = value.get("vision_config").cloned().unwrap_or(value);
        let cfg: Self = serde_json::from_value(vision).map_err(bad)?;
        if cfg.hidden_size % cfg.num_attention_heads.max(1) != 0
            || cfg.patch_size <= 0
            || cfg.image_size < cfg.patch_size
        {
            return Err(ModelError::Config {
                origin: path.display().to_string(),
                field: "hidden_size/patch_size".into(),
                value: format!("{}/{}", cfg.hidden_size, cfg.patch_size),
                reason: "hidden_size must be a multiple of the heads, patch_size positive and at most image_size"
                    .into(),
            });
        }
        Ok(cfg)
    }

    /// Patches per side.
    pub fn grid(&self) -> i64 {
        self.image_size / self.patch_size
    }
}

#[derive(Debug)]
struct Block {
    norm1: nn::LayerNorm,
    q: nn::Linear,
    k: nn::Linear,
    v: nn::Linear,
    out: nn::Linear,
    norm2: nn::LayerNorm,
    fc1: nn::Linear,
    fc2: nn::Linear,
}

#[derive(Debug)]
struct Head {
    probe: Tensor,
    in_proj_weight: Tensor,
    in_proj_bias: Tensor,
    out_proj: nn::Linear,
    norm: nn::LayerNorm,
    fc1: nn::Linear,
    fc2: nn::Linear,
}

/// The SigLIP vision transformer.
#[derive(Debug)]
pub struct SiglipVision {
    /// Its config.
    pub config: SiglipVisionConfig,
    patch: nn::Conv2D,
    position: nn::Embedding,
    layers: Vec<Block>,
    post_norm: nn::LayerNorm,
    head: Option<Head>,
}

impl SiglipVision {
    /// Builds the parameters under `p` (the `vision_model` path) with HF's names.
    pub fn new(p: &nn::Path<'_>, config: SiglipVisionConfig) -> Self {
        let d = config.hidden_size;
        let ln = nn::LayerNormConfig {
            eps: config.layer_norm_eps,
            ..Default::default()
        };
        let emb = p / "embeddings";
        let patch = nn::conv2d(
            &emb / "patch_embedding",
            config.num_channels,
            d,
            config.patch_size,
            nn::ConvConfig {
                stride: config.patch_size,
                ..Default::default()
            },
        );
        let grid = config.grid();
        let position = nn::embedding(&emb / "position_embedding", grid * grid, d, Default::default());
        let lin = |path: nn::Path<'_>, i: i64, o: i64| nn::linear(path, i, o, Default::default());
        let layers = (0..config.num_hidden_layers)
            .map(|i| {
                let l = p / "encoder" / "layers" / i;
                let a = &l / "self_attn";
                Block {
                    norm1: nn::layer_norm(&l / "layer_norm1", vec![d], ln),
                    q: lin(&a / "q_proj", d, d),
                    k: lin(&a / "k_proj", d, d),
                    v: lin(&a / "v_proj", d, d),
                    out: lin(&a / "out_proj", d, d),
                    norm2: nn::layer_norm(&l / "layer_norm2", vec![d], ln),
                    fc1: lin(&l / "mlp" / "fc1", d, config.intermediate_size),
                    fc2: lin(&l / "mlp" / "fc2", config.intermediate_size, d),
                }
            })
            .collect();
        let post_norm = nn::layer_norm(p / "post_layernorm", vec![d], ln);
        let head = config.vision_use_head.then(|| {
            let h = p / "head";
            let att = &h / "attention";
            Head {
                probe: h.var("probe", &[1, 1, d], nn::Init::Randn { mean: 0.0, stdev: 0.02 }),
                in_proj_weight: att.var(
                    "in_proj_weight",
                    &[3 * d, d],
                    nn::Init::Randn { mean: 0.0, stdev: 0.02 },
                ),
                in_proj_bias: att.var("in_proj_bias", &[3 * d], nn::Init::Const(0.0)),
                out_proj: lin(&att / "out_proj", d, d),
                norm: nn::layer_norm(&h / "layernorm", vec![d], ln),
                fc1: lin(&h / "mlp" / "fc1", d, config.intermediate_size),
                fc2: lin(&h / "mlp" / "fc2", config.intermediate_size, d),
            }
        });
        Self {
            config,
            patch,
            position,
            layers,
            post_norm,
            head,
        }
    }

    /// `pixel_values [B, 3, S, S]` (normalized, S = `image_size`) → (`last_hidden_state
    /// [B, N, D]`, `pooler_output [B, D]`; without the head the mean token).
    pub fn forward(&self, pixel_values: &Tensor) -> (Tensor, Tensor) {
        let x = pixel_values.apply(&self.patch).flatten(2, 3).transpose(1, 2);
        let n = x.size()[1];
        let ids = Tensor::arange(n, (tch::Kind::Int64, x.device()));
        let mut x = x + ids.apply(&self.position).unsqueeze(0);
        let heads = self.config.num_attention_heads;
        for l in &self.layers {
            let h = x.apply(&l.norm1);
            x += self_attention(&h, &l.q, &l.k, &l.v, heads, None).apply(&l.out);
            let h = x.apply(&l.norm2).apply(&l.fc1);
            x += activation(&h, &self.config.hidden_act).apply(&l.fc2);
        }
        let x = x.apply(&self.post_norm);
        let pooled = match &self.head {
            Some(head) => self.pool(head, &x),
            None => x.mean_dim(1, false, None),
        };
        (x, pooled)
    }

    /// The attention-pooling head (PyTorch `nn.MultiheadAttention` with a packed projection).
    fn pool(&self, head: &Head, x: &Tensor) -> Tensor {
        let (b, n, d) = x.size3().unwrap_or((1, 1, 1));
        let heads = self.config.num_attention_heads;
        let w = head.in_proj_weight.chunk(3, 0);
        let bias = head.in_proj_bias.chunk(3, 0);
        let probe = head.probe.expand([b, 1, d], false);
        let split = |t: Tensor, len: i64| t.view([b, len, heads, d / heads]).transpose(1, 2);
        let q = split(probe.linear(&w[0], Some(&bias[0])), 1);
        let k = split(x.linear(&w[1], Some(&bias[1])), n);
        let v = split(x.linear(&w[2], Some(&bias[2])), n);
        let a = Tensor::scaled_dot_product_attention(&q, &k, &v, None::<Tensor>, 0.0, false, None, false);
        let a = a.transpose(1, 2).contiguous().view([b, 1, d]).apply(&head.out_proj);
        let h = a.apply(&head.norm).apply(&head.fc1);
        let out = &a + activation(&h, &self.config.hidden_act).apply(&head.fc2);
        out.select(1, 0)
    }
}

impl Module for SiglipVision {
    fn forward(&self, xs: &Tensor) -> Tensor {
        SiglipVision::forward(self, xs).0
    }
}
