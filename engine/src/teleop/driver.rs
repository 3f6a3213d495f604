//! The robot behind one trait: state at a fixed rate, joint-target streaming, the gripper, stop
//! and faults. [`SimDriver`] drives the simulator; the real UR10e over RTDE implements the same
//! trait, so teleop, a policy or a script never know which robot they move.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::pose::Pose;
use crate::sim::{Action, SimAssets, World};

use super::TeleopError;

/// The controller's safety status, with the codes of UR's RTDE `safety_status` output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyStatus {
    /// Normal operation (1).
    Normal,
    /// Reduced mode (2).
    Reduced,
    /// Protective stop, e.g. after a collision (3).
    ProtectiveStop,
    /// Recovery mode (4).
    Recovery,
    /// Safeguard stop (5).
    SafeguardStop,
    /// System emergency stop (6).
    SystemEmergencyStop,
    /// Robot emergency stop (7).
    RobotEmergencyStop,
    /// Safety violation (8).
    Violation,
    /// Safety fault (9).
    Fault,
    /// Any other code the controller reported.
    Other(i32),
}

impl SafetyStatus {
    /// From RTDE's `safety_status` code.
    pub fn from_code(code: i32) -> Self {
        match code {
            1 => Self::Normal,
            2 => Self::Reduced,
            3 => Self::ProtectiveStop,
            4 => Self::Recovery,
            5 => Self::SafeguardStop,
            6 => Self::SystemEmergencyStop,
            7 => Self::RobotEmergencyStop,
            8 => Self::Violation,
            9 => Self::Fault,
            other => Self::Other(other),
        }
    }

    /// RTDE's `safety_status` code.
    pub fn code(self) -> i32 {
        match self {
            Self::Normal => 1,
            Self::Reduced => 2,
            Self::ProtectiveStop => 3,
            Self::Recovery => 4,
            Self::SafeguardStop => 5,
            Self::SystemEmergencyStop => 6,
            Self::RobotEmergencyStop => 7,
            Self::Violation => 8,
            Self::Fault => 9,
            Self::Other(code) => code,
        }
    }
}

impl std::fmt::Display for SafetyStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Other(code) => write!(f, "safety status {code}"),
            other => {
                let text = serde_json::to_value(other).ok();
                write!(f, "{}", text.as_ref().and_then(|v| v.as_str()).unwrap_or("unknown"))
            }
        }
    }
}

/// The controller's robot mode, with the codes of UR's RTDE `robot_mode` output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotMode {
    /// No controller (−1) or disconnected (0).
    Disconnected,
    /// Waiting for the safety configuration to be confirmed (1).
    ConfirmSafety,
    /// Booting (2).
    Booting,
    /// Powered off (3).
    PowerOff,
    /// Powered on, brakes engaged (4).
    PowerOn,
    /// Idle, brakes engaged (5).
    Idle,
    /// Backdrive (6).
    Backdrive,
    /// Running: brakes released, ready to move (7).
    Running,
    /// Any other code.
    Other(i32),
}

impl RobotMode {
    /// From RTDE's `robot_mode` code.
    pub fn from_code(code: i32) -> Self {
        match code {
            -1 | 0 => Self::Disconnected,
            1 => Self::ConfirmSafety,
            2 => Self::Booting,
            3 => Self::PowerOff,
            4 => Self::PowerOn,
            5 => Self::Idle,
            6 => Self::Backdrive,
            7 => Self::Running,
            other => Self::Other(other),
        }
    }

    /// RTDE's `robot_mode` code.
    pub fn code(self) -> i32 {
        match self {
            Self::Disconnected => 0,
            Self::ConfirmSafety => 1,
            Self::Booting => 2,
            Self::PowerOff => 3,
            Self::PowerOn => 4,
            Self::Idle => 5,
            Self::Backdrive => 6,
            Self::Running => 7,
            Self::Other(code) => code,
        }
    }
}

/// What a driver reports at each period.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DriverState {
    /// The robot's clock (s since the driver connected).
    pub t: f64,
    /// Arm joint positions (rad).
    pub q: [f64; 6],
    /// Arm joint velocities (rad/s).
    pub qd: [f64; 6],
    /// `base_from_tcp` as the controller computes it.
    pub tcp: Pose,
    /// Gripper opening (m, 0 = closed).
    pub gripper_width: f64,
    /// Whether the gripper reports an object between its fingers.
    pub gripper_object: bool,
    /// Robot mode.
    pub mode: RobotMode,
    /// Safety status.
    pub safety: SafetyStatus,
}

