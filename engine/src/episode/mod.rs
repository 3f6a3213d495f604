//! Episodes on disk: one MCAP file per episode, with Foxglove schemas so it opens in Foxglove
//! as it is. One format, one [`writer::EpisodeWriter`], one [`reader::EpisodeReader`].
//!
//! Human demo clips (video + tracked tool poses), robot demonstrations (cameras, joints,
//! gripper, actions) and policy rollouts (plus predicted pose trajectories and action chunks)
//! are all episodes; [`Record`] lists what an episode can hold, and `docs/episode-format.md`
//! documents the channels (topic, schema, encoding, frame ids, units).
//!
//! Times are seconds from the episode start; on disk, MCAP log times are
//! `start_unix_ns + t · 10⁹` so Foxglove shows wall-clock time.

pub mod dataset;
mod messages;
pub mod reader;
pub mod recover;
pub mod writer;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::pose::Pose;
use crate::tool::ToolCategory;

pub use reader::EpisodeReader;
pub use writer::{EpisodeWriter, WriterOptions, WriterStats};

/// Where an episode came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// A human demonstration clip (video + tool poses).
    Human,
    /// A robot demonstration (teleoperated or scripted).
    Robot,
    /// A policy rollout.
    Rollout,
}

/// Human verification of an episode (the paper keeps 73% of its clips).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Verification {
    /// Not reviewed yet.
    #[default]
    NeedsReview,
    /// Kept for training.
    Accepted,
    /// Discarded.
    Rejected,
}

/// Episode metadata, stored as the MCAP metadata record `p2pt.episode`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// Task name (e.g. `hammer`, `pour`).
    pub task: String,
    /// Tool category.
    pub tool: ToolCategory,
    /// Language instruction.
    pub instruction: String,
    /// Where it came from.
    pub source: Source,
    /// Random seed that produced it (simulation), if any.
    pub seed: Option<u64>,
    /// Nominal frame rate (Hz).
    pub fps: f64,
    /// Verification status at recording time (later changes live in the dataset sidecar).
    pub verification: Verification,
    /// Verification note.
    pub note: String,
    /// Software version that wrote it.
    pub software_version: String,
    /// Wall-clock start (ns since the Unix epoch).
    pub start_unix_ns: u64,
}

impl EpisodeMeta {
    /// Metadata for a new episode starting now.
    pub fn new(
        task: impl Into<String>,
        tool: ToolCategory,
        instruction: impl Into<String>,
        source: Source,
        fps: f64,
    ) -> Self {
        let start_unix_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        Self {
            task: task.into(),
            tool,
            instruction: instruction.into(),
            source,
            seed: None,
            fps,
            verification: Verification::NeedsReview,
            note: String::new(),
            software_version: crate::VERSION.to_owned(),
            start_unix_ns,
        }
    }
}

/// Image encodings of [`Record::Image`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageFormat {
    /// JPEG.
    Jpeg,
    /// PNG.
    Png,
}

impl ImageFormat {
    /// The Foxglove `format` string.
    pub fn as_str(self) -> &'static str {
        match self {
            ImageFormat::Jpeg => "jpeg",
            ImageFormat::Png => "png",
        }
    }
}

/// Pinhole intrinsics of a camera (pixels), with optional plumb-bob distortion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
    /// Distortion coefficients `[k1 k2 p1 p2 k3]` (empty for none).
    pub distortion: Vec<f64>,
}

impl Intrinsics {
    /// RealSense D435 colour intrinsics at 640×480 (fx ≈ fy ≈ 615), scaled to `width × height`.
    pub fn d435(width: u32, height: u32) -> Self {
        let sx = width as f64 / 640.0;
        let sy = height as f64 / 480.0;
        Self {
            width,
            height,
            fx: 615.0 * sx,
            fy: 615.0 * sy,
            cx: 320.0 * sx,
            cy: 240.0 * sy,
            distortion: Vec::new(),
        }
    }
}

