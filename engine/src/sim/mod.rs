//! The simulator: the six P2P-T tool tasks on a simulated UR10e with its 2F-140, two rendered
//! RGB-D cameras, scripted experts, synthetic human demonstrations and the evaluation harness.
//!
//! - [`world::World`]: the work cell of one episode — 500 Hz joint tracking within the UR10e's
//!   limits, grasp and release, parry contacts, debris, cameras ([`world::SimConfig`]).
//! - [`task`]: the six tasks ([`task::TaskKind`]), their randomized layouts and success tests,
//!   thresholds from `assets/configs/tasks.toml`.
//! - [`expert`]: a scripted expert per task (grasp planning, re-grasp, closed-form IK,
//!   collision-checked trajectories).
//! - [`policy`]: the [`policy::Policy`] trait (observation → action chunk) and the policies
//!   available now; [`eval`]: closed-loop evaluation like the paper's Table I.
//! - [`collect`]: robot demonstrations written as episodes.
//! - [`human`]: synthetic human demonstration clips (a hand holding a tool, no robot), the
//!   Stage-1 corpus with the paper's long-tail category mix; [`hand`]: the hand model.

pub mod collect;
pub mod depth_noise;
pub mod eval;
pub mod expert;
pub mod hand;
pub mod human;
pub mod policy;
pub mod props;
pub mod task;
pub mod world;

use std::path::PathBuf;

pub use task::{TaskInstance, TaskKind, Thresholds};
pub use world::{Action, SimAssets, SimConfig, World};

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A configuration field is wrong.
    #[error("sim config: field '{field}' {message}")]
    Config {
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The thresholds file is wrong.
    #[error("task thresholds {origin}: {message}")]
    Thresholds {
        /// The file (or where the text came from).
        origin: String,
        /// What is wrong.
        message: String,
    },
    /// No such task.
    #[error("no task '{0}' (tasks: hammer, cup, brush, screwdriver, knife, spoon)")]
    UnknownTask(String),
    /// The tool is missing or wrong.
    #[error("tool: {0}")]
    UnknownTool(String),
    /// A prop could not be built.
    #[error("prop '{name}': {message}")]
    Prop {
        /// The prop.
        name: String,
        /// Why.
        message: String,
    },
    /// A policy produced an unusable action.
    #[error("bad action: {0}")]
    BadAction(String),
    /// The expert found no plan.
    #[error("{task} seed {seed}: no plan in phase '{phase}': {message}")]
    Plan {
        /// Task.
        task: TaskKind,
        /// Seed.
        seed: u64,
        /// The phase that failed.
        phase: String,
        /// Why.
        message: String,
    },
    /// A policy failed.
    #[error("policy '{policy}': {message}")]
    Policy {
        /// The policy.
        policy: String,
        /// Why.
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
    /// An output file or folder (run folders, overwrite checks, reports).
    #[error(transparent)]
    Output(#[from] crate::outputs::OutputError),
    /// Robot model error.
    #[error(transparent)]
    Robot(#[from] crate::robot::RobotError),
    /// Collision shapes error.
    #[error(transparent)]
    Collision(#[from] crate::collision::CollisionError),
    /// Tool library error.
    #[error(transparent)]
    Tool(#[from] crate::tool::ToolError),
    /// Rendering error.
    #[error(transparent)]
    Render(#[from] crate::render::RenderError),
    /// A camera view could not be encoded.
    #[error("JPEG encoding: {0}")]
    Image(#[from] image::ImageError),
    /// Episode error.
    #[error(transparent)]
    Episode(#[from] crate::episode::EpisodeError),
    /// The user stopped the work (via [`crate::progress::Progress::cancelled`] or a rollout
    /// observer); files finished before stay.
    #[error("cancelled")]
    Cancelled,
}