impl DriverState {
    /// Whether the robot may move now: running and in normal safety status.
    pub fn ready(&self) -> bool {
        self.mode == RobotMode::Running && self.safety == SafetyStatus::Normal
    }
}

/// One command: the arm's joint targets for the end of this period and the gripper opening.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointCommand {
    /// Joint targets (rad).
    pub q: [f64; 6],
    /// Gripper opening (m, 0 = closed).
    pub gripper: f64,
}

/// A robot that streams joint targets.
pub trait RobotDriver: Send {
    /// Name for reports (e.g. "sim" or "ur 192.168.1.10").
    fn name(&self) -> String;
    /// The control period (s): how often [`RobotDriver::command`] is expected.
    fn period(&self) -> f64;
    /// The latest state.
    fn state(&mut self) -> Result<DriverState, TeleopError>;
    /// Streams one command. Commands must come from the safety layer
    /// ([`super::SafetyLayer`]); the driver does not check them again.
    fn command(&mut self, command: &JointCommand) -> Result<(), TeleopError>;
    /// Stops the arm where it is (decelerating) and holds it.
    fn stop(&mut self) -> Result<(), TeleopError>;
    /// Faults reported since the last call (disconnects, refused commands …).
    fn take_faults(&mut self) -> Vec<String>;
}

/// The simulator as a robot: each command advances the world by one control period
/// ([`crate::sim::SimConfig::control_hz`]). Safety states can be injected to test what a real
/// controller would report.
pub struct SimDriver {
    world: World,
    safety: SafetyStatus,
    mode: RobotMode,
    faults: Vec<String>,
}

impl std::fmt::Debug for SimDriver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimDriver")
            .field("world", &self.world)
            .field("safety", &self.safety)
            .finish()
    }
}

impl SimDriver {
    /// A driver for `world`, running and in normal safety status.
    pub fn new(world: World) -> Self {
        Self {
            world,
            safety: SafetyStatus::Normal,
            mode: RobotMode::Running,
            faults: Vec::new(),
        }
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The world, mutably (to render its cameras).
    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    /// The shared assets.
    pub fn assets(&self) -> &Arc<SimAssets> {
        self.world.assets()
    }

    /// Replaces the world (a new episode), keeping the safety state.
    pub fn replace_world(&mut self, world: World) -> World {
        std::mem::replace(&mut self.world, world)
    }

    /// Sets the safety status the driver reports (fault injection: a real controller reports
    /// a protective stop after a collision).
    pub fn set_safety(&mut self, safety: SafetyStatus) {
        self.safety = safety;
    }

    /// Sets the robot mode the driver reports.
    pub fn set_mode(&mut self, mode: RobotMode) {
        self.mode = mode;
    }

    fn hold(&mut self) -> Result<(), TeleopError> {
        let state = self.world.state();
        let gripper = self.world.gripper_command();
        self.world.step(&Action {
            joint_targets: state.q,
            gripper,
        })?;
        Ok(())
    }
}

impl RobotDriver for SimDriver {
    fn name(&self) -> String {
        "sim".into()
    }

    fn period(&self) -> f64 {
        self.world.config().control_dt()
    }

    fn state(&mut self) -> Result<DriverState, TeleopError> {
        let s = self.world.state();
        Ok(DriverState {
            t: s.t,
            q: s.q,
            qd: s.qd,
            tcp: s.tcp,
            gripper_width: s.gripper_width,
            gripper_object: s.holding,
            mode: self.mode,
            safety: self.safety,
        })
    }

    fn command(&mut self, command: &JointCommand) -> Result<(), TeleopError> {
        if self.mode != RobotMode::Running || self.safety != SafetyStatus::Normal {
            // A real controller ignores motion commands in these states; so does this one.
            self.faults.push(format!(
                "command refused by the controller: mode {:?}, {}",
                self.mode, self.safety
            ));
            return self.hold();
        }
        self.world.step(&Action {
            joint_targets: command.q,
            gripper: command.gripper,
        })?;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), TeleopError> {
        self.hold()
    }

    fn take_faults(&mut self) -> Vec<String> {
        std::mem::take(&mut self.faults)
    }
}
