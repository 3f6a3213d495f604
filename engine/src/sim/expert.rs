//! Scripted experts: one per task. Each plans the whole episode at 30 Hz from the task layout
//! and the tool's start pose — grasp planning from the tool's grasp frame (two grasps a half
//! turn apart about the approach, raised until the fingers clear the table), a re-grasp
//! through a staging pose when the tool starts far out or turned round, then the task motion
//! as tool-pose waypoints mapped through the measured grasp to TCP poses, solved by closed-form
//! IK on the branch nearest the previous step, timed within the joint speed limits, and
//! checked for collisions of every link and of the held tool against the table and the props.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Matrix3, Point3, Vector3};
use serde::Serialize;

use crate::collision::{Environment, Obstacle};
use crate::pose::Pose;
use crate::robot::ur::UrIk;
use crate::tool::Tool;

use super::SimError;
use super::task::{Layout, TOOL_START, TaskInstance, TaskKind, outward_yaw, polar};
use super::world::{Action, SimAssets, instance_environment, rigid_obstacles};

/// Start configuration of every episode (rad): the tool flange above the work area, pointing
/// down.
pub const HOME: [f64; 6] = [0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0];

/// Largest joint acceleration a plan asks for (rad/s²), half the simulator's default limit so
/// the arm tracks it closely.
pub const PLAN_ACCELERATION: f64 = 6.0;

/// Smallest gap kept between the fingertips and the table when grasping (m), as in the
/// pick-and-move demo.
pub use crate::demo::FINGERTIP_CLEARANCE;

/// One planned control step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanStep {
    /// Phase name.
    pub phase: &'static str,
    /// The action to send.
    pub action: Action,
    /// Where the plan expects the tool (`world_from_tool`).
    pub tool: Pose,
}

/// A whole planned episode.
#[derive(Debug, Clone, Serialize)]
pub struct Plan {
    /// The steps at the control rate.
    pub steps: Vec<PlanStep>,
    /// Phase names with their durations (s).
    pub phases: Vec<(String, f64)>,
    /// Whether the plan re-grasps through the staging pose.
    pub regrasp: bool,
}

/// Plans the expert episode of `instance`.
pub fn plan(assets: &SimAssets, instance: &TaskInstance, control_hz: f64) -> Result<Plan, SimError> {
    let tool = assets.tool(instance.tool)?;
    let mut p = Planner::new(assets, instance, tool, control_hz);
    p.push("home", HOME, OPEN)?;
    let start = instance.world_from_tool;
    let staging = staging_pose(tool);
    let regrasp = needs_regrasp(&start, &staging);
    let mut tool_pose = start;
    if regrasp {
        let grasp = p.pick(&tool_pose, instance.task)?;
        let above = Pose::from_translation(0.0, 0.0, 0.15) * staging * grasp.tool_from_tcp;
        let place = Pose::from_translation(0.0, 0.0, 0.004) * staging * grasp.tool_from_tcp;
        p.transfer("carry_to_staging", &above, &[place])?;
        p.cartesian_to("place", &[place], 0.15)?;
        p.gripper("release", grasp.width + 0.03, 0.5)?;
        p.release(Pose::from_translation(0.0, 0.0, 0.0) * staging);
        let up = Pose::from_translation(0.0, 0.0, 0.12) * place;
        p.cartesian_to("retreat", &[up], 0.3)?;
        tool_pose = staging;
    }
    let grasp = p.pick(&tool_pose, instance.task)?;
    match (&instance.layout, instance.task) {
        (Layout::Hammer { nail_head }, _) => hammer(&mut p, &grasp, nail_head)?,
        (
            Layout::Cup {
                bowl,
                rim_height,
                inner_radius,
            },
            _,
        ) => {
            // A few pour heights and lip positions, first that works.
            let mark = p.mark();
            let mut result = Err(p.fail("pour", "no variant"));
            for (height, offset) in [(0.18, 0.35), (0.23, 0.35), (0.14, 0.2), (0.28, 0.5)] {
                result = cup(&mut p, &grasp, bowl, *rim_height, *inner_radius, height, offset);
                if result.is_ok() {
                    break;
                }
                p.restore(mark);
            }
            result?
        }
        (
            Layout::Brush {
                region,
                sweep,
                half,
                line,
            },
            _,
        ) => brush(&mut p, &grasp, region, sweep, half, *line)?,
        (Layout::Screwdriver { head }, _) => screwdriver(&mut p, &grasp, head)?,
        (Layout::Knife { world_from_block, size }, _) => knife(&mut p, &grasp, world_from_block, size)?,
        (Layout::Spoon { container, surface, .. }, _) => spoon(&mut p, &grasp, container, *surface)?,
    }
    Ok(Plan {
        steps: p.steps,
        phases: p.phases,
        regrasp,
    })
}

