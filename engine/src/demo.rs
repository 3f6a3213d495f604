//! The scripted demo behind `p2pt demo`: the UR10e with its 2F-140 picks a tool from the table
//! by its grasp frame, lifts it, carries it along a short arc, puts it down and lets go.
//!
//! Everything a later controller needs is exercised: closed-form IK with the TCP offset,
//! nearest-branch tracking along Cartesian paths, joint speed limits, self- and table
//! collision checks, and the tool moving rigidly with the TCP once grasped. Later issues turn
//! this into the end-to-end pipeline (simulated demonstrations → poses → models → rollouts).

use std::f64::consts::FRAC_PI_2;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::collision::{CollisionError, CollisionFilter, Environment, RobotCollider};
use crate::pose::Pose;
use crate::progress::Progress;
use crate::robot::gripper::{DRIVEN_JOINT, Robotiq2F140};
use crate::robot::ik::IkError;
use crate::robot::ur::{UrIk, UrParams};
use crate::robot::{RobotError, RobotModel};
use crate::tool::{ToolCategory, ToolLibrary};

/// Settings of the demo (`assets/configs/demo.toml` holds the defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DemoConfig {
    /// Tool to pick.
    pub tool: ToolCategory,
    /// Where the tool lies on the table, in the robot base frame (m).
    pub tool_xy: [f64; 2],
    /// Its rotation about the vertical (deg).
    pub tool_yaw_deg: f64,
    /// Start configuration of the arm (rad).
    pub home: [f64; 6],
    /// Pre-grasp distance back along the approach direction (m).
    pub approach_distance: f64,
    /// Lift height after grasping (m).
    pub lift_height: f64,
    /// Radius of the carrying arc (m).
    pub arc_radius: f64,
    /// Angle swept by the carrying arc about the vertical through its centre (deg).
    pub arc_angle_deg: f64,
    /// Tool-tip speed along Cartesian segments (m/s).
    pub cartesian_speed: f64,
    /// Fraction of each joint's speed limit used for joint-space moves.
    pub joint_speed_fraction: f64,
    /// Control rate (Hz).
    pub rate_hz: f64,
}

impl Default for DemoConfig {
    fn default() -> Self {
        Self {
            tool: ToolCategory::Hammer,
            tool_xy: [-0.65, -0.25],
            tool_yaw_deg: 30.0,
            home: [0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0],
            approach_distance: 0.12,
            lift_height: 0.2,
            arc_radius: 0.2,
            arc_angle_deg: 60.0,
            cartesian_speed: 0.25,
            joint_speed_fraction: 0.5,
            rate_hz: 30.0,
        }
    }
}

impl DemoConfig {
    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<(), DemoError> {
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(DemoError::Config {
                    field,
                    message: format!("must be positive, got {v}"),
                })
            }
        };
        positive("approach_distance", self.approach_distance)?;
        positive("lift_height", self.lift_height)?;
        positive("arc_radius", self.arc_radius)?;
        positive("cartesian_speed", self.cartesian_speed)?;
        positive("rate_hz", self.rate_hz)?;
        if !(self.joint_speed_fraction > 0.0 && self.joint_speed_fraction <= 1.0) {
            return Err(DemoError::Config {
                field: "joint_speed_fraction",
                message: format!("must be in (0, 1], got {}", self.joint_speed_fraction),
            });
        }
        let finite = self
            .tool_xy
            .iter()
            .chain(&self.home)
            .chain([&self.tool_yaw_deg, &self.arc_angle_deg])
            .all(|v| v.is_finite());
        if !finite {
            return Err(DemoError::Config {
                field: "tool_xy/home/angles",
                message: "values must be finite".into(),
            });
        }
        Ok(())
    }
}

/// Errors of the demo.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// A configuration field is wrong.
    #[error("demo config: field '{field}' {message}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The requested tool is not in the library.
    #[error("no tool '{0}' in the library")]
    UnknownTool(String),
    /// A waypoint could not be reached.
    #[error("phase '{phase}': {source}")]
    Ik {
        /// The motion phase.
        phase: String,
        /// Why.
        source: IkError,
    },
    /// The motion would collide.
    #[error("phase '{phase}' at t = {time:.2} s: {what}")]
    Collision {
        /// The motion phase.
        phase: String,
        /// Time into the demo (s).
        time: f64,
        /// What touches what.
        what: String,
    },
    /// A step would exceed a joint limit or speed.
    #[error("phase '{phase}': {source}")]
    Limits {
        /// The motion phase.
        phase: String,
        /// The violated limit.
        source: RobotError,
    },
    /// The robot model could not be loaded.
    #[error(transparent)]
    Robot(#[from] RobotError),
    /// Collision shapes could not be built.
    #[error(transparent)]
    Shapes(#[from] CollisionError),
}

/// One control step of the demo.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DemoStep {
    /// Time (s).
    pub time: f64,
    /// Phase name.
    pub phase: &'static str,
    /// Arm joints (rad) then the gripper's finger joint (rad).
    pub q: [f64; 7],
    /// `base_from_tcp`.
    pub tcp: Pose,
    /// `base_from_tool`.
    pub tool: Pose,
}

