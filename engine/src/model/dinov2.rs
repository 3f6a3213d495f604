//! DINOv2 ViT (HuggingFace `Dinov2Model`), natively, loading the publisher's `safetensors` by its
//! own parameter names (`embeddings.patch_embeddings.projection.weight`,
//! `encoder.layer.{i}.attention.attention.query.weight`, …) and its `config.json`.
//!
//! Patch embedding (a convolution with stride = kernel = patch), a class token, learned
//! position embeddings resized bicubically to the patch grid when the image is not the
//! pretraining size (as HF does: to the target size, no anti-aliasing, the class position kept),
//! pre-norm blocks with layer scale, a final LayerNorm. The pooled output is the normed class
//! token.

use std::path::Path;

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use super::ModelError;

/// `config.json` of a DINOv2 model (the fields the encoder needs; others are ignored).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dinov2Config {
    /// Token width.
    pub hidden_size: i64,
    /// Transformer blocks.
    pub num_hidden_layers: i64,
    /// Attention heads.
    pub num_attention_heads: i64,
    /// MLP width over token width.
    #[serde(default = "default_mlp_ratio")]
    pub mlp_ratio: f64,
    /// Patch side (px).
    pub patch_size: i64,
    /// Pretraining image side (px); position embeddings are for `(image_size / patch_size)²` patches.
    pub image_size: i64,
    /// Input channels.
    #[serde(default = "default_channels")]
    pub num_channels: i64,
    /// LayerNorm epsilon.
    #[serde(default = "default_eps")]
    pub layer_norm_eps: f64,
    /// Whether query, key and value have biases.
    #[serde(default = "default_true")]
    pub qkv_bias: bool,
    /// MLP activation (`gelu`).
    #[serde(default = "default_act")]
    pub hidden_act: String,
    /// SwiGLU MLP (the giant model); not supported.
    #[serde(default)]
    pub use_swiglu_ffn: bool,
}

fn default_mlp_ratio() -> f64 {
    4.0
}
fn default_channels() -> i64 {
    3
}
fn default_eps() -> f64 {
    1e-6
}
fn default_true() -> bool {
    true
}
fn default_act() -> String {
    "gelu".into()
}

impl Dinov2Config {
    /// Reads and checks `config.json`.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path).map_err(ModelError::io(path))?;
        let cfg: Self = serde_json::from_str(&text).map_err(|e| ModelError::Weights {
            path: path.to_owned(),
            message: format!("not a DINOv2 config: {e}"),
        })?;
        cfg.validate(&path.display().to_string())?;
        Ok(cfg)
    }

    /// Checks the fields; the error names the one at fault.
    pub fn validate(&self, origin: &str) -> Result<(), ModelError> {
        let bad = |field: &str, value: String, reason: &str| ModelError::Config {
            origin: origin.into(),
            field: field.into(),
            value,
            reason: reason.into(),
        };
        if self.hidden_size <= 0 || self.num_attention_heads <= 0 || self.hidden_size % self.num_attention_heads != 0 {
            return Err(bad(
                "hidden_size",
                self.hidden_size.to_string(),
                "must be a positive multiple of num_attention_heads",
            ));
        }
        if self.patch_size <= 0 || self.image_size < self.patch_size {
            return Err(bad(
                "patch_size",
                self.patch_size.to_string(),
                "must be positive and at most image_size",
            ));
        }
        if self.use_swiglu_ffn {
            return Err(bad(
                "use_swiglu_ffn",
                "true".into(),
                "the SwiGLU MLP (ViT-g) is not supported",
            ));
        }
        if !matches!(self.hidden_act.as_str(), "gelu" | "gelu_new" | "gelu_pytorch_tanh") {
            return Err(bad("hidden_act", self.hidden_act.clone(), "expected gelu"));
        }
        Ok(())
    }

    /// Patches per side at the pretraining size.
    pub fn grid(&self) -> i64 {
        self.image_size / self.patch_size
    }
}

/// Multi-head self-attention over `[B, N, D]` with separate query/key/value projections.
pub(crate) fn self_attention(
    x: &Tensor,
    q: &nn::Linear,
    k: &nn::Linear,
    v: &nn::Linear,
    heads: i64,
    mask: Option<&Tensor>,
) -> Tensor {
    let (b, n, d) = x.size3().unwrap_or((1, 1, 1));
    let split = |t: Tensor| t.view([b, n, heads, d / heads]).transpose(1, 2);
    let (q, k, v) = (split(x.apply(q)), split(x.apply(k)), split(x.apply(v)));
    let out = Tensor::scaled_dot_product_attention(&q, &k, &v, mask, 0.0, false, None, false);
    out.transpose(1, 2).contiguous().view([b, n, d])
}

/// Applies an activation named as in HF configs.
pub(crate) fn activation(x: &Tensor, name: &str) -> Tensor {
    match name {
        "gelu_new" | "gelu_pytorch_tanh" | "gelu_fast" => x.gelu("tanh"),
        "relu" => x.relu(),
        _ => x.gelu("none"),
    }
}

#[derive(Debug)]
struct Block {
    norm1: nn::LayerNorm,
    query: nn::Linear,
    key: nn::Linear,
    value: nn::Linear,
    dense: nn::Linear,
    scale1: Tensor,
    norm2: nn::LayerNorm,
    fc1: nn::Linear,
    fc2: nn::Linear,
    scale2: Tensor,
}

