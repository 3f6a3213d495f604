//! The six P2P-T tasks: layouts randomized from a seed, instructions, and success tests computed
//! from the tool's SE(3) trajectory and its contacts.
//!
//! Thresholds live in `assets/configs/tasks.toml` ([`Thresholds`]); each test is described on
//! [`TaskMonitor`]. World frame = robot base frame, table top at z = 0, the work area in front
//! of the robot (−x).

use std::f64::consts::PI;
use std::fmt;
use std::str::FromStr;

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::mesh::Primitive;
use crate::pose::Pose;
use crate::tool::{Tool, ToolCategory};

use super::SimError;
use super::props::{Prop, PropBehaviour, bowl_primitive, colours};
use super::world::{DEBRIS_SIZE, Pusher, Substep};

/// One of the six tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskKind {
    /// Strike the nail with the hammer.
    Hammer,
    /// Pour from the cup into the bowl.
    Cup,
    /// Sweep the debris past the line with the brush.
    Brush,
    /// Turn the screw with the screwdriver.
    Screwdriver,
    /// Slice the block with the knife.
    Knife,
    /// Scoop from the container with the spoon.
    Spoon,
}

impl TaskKind {
    /// All six, in the paper's order.
    pub const ALL: [TaskKind; 6] = [
        TaskKind::Hammer,
        TaskKind::Cup,
        TaskKind::Brush,
        TaskKind::Screwdriver,
        TaskKind::Knife,
        TaskKind::Spoon,
    ];

    /// Short name (`hammer`, `cup`, …).
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::Hammer => "hammer",
            TaskKind::Cup => "cup",
            TaskKind::Brush => "brush",
            TaskKind::Screwdriver => "screwdriver",
            TaskKind::Knife => "knife",
            TaskKind::Spoon => "spoon",
        }
    }

    /// The tool the task uses.
    pub fn tool(self) -> ToolCategory {
        match self {
            TaskKind::Hammer => ToolCategory::Hammer,
            TaskKind::Cup => ToolCategory::Cup,
            TaskKind::Brush => ToolCategory::Brush,
            TaskKind::Screwdriver => ToolCategory::Screwdriver,
            TaskKind::Knife => ToolCategory::Knife,
            TaskKind::Spoon => ToolCategory::Spoon,
        }
    }

    /// The language instruction.
    pub fn instruction(self) -> &'static str {
        match self {
            TaskKind::Hammer => "pick up the hammer and strike the nail",
            TaskKind::Cup => "pick up the cup and pour it into the bowl",
            TaskKind::Brush => "sweep the crumbs past the red line with the brush",
            TaskKind::Screwdriver => "turn the screw with the screwdriver",
            TaskKind::Knife => "slice the block with the knife",
            TaskKind::Spoon => "scoop rice from the container with the spoon",
        }
    }
}

impl fmt::Display for TaskKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for TaskKind {
    type Err = SimError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        TaskKind::ALL
            .into_iter()
            .find(|t| t.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| SimError::UnknownTask(s.to_owned()))
    }
}

/// Hammer thresholds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HammerThresholds {
    /// Largest angle between the face normal and the nail axis (deg).
    pub face_normal_max_deg: f64,
    /// Smallest speed of the face along the nail axis at contact (m/s).
    pub impact_speed_min: f64,
    /// Largest distance of the face centre from the nail axis at contact (m).
    pub face_offset_max: f64,
}

/// Cup thresholds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CupThresholds {
    /// Smallest tilt of the cup axis from vertical while pouring (deg).
    pub pour_tilt_min_deg: f64,
    /// How long the pour must be held over the bowl (s).
    pub pour_hold_s: f64,
    /// Largest tilt while carried outside the bowl (deg).
    pub carry_tilt_max_deg: f64,
}

/// Brush thresholds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BrushThresholds {
    /// Largest height of the bristle plane above the table while sweeping (m).
    pub plane_height_max: f64,
    /// Largest tilt of the bristle plane from the table while sweeping (deg).
    pub plane_angle_max_deg: f64,
    /// Smallest fraction of debris past the line.
    pub pushed_fraction_min: f64,
}

/// Screwdriver thresholds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScrewdriverThresholds {
    /// Largest angle between the screwdriver and the screw axis (deg).
    pub axis_max_deg: f64,
    /// Largest distance of the tip from the screw head centre (m).
    pub tip_max: f64,
    /// Smallest rotation about the axis while engaged (deg).
    pub turn_min_deg: f64,
}