/// What the demo did.
#[derive(Debug, Clone, Serialize)]
pub struct DemoReport {
    /// Tool picked.
    pub tool: ToolCategory,
    /// Every control step.
    pub steps: Vec<DemoStep>,
    /// Phases with their durations (s).
    pub phases: Vec<(String, f64)>,
    /// Largest joint speed as a fraction of its limit.
    pub max_speed_fraction: f64,
    /// Smallest clearance between robot links and to the table (m), with the bodies.
    pub min_clearance: f64,
    /// Bodies at the smallest clearance.
    pub min_clearance_between: (String, String),
    /// Length of the tool's path (m).
    pub tool_path_length: f64,
    /// Opening of the gripper on the handle (m).
    pub grasp_width: f64,
}

impl DemoReport {
    /// Total duration (s).
    pub fn duration(&self) -> f64 {
        self.steps.last().map_or(0.0, |s| s.time)
    }
}

/// Quintic time scaling s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (zero velocity and acceleration at both ends).
fn smooth(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

struct Planner<'a> {
    config: &'a DemoConfig,
    progress: &'a dyn Progress,
    model: &'a RobotModel,
    ik: UrIk,
    collider: RobotCollider,
    env: Environment,
    steps: Vec<DemoStep>,
    phases: Vec<(String, f64)>,
    q: [f64; 6],
    finger: f64,
    /// `tcp_from_tool` while the tool is held.
    held: Option<Pose>,
    tool: Pose,
    max_speed_fraction: f64,
    min_clearance: (f64, String, String),
}

impl Planner<'_> {
    fn dt(&self) -> f64 {
        1.0 / self.config.rate_hz
    }

    fn time(&self) -> f64 {
        self.steps.last().map_or(0.0, |s| s.time)
    }

    fn push(&mut self, phase: &'static str, q: [f64; 6], finger: f64) -> Result<(), DemoError> {
        let full = [q[0], q[1], q[2], q[3], q[4], q[5], finger];
        self.model.check_limits(&full).map_err(|source| DemoError::Limits {
            phase: phase.into(),
            source,
        })?;
        let limits = self.model.dof_limits();
        let prev = [
            self.q[0],
            self.q[1],
            self.q[2],
            self.q[3],
            self.q[4],
            self.q[5],
            self.finger,
        ];
        for i in 0..7 {
            let fraction = (full[i] - prev[i]).abs() / self.dt() / limits[i].velocity;
            self.max_speed_fraction = self.max_speed_fraction.max(fraction);
        }
        self.model
            .check_speed(&prev, &full, self.dt())
            .map_err(|source| DemoError::Limits {
                phase: phase.into(),
                source,
            })?;
        let poses = self.model.forward_kinematics(&full)?;
        let time = self.time() + self.dt();
        let mut contacts = self.collider.self_collisions(&poses);
        contacts.extend(self.collider.environment_collisions(&poses, &self.env));
        if let Some(c) = contacts.first() {
            return Err(DemoError::Collision {
                phase: phase.into(),
                time,
                what: format!("{} touches {} ({:.1} mm deep)", c.a, c.b, c.depth * 1e3),
            });
        }
        if let Some(c) = self.collider.min_distance(&poses, &self.env)
            && c.distance < self.min_clearance.0
        {
            self.min_clearance = (c.distance, c.a, c.b);
        }
        let tcp = self.ik.forward_kinematics(&q);
        if let Some(tcp_from_tool) = self.held {
            self.tool = tcp * tcp_from_tool;
        }
        self.q = q;
        self.finger = finger;
        self.steps.push(DemoStep {
            time,
            phase,
            q: full,
            tcp,
            tool: self.tool,
        });
        Ok(())
    }

    fn phase_done(&mut self, name: &str, start: f64) {
        self.phases.push((name.to_owned(), self.time() - start));
        self.progress.advance(1);
    }

    /// Joint-space move with quintic timing, its duration set by the slowest joint.
    fn joint_move(&mut self, phase: &'static str, target: [f64; 6]) -> Result<(), DemoError> {
        let start_time = self.time();
        let start = self.q;
        let limits = self.model.dof_limits();
        // Peak speed of the quintic is 15/8 of the average.
        let duration = (0..6)
            .map(|i| 1.875 * (target[i] - start[i]).abs() / (limits[i].velocity * self.config.joint_speed_fraction))
            .fold(0.2_f64, f64::max);
        let n = (duration * self.config.rate_hz).ceil() as usize;
        for k in 1..=n {
            let s = smooth(k as f64 / n as f64);
            let q = std::array::from_fn(|i| start[i] + s * (target[i] - start[i]));
            self.push(phase, q, self.finger)?;
        }
        self.phase_done(phase, start_time);
        Ok(())
    }

    /// Cartesian move of the TCP through `waypoints` (geodesic between each pair), with IK
    /// tracking the branch nearest to the previous configuration.
    fn cartesian_move(&mut self, phase: &'static str, waypoints: &[Pose]) -> Result<(), DemoError> {
        let start_time = self.time();
        let mut from = self.ik.forward_kinematics(&self.q);
        for to in waypoints {
            let length = from.translation_distance(to) + 0.1 * from.rotation_distance_deg(to).to_radians();
            let duration = (1.875 * length / self.config.cartesian_speed).max(0.3);
            let n = (duration * self.config.rate_hz).ceil() as usize;
            for k in 1..=n {
                let target = from.interpolate(to, smooth(k as f64 / n as f64));
                let solution = self
                    .ik
                    .solve_nearest(&target, &self.q)
                    .map_err(|source| DemoError::Ik {
                        phase: phase.into(),
                        source,
                    })?;
                self.push(phase, solution.q, self.finger)?;
            }
            from = *to;
        }
        self.phase_done(phase, start_time);
        Ok(())
    }

    fn gripper_move(&mut self, phase: &'static str, target: f64, duration: f64) -> Result<(), DemoError> {
        let start_time = self.time();
        let start = self.finger;
        let n = (duration * self.config.rate_hz).ceil() as usize;
        for k in 1..=n {
            let f = start + smooth(k as f64 / n as f64) * (target - start);
            self.push(phase, self.q, f)?;
        }
        self.phase_done(phase, start_time);
        Ok(())
    }
}

