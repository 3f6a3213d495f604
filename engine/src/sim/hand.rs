//! A right hand and forearm holding a handle, for synthetic human demonstrations: a palm, four
//! fingers curled round the handle, a thumb wrapping the other way, a wrist and a forearm, and
//! optionally an upper arm in the sleeve, built from ellipsoids, tubes and cones in adult
//! proportions (palm 86 × 96 mm, middle finger 97 mm, forearm 250 mm, upper arm 300 mm).
//!
//! # Frame
//! The mesh is expressed in the tool's **grasp frame** (`tool_from_grasp`, see [`crate::tool`]):
//! the handle runs along **x** through the origin, the palm lies on the **−z** side (where a
//! gripper's palm would be, the approach direction z pointing from the palm into the handle)
//! and the fingers close across **y**. Unrolled, the fingers leave the palm on the +y side and
//! curl over the far (+z) side of the handle; the thumb sits on the +x side (towards the
//! working end, as when holding a hammer or a knife) and wraps round the −y side. The whole
//! hand can then be turned about the handle axis ([`HandPosture::roll_rad`]) and the forearm
//! bent at the wrist, so that the arm leaves the handle in a natural direction for the motion.
//!
//! The fingers follow an offset of the handle's cross-section, an ellipse of the
//! [`HandGrip`]'s width (along y) and height (along z), so they touch a handle of that size
//! without cutting into it; for flat handles (a spoon's 2 mm) the grip height is that of the
//! closed fist instead.

use std::f64::consts::PI;

use nalgebra::{Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};

use crate::mesh::{MeshError, TriMesh, primitives};
use crate::pose::Pose;

/// Smallest and largest handle the hand can close on (m).
pub const HANDLE_WIDTH_RANGE_M: [f64; 2] = [0.002, 0.09];

/// Angle between the handle axis (+x, towards the working end) and the forearm (wrist to elbow)
/// that the wrist allows (rad): from a little past perpendicular (radial deviation, a hammer
/// held upright) to nearly in line (ulnar deviation, a knife held as an extension of the arm).
pub const FOREARM_ANGLE_RANGE_RAD: [f64; 2] = [100.0 * PI / 180.0, 155.0 * PI / 180.0];

/// Wrist extension (negative) to flexion (positive) the hand allows (rad).
pub const WRIST_FLEXION_RANGE_RAD: [f64; 2] = [-40.0 * PI / 180.0, 30.0 * PI / 180.0];

/// Wrist extension of a relaxed power grip (rad), used when the forearm direction leaves it free.
pub const RELAXED_WRIST_FLEXION_RAD: f64 = -15.0 * PI / 180.0;

/// Skin tones from light to dark (sRGB), the palette [`skin_tone`] interpolates.
pub const SKIN_TONES: [[u8; 3]; 6] = [
    [246, 218, 196],
    [234, 189, 157],
    [214, 164, 124],
    [182, 126, 88],
    [131, 85, 57],
    [88, 57, 40],
];

/// The skin colour at `darkness` in `[0, 1]` along [`SKIN_TONES`] (0 the lightest); values
/// outside are clamped.
pub fn skin_tone(darkness: f64) -> [u8; 3] {
    let last = (SKIN_TONES.len() - 1) as f64;
    let x = if darkness.is_finite() {
        darkness.clamp(0.0, 1.0) * last
    } else {
        0.0
    };
    let i = (x.floor() as usize).min(SKIN_TONES.len() - 2);
    let s = x - i as f64;
    let (a, b) = (SKIN_TONES[i], SKIN_TONES[i + 1]);
    std::array::from_fn(|k| (f64::from(a[k]) * (1.0 - s) + f64::from(b[k]) * s).round() as u8)
}

/// Why a hand cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum HandError {
    /// A grip or posture parameter is out of range.
    #[error("hand: {field} = {value} ({reason})")]
    Invalid {
        /// The parameter (`"width_m"`, `"scale"`, …).
        field: &'static str,
        /// Its value.
        value: f64,
        /// What was expected.
        reason: &'static str,
    },
    /// A part's mesh could not be generated.
    #[error("hand: {part}: {source}")]
    Mesh {
        /// The part (`"index finger"`, `"forearm"`, …).
        part: &'static str,
        /// What the mesh generator said.
        source: MeshError,
    },
}

