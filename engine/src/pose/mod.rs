//! Rigid-body poses in SE(3) and the paper's `vec(P)` representation.
//!
//! # Conventions (the one place that defines them)
//! - A [`Pose`] maps points from a child frame into a parent frame. Name variables for what they
//!   map: `world_from_tool` takes a point expressed in the tool frame to the world frame, so
//!   compositions read right to left: `world_from_tip = world_from_tool * tool_from_tip`.
//! - Units are SI: metres and radians.
//! - `vec(P)` is the row-major flattening of the 4×4 homogeneous matrix into 16 numbers:
//!   `[r00 r01 r02 tx  r10 r11 r12 ty  r20 r21 r22 tz  0 0 0 1]`. This is what the P2P-T world
//!   model consumes and predicts, and how every JSON output of the CLI writes a pose.
//! - Quaternions are `[w, x, y, z]` (scalar first) in every serialized form.
//! - Euler angles are intrinsic `Z-Y'-X''` (yaw, pitch, roll): `R = Rz(yaw) · Ry(pitch) · Rx(roll)`,
//!   the same as URDF's fixed-axis `rpy` (`R = Rz(y) · Ry(p) · Rx(r)`).
//! - The 6D rotation representation (Zhou et al. 2019, as used by RDT) is the first two *columns*
//!   of the rotation matrix, `[r00 r10 r20 r01 r11 r21]`, decoded by Gram–Schmidt.

mod rotation;

pub use rotation::{Euler, rotation_from_6d, rotation_to_6d};

use nalgebra::{Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Errors from building or decoding a pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    /// The input had the wrong number of values.
    #[error("a pose vector needs {expected} numbers, got {got}")]
    WrongLength {
        /// How many numbers were expected.
        expected: usize,
        /// How many were given.
        got: usize,
    },
    /// A value was NaN or infinite.
    #[error("pose value {index} is not finite ({value})")]
    NotFinite {
        /// Index of the offending value in the input.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The bottom row of the homogeneous matrix was not `[0 0 0 1]`.
    #[error("the bottom row of the 4x4 matrix must be [0 0 0 1], got {row:?}")]
    BadBottomRow {
        /// The bottom row found.
        row: [f64; 4],
    },
    /// The 3×3 block is too far from a rotation to be projected meaningfully.
    #[error(
        "the 3x3 block is not a rotation: {reason} (Frobenius distance to SO(3) {distance:.3e}, tolerance {tolerance:.1e})"
    )]
    NotRigid {
        /// Why it was refused.
        reason: String,
        /// Frobenius distance from the block to the nearest rotation.
        distance: f64,
        /// Largest distance accepted.
        tolerance: f64,
    },
}

/// A rigid transform in SE(3): rotation then translation, `p_parent = R · p_child + t`.
///
/// Serialized (JSON, TOML, …) as `vec(P)`, the 16 numbers of the row-major 4×4 matrix;
/// deserializing checks that they describe a rigid transform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose(pub Isometry3<f64>);

impl Serialize for Pose {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        self.to_vec16().serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for Pose {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let values = Vec::<f64>::deserialize(deserializer)?;
        Pose::from_vec16(&values).map_err(serde::de::Error::custom)
    }
}

/// Result of decoding a 16-vector that may not be exactly rigid (e.g. a network's prediction).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoded {
    /// The nearest rigid pose (rotation projected onto SO(3) by SVD).
    pub pose: Pose,
    /// Frobenius norm `‖M − R‖` between the given 3×3 block `M` and the projected rotation `R`.
    pub rotation_residual: f64,
    /// Largest absolute deviation of the bottom row from `[0 0 0 1]`.
    pub bottom_row_residual: f64,
}

/// How strictly [`Pose::from_vec16_projected`] treats non-rigid input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodeTolerance {
    /// Largest accepted Frobenius distance of the 3×3 block to SO(3).
    pub max_rotation_residual: f64,
    /// Largest accepted deviation of the bottom row from `[0 0 0 1]`.
    pub max_bottom_row_residual: f64,
}