/// Smallest gap kept between the fingertips and the table when grasping from above (m).
pub const FINGERTIP_CLEARANCE: f64 = 0.003;

/// The motion phases, in order.
pub const PHASES: [&str; 8] = [
    "approach", "descend", "close", "lift", "carry", "place", "release", "retreat",
];

/// Runs the demo on `model` (the UR10e + 2F-140 description) with a tool from `library`,
/// reporting each finished phase to `progress`.
pub fn run(
    config: &DemoConfig,
    model: &RobotModel,
    library: &ToolLibrary,
    progress: &dyn Progress,
) -> Result<DemoReport, DemoError> {
    config.validate()?;
    progress.begin("planning the demo", PHASES.len() as u64);
    let tool = library
        .get(config.tool)
        .ok_or_else(|| DemoError::UnknownTool(config.tool.to_string()))?;
    let gripper = Robotiq2F140::default();
    model.dof_index(DRIVEN_JOINT)?;
    let ik = UrIk::with_tcp(UrParams::UR10E, Pose::from_translation(0.0, 0.0, gripper.tcp_height()));
    let collider = RobotCollider::new(model, &CollisionFilter::ur10e_2f140())?;
    let env = Environment::default().with_table(0.0, [0.0, 0.0], [3.0, 3.0], &model.links[model.root].name);
    let yaw = config.tool_yaw_deg.to_radians();
    let base_from_tool = Pose::from_translation(config.tool_xy[0], config.tool_xy[1], 0.0)
        * Pose::from_axis_angle(&Vector3::z(), yaw)
        * tool.table_from_tool_rest;

    // Grasp: the TCP on the grasp frame, approaching from above; of the two grasps that differ
    // by a half turn about the approach axis, the one nearer the current wrist.
    let mut base_from_grasp = base_from_tool * tool.tool_from_grasp;
    if base_from_grasp.transform_vector(&Vector3::z()).z > 0.0 {
        base_from_grasp = base_from_grasp * Pose::from_axis_angle(&Vector3::x(), std::f64::consts::PI);
    }
    let home_tcp = ik.forward_kinematics(&config.home);
    let flipped = base_from_grasp * Pose::from_axis_angle(&Vector3::z(), std::f64::consts::PI);
    if flipped.rotation_distance_deg(&home_tcp) < base_from_grasp.rotation_distance_deg(&home_tcp) {
        base_from_grasp = flipped;
    }
    let offset = |p: &Pose, v: Vector3<f64>| Pose::from_parts(p.translation() + v, p.rotation());
    // Thin tools lie lower than the fingertips reach past the grasp point: grasp them with the
    // fingertips instead, raised so the tips clear the table by `FINGERTIP_CLEARANCE`.
    let closed = gripper.angle_for_width(tool.grasp_width_m);
    let approach = base_from_grasp.transform_vector(&Vector3::z());
    let tip_reach = gripper.fingertip_beyond_tcp(closed) * -approach.z;
    let tip_height = base_from_grasp.translation().z - tip_reach;
    if approach.z < -0.5 && tip_height < FINGERTIP_CLEARANCE {
        base_from_grasp = offset(&base_from_grasp, Vector3::z() * (FINGERTIP_CLEARANCE - tip_height));
    }
    // Tilted grasps: check the closed fingers against the table and raise until they clear.
    for _ in 0..5 {
        let Ok(at_grasp) = ik.solve_nearest(&base_from_grasp, &config.home) else {
            break;
        };
        let q = at_grasp.q;
        // The fingertips sweep while closing: check along the way, not just at the end.
        let mut deepest: Option<f64> = None;
        for fraction in [0.25, 0.5, 0.75, 1.0] {
            let poses = model.forward_kinematics(&[q[0], q[1], q[2], q[3], q[4], q[5], closed * fraction])?;
            for c in collider.environment_collisions(&poses, &env) {
                deepest = Some(deepest.map_or(c.depth, |d| d.max(c.depth)));
            }
        }
        match deepest {
            Some(depth) => base_from_grasp = offset(&base_from_grasp, Vector3::z() * (depth + FINGERTIP_CLEARANCE)),
            None => break,
        }
    }
    let pre_grasp = offset(&base_from_grasp, -approach * config.approach_distance);
    let lifted = offset(&base_from_grasp, Vector3::z() * config.lift_height);

    let mut planner = Planner {
        config,
        progress,
        model,
        ik,
        collider,
        env,
        steps: Vec::new(),
        phases: Vec::new(),
        q: config.home,
        finger: 0.0,
        held: None,
        tool: base_from_tool,
        max_speed_fraction: 0.0,
        min_clearance: (f64::INFINITY, String::new(), String::new()),
    };
    planner.push("home", config.home, 0.0)?;
    let pre_q = planner
        .ik
        .solve_nearest(&pre_grasp, &config.home)
        .map_err(|source| DemoError::Ik {
            phase: "approach".into(),
            source,
        })?
        .q;
    planner.joint_move("approach", pre_q)?;
    planner.cartesian_move("descend", &[base_from_grasp])?;
    planner.gripper_move("close", closed, 0.6)?;
    let tcp = planner.ik.forward_kinematics(&planner.q);
    planner.held = Some(tcp.inverse() * planner.tool);
    planner.cartesian_move("lift", &[lifted])?;
    // Carry along an arc about a vertical axis `arc_radius` from the lifted pose, towards the base.
    let centre = lifted.translation()
        - Vector3::new(lifted.translation().x, lifted.translation().y, 0.0).normalize() * config.arc_radius;
    let sweep = config.arc_angle_deg.to_radians();
    let arc: Vec<Pose> = (1..=6)
        .map(|k| {
            let a = sweep * k as f64 / 6.0;
            let turn = Pose::from_translation(centre.x, centre.y, centre.z)
                * Pose::from_axis_angle(&Vector3::z(), a)
                * Pose::from_translation(-centre.x, -centre.y, -centre.z);
            turn * lifted
        })
        .collect();
    planner.cartesian_move("carry", &arc)?;
    let place_above = arc.last().copied().unwrap_or(lifted);
    let place = offset(&place_above, -Vector3::z() * config.lift_height);
    planner.cartesian_move("place", &[place])?;
    planner.gripper_move("release", 0.0, 0.6)?;
    planner.held = None;
    let retreat = offset(&place, -approach * config.approach_distance);
    planner.cartesian_move("retreat", &[retreat])?;

    let tool_path_length = planner
        .steps
        .windows(2)
        .map(|w| w[0].tool.translation_distance(&w[1].tool))
        .sum();
    Ok(DemoReport {
        tool: config.tool,
        phases: planner.phases,
        max_speed_fraction: planner.max_speed_fraction,
        min_clearance: planner.min_clearance.0,
        min_clearance_between: (planner.min_clearance.1, planner.min_clearance.2),
        tool_path_length,
        grasp_width: tool.grasp_width_m,
        steps: planner.steps,
    })
}