/// The handle cross-section the hand closes on, in the grasp frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandGrip {
    /// Handle thickness along the grasp y axis, across the fingers (m): the tool's
    /// [`grasp_width_m`](crate::tool::Tool::grasp_width_m).
    pub width_m: f64,
    /// Handle thickness along the grasp z axis, from the palm to the far side (m).
    pub height_m: f64,
    /// How far round the handle the fingers and the thumb may curl from the palm (rad, at most
    /// 320°): less than 180° keeps them on the sides of a wide, flat object such as a soap bar
    /// lying on a table.
    pub max_curl_rad: f64,
}

impl HandGrip {
    /// A round handle of diameter `width_m`, fingers free to curl.
    pub fn round(width_m: f64) -> Self {
        Self {
            width_m,
            height_m: width_m,
            max_curl_rad: MAX_CURL_RAD,
        }
    }

    fn validate(&self) -> Result<(), HandError> {
        let [lo, hi] = HANDLE_WIDTH_RANGE_M;
        for (field, value) in [("width_m", self.width_m), ("height_m", self.height_m)] {
            if !(value.is_finite() && (lo..=hi).contains(&value)) {
                return Err(HandError::Invalid {
                    field,
                    value,
                    reason: "a handle between 2 and 90 mm",
                });
            }
        }
        if !(self.max_curl_rad.is_finite() && (MIN_CURL_RAD..=MAX_CURL_RAD).contains(&self.max_curl_rad)) {
            return Err(HandError::Invalid {
                field: "max_curl_rad",
                value: self.max_curl_rad,
                reason: "between 60° and 320°",
            });
        }
        Ok(())
    }
}

const MIN_CURL_RAD: f64 = 60.0 * PI / 180.0;
const MAX_CURL_RAD: f64 = 320.0 * PI / 180.0;

/// How the hand sits on the handle and where the forearm goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandPosture {
    /// Turn of the whole hand about the handle axis (grasp x, rad); 0 puts the palm on the −z
    /// side.
    pub roll_rad: f64,
    /// Angle between the handle axis (+x) and the forearm, wrist to elbow (rad), within
    /// [`FOREARM_ANGLE_RANGE_RAD`].
    pub forearm_angle_rad: f64,
    /// Wrist flexion (positive, the elbow towards the palm's side) or extension (negative), rad,
    /// within [`WRIST_FLEXION_RANGE_RAD`].
    pub wrist_flexion_rad: f64,
    /// Hand size relative to an average adult's (0.8–1.2).
    pub scale: f64,
    /// Direction from the elbow towards the shoulder in the grasp frame, for an upper arm (in
    /// the sleeve) that carries the arm out of view instead of ending at the elbow; `None`
    /// for a forearm only.
    pub upper_arm_direction: Option<Vector3<f64>>,
}

impl Default for HandPosture {
    /// A relaxed power grip: palm on −z, forearm at 105° to the handle, wrist slightly
    /// extended, average size, no upper arm.
    fn default() -> Self {
        Self {
            roll_rad: 0.0,
            forearm_angle_rad: 105f64.to_radians(),
            wrist_flexion_rad: RELAXED_WRIST_FLEXION_RAD,
            scale: 1.0,
            upper_arm_direction: None,
        }
    }
}

impl HandPosture {
    /// The posture whose forearm points as closely as the wrist allows along
    /// `elbow_direction_in_grasp` (from the hand towards the elbow, grasp frame), turning the
    /// hand about the handle by at most `max_roll_rad` (π: any turn; 0 for a mug handle, whose
    /// palm must stay on the outside). A zero direction gives the default posture.
    pub fn towards(elbow_direction_in_grasp: &Vector3<f64>, max_roll_rad: f64, scale: f64) -> Self {
        let Some(d) = elbow_direction_in_grasp.try_normalize(1e-12) else {
            return Self {
                scale,
                ..Self::default()
            };
        };
        let [angle_lo, angle_hi] = FOREARM_ANGLE_RANGE_RAD;
        let [flex_lo, flex_hi] = WRIST_FLEXION_RANGE_RAD;
        let forearm_angle_rad = d.x.clamp(-1.0, 1.0).acos().clamp(angle_lo, angle_hi);
        // The unrolled forearm's (y, z) direction is at angle π − flexion; rolling adds to it.
        let gamma = d.z.atan2(d.y);
        let max_roll = if max_roll_rad.is_finite() {
            max_roll_rad.clamp(0.0, PI)
        } else {
            PI
        };
        let roll_rad = wrap_angle(gamma - PI + RELAXED_WRIST_FLEXION_RAD).clamp(-max_roll, max_roll);
        let wrist_flexion_rad = wrap_angle(PI + roll_rad - gamma).clamp(flex_lo, flex_hi);
        Self {
            roll_rad,
            forearm_angle_rad,
            wrist_flexion_rad,
            scale,
            upper_arm_direction: None,
        }
    }

