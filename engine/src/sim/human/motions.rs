//! The tool motions of human clips: [`Motion`], the building blocks of the scripts (random
//! draws, minimum-jerk keys, carried props, prop meshes), how each category is held, and one
//! script per category: the tool's motion and the props that give it its context.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::fmt;
use std::sync::Arc;

use nalgebra::{Matrix3, Point3, Rotation3, Unit, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::mesh::{MeshError, TriMesh, primitives};
use crate::pose::Pose;
use crate::sim::hand::HandGrip;
use crate::tool::{Tool, ToolCategory};

use super::scene::{hsv, mix_colour, shade};

// ---------------------------------------------------------------------------------------------
// The motion.

/// A pose as a function of time.
pub(super) type Curve = Arc<dyn Fn(f64) -> Pose + Send + Sync>;

/// A scripted tool motion: `world_from_tool` as a smooth (C¹) function of time over the clip.
#[derive(Clone)]
pub struct Motion {
    pub(super) duration_s: f64,
    pub(super) world_from_tool: Curve,
}

impl fmt::Debug for Motion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Motion").field("duration_s", &self.duration_s).finish()
    }
}

impl Motion {
    /// Length of the motion (s).
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// The tool pose at time `t` (s from the clip start; defined for any `t`, held outside the
    /// clip).
    pub fn world_from_tool(&self, t: f64) -> Pose {
        (self.world_from_tool)(t)
    }
}

// ---------------------------------------------------------------------------------------------
// How each category is held.

/// Where the elbow is relative to the work area, per category (m): behind and to the right at
/// elbow height, higher for tools used upright (the forearm then runs along the tool).
pub(super) fn elbow_offset(category: ToolCategory) -> Vector3<f64> {
    match category {
        ToolCategory::Screwdriver => Vector3::new(0.14, -0.32, 0.30),
        ToolCategory::Glue | ToolCategory::Whisk => Vector3::new(0.12, -0.25, 0.38),
        _ => Vector3::new(0.22, -0.38, 0.14),
    }
}

/// How far the hand sits from the grasp centre along the handle (m, + towards the working
/// end): the soap bar is held by one end so that the palm does not cover it all, the scissors
/// over their loops and the spanner nearer its ring, leaving the working ends in view.
pub(super) fn hand_shift(category: ToolCategory) -> f64 {
    match category {
        ToolCategory::Soap => 0.035,
        ToolCategory::Scissors => -0.03,
        ToolCategory::Wrench => -0.02,
        _ => 0.0,
    }
}

/// How far the hand may turn about the handle (rad): not at all for the mug's handle, the
/// plate's rim and the soap bar, whose palm side is fixed.
pub(super) fn max_hand_roll(category: ToolCategory) -> f64 {
    match category {
        ToolCategory::Cup | ToolCategory::Plate | ToolCategory::Soap => 0.3,
        _ => PI,
    }
}

/// The handle cross-section the hand closes on: the tool's grasp width across the fingers, and
/// per category the thickness from the palm (a closed fist for flat handles) and how far the
/// fingers curl (round the side only, for the plate's rim and the soap bar).
pub(super) fn grip(category: ToolCategory, tool: &Tool) -> HandGrip {
    let width = tool.grasp_width_m.clamp(0.004, 0.085);
    let (height, curl_deg) = match category {
        ToolCategory::Spoon | ToolCategory::Fork | ToolCategory::Ladle | ToolCategory::Wrench => (0.012, 300.0),
        ToolCategory::Scissors => (0.012, 300.0),
        ToolCategory::Knife => (0.014, 300.0),
        ToolCategory::Spatula => (0.017, 300.0),
        ToolCategory::Hammer => (0.025, 300.0),
        ToolCategory::Plate => (0.026, 100.0),
        ToolCategory::Soap => (0.025, 100.0),
        _ => (width, 300.0),
    };
    HandGrip {
        width_m: width,
        height_m: height.clamp(0.004, 0.085),
        max_curl_rad: f64::to_radians(curl_deg),
    }
}

// ---------------------------------------------------------------------------------------------
// Motion building blocks.

/// A number drawn uniformly in `[lo, hi)` (`lo` when the range is empty).
pub(super) fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo { rng.random_range(lo..hi) } else { lo }
}

/// ±1 at random.
fn sign(rng: &mut ChaCha8Rng) -> f64 {
    if rng.random::<bool>() { 1.0 } else { -1.0 }
}

/// The minimum-jerk profile on `[0, 1]` (zero velocity and acceleration at both ends),
/// clamped outside.
fn smooth(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 + s * (6.0 * s - 15.0))
}

/// [`smooth`] from 0 at `t0` to 1 at `t1`.
fn ramp(t: f64, t0: f64, t1: f64) -> f64 {
    if t1 > t0 {
        smooth((t - t0) / (t1 - t0))
    } else if t >= t1 {
        1.0
    } else {
        0.0
    }
}

pub(super) fn rot(axis: &Vector3<f64>, angle: f64) -> UnitQuaternion<f64> {
    Unit::try_new(*axis, 1e-12).map_or_else(UnitQuaternion::identity, |a| UnitQuaternion::from_axis_angle(&a, angle))
}

fn rz(angle: f64) -> UnitQuaternion<f64> {
    rot(&Vector3::z(), angle)
}

fn ry(angle: f64) -> UnitQuaternion<f64> {
    rot(&Vector3::y(), angle)
}

fn rx(angle: f64) -> UnitQuaternion<f64> {
    rot(&Vector3::x(), angle)
}

/// The horizontal unit vector at `heading` (rad from +x towards +y).
fn planar(heading: f64) -> Vector3<f64> {
    Vector3::new(heading.cos(), heading.sin(), 0.0)
}

fn up(z: f64) -> Vector3<f64> {
    Vector3::new(0.0, 0.0, z)
}

/// The tool held with its x axis along `heading`, tipped down by `pitch` (working end lower)
/// and turned about its own axis by `roll`.
fn held(heading: f64, pitch: f64, roll: f64) -> UnitQuaternion<f64> {
    rz(heading) * ry(pitch) * rx(roll)
}