/// Gripper fully open (m).
const OPEN: f64 = 0.14;

/// The nominal start pose the expert moves an awkwardly placed tool to.
pub fn staging_pose(tool: &Tool) -> Pose {
    let p = polar(TOOL_START.0, TOOL_START.1, 0.0);
    Pose::from_translation(p.x, p.y, 0.0)
        * Pose::from_axis_angle(&Vector3::z(), outward_yaw(&p))
        * tool.table_from_tool_rest
}

/// Whether the start pose is far out or turned round from the staging pose.
pub fn needs_regrasp(start: &Pose, staging: &Pose) -> bool {
    let far = start.translation().xy().norm() > 0.85;
    let heading = |p: &Pose| {
        let x = p.transform_vector(&Vector3::x());
        x.y.atan2(x.x)
    };
    let mut turn = (heading(start) - heading(staging)).abs() % (2.0 * PI);
    if turn > PI {
        turn = 2.0 * PI - turn;
    }
    far || turn > 90f64.to_radians()
}

/// How the gripper holds the tool.
#[derive(Debug, Clone, Copy)]
struct Grasp {
    /// `tool_from_tcp` as planned.
    tool_from_tcp: Pose,
    /// Handle width at the grasp (m).
    width: f64,
}

/// Where a plan stood, to go back to when an alternative fails.
#[derive(Debug, Clone, Copy)]
struct Mark {
    steps: usize,
    phases: usize,
    q: [f64; 6],
    tool_pose: Pose,
    gripper_command: f64,
}

struct Planner<'a> {
    assets: &'a SimAssets,
    instance: &'a TaskInstance,
    tool: &'a Tool,
    rate: f64,
    ik: &'a UrIk,
    env: Environment,
    /// Rigid obstacles for the held tool.
    tool_obstacles: Vec<(String, Pose, parry3d::shape::SharedShape)>,
    steps: Vec<PlanStep>,
    phases: Vec<(String, f64)>,
    q: [f64; 6],
    finger: f64,
    gripper_command: f64,
    held: Option<Pose>,
    tool_pose: Pose,
    /// Obstacles the held tool may touch in the current phase (the nail when striking).
    allowed_tool_contact: Vec<String>,
    /// Whether paths must end at rest (false for a strike, which the nail stops).
    end_at_rest: bool,
    /// Carry the held tool in Cartesian space only, keeping its orientation on the geodesic
    /// (the cup, which must not tilt while carried).
    keep_upright: bool,
}

impl<'a> Planner<'a> {
    fn new(assets: &'a SimAssets, instance: &'a TaskInstance, tool: &'a Tool, rate: f64) -> Self {
        // The same table and rigid props the simulator stops the arm at.
        let env = instance_environment(instance, assets.root_link());
        let tool_obstacles = rigid_obstacles(&env);
        Self {
            assets,
            instance,
            tool,
            rate,
            ik: &assets.ik,
            env,
            tool_obstacles,
            steps: Vec::new(),
            phases: Vec::new(),
            q: HOME,
            finger: 0.0,
            gripper_command: OPEN,
            held: None,
            tool_pose: instance.world_from_tool,
            allowed_tool_contact: Vec::new(),
            end_at_rest: true,
            keep_upright: instance.task == TaskKind::Cup,
        }
    }

    fn fail(&self, phase: &str, message: impl Into<String>) -> SimError {
        SimError::Plan {
            task: self.instance.task,
            seed: self.instance.seed,
            phase: phase.to_owned(),
            message: message.into(),
        }
    }

    fn time(&self) -> f64 {
        self.steps.len() as f64 / self.rate
    }

    /// Collision check of a configuration (with the tool where the plan has it).
    fn check(&self, phase: &str, q: &[f64; 6], finger: f64, tool: &Pose) -> Result<(), SimError> {
        let poses = self
            .assets
            .model
            .forward_kinematics(&self.assets.full_configuration(q, finger))?;
        let mut env = self.env.clone();
        if self.held.is_none() {
            env = env.with(Obstacle {
                name: "tool".into(),
                root_from_obstacle: *tool,
                shape: self.tool.shape.clone(),
                ignored_links: self.assets.finger_links().to_vec(),
            });
        }
        let mut contacts = self.assets.collider.self_collisions(&poses);
        contacts.extend(self.assets.collider.environment_collisions(&poses, &env));
        if let Some(c) = contacts.first() {
            return Err(self.fail(phase, format!("{} touches {} ({:.1} mm)", c.a, c.b, c.depth * 1e3)));
        }
        if self.held.is_some() {
            let pt = crate::collision::convert::pose_to_parry(tool);
            for (name, pose, shape) in &self.tool_obstacles {
                if self.allowed_tool_contact.contains(name) {
                    continue;
                }
                let po = crate::collision::convert::pose_to_parry(pose);
                if let Ok(Some(c)) = parry3d::query::contact(&pt, self.tool.shape.as_ref(), &po, shape.as_ref(), 0.0)
                    && -(c.dist as f64) > 0.0005
                {
                    return Err(self.fail(phase, format!("the tool enters {name} ({:.1} mm)", -c.dist * 1e3)));
                }
            }
        }
        Ok(())
    }

