//! The simulated work cell: the UR10e + 2F-140 following joint targets within its speed and
//! acceleration limits at 500 Hz, the tool (lying, grasped, falling), the props, the debris and
//! the two cameras.
//!
//! # Dynamics
//! - Commands arrive at the control rate (30 Hz): joint targets for the end of the control
//!   period and a gripper opening. Like UR's `servoj`, the controller interpolates linearly from
//!   the previous target and each joint follows that reference at the physics rate within its
//!   speed limit (from the URDF) and [`SimConfig::joint_acceleration`], decelerating in time
//!   (`|v| ≤ √(2 a |error|)`), so a jump in the targets is never teleported.
//! - A substep whose new configuration would put a robot link or the held tool into the table
//!   or a rigid prop deeper than [`SimConfig::contact_tolerance`] is refused: the arm stops
//!   there (velocity zero), as a UR's protective stop would, and the refusal is counted.
//! - Grasp: while the fingers close, each finger pad is tested against the tool's parry shape;
//!   when both pads touch it, the fingers stop and the tool is attached at the offset measured
//!   at that instant (`tcp_from_tool`). Opening the fingers by more than 5 mm releases it; it
//!   then falls under gravity until it touches the table or a prop and settles quasi-statically
//!   (onto its stable rest orientation at the same heading when it lands within 30° of it).
//! - Debris particles are pushed out of the task's pusher box (the brush's bristles) along the
//!   box's horizontal motion, when the box reaches down to them.

use std::sync::Arc;

use nalgebra::{Point3, UnitQuaternion, Vector3};
use parry3d::query;
use parry3d::shape::SharedShape;
use serde::{Deserialize, Serialize};

use crate::collision::{CollisionFilter, Environment, Obstacle, RobotCollider, convert};
use crate::episode::Intrinsics;
use crate::mesh::TriMesh;
use crate::pose::Pose;
use crate::render::{Camera, Frame, ObjectId, Renderer, Scene};
use crate::robot::RobotModel;
use crate::robot::gripper::{DRIVEN_JOINT, Robotiq2F140};
use crate::robot::ur::{UrIk, UrParams};
use crate::tool::{Tool, ToolLibrary};

use super::SimError;
use super::props::{PropBehaviour, colours};
use super::task::{TaskInstance, TaskMonitor, TaskStatus};

/// Instance id of the tool in rendered masks.
pub const TOOL_INSTANCE: u16 = 1;
/// First instance id of robot links in rendered masks.
pub const ROBOT_INSTANCE: u16 = 10;
/// First instance id of props in rendered masks.
pub const PROP_INSTANCE: u16 = 100;
/// Instance id of the table in rendered masks.
pub const TABLE_INSTANCE: u16 = PROP_INSTANCE - 1;
/// Instance id of debris particles.
pub const DEBRIS_INSTANCE: u16 = 200;
/// Edge of a debris particle (a cube, m).
pub const DEBRIS_SIZE: f64 = 0.008;

/// A camera of the work cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Name: topics are `/camera/<name>/…`.
    pub name: String,
    /// Optical centre in the world (m).
    pub eye: [f64; 3],
    /// Point it looks at (m).
    pub target: [f64; 3],
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
}

impl CameraSpec {
    /// The render camera with D435 intrinsics at the spec's resolution.
    pub fn camera(&self) -> Result<Camera, SimError> {
        let eye = Point3::from(self.eye);
        let target = Point3::from(self.target);
        Camera::look_at(Intrinsics::d435(self.width, self.height), eye, target, Vector3::z()).map_err(|e| {
            SimError::Config {
                field: format!("cameras.{}", self.name),
                message: e.to_string(),
            }
        })
    }
}

/// Settings of the simulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Internal integration rate (Hz), at least: each control period is integrated in equal
    /// substeps no longer than `1 / physics_hz`.
    pub physics_hz: f64,
    /// Rate at which actions are applied (Hz).
    pub control_hz: f64,
    /// Joint acceleration limit (rad/s²), all arm joints.
    pub joint_acceleration: f64,
    /// Speed of the gripper's opening (m/s; the 2F-140 does 30–250 mm/s).
    pub gripper_speed: f64,
    /// Penetration refused for robot links and the held tool (m).
    pub contact_tolerance: f64,
    /// The cameras (a front and a side view by default).
    pub cameras: Vec<CameraSpec>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            physics_hz: 500.0,
            control_hz: 30.0,
            joint_acceleration: 12.0,
            gripper_speed: 0.15,
            contact_tolerance: 0.001,
            cameras: default_cameras(640, 480),
        }
    }
}