/// The rotation whose x axis is `x` and whose z axis is as close as possible to `z_hint`.
fn frame_xz(x: &Vector3<f64>, z_hint: &Vector3<f64>) -> UnitQuaternion<f64> {
    let x = x.try_normalize(1e-12).unwrap_or_else(Vector3::x);
    let z = (z_hint - x * x.dot(z_hint))
        .try_normalize(1e-9)
        .or_else(|| x.cross(&Vector3::y()).try_normalize(1e-9))
        .unwrap_or_else(Vector3::z);
    let y = z.cross(&x);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])))
}

/// The tool pose that puts its point `point_in_tool` at `point_in_world`, rotated by `rotation`.
fn placing(point_in_tool: &Vector3<f64>, point_in_world: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Pose {
    Pose::from_parts(point_in_world - rotation * point_in_tool, rotation)
}

/// Poses at key times, joined by minimum-jerk segments (the bell-shaped speed profile of human
/// point-to-point reaching): C² and at rest at each key.
#[derive(Debug, Clone)]
struct Keys(Vec<(f64, Pose)>);

impl Keys {
    /// Keys at fractions of `duration`.
    fn at_fractions(duration: f64, keys: &[(f64, Pose)]) -> Self {
        Self(keys.iter().map(|&(f, p)| (f * duration, p)).collect())
    }

    fn at(&self, t: f64) -> Pose {
        let Some(&(t_first, first)) = self.0.first() else {
            return Pose::identity();
        };
        if t <= t_first {
            return first;
        }
        for pair in self.0.windows(2) {
            if let [(t0, p0), (t1, p1)] = pair
                && t <= *t1
            {
                return p0.interpolate(p1, ramp(t, *t0, *t1));
            }
        }
        self.0.last().map_or(first, |&(_, p)| p)
    }

    /// A curve of the tool pose when the keys place the point `point_in_tool` (their poses are
    /// `world_from_point`, with the tool's rotation).
    fn placing(self, point_in_tool: Vector3<f64>) -> Curve {
        let point_from_tool = Pose::from_translation(-point_in_tool.x, -point_in_tool.y, -point_in_tool.z);
        Arc::new(move |t| self.at(t) * point_from_tool)
    }

    /// A curve of the keys' poses as they are.
    fn curve(self) -> Curve {
        Arc::new(move |t| self.at(t))
    }
}

/// A pose that does not change.
fn fixed(pose: Pose) -> Curve {
    Arc::new(move |_| pose)
}

/// A prop picked up by the tool at `attach_t` (it then moves rigidly with the tool) and,
/// optionally, let go at `release.0` to fly to `release.2`, landing at `release.1`.
fn carried(rest: Pose, attach_t: f64, tool: &Curve, release: Option<(f64, f64, Pose)>) -> Curve {
    let tool = tool.clone();
    let tool_from_prop = tool(attach_t).inverse() * rest;
    let released =
        release.map(|(t_release, t_land, landed)| (t_release, t_land, landed, tool(t_release) * tool_from_prop));
    Arc::new(move |t| {
        if t < attach_t {
            return rest;
        }
        match released {
            Some((t_release, t_land, landed, start)) if t >= t_release => {
                let s = ramp(t, t_release, t_land);
                let linear = ((t - t_release) / (t_land - t_release).max(1e-6)).clamp(0.0, 1.0);
                let hop = 0.05 * 4.0 * linear * (1.0 - linear);
                let pose = start.interpolate(&landed, s);
                Pose::from_parts(pose.translation() + up(hop), pose.rotation())
            }
            _ => tool(t) * tool_from_prop,
        }
    })
}

/// A mesh that stays put or moves with the scene, with its colour.
pub(super) struct Prop {
    pub(super) mesh: TriMesh,
    pub(super) colour: [u8; 3],
    pub(super) pose: Curve,
}

fn prop(name: &'static str, mesh: Result<TriMesh, MeshError>, colour: [u8; 3], pose: Curve) -> Result<Prop, PropError> {
    Ok(Prop {
        mesh: mesh.map_err(named(name))?,
        colour,
        pose,
    })
}

/// A prop's mesh that could not be generated, and the prop.
type PropError = (&'static str, MeshError);

fn named(name: &'static str) -> impl Fn(MeshError) -> PropError {
    move |e| (name, e)
}

/// An open bowl (or pot, or glass) standing on z = 0: `radius` at the rim, `height`, `wall`
/// thick, with a flat bottom of 2/3 the rim radius (pots and glasses have straight sides when
/// `straight`).
fn vessel(radius: f64, height: f64, wall: f64, straight: bool) -> Result<TriMesh, MeshError> {
    let foot = if straight { radius } else { radius * 0.66 };
    let inner_foot = foot - wall;
    primitives::lathe(
        &[
            [0.0, 0.0],
            [foot, 0.0],
            [radius, height],
            [radius - wall, height],
            [inner_foot.max(0.001), wall],
            [0.0, wall],
        ],
        40,
    )
}

/// A flat disc of `radius` and `height` lying on z = 0.
fn disc(radius: f64, height: f64) -> Result<TriMesh, MeshError> {
    Ok(primitives::cylinder(radius, height, 32)?.transformed(&Pose::from_translation(0.0, 0.0, height / 2.0)))
}

/// A box of `size` lying on z = 0.
fn block(size: [f64; 3]) -> Result<TriMesh, MeshError> {
    Ok(primitives::box_mesh(size)?.transformed(&Pose::from_translation(0.0, 0.0, size[2] / 2.0)))
}

fn at(position: Vector3<f64>, yaw: f64) -> Pose {
    Pose::from_parts(position, rz(yaw))
}

// ---------------------------------------------------------------------------------------------
// The scripts.

/// What a script starts from: the tool, the clip length, the centre of the work area on the
/// table and the direction the person faces.
pub(super) struct Setup<'a> {
    pub(super) tool: &'a Tool,
    pub(super) duration: f64,
    pub(super) work: Vector3<f64>,
    pub(super) heading: f64,
}

impl Setup<'_> {
    fn function_point(&self) -> Vector3<f64> {
        self.tool.tool_from_function.translation()
    }
}

/// A clip's scripted content: the tool's motion and the props.
pub(super) struct Script {
    pub(super) tool: Curve,
    /// The pose the hand and arm move with, when it is not the tool's (a rolling pin turns in
    /// the hand).
    pub(super) hand_anchor: Option<Curve>,
    /// Whether to draw an upper arm: not when the tool twists about its axis (the hand's roll
    /// would swing a rigid upper arm round the screw).
    pub(super) upper_arm: bool,
    pub(super) props: Vec<Prop>,
}

