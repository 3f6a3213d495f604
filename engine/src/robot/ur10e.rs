//! The project's own UR10e (+ Robotiq 2F-140) description, generated from the published
//! parameters ([`UrParams::UR10E`]) rather than copied from anyone's meshes.
//!
//! Link frames sit on the joint axes in the DH convention: joint `i+1`'s origin is DH row
//! `i`'s fixed part `Tz(d_i) · Tx(a_i) · Rx(α_i)`, so the URDF's `base → tool0` equals the DH
//! product exactly and matches the teach pendant. Link geometry is cylinders and boxes sized
//! like the real links (housing radii 75/62/46 mm, the upper arm and forearm offset along the
//! joint axes by the real shoulder and elbow offsets 176.2 mm and 39.3 mm, so the arm folds
//! the way the real one does).
//!
//! The files in `assets/robots/ur10e/` are this module's output; a test keeps them identical,
//! and `p2pt robot write-urdf` regenerates them.

use std::f64::consts::FRAC_PI_2;

use urdf_rs as u;

use super::gripper::Robotiq2F140;
use super::ur::{UR_JOINT_NAMES, UrParams};
use super::urdf_writer::{Part, cylinder, frame, joint, limit, link, material, origin};

/// Offset of the upper-arm tube along the shoulder-lift axis (m).
pub const SHOULDER_OFFSET: f64 = 0.1762;
/// Offset of the forearm tube along the elbow axis (m).
pub const ELBOW_OFFSET: f64 = 0.0393;

/// Link names of the arm, base first.
pub const LINK_NAMES: [&str; 8] = [
    "base",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
    "tool0",
];

/// Cylinder along x (rotated from URDF's z).
fn cylinder_x(radius: f64, length: f64, center: [f64; 3]) -> Part {
    cylinder(radius, length, center, [0.0, FRAC_PI_2, 0.0])
}

/// Cylinder along y.
fn cylinder_y(radius: f64, length: f64, center: [f64; 3]) -> Part {
    cylinder(radius, length, center, [FRAC_PI_2, 0.0, 0.0])
}

/// Cylinder along z from `z0` to `z1` at `(x, y)`.
fn cylinder_z(radius: f64, x: f64, y: f64, z0: f64, z1: f64) -> Part {
    cylinder(radius, z1 - z0, [x, y, (z0 + z1) / 2.0], [0.0; 3])
}

