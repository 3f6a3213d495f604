//! The frozen encoders behind one pair of traits, and which ones a run uses.
//!
//! An [`ImageEncoder`] turns RGB frames into a fixed number of tokens: the model's pooled
//! output first, then its patch tokens averaged onto a `grid × grid` layout (so the world
//! model's sequence has the same length whatever the encoder's resolution). A [`TextEncoder`]
//! turns instructions into token features and a mask.
//!
//! [`EncoderSpec`] names one: `tiny` (built in, needs no download), or `dinov2:<dir>`,
//! `siglip:<dir>`, `t5:<dir>` where `<dir>` holds the publisher's `config.json` and
//! `model.safetensors` (and `tokenizer.json` for T5) — a path, or a folder name under the weights
//! folder ([`weights_dir`]: `$P2PT_WEIGHTS`, default `~/.cache/p2pt/weights`).
//!
//! The tiny encoders are the DINOv2 and T5 architectures at a small width with seeded random
//! weights (a frozen random-feature encoder) and ByT5's byte tokenization: deterministic, the
//! same on every machine, and exercising the same code the real weights run through.

use std::path::{Path, PathBuf};

use tch::{Device, Kind, Tensor, nn};

use super::ModelError;
use super::dinov2::{Dinov2, Dinov2Config};
use super::siglip::{SiglipVision, SiglipVisionConfig};
use super::store::{LoadOptions, load_strict};
use super::t5::{T5Config, T5Encoder, Tokens, load_tokenizer};

/// One RGB frame, row-major.
#[derive(Debug, Clone, Copy)]
pub struct RgbFrame<'a> {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// `width · height` pixels.
    pub pixels: &'a [[u8; 3]],
}

/// A frozen image encoder.
pub trait ImageEncoder: Send {
    /// Identifies the encoder and its weights (the feature cache's key).
    fn key(&self) -> String;
    /// Feature width.
    fn width(&self) -> i64;
    /// Tokens per frame (1 pooled + grid²).
    fn tokens(&self) -> i64;
    /// Frames → `[B, tokens, width]` float32 on the CPU.
    fn encode(&self, frames: &[RgbFrame<'_>]) -> Result<Tensor, ModelError>;
}

/// A frozen text encoder.
pub trait TextEncoder: Send {
    /// Identifies the encoder and its weights.
    fn key(&self) -> String;
    /// Feature width.
    fn width(&self) -> i64;
    /// Texts → (`[B, L, width]` float32, `[B, L]` int64 mask) on the CPU.
    fn encode(&self, texts: &[&str]) -> Result<(Tensor, Tensor), ModelError>;
}

/// Which encoder: built in, or the publisher's weights in a folder.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum EncoderSpec {
    /// The built-in tiny encoder (image: DINOv2 architecture; text: T5 with byte tokens).
    Tiny,
    /// DINOv2 weights.
    Dinov2(PathBuf),
    /// SigLIP vision-tower weights.
    Siglip(PathBuf),
    /// T5 encoder weights and tokenizer.
    T5(PathBuf),
}

/// Where named weights folders are found: `$P2PT_WEIGHTS`, else `~/.cache/p2pt/weights`.
pub fn weights_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("P2PT_WEIGHTS") {
        return PathBuf::from(dir);
    }
    let home = std::env::var_os("HOME").map(PathBuf::from).unwrap_or_default();
    home.join(".cache/p2pt/weights")
}

impl EncoderSpec {
    /// Parses `tiny`, `dinov2:<dir>`, `siglip:<dir>` or `t5:<dir>`; a `<dir>` that is not an
    /// existing path is looked up under [`weights_dir`].
    pub fn parse(text: &str) -> Result<Self, ModelError> {
        if text == "tiny" {
            return Ok(Self::Tiny);
        }
        let bad = |reason: &str| ModelError::Config {
            origin: "encoder".into(),
            field: "encoder".into(),
            value: text.into(),
            reason: reason.into(),
        };
        let (kind, dir) = text
            .split_once(':')
            .ok_or_else(|| bad("expected tiny, dinov2:<dir>, siglip:<dir> or t5:<dir>"))?;
        let dir = PathBuf::from(dir);
        let dir = if dir.exists() { dir } else { weights_dir().join(dir) };
        match kind {
            "dinov2" => Ok(Self::Dinov2(dir)),
            "siglip" => Ok(Self::Siglip(dir)),
            "t5" => Ok(Self::T5(dir)),
            _ => Err(bad("unknown encoder kind (dinov2, siglip, t5)")),
        }
    }