/// The front and side D435 views of the task area at `width × height`.
pub fn default_cameras(width: u32, height: u32) -> Vec<CameraSpec> {
    vec![
        CameraSpec {
            name: "front".into(),
            eye: [-1.95, 0.1, 1.05],
            target: [-0.55, 0.0, 0.3],
            width,
            height,
        },
        CameraSpec {
            name: "side".into(),
            eye: [-0.6, -1.6, 0.9],
            target: [-0.55, 0.0, 0.3],
            width,
            height,
        },
    ]
}

impl SimConfig {
    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<(), SimError> {
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(SimError::Config {
                    field: field.into(),
                    message: format!("must be positive, got {v}"),
                })
            }
        };
        positive("physics_hz", self.physics_hz)?;
        positive("control_hz", self.control_hz)?;
        positive("joint_acceleration", self.joint_acceleration)?;
        positive("gripper_speed", self.gripper_speed)?;
        positive("contact_tolerance", self.contact_tolerance)?;
        if self.physics_hz < self.control_hz {
            return Err(SimError::Config {
                field: "physics_hz".into(),
                message: format!(
                    "must be at least control_hz ({}), got {}",
                    self.control_hz, self.physics_hz
                ),
            });
        }
        for (i, c) in self.cameras.iter().enumerate() {
            if c.width == 0 || c.height == 0 || c.width > 4096 || c.height > 4096 {
                return Err(SimError::Config {
                    field: format!("cameras[{i}].width/height"),
                    message: format!("must be 1..=4096, got {}x{}", c.width, c.height),
                });
            }
            c.camera()?;
        }
        Ok(())
    }

    /// The longest physics substep (s).
    pub fn physics_dt(&self) -> f64 {
        1.0 / self.physics_hz
    }

    /// Seconds per control step.
    pub fn control_dt(&self) -> f64 {
        1.0 / self.control_hz
    }
}

/// What a policy sends each control step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Action {
    /// Arm joint targets for the end of this control period (rad).
    pub joint_targets: [f64; 6],
    /// Gripper opening command (m, 0 = closed, 0.14 = open).
    pub gripper: f64,
}

/// Everything shared by all worlds: the robot model and its collision shapes, the IK, the
/// gripper and the tools. Build once, share by `Arc` across threads.
pub struct SimAssets {
    /// The UR10e + 2F-140 model.
    pub model: RobotModel,
    /// Its collision shapes.
    pub collider: RobotCollider,
    /// Closed-form IK to the gripper's TCP.
    pub ik: UrIk,
    /// The gripper's linkage.
    pub gripper: Robotiq2F140,
    /// The tools.
    pub library: ToolLibrary,
    /// Render meshes per link (link index, mesh in the link frame, colour).
    link_meshes: Vec<(usize, TriMesh, [u8; 3])>,
    /// Index of the gripper's driven joint among the model's DoFs.
    finger_dof: usize,
    /// Links the free tool is not checked against (the fingers, which touch it to grasp).
    finger_links: Vec<String>,
    /// Root link name (the base, standing on the table).
    root_link: String,
}

impl std::fmt::Debug for SimAssets {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimAssets")
            .field("robot", &self.model.name)
            .field("tools", &self.library.len())
            .finish()
    }
}

impl SimAssets {
    /// Loads the project's UR10e + 2F-140 and the built-in tools.
    pub fn load() -> Result<Arc<Self>, SimError> {
        let model = RobotModel::from_urdf_file(crate::assets::ur10e_urdf())?;
        Self::new(model, ToolLibrary::try_builtin()?)
    }