    fn push(&mut self, phase: &'static str, q: [f64; 6], gripper: f64) -> Result<(), SimError> {
        let limits = self.assets.model.dof_limits();
        for (i, l) in limits.iter().take(6).enumerate() {
            if !l.contains(q[i], 1e-9) {
                return Err(self.fail(phase, format!("joint {i} at {:.3} rad is outside its limits", q[i])));
            }
        }
        let tcp = self.ik.forward_kinematics(&q);
        let tool = match self.held {
            Some(tcp_from_tool) => tcp * tcp_from_tool,
            None => self.tool_pose,
        };
        self.check(phase, &q, self.finger, &tool)?;
        self.q = q;
        self.tool_pose = tool;
        self.gripper_command = gripper;
        self.steps.push(PlanStep {
            phase,
            action: Action {
                joint_targets: q,
                gripper,
            },
            tool,
        });
        Ok(())
    }

    fn phase_done(&mut self, phase: &str, start: f64) {
        self.phases.push((phase.to_owned(), self.time() - start));
    }

    /// Joint samples along `path` (τ ∈ [0, 1] → TCP pose), at least `min_duration` long and
    /// slowed down until every joint stays within 80% of its speed limit.
    fn solve_path(
        &self,
        phase: &str,
        path: &dyn Fn(f64) -> Pose,
        min_duration: f64,
        profile: &dyn Fn(f64) -> f64,
    ) -> Result<Vec<[f64; 6]>, SimError> {
        let limits = self.assets.model.dof_limits();
        let mut duration = min_duration.max(1.0 / self.rate);
        for _ in 0..6 {
            let n = (duration * self.rate).ceil() as usize;
            let mut q = self.q;
            let mut out = Vec::with_capacity(n);
            let mut fastest: f64 = 0.0;
            for k in 1..=n {
                let target = path(profile(k as f64 / n as f64));
                let solution = self
                    .ik
                    .solve_nearest(&target, &q)
                    .map_err(|e| self.fail(phase, format!("IK at step {k}/{n}: {e}")))?;
                for (i, (new, old)) in solution.q.iter().zip(&q).enumerate() {
                    let speed = (new - old).abs() * self.rate / limits.get(i).map_or(2.0, |l| l.velocity);
                    fastest = fastest.max(speed);
                }
                q = solution.q;
                out.push(q);
            }
            // Accelerations by finite differences, starting and ending at rest.
            let mut hardest: f64 = 0.0;
            let mut previous = self.q;
            let mut velocity = [0.0; 6];
            let rest = if self.end_at_rest { out.last() } else { None };
            for q in out.iter().chain(rest) {
                for i in 0..6 {
                    let v = (q[i] - previous[i]) * self.rate;
                    hardest = hardest.max((v - velocity[i]).abs() * self.rate);
                    velocity[i] = v;
                }
                previous = *q;
            }
            let accel = hardest / PLAN_ACCELERATION;
            if fastest <= 0.8 && accel <= 1.0 {
                return Ok(out);
            }
            duration *= (fastest / 0.7).max(accel.sqrt() * 1.1).max(1.2);
        }
        Err(self.fail(phase, "cannot keep within the joint speed limits"))
    }

    /// Cartesian move of the TCP through `waypoints` (geodesic, quintic timing per segment).
    fn cartesian_to(&mut self, phase: &'static str, waypoints: &[Pose], speed: f64) -> Result<(), SimError> {
        let start = self.time();
        for to in waypoints {
            let from = self.ik.forward_kinematics(&self.q);
            let length = from.translation_distance(to) + 0.15 * from.rotation_distance_deg(to).to_radians();
            let duration = (1.875 * length / speed).max(0.3);
            let to = *to;
            let qs = self.solve_path(phase, &|s| from.interpolate(&to, s), duration, &smooth)?;
            for q in qs {
                self.push(phase, q, self.gripper_command)?;
            }
        }
        self.phase_done(phase, start);
        Ok(())
    }