    /// The spec as [`EncoderSpec::parse`] reads it.
    pub fn label(&self) -> String {
        match self {
            Self::Tiny => "tiny".into(),
            Self::Dinov2(d) => format!("dinov2:{}", d.display()),
            Self::Siglip(d) => format!("siglip:{}", d.display()),
            Self::T5(d) => format!("t5:{}", d.display()),
        }
    }
}

/// A short content hash of a weights file (its length and CRC-32), for cache keys.
pub fn file_fingerprint(path: &Path) -> Result<String, ModelError> {
    use std::io::Read;
    let mut file = std::fs::File::open(path).map_err(ModelError::io(path))?;
    let mut hasher = crc32fast::Hasher::new();
    let mut buffer = vec![0u8; 1 << 20];
    let mut len = 0u64;
    loop {
        let n = file.read(&mut buffer).map_err(ModelError::io(path))?;
        if n == 0 {
            break;
        }
        len += n as u64;
        hasher.update(&buffer[..n]);
    }
    Ok(format!("{len:x}-{:08x}", hasher.finalize()))
}

fn need(dir: &Path, file: &str) -> Result<PathBuf, ModelError> {
    let path = dir.join(file);
    if path.is_file() {
        Ok(path)
    } else {
        Err(ModelError::Weights {
            path,
            message: "not found: download the publisher's weights into this folder (see the README, \"Weights\")"
                .into(),
        })
    }
}

/// Builds the image encoder `spec` names (`grid`: patch tokens averaged to `grid × grid`).
pub fn image_encoder(spec: &EncoderSpec, grid: i64, device: Device) -> Result<Box<dyn ImageEncoder>, ModelError> {
    match spec {
        EncoderSpec::Tiny => Ok(Box::new(VitEncoder::tiny(grid, device)?)),
        EncoderSpec::Dinov2(dir) => {
            let config = Dinov2Config::load(&need(dir, "config.json")?)?;
            let weights = need(dir, "model.safetensors")?;
            let mut vs = nn::VarStore::new(device);
            let model = Dinov2::new(&vs.root(), config);
            load_strict(&mut vs, &weights, &LoadOptions::default())?;
            vs.freeze();
            let side = 224 / model.config.patch_size * model.config.patch_size;
            let key = format!("dinov2-{}", file_fingerprint(&weights)?);
            Ok(Box::new(VitEncoder::dinov2(key, model, side, grid, vs, device)))
        }
        EncoderSpec::Siglip(dir) => {
            let config = SiglipVisionConfig::load(&need(dir, "config.json")?)?;
            let weights = need(dir, "model.safetensors")?;
            let mut vs = nn::VarStore::new(device);
            let model = SiglipVision::new(&(vs.root() / "vision_model"), config);
            let options = LoadOptions {
                ignore_prefixes: &["text_model.", "logit_scale", "logit_bias"],
                ..Default::default()
            };
            load_strict(&mut vs, &weights, &options)?;
            vs.freeze();
            Ok(Box::new(VitEncoder {
                key: format!("siglip-{}", file_fingerprint(&weights)?),
                width: model.config.hidden_size,
                side: model.config.image_size,
                grid,
                mean: [0.5; 3],
                std: [0.5; 3],
                model: Vit::Siglip(Box::new(model)),
                _vs: vs,
                device,
            }))
        }
        EncoderSpec::T5(dir) => Err(ModelError::Config {
            origin: "encoder".into(),
            field: "image encoder".into(),
            value: format!("t5:{}", dir.display()),
            reason: "T5 is a text encoder".into(),
        }),
    }
}