/// Knife thresholds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KnifeThresholds {
    /// Largest angle of the edge's outward normal from straight down (deg).
    pub edge_down_max_deg: f64,
    /// Largest angle between the blade plane and the cut plane (deg).
    pub blade_plane_max_deg: f64,
    /// Smallest fraction of the block height the edge passes.
    pub cut_fraction_min: f64,
}

/// Spoon thresholds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpoonThresholds {
    /// Largest angle of the bowl opening from straight up after leaving the material (deg).
    pub facing_up_max_deg: f64,
    /// How long it must be held so (s).
    pub hold_s: f64,
}

/// Every success threshold, as in `assets/configs/tasks.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Thresholds {
    /// Hammer.
    pub hammer: HammerThresholds,
    /// Cup.
    pub cup: CupThresholds,
    /// Brush.
    pub brush: BrushThresholds,
    /// Screwdriver.
    pub screwdriver: ScrewdriverThresholds,
    /// Knife.
    pub knife: KnifeThresholds,
    /// Spoon.
    pub spoon: SpoonThresholds,
}

/// The thresholds file shipped with the project.
pub const DEFAULT_THRESHOLDS_TOML: &str = include_str!("../../../assets/configs/tasks.toml");

impl Thresholds {
    /// Parses a thresholds file's text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, SimError> {
        let t: Thresholds = toml::from_str(text).map_err(|e| SimError::Thresholds {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        t.validate(origin)?;
        Ok(t)
    }

    /// Reads a thresholds file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The shipped thresholds (`assets/configs/tasks.toml`, compiled in).
    pub fn shipped() -> Result<Self, SimError> {
        Self::from_toml(DEFAULT_THRESHOLDS_TOML, "assets/configs/tasks.toml")
    }

    /// Checks that every value is finite and positive.
    pub fn validate(&self, origin: &str) -> Result<(), SimError> {
        let values = [
            ("hammer.face_normal_max_deg", self.hammer.face_normal_max_deg),
            ("hammer.impact_speed_min", self.hammer.impact_speed_min),
            ("hammer.face_offset_max", self.hammer.face_offset_max),
            ("cup.pour_tilt_min_deg", self.cup.pour_tilt_min_deg),
            ("cup.pour_hold_s", self.cup.pour_hold_s),
            ("cup.carry_tilt_max_deg", self.cup.carry_tilt_max_deg),
            ("brush.plane_height_max", self.brush.plane_height_max),
            ("brush.plane_angle_max_deg", self.brush.plane_angle_max_deg),
            ("brush.pushed_fraction_min", self.brush.pushed_fraction_min),
            ("screwdriver.axis_max_deg", self.screwdriver.axis_max_deg),
            ("screwdriver.tip_max", self.screwdriver.tip_max),
            ("screwdriver.turn_min_deg", self.screwdriver.turn_min_deg),
            ("knife.edge_down_max_deg", self.knife.edge_down_max_deg),
            ("knife.blade_plane_max_deg", self.knife.blade_plane_max_deg),
            ("knife.cut_fraction_min", self.knife.cut_fraction_min),
            ("spoon.facing_up_max_deg", self.spoon.facing_up_max_deg),
            ("spoon.hold_s", self.spoon.hold_s),
        ];
        for (field, v) in values {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::Thresholds {
                    origin: origin.to_owned(),
                    message: format!("field '{field}' must be positive, got {v}"),
                });
            }
        }
        Ok(())
    }
}

/// The task geometry the success test and the expert share.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "task", rename_all = "snake_case")]
pub enum Layout {
    /// A nail standing in a wooden block.
    Hammer {
        /// Centre of the top of the nail head.
        nail_head: Point3<f64>,
    },
    /// A bowl to pour into.
    Cup {
        /// Centre of the bowl's base.
        bowl: Point3<f64>,
        /// Inner radius at the rim (m).
        inner_radius: f64,
        /// Rim height (m).
        rim_height: f64,
    },
    /// Debris in a region, to be pushed past a line.
    Brush {
        /// Centre of the debris region (on the table).
        region: Point3<f64>,
        /// Unit sweep direction (horizontal).
        sweep: Vector3<f64>,
        /// Half extent of the region along the sweep and across it (m).
        half: [f64; 2],
        /// Distance of the line from the region centre along the sweep (m).
        line: f64,
    },
    /// A screw in a block, axis vertical.
    Screwdriver {
        /// Centre of the top of the screw head.
        head: Point3<f64>,
    },
    /// A block on a raised cutting stand.
    Knife {
        /// `world_from_block`: origin at the block's bottom centre, x along its long axis
        /// (the cut plane's normal).
        world_from_block: Pose,
        /// Block size along its x, y, z (m).
        size: [f64; 3],
    },
    /// A container of rice.
    Spoon {
        /// Centre of the container's base.
        container: Point3<f64>,
        /// Inner radius at the rice surface (m).
        inner_radius: f64,
        /// Height of the rice surface (m).
        surface: f64,
    },
}