    /// Moves the held tool to `goal` (a TCP pose): a joint-space move to `goal` raised to a safe
    /// height, on the IK branch from which Cartesian moves to `goal` and on through `lookahead`
    /// stay collision-free and within limits (nearest such branch to the current joints), then
    /// down to `goal` in Cartesian space.
    fn transfer(&mut self, phase: &'static str, goal: &Pose, lookahead: &[Pose]) -> Result<(), SimError> {
        let g = goal.translation();
        let via = Pose::from_parts(Vector3::new(g.x, g.y, (g.z + 0.12).max(0.32)), goal.rotation());
        let mut candidates = self.ik.solve_all(&via, &self.q);
        candidates.sort_by(|a, b| {
            let d = |q: &[f64; 6]| (0..6).map(|i| (q[i] - self.q[i]).abs()).sum::<f64>();
            d(&a.q).total_cmp(&d(&b.q))
        });
        let mut last = self.fail(phase, "no IK solution at the goal");
        for candidate in candidates {
            if candidate.wrist_singular {
                continue;
            }
            // Check the branch: via, goal and the lookahead poses, following it.
            let mut q = candidate.q;
            let mut feasible = self.check_held(phase, &q);
            for pose in std::iter::once(goal).chain(lookahead) {
                if feasible.is_err() {
                    break;
                }
                feasible = match self.ik.solve_nearest(pose, &q) {
                    Ok(s) if (0..6).all(|i| (s.q[i] - q[i]).abs() < 1.2) => {
                        q = s.q;
                        self.check_held(phase, &q)
                    }
                    Ok(_) => Err(self.fail(phase, "the branch flips on the way")),
                    Err(e) => Err(self.fail(phase, e.to_string())),
                };
            }
            if let Err(e) = feasible {
                last = e;
                continue;
            }
            let mark = self.mark();
            let moved = self
                .joint_to_configuration(phase, candidate.q, 0.5)
                .and_then(|()| self.cartesian_to(phase, &[*goal], 0.25))
                .and_then(|()| self.check_upright(phase, mark.steps));
            match moved {
                Ok(()) => return Ok(()),
                Err(e) => {
                    self.restore(mark);
                    last = e;
                }
            }
        }
        if self.keep_upright {
            // No branch carries it level in joint space: stay on this one, in Cartesian space.
            let mark = self.mark();
            match self.cartesian_to(phase, &[via, *goal], 0.25) {
                Ok(()) => return Ok(()),
                Err(e) => {
                    self.restore(mark);
                    last = e;
                }
            }
        }
        Err(last)
    }

    /// With [`Planner::keep_upright`], fails when a step from `from` on tilts the held tool
    /// more than 20° from its upright pose.
    fn check_upright(&self, phase: &str, from: usize) -> Result<(), SimError> {
        if !self.keep_upright || self.held.is_none() {
            return Ok(());
        }
        for step in self.steps.iter().skip(from) {
            let up = step.tool.transform_vector(&Vector3::z());
            if up.z < 20f64.to_radians().cos() {
                return Err(self.fail(
                    phase,
                    format!("the tool tilts {:.0}°", up.z.clamp(-1.0, 1.0).acos().to_degrees()),
                ));
            }
        }
        Ok(())
    }

    /// Collision check of arm angles `q` with the held tool where they put it.
    fn check_held(&self, phase: &str, q: &[f64; 6]) -> Result<(), SimError> {
        let tcp = self.ik.forward_kinematics(q);
        let tool = match self.held {
            Some(tcp_from_tool) => tcp * tcp_from_tool,
            None => self.tool_pose,
        };
        self.check(phase, q, self.finger, &tool)
    }

    fn mark(&self) -> Mark {
        Mark {
            steps: self.steps.len(),
            phases: self.phases.len(),
            q: self.q,
            tool_pose: self.tool_pose,
            gripper_command: self.gripper_command,
        }
    }

    fn restore(&mut self, mark: Mark) {
        self.steps.truncate(mark.steps);
        self.phases.truncate(mark.phases);
        self.q = mark.q;
        self.tool_pose = mark.tool_pose;
        self.gripper_command = mark.gripper_command;
    }

    /// Joint-space move to `target` with quintic timing, its duration set by the slowest joint.
    fn joint_to_configuration(
        &mut self,
        phase: &'static str,
        target: [f64; 6],
        speed_fraction: f64,
    ) -> Result<(), SimError> {
        let start_time = self.time();
        let start = self.q;
        let limits = self.assets.model.dof_limits();
        let duration = (0..6)
            .map(|i| {
                1.875 * (target[i] - start[i]).abs() / (limits.get(i).map_or(2.0, |l| l.velocity) * speed_fraction)
            })
            .fold(0.4_f64, f64::max);
        let n = (duration * self.rate).ceil() as usize;
        for k in 1..=n {
            let s = smooth(k as f64 / n as f64);
            let q = std::array::from_fn(|i| start[i] + s * (target[i] - start[i]));
            self.push(phase, q, self.gripper_command)?;
        }
        self.phase_done(phase, start_time);
        Ok(())
    }

