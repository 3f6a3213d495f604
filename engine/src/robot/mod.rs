//! Robot models: any URDF as a kinematic tree, forward kinematics, Jacobians, inverse kinematics.
//!
//! - [`RobotModel`] is built from a URDF ([`RobotModel::from_urdf_file`]) and knows nothing about
//!   particular robots: fixed, revolute, continuous, prismatic and mimic joints.
//! - [`SerialChain`] is the path between two links, with FK and the geometric Jacobian, which
//!   the general [`ik::DlsSolver`] works on.
//! - [`ur`] holds the UR family's DH parameters and the closed-form IK (all 8 branches);
//!   [`ur10e`] generates the project's UR10e + Robotiq 2F-140 description; [`gripper`] models
//!   the 2F-140's linkage.
//!
//! Joint vectors ([`JointPositions`]) list the *actuated* degrees of freedom of a model in
//! [`RobotModel::dofs`] order (mimic and fixed joints are derived, not part of the vector).

mod chain;
pub mod gripper;
pub mod ik;
mod model;
pub mod ur;
pub mod ur10e;
mod urdf;
mod urdf_writer;

pub use chain::SerialChain;
pub use model::{
    Geometry, Inertial, Joint, JointId, JointKind, JointLimits, Link, LinkId, LinkPoses, Mimic, RobotModel, Shape,
};
pub use urdf::resolve_uri;

use std::path::PathBuf;

/// Joint positions of the actuated degrees of freedom (rad for revolute, m for prismatic).
pub type JointPositions = Vec<f64>;

/// Errors from loading or using a robot model.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// The URDF file could not be read.
    #[error("cannot read URDF {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The URDF is not valid XML / URDF.
    #[error("cannot parse URDF {path}: {message}")]
    Parse {
        /// The file (or `<string>`).
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// The URDF's structure is wrong (unknown links, cycles, several roots, ...).
    #[error("invalid URDF {path}: {message}")]
    Invalid {
        /// The file (or `<string>`).
        path: PathBuf,
        /// What is wrong, naming the joint or link.
        message: String,
    },
    /// A mesh the URDF references does not exist.
    #[error(
        "URDF {urdf}: link '{link}' references mesh '{uri}', which resolves to {resolved}, a file that does not exist"
    )]
    MissingMesh {
        /// The URDF file.
        urdf: PathBuf,
        /// The link whose geometry references it.
        link: String,
        /// The URI as written in the URDF.
        uri: String,
        /// Where it was looked for.
        resolved: PathBuf,
    },
    /// A link name is not part of the model.
    #[error("robot '{robot}' has no link named '{name}'")]
    UnknownLink {
        /// The model's name.
        robot: String,
        /// The name asked for.
        name: String,
    },
    /// A joint name is not part of the model.
    #[error("robot '{robot}' has no joint named '{name}'")]
    UnknownJoint {
        /// The model's name.
        robot: String,
        /// The name asked for.
        name: String,
    },
    /// A joint vector has the wrong length.
    #[error("expected {expected} joint values ({names}), got {got}")]
    WrongDof {
        /// Number of degrees of freedom expected.
        expected: usize,
        /// Number given.
        got: usize,
        /// Names of the expected joints.
        names: String,
    },
    /// A joint value is NaN or infinite.
    #[error("joint '{joint}' value {value} is not finite")]
    NotFinite {
        /// The joint.
        joint: String,
        /// The value.
        value: f64,
    },
    /// A joint value is outside its limits.
    #[error("joint '{joint}' = {value:.6} is outside its limits [{lower:.6}, {upper:.6}]")]
    OutOfLimits {
        /// The joint.
        joint: String,
        /// The value.
        value: f64,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
    /// A joint would move faster than its velocity limit.
    #[error("joint '{joint}' would move at {speed:.4}/s, above its limit {limit:.4}/s")]
    TooFast {
        /// The joint.
        joint: String,
        /// Required speed (rad/s or m/s).
        speed: f64,
        /// The limit.
        limit: f64,
    },
    /// The tip link is not below the base link in the tree.
    #[error("link '{tip}' is not a descendant of '{base}' in robot '{robot}'")]
    NotAChain {
        /// The model's name.
        robot: String,
        /// Requested chain base.
        base: String,
        /// Requested chain tip.
        tip: String,
    },
}