    /// Assets from a robot model (the UR10e + 2F-140 description) and a tool library.
    pub fn new(model: RobotModel, library: ToolLibrary) -> Result<Arc<Self>, SimError> {
        let gripper = Robotiq2F140::default();
        let finger_dof = model.dof_index(DRIVEN_JOINT)?;
        let collider = RobotCollider::new(&model, &CollisionFilter::ur10e_2f140())?;
        let ik = UrIk::with_tcp(UrParams::UR10E, Pose::from_translation(0.0, 0.0, gripper.tcp_height()));
        let mut link_meshes = Vec::new();
        for (i, link) in model.links.iter().enumerate() {
            let mut merged = TriMesh::default();
            let mut colour = [90, 96, 104];
            for visual in &link.visuals {
                let mesh = visual.geometry.mesh().map_err(|e| SimError::Prop {
                    name: format!("robot link '{}'", link.name),
                    message: e.to_string(),
                })?;
                merged.append(&mesh.transformed(&visual.link_from_shape));
                if let Some(rgba) = visual.rgba {
                    colour = [0, 1, 2].map(|k| (rgba[k].clamp(0.0, 1.0) * 255.0).round() as u8);
                }
            }
            if !merged.triangles.is_empty() {
                link_meshes.push((i, merged, colour));
            }
        }
        let finger_links = finger_links(&model);
        let root_link = model.links[model.root].name.clone();
        Ok(Arc::new(Self {
            model,
            collider,
            ik,
            gripper,
            library,
            link_meshes,
            finger_dof,
            finger_links,
            root_link,
        }))
    }

    /// The tool of a category, or an error naming it.
    pub fn tool(&self, category: crate::tool::ToolCategory) -> Result<&Tool, SimError> {
        self.library
            .get(category)
            .ok_or_else(|| SimError::UnknownTool(category.to_string()))
    }

    /// Links the free tool is not checked against (the fingers, which touch it to grasp).
    pub fn finger_links(&self) -> &[String] {
        &self.finger_links
    }

    /// Render meshes per link: (link index in the model, mesh in the link frame, colour).
    pub fn link_meshes(&self) -> &[(usize, TriMesh, [u8; 3])] {
        &self.link_meshes
    }

    /// Name of the robot's root link (the base, standing on the table).
    pub fn root_link(&self) -> &str {
        &self.root_link
    }

    /// All of the model's joint positions for arm angles `q` and gripper angle `finger`.
    pub fn full_configuration(&self, q: &[f64; 6], finger: f64) -> Vec<f64> {
        let mut full = vec![0.0; self.model.dof_limits().len()];
        full[..6].copy_from_slice(q);
        if let Some(f) = full.get_mut(self.finger_dof) {
            *f = finger;
        }
        full
    }
}

/// The gripper's finger and knuckle links.
fn finger_links(model: &RobotModel) -> Vec<String> {
    model
        .links
        .iter()
        .filter(|l| l.name.contains("knuckle") || l.name.contains("finger"))
        .map(|l| l.name.clone())
        .collect()
}

/// The table as the simulator and the expert see it: top at z = 0, 2.4 × 2.0 m.
pub fn table_environment(root_link: &str) -> Environment {
    Environment::default().with_table(0.0, [-0.4, 0.0], [2.4, 2.0], root_link)
}

/// The tool's state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ToolState {
    /// Lying still (on the table or a prop).
    Resting,
    /// Held by the gripper at `tcp_from_tool`.
    Held {
        /// Offset measured when the fingers closed on it.
        tcp_from_tool: Pose,
    },
    /// Falling after release, at this vertical speed (m/s, negative down).
    Falling {
        /// Vertical velocity.
        vz: f64,
    },
}

/// A box in the tool frame that pushes debris (the brush's bristles).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pusher {
    /// Box centre in the tool frame.
    pub centre_in_tool: [f64; 3],
    /// Half extents along the tool axes.
    pub half_extents: [f64; 3],
}

/// One physics substep as the task monitor sees it.
#[derive(Debug, Clone, Copy)]
pub struct Substep<'a> {
    /// Time (s).
    pub t: f64,
    /// Seconds since the previous substep.
    pub dt: f64,
    /// `world_from_tool` now.
    pub tool: Pose,
    /// `world_from_tool` at the previous substep.
    pub tool_before: Pose,
    /// Whether the gripper holds the tool.
    pub held: bool,
    /// The rigid prop that stopped the held tool this substep, if any (the nail when struck).
    pub blocked_by: Option<&'a str>,
    /// Debris particle centres.
    pub particles: &'a [Point3<f64>],
}

/// Counters of one episode.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct WorldCounters {
    /// Physics substeps run.
    pub substeps: u64,
    /// Control steps run.
    pub control_steps: u64,
    /// Substeps refused because a robot link would enter the table or a prop.
    pub robot_blocked: u64,
    /// Substeps refused because the held tool would enter the table or a rigid prop.
    pub tool_blocked: u64,
    /// Grasps made.
    pub grasps: u64,
    /// Releases.
    pub releases: u64,
}

