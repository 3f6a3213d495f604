//! The Universal Robots arm family: DH parameters, DH forward kinematics and the closed-form
//! inverse kinematics (all 8 branches).
//!
//! Frames follow the UR controller: `base` is the DH base frame and `tool0` the flange with z
//! pointing out, so `base_from_tool0` equals the teach pendant's TCP pose at zero TCP offset.
//! The standard DH convention is used: `T_i = Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)`.
//!
//! The IK follows the classic decomposition (Hawkins 2013, "Analytic inverse kinematics for
//! the Universal Robots UR-5/UR-10 arms"): θ1 from the wrist-centre position, θ5 and θ6 from
//! the direction of the (parallel) axes 2–4 seen from the flange, then θ2, θ3, θ4 from the
//! planar 3R sub-problem. Branch bits: shoulder (θ1 choice), wrist (sign of θ5), elbow (sign of
//! θ3). At a wrist singularity (sin θ5 ≈ 0) θ6 is taken from the seed.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Matrix6, Vector3};
use serde::{Deserialize, Serialize};

use super::ik::IkError;
use crate::pose::Pose;

/// DH parameters and limits of a UR arm (m, rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UrParams {
    /// Model name, e.g. "ur10e".
    pub name: &'static str,
    /// Link offsets `d1..d6` (m).
    pub d: [f64; 6],
    /// Link lengths `a1..a6` (m).
    pub a: [f64; 6],
    /// Link twists `α1..α6` (rad).
    pub alpha: [f64; 6],
    /// Position limits (symmetric, ± this value, rad).
    pub position_limit: [f64; 6],
    /// Speed limits (rad/s).
    pub velocity_limit: [f64; 6],
    /// Torque limits (N·m).
    pub effort_limit: [f64; 6],
    /// Link masses: shoulder, upper arm, forearm, wrist 1, wrist 2, wrist 3 (kg).
    pub mass: [f64; 6],
}

/// Joint names shared by the UR family (as in the ROS descriptions).
pub const UR_JOINT_NAMES: [&str; 6] = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
];

impl UrParams {
    /// The UR10e (published DH parameters; ±2π on all joints but the elbow (±π);
    /// 120°/s base and shoulder, 180°/s elbow and wrists).
    pub const UR10E: UrParams = UrParams {
        name: "ur10e",
        d: [0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655],
        a: [0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0],
        alpha: [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0],
        position_limit: [TAU, TAU, PI, TAU, TAU, TAU],
        velocity_limit: [
            120.0 * PI / 180.0,
            120.0 * PI / 180.0,
            180.0 * PI / 180.0,
            180.0 * PI / 180.0,
            180.0 * PI / 180.0,
            180.0 * PI / 180.0,
        ],
        effort_limit: [330.0, 330.0, 150.0, 56.0, 56.0, 56.0],
        mass: [7.369, 13.051, 3.989, 2.1, 1.98, 0.615],
    };

    /// `T_i` of DH row `i` (0-based) at joint angle `theta`.
    pub fn dh_transform(&self, i: usize, theta: f64) -> Pose {
        Pose::from_axis_angle(&Vector3::z(), theta)
            * Pose::from_translation(self.a[i], 0.0, self.d[i])
            * Pose::from_axis_angle(&Vector3::x(), self.alpha[i])
    }

    /// `base_from_tool0` by the DH product.
    pub fn forward_kinematics(&self, q: &[f64; 6]) -> Pose {
        (0..6).fold(Pose::identity(), |acc, i| acc * self.dh_transform(i, q[i]))
    }

    /// True when every joint is within its position limit (with `tolerance`).
    pub fn within_limits(&self, q: &[f64; 6], tolerance: f64) -> bool {
        q.iter()
            .zip(&self.position_limit)
            .all(|(v, l)| v.abs() <= l + tolerance)
    }
}

/// Which of the 8 closed-form branches a solution belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct UrBranch {
    /// θ1 choice (`true`: ψ + asin(d4/r), `false`: ψ + π − asin(d4/r)).
    pub shoulder_left: bool,
    /// Sign of θ5 (`true`: θ5 ≥ 0).
    pub wrist_up: bool,
    /// Sign of θ3 (`true`: θ3 ≥ 0).
    pub elbow_up: bool,
}