impl Script {
    fn new(tool: Curve, props: Vec<Prop>) -> Self {
        Self {
            tool,
            hand_anchor: None,
            upper_arm: true,
            props,
        }
    }
}

pub(super) fn script(category: ToolCategory, setup: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    match category {
        ToolCategory::Spoon => spoon(setup, rng),
        ToolCategory::Knife => knife(setup, rng),
        ToolCategory::Roller => roller(setup, rng),
        ToolCategory::Spatula => spatula(setup, rng),
        ToolCategory::Hammer => hammer(setup, rng),
        ToolCategory::Brush => brush(setup, rng),
        ToolCategory::Cup => pour(setup, rng, Vessel::Cup),
        ToolCategory::Screwdriver => screwdriver(setup, rng),
        ToolCategory::Plate => plate(setup, rng),
        ToolCategory::Glue => glue(setup, rng),
        ToolCategory::Soap => soap(setup, rng),
        ToolCategory::Fork => fork(setup, rng),
        ToolCategory::Ladle => ladle(setup, rng),
        ToolCategory::Whisk => whisk(setup, rng),
        ToolCategory::Scissors => scissors(setup, rng),
        ToolCategory::Wrench => wrench(setup, rng),
        ToolCategory::Bottle => pour(setup, rng, Vessel::Bottle),
    }
}

const CERAMICS: [[u8; 3]; 5] = [
    [238, 234, 225],
    [205, 90, 70],
    [80, 120, 170],
    [225, 205, 150],
    [120, 160, 120],
];

fn ceramic(rng: &mut ChaCha8Rng) -> [u8; 3] {
    shade(
        CERAMICS[((rng.random::<f64>() * CERAMICS.len() as f64) as usize).min(CERAMICS.len() - 1)],
        uniform(rng, 0.9, 1.05),
    )
}

/// Spoon: dips into a bowl of rice with the bowl tipped down, scoops through it, lifts out
/// level and brings the food up towards the mouth.
fn spoon(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.3, 0.3);
    let (fwd, left) = (planar(h), planar(h + FRAC_PI_2));
    let bowl = s.work + fwd * 0.05 + left * uniform(rng, -0.03, 0.03);
    let depth = uniform(rng, 0.0, 0.008);
    let j = |f: f64, rng: &mut ChaCha8Rng| f + uniform(rng, -0.03, 0.03);
    let keys = [
        (0.0, bowl - fwd * 0.02 + up(0.11), held(h, 10f64.to_radians(), 0.0)),
        (
            j(0.22, rng),
            bowl - fwd * 0.035 + up(0.032 - depth),
            held(h, 35f64.to_radians(), 0.0),
        ),
        (
            j(0.45, rng),
            bowl + fwd * 0.02 + up(0.022 - depth),
            held(h, 8f64.to_radians(), 0.0),
        ),
        (
            j(0.62, rng),
            bowl + fwd * 0.03 + up(0.07),
            held(h, -3f64.to_radians(), 0.0),
        ),
        (
            1.0,
            bowl - fwd * uniform(rng, 0.06, 0.12) + left * 0.03 + up(uniform(rng, 0.15, 0.2)),
            held(h - 0.3, -8f64.to_radians(), 0.0),
        ),
    ]
    .map(|(f, p, r)| (f, Pose::from_parts(p, r)));
    let tool = Keys::at_fractions(s.duration, &keys).placing(s.function_point());
    let props = vec![
        prop(
            "bowl",
            vessel(0.075, 0.05, 0.005, false),
            ceramic(rng),
            fixed(at(bowl, 0.0)),
        )?,
        prop(
            "rice",
            disc(0.052, 0.012),
            shade([240, 236, 220], uniform(rng, 0.9, 1.0)),
            fixed(at(bowl + up(0.005), 0.0)),
        )?,
    ];
    Ok(Script::new(tool, props))
}

/// Knife: saws back and forth along the blade (1–1.6 Hz) while the edge descends through a
/// cucumber on a board, lifts at the end of each cut and steps sideways for the next slice.
fn knife(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.3, 0.3);
    let (fwd, left) = (planar(h), planar(h + FRAC_PI_2));
    let board = s.work + fwd * 0.06;
    let board_top = 0.018;
    let radius = uniform(rng, 0.018, 0.026);
    let cucumber = board + left * uniform(rng, 0.0, 0.03) + up(board_top + radius);
    let top = board_top + 2.0 * radius + 0.012;
    let bottom = board_top + 0.001;
    let lateral0 = uniform(rng, -0.035, -0.01);
    let step = uniform(rng, 0.008, 0.015);
    let cuts = ((s.duration / 1.6).round() as usize).max(1);
    let cut_s = s.duration / cuts as f64;
    let saw_hz = uniform(rng, 1.0, 1.6);
    let amplitude = uniform(rng, 0.025, 0.045);
    let phase = uniform(rng, 0.0, TAU);
    let pitch = uniform(rng, 10.0, 15.0).to_radians();
    let edge = s.function_point();
    let centre = cucumber - up(board_top + radius);
    let tool: Curve = Arc::new(move |t| {
        let cut = ((t / cut_s).floor().max(0.0) as usize).min(cuts - 1);
        let u = t / cut_s - cut as f64;
        let height = bottom + (top - bottom) * (1.0 - ramp(u, 0.08, 0.75) + ramp(u, 0.82, 1.0));
        let lateral = lateral0 + step * (cut as f64 + ramp(u, 0.82, 1.0));
        let angle = TAU * saw_hz * t + phase;
        let point = centre + left * lateral + fwd * (amplitude * angle.sin()) + up(height);
        placing(&edge, point, held(h, pitch + 4f64.to_radians() * angle.cos(), 0.0))
    });
    let props = vec![
        prop(
            "board",
            block([0.34, 0.24, board_top]),
            mix_colour([160, 110, 65], [215, 175, 120], rng.random::<f64>()),
            fixed(at(board, h)),
        )?,
        prop(
            "cucumber",
            primitives::capsule(radius, 0.16, 20, 4),
            shade([55, 115, 45], uniform(rng, 0.85, 1.1)),
            fixed(Pose::from_parts(cucumber, rz(h) * rx(FRAC_PI_2))),
        )?,
    ];
    Ok(Script::new(tool, props))
}