/// The robot and tool at one control step (ground truth of the simulator).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotState {
    /// Time (s).
    pub t: f64,
    /// Arm joint positions (rad).
    pub q: [f64; 6],
    /// Arm joint velocities (rad/s).
    pub qd: [f64; 6],
    /// Gripper driven-joint angle (rad).
    pub finger: f64,
    /// Gripper opening (m).
    pub gripper_width: f64,
    /// `world_from_tcp`.
    pub tcp: Pose,
    /// `world_from_tool`.
    pub tool: Pose,
    /// Whether the tool is held.
    pub holding: bool,
}

/// The work cell of one episode.
pub struct World {
    assets: Arc<SimAssets>,
    config: SimConfig,
    instance: TaskInstance,
    tool: Tool,
    monitor: TaskMonitor,
    /// Robot collision environment: the table and the rigid props.
    env: Environment,
    /// Rigid obstacles for the held tool: the table then the rigid props (name, pose, shape).
    tool_obstacles: Vec<(String, Pose, SharedShape)>,
    q: [f64; 6],
    qd: [f64; 6],
    finger: f64,
    gripper_command: f64,
    previous_target: [f64; 6],
    target: [f64; 6],
    command_time: f64,
    time: f64,
    tool_pose: Pose,
    tool_state: ToolState,
    particles: Vec<Point3<f64>>,
    counters: WorldCounters,
    scene: Scene,
    link_objects: Vec<(usize, ObjectId)>,
    /// One object per tool part (coloured by its material), placed at `tool_pose · tool_from_part`.
    tool_objects: Vec<(Pose, ObjectId)>,
    particle_objects: Vec<ObjectId>,
    cameras: Vec<(String, Camera)>,
    renderer: Renderer,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("task", &self.instance.task)
            .field("time", &self.time)
            .field("q", &self.q)
            .field("tool_state", &self.tool_state)
            .finish()
    }
}

/// Half-size of a finger pad's contact box: across the handle (x), its thickness (y), along the
/// approach (z), m.
const PAD_HALF: [f64; 3] = [0.0135, 0.003, 0.02];
/// Opening beyond the grasp width that releases the tool (m).
const RELEASE_MARGIN: f64 = 0.005;
/// Largest tilt from the rest orientation that settles onto it (deg).
const SETTLE_MAX_DEG: f64 = 30.0;
const GRAVITY: f64 = 9.81;

/// The rigid obstacles of an instance for a held tool: the table's then the rigid props'.
pub fn rigid_obstacles(env: &Environment) -> Vec<(String, Pose, SharedShape)> {
    env.obstacles
        .iter()
        .map(|o| (o.name.clone(), o.root_from_obstacle, o.shape.clone()))
        .collect()
}

/// The table plus the instance's rigid props, as robot obstacles.
pub fn instance_environment(instance: &TaskInstance, root_link: &str) -> Environment {
    let mut env = table_environment(root_link);
    for prop in &instance.props {
        if let (PropBehaviour::Rigid, Some(shape)) = (prop.behaviour, &prop.shape) {
            env = env.with(Obstacle {
                name: prop.name.clone(),
                root_from_obstacle: prop.world_from_prop,
                shape: shape.clone(),
                ignored_links: Vec::new(),
            });
        }
    }
    env
}