/// One closed-form solution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct UrIkSolution {
    /// Joint angles (rad), within the limits, each chosen among its 2π-equivalents nearest to
    /// the seed.
    pub q: [f64; 6],
    /// The branch it came from.
    pub branch: UrBranch,
    /// Set when the solution sits at a wrist singularity (θ6 taken from the seed).
    pub wrist_singular: bool,
}

/// Closed-form IK for a UR arm, optionally for a TCP offset from `tool0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UrIk {
    /// The arm.
    pub params: UrParams,
    /// Tool-centre point in the flange frame.
    pub tool0_from_tcp: Pose,
}

/// Clamp for arguments of acos/asin that rounding pushed just past ±1.
const EDGE: f64 = 1e-9;
/// |sin θ5| below this is treated as a wrist singularity.
const WRIST_SINGULAR: f64 = 1e-10;

fn wrap(angle: f64) -> f64 {
    let a = (angle + PI).rem_euclid(TAU) - PI;
    if a <= -PI { a + TAU } else { a }
}

impl UrIk {
    /// IK for the flange (`tool0`).
    pub fn new(params: UrParams) -> Self {
        Self {
            params,
            tool0_from_tcp: Pose::identity(),
        }
    }

    /// IK for a TCP offset from the flange.
    pub fn with_tcp(params: UrParams, tool0_from_tcp: Pose) -> Self {
        Self { params, tool0_from_tcp }
    }

    /// `base_from_tcp` at `q`.
    pub fn forward_kinematics(&self, q: &[f64; 6]) -> Pose {
        self.params.forward_kinematics(q) * self.tool0_from_tcp
    }