    fn validate(&self) -> Result<(), HandError> {
        let checks: [(&'static str, f64, [f64; 2], &'static str); 4] = [
            ("roll_rad", self.roll_rad, [-2.0 * PI, 2.0 * PI], "within ±360°"),
            (
                "forearm_angle_rad",
                self.forearm_angle_rad,
                FOREARM_ANGLE_RANGE_RAD,
                "between 100° and 155°",
            ),
            (
                "wrist_flexion_rad",
                self.wrist_flexion_rad,
                WRIST_FLEXION_RANGE_RAD,
                "between −40° and 30°",
            ),
            ("scale", self.scale, [0.8, 1.2], "between 0.8 and 1.2"),
        ];
        for (field, value, [lo, hi], reason) in checks {
            if !(value.is_finite() && value >= lo - 1e-9 && value <= hi + 1e-9) {
                return Err(HandError::Invalid { field, value, reason });
            }
        }
        if let Some(d) = self.upper_arm_direction {
            let norm = d.norm();
            if !(norm.is_finite() && norm > 1e-9) {
                return Err(HandError::Invalid {
                    field: "upper_arm_direction",
                    value: norm,
                    reason: "a finite, non-zero direction",
                });
            }
        }
        Ok(())
    }

    /// The forearm direction (wrist to elbow) before the roll, in the grasp frame.
    fn unrolled_forearm_direction(&self) -> Vector3<f64> {
        let (a, f) = (self.forearm_angle_rad, self.wrist_flexion_rad);
        Vector3::new(a.cos(), -a.sin() * f.cos(), a.sin() * f.sin())
    }
}

/// The angle in `(−π, π]`.
fn wrap_angle(a: f64) -> f64 {
    a.sin().atan2(a.cos())
}

/// One finger: across the palm (x, m, + towards the thumb), radius and length from the knuckle
/// to the tip (m), for an average adult hand.
struct Finger {
    name: &'static str,
    x: f64,
    radius: f64,
    length: f64,
}

const FINGERS: [Finger; 4] = [
    Finger {
        name: "index finger",
        x: 0.027,
        radius: 0.0095,
        length: 0.088,
    },
    Finger {
        name: "middle finger",
        x: 0.006,
        radius: 0.0100,
        length: 0.097,
    },
    Finger {
        name: "ring finger",
        x: -0.015,
        radius: 0.0095,
        length: 0.091,
    },
    Finger {
        name: "little finger",
        x: -0.0345,
        radius: 0.0085,
        length: 0.072,
    },
];

/// Palm semi-axes (m): across (x), wrist to knuckles (y), thickness (z).
const PALM_RADII: [f64; 3] = [0.043, 0.048, 0.014];
/// Palm centre along y (m): it reaches from the wrist to just past the handle.
const PALM_Y: f64 = -0.030;
/// Where the fingers leave the handle's offset curve, measured from the palm side (rad).
const FINGER_START_RAD: f64 = 25.0 * PI / 180.0;
/// Thumb: across the palm (m), radius, length beyond its base on the handle (m).
const THUMB_X: f64 = 0.047;
const THUMB_RADIUS: f64 = 0.0105;
const THUMB_LENGTH: f64 = 0.062;
/// Clearance between the skin and the handle surface (m).
const CLEARANCE: f64 = 0.0005;
/// Forearm length (wrist to elbow, m) and radii at the wrist and the elbow.
const FOREARM_LENGTH: f64 = 0.25;
const FOREARM_RADII: [f64; 2] = [0.024, 0.036];
/// Where the sleeve begins along the forearm (fraction) and how much thicker it is (m).
const SLEEVE_START: f64 = 0.45;
const SLEEVE_THICKNESS: f64 = 0.007;
/// Upper arm length (elbow to shoulder, m) and radii at the elbow and the shoulder, in the sleeve.
const UPPER_ARM_LENGTH: f64 = 0.30;
const UPPER_ARM_RADII: [f64; 2] = [0.040, 0.048];