    /// Joint-space move to the configuration nearest the current one that reaches `tcp`.
    fn joint_to(&mut self, phase: &'static str, tcp: &Pose, speed_fraction: f64) -> Result<(), SimError> {
        let target = self
            .ik
            .solve_nearest(tcp, &self.q)
            .map_err(|e| self.fail(phase, format!("IK of the goal: {e}")))?
            .q;
        self.joint_to_configuration(phase, target, speed_fraction)
    }

    /// The tool follows `path` (τ → `world_from_tool`) with the given timing profile.
    fn tool_path(
        &mut self,
        phase: &'static str,
        path: &dyn Fn(f64) -> Pose,
        duration: f64,
        profile: &dyn Fn(f64) -> f64,
    ) -> Result<(), SimError> {
        let start = self.time();
        let Some(tcp_from_tool) = self.held else {
            return Err(self.fail(phase, "the tool is not held"));
        };
        let tool_from_tcp = tcp_from_tool.inverse();
        let qs = self.solve_path(phase, &|s| path(s) * tool_from_tcp, duration, profile)?;
        for q in qs {
            self.push(phase, q, self.gripper_command)?;
        }
        self.phase_done(phase, start);
        Ok(())
    }

    fn gripper(&mut self, phase: &'static str, width: f64, duration: f64) -> Result<(), SimError> {
        let start = self.time();
        let n = (duration * self.rate).ceil() as usize;
        for _ in 0..n {
            self.push(phase, self.q, width)?;
        }
        self.phase_done(phase, start);
        Ok(())
    }

    fn wait(&mut self, phase: &'static str, duration: f64) -> Result<(), SimError> {
        self.gripper(phase, self.gripper_command, duration)
    }

    fn release(&mut self, tool_at_rest: Pose) {
        self.held = None;
        self.finger = 0.0;
        self.tool_pose = tool_at_rest;
    }

    /// Grasp candidates for `task` in the tool frame (`tool_from_tcp`).
    fn grasp_candidates(&self, task: TaskKind) -> Vec<Pose> {
        let base = match task {
            // The mug by its rim, beside the pour lip (one finger inside): the handle grasp
            // of the catalog has the wrist at table height.
            TaskKind::Cup => vec![
                Pose::from_translation(0.0, 0.038, 0.082) * Pose::from_axis_angle(&Vector3::x(), PI),
                Pose::from_translation(0.0, -0.038, 0.082) * Pose::from_axis_angle(&Vector3::x(), PI),
            ],
            // The screwdriver tilted 45° towards its tip about the closing direction, so that
            // the approach stays 45° from its axis: turning it about a vertical axis then
            // never brings the wrist to its singularity.
            TaskKind::Screwdriver => {
                vec![self.tool.tool_from_grasp * Pose::from_axis_angle(&Vector3::y(), 45f64.to_radians())]
            }
            _ => vec![self.tool.tool_from_grasp],
        };
        base.into_iter()
            .flat_map(|g| [g, g * Pose::from_axis_angle(&Vector3::z(), PI)])
            .collect()
    }