/// Rolling pin: rolls back and forth over a sheet of dough, turning about its axis exactly as
/// rolling without slipping requires (angle = distance / barrel radius); the hand follows the
/// pin without turning (the handle turns in it).
fn roller(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let axis_heading = PI + uniform(rng, -0.2, 0.2);
    let base = rz(axis_heading);
    let roll_dir = planar(axis_heading + FRAC_PI_2);
    let spin_axis = Vector3::z().cross(&roll_dir);
    let dough = s.work + Vector3::new(uniform(rng, -0.03, 0.03), 0.05, 0.0);
    let (thickness, barrel_radius) = (0.012, 0.025);
    let barrel_in_tool = Vector3::new(0.2, 0.0, 0.0);
    let amplitude = uniform(rng, 0.05, 0.08);
    let hz = uniform(rng, 0.45, 0.8);
    let phase = uniform(rng, 0.0, TAU);
    let centre0 = dough + up(thickness + barrel_radius);
    let tool: Curve = Arc::new(move |t| {
        let distance = amplitude * (TAU * hz * t + phase).sin();
        let rotation = rot(&spin_axis, distance / barrel_radius) * base;
        placing(&barrel_in_tool, centre0 + roll_dir * distance, rotation)
    });
    // The hand moves with the pin but does not turn with it: the handle turns in the hand.
    let hand: Curve = Arc::new(move |t| {
        let distance = amplitude * (TAU * hz * t + phase).sin();
        placing(&barrel_in_tool, centre0 + roll_dir * distance, base)
    });
    let props = vec![prop(
        "dough",
        primitives::rounded_box([0.28, 0.24, thickness], 0.05, 6)
            .map(|m| m.transformed(&Pose::from_translation(0.0, 0.0, thickness / 2.0))),
        shade([238, 218, 172], uniform(rng, 0.9, 1.03)),
        fixed(at(dough, axis_heading + uniform(rng, -0.3, 0.3))),
    )?];
    Ok(Script {
        hand_anchor: Some(hand),
        ..Script::new(tool, props)
    })
}

/// Spatula: slides along the table under a pancake, lifts it, flips it over with a turn of the
/// wrist (the pancake flies off and lands upside down beside) and comes back level.
fn spatula(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.3, 0.3);
    let (fwd, left) = (planar(h), planar(h + FRAC_PI_2));
    let pancake = s.work + fwd * 0.08 + left * uniform(rng, -0.03, 0.03);
    let side = sign(rng);
    let flip = side * uniform(rng, 130.0, 160.0).to_radians();
    let deg = f64::to_radians;
    let keys = [
        (0.0, pancake - fwd * 0.13 + up(0.05), held(h, deg(14.0), 0.0)),
        (0.25, pancake - fwd * 0.055 + up(0.002), held(h, deg(10.0), 0.0)),
        (0.45, pancake + fwd * 0.045 + up(0.002), held(h, deg(6.0), 0.0)),
        (0.62, pancake + fwd * 0.02 + up(0.10), held(h, deg(-2.0), 0.0)),
        (0.80, pancake + left * (0.05 * side) + up(0.13), held(h, 0.0, flip)),
        (1.0, pancake + left * (0.03 * side) + up(0.11), held(h, deg(-2.0), 0.0)),
    ]
    .map(|(f, p, r)| (f, Pose::from_parts(p, r)));
    let tool = Keys::at_fractions(s.duration, &keys).placing(s.function_point());
    let rest = at(pancake, 0.0);
    let landed = Pose::from_parts(pancake + left * (0.07 * side), rot(&fwd, PI));
    let t_release = 0.72 * s.duration;
    let pancake_pose = carried(
        rest,
        0.45 * s.duration,
        &tool,
        Some((
            t_release,
            t_release + 0.35,
            landed * Pose::from_translation(0.0, 0.0, -0.012),
        )),
    );
    let props = vec![prop(
        "pancake",
        disc(0.04, 0.012),
        mix_colour([200, 150, 80], [150, 95, 45], rng.random::<f64>()),
        pancake_pose,
    )?];
    Ok(Script::new(tool, props))
}

/// Hammer: repeated strikes on a nail in a block. Each cycle (0.7–1.1 s) raises the hammer
/// about the wrist and elbow, holds, swings down fast (under 0.2 s, minimum-jerk, so the head
/// reaches the nail at speed and stops within a frame or two) and rests on the nail, which
/// each strike drives a few millimetres in.
fn hammer(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.25, 0.25);
    let fwd = planar(h);
    let block_centre = s.work + fwd * 0.1;
    let block_top = 0.045;
    let nail = block_centre + planar(h + FRAC_PI_2) * uniform(rng, -0.02, 0.02);
    let exposed = uniform(rng, 0.02, 0.035);
    let drive = uniform(rng, 0.003, 0.006);
    let drives = ((exposed - 0.002) / drive).floor().max(0.0);
    let period = uniform(rng, 0.7, 1.1);
    let lift = uniform(rng, 30.0, 45.0).to_radians();
    let start = uniform(rng, 0.0, 0.45);
    let face = s.function_point();
    let r_impact = rz(h);
    let axis = r_impact * Vector3::y();
    let pivot_in_tool = Point3::new(-0.10, 0.0, 0.0);
    let nail_head = 0.0015;
    // Strikes completed by t (a step at each impact), and the same eased for the hammer, which
    // settles onto the nail over a tenth of a cycle after the impact.
    let cycle = move |t: f64| {
        let tau = t / period + start;
        (tau.floor(), tau - tau.floor())
    };
    let tool: Curve = Arc::new(move |t| {
        let (n, phase) = cycle(t);
        let theta = lift * (ramp(phase, 0.0, 0.5) - ramp(phase, 0.62, 0.80));
        let settled = (n + ramp(phase, 0.80, 0.90)).min(drives);
        let top = nail + up(block_top + exposed - drive * settled + nail_head);
        let impact = placing(&face, top, r_impact);
        let pivot = impact.transform_point(&pivot_in_tool).coords;
        let swing = rot(&axis, -theta);
        Pose::from_parts(
            pivot + swing * (impact.translation() - pivot),
            swing * impact.rotation(),
        )
    });
    let nail_pose: Curve = Arc::new(move |t| {
        let (n, phase) = cycle(t);
        let struck = (n + if phase >= 0.80 { 1.0 } else { 0.0 }).min(drives);
        at(nail + up(block_top + exposed - drive * struck), 0.0)
    });
    let mut nail_mesh = primitives::cylinder(0.0015, 0.05, 10)
        .map_err(named("nail"))?
        .transformed(&Pose::from_translation(0.0, 0.0, -0.025));
    nail_mesh.append(&disc(0.0045, nail_head).map_err(named("nail"))?);
    let props = vec![
        prop(
            "nail block",
            block([0.14, 0.09, block_top]),
            mix_colour([170, 120, 70], [220, 185, 135], rng.random::<f64>()),
            fixed(at(block_centre, h)),
        )?,
        prop("nail", Ok(nail_mesh), [150, 150, 155], nail_pose)?,
    ];
    Ok(Script::new(tool, props))
}