/// One randomized episode set-up.
#[derive(Debug, Clone)]
pub struct TaskInstance {
    /// The task.
    pub task: TaskKind,
    /// The seed it came from.
    pub seed: u64,
    /// The tool.
    pub tool: ToolCategory,
    /// Where the tool starts: `world_from_tool`, lying at rest on the table.
    pub world_from_tool: Pose,
    /// Whether the start pose was drawn from the awkward set (far out or turned round) that
    /// makes the expert re-grasp before the task.
    pub awkward_start: bool,
    /// The props.
    pub props: Vec<Prop>,
    /// Debris particle centres.
    pub particles: Vec<Point3<f64>>,
    /// The box that pushes debris (brush only), in the tool frame.
    pub pusher: Option<Pusher>,
    /// Task geometry.
    pub layout: Layout,
    /// Instruction.
    pub instruction: String,
    /// Success thresholds.
    pub thresholds: Thresholds,
}

/// A point on the table at distance `r` from the base, `a` degrees round from straight ahead
/// (−x), positive towards +y.
pub fn polar(r: f64, a_deg: f64, z: f64) -> Point3<f64> {
    let a = a_deg.to_radians();
    Point3::new(-r * a.cos(), r * a.sin(), z)
}

/// Heading (rad) of the outward radial direction at `p`.
pub fn outward_yaw(p: &Point3<f64>) -> f64 {
    p.y.atan2(p.x)
}

/// Fraction of seeds whose tool starts in an awkward pose.
pub const AWKWARD_FRACTION: f64 = 0.25;

/// Where the tools start (polar radius m, angle deg); also the expert's staging pose.
pub const TOOL_START: (f64, f64) = (0.66, -22.0);

impl TaskInstance {
    /// The episode of `task` for `seed` (deterministic).
    pub fn generate(task: TaskKind, seed: u64, tool: &Tool, thresholds: &Thresholds) -> Result<Self, SimError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ ((task as u64 + 1) << 56));
        let awkward = rng.random_bool(AWKWARD_FRACTION);
        let (r, a, yaw_offset) = if awkward {
            // Far out near the reach limit, or turned round (working end towards the robot).
            if rng.random_bool(0.5) {
                (
                    rng.random_range(0.95..1.02),
                    rng.random_range(-40.0..-15.0),
                    rng.random_range(-30.0..30.0),
                )
            } else {
                let turn: f64 = rng.random_range(120.0..180.0);
                (
                    rng.random_range(0.6..0.72),
                    rng.random_range(-30.0..-15.0),
                    if rng.random_bool(0.5) { turn } else { -turn },
                )
            }
        } else {
            (
                TOOL_START.0 + rng.random_range(-0.05..0.05),
                TOOL_START.1 + rng.random_range(-6.0..6.0),
                rng.random_range(-25.0..25.0),
            )
        };
        let p = polar(r, a, 0.0);
        let yaw = outward_yaw(&p) + f64::to_radians(yaw_offset);
        let world_from_tool = Pose::from_translation(p.x, p.y, 0.0)
            * Pose::from_axis_angle(&Vector3::z(), yaw)
            * tool.table_from_tool_rest;
        let mut jitter = |range: f64| rng.random_range(-range..range);
        let (props, particles, pusher, layout) = match task {
            TaskKind::Hammer => hammer_props(polar(0.68 + jitter(0.04), 14.0 + jitter(6.0), 0.0))?,
            TaskKind::Cup => cup_props(polar(0.62 + jitter(0.04), 16.0 + jitter(6.0), 0.0))?,
            TaskKind::Brush => {
                let region = polar(0.74 + jitter(0.03), 4.0 + jitter(4.0), 0.0);
                let seeds: Vec<[f64; 2]> = (0..BRUSH_PARTICLES).map(|_| [jitter(1.0), jitter(1.0)]).collect();
                brush_props(region, &seeds)?
            }
            TaskKind::Screwdriver => screw_props(polar(0.66 + jitter(0.04), 14.0 + jitter(6.0), 0.0))?,
            TaskKind::Knife => {
                let base = polar(0.68 + jitter(0.04), 12.0 + jitter(6.0), 0.0);
                knife_props(base, jitter(10.0))?
            }
            TaskKind::Spoon => spoon_props(polar(0.7 + jitter(0.04), 16.0 + jitter(6.0), 0.0))?,
        };
        Ok(Self {
            task,
            seed,
            tool: tool.category,
            world_from_tool,
            awkward_start: awkward,
            props,
            particles,
            pusher,
            layout,
            instruction: task.instruction().to_owned(),
            thresholds: thresholds.clone(),
        })
    }
}