/// One thing recorded at time `t` (s from the episode start). Camera-bound records carry the
/// camera name; topics derive from it (see [`Record::topic`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// A compressed colour image (`/camera/<name>/image`, `foxglove.CompressedImage`).
    Image {
        /// Time (s).
        t: f64,
        /// Camera name.
        camera: String,
        /// Encoding.
        format: ImageFormat,
        /// Encoded bytes.
        data: Vec<u8>,
    },
    /// A depth image in millimetres (`/camera/<name>/depth`, `foxglove.RawImage`, `16UC1`).
    Depth {
        /// Time (s).
        t: f64,
        /// Camera name.
        camera: String,
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
        /// Row-major depth (mm; 0 = no reading).
        millimetres: Vec<u16>,
    },
    /// Camera intrinsics (`/camera/<name>/calibration`, `foxglove.CameraCalibration`).
    Calibration {
        /// Time (s).
        t: f64,
        /// Camera name.
        camera: String,
        /// Intrinsics.
        intrinsics: Intrinsics,
    },
    /// A frame transform (`/tf`, `foxglove.FrameTransform`): `parent_from_child`.
    Transform {
        /// Time (s).
        t: f64,
        /// Parent frame id.
        parent: String,
        /// Child frame id.
        child: String,
        /// The transform.
        parent_from_child: Pose,
    },
    /// The tool pose (`/tool/pose`, or `/tool/pose_ground_truth` when `ground_truth`;
    /// `foxglove.PoseInFrame`): `frame_from_tool`.
    ToolPose {
        /// Time (s).
        t: f64,
        /// Frame the pose is expressed in.
        frame: String,
        /// The pose.
        frame_from_tool: Pose,
        /// True for the simulator's ground truth, which pipelines must never read.
        ground_truth: bool,
    },
    /// Robot joint state (`/robot/joint_state`, JSON): positions (rad) and velocities (rad/s).
    JointState {
        /// Time (s).
        t: f64,
        /// Joint positions.
        positions: Vec<f64>,
        /// Joint velocities.
        velocities: Vec<f64>,
    },
    /// Gripper state (`/robot/gripper`, JSON): opening (m) and driven-joint angle (rad).
    Gripper {
        /// Time (s).
        t: f64,
        /// Opening between the pads (m).
        width: f64,
        /// Driven joint angle (rad).
        angle: f64,
    },
    /// The action applied this step (`/action`, JSON): next joint targets and gripper command.
    Action {
        /// Time (s).
        t: f64,
        /// Joint targets (rad).
        joint_targets: Vec<f64>,
        /// Gripper opening command (m).
        gripper: f64,
    },
    /// A whole predicted action chunk (`/action/chunk`, JSON), `dt` apart from `t`.
    ActionChunk {
        /// Time (s).
        t: f64,
        /// Spacing of the chunk's steps (s).
        dt: f64,
        /// Each step: joint targets then gripper command.
        actions: Vec<Vec<f64>>,
    },
    /// Predicted future tool poses (`/tool/predicted`, `foxglove.PosesInFrame`).
    PredictedPoses {
        /// Time (s).
        t: f64,
        /// Frame the poses are expressed in.
        frame: String,
        /// `frame_from_tool` at `t + k·dt`.
        poses: Vec<Pose>,
    },
    /// A segmentation mask of the tool (`/camera/<name>/mask`, `foxglove.CompressedImage`, PNG).
    Mask {
        /// Time (s).
        t: f64,
        /// Camera name.
        camera: String,
        /// PNG bytes (8-bit, 0 = background).
        png: Vec<u8>,
    },
    /// Tracking-quality values for the frame (`/quality`, JSON), e.g. mask IoU, depth residual.
    Quality {
        /// Time (s).
        t: f64,
        /// Named values.
        values: Vec<(String, f64)>,
    },
}

impl Record {
    /// Time from the episode start (s).
    pub fn time(&self) -> f64 {
        match self {
            Record::Image { t, .. }
            | Record::Depth { t, .. }
            | Record::Calibration { t, .. }
            | Record::Transform { t, .. }
            | Record::ToolPose { t, .. }
            | Record::JointState { t, .. }
            | Record::Gripper { t, .. }
            | Record::Action { t, .. }
            | Record::ActionChunk { t, .. }
            | Record::PredictedPoses { t, .. }
            | Record::Mask { t, .. }
            | Record::Quality { t, .. } => *t,
        }
    }

