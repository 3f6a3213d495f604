//! The kinematic tree: links, joints, mimic relations and forward kinematics over the whole tree.

use std::collections::HashMap;
use std::path::PathBuf;

use nalgebra::{Matrix3, Point3, Unit, UnitQuaternion, Vector3};
use serde::Serialize;

use super::{JointPositions, RobotError};
use crate::pose::Pose;

/// Index of a link in [`RobotModel::links`].
pub type LinkId = usize;
/// Index of a joint in [`RobotModel::joints`].
pub type JointId = usize;

/// The kind of a joint, as in URDF.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// Rigid connection.
    Fixed,
    /// Rotation about the axis within limits.
    Revolute,
    /// Rotation about the axis without limits.
    Continuous,
    /// Translation along the axis within limits.
    Prismatic,
}

impl JointKind {
    /// True for joints that move (everything but fixed).
    pub fn is_movable(self) -> bool {
        self != JointKind::Fixed
    }
}

/// Position, velocity and effort limits of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointLimits {
    /// Lowest position (rad or m); `-inf` for continuous joints.
    pub lower: f64,
    /// Highest position (rad or m); `+inf` for continuous joints.
    pub upper: f64,
    /// Largest speed (rad/s or m/s); `inf` when the URDF gives none.
    pub velocity: f64,
    /// Largest effort (N·m or N); `inf` when the URDF gives none.
    pub effort: f64,
}

impl JointLimits {
    /// True when `value` lies within `[lower, upper]` (with `tolerance`).
    pub fn contains(&self, value: f64, tolerance: f64) -> bool {
        value >= self.lower - tolerance && value <= self.upper + tolerance
    }
}

/// A joint that follows another: `q = multiplier · q_master + offset`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Mimic {
    /// The joint followed (which may itself be a mimic; chains are resolved at load).
    pub joint: JointId,
    /// Gain.
    pub multiplier: f64,
    /// Offset (rad or m).
    pub offset: f64,
}

/// A joint of the tree.
#[derive(Debug, Clone, Serialize)]
pub struct Joint {
    /// Name from the URDF.
    pub name: String,
    /// Kind of motion.
    pub kind: JointKind,
    /// Parent link.
    pub parent: LinkId,
    /// Child link.
    pub child: LinkId,
    /// The joint frame in the parent link frame (URDF `<origin>`).
    pub parent_from_joint: Pose,
    /// Motion axis in the joint frame (unit).
    pub axis: Unit<Vector3<f64>>,
    /// Limits (continuous joints: infinite position limits).
    pub limits: JointLimits,
    /// Mimic relation, when this joint follows another.
    pub mimic: Option<Mimic>,
}

impl Joint {
    /// The child link frame in the parent link frame at joint value `q`.
    pub fn parent_from_child(&self, q: f64) -> Pose {
        match self.kind {
            JointKind::Fixed => self.parent_from_joint,
            JointKind::Revolute | JointKind::Continuous => {
                self.parent_from_joint * Pose::from_rotation(UnitQuaternion::from_axis_angle(&self.axis, q))
            }
            JointKind::Prismatic => {
                let t = self.axis.into_inner() * q;
                self.parent_from_joint * Pose::from_translation(t.x, t.y, t.z)
            }
        }
    }
}

/// Geometry of a visual or collision element.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum Geometry {
    /// A box with full side lengths (m).
    Box {
        /// Side lengths along x, y, z.
        size: [f64; 3],
    },
    /// A cylinder along z, centred on the origin.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Length along z (m).
        length: f64,
    },
    /// A capsule along z, centred on the origin; `length` excludes the caps.
    Capsule {
        /// Radius (m).
        radius: f64,
        /// Length of the cylindrical part (m).
        length: f64,
    },
    /// A sphere at the origin.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
    /// A mesh file.
    Mesh {
        /// The URI as written in the URDF.
        uri: String,
        /// The file it resolved to.
        path: PathBuf,
        /// Scale per axis.
        scale: [f64; 3],
    },
}

impl Geometry {
    /// Segments around round shapes in [`Geometry::mesh`].
    pub const SEGMENTS: u32 = 32;

    /// The surface as a triangle mesh: the engine's generators for primitives (with
    /// [`Geometry::SEGMENTS`] around), or the mesh file loaded and scaled.
    pub fn mesh(&self) -> Result<crate::mesh::TriMesh, crate::mesh::MeshError> {
        use crate::mesh::{LengthUnit, load_mesh, primitives};
        let segments = Self::SEGMENTS;
        Ok(match self {
            Geometry::Box { size } => primitives::box_mesh(*size)?,
            Geometry::Cylinder { radius, length } => primitives::cylinder(*radius, *length, segments)?,
            Geometry::Capsule { radius, length } => primitives::capsule(*radius, *length, segments, segments / 4)?,
            Geometry::Sphere { radius } => primitives::uv_sphere(*radius, segments, segments / 2)?,
            Geometry::Mesh { path, scale, .. } => load_mesh(path, LengthUnit::Metre)?.scaled(*scale),
        })
    }
}

