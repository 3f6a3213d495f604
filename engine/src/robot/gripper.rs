//! The Robotiq 2F-140 adaptive gripper: its parallelogram finger linkage, the mapping between
//! the driven joint and the opening (stroke 0–140 mm), and its URDF description.
//!
//! Each finger is a parallelogram four-bar: the outer knuckle (driven by `finger_joint`, or
//! mimicking it on the right) and the inner knuckle rotate together about two base pivots, and
//! the finger, hinged at the outer knuckle's tip, counter-rotates so its pad stays parallel to
//! the other's. In the tree, the closed loop is cut at the inner knuckle's tip: one driven joint
//! and five mimics (`left_inner_knuckle_joint`, `left_inner_finger_joint`,
//! `right_outer_knuckle_joint`, `right_inner_knuckle_joint`, `right_inner_finger_joint`).
//!
//! Gripper base frame: origin on the flange (`tool0`), z along the approach direction, y the
//! direction the fingers close along (left finger at −y). The `tcp` frame is the centre between
//! the pads when fully closed.

use serde::Serialize;
use urdf_rs as u;

use super::urdf_writer::{cuboid, cylinder, frame, joint, limit, link, origin};

/// Name of the driven joint.
pub const DRIVEN_JOINT: &str = "finger_joint";

/// Geometry of the 2F-140 linkage (m, rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Robotiq2F140 {
    /// Opening between the pads at `finger_joint = 0` (m).
    pub stroke: f64,
    /// Upper limit of `finger_joint`: fully closed (rad).
    pub closed_angle: f64,
    /// Knuckle length, pivot to pivot (m), equal for both bars of the parallelogram.
    pub knuckle_length: f64,
    /// Outer knuckle pivot: distance from the centre plane and height above the flange (m).
    pub outer_pivot: [f64; 2],
    /// Inner knuckle pivot: distance from the centre plane and height (m).
    pub inner_pivot: [f64; 2],
    /// Height of the pad centre above the outer knuckle's tip (m).
    pub pad_height: f64,
    /// How far the fingertips reach beyond the pad centre along the approach axis (m).
    pub fingertip_beyond_pad: f64,
    /// Mass of the whole gripper (kg).
    pub mass: f64,
}

impl Default for Robotiq2F140 {
    fn default() -> Self {
        Self {
            stroke: 0.140,
            closed_angle: 0.7,
            knuckle_length: 0.11,
            outer_pivot: [0.030, 0.055],
            inner_pivot: [0.013, 0.062],
            pad_height: 0.045,
            fingertip_beyond_pad: 0.008,
            mass: 1.025,
        }
    }
}

impl Robotiq2F140 {
    /// Angle of the knuckles from the approach axis when open (rad), chosen so that the pads
    /// are `stroke` apart at 0 and touch at `closed_angle`.
    pub fn open_knuckle_angle(&self) -> f64 {
        // L (sin β0 − sin(β0 − θc)) = stroke / 2  ⇔  2 L cos(β0 − θc/2) sin(θc/2) = stroke / 2
        let half = self.closed_angle / 2.0;
        half + (self.stroke / 2.0 / (2.0 * self.knuckle_length * half.sin()))
            .clamp(-1.0, 1.0)
            .acos()
    }

    /// How far the pad face sits inward of the outer knuckle's tip (m).
    pub fn pad_inset(&self) -> f64 {
        self.outer_pivot[0] + self.knuckle_length * self.open_knuckle_angle().sin() - self.stroke / 2.0
    }

    /// Opening between the pads (m) at driven-joint angle `theta` (rad).
    pub fn width_at(&self, theta: f64) -> f64 {
        let beta = self.open_knuckle_angle() - theta;
        2.0 * (self.outer_pivot[0] + self.knuckle_length * beta.sin() - self.pad_inset())
    }

    /// Driven-joint angle (rad) for an opening (m); the opening is clamped to `[0, stroke]`.
    pub fn angle_for_width(&self, width: f64) -> f64 {
        let w = width.clamp(0.0, self.stroke);
        let s = ((w / 2.0 - self.outer_pivot[0] + self.pad_inset()) / self.knuckle_length).clamp(-1.0, 1.0);
        (self.open_knuckle_angle() - s.asin()).clamp(0.0, self.closed_angle)
    }

    /// Height of the pad centres above the flange (m) at angle `theta`: the fingertips rise
    /// as the gripper closes.
    pub fn pad_height_at(&self, theta: f64) -> f64 {
        let beta = self.open_knuckle_angle() - theta;
        self.outer_pivot[1] + self.knuckle_length * beta.cos() + self.pad_height
    }

    /// How far the fingertips reach beyond the fixed `tcp` frame along the approach axis at
    /// angle `theta` (m): the depth below a top-down grasp point the fingers need clear.
    pub fn fingertip_beyond_tcp(&self, theta: f64) -> f64 {
        self.pad_height_at(theta) + self.fingertip_beyond_pad - self.tcp_height()
    }

    /// Height of the fixed `tcp` frame above the flange: the pad centre when fully closed (m).
    pub fn tcp_height(&self) -> f64 {
        self.pad_height_at(self.closed_angle)
    }

