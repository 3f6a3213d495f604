//! From an operator's input to joint targets: keys (or a gamepad's axes) give an end-effector
//! twist in the base or the tool frame; damped-least-squares differential IK turns it into a
//! joint step; the gripper opens and closes; a home key drives back to the home pose. What
//! comes out is a request for the [`super::SafetyLayer`], never a command straight to a robot.

use serde::{Deserialize, Serialize};

use crate::robot::ur::UrIk;

use super::driver::JointCommand;

/// The frame a twist is given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TwistFrame {
    /// The robot's base frame (x forward, z up).
    #[default]
    Base,
    /// The TCP frame (z along the gripper's approach).
    Tool,
}

/// One period's operator input.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct TeleopInput {
    /// Twist `[vx, vy, vz, wx, wy, wz]`, each in −1..1 of the maximum speeds.
    pub twist: [f64; 6],
    /// The frame of the twist.
    pub frame: TwistFrame,
    /// Drive towards the home pose instead (joint space).
    pub home: bool,
}

/// Settings of the teleop controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeleopConfig {
    /// TCP speed at full input (m/s).
    pub linear_speed: f64,
    /// TCP turn rate at full input (rad/s).
    pub angular_speed: f64,
    /// Speed scaling (0–1], changed by the operator.
    pub speed_scale: f64,
    /// Damping of the differential IK (m); larger is steadier near singularities.
    pub damping: f64,
    /// The home pose (rad).
    pub home: [f64; 6],
    /// Joint speed towards home at full scale (rad/s).
    pub home_speed: f64,
}

impl Default for TeleopConfig {
    fn default() -> Self {
        Self {
            linear_speed: 0.25,
            angular_speed: 0.8,
            speed_scale: 0.5,
            damping: 0.03,
            home: crate::sim::expert::HOME,
            home_speed: 0.8,
        }
    }
}

/// Twist → differential IK → joint targets, plus the gripper.
#[derive(Debug, Clone)]
pub struct TeleopController {
    ik: UrIk,
    /// Settings (the speed scale changes while driving).
    pub config: TeleopConfig,
    gripper: f64,
    stroke: f64,
}

impl TeleopController {
    /// A controller for the arm of `ik` with a gripper of `stroke` metres, starting open.
    pub fn new(ik: UrIk, stroke: f64, config: TeleopConfig) -> Self {
        Self {
            ik,
            config,
            gripper: stroke,
            stroke,
        }
    }

    /// The gripper opening it asks for (m).
    pub fn gripper(&self) -> f64 {
        self.gripper
    }

    /// Opens (`true`) or closes the gripper.
    pub fn set_gripper_open(&mut self, open: bool) {
        self.gripper = if open { self.stroke } else { 0.0 };
    }

    /// Sets the opening it asks for (m), e.g. back to what the safety layer kept.
    pub fn set_gripper_width(&mut self, width: f64) {
        self.gripper = width.clamp(0.0, self.stroke);
    }

    /// Toggles the gripper between open and closed.
    pub fn toggle_gripper(&mut self) {
        self.set_gripper_open(self.gripper < 0.5 * self.stroke);
    }

    /// Multiplies the speed scale by `factor`, kept within 0.05–1.
    pub fn scale_speed(&mut self, factor: f64) {
        self.config.speed_scale = (self.config.speed_scale * factor).clamp(0.05, 1.0);
    }

    /// The TCP twist `[v; ω]` in the base frame that `input` asks for at `q` (m/s, rad/s).
    pub fn base_twist(&self, q: &[f64; 6], input: &TeleopInput) -> [f64; 6] {
        let s = self.config.speed_scale;
        let clip = |v: f64| if v.is_finite() { v.clamp(-1.0, 1.0) } else { 0.0 };
        let mut v = nalgebra::Vector3::new(clip(input.twist[0]), clip(input.twist[1]), clip(input.twist[2]))
            * (self.config.linear_speed * s);
        let mut w = nalgebra::Vector3::new(clip(input.twist[3]), clip(input.twist[4]), clip(input.twist[5]))
            * (self.config.angular_speed * s);
        if input.frame == TwistFrame::Tool {
            let tcp = self.ik.forward_kinematics(q);
            v = tcp.transform_vector(&v);
            w = tcp.transform_vector(&w);
        }
        [v.x, v.y, v.z, w.x, w.y, w.z]
    }

    /// The request for one period of `dt` seconds from the arm's commanded position `q`.
    pub fn request(&self, q: &[f64; 6], input: &TeleopInput, dt: f64) -> JointCommand {
        if input.home {
            let step = self.config.home_speed * self.config.speed_scale * dt;
            let target = std::array::from_fn(|i| {
                let d = self.config.home[i] - q[i];
                q[i] + d.clamp(-step, step)
            });
            return JointCommand {
                q: target,
                gripper: self.gripper,
            };
        }
        let twist = self.base_twist(q, input);
        let dq = self.joint_step(q, &twist, dt);
        JointCommand {
            q: std::array::from_fn(|i| q[i] + dq[i]),
            gripper: self.gripper,
        }
    }