/// A visual or collision element of a link.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Shape {
    /// Element frame in the link frame.
    pub link_from_shape: Pose,
    /// What it is.
    pub geometry: Geometry,
    /// RGBA colour (visuals only, when the URDF gives one).
    pub rgba: Option<[f64; 4]>,
}

/// Mass properties of a link.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Inertial {
    /// Mass (kg).
    pub mass: f64,
    /// Centre-of-mass frame in the link frame.
    pub link_from_com: Pose,
    /// Inertia tensor about the centre of mass, in the COM frame (kg·m²).
    pub inertia: Matrix3<f64>,
}

/// A link of the tree.
#[derive(Debug, Clone, Serialize)]
pub struct Link {
    /// Name from the URDF.
    pub name: String,
    /// Visual elements.
    pub visuals: Vec<Shape>,
    /// Collision elements.
    pub collisions: Vec<Shape>,
    /// Mass properties (absent for massless frames).
    pub inertial: Option<Inertial>,
    /// The joint connecting this link to its parent (`None` for the root).
    pub parent_joint: Option<JointId>,
    /// Joints to the children.
    pub child_joints: Vec<JointId>,
}

/// Poses of every link in the model's root frame, indexed by [`LinkId`].
#[derive(Debug, Clone, PartialEq)]
pub struct LinkPoses(pub Vec<Pose>);

impl LinkPoses {
    /// `root_from_link` of one link.
    pub fn get(&self, link: LinkId) -> Option<&Pose> {
        self.0.get(link)
    }
}

/// A robot as a kinematic tree, built from a URDF.
#[derive(Debug, Clone, Serialize)]
pub struct RobotModel {
    /// Robot name from the URDF.
    pub name: String,
    /// Where it was loaded from (`None` when built from a string).
    pub source: Option<PathBuf>,
    /// All links; `links[root]` is the root.
    pub links: Vec<Link>,
    /// All joints.
    pub joints: Vec<Joint>,
    /// The root link.
    pub root: LinkId,
    /// Actuated degrees of freedom: the movable, non-mimic joints, in URDF order.
    pub dofs: Vec<JointId>,
    /// Joints in topological order (every joint after its parent link's joint).
    pub(crate) topo_order: Vec<JointId>,
    /// For each joint: `Some((dof index, multiplier, offset))` when it moves with a DoF.
    pub(crate) joint_source: Vec<Option<(usize, f64, f64)>>,
    #[serde(skip)]
    pub(crate) link_by_name: HashMap<String, LinkId>,
    #[serde(skip)]
    pub(crate) joint_by_name: HashMap<String, JointId>,
}

impl RobotModel {
    /// Number of actuated degrees of freedom.
    pub fn dof(&self) -> usize {
        self.dofs.len()
    }

    /// Names of the actuated joints, in [`JointPositions`] order.
    pub fn dof_names(&self) -> Vec<&str> {
        self.dofs.iter().map(|&j| self.joints[j].name.as_str()).collect()
    }

    /// The id of a link by name.
    pub fn link_id(&self, name: &str) -> Result<LinkId, RobotError> {
        self.link_by_name
            .get(name)
            .copied()
            .ok_or_else(|| RobotError::UnknownLink {
                robot: self.name.clone(),
                name: name.to_owned(),
            })
    }

    /// The id of a joint by name.
    pub fn joint_id(&self, name: &str) -> Result<JointId, RobotError> {
        self.joint_by_name
            .get(name)
            .copied()
            .ok_or_else(|| RobotError::UnknownJoint {
                robot: self.name.clone(),
                name: name.to_owned(),
            })
    }

    /// Index in [`JointPositions`] of an actuated joint by name.
    pub fn dof_index(&self, joint_name: &str) -> Result<usize, RobotError> {
        let id = self.joint_id(joint_name)?;
        self.dofs
            .iter()
            .position(|&j| j == id)
            .ok_or_else(|| RobotError::UnknownJoint {
                robot: self.name.clone(),
                name: format!("{joint_name} (exists but is not actuated)"),
            })
    }

    /// Positions for every DoF from a joint state that may carry the arm only: the first `dof()`
    /// of `positions`, and when exactly one is missing, `finger` for the gripper's driven joint
    /// ([`super::gripper::DRIVEN_JOINT`], or the last DoF in a model without it).
    pub fn complete_configuration(&self, positions: &[f64], finger: f64) -> Vec<f64> {
        let mut q: Vec<f64> = positions.iter().copied().take(self.dof()).collect();
        if q.len() + 1 == self.dof() {
            let at = self.dof_index(super::gripper::DRIVEN_JOINT).unwrap_or(q.len());
            q.insert(at.min(q.len()), finger);
        }
        q
    }