type Props = (Vec<Prop>, Vec<Point3<f64>>, Option<Pusher>, Layout);

/// Debris particles of the brush task.
pub const BRUSH_PARTICLES: usize = 24;

fn at(p: &Point3<f64>, z: f64) -> Pose {
    Pose::from_translation(p.x, p.y, p.z + z)
}

fn cylinder(radius: f64, length: f64) -> Primitive {
    Primitive::Cylinder {
        radius,
        length,
        segments: 24,
    }
}

fn hammer_props(base: Point3<f64>) -> Result<Props, SimError> {
    let block_h = 0.05;
    let protrude = 0.022;
    let head_h = 0.003;
    let block = Prop::from_primitives(
        "nail_block",
        PropBehaviour::Rigid,
        &[(
            Primitive::Box {
                size: [0.12, 0.12, block_h],
            },
            Pose::from_translation(0.0, 0.0, block_h / 2.0),
        )],
        at(&base, 0.0),
        colours::WOOD,
    )?;
    let nail = Prop::from_primitives(
        "nail",
        PropBehaviour::Rigid,
        &[
            (
                cylinder(0.0016, protrude),
                Pose::from_translation(0.0, 0.0, block_h + protrude / 2.0),
            ),
            (
                cylinder(0.0055, head_h),
                Pose::from_translation(0.0, 0.0, block_h + protrude + head_h / 2.0),
            ),
        ],
        at(&base, 0.0),
        colours::STEEL,
    )?;
    let head = Point3::new(base.x, base.y, block_h + protrude + head_h);
    Ok((vec![block, nail], Vec::new(), None, Layout::Hammer { nail_head: head }))
}

fn cup_props(base: Point3<f64>) -> Result<Props, SimError> {
    let (radius, height, wall) = (0.085, 0.07, 0.006);
    let bowl = Prop::from_primitives(
        "bowl",
        PropBehaviour::Rigid,
        &[(bowl_primitive(radius, height, wall, 0.008), Pose::identity())],
        at(&base, 0.0),
        colours::CERAMIC,
    )?;
    Ok((
        vec![bowl],
        Vec::new(),
        None,
        Layout::Cup {
            bowl: base,
            inner_radius: radius - wall,
            rim_height: height,
        },
    ))
}

fn brush_props(region: Point3<f64>, seeds: &[[f64; 2]]) -> Result<Props, SimError> {
    // Sweep sideways (towards +y, across the robot's front), the line beyond the region.
    let sweep = Vector3::y();
    let across = Vector3::x();
    let half = [0.045, 0.055];
    let line = 0.09;
    let particles = seeds
        .iter()
        .map(|s| region + sweep * (s[0] * half[0]) + across * (s[1] * half[1]) + Vector3::z() * (DEBRIS_SIZE / 2.0))
        .collect();
    let tape = Prop::from_primitives(
        "line",
        PropBehaviour::Marker,
        &[(
            Primitive::Box {
                size: [0.2, 0.012, 0.001],
            },
            Pose::from_translation(0.0, 0.0, 0.0005),
        )],
        Pose::from_translation(region.x, region.y + line, 0.0),
        colours::LINE,
    )?;
    // The bristles: the brush's bristle box.
    let pusher = Pusher {
        centre_in_tool: [0.2, 0.0, -0.03],
        half_extents: [0.075, 0.022, 0.0175],
    };
    Ok((
        vec![tape],
        particles,
        Some(pusher),
        Layout::Brush {
            region,
            sweep,
            half,
            line,
        },
    ))
}

