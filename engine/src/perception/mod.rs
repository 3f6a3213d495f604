//! Pixels to poses: from a demonstration video to a 6D tool pose per frame, with quality values
//! a reviewer can act on.
//!
//! Three stages, each behind a trait so that a model-backed method can replace the built-in one:
//! - [`segment`]: which pixels belong to the tool ([`segment::Segmenter`]; built in: a depth
//!   background model with the table plane removed and skin-coloured pixels left out);
//! - [`mesh`]: the tool's surface in its tool frame ([`mesh::MeshSource`]; built in: the tool
//!   library's template of the clip's category, or a user mesh file);
//! - [`track`]: the pose per frame ([`track::Tracker`]: registration on the first frame with no
//!   initial guess, then frame-to-frame point-to-plane ICP by render-and-compare with the
//!   engine's renderer, re-registration after a lost track, symmetric tools handled on purpose).
//!
//! [`qc`] turns per-frame quality into an accept / review / reject decision, and [`pipeline`]
//! runs the stages over episodes and writes `/camera/<name>/mask`, `/tool/pose` and `/quality`.
//! [`compare`] tracks a clip from its ground truth and writes what another tracker needs to
//! do the same (the Open3D comparison). [`online`] tracks frame by frame as a policy on the robot
//! needs it (no look-ahead; the robot's own pixels filtered out). [`clip`] reads the frames the stages work on; [`import`] turns BOP scenes and image folders
//! into episodes.

pub mod clip;
pub mod compare;
pub mod fit;
pub mod hypothesis;
pub mod import;
pub mod mesh;
pub mod online;
pub mod pipeline;
pub mod qc;
pub mod rgb;
pub mod segment;
pub mod torchscript;
pub mod track;

use std::path::PathBuf;

/// Errors of the pixels-to-poses stages; each names the file, field or value at fault.
#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    /// The input cannot be used as it is (empty clip, missing channel, sizes that disagree).
    #[error("{path}: {message}")]
    BadInput {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An image could not be decoded.
    #[error("{path}: frame at t = {t:.3} s: {message}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// Time of the frame (s).
        t: f64,
        /// What went wrong.
        message: String,
    },
    /// A tool mesh is unusable.
    #[error("{origin}: {message}")]
    Mesh {
        /// Where the mesh came from (a file or a category).
        origin: String,
        /// What is wrong.
        message: String,
    },
    /// A stage's settings are out of range.
    #[error("pipeline config: {field} = {value}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
        /// Why it is refused.
        reason: &'static str,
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
    /// Rendering error.
    #[error(transparent)]
    Render(#[from] crate::render::RenderError),
    /// Mesh file error.
    #[error(transparent)]
    MeshFile(#[from] crate::mesh::MeshError),
    /// Metrics error.
    #[error(transparent)]
    Metrics(#[from] crate::metrics::MetricsError),
    /// Output error (run folders, existing files).
    #[error(transparent)]
    Output(#[from] crate::outputs::OutputError),
    /// The user stopped the work.
    #[error("cancelled")]
    Cancelled,
}

impl PerceptionError {
    /// Whether the user's input (file, argument) is the cause rather than the machine.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            Self::BadInput { .. } | Self::Decode { .. } | Self::Mesh { .. } | Self::Config { .. } | Self::MeshFile(_)
        ) || matches!(self, Self::Episode(e) if !matches!(e, crate::episode::EpisodeError::Io { .. }))
    }
}
