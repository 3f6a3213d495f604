//! The T5 encoder (HuggingFace `T5EncoderModel`), natively, loading the publisher's
//! `safetensors` by its own parameter names (`shared.weight`,
//! `encoder.block.{i}.layer.0.SelfAttention.q.weight`, …; a full `T5ForConditionalGeneration`
//! checkpoint such as `t5-base` works too, its decoder skipped) and its `config.json`, with the
//! tokenizer read from `tokenizer.json` by HF's `tokenizers` crate.
//!
//! RMS LayerNorm without bias, attention without the 1/√d scale (T5 folds it into the weights),
//! a bucketed relative position bias computed by the first block and shared by all, ReLU
//! (`t5-base`) or gated-GELU (`t5-v1_1`, Flan-T5) feed-forward layers.
//!
//! [`Tokens::bytes`] is ByT5's tokenization (UTF-8 bytes shifted by three, `</s>` appended),
//! which the built-in tiny text encoder uses: it needs no vocabulary file.

use std::path::Path;

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use super::ModelError;
use super::dinov2::activation;

/// `config.json` of a T5 model (the encoder's fields).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct T5Config {
    /// Vocabulary size.
    pub vocab_size: i64,
    /// Token width.
    pub d_model: i64,
    /// Width of one attention head.
    pub d_kv: i64,
    /// Feed-forward width.
    pub d_ff: i64,
    /// Encoder blocks.
    pub num_layers: i64,
    /// Attention heads.
    pub num_heads: i64,
    /// Relative position buckets.
    #[serde(default = "buckets")]
    pub relative_attention_num_buckets: i64,
    /// Longest distance with its own buckets.
    #[serde(default = "max_distance")]
    pub relative_attention_max_distance: i64,
    /// RMS norm epsilon.
    #[serde(default = "eps")]
    pub layer_norm_epsilon: f64,
    /// `relu` or `gated-gelu` (and other `gated-<act>`).
    #[serde(default = "relu")]
    pub feed_forward_proj: String,
}

fn buckets() -> i64 {
    32
}
fn max_distance() -> i64 {
    128
}
fn eps() -> f64 {
    1e-6
}
fn relu() -> String {
    "relu".into()
}

impl T5Config {
    /// Reads and checks `config.json`.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path).map_err(ModelError::io(path))?;
        let cfg: Self = serde_json::from_str(&text).map_err(|e| ModelError::Weights {
            path: path.to_owned(),
            message: format!("not a T5 config: {e}"),
        })?;
        cfg.activation().map_err(|reason| ModelError::Config {
            origin: path.display().to_string(),
            field: "feed_forward_proj".into(),
            value: cfg.feed_forward_proj.clone(),
            reason,
        })?;
        Ok(cfg)
    }

    /// (gated, activation name as HF maps it).
    fn activation(&self) -> Result<(bool, &'static str), String> {
        let (gated, act) = match self.feed_forward_proj.strip_prefix("gated-") {
            Some(act) => (true, act),
            None => (false, self.feed_forward_proj.as_str()),
        };
        // HF maps "gated-gelu" to the tanh approximation ("gelu_new").
        let act = match act {
            "relu" => "relu",
            "gelu" | "gelu_new" => "gelu_new",
            other => return Err(format!("activation '{other}' is not supported (relu, gelu)")),
        };
        Ok((gated, act))
    }
}

#[derive(Debug)]
struct Block {
    norm1: Tensor,
    q: nn::Linear,
    k: nn::Linear,
    v: nn::Linear,
    o: nn::Linear,
    norm2: Tensor,
    wi: Vec<nn::Linear>,
    wo: nn::Linear,
}

/// The T5 encoder stack.
#[derive(Debug)]
pub struct T5Encoder {
    /// Its config.
    pub config: T5Config,
    shared: nn::Embedding,
    relative_bias: nn::Embedding,
    blocks: Vec<Block>,
    final_norm: Tensor,
    gated: bool,
    act: &'static str,
}

/// Token ids and their mask, `[B, L]` each (int64), padded with id 0.
#[derive(Debug)]
pub struct Tokens {
    /// Ids.
    pub ids: Tensor,
    /// 1 for tokens, 0 for padding.
    pub mask: Tensor,
}

impl Tokens {
    /// Pads id lists into a batch.
    pub fn from_ids(lists: &[Vec<i64>]) -> Self {
        let len = lists.iter().map(Vec::len).max().unwrap_or(0).max(1);
        let mut ids = vec![0i64; lists.len() * len];
        let mut mask = vec![0i64; lists.len() * len];
        for (i, list) in lists.iter().enumerate() {
            for (j, &id) in list.iter().enumerate() {
                ids[i * len + j] = id;
                mask[i * len + j] = 1;
            }
        }
        let shape = [lists.len() as i64, len as i64];
        Self {
            ids: Tensor::from_slice(&ids).view(shape),
            mask: Tensor::from_slice(&mask).view(shape),
        }
    }