fn screw_props(base: Point3<f64>) -> Result<Props, SimError> {
    let block_h = 0.04;
    let head_h = 0.003;
    let block = Prop::from_primitives(
        "screw_block",
        PropBehaviour::Rigid,
        &[(
            Primitive::Box {
                size: [0.1, 0.1, block_h],
            },
            Pose::from_translation(0.0, 0.0, block_h / 2.0),
        )],
        at(&base, 0.0),
        colours::WOOD,
    )?;
    let screw = Prop::from_primitives(
        "screw",
        PropBehaviour::Rigid,
        &[(
            cylinder(0.0045, head_h),
            Pose::from_translation(0.0, 0.0, block_h + head_h / 2.0),
        )],
        at(&base, 0.0),
        colours::STEEL,
    )?;
    let head = Point3::new(base.x, base.y, block_h + head_h);
    Ok((vec![block, screw], Vec::new(), None, Layout::Screwdriver { head }))
}

/// Height of the knife task's cutting stand (m).
pub const KNIFE_STAND_HEIGHT: f64 = 0.1;

fn knife_props(base: Point3<f64>, yaw_jitter_deg: f64) -> Result<Props, SimError> {
    let size = [0.09, 0.045, 0.04];
    // The block's long axis radial, so the cut plane faces the robot; it stands on a narrow
    // raised board so that the fingers, beside the blade, pass beside the board.
    let yaw = outward_yaw(&base) + yaw_jitter_deg.to_radians();
    let world_from_stand = at(&base, 0.0) * Pose::from_axis_angle(&Vector3::z(), yaw);
    let stand = Prop::from_primitives(
        "stand",
        PropBehaviour::Rigid,
        &[(
            Primitive::Box {
                size: [0.11, 0.06, KNIFE_STAND_HEIGHT],
            },
            Pose::from_translation(0.0, 0.0, KNIFE_STAND_HEIGHT / 2.0),
        )],
        world_from_stand,
        colours::BOARD,
    )?;
    let world_from_block = world_from_stand * Pose::from_translation(0.0, 0.0, KNIFE_STAND_HEIGHT);
    let block = Prop::from_primitives(
        "block",
        PropBehaviour::Cuttable,
        &[(Primitive::Box { size }, Pose::from_translation(0.0, 0.0, size[2] / 2.0))],
        world_from_block,
        colours::FOOD,
    )?;
    Ok((
        vec![stand, block],
        Vec::new(),
        None,
        Layout::Knife { world_from_block, size },
    ))
}

fn spoon_props(base: Point3<f64>) -> Result<Props, SimError> {
    let (radius, height, wall) = (0.09, 0.065, 0.006);
    let surface = 0.045;
    let container = Prop::from_primitives(
        "container",
        PropBehaviour::Rigid,
        &[(bowl_primitive(radius, height, wall, 0.008), Pose::identity())],
        at(&base, 0.0),
        colours::CERAMIC,
    )?;
    // The rice: a disc up to the surface, inside the wall at that height.
    let r_surface = radius * 0.8 + (radius * 0.2) * surface / height - wall;
    let rice = Prop::from_primitives(
        "rice",
        PropBehaviour::Material,
        &[(
            cylinder(r_surface - 0.002, surface - 0.008),
            Pose::from_translation(0.0, 0.0, 0.008 + (surface - 0.008) / 2.0),
        )],
        at(&base, 0.0),
        colours::RICE,
    )?;
    Ok((
        vec![container, rice],
        Vec::new(),
        None,
        Layout::Spoon {
            container: base,
            inner_radius: r_surface,
            surface,
        },
    ))
}

/// The success test's state, readable at any time.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TaskStatus {
    /// Whether the task has succeeded.
    pub success: bool,
    /// Whether it can no longer succeed (e.g. the cup spilled while carried).
    pub failed: bool,
    /// What the test sees now, in words.
    pub message: String,
    /// The measured values (name, value), in the units of the thresholds.
    pub values: Vec<(String, f64)>,
}

/// The success test of one episode, fed every physics substep.
///
/// - hammer: at a contact of the tool with the nail while it was moving, the face normal within
///   `face_normal_max_deg` of the nail axis (pointing in), the face centre within
///   `face_offset_max` of the axis and its speed along the axis at least `impact_speed_min`.
/// - cup: the pour lip inside the bowl's rim circle and above it with the cup tilted at least
///   `pour_tilt_min_deg`, continuously for `pour_hold_s`; fails when the held cup is tilted
///   more than `carry_tilt_max_deg` anywhere else before that.
/// - brush: at least `pushed_fraction_min` of the debris past the line, with every moving
///   low pass of the bristles over the region within `plane_height_max` of the table and
///   `plane_angle_max_deg` of level (one violation fails).
/// - screwdriver: the rotation about the tip direction accumulated while the tip is within
///   `tip_max` of the screw head centre and the axis within `axis_max_deg` of straight down,
///   at least `turn_min_deg` in the screwing-in sense (right-handed about the tip direction).
/// - knife: while the edge faces down (within `edge_down_max_deg`) and the blade plane is within
///   `blade_plane_max_deg` of the cut plane, the straight edge's deepest point inside the
///   block reaches `cut_fraction_min` of its height.
/// - spoon: the bowl's lowest point goes below the rice surface inside the container, then
///   stays above the surface facing up (within `facing_up_max_deg`) for `hold_s`.
#[derive(Debug, Clone)]
pub struct TaskMonitor {
    thresholds: Thresholds,
    layout: Layout,
    tool_from_function: Pose,
    state: MonitorState,
}