/// Brush: sideways sweeping strokes (0.9–1.5 Hz) with the bristles on the table, tilting into
/// each stroke, drifting forward across crumbs; it comes down at the start and lifts at the end.
fn brush(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.3, 0.3);
    let (fwd, left) = (planar(h), planar(h + FRAC_PI_2));
    let centre = s.work + fwd * 0.05;
    let amplitude = uniform(rng, 0.05, 0.09);
    let hz = uniform(rng, 0.9, 1.5);
    let phase = uniform(rng, 0.0, TAU);
    let tilt = uniform(rng, 6.0, 10.0).to_radians();
    let duration = s.duration;
    let bristles = s.function_point();
    let tool: Curve = Arc::new(move |t| {
        let angle = TAU * hz * t + phase;
        let roll = tilt * angle.cos();
        let lift = 0.04 * (1.0 - ramp(t, 0.0, 0.15 * duration) + ramp(t, 0.85 * duration, duration));
        let drift = -0.04 + 0.08 * ramp(t, 0.0, duration);
        let lean = 0.022 * (roll.sin().powi(2) + 1e-4).sqrt();
        let point = centre + left * (amplitude * angle.sin()) + fwd * drift + up(lean + lift);
        placing(&bristles, point, held(h, 3f64.to_radians(), roll))
    });
    let mut props = Vec::new();
    for _ in 0..6 {
        let size = uniform(rng, 0.004, 0.008);
        let spot = centre + left * uniform(rng, -0.12, 0.12) + fwd * uniform(rng, -0.05, 0.08);
        props.push(prop(
            "crumb",
            block([size, size * 0.8, size * 0.6]),
            mix_colour([60, 45, 30], [200, 170, 120], rng.random::<f64>()),
            fixed(at(spot, uniform(rng, 0.0, PI))),
        )?);
    }
    Ok(Script::new(tool, props))
}

/// What [`pour`] pours from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Vessel {
    Cup,
    Bottle,
}

/// Cup and bottle: lift from the table, carry over a bowl (or glass) to the left, tilt the lip
/// over it by 95–130°, hold and pour a little further, return upright and put it down.
fn pour(s: &Setup<'_>, rng: &mut ChaCha8Rng, vessel_kind: Vessel) -> Result<Script, PropError> {
    let start = s.work + Vector3::new(0.10 + uniform(rng, -0.03, 0.03), uniform(rng, -0.02, 0.04), 0.0);
    let towards = planar(PI + uniform(rng, -0.35, 0.35));
    let (gap, rim) = match vessel_kind {
        Vessel::Cup => (0.20, 0.055),
        Vessel::Bottle => (0.18, 0.10),
    };
    let target = start + towards * (gap + uniform(rng, -0.02, 0.02));
    let lip = s.function_point();
    let yaw = match vessel_kind {
        // The pour lip (−x of the mug) towards the bowl, the handle away from it.
        Vessel::Cup => (-towards.y).atan2(-towards.x),
        // The hand (on +x of the bottle) towards the person.
        Vessel::Bottle => (-1.0f64).atan2(0.4) + uniform(rng, -0.3, 0.3),
    };
    let axis = Vector3::z().cross(&towards);
    let tilt = uniform(rng, 95.0, 120.0).to_radians() + if vessel_kind == Vessel::Bottle { 0.15 } else { 0.0 };
    let upright = rz(yaw);
    let keys = [
        (0.0, Pose::from_parts(start, rz(yaw + uniform(rng, -0.3, 0.3)))),
        (0.22, Pose::from_parts(start + up(0.12) + towards * 0.06, upright)),
        (
            0.45,
            placing(
                &lip,
                target - towards * 0.015 + up(rim + 0.045),
                rot(&axis, tilt) * upright,
            ),
        ),
        (
            0.68,
            placing(
                &lip,
                target - towards * 0.005 + up(rim + 0.035),
                rot(&axis, tilt + 0.2) * upright,
            ),
        ),
        (0.85, Pose::from_parts(start + up(0.10) + towards * 0.04, upright)),
        (
            1.0,
            Pose::from_parts(
                start + Vector3::new(uniform(rng, -0.02, 0.02), uniform(rng, -0.02, 0.02), 0.0),
                rz(yaw + uniform(rng, -0.3, 0.3)),
            ),
        ),
    ];
    let tool = Keys::at_fractions(s.duration, &keys).curve();
    let props = match vessel_kind {
        Vessel::Cup => vec![prop(
            "bowl",
            vessel(0.08, rim, 0.005, false),
            ceramic(rng),
            fixed(at(target, 0.0)),
        )?],
        Vessel::Bottle => vec![prop(
            "glass",
            vessel(0.035, rim, 0.003, true),
            shade([185, 215, 230], uniform(rng, 0.9, 1.05)),
            fixed(at(target, 0.0)),
        )?],
    };
    Ok(Script::new(tool, props))
}

