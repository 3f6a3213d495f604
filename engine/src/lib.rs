//! # p2pt-engine: all of P2P-T's computation, no GUI
//!
//! P2P-T ("From Pixel to Poses") teaches a robot to use a tool from human demonstrations by
//! learning from the *tool's* 6D pose trajectory. This crate holds everything that computes;
//! the `viewer` crate draws and the `app` crate wires both into the desktop app and the `p2pt`
//! command line.
//!
//! Entry points:
//! - [`pose::Pose`]: SE(3) poses, the paper's row-major `vec(P)` and its SO(3)-projecting decoder.
//! - [`metrics`]: BOP / FoundationPose metrics (ADD, ADD-S, AUC, rotation/translation error),
//!   symmetry-aware through [`symmetry::Symmetry`].
//! - [`robot::RobotModel`]: any URDF as a kinematic tree (FK, Jacobians, mimic joints), with
//!   [`robot::ur`] (the UR10e, closed-form IK) and [`robot::ik`] (damped least squares).
//! - [`collision`]: parry3d collision and distance queries for robots, tools and the table.
//! - [`tool::ToolLibrary`]: the 17 tool categories of the P2P-T corpus, and user meshes.
//! - [`episode`]: episodes as MCAP files (Foxglove schemas): streaming writer, reader,
//!   crash recovery, datasets.
//! - [`demo`]: the scripted pick-and-move that `p2pt demo` runs.
//! - [`perception`]: pixels to poses — segment, mesh, track and QC a demonstration clip.
//! - [`model`]: the frozen encoders (DINOv2, SigLIP, T5, and tiny built-in ones) and the
//!   Stage-1 world model: training, checkpoints, evaluation against baselines.
//! - [`teleop`]: drivers (the simulator; the UR10e's protocol next), the one safety layer every
//!   command passes, keyboard teleop by differential IK, and the recording workflow.
//! - [`outputs`]: run folders and overwrite checks, so every command can be run again.

pub mod assets;
pub mod collision;
pub mod demo;
pub mod device;
pub mod episode;
pub mod mesh;
pub mod metrics;
pub mod model;
pub mod outputs;
pub mod perception;
pub mod pose;
pub mod progress;
pub mod render;
pub mod robot;
pub mod sim;
pub mod symmetry;
pub mod teleop;
pub mod tool;

/// Re-exports of the crates whose types appear in this crate's API, so downstream code uses
/// the same versions.
pub mod external {
    pub use nalgebra;
    pub use parry3d;
    pub use tch;
    pub use urdf_rs;
}

/// The version of this software, recorded in episodes and printed by the CLI.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