#[derive(Debug, Clone)]
enum MonitorState {
    Hammer {
        last_velocity: Vector3<f64>,
        best: Option<(f64, f64, f64)>,
        success: bool,
    },
    Cup {
        pour_time: f64,
        best_pour: f64,
        max_carry_tilt: f64,
        spilled: bool,
        success: bool,
    },
    Brush {
        total: usize,
        past: usize,
        worst_height: f64,
        worst_angle: f64,
        violated: bool,
        swept: bool,
    },
    Screwdriver {
        turned: f64,
        best_tip: f64,
        best_axis: f64,
        success: bool,
    },
    Knife {
        depth: f64,
        success: bool,
    },
    Spoon {
        dipped: bool,
        hold: f64,
        best_hold: f64,
        success: bool,
    },
}

/// Angle between two directions (deg).
fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let c = a.dot(b) / (a.norm() * b.norm()).max(1e-12);
    c.clamp(-1.0, 1.0).acos().to_degrees()
}

/// Half-length of the knife's straight edge either side of its functional frame (m).
pub const KNIFE_EDGE_HALF: f64 = 0.045;

impl TaskMonitor {
    /// The monitor for `instance` with its tool.
    pub fn new(instance: &TaskInstance, tool: &Tool) -> Result<Self, SimError> {
        if tool.category != instance.task.tool() {
            return Err(SimError::UnknownTool(format!(
                "task {} needs a {}, got a {}",
                instance.task,
                instance.task.tool(),
                tool.category
            )));
        }
        let state = match instance.task {
            TaskKind::Hammer => MonitorState::Hammer {
                last_velocity: Vector3::zeros(),
                best: None,
                success: false,
            },
            TaskKind::Cup => MonitorState::Cup {
                pour_time: 0.0,
                best_pour: 0.0,
                max_carry_tilt: 0.0,
                spilled: false,
                success: false,
            },
            TaskKind::Brush => MonitorState::Brush {
                total: instance.particles.len(),
                past: 0,
                worst_height: 0.0,
                worst_angle: 0.0,
                violated: false,
                swept: false,
            },
            TaskKind::Screwdriver => MonitorState::Screwdriver {
                turned: 0.0,
                best_tip: f64::INFINITY,
                best_axis: 180.0,
                success: false,
            },
            TaskKind::Knife => MonitorState::Knife {
                depth: 0.0,
                success: false,
            },
            TaskKind::Spoon => MonitorState::Spoon {
                dipped: false,
                hold: 0.0,
                best_hold: 0.0,
                success: false,
            },
        };
        Ok(Self {
            thresholds: instance.thresholds.clone(),
            layout: instance.layout.clone(),
            tool_from_function: tool.tool_from_function,
            state,
        })
    }