/// A right hand and forearm closed round a handle, as meshes in the grasp frame (see the
/// module docs).
#[derive(Debug, Clone)]
pub struct HandModel {
    grip: HandGrip,
    posture: HandPosture,
    skin: TriMesh,
    sleeve: TriMesh,
    elbow_in_grasp: Point3<f64>,
    forearm_direction_in_grasp: Vector3<f64>,
}

impl HandModel {
    /// A hand of average size in the default posture, closed round a round handle of diameter
    /// `handle_width_m`.
    pub fn new(handle_width_m: f64) -> Result<Self, HandError> {
        Self::with_grip(HandGrip::round(handle_width_m), HandPosture::default())
    }

    /// A hand closed round `grip` in `posture`.
    pub fn with_grip(grip: HandGrip, posture: HandPosture) -> Result<Self, HandError> {
        grip.validate()?;
        posture.validate()?;
        let s = posture.scale;
        let (a, b) = (grip.width_m / 2.0, grip.height_m / 2.0);
        let mesh_err = |part: &'static str| move |source| HandError::Mesh { part, source };
        let mut skin = TriMesh::default();

        // Palm: a flat ellipsoid just outside the handle on the −z side.
        let palm_z = -(b + s * PALM_RADII[2] - 0.0015);
        let palm = primitives::ellipsoid(PALM_RADII.map(|r| r * s), 20, 12).map_err(mesh_err("palm"))?;
        skin.append(&palm.transformed(&Pose::from_translation(0.0, s * PALM_Y, palm_z)));
        // Thenar eminence (the ball of the thumb) on the thumb side of the palm.
        let thenar = primitives::ellipsoid([0.018 * s, 0.030 * s, 0.013 * s], 14, 8).map_err(mesh_err("thenar"))?;
        skin.append(&thenar.transformed(&Pose::from_translation(0.026 * s, -0.048 * s, palm_z + 0.002)));

        // Fingers: tubes from the knuckles inside the palm round the handle's offset curve.
        for finger in &FINGERS {
            let radius = finger.radius * s;
            let knuckle = [finger.x * s, s * (PALM_Y + PALM_RADII[1]) - 0.006 * s, palm_z];
            let path = wrap_path(
                knuckle,
                finger.x * s,
                a,
                b,
                radius,
                FINGER_START_RAD,
                grip.max_curl_rad,
                finger.length * s,
            );
            append_digit(&mut skin, &path, radius, finger.name)?;
        }
        // Thumb: from the thenar to the handle on the −y side, wrapping the other way.
        let thumb_radius = THUMB_RADIUS * s;
        let thumb_base = [0.030 * s, -0.050 * s, palm_z];
        let thumb = wrap_path(
            thumb_base,
            THUMB_X * s,
            a,
            b,
            thumb_radius,
            -FINGER_START_RAD,
            -grip.max_curl_rad.min(200f64.to_radians()),
            THUMB_LENGTH * s,
        );
        append_digit(&mut skin, &thumb, thumb_radius, "thumb")?;

        // Wrist and forearm.
        let wrist = Vector3::new(0.0, s * (PALM_Y - PALM_RADII[1]) + 0.008 * s, palm_z);
        let wrist_mesh = primitives::ellipsoid([0.031 * s, 0.022 * s, 0.019 * s], 16, 10).map_err(mesh_err("wrist"))?;
        skin.append(&wrist_mesh.transformed(&Pose::from_translation(wrist.x, wrist.y, wrist.z)));
        let e = posture.unrolled_forearm_direction();
        let elbow = wrist + e * (FOREARM_LENGTH * s);
        let [r_wrist, r_elbow] = FOREARM_RADII.map(|r| r * s);
        skin.append(&limb(wrist, elbow, r_wrist, r_elbow, "forearm")?);
        let elbow_ball = primitives::uv_sphere(r_elbow, 16, 10).map_err(mesh_err("elbow"))?;
        skin.append(&elbow_ball.transformed(&Pose::from_translation(elbow.x, elbow.y, elbow.z)));
        let sleeve_start = wrist + e * (FOREARM_LENGTH * s * SLEEVE_START);
        let r_start = r_wrist + (r_elbow - r_wrist) * SLEEVE_START;
        let sleeve_end = elbow + e * (0.02 * s);
        let mut sleeve = limb(
            sleeve_start,
            sleeve_end,
            r_start + SLEEVE_THICKNESS * s,
            r_elbow + SLEEVE_THICKNESS * s,
            "sleeve",
        )?;
        let grasp_from_unrolled =
            Pose::from_rotation(UnitQuaternion::from_axis_angle(&Vector3::x_axis(), posture.roll_rad));
        if let Some(direction) = posture.upper_arm_direction {
            let d = grasp_from_unrolled.inverse().transform_vector(&direction.normalize());
            let [r_low, r_high] = UPPER_ARM_RADII.map(|r| r * s);
            let ball = primitives::uv_sphere(r_low, 16, 10).map_err(mesh_err("elbow"))?;
            sleeve.append(&ball.transformed(&Pose::from_translation(elbow.x, elbow.y, elbow.z)));
            sleeve.append(&limb(
                elbow,
                elbow + d * (UPPER_ARM_LENGTH * s),
                r_low,
                r_high,
                "upper arm",
            )?);
        }

        skin.transform(&grasp_from_unrolled);
        sleeve.transform(&grasp_from_unrolled);
        Ok(Self {
            grip,
            posture,
            skin,
            sleeve,
            elbow_in_grasp: grasp_from_unrolled.transform_point(&Point3::from(elbow)),
            forearm_direction_in_grasp: grasp_from_unrolled.transform_vector(&e),
        })
    }