    /// ByT5 tokenization: each UTF-8 byte `b` is id `b + 3`, then `</s>` (1); at most
    /// `max_len` ids (the last one `</s>`).
    pub fn bytes(texts: &[&str], max_len: usize) -> Self {
        let lists: Vec<Vec<i64>> = texts
            .iter()
            .map(|t| {
                let mut ids: Vec<i64> = t
                    .bytes()
                    .take(max_len.saturating_sub(1))
                    .map(|b| i64::from(b) + 3)
                    .collect();
                ids.push(1);
                ids
            })
            .collect();
        Self::from_ids(&lists)
    }

    /// Tokenizes with a HF `tokenizer.json` (its post-processor adds `</s>`).
    pub fn with_tokenizer(
        tokenizer: &tokenizers::Tokenizer,
        texts: &[&str],
        origin: &Path,
    ) -> Result<Self, ModelError> {
        let mut lists = Vec::with_capacity(texts.len());
        for text in texts {
            let encoding = tokenizer.encode(*text, true).map_err(|e| ModelError::Weights {
                path: origin.to_owned(),
                message: format!("tokenizing {text:?}: {e}"),
            })?;
            lists.push(encoding.get_ids().iter().map(|&i| i64::from(i)).collect());
        }
        Ok(Self::from_ids(&lists))
    }
}

/// Reads a HF `tokenizer.json`.
pub fn load_tokenizer(path: &Path) -> Result<tokenizers::Tokenizer, ModelError> {
    tokenizers::Tokenizer::from_file(path).map_err(|e| ModelError::Weights {
        path: path.to_owned(),
        message: format!("not a tokenizer.json: {e}"),
    })
}

/// T5's bidirectional relative position bucket of `relative = key − query`.
pub fn relative_bucket(relative: i64, num_buckets: i64, max_distance: i64) -> i64 {
    let half = num_buckets / 2;
    let mut bucket = if relative > 0 { half } else { 0 };
    let n = relative.abs();
    let max_exact = half / 2;
    if n < max_exact {
        bucket += n;
    } else {
        let large = max_exact
            + ((n as f32 / max_exact as f32).ln() / (max_distance as f32 / max_exact as f32).ln()
                * (half - max_exact) as f32) as i64;
        bucket += large.min(half - 1);
    }
    bucket
}

impl T5Encoder {
    /// Builds the parameters under `p` with HF's names.
    pub fn new(p: &nn::Path<'_>, config: T5Config) -> Result<Self, ModelError> {
        let (gated, act) = config.activation().map_err(|reason| ModelError::Config {
            origin: "t5".into(),
            field: "feed_forward_proj".into(),
            value: config.feed_forward_proj.clone(),
            reason,
        })?;
        let d = config.d_model;
        let inner = config.num_heads * config.d_kv;
        let no_bias = nn::LinearConfig {
            bias: false,
            ws_init: nn::Init::Randn {
                mean: 0.0,
                stdev: (d as f64).powf(-0.5),
            },
            ..Default::default()
        };
        let lin = |path: nn::Path<'_>, i: i64, o: i64| nn::linear(path, i, o, no_bias);
        let shared = nn::embedding(p / "shared", config.vocab_size, d, Default::default());
        let mut relative_bias = None;
        let blocks = (0..config.num_layers)
            .map(|i| {
                let b = p / "encoder" / "block" / i;
                let l0 = &b / "layer" / 0;
                let att = &l0 / "SelfAttention";
                if i == 0 {
                    relative_bias = Some(nn::embedding(
                        &att / "relative_attention_bias",
                        config.relative_attention_num_buckets,
                        config.num_heads,
                        Default::default(),
                    ));
                }
                let l1 = &b / "layer" / 1;
                let ff = &l1 / "DenseReluDense";
                let wi = if gated {
                    vec![lin(&ff / "wi_0", d, config.d_ff), lin(&ff / "wi_1", d, config.d_ff)]
                } else {
                    vec![lin(&ff / "wi", d, config.d_ff)]
                };
                Block {
                    norm1: (&l0 / "layer_norm").var("weight", &[d], nn::Init::Const(1.0)),
                    q: lin(&att / "q", d, inner),
                    k: lin(&att / "k", d, inner),
                    v: lin(&att / "v", d, inner),
                    o: lin(&att / "o", inner, d),
                    norm2: (&l1 / "layer_norm").var("weight", &[d], nn::Init::Const(1.0)),
                    wi,
                    wo: lin(&ff / "wo", config.d_ff, d),
                }
            })
            .collect();
        let relative_bias = relative_bias.ok_or_else(|| ModelError::Config {
            origin: "t5".into(),
            field: "num_layers".into(),
            value: config.num_layers.to_string(),
            reason: "must be at least 1".into(),
        })?;
        let final_norm = (p / "encoder" / "final_layer_norm").var("weight", &[d], nn::Init::Const(1.0));
        Ok(Self {
            config,
            shared,
            relative_bias,
            blocks,
            final_norm,
            gated,
            act,
        })
    }