/// The arm alone (`base` … `tool0`), for UR parameters `p`.
pub fn arm_description(p: &UrParams) -> u::Robot {
    let [d1, _, _, d4, d5, d6] = p.d;
    let [_, a2, a3, _, _, _] = p.a;
    let m = p.mass;
    let links = vec![
        link(
            "base",
            4.0,
            [0.0, 0.0, 0.02],
            [0.15, 0.15, 0.04],
            &[cylinder_z(0.075, 0.0, 0.0, 0.0, 0.04)],
            "ur_grey",
        ),
        link(
            "shoulder_link",
            m[0],
            [0.0, 0.0, d1 - 0.03],
            [0.15, 0.15, 0.18],
            &[
                cylinder_z(0.075, 0.0, 0.0, 0.04, d1),
                cylinder_y(0.075, 0.15, [0.0, 0.0, d1]),
            ],
            "ur_blue",
        ),
        link(
            "upper_arm_link",
            m[1],
            [a2 / 2.0, 0.0, SHOULDER_OFFSET],
            [a2.abs(), 0.12, 0.12],
            &[
                cylinder_z(0.075, 0.0, 0.0, SHOULDER_OFFSET - 0.09, SHOULDER_OFFSET + 0.07),
                cylinder_x(0.06, a2.abs() - 0.15, [a2 / 2.0, 0.0, SHOULDER_OFFSET]),
                cylinder_z(0.0625, a2, 0.0, SHOULDER_OFFSET - 0.07, SHOULDER_OFFSET + 0.07),
            ],
            "ur_grey",
        ),
        link(
            "forearm_link",
            m[2],
            [a3 / 2.0, 0.0, ELBOW_OFFSET],
            [a3.abs(), 0.1, 0.1],
            &[
                cylinder_z(0.06, 0.0, 0.0, -0.02, 0.10),
                cylinder_x(0.045, a3.abs() - 0.12, [a3 / 2.0, 0.0, ELBOW_OFFSET]),
                cylinder_z(0.046, a3, 0.0, -0.01, 0.10),
            ],
            "ur_grey",
        ),
        link(
            "wrist_1_link",
            m[3],
            [0.0, 0.0, d4],
            [0.092, 0.092, 0.1],
            &[cylinder_z(0.046, 0.0, 0.0, 0.105, d4 + 0.046)],
            "ur_blue",
        ),
        link(
            "wrist_2_link",
            m[4],
            [0.0, 0.0, d5],
            [0.092, 0.092, 0.116],
            &[cylinder_z(0.046, 0.0, 0.0, 0.06, d5 + 0.046)],
            "ur_blue",
        ),
        link(
            "wrist_3_link",
            m[5],
            [0.0, 0.0, d6 - 0.03],
            [0.092, 0.092, 0.06],
            &[
                cylinder_z(0.046, 0.0, 0.0, 0.05, d6 - 0.01),
                cylinder_z(0.0315, 0.0, 0.0, d6 - 0.01, d6),
            ],
            "ur_grey",
        ),
        frame("tool0"),
    ];
    let mut joints = Vec::new();
    for i in 0..6 {
        // Joint i+1 sits where DH row i-1's fixed part ends (identity for the first joint).
        let at = if i == 0 {
            origin([0.0; 3], [0.0; 3])
        } else {
            origin([p.a[i - 1], 0.0, p.d[i - 1]], [p.alpha[i - 1], 0.0, 0.0])
        };
        joints.push(joint(
            UR_JOINT_NAMES[i],
            u::JointType::Revolute,
            LINK_NAMES[i],
            LINK_NAMES[i + 1],
            at,
            [0.0, 0.0, 1.0],
            limit(
                -p.position_limit[i],
                p.position_limit[i],
                p.velocity_limit[i],
                p.effort_limit[i],
            ),
            None,
        ));
    }
    joints.push(joint(
        "wrist_3_tool0_joint",
        u::JointType::Fixed,
        "wrist_3_link",
        "tool0",
        origin([p.a[5], 0.0, p.d[5]], [p.alpha[5], 0.0, 0.0]),
        [0.0, 0.0, 1.0],
        u::JointLimit::default(),
        None,
    ));
    u::Robot {
        name: p.name.to_owned(),
        version: None,
        links,
        joints,
        materials: vec![
            material("ur_grey", [0.75, 0.76, 0.78, 1.0]),
            material("ur_blue", [0.35, 0.55, 0.78, 1.0]),
            material("gripper_black", [0.12, 0.12, 0.13, 1.0]),
            material("gripper_grey", [0.45, 0.45, 0.47, 1.0]),
            material("gripper_pad", [0.2, 0.2, 0.22, 1.0]),
        ],
    }
}

/// The arm with a Robotiq 2F-140 on `tool0`.
pub fn arm_with_gripper(p: &UrParams, gripper: &Robotiq2F140) -> u::Robot {
    let mut robot = arm_description(p);
    robot.name = format!("{}_2f140", p.name);
    gripper.append_urdf(&mut robot, "tool0");
    robot
}

/// URDF text of a description, with a header saying where it came from.
pub fn to_urdf_string(robot: &u::Robot) -> Result<String, String> {
    let body = urdf_rs::write_to_string(robot).map_err(|e| e.to_string())?;
    let body = body.trim_start_matches("<?xml version=\"1.0\"?>").trim_start();
    Ok(format!(
        "<?xml version=\"1.0\"?>\n<!-- Generated by p2pt-engine (robot::ur10e) from the published UR10e DH parameters; \
         do not edit: run `p2pt robot write-urdf` -->\n{body}\n"
    ))
}

/// The two generated files: `(file name, URDF text)` for the bare arm and the arm with gripper.
pub fn generated_files() -> Result<Vec<(&'static str, String)>, String> {
    let p = UrParams::UR10E;
    Ok(vec![
        ("ur10e.urdf", to_urdf_string(&arm_description(&p))?),
        (
            "ur10e_2f140.urdf",
            to_urdf_string(&arm_with_gripper(&p, &Robotiq2F140::default()))?,
        ),
    ])
}