    /// Feeds one substep.
    pub fn observe(&mut self, s: &Substep<'_>) {
        let f = s.tool * self.tool_from_function;
        let f_before = s.tool_before * self.tool_from_function;
        let origin = f.transform_point(&Point3::origin());
        let origin_before = f_before.transform_point(&Point3::origin());
        let z_f = f.transform_vector(&Vector3::z());
        let up = Vector3::z();
        let th = &self.thresholds;
        match (&mut self.state, &self.layout) {
            (
                MonitorState::Hammer {
                    last_velocity,
                    best,
                    success,
                },
                Layout::Hammer { nail_head },
            ) => {
                if s.blocked_by == Some("nail") && last_velocity.norm() > 0.05 {
                    // Impact: the face was moving at `last_velocity` the substep before.
                    let speed = -last_velocity.dot(&up);
                    let angle = angle_deg(&z_f, &-up);
                    let offset = (origin - nail_head).xy().norm();
                    let ok = speed >= th.hammer.impact_speed_min
                        && angle <= th.hammer.face_normal_max_deg
                        && offset <= th.hammer.face_offset_max;
                    *success |= ok;
                    if best.is_none_or(|b| speed > b.0) {
                        *best = Some((speed, angle, offset));
                    }
                }
                *last_velocity = if s.blocked_by.is_some() {
                    Vector3::zeros()
                } else {
                    (origin - origin_before) / s.dt
                };
            }
            (
                MonitorState::Cup {
                    pour_time,
                    best_pour,
                    max_carry_tilt,
                    spilled,
                    success,
                },
                Layout::Cup {
                    bowl,
                    inner_radius,
                    rim_height,
                },
            ) => {
                let tilt = angle_deg(&s.tool.transform_vector(&Vector3::z()), &up);
                let over = (origin - bowl).xy().norm() <= *inner_radius && origin.z > *rim_height;
                if over && tilt >= th.cup.pour_tilt_min_deg {
                    *pour_time += s.dt;
                } else {
                    *pour_time = 0.0;
                }
                *best_pour = best_pour.max(*pour_time);
                if *pour_time >= th.cup.pour_hold_s - 1e-9 && !*spilled {
                    *success = true;
                }
                if s.held && !over && !*success {
                    *max_carry_tilt = max_carry_tilt.max(tilt);
                    if tilt > th.cup.carry_tilt_max_deg {
                        *spilled = true;
                    }
                }
            }
            (
                MonitorState::Brush {
                    past,
                    worst_height,
                    worst_angle,
                    violated,
                    swept,
                    ..
                },
                Layout::Brush {
                    region,
                    sweep,
                    half,
                    line,
                },
            ) => {
                *past = s.particles.iter().filter(|p| (*p - region).dot(sweep) > *line).count();
                let rel = origin - region;
                let across = up.cross(sweep);
                let inside = rel.dot(sweep).abs() <= half[0] + 0.03 && rel.dot(&across).abs() <= half[1] + 0.08;
                let moving = (origin - origin_before).xy().norm() > 1e-6;
                if s.held && inside && moving && origin.z <= 0.03 {
                    let height = origin.z;
                    let angle = angle_deg(&z_f, &-up);
                    *worst_height = worst_height.max(height);
                    *worst_angle = worst_angle.max(angle);
                    if height > th.brush.plane_height_max || angle > th.brush.plane_angle_max_deg {
                        *violated = true;
                    } else {
                        *swept = true;
                    }
                }
            }
            (
                MonitorState::Screwdriver {
                    turned,
                    best_tip,
                    best_axis,
                    success,
                },
                Layout::Screwdriver { head },
            ) => {
                let engaged = |pose: &Pose| {
                    let tip = pose.transform_point(&Point3::origin());
                    let axis = pose.transform_vector(&Vector3::z());
                    let d = (tip - head).norm();
                    let a = angle_deg(&axis, &-up);
                    (d, a, d <= th.screwdriver.tip_max && a <= th.screwdriver.axis_max_deg)
                };
                let (d, a, now) = engaged(&f);
                let (_, _, before) = engaged(&f_before);
                *best_tip = best_tip.min(d);
                *best_axis = best_axis.min(a);
                if now && before {
                    // Twist about the tip's direction (the functional z axis).
                    let delta = f_before.rotation().inverse() * f.rotation();
                    let q = delta.quaternion();
                    let mut twist = 2.0 * q.k.atan2(q.w);
                    if twist > PI {
                        twist -= 2.0 * PI;
                    } else if twist < -PI {
                        twist += 2.0 * PI;
                    }
                    *turned += twist.to_degrees();
                }
                if *turned >= th.screwdriver.turn_min_deg {
                    *success = true;
                }
            }
            (MonitorState::Knife { depth, success }, Layout::Knife { world_from_block, size }) => {
                let edge_down = angle_deg(&z_f, &-up) <= th.knife.edge_down_max_deg;
                let blade_normal = s.tool.transform_vector(&Vector3::y());
                let cut_normal = world_from_block.transform_vector(&Vector3::x());
                let plane = angle_deg(&blade_normal, &cut_normal).min(angle_deg(&-blade_normal, &cut_normal));
                if edge_down && plane <= th.knife.blade_plane_max_deg {
                    let block_from_world = world_from_block.inverse();
                    for k in 0..=16 {
                        let x = -KNIFE_EDGE_HALF + 2.0 * KNIFE_EDGE_HALF * k as f64 / 16.0;
                        let p = block_from_world.transform_point(&f.transform_point(&Point3::new(x, 0.0, 0.0)));
                        if p.x.abs() <= size[0] / 2.0 && p.y.abs() <= size[1] / 2.0 && p.z <= size[2] {
                            *depth = depth.max(((size[2] - p.z) / size[2]).min(1.0));
                        }
                    }
                }
                if *depth >= th.knife.cut_fraction_min {
                    *success = true;
                }
            }
            (
                MonitorState::Spoon {
                    dipped,
                    hold,
                    best_hold,
                    success,
                },
                Layout::Spoon {
                    container,
                    inner_radius,
                    surface,
                },
            ) => {
                let inside = (origin - container).xy().norm() <= *inner_radius;
                if inside && origin.z < surface - 0.005 {
                    *dipped = true;
                    *hold = 0.0;
                } else if *dipped && origin.z > surface + 0.02 && angle_deg(&z_f, &up) <= th.spoon.facing_up_max_deg {
                    *hold += s.dt;
                } else {
                    *hold = 0.0;
                }
                *best_hold = best_hold.max(*hold);
                if *hold >= th.spoon.hold_s - 1e-9 {
                    *success = true;
                }
            }
            _ => {}
        }
    }