    /// The 6×6 geometric Jacobian of the TCP at `q` in the base frame: rows 0–2 the TCP's
    /// linear velocity, rows 3–5 its angular velocity, one column per joint (from the DH frames:
    /// joint `i` turns about the z axis of frame `i − 1`).
    pub fn jacobian(&self, q: &[f64; 6]) -> Matrix6<f64> {
        let mut frames = [Pose::identity(); 6];
        let mut pose = Pose::identity();
        for (i, frame) in frames.iter_mut().enumerate() {
            *frame = pose;
            pose = pose * self.params.dh_transform(i, q[i]);
        }
        let tcp = (pose * self.tool0_from_tcp).translation();
        let mut jac = Matrix6::zeros();
        for (i, frame) in frames.iter().enumerate() {
            let axis = frame.transform_vector(&Vector3::z());
            let linear = axis.cross(&(tcp - frame.translation()));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&linear);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&axis);
        }
        jac
    }

    /// All solutions (up to 8) for `base_from_tcp = target`, each joint within its limits and
    /// the 2π-equivalent nearest to `seed`; sorted by distance to `seed`. Empty when the target
    /// is out of reach.
    pub fn solve_all(&self, target: &Pose, seed: &[f64; 6]) -> Vec<UrIkSolution> {
        if !target.is_finite() {
            return Vec::new();
        }
        let p = &self.params;
        let (a2, a3, d4, d6) = (p.a[1], p.a[2], p.d[3], p.d[5]);
        let base_from_tool0 = *target * self.tool0_from_tcp.inverse();
        let r = base_from_tool0.rotation_matrix();
        let p06 = base_from_tool0.translation();
        let z6 = r.column(2).into_owned();
        let p05 = p06 - z6 * d6;
        let radius = p05.x.hypot(p05.y);
        let mut out = Vec::with_capacity(8);
        if radius < d4.abs() - EDGE {
            return out;
        }
        let psi = p05.y.atan2(p05.x);
        let phi = (d4 / radius).clamp(-1.0, 1.0).asin();
        for shoulder_left in [true, false] {
            let t1 = if shoulder_left { psi + phi } else { psi + PI - phi };
            let (s1, c1) = t1.sin_cos();
            // Direction of the parallel axes 2-4 (z1 = (s1, -c1, 0)) seen in the flange frame:
            // v = R06ᵀ z1 = (s5 c6, -s5 s6, c5).
            let z1 = Vector3::new(s1, -c1, 0.0);
            let v = r.transpose() * z1;
            // atan2 keeps θ5 accurate near the singularity, where acos(c5) loses half the digits.
            let s5_abs = v.x.hypot(v.y);
            for wrist_up in [true, false] {
                let t5 = if wrist_up {
                    s5_abs.atan2(v.z)
                } else {
                    (-s5_abs).atan2(v.z)
                };
                let s5 = if wrist_up { s5_abs } else { -s5_abs };
                let (t6, wrist_singular) = if s5.abs() < WRIST_SINGULAR {
                    (seed[5], true)
                } else {
                    ((-v.y / s5).atan2(v.x / s5), false)
                };
                // Planar sub-problem: T14 = T01⁻¹ · T06 · (T45 · T56)⁻¹.
                let t14 = p.dh_transform(0, t1).inverse()
                    * base_from_tool0
                    * (p.dh_transform(4, t5) * p.dh_transform(5, t6)).inverse();
                let m14 = t14.rotation_matrix();
                let p14 = t14.translation();
                // Frame 3's origin is frame 4's moved back by d4 along the planes' common normal
                // (z of frame 1), so its in-plane coordinates are those of frame 4.
                let (x, y) = (p14.x, p14.y);
                let c3 = (x * x + y * y - a2 * a2 - a3 * a3) / (2.0 * a2 * a3);
                if c3.abs() > 1.0 + EDGE {
                    continue;
                }
                let c3 = c3.clamp(-1.0, 1.0);
                for elbow_up in [true, false] {
                    let t3 = if elbow_up { c3.acos() } else { -c3.acos() };
                    let t2 = y.atan2(x) - (a3 * t3.sin()).atan2(a2 + a3 * t3.cos());
                    let t234 = m14[(1, 0)].atan2(m14[(0, 0)]);
                    let t4 = t234 - t2 - t3;
                    let raw = [t1, t2, t3, t4, t5, t6];
                    if let Some(q) = self.nearest_within_limits(&raw, seed) {
                        let branch = UrBranch {
                            shoulder_left,
                            wrist_up,
                            elbow_up,
                        };
                        out.push(UrIkSolution {
                            q,
                            branch,
                            wrist_singular,
                        });
                    }
                    if c3.abs() >= 1.0 {
                        break; // elbow straight: both signs give the same solution
                    }
                }
                if wrist_singular {
                    break; // both wrist signs coincide
                }
            }
            if phi.abs() >= FRAC_PI_2 - 1e-12 {
                break;
            }
        }
        let distance = |q: &[f64; 6]| q.iter().zip(seed).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
        out.sort_by(|a, b| distance(&a.q).total_cmp(&distance(&b.q)));
        out
    }

    /// The solution nearest to `seed` (joint-space Euclidean distance), verified by FK.
    pub fn solve_nearest(&self, target: &Pose, seed: &[f64; 6]) -> Result<UrIkSolution, IkError> {
        if !target.is_finite() {
            return Err(IkError::NotFinite);
        }
        let all = self.solve_all(target, seed);
        let mut best_residual = (f64::INFINITY, f64::INFINITY);
        for s in &all {
            let reached = self.forward_kinematics(&s.q);
            let (dp, dr) = (
                reached.translation_distance(target),
                reached.rotation_distance_deg(target),
            );
            if dp < 1e-6 && dr < 1e-4 {
                return Ok(*s);
            }
            if dp < best_residual.0 {
                best_residual = (dp, dr);
            }
        }
        let reach = self.params.a[1].abs() + self.params.a[2].abs() + self.params.d[3].abs() + self.params.d[4].abs();
        let wrist = target.translation().norm();
        Err(IkError::Unreachable {
            position_error: best_residual.0,
            rotation_error_deg: best_residual.1,
            attempts: 8,
            detail: if all.is_empty() {
                format!(
                    "; no closed-form branch exists (target {:.3} m from the base, the {} reaches about {:.3} m)",
                    wrist, self.params.name, reach
                )
            } else {
                String::new()
            },
        })
    }

    /// Picks, per joint, the 2π-equivalent of `raw` nearest to `seed` that lies within the limits.
    fn nearest_within_limits(&self, raw: &[f64; 6], seed: &[f64; 6]) -> Option<[f64; 6]> {
        let mut q = [0.0; 6];
        for i in 0..6 {
            let limit = self.params.position_limit[i] + 1e-12;
            let base = wrap(raw[i]);
            let k = ((seed[i] - base) / TAU).round();
            let mut best: Option<f64> = None;
            for dk in [-1.0, 0.0, 1.0] {
                let cand = base + (k + dk) * TAU;
                if cand.abs() <= limit && best.is_none_or(|b| (cand - seed[i]).abs() < (b - seed[i]).abs()) {
                    best = Some(cand);
                }
            }
            if best.is_none() && base.abs() <= limit {
                best = Some(base);
            }
            q[i] = best?;
        }
        Some(q)
    }
}