    /// Adds the gripper's links and joints to a URDF, mounted on link `parent` with the given
    /// link-name prefix (empty for none).
    pub fn append_urdf(&self, robot: &mut u::Robot, parent: &str) {
        let base = "gripper_base_link";
        let l = self.knuckle_length;
        let beta0 = self.open_knuckle_angle();
        let inset = self.pad_inset();
        let finger_mass = 0.06;
        let knuckle_mass = 0.04;
        let base_mass = self.mass - 2.0 * finger_mass - 4.0 * knuckle_mass;
        robot.links.push(link(
            base,
            base_mass,
            [0.0, 0.0, 0.035],
            [0.075, 0.09, 0.07],
            &[
                cylinder(0.0375, 0.045, [0.0, 0.0, 0.0225], [0.0; 3]),
                cuboid([0.045, 0.09, 0.03], [0.0, 0.0, 0.055]),
            ],
            "gripper_black",
        ));
        robot.joints.push(joint(
            "tool0_gripper_joint",
            u::JointType::Fixed,
            parent,
            base,
            origin([0.0; 3], [0.0; 3]),
            [0.0, 0.0, 1.0],
            u::JointLimit::default(),
            None,
        ));
        let lim = limit(0.0, self.closed_angle, 2.0, 1000.0);
        for (side, s) in [("left", -1.0), ("right", 1.0)] {
            let outer = format!("{side}_outer_knuckle");
            let inner = format!("{side}_inner_knuckle");
            let finger = format!("{side}_inner_finger");
            // Knuckle frames are tilted outward by β0 about x; +θ closes both sides.
            let tilt = [-s * beta0, 0.0, 0.0];
            let closing_axis = [s, 0.0, 0.0];
            let knuckle = |name: &str| {
                link(
                    name,
                    knuckle_mass,
                    [0.0, 0.0, l / 2.0],
                    [0.03, 0.012, l],
                    &[cuboid([0.03, 0.012, l - 0.012], [0.0, 0.0, l / 2.0])],
                    "gripper_grey",
                )
            };
            robot.links.push(knuckle(&outer));
            robot.links.push(knuckle(&inner));
            // The finger frame stays parallel to the base frame: the pad face is at y = -s·inset.
            let bar = 0.014;
            robot.links.push(link(
                &finger,
                finger_mass,
                [0.0, -s * (inset - bar / 2.0), 0.03],
                [0.027, 0.03, 0.07],
                &[
                    cuboid([0.027, inset - bar, 0.016], [0.0, -s * (inset - bar) / 2.0, 0.0]),
                    {
                        // The bar runs from just below the hinge to the fingertip.
                        let (bottom, top) = (-0.008, self.pad_height + self.fingertip_beyond_pad);
                        cuboid(
                            [0.027, bar, top - bottom],
                            [0.0, -s * (inset - bar / 2.0), (top + bottom) / 2.0],
                        )
                    },
                ],
                "gripper_pad",
            ));
            let outer_at = origin([0.0, s * self.outer_pivot[0], self.outer_pivot[1]], tilt);
            let inner_at = origin([0.0, s * self.inner_pivot[0], self.inner_pivot[1]], tilt);
            let (outer_name, outer_mimic) = if side == "left" {
                (DRIVEN_JOINT.to_owned(), None)
            } else {
                ("right_outer_knuckle_joint".to_owned(), Some((DRIVEN_JOINT, 1.0, 0.0)))
            };
            robot.joints.push(joint(
                &outer_name,
                u::JointType::Revolute,
                base,
                &outer,
                outer_at,
                closing_axis,
                lim.clone(),
                outer_mimic,
            ));
            robot.joints.push(joint(
                &format!("{side}_inner_knuckle_joint"),
                u::JointType::Revolute,
                base,
                &inner,
                inner_at,
                closing_axis,
                lim.clone(),
                Some((DRIVEN_JOINT, 1.0, 0.0)),
            ));
            // Counter-rotation keeps the finger parallel: same axis, opposite angle.
            robot.joints.push(joint(
                &format!("{side}_inner_finger_joint"),
                u::JointType::Revolute,
                &outer,
                &finger,
                origin([0.0, 0.0, l], [s * beta0, 0.0, 0.0]),
                closing_axis,
                limit(-self.closed_angle, 0.0, 2.0, 1000.0),
                Some((DRIVEN_JOINT, -1.0, 0.0)),
            ));
        }
        robot.links.push(frame("tcp"));
        robot.joints.push(joint(
            "gripper_tcp_joint",
            u::JointType::Fixed,
            base,
            "tcp",
            origin([0.0, 0.0, self.tcp_height()], [0.0; 3]),
            [0.0, 0.0, 1.0],
            u::JointLimit::default(),
            None,
        ));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stroke_and_closing() {
        let g = Robotiq2F140::default();
        assert!((g.width_at(0.0) - 0.140).abs() < 1e-12);
        assert!(g.width_at(g.closed_angle).abs() < 1e-12);
        // Monotonic closing.
        let mut last = f64::INFINITY;
        for i in 0..=70 {
            let w = g.width_at(i as f64 * 0.01);
            assert!(w < last);
            last = w;
        }
        for w in [0.0, 0.01, 0.035, 0.07, 0.1, 0.14] {
            assert!((g.width_at(g.angle_for_width(w)) - w).abs() < 1e-9, "width {w}");
        }
        // The fingertips rise while closing, as the real 2F-140's do.
        assert!(g.pad_height_at(g.closed_angle) > g.pad_height_at(0.0) + 0.02);
    }
}