/// Screwdriver: comes down onto a screw in a block, tip down, then twists back and forth about
/// its axis (50–90° strokes at 0.7–1.1 Hz, wobbling a little); the screw turns with each
/// forward stroke only and sinks by its thread pitch.
fn screwdriver(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let block_centre = s.work + Vector3::new(uniform(rng, -0.03, 0.03), 0.08, 0.0);
    let block_top = 0.04;
    let screw = block_centre + Vector3::new(uniform(rng, -0.02, 0.02), uniform(rng, -0.02, 0.02), 0.0);
    let protrusion = uniform(rng, 0.008, 0.014);
    let sink_per_rad = 0.0015 / TAU;
    let stroke = uniform(rng, 50.0, 90.0).to_radians();
    let hz = uniform(rng, 0.7, 1.1);
    let yaw0 = uniform(rng, 0.0, TAU);
    let approach = 0.15 * s.duration;
    let tip = s.function_point();
    let head = 0.003;
    // Turned angle of the hand, and of the screw (forward strokes only), after the approach.
    let turns = move |t: f64| {
        let tau = (t - approach).max(0.0) * hz;
        let (n, phase) = (tau.floor(), tau - tau.floor());
        let hand = 0.5 * stroke * (1.0 - (TAU * tau).cos());
        let screw_turn = stroke * n + if phase < 0.5 { hand } else { stroke };
        (hand, screw_turn)
    };
    let tool: Curve = Arc::new(move |t| {
        let (hand, turned) = turns(t);
        let wobble = rx(0.035 * (TAU * 0.7 * t).sin()) * ry(0.035 * (TAU * 0.5 * t).cos());
        let height = block_top + protrusion - sink_per_rad * turned + head + 0.05 * (1.0 - ramp(t, 0.0, approach));
        placing(&tip, screw + up(height), wobble * rz(yaw0 + hand) * ry(FRAC_PI_2))
    });
    let screw_pose: Curve = Arc::new(move |t| {
        let (_, turned) = turns(t);
        at(
            screw + up(block_top + protrusion - sink_per_rad * turned),
            yaw0 + turned,
        )
    });
    let mut screw_mesh = disc(0.0048, head).map_err(named("screw"))?;
    screw_mesh.append(
        &primitives::cylinder(0.002, 0.03, 10)
            .map_err(named("screw"))?
            .transformed(&Pose::from_translation(0.0, 0.0, -0.015)),
    );
    let mut slots = block([0.008, 0.0012, 0.0006]).map_err(named("screw"))?;
    slots.append(&block([0.0012, 0.008, 0.0006]).map_err(named("screw"))?);
    let slots = slots.transformed(&Pose::from_translation(0.0, 0.0, head));
    let props = vec![
        prop(
            "screw block",
            block([0.12, 0.10, block_top]),
            mix_colour([170, 125, 75], [225, 190, 140], rng.random::<f64>()),
            fixed(at(block_centre, uniform(rng, 0.0, PI))),
        )?,
        prop("screw", Ok(screw_mesh), [170, 165, 150], screw_pose.clone())?,
        prop("screw slots", Ok(slots), [60, 58, 55], screw_pose)?,
    ];
    Ok(Script {
        upper_arm: false,
        ..Script::new(tool, props)
    })
}

/// Plate: lifted by the rim from the table, tilted about the rim (20–40°), then rocked about
/// the radial axis the other way, and put back down.
fn plate(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let centre = s.work + Vector3::new(uniform(rng, -0.03, 0.03), 0.06, 0.0);
    // The grasp (+x of the plate) towards the person's right hand.
    let yaw = (-1.0f64).atan2(0.35) + uniform(rng, -0.3, 0.3);
    let rest = rz(yaw);
    let grasp = s.tool.tool_from_grasp.translation();
    let lift = uniform(rng, 0.10, 0.15);
    let lifted = Pose::from_parts(centre + up(lift), rest);
    let grasp_lifted = lifted.transform_point(&Point3::from(grasp)).coords;
    let tangent = rest * Vector3::y();
    let radial = rest * Vector3::x();
    let tilt = sign(rng) * uniform(rng, 20.0, 40.0).to_radians();
    let rock = -tilt.signum() * uniform(rng, 10.0, 20.0).to_radians();
    let keys = [
        (0.0, Pose::from_parts(centre, rest)),
        (0.28, lifted),
        (0.52, placing(&grasp, grasp_lifted, rot(&tangent, tilt) * rest)),
        (
            0.74,
            placing(&grasp, grasp_lifted + up(0.02), rot(&radial, rock) * rest),
        ),
        (
            1.0,
            Pose::from_parts(
                centre + Vector3::new(uniform(rng, -0.02, 0.02), uniform(rng, -0.02, 0.02), 0.0),
                rz(yaw + uniform(rng, -0.2, 0.2)),
            ),
        ),
    ];
    let tool = Keys::at_fractions(s.duration, &keys).curve();
    let props = vec![prop(
        "napkin",
        block([0.16, 0.16, 0.002]),
        hsv(rng.random::<f64>(), uniform(rng, 0.1, 0.5), uniform(rng, 0.7, 0.95)),
        fixed(at(centre + planar(yaw + PI) * 0.2, uniform(rng, 0.0, PI))),
    )?];
    Ok(Script::new(tool, props))
}

/// Glue stick: tip down on a sheet of paper, leaning back a little, rubbing back-and-forth
/// strokes (0.8–1.4 Hz) that drift across the sheet; it comes down at the start and lifts at
/// the end.
fn glue(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let paper_yaw = s.heading + uniform(rng, -0.4, 0.4);
    let paper = s.work + Vector3::new(0.0, 0.06, 0.0);
    let stroke_dir = planar(paper_yaw + uniform(rng, -0.3, 0.3));
    let across = Vector3::z().cross(&stroke_dir);
    let amplitude = uniform(rng, 0.03, 0.06);
    let hz = uniform(rng, 0.8, 1.4);
    let phase = uniform(rng, 0.0, TAU);
    let lean = uniform(rng, 10.0, 25.0).to_radians();
    let spin = uniform(rng, 0.0, TAU);
    let duration = s.duration;
    let tip = s.function_point();
    let paper_top = 0.0008;
    let tool: Curve = Arc::new(move |t| {
        let angle = TAU * hz * t + phase;
        let lift = 0.04 * (1.0 - ramp(t, 0.0, 0.12 * duration) + ramp(t, 0.88 * duration, duration));
        let drift = -0.05 + 0.10 * ramp(t, 0.1 * duration, 0.9 * duration);
        let point = paper + stroke_dir * (amplitude * angle.sin()) + across * drift + up(paper_top + 0.0003 + lift);
        let trail = rot(&across, 0.1 * angle.cos());
        placing(&tip, point, trail * rx(lean) * rz(spin) * ry(FRAC_PI_2))
    });
    let props = vec![prop(
        "paper",
        block([0.21, 0.297, paper_top]),
        shade([242, 242, 236], uniform(rng, 0.92, 1.02)),
        fixed(at(paper, paper_yaw)),
    )?];
    Ok(Script::new(tool, props))
}