    /// Picks the tool lying at `world_from_tool`: approach, descend, close, lift.
    fn pick(&mut self, world_from_tool: &Pose, task: TaskKind) -> Result<Grasp, SimError> {
        let g = self.assets.gripper;
        let home_tcp = self.ik.forward_kinematics(&self.q);
        let mut best: Option<(f64, Pose, f64)> = None;
        let mut last_error = String::from("no grasp candidate");
        for tool_from_grasp in self.grasp_candidates(task) {
            let width = if task == TaskKind::Cup {
                0.004
            } else {
                self.tool.grasp_width_m
            };
            let closed = g.angle_for_width(width);
            let mut grasp = *world_from_tool * tool_from_grasp;
            // Raise until the fingertips clear the table.
            let approach = grasp.transform_vector(&Vector3::z());
            let tip_reach = g.fingertip_beyond_tcp(closed) * -approach.z;
            let tip_height = grasp.translation().z - tip_reach;
            if approach.z < -0.5 && tip_height < FINGERTIP_CLEARANCE {
                grasp = Pose::from_translation(0.0, 0.0, FINGERTIP_CLEARANCE - tip_height) * grasp;
            }
            let Ok(at) = self.ik.solve_nearest(&grasp, &self.q) else {
                last_error = "grasp unreachable".into();
                continue;
            };
            let mut deepest: Option<f64> = None;
            for fraction in [0.25, 0.5, 0.75, 1.0] {
                let poses = self
                    .assets
                    .model
                    .forward_kinematics(&self.assets.full_configuration(&at.q, closed * fraction))?;
                for c in self.assets.collider.environment_collisions(&poses, &self.env) {
                    deepest = Some(deepest.map_or(c.depth, |d| d.max(c.depth)));
                }
            }
            if let Some(depth) = deepest {
                grasp = Pose::from_translation(0.0, 0.0, depth + FINGERTIP_CLEARANCE) * grasp;
            }
            let cost = grasp.rotation_distance_deg(&home_tcp)
                + 30.0 * (0..6).map(|i| (at.q[i] - self.q[i]).abs()).sum::<f64>();
            if best.is_none_or(|b| cost < b.0) {
                best = Some((cost, grasp, width));
            }
        }
        let Some((_, grasp, width)) = best else {
            return Err(self.fail("approach", last_error));
        };
        let approach = grasp.transform_vector(&Vector3::z());
        let offset = |p: &Pose, v: Vector3<f64>| Pose::from_parts(p.translation() + v, p.rotation());
        let pre = offset(&grasp, -approach * 0.1);
        let pre_width = if task == TaskKind::Cup {
            0.035
        } else {
            (width + 0.05).min(OPEN)
        };
        self.gripper_command = pre_width;
        self.joint_to("approach", &pre, 0.6)?;
        self.cartesian_to("descend", &[grasp], 0.15)?;
        self.gripper("close", 0.0, 0.5)?;
        self.finger = g.angle_for_width(width);
        let tcp = self.ik.forward_kinematics(&self.q);
        let tcp_from_tool = tcp.inverse() * *world_from_tool;
        self.held = Some(tcp_from_tool);
        self.wait("close", 0.15)?;
        let lift = offset(&grasp, Vector3::z() * 0.2);
        self.cartesian_to("lift", &[lift], 0.25)?;
        Ok(Grasp {
            tool_from_tcp: tcp_from_tool.inverse(),
            width,
        })
    }
}