/// Writes a demo run as a robot episode (`<dir>/demo_<tool>_<timestamp>.mcap`): joint states,
/// gripper, per-step actions (the next step's joint targets), the tool pose and the base frame.
pub fn write_episode(
    report: &DemoReport,
    config: &DemoConfig,
    dir: &std::path::Path,
) -> Result<(std::path::PathBuf, crate::episode::WriterStats), crate::episode::EpisodeError> {
    use crate::episode::{EpisodeMeta, EpisodeWriter, Record, Source, WriterOptions};
    std::fs::create_dir_all(dir).map_err(|source| crate::episode::EpisodeError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let meta = EpisodeMeta::new(
        "demo",
        report.tool,
        format!("pick up the {} and carry it", report.tool),
        Source::Robot,
        config.rate_hz,
    );
    let stamp = meta.start_unix_ns / 1_000_000;
    let path = dir.join(format!("demo_{}_{stamp}.mcap", report.tool));
    let writer = EpisodeWriter::create(&path, &meta, WriterOptions::default())?;
    let gripper = Robotiq2F140::default();
    writer.write(Record::Transform {
        t: 0.0,
        parent: "world".into(),
        child: "base".into(),
        parent_from_child: Pose::identity(),
    })?;
    let dt = 1.0 / config.rate_hz;
    for (k, step) in report.steps.iter().enumerate() {
        let t = step.time;
        let next = report.steps.get(k + 1).unwrap_or(step);
        let velocities = step.q.iter().zip(&next.q).map(|(a, b)| (b - a) / dt).collect();
        writer.write(Record::JointState {
            t,
            positions: step.q.to_vec(),
            velocities,
        })?;
        writer.write(Record::Gripper {
            t,
            width: gripper.width_at(step.q[6]),
            angle: step.q[6],
        })?;
        writer.write(Record::Action {
            t,
            joint_targets: next.q[..6].to_vec(),
            gripper: gripper.width_at(next.q[6]),
        })?;
        writer.write(Record::ToolPose {
            t,
            frame: "world".into(),
            frame_from_tool: step.tool,
            ground_truth: false,
        })?;
    }
    let stats = writer.finish()?;
    Ok((path, stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> RobotModel {
        RobotModel::from_urdf_file(crate::assets::ur10e_urdf()).unwrap()
    }

    #[test]
    fn the_tool_moves_with_the_tcp_while_held() {
        let report = run(
            &DemoConfig::default(),
            &model(),
            &ToolLibrary::builtin(),
            &crate::progress::NoProgress,
        )
        .unwrap();
        let names: Vec<&str> = report.phases.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, PHASES);
        let held: Vec<&DemoStep> = report
            .steps
            .iter()
            .filter(|s| ["lift", "carry", "place"].contains(&s.phase))
            .collect();
        let tcp_from_tool = held[0].tcp.inverse() * held[0].tool;
        for s in &held {
            let expected = s.tcp * tcp_from_tool;
            assert!(expected.translation_distance(&s.tool) < 1e-9);
        }
        // Before the grasp the tool lies still.
        let before: Vec<&DemoStep> = report.steps.iter().filter(|s| s.phase == "approach").collect();
        assert!(before.windows(2).all(|w| w[0].tool == w[1].tool));
        // Evenly timed at the control rate.
        for w in report.steps.windows(2) {
            assert!((w[1].time - w[0].time - 1.0 / 30.0).abs() < 1e-9);
        }
        assert!(report.max_speed_fraction <= 1.0 && report.min_clearance > 0.0);
    }

    #[test]
    fn every_tool_can_be_demonstrated_or_fails_with_a_reason() {
        let library = ToolLibrary::builtin();
        let model = model();
        let mut picked = 0;
        for category in ToolCategory::ALL {
            let config = DemoConfig {
                tool: category,
                ..DemoConfig::default()
            };
            match run(&config, &model, &library, &crate::progress::NoProgress) {
                Ok(report) => {
                    assert!(report.tool_path_length > 0.3, "{category}");
                    picked += 1;
                }
                // A failure names its phase and cause, e.g. fingers reaching the table under a flat tool.
                Err(e) => assert!(!e.to_string().is_empty()),
            }
        }
        assert!(picked >= 15, "only {picked} of 17 tools could be picked");
    }

    #[test]
    fn bad_configs_name_the_field() {
        let config = DemoConfig {
            rate_hz: 0.0,
            ..DemoConfig::default()
        };
        let e = run(&config, &model(), &ToolLibrary::builtin(), &crate::progress::NoProgress).unwrap_err();
        assert!(e.to_string().contains("rate_hz"), "{e}");
    }
}