/// Builds the text encoder `spec` names.
pub fn text_encoder(spec: &EncoderSpec, device: Device) -> Result<Box<dyn TextEncoder>, ModelError> {
    match spec {
        EncoderSpec::Tiny => {
            let config = T5Config {
                vocab_size: 259,
                d_model: 64,
                d_kv: 16,
                d_ff: 128,
                num_layers: 2,
                num_heads: 4,
                relative_attention_num_buckets: 32,
                relative_attention_max_distance: 128,
                layer_norm_epsilon: 1e-6,
                feed_forward_proj: "gated-gelu".into(),
            };
            let vs = nn::VarStore::new(device);
            tch::manual_seed(TINY_SEED);
            let model = T5Encoder::new(&vs.root(), config)?;
            Ok(Box::new(T5TextEncoder {
                key: format!("tiny-t5-d64x2-seed{TINY_SEED}"),
                model,
                tokenizer: None,
                origin: PathBuf::from("tiny"),
                _vs: vs,
            }))
        }
        EncoderSpec::T5(dir) => {
            let config = T5Config::load(&need(dir, "config.json")?)?;
            let weights = need(dir, "model.safetensors")?;
            let tokenizer_path = need(dir, "tokenizer.json")?;
            let tokenizer = load_tokenizer(&tokenizer_path)?;
            let mut vs = nn::VarStore::new(device);
            let model = T5Encoder::new(&vs.root(), config)?;
            load_strict(&mut vs, &weights, &t5_load_options())?;
            vs.freeze();
            Ok(Box::new(T5TextEncoder {
                key: format!("t5-{}", file_fingerprint(&weights)?),
                model,
                tokenizer: Some(tokenizer),
                origin: tokenizer_path,
                _vs: vs,
            }))
        }
        other => Err(ModelError::Config {
            origin: "encoder".into(),
            field: "text encoder".into(),
            value: other.label(),
            reason: "not a text encoder (tiny or t5:<dir>)".into(),
        }),
    }
}

/// How T5 weights load: the embedding is `shared.weight`, or the tied
/// `encoder.embed_tokens.weight` when only that one is saved; a full encoder-decoder
/// checkpoint's decoder and LM head are skipped.
pub fn t5_load_options() -> LoadOptions<'static> {
    LoadOptions {
        ignore_prefixes: &["decoder.", "lm_head."],
        tied: &[("shared.weight", "encoder.embed_tokens.weight")],
        ..Default::default()
    }
}

/// Seed of the tiny encoders' weights.
pub const TINY_SEED: i64 = 20_240_617;

#[derive(Debug)]
enum Vit {
    Dinov2(Box<Dinov2>),
    Siglip(Box<SiglipVision>),
}

/// DINOv2 or SigLIP as an [`ImageEncoder`].
#[derive(Debug)]
struct VitEncoder {
    key: String,
    width: i64,
    side: i64,
    grid: i64,
    mean: [f64; 3],
    std: [f64; 3],
    model: Vit,
    _vs: nn::VarStore,
    device: Device,
}

impl VitEncoder {
    fn tiny(grid: i64, device: Device) -> Result<Self, ModelError> {
        let config = Dinov2Config {
            hidden_size: 64,
            num_hidden_layers: 2,
            num_attention_heads: 4,
            mlp_ratio: 2.0,
            patch_size: 14,
            image_size: 112,
            num_channels: 3,
            layer_norm_eps: 1e-6,
            qkv_bias: true,
            hidden_act: "gelu".into(),
            use_swiglu_ffn: false,
        };
        config.validate("tiny")?;
        let vs = nn::VarStore::new(device);
        tch::manual_seed(TINY_SEED);
        let model = Dinov2::new(&vs.root(), config);
        let key = format!("tiny-dinov2-d64x2-seed{TINY_SEED}");
        Ok(Self::dinov2(key, model, 112, grid, vs, device))
    }

