//! Teleoperation and demonstration collection: drivers, one safety layer, the operator's
//! controls and the recording workflow.
//!
//! - [`driver`]: the [`RobotDriver`] trait (state at a fixed rate, joint-target streaming,
//!   gripper, stop, faults) and [`SimDriver`], the simulator behind it.
//! - [`safety`]: the [`SafetyLayer`] every command passes, whoever sends it — joint position,
//!   velocity and acceleration limits, a workspace box, self- and table-collision checks,
//!   a 100 ms watchdog, the e-stop, and refusal to move unless the robot reports normal safety.
//! - [`control`]: keys → end-effector twist (base or tool frame) → damped-least-squares
//!   differential IK → joint targets; gripper, speed scaling, home.
//! - [`session`]: the recording workflow ([`Workflow`]: countdown, fixed or open length, reset,
//!   end early, re-record, auto-numbered files) and [`SimTeleop`], the operator's rig on the
//!   simulator.

pub mod control;
pub mod driver;
pub mod safety;
pub mod session;

use std::path::PathBuf;

pub use control::{KeyState, TeleopConfig, TeleopController, TeleopInput, TeleopKey, TwistFrame};
pub use driver::{DriverState, JointCommand, RobotDriver, RobotMode, SafetyStatus, SimDriver};
pub use safety::{Limit, SafetyConfig, SafetyLayer, Verdict, Workspace};
pub use session::{Phase, SimTeleop, SimTeleopConfig, Transition, Workflow, WorkflowCommand, WorkflowConfig};

/// Errors of teleoperation and recording.
#[derive(Debug, thiserror::Error)]
pub enum TeleopError {
    /// A settings file or value is wrong.
    #[error("{origin}: {message}")]
    Config {
        /// The file or what the settings came from.
        origin: String,
        /// What is wrong, naming the field.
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
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// An episode could not be written.
    #[error(transparent)]
    Episode(#[from] crate::episode::EpisodeError),
}
