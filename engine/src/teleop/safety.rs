//! The one safety layer every robot command passes, whoever sends it (teleop, a policy, a
//! script): joint position, velocity and acceleration limits, a workspace box for the TCP, a
//! self- and table-collision check of the next configuration and of where the arm would come
//! to rest from it, a watchdog, an e-stop, and refusal to move unless the robot is running in
//! normal safety status.
//!
//! Each control period [`SafetyLayer::filter`] turns a request (or its absence) into the
//! command actually sent. Hard limits — positions, velocities, the workspace, collisions — are
//! never exceeded by a command it returns; the acceleration limit holds too, except when
//! holding still is the only collision-free choice (the verdict then says so). A refused
//! request is not dropped silently: the verdict names the limit that stopped it, and the arm
//! decelerates at the acceleration limit instead of jerking to a halt.

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::collision::Environment;
use crate::sim::SimAssets;

use super::TeleopError;
use super::driver::{DriverState, JointCommand, RobotMode, SafetyStatus};

/// The shipped safety settings (`assets/configs/safety.toml`, compiled in).
const DEFAULT_SAFETY_TOML: &str = include_str!("../../../assets/configs/safety.toml");

/// The box the TCP stays in, in the robot's base frame (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Workspace {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

impl Workspace {
    /// The first axis on which `p` lies outside, if any.
    pub fn violation(&self, p: &[f64; 3]) -> Option<usize> {
        (0..3).find(|&k| !(p[k] >= self.min[k] && p[k] <= self.max[k]))
    }
}

/// Settings of the safety layer (`assets/configs/safety.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Stay this far inside each joint's position limits (rad).
    pub position_margin: f64,
    /// Fraction of each joint's rated speed a command may use (0–1].
    pub velocity_scale: f64,
    /// Joint acceleration limit (rad/s²).
    pub acceleration: f64,
    /// Zero speed when no fresh command came for this long (s).
    pub watchdog_s: f64,
    /// Commands lead the measured joints by at most this much (rad); more, and the layer holds
    /// until the arm catches up (it is blocked or slower than commanded).
    #[serde(default = "default_max_lag")]
    pub max_lag: f64,
    /// Check the next configuration and its rest point against self- and environment collision.
    pub check_collisions: bool,
    /// The TCP's box.
    pub workspace: Workspace,
}

fn default_max_lag() -> f64 {
    0.1
}