    /// The joint step that moves the TCP by `twist · dt` (damped least squares:
    /// `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ Δx`).
    pub fn joint_step(&self, q: &[f64; 6], twist: &[f64; 6], dt: f64) -> [f64; 6] {
        if twist.iter().all(|v| *v == 0.0) {
            return [0.0; 6];
        }
        let jac = self.ik.jacobian(q);
        let dx = nalgebra::Vector6::from_column_slice(twist) * dt;
        let lambda = self.config.damping;
        let jjt = jac * jac.transpose() + nalgebra::Matrix6::identity() * (lambda * lambda);
        match jjt.cholesky() {
            Some(ch) => {
                let dq = jac.transpose() * ch.solve(&dx);
                std::array::from_fn(|i| if dq[i].is_finite() { dq[i] } else { 0.0 })
            }
            None => [0.0; 6],
        }
    }
}

/// What an operator's key does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TeleopKey {
    /// Move along +x / −x.
    XPlus,
    /// −x.
    XMinus,
    /// +y.
    YPlus,
    /// −y.
    YMinus,
    /// +z (up).
    ZPlus,
    /// −z.
    ZMinus,
    /// Roll + (about x).
    RollPlus,
    /// Roll −.
    RollMinus,
    /// Pitch + (about y).
    PitchPlus,
    /// Pitch −.
    PitchMinus,
    /// Yaw + (about z).
    YawPlus,
    /// Yaw −.
    YawMinus,
    /// Open / close the gripper.
    Gripper,
    /// Drive home while held.
    Home,
    /// Switch between the base and the tool frame.
    Frame,
    /// Faster (×1.25).
    Faster,
    /// Slower (×0.8).
    Slower,
    /// Engage the e-stop (only [`TeleopKey::Release`] releases it).
    EStop,
    /// Release the e-stop.
    Release,
    /// Recording: start now / next episode (skips the countdown or the reset period).
    Next,
    /// Recording: end the episode early and keep it.
    EndEarly,
    /// Recording: end the episode and discard it, then record it again.
    ReRecord,
    /// Stop the session (the episode under way is kept).
    Quit,
}

impl TeleopKey {
    /// Every key, in the order of [`TeleopKey::help`].
    pub const ALL: [TeleopKey; 23] = [
        Self::XPlus,
        Self::XMinus,
        Self::YPlus,
        Self::YMinus,
        Self::ZPlus,
        Self::ZMinus,
        Self::RollPlus,
        Self::RollMinus,
        Self::PitchPlus,
        Self::PitchMinus,
        Self::YawPlus,
        Self::YawMinus,
        Self::Gripper,
        Self::Home,
        Self::Frame,
        Self::Faster,
        Self::Slower,
        Self::EStop,
        Self::Release,
        Self::Next,
        Self::EndEarly,
        Self::ReRecord,
        Self::Quit,
    ];

    /// The character that presses it in a terminal (and the app): WASD + R/F move, arrow-like
    /// IJKL + U/O turn, space grips, `h` home, `t` frame, `+`/`-` speed, `x` e-stop, `z`
    /// releases it, `n` next,
    /// `e` end early, `b` re-record, `q` quit.
    pub fn from_char(c: char) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.char() == c.to_ascii_lowercase())
    }

    /// The key's character.
    pub fn char(self) -> char {
        match self {
            Self::XPlus => 'w',
            Self::XMinus => 's',
            Self::YPlus => 'a',
            Self::YMinus => 'd',
            Self::ZPlus => 'r',
            Self::ZMinus => 'f',
            Self::RollPlus => 'l',
            Self::RollMinus => 'j',
            Self::PitchPlus => 'i',
            Self::PitchMinus => 'k',
            Self::YawPlus => 'u',
            Self::YawMinus => 'o',
            Self::Gripper => ' ',
            Self::Home => 'h',
            Self::Frame => 't',
            Self::Faster => '+',
            Self::Slower => '-',
            Self::EStop => 'x',
            Self::Release => 'z',
            Self::Next => 'n',
            Self::EndEarly => 'e',
            Self::ReRecord => 'b',
            Self::Quit => 'q',
        }
    }

    /// What it does, for help screens.
    pub fn help(self) -> &'static str {
        match self {
            Self::XPlus => "forward (+x)",
            Self::XMinus => "back (−x)",
            Self::YPlus => "left (+y)",
            Self::YMinus => "right (−y)",
            Self::ZPlus => "up (+z)",
            Self::ZMinus => "down (−z)",
            Self::RollPlus => "roll +",
            Self::RollMinus => "roll −",
            Self::PitchPlus => "pitch +",
            Self::PitchMinus => "pitch −",
            Self::YawPlus => "yaw +",
            Self::YawMinus => "yaw −",
            Self::Gripper => "open / close the gripper",
            Self::Home => "go home (hold)",
            Self::Frame => "base / tool frame",
            Self::Faster => "faster",
            Self::Slower => "slower",
            Self::EStop => "e-stop",
            Self::Release => "release the e-stop",
            Self::Next => "start now / next episode",
            Self::EndEarly => "end the episode early (kept)",
            Self::ReRecord => "discard the episode and record it again",
            Self::Quit => "stop the session",
        }
    }

    /// Whether it is a motion key (a twist axis) or home: held while down.
    pub fn is_motion(self) -> bool {
        self.axis().is_some() || self == Self::Home
    }

    /// Whether a press toggles something or steps the recording workflow: auto-repeat of a
    /// held key must not press it again (see [`KeyState::debounce`]).
    pub fn is_toggle(self) -> bool {
        matches!(
            self,
            Self::Gripper | Self::Frame | Self::Next | Self::EndEarly | Self::ReRecord | Self::Quit
        )
    }

    /// The twist axis and sign of a motion key.
    fn axis(self) -> Option<(usize, f64)> {
        Some(match self {
            Self::XPlus => (0, 1.0),
            Self::XMinus => (0, -1.0),
            Self::YPlus => (1, 1.0),
            Self::YMinus => (1, -1.0),
            Self::ZPlus => (2, 1.0),
            Self::ZMinus => (2, -1.0),
            Self::RollPlus => (3, 1.0),
            Self::RollMinus => (3, -1.0),
            Self::PitchPlus => (4, 1.0),
            Self::PitchMinus => (4, -1.0),
            Self::YawPlus => (5, 1.0),
            Self::YawMinus => (5, -1.0),
            _ => return None,
        })
    }
}