/// Quintic time scaling (zero velocity and acceleration at both ends).
fn smooth(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

fn linear(tau: f64) -> f64 {
    tau.clamp(0.0, 1.0)
}

/// A rotation with the given columns (x, y, z axes in the world).
fn frame(x: Vector3<f64>, y: Vector3<f64>, z: Vector3<f64>, origin: Vector3<f64>) -> Pose {
    Pose::from_rotation_matrix(origin, &Matrix3::from_columns(&[x, y, z]))
}

/// Horizontal unit vector pointing away from the base at `p`, and the tangential one (up × r).
fn radial(p: &Point3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let r = Vector3::new(p.x, p.y, 0.0).try_normalize(1e-9).unwrap_or(-Vector3::x());
    (r, Vector3::z().cross(&r))
}

fn hammer(p: &mut Planner<'_>, grasp: &Grasp, nail: &Point3<f64>) -> Result<(), SimError> {
    let (_, t) = radial(nail);
    // Face down on the nail, the handle tangential (the approach then points outward).
    let up = Vector3::z();
    let tool_rotation = frame(t, up.cross(&t), up, Vector3::zeros());
    let tool_at = |face: Point3<f64>| {
        let world_from_tool = Pose::from_parts(Vector3::zeros(), tool_rotation.rotation());
        let face_in_world = world_from_tool.transform_point(&Point3::from(p.tool.tool_from_function.translation()));
        Pose::from_parts(face.coords - face_in_world.coords, tool_rotation.rotation())
    };
    let raised = tool_at(nail + up * 0.12);
    let struck = tool_at(*nail);
    p.transfer(
        "to_nail",
        &(raised * grasp.tool_from_tcp),
        &[struck * grasp.tool_from_tcp],
    )?;
    p.wait("aim", 0.2)?;
    // Strike: accelerate, then through the head at constant speed (the nail stops it).
    let depth = 0.12 + 0.02;
    let v = 0.7;
    let accel = 5.0;
    let accel_distance = v * v / (2.0 * accel);
    let total_time = accel_distance / v * 2.0 + (depth - accel_distance) / v;
    let profile = move |tau: f64| {
        let t = tau * total_time;
        let ta = v / accel;
        let s = if t < ta {
            0.5 * accel * t * t
        } else {
            accel_distance + v * (t - ta)
        };
        s / depth
    };
    p.allowed_tool_contact = vec!["nail".into(), "nail_block".into()];
    p.end_at_rest = false;
    let from = raised;
    let to = tool_at(nail - up * 0.02);
    p.tool_path("strike", &|s| from.interpolate(&to, s), total_time, &profile)?;
    p.end_at_rest = true;
    p.wait("strike", 0.15)?;
    let back = tool_at(nail + up * 0.1);
    let here = p.tool_pose;
    p.tool_path("lift", &|s| here.interpolate(&back, s), 0.6, &smooth)?;
    p.allowed_tool_contact.clear();
    p.wait("done", 0.3)
}

fn cup(
    p: &mut Planner<'_>,
    grasp: &Grasp,
    bowl: &Point3<f64>,
    rim: f64,
    inner: f64,
    height: f64,
    offset: f64,
) -> Result<(), SimError> {
    let (r, t) = radial(bowl);
    let up = Vector3::z();
    // Pour lip towards the base: x_tool outward, so the cup tilts about the tangential axis
    // and the wrist stays in the arm's plane.
    let lip = Point3::from(bowl.coords + r * (offset * inner) + up * (rim + height));
    let function = p.tool.tool_from_function;
    let upright = |lip_at: Point3<f64>| {
        let rotation = frame(r, up.cross(&r), up, Vector3::zeros());
        let lip_in_tool = function.translation();
        Pose::from_parts(lip_at.coords - rotation.rotation() * lip_in_tool, rotation.rotation())
    };
    let before = upright(lip);
    // Tilt about the lip (its tangential axis) by 115°.
    let pivot = lip;
    let tilt = |angle: f64| {
        let turn = Pose::from_translation(pivot.x, pivot.y, pivot.z)
            * Pose::from_axis_angle(&t, -angle)
            * Pose::from_translation(-pivot.x, -pivot.y, -pivot.z);
        turn * before
    };
    let angle = 115f64.to_radians();
    let ahead: Vec<Pose> = (1..=12)
        .map(|k| tilt(angle * k as f64 / 12.0) * grasp.tool_from_tcp)
        .collect();
    p.transfer("carry", &(before * grasp.tool_from_tcp), &ahead)?;
    p.tool_path("pour", &|s| tilt(s * angle), 1.6, &smooth)?;
    p.wait("pour", 0.9)?;
    p.tool_path("unpour", &|s| tilt((1.0 - s) * angle), 1.4, &smooth)?;
    p.wait("done", 0.3)
}

fn brush(
    p: &mut Planner<'_>,
    grasp: &Grasp,
    region: &Point3<f64>,
    sweep: &Vector3<f64>,
    half: &[f64; 2],
    line: f64,
) -> Result<(), SimError> {
    let up = Vector3::z();
    let (r, _) = radial(region);
    // Bristles down, broadside to the sweep, the handle towards the base.
    let x = (r - sweep * r.dot(sweep)).normalize();
    let rotation = frame(x, up.cross(&x), up, Vector3::zeros());
    let function = p.tool.tool_from_function;
    let tool_at = |bristles: Point3<f64>| {
        Pose::from_parts(
            bristles.coords - rotation.rotation() * function.translation(),
            rotation.rotation(),
        )
    };
    let height = 0.004;
    let start = region - sweep * (half[0] + 0.07) + up * height;
    let end = region + sweep * (line + 0.07) + up * height;
    let above = tool_at(start + up * 0.06);
    let down = tool_at(start);
    let stroke = tool_at(end);
    p.transfer(
        "to_debris",
        &(above * grasp.tool_from_tcp),
        &[down * grasp.tool_from_tcp, stroke * grasp.tool_from_tcp],
    )?;
    let here = p.tool_pose;
    p.tool_path("lower", &|s| here.interpolate(&down, s), 0.6, &smooth)?;
    let length = (end - start).norm();
    p.tool_path("sweep", &|s| down.interpolate(&stroke, s), length / 0.12, &smooth)?;
    let lifted = tool_at(end + up * 0.08);
    p.tool_path("lift", &|s| stroke.interpolate(&lifted, s), 0.6, &smooth)?;
    p.wait("done", 0.3)
}

fn screwdriver(p: &mut Planner<'_>, grasp: &Grasp, head: &Point3<f64>) -> Result<(), SimError> {
    let (r, _) = radial(head);
    let down = -Vector3::z();
    // Tip down on the screw; the handle's z axis inward at the middle of the turn.
    let turn_total = 200f64.to_radians();
    let function = p.tool.tool_from_function;
    let tool_at = |tip: Point3<f64>, twist: f64| {
        let z0 = -r;
        let z = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(down), twist) * z0;
        let x = down;
        let rotation = frame(x, z.cross(&x), z, Vector3::zeros());
        Pose::from_parts(
            tip.coords - rotation.rotation() * function.translation(),
            rotation.rotation(),
        )
    };
    let engaged = head + Vector3::z() * 0.0015;
    let start_twist = -turn_total / 2.0;
    let above = tool_at(engaged + Vector3::z() * 0.06, start_twist);
    let ahead: Vec<Pose> = (0..=8)
        .map(|k| tool_at(engaged, start_twist + turn_total * k as f64 / 8.0) * grasp.tool_from_tcp)
        .collect();
    p.transfer("to_screw", &(above * grasp.tool_from_tcp), &ahead)?;
    let on = tool_at(engaged, start_twist);
    let here = p.tool_pose;
    p.tool_path("engage", &|s| here.interpolate(&on, s), 0.8, &smooth)?;
    p.tool_path(
        "turn",
        &|s| tool_at(engaged, start_twist + s * turn_total),
        4.0,
        &smooth,
    )?;
    let end = tool_at(engaged, start_twist + turn_total);
    let lifted = tool_at(engaged + Vector3::z() * 0.06, start_twist + turn_total);
    p.tool_path("lift", &|s| end.interpolate(&lifted, s), 0.6, &smooth)?;
    p.wait("done", 0.3)
}

