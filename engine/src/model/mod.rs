//! Learned models (libtorch through `tch`): the frozen foundation encoders, the Stage-1
//! object-centric world model, and the training machinery they share.
//!
//! - [`bench`]: inference latency and training throughput on this machine.
//! - [`store`]: strict loading of HuggingFace `safetensors` by parameter name, and checkpoints
//!   (weights + config + normalization + data hash in one safetensors file).
//! - [`dinov2`], [`siglip`], [`t5`]: native implementations of the paper's frozen encoders,
//!   loading the publisher's weights by their own parameter names.
//! - [`encoder`]: the [`encoder::ImageEncoder`] / [`encoder::TextEncoder`] traits, which encoder
//!   a run uses ([`encoder::EncoderSpec`]) and the built-in `tiny` encoders that need no download.
//! - [`features`]: frozen features computed once per frame and cached beside the dataset.
//! - [`world`]: the world model (fusion tokens, autoregressive horizon queries, pose and frame
//!   heads); [`predict`]: running a trained one (`pose_latents`, `predict_poses`); [`data`]: its dataset of tracked clips; [`train`] and [`eval`]: training and
//!   future-pose evaluation against the constant-pose and constant-velocity baselines.
//! - [`diffusion`]: the Stage-2 noise schedule and samplers (DDPM, DPM-Solver++) behind the
//!   [`diffusion::Scheduler`] trait; [`expert`]: the RDT-style action expert with pose tokens.

pub mod bench;
pub mod data;
pub mod diffusion;
pub mod dinov2;
pub mod encoder;
pub mod eval;
pub mod executor;
pub mod expert;
pub mod features;
pub(crate) mod optim;
pub mod policy;
pub mod policy_data;
pub mod predict;
pub mod run_policy;
pub mod siglip;
pub mod store;
pub mod t5;
pub mod train;
pub mod world;

use std::path::PathBuf;

/// Errors of the learned models; each names the file, key, field or value at fault.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// libtorch raised an error.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// A weights or checkpoint file does not match the model (missing, unexpected or wrongly
    /// shaped keys, a corrupt file).
    #[error("{path}: {message}")]
    Weights {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A configuration value is unusable.
    #[error("{origin}: {field} = {value}: {reason}")]
    Config {
        /// Where the configuration came from (a file, a built-in name).
        origin: String,
        /// The field.
        field: String,
        /// Its value.
        value: String,
        /// Why it is refused.
        reason: String,
    },
    /// The data cannot be used (no clips, clips too short, missing channels).
    #[error("{path}: {message}")]
    Data {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Episode error.
    #[error(transparent)]
    Episode(#[from] crate::episode::EpisodeError),
    /// Perception (clip reading) error.
    #[error(transparent)]
    Perception(#[from] crate::perception::PerceptionError),
    /// Output error (run folders, existing files).
    #[error(transparent)]
    Output(#[from] crate::outputs::OutputError),
    /// The user stopped the work.
    #[error("cancelled")]
    Cancelled,
}

impl ModelError {
    /// A [`ModelError::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> ModelError {
        let path = path.into();
        move |source| ModelError::Io { path, source }
    }

    /// Whether the user's input (a file, an argument) is the cause rather than the machine.
    pub fn is_bad_input(&self) -> bool {
        match self {
            Self::Weights { .. } | Self::Config { .. } | Self::Data { .. } => true,
            Self::Io { source, .. } => source.kind() == std::io::ErrorKind::NotFound,
            Self::Episode(e) => !matches!(e, crate::episode::EpisodeError::Io { .. }),
            Self::Perception(e) => e.is_bad_input(),
            _ => false,
        }
    }
}

/// Parses a device name: `cpu`, `cuda` or `cuda:N`. `cuda` without a usable GPU is an error, so a
/// run never silently falls back to the CPU.
pub fn parse_device(name: &str) -> Result<tch::Device, ModelError> {
    let bad = |reason: &str| ModelError::Config {
        origin: "--device".into(),
        field: "device".into(),
        value: name.into(),
        reason: reason.into(),
    };
    match name {
        "cpu" => Ok(tch::Device::Cpu),
        "cuda" | "gpu" => {
            if tch::Cuda::is_available() {
                Ok(tch::Device::Cuda(0))
            } else {
                Err(bad("this libtorch has no usable CUDA device"))
            }
        }
        other => match other.strip_prefix("cuda:").and_then(|n| n.parse::<usize>().ok()) {
            Some(n) if (n as i64) < tch::Cuda::device_count() => Ok(tch::Device::Cuda(n)),
            Some(_) => Err(bad("no such CUDA device")),
            None => Err(bad("expected cpu, cuda or cuda:N")),
        },
    }
}