    /// Hand, wrist and forearm (skin), in the grasp frame.
    pub fn mesh(&self) -> &TriMesh {
        &self.skin
    }

    /// The sleeve over the elbow half of the forearm, in the grasp frame.
    pub fn sleeve(&self) -> &TriMesh {
        &self.sleeve
    }

    /// The handle the hand closes on.
    pub fn grip(&self) -> &HandGrip {
        &self.grip
    }

    /// The posture it was built in.
    pub fn posture(&self) -> &HandPosture {
        &self.posture
    }

    /// The elbow (the forearm's far end), in the grasp frame.
    pub fn elbow_in_grasp(&self) -> Point3<f64> {
        self.elbow_in_grasp
    }

    /// Unit vector along the forearm from the wrist to the elbow, in the grasp frame.
    pub fn forearm_direction_in_grasp(&self) -> Vector3<f64> {
        self.forearm_direction_in_grasp
    }
}

/// The centre line of a finger (or the thumb) of `radius`: from `base` (inside the palm) to the
/// offset of the handle's elliptical cross-section (semi-axes `a` along y, `b` along z) at angle
/// `start` from the palm side, then round it at `x` towards `limit` (the sign gives the
/// direction) until `length` is used up. The ellipse point at angle θ is `(a sin θ, −b cos θ)`.
#[allow(clippy::too_many_arguments)] // Reads better as the geometry it describes than as a struct.
fn wrap_path(
    base: [f64; 3],
    x: f64,
    a: f64,
    b: f64,
    radius: f64,
    start: f64,
    limit: f64,
    length: f64,
) -> Vec<[f64; 3]> {
    let offset = radius + CLEARANCE;
    let centre = |theta: f64| -> [f64; 3] {
        let (s, c) = theta.sin_cos();
        let n = Vector3::new(0.0, s / a, -c / b).normalize();
        [x, a * s + offset * n.y, -b * c + offset * n.z]
    };
    let distance = |p: &[f64; 3], q: &[f64; 3]| (Vector3::from(*p) - Vector3::from(*q)).norm();
    let mut path = vec![base];
    let first = centre(start);
    let mut used = distance(&base, &first);
    path.push(first);
    // Sample the curve finely, keeping a point every few degrees.
    let step = 2f64.to_radians() * (limit - start).signum();
    let steps = ((limit - start) / step).floor().max(0.0) as usize;
    let mut previous = first;
    for k in 1..=steps {
        let point = centre(start + step * k as f64);
        let d = distance(&previous, &point);
        if used + d >= length {
            let s = ((length - used) / d).clamp(0.0, 1.0);
            let end: [f64; 3] = std::array::from_fn(|i| previous[i] + s * (point[i] - previous[i]));
            if distance(&end, &previous) > 1e-4 {
                path.push(end);
            }
            return path;
        }
        used += d;
        previous = point;
        if k % 4 == 0 || k == steps {
            path.push(point);
        }
    }
    if path.last() != Some(&previous) {
        path.push(previous);
    }
    path
}