fn knife(p: &mut Planner<'_>, grasp: &Grasp, world_from_block: &Pose, size: &[f64; 3]) -> Result<(), SimError> {
    let up = Vector3::z();
    let block_x = world_from_block.transform_vector(&Vector3::x());
    // Blade in the cut plane (normal = the block's long axis, outward); edge down, level.
    let r = Vector3::new(block_x.x, block_x.y, 0.0).normalize();
    let y = -r;
    let x = y.cross(&up);
    let rotation = frame(x, y, up, Vector3::zeros());
    let function = p.tool.tool_from_function;
    let centre = world_from_block.transform_point(&Point3::new(0.0, 0.0, 0.0));
    // Put the middle of the straight edge 2 cm towards the tip from the block's centre line,
    // so the edge's inner part crosses the whole block.
    let edge_at = |height: f64, along: f64| {
        let origin = centre + x * along + up * height;
        Pose::from_parts(
            origin.coords - rotation.rotation() * function.translation(),
            rotation.rotation(),
        )
    };
    let top = size[2];
    let bottom = 0.1 * size[2];
    let above = edge_at(top + 0.05, 0.0);
    let ahead = [
        edge_at(top + 0.01, 0.0) * grasp.tool_from_tcp,
        edge_at(bottom, 0.0) * grasp.tool_from_tcp,
    ];
    p.transfer("to_block", &(above * grasp.tool_from_tcp), &ahead)?;
    let over = edge_at(top + 0.01, 0.0);
    let here = p.tool_pose;
    p.tool_path("lower", &|s| here.interpolate(&over, s), 0.6, &smooth)?;
    // Slice down with two sawing strokes along the edge.
    p.tool_path(
        "slice",
        &|s| {
            let height = top + 0.01 - s * (top + 0.01 - bottom);
            edge_at(height, 0.015 * (2.0 * PI * s).sin())
        },
        2.4,
        &linear,
    )?;
    let end = edge_at(bottom, 0.0);
    let lifted = edge_at(top + 0.05, 0.0);
    p.tool_path("lift", &|s| end.interpolate(&lifted, s), 0.8, &smooth)?;
    p.wait("done", 0.3)
}

fn spoon(p: &mut Planner<'_>, grasp: &Grasp, container: &Point3<f64>, surface: f64) -> Result<(), SimError> {
    let (r, t) = radial(container);
    let up = Vector3::z();
    let function = p.tool.tool_from_function;
    // The bowl's lowest point at `at`, tipped down by `pitch` (rad) about the tangential axis.
    let tool_at = |at: Point3<f64>, pitch: f64| {
        let level = frame(r, up.cross(&r), up, Vector3::zeros());
        let rotation = Pose::from_axis_angle(&t, pitch) * level;
        Pose::from_parts(
            at.coords - rotation.rotation() * function.translation(),
            rotation.rotation(),
        )
    };
    let pitch = 40f64.to_radians();
    let entry = container + r * 0.03 + up * (surface + 0.05);
    let dip = container + r * 0.02 + up * (surface - 0.012);
    let ahead = [tool_at(dip, pitch) * grasp.tool_from_tcp];
    p.transfer("to_container", &(tool_at(entry, pitch) * grasp.tool_from_tcp), &ahead)?;
    let here = p.tool_pose;
    let dipped = tool_at(dip, pitch);
    p.tool_path("dip", &|s| here.interpolate(&dipped, s), 0.8, &smooth)?;
    // Drag through the rice, then lift, levelling the bowl as it rises over the rim.
    let scoop_to = container - r * 0.01 + up * (surface + 0.005);
    let scooped = tool_at(scoop_to, 25f64.to_radians());
    p.tool_path("scoop", &|s| dipped.interpolate(&scooped, s), 1.0, &smooth)?;
    let top = container - r * 0.02 + up * (surface + 0.12);
    p.tool_path(
        "lift",
        &|s| tool_at(scoop_to + (top - scoop_to) * s, 25f64.to_radians() * (1.0 - s)),
        1.0,
        &smooth,
    )?;
    p.wait("hold", 0.9)
}