impl DecodeTolerance {
    /// Tolerance for values that must already be rigid up to rounding (files, user input).
    pub const STRICT: Self = Self {
        max_rotation_residual: 1e-6,
        max_bottom_row_residual: 1e-9,
    };
    /// Tolerance for network predictions: anything whose 3×3 block is a proper, non-degenerate
    /// linear map is projected; the residual is reported to the caller.
    pub const PREDICTION: Self = Self {
        max_rotation_residual: f64::INFINITY,
        max_bottom_row_residual: f64::INFINITY,
    };
}

impl Default for Pose {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose {
    /// The identity transform.
    pub fn identity() -> Self {
        Self(Isometry3::identity())
    }

    /// A pose from a translation (m) and a rotation.
    pub fn from_parts(translation: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Self {
        Self(Isometry3::from_parts(Translation3::from(translation), rotation))
    }

    /// A pure translation (m).
    pub fn from_translation(x: f64, y: f64, z: f64) -> Self {
        Self(Isometry3::translation(x, y, z))
    }

    /// A pure rotation.
    pub fn from_rotation(rotation: UnitQuaternion<f64>) -> Self {
        Self(Isometry3::from_parts(Translation3::identity(), rotation))
    }

    /// A pose from a translation and a rotation matrix, which must be orthonormal with det +1.
    pub fn from_rotation_matrix(translation: Vector3<f64>, rotation: &Matrix3<f64>) -> Self {
        let r = Rotation3::from_matrix_unchecked(*rotation);
        Self::from_parts(translation, UnitQuaternion::from_rotation_matrix(&r))
    }

    /// A pose from a URDF-style origin: `xyz` (m) and fixed-axis `rpy` (rad).
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        Self::from_parts(
            Vector3::from(xyz),
            UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
        )
    }

    /// The translation part (m).
    pub fn translation(&self) -> Vector3<f64> {
        self.0.translation.vector
    }

    /// The rotation part.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        self.0.rotation
    }

    /// The 3×3 rotation matrix.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        *self.0.rotation.to_rotation_matrix().matrix()
    }

    /// The 4×4 homogeneous matrix.
    pub fn matrix(&self) -> Matrix4<f64> {
        self.0.to_homogeneous()
    }

    /// The inverse transform: `child_from_parent` for a `parent_from_child`.
    pub fn inverse(&self) -> Self {
        Self(self.0.inverse())
    }

    /// Maps a point from the child frame into the parent frame.
    pub fn transform_point(&self, point: &Point3<f64>) -> Point3<f64> {
        self.0.transform_point(point)
    }

    /// Rotates a direction from the child frame into the parent frame.
    pub fn transform_vector(&self, vector: &Vector3<f64>) -> Vector3<f64> {
        self.0.transform_vector(vector)
    }

    /// `vec(P)`: the row-major flattening of the 4×4 homogeneous matrix (see the module docs).
    pub fn to_vec16(&self) -> [f64; 16] {
        let m = self.matrix();
        std::array::from_fn(|i| m[(i / 4, i % 4)])
    }

    /// Decodes a 16-vector that must already be rigid up to rounding ([`DecodeTolerance::STRICT`]).
    ///
    /// ```
    /// use p2pt_engine::pose::Pose;
    /// let world_from_tool = Pose::from_translation(0.4, -0.1, 0.05);
    /// let back = Pose::from_vec16(&world_from_tool.to_vec16()).unwrap();
    /// assert!((back.translation() - world_from_tool.translation()).norm() < 1e-12);
    /// assert!(Pose::from_vec16(&[f64::NAN; 16]).is_err());
    /// ```
    pub fn from_vec16(values: &[f64]) -> Result<Self, PoseError> {
        Ok(Self::from_vec16_projected(values, DecodeTolerance::STRICT)?.pose)
    }

    /// Decodes a possibly non-rigid 16-vector: the rotation block is projected onto SO(3) by SVD
    /// and the distance is reported. Non-finite values, a reflection, a rank-deficient block or a
    /// residual above the tolerance are errors, never silently fixed.
    pub fn from_vec16_projected(values: &[f64], tolerance: DecodeTolerance) -> Result<Decoded, PoseError> {
        if values.len() != 16 {
            return Err(PoseError::WrongLength {
                expected: 16,
                got: values.len(),
            });
        }
        if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(PoseError::NotFinite { index, value });
        }
        let row = [values[12], values[13], values[14], values[15]];
        let bottom_row_residual = row[0]
            .abs()
            .max(row[1].abs())
            .max(row[2].abs())
            .max((row[3] - 1.0).abs());
        if bottom_row_residual > tolerance.max_bottom_row_residual {
            return Err(PoseError::BadBottomRow { row });
        }
        let block = Matrix3::new(
            values[0], values[1], values[2], values[4], values[5], values[6], values[8], values[9], values[10],
        );
        let (rotation, rotation_residual) = project_to_so3(&block, tolerance.max_rotation_residual)?;
        let translation = Vector3::new(values[3], values[7], values[11]);
        Ok(Decoded {
            pose: Self::from_parts(translation, rotation),
            rotation_residual,
            bottom_row_residual,
        })
    }

    /// Rotation angle of `self⁻¹ · other` in degrees (geodesic distance on SO(3)).
    pub fn rotation_distance_deg(&self, other: &Pose) -> f64 {
        self.0.rotation.angle_to(&other.0.rotation).to_degrees()
    }

    /// Euclidean distance between the two translations (m).
    pub fn translation_distance(&self, other: &Pose) -> f64 {
        (self.translation() - other.translation()).norm()
    }

    /// Geodesic interpolation: translation linearly, rotation by slerp; `t = 0` gives `self`,
    /// `t = 1` gives `other`.
    pub fn interpolate(&self, other: &Pose, t: f64) -> Pose {
        let translation = self.translation().lerp(&other.translation(), t);
        let rotation = self
            .0
            .rotation
            .try_slerp(&other.0.rotation, t, 1e-12)
            .unwrap_or_else(|| {
                // nalgebra declines (nearly) identical rotations: step along the relative axis.
                let relative = self.0.rotation.inverse() * other.0.rotation;
                let (axis, angle) = relative.axis_angle().unwrap_or((Vector3::z_axis(), 0.0));
                self.0.rotation * UnitQuaternion::from_axis_angle(&axis, angle * t)
            });
        Pose::from_parts(translation, rotation)
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.to_vec16().iter().all(|v| v.is_finite())
    }
}