    /// A DINOv2 backbone as an encoder of `side × side` frames (ImageNet normalization).
    fn dinov2(key: String, model: Dinov2, side: i64, grid: i64, vs: nn::VarStore, device: Device) -> Self {
        Self {
            key,
            width: model.config.hidden_size,
            side,
            grid,
            mean: [0.485, 0.456, 0.406],
            std: [0.229, 0.224, 0.225],
            model: Vit::Dinov2(Box::new(model)),
            _vs: vs,
            device,
        }
    }

    /// Frames resized (bilinear, whole field of view) to `side × side` and normalized.
    fn pixels(&self, frames: &[RgbFrame<'_>]) -> Result<Tensor, ModelError> {
        let mut batch = Vec::with_capacity(frames.len());
        for f in frames {
            if f.pixels.len() != f.width * f.height || f.width == 0 {
                return Err(ModelError::Data {
                    path: PathBuf::from("frame"),
                    message: format!("{} pixels for a {}×{} image", f.pixels.len(), f.width, f.height),
                });
            }
            let flat: Vec<u8> = f.pixels.iter().flatten().copied().collect();
            let t = Tensor::from_slice(&flat)
                .view([f.height as i64, f.width as i64, 3])
                .permute([2, 0, 1])
                .unsqueeze(0)
                .to_kind(Kind::Float)
                / 255.0;
            batch.push(t.upsample_bilinear2d([self.side, self.side], false, None, None));
        }
        let x = Tensor::cat(&batch, 0);
        let mean = Tensor::from_slice(&self.mean).to_kind(Kind::Float).view([1, 3, 1, 1]);
        let std = Tensor::from_slice(&self.std).to_kind(Kind::Float).view([1, 3, 1, 1]);
        Ok(((x - mean) / std).to_device(self.device))
    }
}

impl ImageEncoder for VitEncoder {
    fn key(&self) -> String {
        format!("{}-{}px-g{}", self.key, self.side, self.grid)
    }

    fn width(&self) -> i64 {
        self.width
    }

    fn tokens(&self) -> i64 {
        1 + self.grid * self.grid
    }

    fn encode(&self, frames: &[RgbFrame<'_>]) -> Result<Tensor, ModelError> {
        let x = self.pixels(frames)?;
        let out = tch::no_grad(|| {
            let (hidden, pooled, patches) = match &self.model {
                Vit::Dinov2(m) => {
                    let (h, p) = m.forward(&x);
                    let n = h.size()[1] - 1;
                    let patches = h.narrow(1, 1, n);
                    (h, p, patches)
                }
                Vit::Siglip(m) => {
                    let (h, p) = m.forward(&x);
                    let patches = h.shallow_clone();
                    (h, p, patches)
                }
            };
            drop(hidden);
            let (b, n, d) = (patches.size()[0], patches.size()[1], patches.size()[2]);
            let side = (n as f64).sqrt().round() as i64;
            let grid = patches
                .transpose(1, 2)
                .reshape([b, d, side, side])
                .adaptive_avg_pool2d([self.grid, self.grid])
                .flatten(2, 3)
                .transpose(1, 2);
            Tensor::cat(&[pooled.unsqueeze(1), grid], 1)
        });
        Ok(out.to_kind(Kind::Float).to_device(Device::Cpu))
    }
}

/// T5 as a [`TextEncoder`].
#[derive(Debug)]
struct T5TextEncoder {
    key: String,
    model: T5Encoder,
    tokenizer: Option<tokenizers::Tokenizer>,
    origin: PathBuf,
    _vs: nn::VarStore,
}

impl TextEncoder for T5TextEncoder {
    fn key(&self) -> String {
        self.key.clone()
    }

    fn width(&self) -> i64 {
        self.model.config.d_model
    }

    fn encode(&self, texts: &[&str]) -> Result<(Tensor, Tensor), ModelError> {
        let tokens = match &self.tokenizer {
            Some(t) => Tokens::with_tokenizer(t, texts, &self.origin)?,
            None => Tokens::bytes(texts, 64),
        };
        let out = tch::no_grad(|| self.model.forward(&tokens));
        Ok((out.to_kind(Kind::Float).to_device(Device::Cpu), tokens.mask))
    }
}