    /// The test's state now.
    pub fn status(&self) -> TaskStatus {
        let th = &self.thresholds;
        let v = |name: &str, value: f64| (name.to_owned(), value);
        match &self.state {
            MonitorState::Hammer { best, success, .. } => {
                let (speed, angle, offset) = best.unwrap_or((0.0, f64::NAN, f64::NAN));
                TaskStatus {
                    success: *success,
                    failed: false,
                    message: match best {
                        None => "no strike on the nail yet".into(),
                        Some(_) => format!(
                            "strike at {speed:.2} m/s, face {angle:.1}° from the nail axis, {:.1} mm off",
                            offset * 1e3
                        ),
                    },
                    values: vec![
                        v("impact_speed", speed),
                        v("face_angle_deg", angle),
                        v("face_offset", offset),
                    ],
                }
            }
            MonitorState::Cup {
                best_pour,
                max_carry_tilt,
                spilled,
                success,
                ..
            } => TaskStatus {
                success: *success,
                failed: *spilled,
                message: if *spilled {
                    format!("spilled: tilted {max_carry_tilt:.0}° while carrying")
                } else {
                    format!(
                        "poured {best_pour:.2} s of {:.2} s (carry tilt ≤ {max_carry_tilt:.0}°)",
                        th.cup.pour_hold_s
                    )
                },
                values: vec![v("pour_time", *best_pour), v("max_carry_tilt_deg", *max_carry_tilt)],
            },
            MonitorState::Brush {
                total,
                past,
                worst_height,
                worst_angle,
                violated,
                swept,
            } => {
                let fraction = if *total == 0 { 0.0 } else { *past as f64 / *total as f64 };
                TaskStatus {
                    success: fraction >= th.brush.pushed_fraction_min && *swept && !*violated,
                    failed: *violated,
                    message: format!(
                        "{past}/{total} crumbs past the line; bristles up to {:.1} mm high, {worst_angle:.1}° tilted{}",
                        worst_height * 1e3,
                        if *violated { " (out of bounds)" } else { "" }
                    ),
                    values: vec![
                        v("pushed_fraction", fraction),
                        v("max_plane_height", *worst_height),
                        v("max_plane_angle_deg", *worst_angle),
                    ],
                }
            }
            MonitorState::Screwdriver {
                turned,
                best_tip,
                best_axis,
                success,
            } => TaskStatus {
                success: *success,
                failed: false,
                message: format!(
                    "turned {turned:.0}° engaged (tip within {:.1} mm, axis within {best_axis:.1}° at best)",
                    best_tip * 1e3
                ),
                values: vec![
                    v("turned_deg", *turned),
                    v("tip_distance", *best_tip),
                    v("axis_deg", *best_axis),
                ],
            },
            MonitorState::Knife { depth, success } => TaskStatus {
                success: *success,
                failed: false,
                message: format!("cut {:.0}% of the block height", depth * 100.0),
                values: vec![v("cut_fraction", *depth)],
            },
            MonitorState::Spoon {
                dipped,
                best_hold,
                success,
                ..
            } => TaskStatus {
                success: *success,
                failed: false,
                message: if *dipped {
                    format!("scooped; held facing up {best_hold:.2} s")
                } else {
                    "not in the rice yet".into()
                },
                values: vec![v("dipped", f64::from(u8::from(*dipped))), v("hold_time", *best_hold)],
            },
        }
    }
}