impl std::ops::Mul for Pose {
    type Output = Pose;
    fn mul(self, rhs: Pose) -> Pose {
        Pose(self.0 * rhs.0)
    }
}

impl std::ops::Mul<&Pose> for &Pose {
    type Output = Pose;
    fn mul(self, rhs: &Pose) -> Pose {
        Pose(self.0 * rhs.0)
    }
}

impl From<Isometry3<f64>> for Pose {
    fn from(iso: Isometry3<f64>) -> Self {
        Self(iso)
    }
}

/// Projects a 3×3 matrix onto the nearest rotation (Frobenius norm) by SVD: `R = U·diag(1,1,det(UVᵀ))·Vᵀ`.
///
/// Returns the rotation and `‖M − R‖_F`. A matrix with a non-positive determinant (a reflection
/// or a collapsed axis) or a near-zero singular value is rejected: projecting it would invent an
/// orientation the input does not contain.
pub fn project_to_so3(m: &Matrix3<f64>, max_residual: f64) -> Result<(UnitQuaternion<f64>, f64), PoseError> {
    let svd = m.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(PoseError::NotRigid {
            reason: "SVD did not converge".into(),
            distance: f64::NAN,
            tolerance: max_residual,
        });
    };
    let smallest = svd.singular_values.min();
    let largest = svd.singular_values.max();
    let det = m.determinant();
    let mut correction = Matrix3::identity();
    correction[(2, 2)] = (u * v_t).determinant().signum();
    let r = u * correction * v_t;
    let residual = (m - r).norm();
    if largest.is_nan() || largest <= 0.0 || smallest / largest < 1e-3 {
        return Err(PoseError::NotRigid {
            reason: format!("degenerate (singular values {:.3e} .. {:.3e})", smallest, largest),
            distance: residual,
            tolerance: max_residual,
        });
    }
    if det <= 0.0 {
        return Err(PoseError::NotRigid {
            reason: format!("determinant {det:.3e} is not positive (a reflection)"),
            distance: residual,
            tolerance: max_residual,
        });
    }
    if residual > max_residual {
        return Err(PoseError::NotRigid {
            reason: "too far from orthonormal".into(),
            distance: residual,
            tolerance: max_residual,
        });
    }
    let rotation = Rotation3::from_matrix_unchecked(r);
    Ok((UnitQuaternion::from_rotation_matrix(&rotation), residual))
}