    fn rms_norm(&self, x: &Tensor, weight: &Tensor) -> Tensor {
        let variance = x.to_kind(Kind::Float).pow_tensor_scalar(2).mean_dim(-1, true, None);
        x * (variance + self.config.layer_norm_epsilon).rsqrt() * weight
    }

    /// `[1, heads, L, L]` position bias.
    fn position_bias(&self, len: i64, device: tch::Device) -> Tensor {
        let (nb, md) = (
            self.config.relative_attention_num_buckets,
            self.config.relative_attention_max_distance,
        );
        let buckets: Vec<i64> = (0..len)
            .flat_map(|q| (0..len).map(move |k| relative_bucket(k - q, nb, md)))
            .collect();
        let buckets = Tensor::from_slice(&buckets).view([len, len]).to_device(device);
        buckets.apply(&self.relative_bias).permute([2, 0, 1]).unsqueeze(0)
    }

    /// `tokens` → `last_hidden_state [B, L, D]` (padding masked out of attention).
    pub fn forward(&self, tokens: &Tokens) -> Tensor {
        let ids = &tokens.ids;
        let (b, len) = ids.size2().unwrap_or((1, 1));
        let device = self.final_norm.device();
        let ids = ids.to_device(device);
        let mut x = ids.apply(&self.shared);
        let (heads, dk) = (self.config.num_heads, self.config.d_kv);
        let keep = tokens.mask.to_device(device).to_kind(Kind::Float).view([b, 1, 1, len]);
        let bias = self.position_bias(len, device) + (1.0 - keep) * f64::from(f32::MIN);
        for block in &self.blocks {
            let h = self.rms_norm(&x, &block.norm1);
            let split = |t: Tensor| t.view([b, len, heads, dk]).transpose(1, 2);
            let (q, k, v) = (
                split(h.apply(&block.q)),
                split(h.apply(&block.k)),
                split(h.apply(&block.v)),
            );
            let scores = q.matmul(&k.transpose(-1, -2)) + &bias;
            let weights = scores.to_kind(Kind::Float).softmax(-1, Kind::Float).to_kind(q.kind());
            let a = weights
                .matmul(&v)
                .transpose(1, 2)
                .contiguous()
                .view([b, len, heads * dk]);
            x += a.apply(&block.o);
            let h = self.rms_norm(&x, &block.norm2);
            let f = if self.gated {
                activation(&h.apply(&block.wi[0]), self.act) * h.apply(&block.wi[1])
            } else {
                activation(&h.apply(&block.wi[0]), self.act)
            };
            x += f.apply(&block.wo);
        }
        self.rms_norm(&x, &self.final_norm)
    }
}

impl Module for T5Encoder {
    fn forward(&self, ids: &Tensor) -> Tensor {
        let mask = ids.ones_like();
        T5Encoder::forward(
            self,
            &Tokens {
                ids: ids.shallow_clone(),
                mask,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_match_t5() {
        // Values of HF's _relative_position_bucket(bidirectional=True, 32, 128).
        let cases = [
            (0, 0),
            (1, 17),
            (-1, 1),
            (7, 23),
            (-7, 7),
            (8, 24),
            (-8, 8),
            (20, 26),
            (-200, 15),
            (200, 31),
        ];
        for (relative, expected) in cases {
            assert_eq!(relative_bucket(relative, 32, 128), expected, "relative {relative}");
        }
    }

    #[test]
    fn byte_tokens_are_byt5() {
        let t = Tokens::bytes(&["ab", "a"], 16);
        assert_eq!(t.ids.size(), [2, 3]);
        let ids: Vec<i64> = t.ids.view([-1]).try_into().unwrap();
        assert_eq!(ids, [100, 101, 1, 100, 1, 0]);
        let mask: Vec<i64> = t.mask.view([-1]).try_into().unwrap();
        assert_eq!(mask, [1, 1, 1, 1, 1, 0]);
    }
}
