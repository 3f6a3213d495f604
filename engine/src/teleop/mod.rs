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
//! - [`rtde`]: UR's RTDE protocol (version 2); [`ur::UrDriver`]: the real UR10e + 2F-140 over
//!   RTDE, its URScript servo program, the Dashboard server and the Robotiq socket;
//!   [`ursim::Ursim`]: a controller emulator backed by the simulator, speaking the same
//!   protocols, so the real-robot path is tested here.
//! - [`camera`]: cameras behind one trait ([`camera::CameraSource`]): image folders, and
//!   [`v4l2`] devices (UVC webcams, a RealSense D435's colour and depth nodes).
//! - [`input`]: continuous input devices beside the keys ([`input::AnalogInput`]): a 6-DoF
//!   SpaceMouse read from its HID reports, and [`gamepad`] pads through gilrs.
//! - [`session`]: the recording workflow ([`Workflow`]: countdown, fixed or open length, reset,
//!   end early, re-record, auto-numbered files) and [`SimTeleop`], the operator's rig on the
//!   simulator.

pub mod camera;
pub mod control;
pub mod driver;
pub mod gamepad;
pub mod input;
pub mod rtde;
pub mod safety;
pub mod session;
pub mod ur;
pub mod ursim;
pub mod v4l2;

use std::path::PathBuf;

pub use control::{KeyState, TeleopConfig, TeleopController, TeleopInput, TeleopKey, TwistFrame};
pub use driver::{DriverState, JointCommand, RobotDriver, RobotMode, SafetyStatus, SimDriver};
pub use safety::{Limit, SafetyConfig, SafetyLayer, Verdict, Workspace};
pub use session::{
    InputPoll, Phase, SimTeleop, SimTeleopConfig, Transition, Workflow, WorkflowCommand, WorkflowConfig,
};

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
    /// The other side of a connection broke the protocol (a malformed or unexpected packet).
    #[error("{peer}: {message}")]
    Protocol {
        /// Who sent it (e.g. "RTDE 192.168.1.10:30004").
        peer: String,
        /// What was wrong.
        message: String,
    },
    /// A connection is gone or could not be made.
    #[error("disconnected: {0}")]
    Disconnected(String),
}