/// Keys held down. Terminals report presses (and auto-repeats) but no releases: a press holds
/// its key for [`KeyState::hold_s`], and auto-repeat keeps it held. Windowed front ends that see
/// releases call [`KeyState::set`].
#[derive(Debug, Clone)]
pub struct KeyState {
    /// How long one press holds a motion key (s); longer than the usual auto-repeat delay
    /// (X11's default is 660 ms), so a held key moves steadily — and the arm keeps moving this
    /// long after the key is let go where the terminal reports no releases.
    pub hold_s: f64,
    until: Vec<(TeleopKey, f64)>,
    /// The twist frame, switched by [`TeleopKey::Frame`].
    pub frame: TwistFrame,
    /// When each toggle key was last seen (for [`KeyState::debounce`]).
    toggled: Vec<(TeleopKey, f64)>,
}

/// A toggle key seen again within this time (s) is auto-repeat, not a new press.
pub const DEBOUNCE_S: f64 = 0.75;

impl Default for KeyState {
    fn default() -> Self {
        Self {
            hold_s: 0.7,
            until: Vec::new(),
            frame: TwistFrame::Base,
            toggled: Vec::new(),
        }
    }
}

impl KeyState {
    /// A key pressed at `now` (s); motion and home keys are held, frame switches at once.
    /// Returns the key for the caller to act on the others (gripper, speed, e-stop, recording).
    pub fn press(&mut self, key: TeleopKey, now: f64) -> TeleopKey {
        match key {
            TeleopKey::Frame => {
                self.frame = match self.frame {
                    TwistFrame::Base => TwistFrame::Tool,
                    TwistFrame::Tool => TwistFrame::Base,
                }
            }
            k if k.axis().is_some() || k == TeleopKey::Home => {
                // A motion key cancels its opposite at once.
                if let Some((axis, _)) = k.axis() {
                    self.until
                        .retain(|(held, _)| held.axis().is_none_or(|(a, _)| a != axis));
                }
                self.until.retain(|(held, _)| *held != k);
                self.until.push((k, now + self.hold_s));
            }
            _ => {}
        }
        key
    }

    /// Whether a press of `key` at `now` is a new press: a toggle key seen less than
    /// [`DEBOUNCE_S`] ago is auto-repeat of a key held down (a terminal cannot tell), so holding
    /// space does not open and close the gripper over and over.
    pub fn debounce(&mut self, key: TeleopKey, now: f64) -> bool {
        if !key.is_toggle() {
            return true;
        }
        let fresh = self
            .toggled
            .iter()
            .find(|(k, _)| *k == key)
            .is_none_or(|(_, t)| now - t >= DEBOUNCE_S);
        self.toggled.retain(|(k, _)| *k != key);
        self.toggled.push((key, now));
        fresh
    }

    /// Holds (`down`) or releases a key, for front ends that see releases.
    pub fn set(&mut self, key: TeleopKey, down: bool) {
        self.until.retain(|(held, _)| *held != key);
        if down {
            self.until.push((key, f64::INFINITY));
        }
    }

    /// Releases every key.
    pub fn release_all(&mut self) {
        self.until.clear();
    }

    /// The input of the keys held at `now`.
    pub fn input(&mut self, now: f64) -> TeleopInput {
        self.until.retain(|(_, until)| *until > now);
        let mut input = TeleopInput {
            frame: self.frame,
            ..TeleopInput::default()
        };
        for (key, _) in &self.until {
            if let Some((axis, sign)) = key.axis() {
                input.twist[axis] = (input.twist[axis] + sign).clamp(-1.0, 1.0);
            }
            if *key == TeleopKey::Home {
                input.home = true;
            }
        }
        input
    }
}