impl SafetyConfig {
    /// Parses a settings file's text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, TeleopError> {
        let config: SafetyConfig = toml::from_str(text).map_err(|e| TeleopError::Config {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        config.validate(origin)?;
        Ok(config)
    }

    /// Reads a settings file.
    pub fn from_file(path: &Path) -> Result<Self, TeleopError> {
        let text = std::fs::read_to_string(path).map_err(|source| TeleopError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The shipped settings.
    pub fn shipped() -> Result<Self, TeleopError> {
        Self::from_toml(DEFAULT_SAFETY_TOML, "assets/configs/safety.toml")
    }

    /// Checks every value; the error names the field.
    pub fn validate(&self, origin: &str) -> Result<(), TeleopError> {
        let bad = |field: &str, message: String| TeleopError::Config {
            origin: origin.to_owned(),
            message: format!("field '{field}' {message}"),
        };
        if !(self.position_margin.is_finite() && self.position_margin >= 0.0) {
            return Err(bad(
                "position_margin",
                format!("must be ≥ 0, got {}", self.position_margin),
            ));
        }
        if !(self.velocity_scale > 0.0 && self.velocity_scale <= 1.0) {
            return Err(bad(
                "velocity_scale",
                format!("must be in (0, 1], got {}", self.velocity_scale),
            ));
        }
        if !(self.acceleration.is_finite() && self.acceleration > 0.0) {
            return Err(bad("acceleration", format!("must be > 0, got {}", self.acceleration)));
        }
        if !(self.max_lag.is_finite() && self.max_lag > 0.0) {
            return Err(bad("max_lag", format!("must be > 0, got {}", self.max_lag)));
        }
        if !(self.watchdog_s.is_finite() && self.watchdog_s > 0.0) {
            return Err(bad("watchdog_s", format!("must be > 0, got {}", self.watchdog_s)));
        }
        for k in 0..3 {
            let (lo, hi) = (self.workspace.min[k], self.workspace.max[k]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(bad(
                    "workspace",
                    format!("axis {}: min {lo} must be below max {hi}", ["x", "y", "z"][k]),
                ));
            }
        }
        Ok(())
    }
}

/// What limited or stopped a command.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "limit", rename_all = "snake_case")]
pub enum Limit {
    /// A joint's position limit (the target was clamped, or the joint slows to stop on it).
    Position {
        /// The joint (0–5).
        joint: usize,
    },
    /// A joint's velocity limit (the whole step was scaled down).
    Velocity {
        /// The joint.
        joint: usize,
    },
    /// A joint's acceleration limit (the change of velocity was scaled down).
    Acceleration {
        /// The joint.
        joint: usize,
    },
    /// The TCP would leave the workspace box.
    Workspace {
        /// The axis (0 = x, 1 = y, 2 = z).
        axis: usize,
        /// The TCP's coordinate on it (m).
        value: f64,
    },
    /// Two robot links would collide.
    SelfCollision {
        /// One link.
        a: String,
        /// The other.
        b: String,
    },
    /// A robot link would enter an obstacle (the table, a prop).
    Collision {
        /// The link.
        link: String,
        /// The obstacle.
        obstacle: String,
    },
    /// The arm lags the commands by more than `max_lag` (blocked, or slower than commanded).
    Lag {
        /// The joint.
        joint: usize,
        /// Commanded minus measured (rad).
        lag: f64,
    },
    /// No fresh command for longer than the watchdog period.
    Watchdog {
        /// Seconds since the last fresh command.
        silent_s: f64,
    },
    /// The e-stop is engaged.
    EStop,
    /// The robot is not running in normal safety status.
    NotReady {
        /// The robot mode.
        mode: RobotMode,
        /// The safety status.
        safety: SafetyStatus,
    },
    /// The request held a value that is not finite.
    NonFinite,
}

impl std::fmt::Display for Limit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        const JOINTS: [&str; 6] = ["base", "shoulder", "elbow", "wrist 1", "wrist 2", "wrist 3"];
        let joint = |j: &usize| JOINTS.get(*j).copied().unwrap_or("joint");
        match self {
            Self::Position { joint: j } => write!(f, "{} position limit", joint(j)),
            Self::Velocity { joint: j } => write!(f, "{} velocity limit", joint(j)),
            Self::Acceleration { joint: j } => write!(f, "{} acceleration limit", joint(j)),
            Self::Workspace { axis, value } => {
                write!(f, "workspace box ({} = {value:.3} m)", ["x", "y", "z"][(*axis).min(2)])
            }
            Self::SelfCollision { a, b } => write!(f, "self-collision {a} / {b}"),
            Self::Collision { link, obstacle } => write!(f, "collision {link} / {obstacle}"),
            Self::Lag { joint: j, lag } => write!(f, "{} lags the commands by {lag:.3} rad", joint(j)),
            Self::Watchdog { silent_s } => write!(f, "watchdog (no command for {:.0} ms)", silent_s * 1e3),
            Self::EStop => write!(f, "e-stop"),
            Self::NotReady { mode, safety } => write!(f, "robot not ready ({mode:?}, {safety})"),
            Self::NonFinite => write!(f, "non-finite request"),
        }
    }
}

/// What the layer did with one period's request.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verdict {
    /// The command to send.
    pub command: JointCommand,
    /// Its joint velocities (rad/s).
    pub velocity: [f64; 6],
    /// Limits that shaped an accepted request (clamped, scaled).
    pub limited: Vec<Limit>,
    /// The limit that refused the request; the arm decelerates (or holds) instead.
    pub stopped: Option<Limit>,
    /// Whether the command holds the arm still at once, waiving the acceleration limit (the
    /// e-stop, a robot not ready, or a braking path that would collide).
    pub hold: bool,
    /// The gripper change asked for was refused (its fingers would collide); the command keeps
    /// the opening as it was, and the command source should take it back.
    pub gripper_refused: bool,
}

/// Counts of what the layer did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SafetyCounters {
    /// Periods filtered.
    pub periods: u64,
    /// Periods whose request was shaped by a limit.
    pub limited: u64,
    /// Periods whose request was refused.
    pub stopped: u64,
    /// Periods the watchdog stopped.
    pub watchdog: u64,
}