/// Appends a finger: a tube along `path` with a rounded tip.
fn append_digit(skin: &mut TriMesh, path: &[[f64; 3]], radius: f64, part: &'static str) -> Result<(), HandError> {
    let err = |source| HandError::Mesh { part, source };
    skin.append(&primitives::tube(path, radius, 10, false).map_err(err)?);
    if let Some(tip) = path.last() {
        let ball = primitives::uv_sphere(radius, 10, 6).map_err(err)?;
        skin.append(&ball.transformed(&Pose::from_translation(tip[0], tip[1], tip[2])));
    }
    Ok(())
}

/// A truncated cone from `from` (radius `r_from`) to `to` (radius `r_to`), flattened to 80 %
/// across its y so that its wide side faces along the hand's x (a forearm is oval).
fn limb(
    from: Vector3<f64>,
    to: Vector3<f64>,
    r_from: f64,
    r_to: f64,
    part: &'static str,
) -> Result<TriMesh, HandError> {
    let err = |source| HandError::Mesh { part, source };
    let axis = to - from;
    let length = axis.norm();
    let z = axis.try_normalize(1e-12).ok_or(HandError::Invalid {
        field: "forearm_angle_rad",
        value: 0.0,
        reason: "the forearm has no length",
    })?;
    let x = (Vector3::x() - z * z.x).try_normalize(1e-9).unwrap_or_else(Vector3::y);
    let y = z.cross(&x);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    let mesh = primitives::frustum(r_from, r_to, length, 20)
        .map_err(err)?
        .scaled([1.0, 0.8, 1.0]);
    Ok(mesh.transformed(&Pose::from_parts(
        (from + to) / 2.0,
        UnitQuaternion::from_rotation_matrix(&rotation),
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skin_tones_run_light_to_dark() {
        assert_eq!(skin_tone(0.0), SKIN_TONES[0]);
        assert_eq!(skin_tone(1.0), SKIN_TONES[5]);
        assert_eq!(skin_tone(f64::NAN), SKIN_TONES[0]);
        let sum = |c: [u8; 3]| c.iter().map(|&v| u32::from(v)).sum::<u32>();
        assert!(sum(skin_tone(0.3)) > sum(skin_tone(0.7)));
    }

    #[test]
    fn the_posture_follows_the_requested_forearm_direction() {
        for target in [
            Vector3::new(-0.3, -1.0, 0.2),
            Vector3::new(-0.5, 0.3, 1.0),
            Vector3::new(-0.8, 0.0, -0.6),
        ] {
            let posture = HandPosture::towards(&target, PI, 1.0);
            let hand = HandModel::with_grip(HandGrip::round(0.03), posture).unwrap();
            let wrist_to_elbow = hand.forearm_direction_in_grasp();
            let cos = wrist_to_elbow.dot(&target.normalize());
            assert!(cos > 0.8, "target {target:?}: forearm {wrist_to_elbow:?} (cos {cos})");
        }
        // No roll allowed: the palm stays on −z.
        let fixed = HandPosture::towards(&Vector3::new(-0.3, 0.0, 1.0), 0.0, 1.0);
        assert_eq!(fixed.roll_rad, 0.0);
    }

    #[test]
    fn bad_grips_name_the_field() {
        let err = HandModel::new(0.5).unwrap_err().to_string();
        assert!(err.contains("width_m"), "{err}");
        let grip = HandGrip {
            max_curl_rad: 0.1,
            ..HandGrip::round(0.02)
        };
        let err = HandModel::with_grip(grip, HandPosture::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("max_curl_rad"), "{err}");
        let posture = HandPosture {
            scale: 3.0,
            ..HandPosture::default()
        };
        let err = HandModel::with_grip(HandGrip::round(0.02), posture)
            .unwrap_err()
            .to_string();
        assert!(err.contains("scale"), "{err}");
    }
}
