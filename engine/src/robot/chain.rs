//! Serial chains: the joint path between a base link and a tip link, with fast FK and the
//! geometric Jacobian.

use nalgebra::{DMatrix, UnitQuaternion, Vector3};

use super::RobotError;
use super::model::{JointKind, RobotModel};
use crate::pose::Pose;

#[derive(Debug, Clone)]
struct ChainJoint {
    name: String,
    kind: JointKind,
    /// Fixed transforms between the previous movable joint and this one, folded together.
    prev_from_joint: Pose,
    axis: Vector3<f64>,
    /// (chain variable, multiplier, offset).
    source: (usize, f64, f64),
}

/// The path of joints from `base` to `tip`, with its own joint vector: the model's actuated
/// joints that move any joint on the path, in model order.
#[derive(Debug, Clone)]
pub struct SerialChain {
    base: String,
    tip: String,
    joints: Vec<ChainJoint>,
    /// Fixed transform from the last movable joint to the tip, folded together.
    last_from_tip: Pose,
    /// Model DoF index of each chain variable.
    model_dofs: Vec<usize>,
    names: Vec<String>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    velocity: Vec<f64>,
    /// Optional tool-centre-point offset applied after the tip.
    tip_from_tcp: Pose,
}

impl SerialChain {
    /// The chain from link `base` down to link `tip`.
    pub fn new(model: &RobotModel, base: &str, tip: &str) -> Result<Self, RobotError> {
        let base_id = model.link_id(base)?;
        let tip_id = model.link_id(tip)?;
        let path = model.path_to_root(tip_id);
        let start = path
            .iter()
            .position(|&l| l == base_id)
            .ok_or_else(|| RobotError::NotAChain {
                robot: model.name.clone(),
                base: base.to_owned(),
                tip: tip.to_owned(),
            })?;
        let joint_ids: Vec<usize> = path[start + 1..]
            .iter()
            .filter_map(|&l| model.links[l].parent_joint)
            .collect();
        let mut model_dofs: Vec<usize> = Vec::new();
        for &j in &joint_ids {
            if let Some((dof, _, _)) = model.joint_source[j]
                && !model_dofs.contains(&dof)
            {
                model_dofs.push(dof);
            }
        }
        model_dofs.sort_unstable();
        let mut joints = Vec::new();
        let mut pending = Pose::identity();
        for &j in &joint_ids {
            let joint = &model.joints[j];
            match model.joint_source[j] {
                Some((dof, multiplier, offset)) if joint.kind.is_movable() => {
                    let var = model_dofs.iter().position(|&d| d == dof).unwrap_or(0);
                    joints.push(ChainJoint {
                        name: joint.name.clone(),
                        kind: joint.kind,
                        prev_from_joint: pending * joint.parent_from_joint,
                        axis: joint.axis.into_inner(),
                        source: (var, multiplier, offset),
                    });
                    pending = Pose::identity();
                }
                _ => pending = pending * joint.parent_from_joint,
            }
        }
        let limits = model.dof_limits();
        let names = model.dof_names();
        Ok(Self {
            base: base.to_owned(),
            tip: tip.to_owned(),
            joints,
            last_from_tip: pending,
            names: model_dofs.iter().map(|&d| names[d].to_owned()).collect(),
            lower: model_dofs.iter().map(|&d| limits[d].lower).collect(),
            upper: model_dofs.iter().map(|&d| limits[d].upper).collect(),
            velocity: model_dofs.iter().map(|&d| limits[d].velocity).collect(),
            model_dofs,
            tip_from_tcp: Pose::identity(),
        })
    }

    /// The same chain with a tool-centre-point offset: FK and IK then refer to `base_from_tcp`.
    pub fn with_tcp(mut self, tip_from_tcp: Pose) -> Self {
        self.tip_from_tcp = tip_from_tcp;
        self
    }

    /// The TCP offset (identity unless set with [`SerialChain::with_tcp`]).
    pub fn tcp(&self) -> Pose {
        self.tip_from_tcp
    }

    /// Base link name.
    pub fn base(&self) -> &str {
        &self.base
    }

    /// Tip link name.
    pub fn tip(&self) -> &str {
        &self.tip
    }

    /// Number of chain variables.
    pub fn dof(&self) -> usize {
        self.model_dofs.len()
    }

    /// Names of the chain variables (actuated joints).
    pub fn dof_names(&self) -> &[String] {
        &self.names
    }

    /// Names of the movable joints on the path (mimics included), base first.
    pub fn joint_names(&self) -> Vec<&str> {
        self.joints.iter().map(|j| j.name.as_str()).collect()
    }