impl World {
    /// A world for `instance` with the robot at `home` (rad), gripper open.
    pub fn new(
        assets: Arc<SimAssets>,
        config: SimConfig,
        instance: TaskInstance,
        home: [f64; 6],
    ) -> Result<Self, SimError> {
        config.validate()?;
        let tool = assets.tool(instance.tool)?.clone();
        let env = instance_environment(&instance, &assets.root_link);
        let tool_obstacles = rigid_obstacles(&env);
        let monitor = TaskMonitor::new(&instance, &tool)?;
        let mut scene = Scene::new();
        let mut link_objects = Vec::new();
        for (k, (link, mesh, colour)) in assets.link_meshes.iter().enumerate() {
            let id = scene.add(mesh, Pose::identity(), ROBOT_INSTANCE + k as u16, *colour)?;
            link_objects.push((*link, id));
        }
        let mut tool_objects = Vec::new();
        for part in &tool.parts {
            let pose = instance.world_from_tool * part.tool_from_part;
            let id = scene.add(&part.mesh, pose, TOOL_INSTANCE, material_colour(&part.material.name))?;
            tool_objects.push((part.tool_from_part, id));
        }
        for (k, prop) in instance.props.iter().enumerate() {
            scene.add(&prop.mesh, prop.world_from_prop, PROP_INSTANCE + k as u16, prop.colour)?;
        }
        let mut particle_objects = Vec::new();
        if !instance.particles.is_empty() {
            let cube = crate::mesh::primitives::box_mesh([DEBRIS_SIZE; 3]).map_err(|e| SimError::Prop {
                name: "debris".into(),
                message: e.to_string(),
            })?;
            let mesh = scene.add_mesh(&cube)?;
            for p in &instance.particles {
                let pose = Pose::from_translation(p.x, p.y, p.z);
                particle_objects.push(scene.add_object(mesh, pose, DEBRIS_INSTANCE, colours::DEBRIS)?);
            }
        }
        let table_mesh = crate::mesh::primitives::box_mesh([2.4, 2.0, 0.05]).map_err(|e| SimError::Prop {
            name: "table".into(),
            message: e.to_string(),
        })?;
        scene.add(
            &table_mesh,
            Pose::from_translation(-0.4, 0.0, -0.025),
            TABLE_INSTANCE,
            colours::TABLE,
        )?;
        let cameras = config
            .cameras
            .iter()
            .map(|c| Ok((c.name.clone(), c.camera()?)))
            .collect::<Result<Vec<_>, SimError>>()?;
        let mut renderer = Renderer::new();
        renderer.background = [200, 205, 212];
        let world = Self {
            tool_pose: instance.world_from_tool,
            particles: instance.particles.clone(),
            assets,
            config,
            tool,
            monitor,
            env,
            tool_obstacles,
            q: home,
            qd: [0.0; 6],
            finger: 0.0,
            gripper_command: Robotiq2F140::default().stroke,
            previous_target: home,
            target: home,
            command_time: 0.0,
            time: 0.0,
            tool_state: ToolState::Resting,
            counters: WorldCounters::default(),
            scene,
            link_objects,
            tool_objects,
            particle_objects,
            cameras,
            renderer,
            instance,
        };
        let poses = world.link_poses(&home)?;
        let mut contacts = world.assets.collider.self_collisions(&poses);
        contacts.extend(world.assets.collider.environment_collisions(&poses, &world.env));
        if let Some(c) = contacts.first() {
            return Err(SimError::Config {
                field: "home".into(),
                message: format!("the start configuration collides: {} touches {}", c.a, c.b),
            });
        }
        Ok(world)
    }

    /// The task instance.
    pub fn instance(&self) -> &TaskInstance {
        &self.instance
    }

    /// The tool.
    pub fn tool(&self) -> &Tool {
        &self.tool
    }