    /// The MCAP topic this record goes to.
    pub fn topic(&self) -> String {
        match self {
            Record::Image { camera, .. } => format!("/camera/{camera}/image"),
            Record::Depth { camera, .. } => format!("/camera/{camera}/depth"),
            Record::Calibration { camera, .. } => format!("/camera/{camera}/calibration"),
            Record::Mask { camera, .. } => format!("/camera/{camera}/mask"),
            Record::Transform { .. } => topics::TF.into(),
            Record::ToolPose {
                ground_truth: false, ..
            } => topics::TOOL_POSE.into(),
            Record::ToolPose { ground_truth: true, .. } => topics::TOOL_POSE_GROUND_TRUTH.into(),
            Record::JointState { .. } => topics::JOINT_STATE.into(),
            Record::Gripper { .. } => topics::GRIPPER.into(),
            Record::Action { .. } => topics::ACTION.into(),
            Record::ActionChunk { .. } => topics::ACTION_CHUNK.into(),
            Record::PredictedPoses { .. } => topics::PREDICTED_POSES.into(),
            Record::Quality { .. } => topics::QUALITY.into(),
        }
    }
}

/// Fixed topic names (camera topics are `/camera/<name>/{image,depth,calibration,mask}`).
pub mod topics {
    /// Frame transforms.
    pub const TF: &str = "/tf";
    /// Tracked / recorded tool pose.
    pub const TOOL_POSE: &str = "/tool/pose";
    /// Simulator ground truth of the tool pose, kept apart so pipelines never read it.
    pub const TOOL_POSE_GROUND_TRUTH: &str = "/tool/pose_ground_truth";
    /// Robot joint state.
    pub const JOINT_STATE: &str = "/robot/joint_state";
    /// Gripper state.
    pub const GRIPPER: &str = "/robot/gripper";
    /// Per-step action.
    pub const ACTION: &str = "/action";
    /// Whole predicted action chunks.
    pub const ACTION_CHUNK: &str = "/action/chunk";
    /// Predicted future tool poses.
    pub const PREDICTED_POSES: &str = "/tool/predicted";
    /// Tracking quality per frame.
    pub const QUALITY: &str = "/quality";
}

/// Errors reading or writing episodes; each names the file and, where known, the byte offset
/// or channel.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is empty.
    #[error("{path}: the file is empty (0 bytes), not an MCAP episode")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The file does not start with the MCAP magic.
    #[error("{path}: not an MCAP file (bad magic at byte 0)")]
    BadMagic {
        /// The file.
        path: PathBuf,
    },
    /// The MCAP structure is broken (truncated, corrupt).
    #[error("{path}: corrupt or truncated MCAP{}: {message}", offset.map(|o| format!(" near byte {o}")).unwrap_or_default())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Byte offset, when known.
        offset: Option<u64>,
        /// What the MCAP reader said.
        message: String,
    },
    /// A channel's schema is not what its topic requires.
    #[error("{path}: channel '{topic}' has schema '{got}', expected '{expected}'")]
    WrongSchema {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Schema required.
        expected: String,
        /// Schema found.
        got: String,
    },
    /// A message could not be decoded.
    #[error("{path}: message on '{topic}' at log time {log_time} ns cannot be decoded: {message}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Its log time (ns).
        log_time: u64,
        /// Why.
        message: String,
    },
    /// The episode metadata record is missing or invalid.
    #[error("{path}: episode metadata: {message}")]
    Metadata {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The writer's background thread stopped (its error follows).
    #[error("episode writer for {path} failed: {message}")]
    Writer {
        /// The file.
        path: PathBuf,
        /// What happened.
        message: String,
    },
    /// A record could not be queued: the writer is behind (back-pressure).
    #[error("episode writer for {path} is behind: queue of {capacity} full")]
    Backpressure {
        /// The file.
        path: PathBuf,
        /// Queue capacity.
        capacity: usize,
    },
}