/// Soap: lying flat on a cloth under the palm, rubbed in small circles (1–1.4 Hz) while turning
/// a little about the vertical; put down at the start, lifted at the end.
fn soap(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let cloth = s.work + Vector3::new(0.0, 0.05, 0.0);
    let yaw = PI + uniform(rng, -0.3, 0.3);
    let radius = uniform(rng, 0.025, 0.045);
    let hz = uniform(rng, 0.9, 1.4) * sign(rng);
    let phase = uniform(rng, 0.0, TAU);
    let duration = s.duration;
    let (cloth_top, half_thickness) = (0.004, 0.0125);
    let tool: Curve = Arc::new(move |t| {
        let angle = TAU * hz * t + phase;
        let lift = 0.04 * (1.0 - ramp(t, 0.0, 0.15 * duration) + ramp(t, 0.85 * duration, duration));
        let point =
            cloth + radius * Vector3::new(angle.cos(), angle.sin(), 0.0) + up(cloth_top + half_thickness + lift);
        Pose::from_parts(point, rz(yaw + 0.15 * (angle + 1.0).sin()) * rx(0.04 * angle.sin()))
    });
    let props = vec![prop(
        "cloth",
        primitives::rounded_box([0.24, 0.20, cloth_top], 0.02, 4)
            .map(|m| m.transformed(&Pose::from_translation(0.0, 0.0, cloth_top / 2.0))),
        hsv(rng.random::<f64>(), uniform(rng, 0.3, 0.7), uniform(rng, 0.5, 0.9)),
        fixed(at(cloth, uniform(rng, 0.0, PI))),
    )?];
    Ok(Script::new(tool, props))
}

/// Fork: tines pointing down at 55–70°, comes down onto a piece of potato on a saucer, stabs
/// into it, lifts it and brings it up towards the mouth.
fn fork(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.3, 0.3);
    let (fwd, left) = (planar(h), planar(h + FRAC_PI_2));
    let saucer = s.work + fwd * 0.08;
    let (saucer_top, piece_size) = (0.012, 0.02);
    let piece = saucer + left * uniform(rng, -0.02, 0.02) + up(saucer_top);
    let piece_top = piece + up(piece_size);
    let stab = uniform(rng, 55.0, 70.0).to_radians();
    let function_from_tool = s.tool.tool_from_function.inverse();
    let tines_down = move |angle: f64| {
        let z = fwd * angle.cos() - Vector3::z() * angle.sin();
        let y = left;
        let x = y.cross(&z);
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])))
    };
    let deg = f64::to_radians;
    let keys = [
        (0.0, piece_top + up(0.08) - fwd * 0.03, tines_down(stab - deg(15.0))),
        (0.30, piece_top + up(0.006), tines_down(stab)),
        (0.45, piece_top - up(0.012), tines_down(stab)),
        (0.70, piece_top + up(0.12), tines_down(stab - deg(20.0))),
        (
            1.0,
            piece_top + up(uniform(rng, 0.15, 0.2)) - fwd * uniform(rng, 0.08, 0.14),
            tines_down(stab - deg(45.0)),
        ),
    ]
    .map(|(f, p, r)| (f, Pose::from_parts(p, r)));
    let keys = Keys::at_fractions(s.duration, &keys);
    let tool: Curve = Arc::new(move |t| keys.at(t) * function_from_tool);
    let potato = mix_colour([235, 210, 130], [210, 170, 90], rng.random::<f64>());
    let mut props = vec![
        prop("saucer", disc(0.09, saucer_top), ceramic(rng), fixed(at(saucer, 0.0)))?,
        prop(
            "potato",
            block([piece_size; 3]),
            potato,
            carried(at(piece, uniform(rng, 0.0, PI)), 0.45 * s.duration, &tool, None),
        )?,
    ];
    for k in 0..2 {
        let spot = saucer + planar(h + 2.0 + 1.5 * f64::from(k)) * 0.045 + up(saucer_top);
        props.push(prop(
            "potato",
            block([piece_size; 3]),
            shade(potato, uniform(rng, 0.9, 1.05)),
            fixed(at(spot, uniform(rng, 0.0, PI))),
        )?);
    }
    Ok(Script::new(tool, props))
}

/// Ladle: dips into the soup in a pot, drags and tilts to fill, lifts out, carries over to a
/// bowl on the left and tips it out.
fn ladle(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.25, 0.25);
    let (fwd, left) = (planar(h), planar(h + FRAC_PI_2));
    let pot = s.work + fwd * 0.1;
    let (pot_radius, pot_height, soup) = (0.11, 0.11, 0.067);
    let bowl = pot + left * 0.22 + fwd * uniform(rng, -0.04, 0.02);
    let deg = f64::to_radians;
    let keys = [
        (0.0, pot + up(0.17), held(h, deg(30.0), 0.0)),
        (0.25, pot - fwd * 0.025 + up(soup - 0.022), held(h, deg(36.0), 0.0)),
        (0.42, pot + fwd * 0.025 + up(soup - 0.024), held(h, deg(32.0), 0.35)),
        (0.58, pot + up(soup + 0.03), held(h, deg(30.0), 0.0)),
        (0.80, pot + left * 0.08 + up(0.20), held(h + 0.2, deg(30.0), 0.0)),
        (1.0, bowl + up(0.11), held(h + 0.5, deg(30.0), uniform(rng, 0.9, 1.3))),
    ]
    .map(|(f, p, r)| (f, Pose::from_parts(p, r)));
    let tool = Keys::at_fractions(s.duration, &keys).placing(s.function_point());
    let props = vec![
        prop(
            "pot",
            vessel(pot_radius, pot_height, 0.005, true),
            shade([175, 178, 185], uniform(rng, 0.85, 1.05)),
            fixed(at(pot, 0.0)),
        )?,
        prop(
            "soup",
            disc(pot_radius - 0.006, 0.004),
            mix_colour([200, 90, 40], [230, 180, 60], rng.random::<f64>()),
            fixed(at(pot + up(soup - 0.004), 0.0)),
        )?,
        prop(
            "bowl",
            vessel(0.07, 0.05, 0.005, false),
            ceramic(rng),
            fixed(at(bowl, 0.0)),
        )?,
    ];
    Ok(Script::new(tool, props))
}