/// The safety layer between every command source and every driver.
pub struct SafetyLayer {
    assets: Arc<SimAssets>,
    env: Environment,
    config: SafetyConfig,
    lower: [f64; 6],
    upper: [f64; 6],
    velocity: [f64; 6],
    reference: Option<[f64; 6]>,
    speed: [f64; 6],
    gripper: Option<f64>,
    last_fresh: Option<f64>,
    estop: bool,
    counters: SafetyCounters,
    /// The gripper opening last measured (m).
    measured_gripper: f64,
    /// The watchdog has stopped the arm and no fresh command came since.
    watchdog_active: bool,
}

impl std::fmt::Debug for SafetyLayer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SafetyLayer")
            .field("config", &self.config)
            .field("reference", &self.reference)
            .field("estop", &self.estop)
            .finish()
    }
}

/// A measured position farther than this from the last command means the robot did not
/// follow (a stop, a collision, someone moved it): the layer starts again from where it is.
const DESYNC_RAD: f64 = 0.25;

impl SafetyLayer {
    /// A layer for the UR10e of `assets` among the obstacles of `env` (the table, props).
    pub fn new(assets: Arc<SimAssets>, env: Environment, config: SafetyConfig) -> Result<Self, TeleopError> {
        config.validate("safety config")?;
        let limits = assets.model.dof_limits();
        if limits.len() < 6 {
            return Err(TeleopError::Config {
                origin: "robot model".into(),
                message: format!("the safety layer needs 6 arm joints, the model has {}", limits.len()),
            });
        }
        let mut lower = [0.0; 6];
        let mut upper = [0.0; 6];
        let mut velocity = [0.0; 6];
        for i in 0..6 {
            lower[i] = limits[i].lower + config.position_margin;
            upper[i] = limits[i].upper - config.position_margin;
            velocity[i] = limits[i].velocity * config.velocity_scale;
            if lower[i] >= upper[i] {
                return Err(TeleopError::Config {
                    origin: "safety config".into(),
                    message: format!("field 'position_margin' leaves no range on joint {i}"),
                });
            }
        }
        Ok(Self {
            assets,
            env,
            config,
            lower,
            upper,
            velocity,
            reference: None,
            speed: [0.0; 6],
            gripper: None,
            last_fresh: None,
            estop: false,
            counters: SafetyCounters::default(),
            measured_gripper: f64::NAN,
            watchdog_active: false,
        })
    }

    /// The settings.
    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// Position bounds the commands keep to (the limits less the margin).
    pub fn bounds(&self) -> ([f64; 6], [f64; 6]) {
        (self.lower, self.upper)
    }

    /// Velocity bounds (rad/s).
    pub fn velocity_bounds(&self) -> [f64; 6] {
        self.velocity
    }

    /// The last command sent (where the arm is going), if any.
    pub fn reference(&self) -> Option<[f64; 6]> {
        self.reference
    }

    /// Counters so far.
    pub fn counters(&self) -> SafetyCounters {
        self.counters
    }

    /// Engages the e-stop: every command holds the arm until [`SafetyLayer::release_estop`].
    pub fn engage_estop(&mut self) {
        self.estop = true;
    }

    /// Releases the e-stop; motion starts again from where the arm is, at zero speed.
    pub fn release_estop(&mut self) {
        self.estop = false;
        self.reference = None;
        self.last_fresh = None;
    }

    /// Whether the e-stop is engaged.
    pub fn estopped(&self) -> bool {
        self.estop
    }

    /// Replaces the obstacles (a new scene) and forgets the motion so far.
    pub fn set_environment(&mut self, env: Environment) {
        self.env = env;
        self.reset();
    }

    /// Forgets the motion so far: the next period starts from the measured state at zero
    /// speed (a new episode, a reconnect).
    pub fn reset(&mut self) {
        self.reference = None;
        self.speed = [0.0; 6];
        self.last_fresh = None;
        self.gripper = None;
        self.watchdog_active = false;
    }