    /// The shared assets.
    pub fn assets(&self) -> &Arc<SimAssets> {
        &self.assets
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// Time since the start (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Counters so far.
    pub fn counters(&self) -> WorldCounters {
        self.counters
    }

    /// The tool's state.
    pub fn tool_state(&self) -> ToolState {
        self.tool_state
    }

    /// The success test's state.
    pub fn status(&self) -> TaskStatus {
        self.monitor.status()
    }

    /// Debris particle centres.
    pub fn particles(&self) -> &[Point3<f64>] {
        &self.particles
    }

    /// The gripper opening last commanded (m).
    pub fn gripper_command(&self) -> f64 {
        self.gripper_command
    }

    /// The robot's collision environment: the table and the rigid props.
    pub fn environment(&self) -> &Environment {
        &self.env
    }

    /// The robot and tool now.
    pub fn state(&self) -> RobotState {
        RobotState {
            t: self.time,
            q: self.q,
            qd: self.qd,
            finger: self.finger,
            gripper_width: self.assets.gripper.width_at(self.finger),
            tcp: self.assets.ik.forward_kinematics(&self.q),
            tool: self.tool_pose,
            holding: matches!(self.tool_state, ToolState::Held { .. }),
        }
    }

    /// Makes the held tool slip in the hand by `rotation` about the grasp centre (in the TCP
    /// frame): its offset becomes `rotation · tcp_from_tool` at once (fault injection, and the
    /// perturbed trajectories the success tests are checked against). Returns whether a tool
    /// was held.
    pub fn slip(&mut self, rotation: &Pose) -> bool {
        if let ToolState::Held { tcp_from_tool } = self.tool_state {
            let tcp_from_tool = *rotation * tcp_from_tool;
            self.tool_state = ToolState::Held { tcp_from_tool };
            self.tool_pose = self.assets.ik.forward_kinematics(&self.q) * tcp_from_tool;
            true
        } else {
            false
        }
    }

    /// Link poses for arm angles `q` at the current finger angle.
    fn link_poses(&self, q: &[f64; 6]) -> Result<crate::robot::LinkPoses, SimError> {
        Ok(self
            .assets
            .model
            .forward_kinematics(&self.assets.full_configuration(q, self.finger))?)
    }

    /// Applies one action for one control period (several physics substeps).
    pub fn step(&mut self, action: &Action) -> Result<(), SimError> {
        if action
            .joint_targets
            .iter()
            .chain([&action.gripper])
            .any(|v| !v.is_finite())
        {
            return Err(SimError::BadAction(format!("non-finite value in {action:?}")));
        }
        self.previous_target = self.target;
        self.target = action.joint_targets;
        self.gripper_command = action.gripper.clamp(0.0, self.assets.gripper.stroke);
        self.command_time = self.time;
        // A period is a whole number of equal substeps no longer than 1/physics_hz (17 of
        // 1.96 ms at 500 / 30 Hz): the control rate is kept exactly, where substeps of exactly
        // 2 ms would make periods of 34 ms (29.4 Hz) or, alternating 16 and 17, uneven ones.
        let period = self.config.control_dt();
        let substeps = (period / self.config.physics_dt() - 1e-9).ceil().max(1.0) as usize;
        let dt = period / substeps as f64;
        for _ in 0..substeps {
            self.substep(dt)?;
        }
        self.counters.control_steps += 1;
        Ok(())
    }

    fn substep(&mut self, dt: f64) -> Result<(), SimError> {
        let t_next = self.time + dt;
        let s = ((t_next - self.command_time) / self.config.control_dt()).clamp(0.0, 1.0);
        let limits = self.assets.model.dof_limits();
        let a_max = self.config.joint_acceleration;
        let mut q_new = self.q;
        let mut qd_new = self.qd;
        let s_now = ((self.time - self.command_time) / self.config.control_dt()).clamp(0.0, 1.0);
        for i in 0..6 {
            let span = self.target[i] - self.previous_target[i];
            let reference = self.previous_target[i] + s * span;
            let lag = self.previous_target[i] + s_now * span - self.q[i];
            let v_reference = span / self.config.control_dt();
            let v_max = limits.get(i).map_or(2.0, |l| l.velocity);
            // Follow the reference exactly when on it; close a lag no faster than allows
            // stopping on it at the acceleration limit.
            let stopping = (2.0 * a_max * lag.abs()).sqrt();
            let relative = ((reference - self.q[i]) / dt - v_reference).clamp(-stopping, stopping);
            let wanted = (v_reference + relative).clamp(-v_max, v_max);
            let v = wanted.clamp(self.qd[i] - a_max * dt, self.qd[i] + a_max * dt);
            qd_new[i] = v;
            q_new[i] = self.q[i] + v * dt;
            if let Some(l) = limits.get(i) {
                q_new[i] = q_new[i].clamp(l.lower, l.upper);
            }
        }
        // Gripper: the driven joint moves towards the commanded opening.
        let width = self.assets.gripper.width_at(self.finger);
        let held = matches!(self.tool_state, ToolState::Held { .. });
        let step = self.config.gripper_speed * dt;
        let mut width_new = width + (self.gripper_command - width).clamp(-step, step);
        if held && width_new < width {
            width_new = width; // closed on the handle
        }
        let finger_new = self.assets.gripper.angle_for_width(width_new);

        // Refuse motions into the table or rigid props.
        let tcp_new = self.assets.ik.forward_kinematics(&q_new);
        let tool_before = self.tool_pose;
        let mut blocked_by: Option<usize> = None;
        let moved = q_new != self.q || finger_new != self.finger;
        if moved {
            let old_finger = self.finger;
            self.finger = finger_new;
            let poses = self.link_poses(&q_new)?;
            let robot_hit = if held {
                self.deepest_robot_contact(&poses, &self.env) > self.config.contact_tolerance
            } else {
                let env = self.env.clone().with(Obstacle {
                    name: "tool".into(),
                    root_from_obstacle: self.tool_pose,
                    shape: self.tool.shape.clone(),
                    ignored_links: self.assets.finger_links.clone(),
                });
                self.deepest_robot_contact(&poses, &env) > self.config.contact_tolerance
            };
            let tool_hit = if let ToolState::Held { tcp_from_tool } = self.tool_state {
                self.tool_penetration(&(tcp_new * tcp_from_tool))
            } else {
                None
            };
            if robot_hit || tool_hit.is_some() {
                self.finger = old_finger;
                self.qd = [0.0; 6];
                if robot_hit {
                    self.counters.robot_blocked += 1;
                } else {
                    self.counters.tool_blocked += 1;
                    blocked_by = tool_hit;
                }
            } else {
                self.q = q_new;
                self.qd = qd_new;
                if let ToolState::Held { tcp_from_tool } = self.tool_state {
                    self.tool_pose = tcp_new * tcp_from_tool;
                }
            }
        } else {
            self.qd = qd_new;
        }

        // Grasp and release.
        let width_now = self.assets.gripper.width_at(self.finger);
        match self.tool_state {
            ToolState::Held { .. } => {
                if self.gripper_command > width_now + RELEASE_MARGIN {
                    self.tool_state = ToolState::Falling { vz: 0.0 };
                    self.counters.releases += 1;
                }
            }
            _ => {
                if self.gripper_command < width_now && self.pads_touch_tool() {
                    let tcp = self.assets.ik.forward_kinematics(&self.q);
                    self.tool_state = ToolState::Held {
                        tcp_from_tool: tcp.inverse() * self.tool_pose,
                    };
                    self.counters.grasps += 1;
                }
            }
        }
        if let ToolState::Falling { vz } = self.tool_state {
            self.fall(vz, dt);
        }
        self.push_particles(&tool_before);
        self.time = t_next;
        self.counters.substeps += 1;
        let name = blocked_by
            .and_then(|i| self.tool_obstacles.get(i))
            .map(|o| o.0.as_str());
        self.monitor.observe(&Substep {
            t: self.time,
            dt,
            tool: self.tool_pose,
            tool_before,
            held: matches!(self.tool_state, ToolState::Held { .. }),
            blocked_by: name,
            particles: &self.particles,
        });
        Ok(())
    }

    fn deepest_robot_contact(&self, poses: &crate::robot::LinkPoses, env: &Environment) -> f64 {
        self.assets
            .collider
            .environment_collisions(poses, env)
            .iter()
            .map(|c| c.depth)
            .fold(0.0, f64::max)
    }

    /// Index into `tool_obstacles` of the first obstacle the tool at `world_from_tool` enters
    /// deeper than the tolerance.
    fn tool_penetration(&self, world_from_tool: &Pose) -> Option<usize> {
        let pt = convert::pose_to_parry(world_from_tool);
        self.tool_obstacles.iter().position(|(_, pose, shape)| {
            let po = convert::pose_to_parry(pose);
            matches!(
                query::contact(&pt, self.tool.shape.as_ref(), &po, shape.as_ref(), 0.0),
                Ok(Some(c)) if -(c.dist as f64) > self.config.contact_tolerance
            )
        })
    }

    /// Whether both finger pads touch the tool.
    fn pads_touch_tool(&self) -> bool {
        let g = &self.assets.gripper;
        let width = g.width_at(self.finger);
        let z = g.pad_height_at(self.finger) - g.tcp_height();
        let tcp = self.assets.ik.forward_kinematics(&self.q);
        let pad = SharedShape::cuboid(PAD_HALF[0] as f32, PAD_HALF[1] as f32, PAD_HALF[2] as f32);
        let tool = convert::pose_to_parry(&self.tool_pose);
        [-1.0, 1.0].iter().all(|side| {
            let centre = tcp * Pose::from_translation(0.0, side * (width / 2.0 + PAD_HALF[1]), z);
            matches!(
                query::intersection_test(
                    &convert::pose_to_parry(&centre),
                    pad.as_ref(),
                    &tool,
                    self.tool.shape.as_ref()
                ),
                Ok(r) if r.intersecting
            )
        })
    }

    /// One substep of a released tool's fall.
    fn fall(&mut self, vz: f64, dt: f64) {
        let vz = vz - GRAVITY * dt;
        let moved = Pose::from_translation(0.0, 0.0, vz * dt) * self.tool_pose;
        let lowest = self.lowest_point(&moved);
        let on_table = lowest <= 0.0;
        let on_prop = !on_table && self.tool_penetration(&moved).is_some();
        if on_table {
            let rest = Pose::from_translation(0.0, 0.0, -lowest) * moved;
            self.tool_pose = self.settle(&rest);
            self.tool_state = ToolState::Resting;
        } else if on_prop {
            self.tool_state = ToolState::Resting;
        } else {
            self.tool_pose = moved;
            self.tool_state = ToolState::Falling { vz };
        }
    }

    /// The rest orientation at the same heading when within [`SETTLE_MAX_DEG`] of it.
    fn settle(&self, pose: &Pose) -> Pose {
        let rest = self.tool.table_from_tool_rest.rotation();
        let turn = pose.rotation() * rest.inverse();
        let x = turn * Vector3::x();
        let yaw = x.y.atan2(x.x);
        let candidate = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * rest;
        if candidate.angle_to(&pose.rotation()).to_degrees() > SETTLE_MAX_DEG {
            return *pose;
        }
        let com = pose.transform_point(&self.tool.center_of_mass_in_tool);
        let rotated = Pose::from_rotation(candidate);
        let com_rotated = rotated.transform_point(&self.tool.center_of_mass_in_tool);
        let shifted = Pose::from_parts(com.coords - com_rotated.coords, candidate);
        let lowest = self.lowest_point(&shifted);
        Pose::from_translation(0.0, 0.0, -lowest) * shifted
    }

    fn lowest_point(&self, world_from_tool: &Pose) -> f64 {
        self.tool
            .mesh
            .vertices
            .iter()
            .map(|v| world_from_tool.transform_point(v).z)
            .fold(f64::INFINITY, f64::min)
    }

    /// Pushes debris out of the pusher box along its horizontal motion.
    fn push_particles(&mut self, tool_before: &Pose) {
        let Some(pusher) = self.instance.pusher else {
            return;
        };
        let centre_before = tool_before.transform_point(&Point3::from(pusher.centre_in_tool));
        let centre = self.tool_pose.transform_point(&Point3::from(pusher.centre_in_tool));
        let mut motion = centre - centre_before;
        motion.z = 0.0;
        let Some(direction) = motion.try_normalize(1e-9) else {
            return;
        };
        let tool_from_world = self.tool_pose.inverse();
        let d = tool_from_world.transform_vector(&direction);
        let r = DEBRIS_SIZE / 2.0;
        let h = pusher.half_extents.map(|e| e + r);
        for p in &mut self.particles {
            let local = tool_from_world.transform_point(p);
            let rel = local.coords - Vector3::from(pusher.centre_in_tool);
            if (0..3).any(|k| rel[k].abs() > h[k]) {
                continue;
            }
            // Distance along d to leave the box.
            let exit = (0..3)
                .filter(|&k| d[k].abs() > 1e-9)
                .map(|k| (h[k].copysign(d[k]) - rel[k]) / d[k])
                .fold(f64::INFINITY, f64::min);
            if exit.is_finite() {
                *p += direction * (exit + 1e-4);
            }
        }
    }

    /// Renders every camera: `(name, camera, frame)` with RGB, depth (m) and instance masks.
    pub fn render(&mut self) -> Result<Vec<(String, Camera, Frame)>, SimError> {
        self.update_scene()?;
        let mut out = Vec::with_capacity(self.cameras.len());
        for (name, camera) in &self.cameras {
            let mut frame = Frame::new(camera.intrinsics.width, camera.intrinsics.height);
            self.renderer.render(&self.scene, camera, &mut frame)?;
            out.push((name.clone(), camera.clone(), frame));
        }
        Ok(out)
    }

    fn update_scene(&mut self) -> Result<(), SimError> {
        let poses = self.link_poses(&self.q.clone())?;
        for (link, object) in &self.link_objects {
            if let Some(p) = poses.get(*link) {
                self.scene.set_pose(*object, *p)?;
            }
        }
        for (tool_from_part, object) in &self.tool_objects {
            self.scene.set_pose(*object, self.tool_pose * *tool_from_part)?;
        }
        for (object, p) in self.particle_objects.iter().zip(&self.particles) {
            self.scene.set_pose(*object, Pose::from_translation(p.x, p.y, p.z))?;
        }
        Ok(())
    }
}

/// Render colour of a tool material (by its name in [`crate::tool::Material`]).
pub fn material_colour(material: &str) -> [u8; 3] {
    match material {
        "wood" => [176, 124, 76],
        "steel" | "aluminium" => [178, 182, 188],
        "ceramic" => [236, 232, 222],
        "ABS plastic" => [200, 40, 40],
        "polypropylene" => [40, 90, 170],
        "silicone" => [230, 120, 40],
        "soap" => [240, 200, 210],
        m if m.contains("bristles") => [60, 50, 40],
        _ => [225, 225, 220],
    }
}