/// The DINOv2 backbone.
#[derive(Debug)]
pub struct Dinov2 {
    /// Its config.
    pub config: Dinov2Config,
    patch: nn::Conv2D,
    cls_token: Tensor,
    position: Tensor,
    layers: Vec<Block>,
    norm: nn::LayerNorm,
}

impl Dinov2 {
    /// Builds the parameters under `p` with HF's names (initialised: seeded normal weights,
    /// unit layer scale; [`super::store::load_strict`] then copies real weights in).
    pub fn new(p: &nn::Path<'_>, config: Dinov2Config) -> Self {
        let d = config.hidden_size;
        let ln = nn::LayerNormConfig {
            eps: config.layer_norm_eps,
            ..Default::default()
        };
        let init = nn::Init::Randn { mean: 0.0, stdev: 0.02 };
        let emb = p / "embeddings";
        let patch = nn::conv2d(
            &emb / "patch_embeddings" / "projection",
            config.num_channels,
            d,
            config.patch_size,
            nn::ConvConfig {
                stride: config.patch_size,
                ..Default::default()
            },
        );
        let cls_token = emb.var("cls_token", &[1, 1, d], init);
        let _mask_token = emb.var("mask_token", &[1, d], nn::Init::Const(0.0));
        let grid = config.grid();
        let position = emb.var("position_embeddings", &[1, grid * grid + 1, d], init);
        let hidden = (d as f64 * config.mlp_ratio) as i64;
        let lin = |path: nn::Path<'_>, i: i64, o: i64, bias: bool| {
            nn::linear(
                path,
                i,
                o,
                nn::LinearConfig {
                    bias,
                    ..Default::default()
                },
            )
        };
        let layers = (0..config.num_hidden_layers)
            .map(|i| {
                let l = p / "encoder" / "layer" / i;
                let att = &l / "attention";
                Block {
                    norm1: nn::layer_norm(&l / "norm1", vec![d], ln),
                    query: lin(&att / "attention" / "query", d, d, config.qkv_bias),
                    key: lin(&att / "attention" / "key", d, d, config.qkv_bias),
                    value: lin(&att / "attention" / "value", d, d, config.qkv_bias),
                    dense: lin(&att / "output" / "dense", d, d, true),
                    scale1: (&l / "layer_scale1").var("lambda1", &[d], nn::Init::Const(1.0)),
                    norm2: nn::layer_norm(&l / "norm2", vec![d], ln),
                    fc1: lin(&l / "mlp" / "fc1", d, hidden, true),
                    fc2: lin(&l / "mlp" / "fc2", hidden, d, true),
                    scale2: (&l / "layer_scale2").var("lambda1", &[d], nn::Init::Const(1.0)),
                }
            })
            .collect();
        let norm = nn::layer_norm(p / "layernorm", vec![d], ln);
        Self {
            config,
            patch,
            cls_token,
            position,
            layers,
            norm,
        }
    }

    /// Position embeddings for a `gh × gw` patch grid (interpolated as HF does when it differs
    /// from the pretraining grid).
    fn positions(&self, gh: i64, gw: i64) -> Tensor {
        let grid = self.config.grid();
        if gh == grid && gw == grid {
            return self.position.shallow_clone();
        }
        let d = self.config.hidden_size;
        let cls = self.position.narrow(1, 0, 1);
        let patches = self
            .position
            .narrow(1, 1, grid * grid)
            .reshape([1, grid, grid, d])
            .permute([0, 3, 1, 2])
            .to_kind(Kind::Float);
        let resized = patches.upsample_bicubic2d([gh, gw], false, None, None);
        let resized = resized.permute([0, 2, 3, 1]).reshape([1, gh * gw, d]);
        Tensor::cat(&[cls, resized.to_kind(self.position.kind())], 1)
    }

    /// `pixel_values [B, 3, H, W]` (normalized) → (`last_hidden_state [B, 1 + N, D]`,
    /// `pooler_output [B, D]`). H and W must be multiples of the patch size.
    pub fn forward(&self, pixel_values: &Tensor) -> (Tensor, Tensor) {
        let b = pixel_values.size()[0];
        let x = pixel_values.apply(&self.patch); // [B, D, gh, gw]
        let (gh, gw) = (x.size()[2], x.size()[3]);
        let x = x.flatten(2, 3).transpose(1, 2);
        let cls = self.cls_token.expand([b, 1, self.config.hidden_size], false);
        let mut x = Tensor::cat(&[cls, x], 1) + self.positions(gh, gw);
        let heads = self.config.num_attention_heads;
        for l in &self.layers {
            let h = x.apply(&l.norm1);
            let a = self_attention(&h, &l.query, &l.key, &l.value, heads, None).apply(&l.dense);
            x += a * &l.scale1;
            let h = x.apply(&l.norm2).apply(&l.fc1);
            let h = activation(&h, &self.config.hidden_act).apply(&l.fc2);
            x += h * &l.scale2;
        }
        let x = x.apply(&self.norm);
        let pooled = x.select(1, 0);
        (x, pooled)
    }
}

impl Module for Dinov2 {
    fn forward(&self, xs: &Tensor) -> Tensor {
        Dinov2::forward(self, xs).0
    }
}