/// Whisk: the tip circles near the bottom of a bowl of batter (1.5–2.5 turns a second) while
/// the handle circles opposite, higher up, so the whisk pivots about a point between.
fn whisk(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let h = s.heading + uniform(rng, -0.3, 0.3);
    let fwd = planar(h);
    let bowl = s.work + fwd * 0.08;
    let tip_height = 0.022;
    let radius = uniform(rng, 0.025, 0.045);
    let lean = uniform(rng, 20.0, 35.0).to_radians();
    let butt0 = bowl + up(tip_height) + (-fwd * lean.sin() + Vector3::z() * lean.cos()) * 0.27;
    let omega = TAU * uniform(rng, 1.5, 2.5) * sign(rng);
    let phase = uniform(rng, 0.0, TAU);
    let tip_in_tool = s.function_point();
    let tool: Curve = Arc::new(move |t| {
        let angle = omega * t + phase;
        let ring = Vector3::new(angle.cos(), angle.sin(), 0.0);
        let tip = bowl + up(tip_height) + ring * radius;
        let butt = butt0 - ring * (0.3 * radius);
        let axis = tip - butt;
        placing(&tip_in_tool, tip, frame_xz(&axis, &(-fwd)))
    });
    let props = vec![
        prop(
            "bowl",
            vessel(0.10, 0.075, 0.005, false),
            ceramic(rng),
            fixed(at(bowl, 0.0)),
        )?,
        prop(
            "batter",
            disc(0.072, 0.012),
            shade([240, 215, 120], uniform(rng, 0.9, 1.03)),
            fixed(at(bowl + up(0.004), 0.0)),
        )?,
    ];
    Ok(Script::new(tool, props))
}

/// Scissors: blades upright, cutting into a sheet of paper that overhangs a book, snip by snip
/// (0.45–0.7 s each): each snip advances the blades 12–20 mm with a small rocking.
fn scissors(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let book = s.work + Vector3::new(-0.05, 0.06, 0.0);
    let book_height = 0.045;
    let paper = book + Vector3::new(0.10, 0.0, book_height);
    let paper_edge_x = paper.x + 0.105;
    let heading = PI + uniform(rng, -0.2, 0.2);
    let cut_y = paper.y + uniform(rng, -0.05, 0.05);
    let snip = uniform(rng, 0.45, 0.7);
    // At most 85 mm of cutting over the clip, so the blades stay in the overhanging paper.
    let advance = uniform(rng, 0.012, 0.02).min(0.085 * snip / s.duration);
    let tip = s.function_point();
    let tool: Curve = Arc::new(move |t| {
        let tau = t / snip;
        let (n, phase) = (tau.floor(), tau - tau.floor());
        let travelled = advance * (n + ramp(phase, 0.0, 0.6));
        let point = Vector3::new(paper_edge_x + 0.02 - travelled, cut_y, paper.z);
        let rock = 0.06 * (TAU * tau).sin();
        placing(&tip, point, held(heading, rock, 0.0))
    });
    let props = vec![
        prop(
            "book",
            block([0.22, 0.16, book_height]),
            hsv(rng.random::<f64>(), uniform(rng, 0.3, 0.7), uniform(rng, 0.3, 0.8)),
            fixed(at(book, 0.0)),
        )?,
        prop(
            "paper",
            block([0.21, 0.15, 0.0008]),
            shade([242, 242, 236], uniform(rng, 0.92, 1.02)),
            fixed(at(paper, 0.0)),
        )?,
    ];
    Ok(Script::new(tool, props))
}

/// Wrench: its jaw on a bolt head on a post, turning it 60° at a time: turn (tightening,
/// clockwise), lift off, swing back, drop back on; the bolt turns with the forward strokes.
fn wrench(s: &Setup<'_>, rng: &mut ChaCha8Rng) -> Result<Script, PropError> {
    let post = s.work + Vector3::new(uniform(rng, -0.03, 0.03), 0.08, 0.0);
    let post_height = 0.06;
    let bolt_height = 0.008;
    let plane = post_height + bolt_height / 2.0;
    // The handle from the bolt towards the person's right hand.
    let yaw0 = 1.0f64.atan2(-0.5) + uniform(rng, -0.3, 0.3);
    let stroke = 60f64.to_radians();
    let period = uniform(rng, 1.2, 1.8);
    let start = uniform(rng, 0.0, 0.3);
    let nut_in_tool = Vector3::new(0.155, 0.0, 0.0);
    let cycle = move |t: f64| {
        let tau = t / period + start;
        (tau.floor(), tau - tau.floor())
    };
    let tool: Curve = Arc::new(move |t| {
        let (_, phase) = cycle(t);
        let turn = stroke * (ramp(phase, 0.0, 0.45) - ramp(phase, 0.55, 0.85));
        let lift = 0.015 * (ramp(phase, 0.45, 0.55) - ramp(phase, 0.85, 1.0));
        placing(&nut_in_tool, post + up(plane + lift), rz(yaw0 - turn))
    });
    let bolt_pose: Curve = Arc::new(move |t| {
        let (n, phase) = cycle(t);
        at(post + up(post_height), yaw0 - stroke * (n + ramp(phase, 0.0, 0.45)))
    });
    let mut bolt = primitives::cylinder(0.0075, bolt_height, 6)
        .map_err(named("bolt"))?
        .transformed(&Pose::from_translation(0.0, 0.0, bolt_height / 2.0));
    bolt.append(&disc(0.0105, 0.0015).map_err(named("bolt"))?);
    let props = vec![
        prop(
            "post",
            primitives::cylinder(0.018, post_height, 24)
                .map(|m| m.transformed(&Pose::from_translation(0.0, 0.0, post_height / 2.0))),
            shade([120, 125, 130], uniform(rng, 0.8, 1.2)),
            fixed(at(post, 0.0)),
        )?,
        prop("bolt", Ok(bolt), [165, 168, 172], bolt_pose)?,
    ];
    Ok(Script::new(tool, props))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_is_a_minimum_jerk_step() {
        assert_eq!(smooth(0.0), 0.0);
        assert_eq!(smooth(1.0), 1.0);
        assert!((smooth(0.5) - 0.5).abs() < 1e-12);
        let h = 1e-6;
        assert!((smooth(h) - smooth(0.0)) / h < 1e-6);
        assert_eq!(ramp(2.0, 0.0, 1.0), 1.0);
        assert_eq!(ramp(-1.0, 0.0, 1.0), 0.0);
    }
}