    /// Limits of the actuated joints, in [`JointPositions`] order.
    pub fn dof_limits(&self) -> Vec<JointLimits> {
        self.dofs.iter().map(|&j| self.joints[j].limits).collect()
    }

    /// A zero vector of the right length, clamped into the limits.
    pub fn neutral_positions(&self) -> JointPositions {
        self.dof_limits()
            .iter()
            .map(|l| 0.0_f64.clamp(l.lower, l.upper))
            .collect()
    }

    /// The value of every joint (mimics resolved; fixed joints 0) for actuated values `q`.
    pub fn joint_values(&self, q: &[f64]) -> Result<Vec<f64>, RobotError> {
        self.check_dof(q)?;
        Ok(self
            .joint_source
            .iter()
            .map(|src| match src {
                Some((dof, multiplier, offset)) => multiplier * q[*dof] + offset,
                None => 0.0,
            })
            .collect())
    }

    /// Checks length and finiteness of a joint vector.
    pub fn check_dof(&self, q: &[f64]) -> Result<(), RobotError> {
        if q.len() != self.dof() {
            return Err(RobotError::WrongDof {
                expected: self.dof(),
                got: q.len(),
                names: self.dof_names().join(", "),
            });
        }
        for (&value, name) in q.iter().zip(self.dof_names()) {
            if !value.is_finite() {
                return Err(RobotError::NotFinite {
                    joint: name.to_owned(),
                    value,
                });
            }
        }
        Ok(())
    }

    /// Checks that every joint, mimics included, is within its position limits.
    pub fn check_limits(&self, q: &[f64]) -> Result<(), RobotError> {
        let values = self.joint_values(q)?;
        for (joint, value) in self.joints.iter().zip(values) {
            if joint.kind.is_movable() && !joint.limits.contains(value, 1e-9) {
                return Err(RobotError::OutOfLimits {
                    joint: joint.name.clone(),
                    value,
                    lower: joint.limits.lower,
                    upper: joint.limits.upper,
                });
            }
        }
        Ok(())
    }

    /// Checks that moving from `from` to `to` in `dt` seconds keeps every actuated joint within
    /// its velocity limit.
    pub fn check_speed(&self, from: &[f64], to: &[f64], dt: f64) -> Result<(), RobotError> {
        self.check_dof(from)?;
        self.check_dof(to)?;
        for (i, &j) in self.dofs.iter().enumerate() {
            let speed = (to[i] - from[i]).abs() / dt;
            let limit = self.joints[j].limits.velocity;
            if speed > limit * (1.0 + 1e-9) {
                return Err(RobotError::TooFast {
                    joint: self.joints[j].name.clone(),
                    speed,
                    limit,
                });
            }
        }
        Ok(())
    }

    /// Forward kinematics of the whole tree: `root_from_link` for every link.
    pub fn forward_kinematics(&self, q: &[f64]) -> Result<LinkPoses, RobotError> {
        let values = self.joint_values(q)?;
        let mut poses = vec![Pose::identity(); self.links.len()];
        for &j in &self.topo_order {
            let joint = &self.joints[j];
            poses[joint.child] = poses[joint.parent] * joint.parent_from_child(values[j]);
        }
        Ok(LinkPoses(poses))
    }

    /// `root_from_link` of one link (walks the tree; use [`super::SerialChain`] in hot loops).
    pub fn link_pose(&self, q: &[f64], link: &str) -> Result<Pose, RobotError> {
        let id = self.link_id(link)?;
        let poses = self.forward_kinematics(q)?;
        Ok(poses.0[id])
    }

    /// Links from the root to `link`, root first.
    pub fn path_to_root(&self, link: LinkId) -> Vec<LinkId> {
        let mut path = vec![link];
        let mut current = link;
        while let Some(j) = self.links[current].parent_joint {
            current = self.joints[j].parent;
            path.push(current);
        }
        path.reverse();
        path
    }

    /// Total mass of all links with inertial data (kg).
    pub fn total_mass(&self) -> f64 {
        self.links
            .iter()
            .filter_map(|l| l.inertial.as_ref())
            .map(|i| i.mass)
            .sum()
    }

    /// Centre of mass of the whole robot in the root frame at `q`.
    pub fn center_of_mass(&self, q: &[f64]) -> Result<Point3<f64>, RobotError> {
        let poses = self.forward_kinematics(q)?;
        let mut sum = Vector3::zeros();
        let mut mass = 0.0;
        for (link, pose) in self.links.iter().zip(&poses.0) {
            if let Some(inertial) = &link.inertial {
                sum += (pose * &inertial.link_from_com).translation() * inertial.mass;
                mass += inertial.mass;
            }
        }
        Ok(Point3::from(if mass > 0.0 { sum / mass } else { sum }))
    }
}