    /// Lower position limits of the chain variables.
    pub fn lower(&self) -> &[f64] {
        &self.lower
    }

    /// Upper position limits of the chain variables.
    pub fn upper(&self) -> &[f64] {
        &self.upper
    }

    /// Velocity limits of the chain variables.
    pub fn velocity_limits(&self) -> &[f64] {
        &self.velocity
    }

    /// The model DoF index of each chain variable.
    pub fn model_dofs(&self) -> &[usize] {
        &self.model_dofs
    }

    /// The chain variables taken from a full model joint vector.
    pub fn from_model_positions(&self, q_model: &[f64]) -> Vec<f64> {
        self.model_dofs
            .iter()
            .map(|&d| q_model.get(d).copied().unwrap_or(0.0))
            .collect()
    }

    /// Writes chain variables into a full model joint vector.
    pub fn write_model_positions(&self, q_chain: &[f64], q_model: &mut [f64]) {
        for (&d, &v) in self.model_dofs.iter().zip(q_chain) {
            if let Some(slot) = q_model.get_mut(d) {
                *slot = v;
            }
        }
    }

    fn check(&self, q: &[f64]) -> Result<(), RobotError> {
        if q.len() != self.dof() {
            return Err(RobotError::WrongDof {
                expected: self.dof(),
                got: q.len(),
                names: self.names.join(", "),
            });
        }
        if let Some((i, &value)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(RobotError::NotFinite {
                joint: self.names[i].clone(),
                value,
            });
        }
        Ok(())
    }

    fn joint_motion(joint: &ChainJoint, q: &[f64]) -> Pose {
        let (var, multiplier, offset) = joint.source;
        let value = multiplier * q[var] + offset;
        match joint.kind {
            JointKind::Prismatic => {
                let t = joint.axis * value;
                Pose::from_translation(t.x, t.y, t.z)
            }
            _ => Pose::from_rotation(UnitQuaternion::from_scaled_axis(joint.axis * value)),
        }
    }

    /// `base_from_tcp` (or `base_from_tip` without a TCP offset) at chain variables `q`.
    pub fn forward_kinematics(&self, q: &[f64]) -> Result<Pose, RobotError> {
        self.check(q)?;
        Ok(self.fk_unchecked(q))
    }

    pub(crate) fn fk_unchecked(&self, q: &[f64]) -> Pose {
        let mut pose = Pose::identity();
        for joint in &self.joints {
            pose = pose * joint.prev_from_joint * Self::joint_motion(joint, q);
        }
        pose * self.last_from_tip * self.tip_from_tcp
    }

    /// The 6×n geometric Jacobian of the TCP in the base frame: rows 0–2 linear velocity,
    /// rows 3–5 angular velocity, one column per chain variable (mimic joints add their
    /// multiplier times their column to their master's).
    pub fn jacobian(&self, q: &[f64]) -> Result<DMatrix<f64>, RobotError> {
        self.check(q)?;
        Ok(self.jacobian_unchecked(q).1)
    }

    /// FK and Jacobian together (one pass).
    pub(crate) fn jacobian_unchecked(&self, q: &[f64]) -> (Pose, DMatrix<f64>) {
        let mut frames = Vec::with_capacity(self.joints.len());
        let mut pose = Pose::identity();
        for joint in &self.joints {
            let base_from_joint = pose * joint.prev_from_joint;
            frames.push((
                base_from_joint.transform_vector(&joint.axis),
                base_from_joint.translation(),
            ));
            pose = base_from_joint * Self::joint_motion(joint, q);
        }
        let tcp = pose * self.last_from_tip * self.tip_from_tcp;
        let p_tcp = tcp.translation();
        let mut jac = DMatrix::zeros(6, self.dof());
        for (joint, (axis, origin)) in self.joints.iter().zip(frames) {
            let (var, multiplier, _) = joint.source;
            let (linear, angular) = match joint.kind {
                JointKind::Prismatic => (axis, Vector3::zeros()),
                _ => (axis.cross(&(p_tcp - origin)), axis),
            };
            for r in 0..3 {
                jac[(r, var)] += multiplier * linear[r];
                jac[(r + 3, var)] += multiplier * angular[r];
            }
        }
        (tcp, jac)
    }

    /// True when every chain variable is within its limits (with `tolerance`).
    pub fn within_limits(&self, q: &[f64], tolerance: f64) -> bool {
        q.iter()
            .zip(self.lower.iter().zip(&self.upper))
            .all(|(v, (lo, hi))| *v >= lo - tolerance && *v <= hi + tolerance)
    }
}