    /// The command for one period of `dt` seconds at robot time `now`, from `request` (the
    /// fresh command of this period, or `None` when none came) and the measured `state`.
    pub fn filter(&mut self, now: f64, request: Option<&JointCommand>, state: &DriverState, dt: f64) -> Verdict {
        self.counters.periods += 1;
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 1e-3 };
        self.measured_gripper = state.gripper_width;
        let desynced = self
            .reference
            .is_none_or(|r| r.iter().zip(&state.q).any(|(a, b)| (a - b).abs() > DESYNC_RAD));
        if desynced {
            self.reference = Some(state.q);
            self.speed = [0.0; 6];
        }
        let gripper_now = self.gripper.unwrap_or(state.gripper_width);
        if self.estop || !state.ready() {
            let stop = if self.estop {
                Limit::EStop
            } else {
                Limit::NotReady {
                    mode: state.mode,
                    safety: state.safety,
                }
            };
            self.counters.stopped += 1;
            return self.hold_at(state.q, gripper_now, stop, true);
        }
        let reference = self.reference.unwrap_or(state.q);
        // The arm does not follow (blocked, or slower than commanded): lead it no further, so
        // that it never has more than `max_lag` to make up at once.
        if let Some((joint, lag)) = (0..6)
            .map(|i| (i, reference[i] - state.q[i]))
            .find(|(_, lag)| lag.abs() > self.config.max_lag)
        {
            self.counters.stopped += 1;
            return self.hold_at(reference, gripper_now, Limit::Lag { joint, lag }, true);
        }
        let fresh = match request {
            Some(r) if r.q.iter().chain([&r.gripper]).all(|v| v.is_finite()) => Some(*r),
            Some(_) => return self.decelerate(reference, gripper_now, Limit::NonFinite, dt),
            None => None,
        };
        let (target, gripper) = match fresh {
            Some(r) => {
                self.last_fresh = Some(now);
                self.watchdog_active = false;
                (r.q, r.gripper.clamp(0.0, self.assets.gripper.stroke))
            }
            None => {
                let silent = self.last_fresh.map_or(f64::INFINITY, |t| now - t);
                if silent > self.config.watchdog_s + 1e-9 {
                    if !self.watchdog_active {
                        self.watchdog_active = true;
                        self.counters.watchdog += 1;
                    }
                    let silent_s = if silent.is_finite() { silent } else { 0.0 };
                    return self.decelerate(reference, gripper_now, Limit::Watchdog { silent_s }, dt);
                }
                // Between fresh commands the arm carries on at its speed.
                (std::array::from_fn(|i| reference[i] + self.speed[i] * dt), gripper_now)
            }
        };
        let mut limited = Vec::new();
        // Opening or closing swings the fingers: a change that would put them into the table
        // (or the arm) where the arm is now is refused, the gripper stays as it was.
        let mut gripper_refused = false;
        let gripper = if (gripper - gripper_now).abs() > 1e-6
            && let Some(stop) = self.unsafe_with_gripper(&reference, gripper)
            && self.unsafe_with_gripper(&reference, gripper_now).is_none()
        {
            limited.push(stop);
            gripper_refused = true;
            gripper_now
        } else {
            gripper
        };
        let a = self.config.acceleration;
        // Velocity wanted, within the velocity limits and the braking distance to each bound,
        // scaled as a whole so the TCP keeps its direction.
        let mut wanted = [0.0; 6];
        let mut scale: f64 = 1.0;
        let mut cause: Option<Limit> = None;
        for i in 0..6 {
            let clamped = target[i].clamp(self.lower[i], self.upper[i]);
            if clamped != target[i] {
                limited.push(Limit::Position { joint: i });
            }
            wanted[i] = (clamped - reference[i]) / dt;
            let by_braking = self.braking_speed(i, reference[i], wanted[i], dt);
            let bound = self.velocity[i].min(by_braking);
            if wanted[i].abs() > bound {
                let s = bound / wanted[i].abs();
                if s < scale {
                    scale = s;
                    cause = Some(if by_braking < self.velocity[i] {
                        Limit::Position { joint: i }
                    } else {
                        Limit::Velocity { joint: i }
                    });
                }
            }
        }
        limited.extend(cause);
        let wanted: [f64; 6] = std::array::from_fn(|i| wanted[i] * scale);
        let mut scale2: f64 = 1.0;
        let mut cause2 = None;
        for (i, (w, v)) in wanted.iter().zip(&self.speed).enumerate() {
            let dv = (w - v).abs();
            if dv > a * dt {
                let s = a * dt / dv;
                if s < scale2 {
                    scale2 = s;
                    cause2 = Some(Limit::Acceleration { joint: i });
                }
            }
        }
        limited.extend(cause2);
        let mut speed: [f64; 6] = std::array::from_fn(|i| self.speed[i] + scale2 * (wanted[i] - self.speed[i]));
        // Each joint on its own: never faster than it can brake from to stop on its bound, in
        // the direction it actually moves (the shared scaling may have left one too fast).
        for (i, v) in speed.iter_mut().enumerate() {
            let bound = self.braking_speed(i, reference[i], *v, dt);
            if v.abs() > bound {
                let slowest = (self.speed[i].abs() - a * dt).max(0.0);
                *v = v.signum() * bound.max(slowest.min(v.abs()));
                if !limited.contains(&Limit::Position { joint: i }) {
                    limited.push(Limit::Position { joint: i });
                }
            }
        }
        let next: [f64; 6] = std::array::from_fn(|i| reference[i] + speed[i] * dt);
        let (next, speed) = self.guard_positions(reference, next, speed, dt, &mut limited);
        if let Some(stop) = self.unsafe_motion(&reference, &next, &speed, gripper, dt) {
            return self.decelerate(reference, gripper_now, stop, dt);
        }
        if !limited.is_empty() {
            self.counters.limited += 1;
        }
        self.gripper = Some(gripper);
        self.reference = Some(next);
        self.speed = speed;
        Verdict {
            command: JointCommand { q: next, gripper },
            velocity: speed,
            limited,
            stopped: None,
            hold: false,
            gripper_refused,
        }
    }

    /// The fastest speed joint `i` at `q` may move at in the direction of `v` and still stop
    /// on its bound braking at the acceleration limit, period by period: `v·dt + v²/(2a) ≤ room`.
    fn braking_speed(&self, i: usize, q: f64, v: f64, dt: f64) -> f64 {
        let a = self.config.acceleration;
        let room = if v > 0.0 { self.upper[i] - q } else { q - self.lower[i] };
        a * dt * ((1.0 + 2.0 * room.max(0.0) / (a * dt * dt)).sqrt() - 1.0)
    }

    /// Why moving from `from` to `q` at `speed` with the gripper at `gripper` is unsafe: `q`
    /// itself or where the arm would come to rest from it, braking at the acceleration limit.
    /// From a configuration that is already unsafe (a robot moved by hand), a step that
    /// lessens the violation is allowed, so that there is a way out.
    fn unsafe_motion(&self, from: &[f64; 6], q: &[f64; 6], speed: &[f64; 6], gripper: f64, dt: f64) -> Option<Limit> {
        let a = self.config.acceleration;
        // Braking period by period travels at most v²/(2a) + v·dt/2.
        let rest: [f64; 6] = std::array::from_fn(|i| {
            let travel = speed[i] * speed[i].abs() / (2.0 * a) + 0.5 * speed[i] * dt;
            (q[i] + travel).clamp(self.lower[i].min(q[i]), self.upper[i].max(q[i]))
        });
        let problem = self.unsafe_with_gripper(q, gripper).or_else(|| {
            if rest == *q {
                None
            } else {
                self.unsafe_with_gripper(&rest, gripper)
            }
        })?;
        let before = self.violation(from, gripper);
        if before > 0.0 && self.violation(q, gripper) < before - 1e-6 {
            return None;
        }
        Some(problem)
    }

    /// How far configuration `q` is from safe: the TCP's distance outside the workspace box
    /// plus the penetration depths of its collisions (m); 0 when safe.
    fn violation(&self, q: &[f64; 6], gripper: f64) -> f64 {
        let tcp = self.assets.ik.forward_kinematics(q).translation();
        let w = &self.config.workspace;
        let mut total: f64 = (0..3)
            .map(|k| (w.min[k] - tcp[k]).max(0.0) + (tcp[k] - w.max[k]).max(0.0))
            .sum();
        if self.config.check_collisions
            && let Ok(poses) = self.link_poses(q, gripper)
        {
            total += self
                .assets
                .collider
                .self_collisions(&poses)
                .iter()
                .map(|c| c.depth.max(1e-6))
                .sum::<f64>();
            total += self
                .assets
                .collider
                .environment_collisions(&poses, &self.env)
                .iter()
                .map(|c| c.depth.max(1e-6))
                .sum::<f64>();
        }
        total
    }

    fn link_poses(&self, q: &[f64; 6], gripper: f64) -> Result<crate::robot::LinkPoses, crate::robot::RobotError> {
        let finger = self.assets.gripper.angle_for_width(gripper);
        self.assets
            .model
            .forward_kinematics(&self.assets.full_configuration(q, finger))
    }

    /// Why configuration `q` is unsafe (workspace, collisions) with the gripper as last
    /// commanded, if it is.
    pub fn unsafe_configuration(&self, q: &[f64; 6]) -> Option<Limit> {
        self.unsafe_with_gripper(q, self.gripper.unwrap_or(self.assets.gripper.stroke))
    }

    /// Why configuration `q` is unsafe with the gripper opened to `gripper` (m) — and, while the
    /// fingers are still on their way, at the measured opening too — if it is.
    fn unsafe_with_gripper(&self, q: &[f64; 6], gripper: f64) -> Option<Limit> {
        let tcp = self.assets.ik.forward_kinematics(q).translation();
        let p = [tcp.x, tcp.y, tcp.z];
        if let Some(axis) = self.config.workspace.violation(&p) {
            return Some(Limit::Workspace { axis, value: p[axis] });
        }
        if !self.config.check_collisions {
            return None;
        }
        let mut widths = vec![gripper];
        if (self.measured_gripper - gripper).abs() > 1e-3 && self.measured_gripper.is_finite() {
            widths.push(self.measured_gripper);
        }
        for width in widths {
            let Ok(poses) = self.link_poses(q, width) else {
                return Some(Limit::NonFinite);
            };
            if let Some(c) = self.assets.collider.self_collisions(&poses).into_iter().next() {
                return Some(Limit::SelfCollision { a: c.a, b: c.b });
            }
            if let Some(c) = self
                .assets
                .collider
                .environment_collisions(&poses, &self.env)
                .into_iter()
                .next()
            {
                return Some(Limit::Collision {
                    link: c.a,
                    obstacle: c.b,
                });
            }
        }
        None
    }

    /// Keeps `next` within the position bounds (position wins over acceleration). A joint that
    /// starts outside them (a robot moved by hand) may move inwards, never further out.
    fn guard_positions(
        &self,
        reference: [f64; 6],
        mut next: [f64; 6],
        mut speed: [f64; 6],
        dt: f64,
        limited: &mut Vec<Limit>,
    ) -> ([f64; 6], [f64; 6]) {
        for i in 0..6 {
            let (lo, hi) = (self.lower[i].min(reference[i]), self.upper[i].max(reference[i]));
            let clamped = next[i].clamp(lo, hi);
            if clamped != next[i] {
                next[i] = clamped;
                speed[i] = (clamped - reference[i]) / dt;
                if !limited.contains(&Limit::Position { joint: i }) {
                    limited.push(Limit::Position { joint: i });
                }
            }
        }
        (next, speed)
    }

    /// Brakes from the current motion at the acceleration limit; holds still at once when even
    /// the braking step is unsafe.
    fn decelerate(&mut self, reference: [f64; 6], gripper: f64, stop: Limit, dt: f64) -> Verdict {
        self.counters.stopped += 1;
        let a = self.config.acceleration;
        let speed: [f64; 6] = std::array::from_fn(|i| {
            let v = self.speed[i];
            v - v.signum() * v.abs().min(a * dt)
        });
        if speed.iter().all(|v| *v == 0.0) {
            // The last braking step: within the acceleration limit.
            self.speed = [0.0; 6];
            return self.hold_at(reference, gripper, stop, false);
        }
        let mut ignored = Vec::new();
        let next: [f64; 6] = std::array::from_fn(|i| reference[i] + speed[i] * dt);
        let (next, speed) = self.guard_positions(reference, next, speed, dt, &mut ignored);
        let unsafe_step = self.unsafe_with_gripper(&next, gripper).is_some() && {
            let before = self.violation(&reference, gripper);
            !(before > 0.0 && self.violation(&next, gripper) < before - 1e-6)
        };
        if unsafe_step {
            return self.hold_at(reference, gripper, stop, true);
        }
        self.reference = Some(next);
        self.speed = speed;
        Verdict {
            command: JointCommand { q: next, gripper },
            velocity: speed,
            limited: Vec::new(),
            stopped: Some(stop),
            hold: false,
            gripper_refused: false,
        }
    }

    /// Holds the arm at `q` with zero speed; `hold` says it waives the acceleration limit.
    fn hold_at(&mut self, q: [f64; 6], gripper: f64, stop: Limit, hold: bool) -> Verdict {
        let hold =
            hold && self.speed.iter().any(|v| *v != 0.0) || matches!(stop, Limit::EStop | Limit::NotReady { .. });
        self.reference = Some(q);
        self.speed = [0.0; 6];
        Verdict {
            command: JointCommand { q, gripper },
            velocity: [0.0; 6],
            limited: Vec::new(),
            stopped: Some(stop),
            hold,
            gripper_refused: false,
        }
    }
}
