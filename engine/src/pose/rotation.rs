//! Rotation representations: quaternion `[w x y z]`, axis-angle, Euler (Z-Y'-X'' / URDF rpy), 6D.

use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::{Pose, PoseError};

/// Euler angles, intrinsic Z-Y'-X'' (yaw about z, then pitch about the new y, then roll about the
/// newest x), i.e. `R = Rz(yaw) · Ry(pitch) · Rx(roll)`. This equals URDF's fixed-axis `rpy`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Euler {
    /// Rotation about x (rad), applied first in the fixed frame.
    pub roll: f64,
    /// Rotation about y (rad).
    pub pitch: f64,
    /// Rotation about z (rad), applied last in the fixed frame.
    pub yaw: f64,
}

impl Euler {
    /// The rotation these angles describe.
    pub fn to_rotation(self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(self.roll, self.pitch, self.yaw)
    }

    /// Angles of a rotation, pitch in `[−90°, 90°]`, that always reproduce it, also at and near
    /// gimbal lock (pitch = ±90°), where only `roll ∓ yaw` is determined and the split between
    /// the two is arbitrary.
    ///
    /// Uses Mike Day's stable extraction ("Extracting Euler Angles from a Rotation Matrix",
    /// Insomniac Games, 2012): yaw from the first column, then roll and pitch from
    /// `Rz(yaw)ᵀ · R = Ry(pitch) · Rx(roll)`. nalgebra's `euler_angles` takes roll and yaw from
    /// entries that are pure rounding noise at lock, and lost the rotation by degrees there.
    pub fn from_rotation(rotation: &UnitQuaternion<f64>) -> Self {
        let m = rotation.to_rotation_matrix();
        let r = m.matrix();
        let yaw = r[(1, 0)].atan2(r[(0, 0)]);
        let (sy, cy) = yaw.sin_cos();
        let pitch = (-r[(2, 0)]).atan2(cy * r[(0, 0)] + sy * r[(1, 0)]);
        let roll = (sy * r[(0, 2)] - cy * r[(1, 2)]).atan2(cy * r[(1, 1)] - sy * r[(0, 1)]);
        Self { roll, pitch, yaw }
    }
}

/// The 6D representation: the first two columns of the rotation matrix,
/// `[r00 r10 r20 r01 r11 r21]` (Zhou et al. 2019; RDT's action space).
pub fn rotation_to_6d(rotation: &UnitQuaternion<f64>) -> [f64; 6] {
    let m = rotation.to_rotation_matrix();
    let m = m.matrix();
    [m[(0, 0)], m[(1, 0)], m[(2, 0)], m[(0, 1)], m[(1, 1)], m[(2, 1)]]
}

/// Decodes the 6D representation by Gram–Schmidt: `b1 = a1/|a1|`, `b2 = (a2 − (b1·a2) b1)/|…|`,
/// `b3 = b1 × b2`. Errors on non-finite input or (near-)parallel columns.
pub fn rotation_from_6d(values: &[f64; 6]) -> Result<UnitQuaternion<f64>, PoseError> {
    if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(PoseError::NotFinite { index, value });
    }
    let a1 = Vector3::new(values[0], values[1], values[2]);
    let a2 = Vector3::new(values[3], values[4], values[5]);
    let n1 = a1.norm();
    let degenerate = |distance: f64| PoseError::NotRigid {
        reason: "6D rotation columns are zero or parallel".into(),
        distance,
        tolerance: 1e-9,
    };
    if n1 < 1e-9 {
        return Err(degenerate(n1));
    }
    let b1 = a1 / n1;
    let a2_perp = a2 - b1 * b1.dot(&a2);
    let n2 = a2_perp.norm();
    if n2 < 1e-9 * a2.norm().max(1.0) {
        return Err(degenerate(n2));
    }
    let b2 = a2_perp / n2;
    let b3 = b1.cross(&b2);
    let m = Matrix3::from_columns(&[b1, b2, b3]);
    Ok(UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
        m,
    )))
}

impl Pose {
    /// Quaternion `[w, x, y, z]` of the rotation, with `w ≥ 0`.
    pub fn quaternion_wxyz(&self) -> [f64; 4] {
        let q = self.0.rotation.quaternion();
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        [s * q.w, s * q.i, s * q.j, s * q.k]
    }

    /// A pose from a translation (m) and a quaternion `[w, x, y, z]`, normalised; zero or
    /// non-finite quaternions are errors.
    pub fn from_translation_quaternion(translation: [f64; 3], wxyz: [f64; 4]) -> Result<Self, PoseError> {
        let all: Vec<f64> = translation.iter().chain(wxyz.iter()).copied().collect();
        if let Some((index, &value)) = all.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(PoseError::NotFinite { index, value });
        }
        let q = nalgebra::Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
        let norm = q.norm();
        if norm < 1e-9 {
            return Err(PoseError::NotRigid {
                reason: "quaternion has zero length".into(),
                distance: norm,
                tolerance: 1e-9,
            });
        }
        Ok(Self::from_parts(
            Vector3::from(translation),
            UnitQuaternion::from_quaternion(q),
        ))
    }

    /// Rotation as an axis-angle (rotation) vector: unit axis times angle in `[0, π]` (rad).
    pub fn axis_angle(&self) -> Vector3<f64> {
        self.0.rotation.scaled_axis()
    }

    /// A pose from a translation (m) and a rotation vector (axis × angle, rad).
    pub fn from_translation_axis_angle(translation: Vector3<f64>, rotation_vector: Vector3<f64>) -> Self {
        Self::from_parts(translation, UnitQuaternion::from_scaled_axis(rotation_vector))
    }

    /// A rotation of `angle` rad about `axis` (any non-zero length).
    pub fn from_axis_angle(axis: &Vector3<f64>, angle: f64) -> Self {
        Self::from_rotation(UnitQuaternion::from_axis_angle(&Unit::new_normalize(*axis), angle))
    }

    /// Euler angles of the rotation (see [`Euler`]).
    pub fn euler(&self) -> Euler {
        Euler::from_rotation(&self.0.rotation)
    }

    /// Translation followed by the 6D rotation: 9 numbers, RDT's end-effector pose layout.
    pub fn to_9d(&self) -> [f64; 9] {
        let t = self.translation();
        let r = rotation_to_6d(&self.0.rotation);
        [t.x, t.y, t.z, r[0], r[1], r[2], r[3], r[4], r[5]]
    }

    /// Inverse of [`Pose::to_9d`].
    pub fn from_9d(values: &[f64; 9]) -> Result<Self, PoseError> {
        let r = [values[3], values[4], values[5], values[6], values[7], values[8]];
        let rotation = rotation_from_6d(&r).map_err(|e| match e {
            PoseError::NotFinite { index, value } => PoseError::NotFinite {
                index: index + 3,
                value,
            },
            other => other,
        })?;
        if let Some((index, &value)) = values[..3].iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(PoseError::NotFinite { index, value });
        }
        Ok(Self::from_parts(
            Vector3::new(values[0], values[1], values[2]),
            rotation,
        ))
    }
}
