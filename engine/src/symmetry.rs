//! Object and tool symmetries, in the BOP toolkit's `models_info.json` convention.
//!
//! A symmetric tool (a screwdriver shaft, a square wrench head) has several poses that look the
//! same, so pose metrics must not punish a prediction for picking another one of them. BOP
//! describes this per object with two lists, mirrored here by [`Symmetry`]:
//! - `symmetries_discrete`: rigid transforms `S` (in the object frame) with `model == S · model`,
//!   listed in full (every non-identity element, not just generators);
//! - `symmetries_continuous`: rotation axes through an offset point, about which any angle maps
//!   the model onto itself.
//!
//! [`Symmetry::transformations`] expands them into the finite list of transforms that
//! [`crate::metrics`] minimises over, exactly as `bop_toolkit_lib.misc.get_symmetry_transformations`
//! does. Units are metres (BOP files are in millimetres: see [`Symmetry::from_bop`]).

use std::f64::consts::{PI, TAU};

use nalgebra::{Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::pose::{DecodeTolerance, Pose};

/// Most rotations one continuous symmetry may be discretised into; a finer step is refused
/// rather than allocating without bound (BOP's default step of 0.01 gives 315).
pub const MAX_STEPS_PER_CONTINUOUS: usize = 100_000;

/// How far a discrete symmetry read from a file may be from rigid before it is refused. BOP's
/// files print matrices with 6 significant digits, so exact orthonormality cannot be asked for;
/// accepted matrices are projected onto SO(3).
const FILE_TOLERANCE: DecodeTolerance = DecodeTolerance {
    max_rotation_residual: 1e-4,
    max_bottom_row_residual: 1e-9,
};

/// Errors from building, reading or expanding a [`Symmetry`]; each names the offending field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SymmetryError {
    /// A rotation axis is zero or not finite.
    #[error("{field}: a symmetry axis must be finite and non-zero, got {axis:?}")]
    BadAxis {
        /// The field, e.g. `continuous[0].axis`.
        field: String,
        /// The axis given.
        axis: [f64; 3],
    },
    /// A value is NaN or infinite.
    #[error("{field}: value is not finite ({value})")]
    NotFinite {
        /// The field, e.g. `continuous[1].offset` or `discrete[2]`.
        field: String,
        /// The first non-finite value found.
        value: f64,
    },
    /// A discrete symmetry is not a rigid transform.
    #[error("{field}: not a rigid transform: {reason}")]
    NotRigid {
        /// The field, e.g. `discrete[0]`.
        field: String,
        /// Why it was refused.
        reason: String,
    },
    /// The order of a discrete rotational symmetry was zero.
    #[error("order: a discrete rotational symmetry needs order >= 1, got {order}")]
    BadOrder {
        /// The order given.
        order: u32,
    },
    /// A discretisation step was not a finite positive number.
    #[error("{field}: the discretisation step must be finite and positive, got {value}")]
    BadStep {
        /// The argument, e.g. `max_step_rad`.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// A discretisation step so small that the list of transforms would be unreasonably long.
    #[error("{field} = {value} needs {steps} rotations per continuous symmetry (at most {max})")]
    TooManySteps {
        /// The argument, e.g. `max_step_rad`.
        field: &'static str,
        /// The value given.
        value: f64,
        /// Steps it would need.
        steps: f64,
        /// Largest number accepted ([`MAX_STEPS_PER_CONTINUOUS`]).
        max: usize,
    },
}

/// A continuous rotational symmetry: any rotation about `axis` through the point `offset` maps
/// the model onto itself (BOP's `symmetries_continuous` entry).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContinuousSymmetry {
    /// Direction of the axis in the object frame; any non-zero length (normalised when used).
    pub axis: [f64; 3],
    /// A point on the axis, in the object frame (m).
    pub offset: [f64; 3],
}

/// What kind of symmetry an object has, for display.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SymmetryKind {
    /// No symmetry: every pose looks different.
    None,
    /// Finitely many poses look the same (e.g. a box, a square prism).
    Discrete,
    /// At least one continuous axis (e.g. a cylinder, a cone).
    Continuous,
}

impl std::fmt::Display for SymmetryKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SymmetryKind::None => "none",
            SymmetryKind::Discrete => "discrete",
            SymmetryKind::Continuous => "continuous",
        })
    }
}

/// The symmetries of an object model, in the object frame, BOP's convention (see module docs).
///
/// Serialized as `{"continuous": [{"axis": [..], "offset": [..]}], "discrete": [[16 numbers]]}`,
/// each discrete transform written as the row-major `vec(P)` of [`crate::pose`] (the layout of
/// BOP's `symmetries_discrete`, but in metres). Missing lists read as empty.
///
/// ```
/// use p2pt_engine::symmetry::{Symmetry, SymmetryKind};
/// // A cylinder along z whose two ends look alike: spin about z, and a half turn about x.
/// let flip = Symmetry::discrete_about([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], 2).unwrap();
/// let cylinder = Symmetry::continuous_about([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]).with_discrete(flip.discrete);
/// assert_eq!(cylinder.kind(), SymmetryKind::Continuous);
/// // Identity and the flip, each combined with 315 spins (BOP's default step of 0.01).
/// assert_eq!(cylinder.transformations_bop(0.01).unwrap().len(), 2 * 315);
/// ```
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Symmetry {
    /// Continuous rotational symmetries (BOP `symmetries_continuous`).
    #[serde(default)]
    pub continuous: Vec<ContinuousSymmetry>,
    /// Discrete symmetry transforms other than the identity (BOP `symmetries_discrete`).
    #[serde(default, with = "discrete_as_vec16")]
    pub discrete: Vec<Pose>,
}

/// The two symmetry lists exactly as a BOP `models_info.json` entry holds them (millimetres,
/// 16-number row-major matrices); other keys of the entry (`diameter`, `min_x`, ...) are ignored.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BopSymmetries {
    /// `symmetries_discrete`: row-major 4×4 matrices, translation in the file's unit.
    #[serde(default)]
    pub symmetries_discrete: Vec<Vec<f64>>,
    /// `symmetries_continuous`: axis and offset, offset in the file's unit.
    #[serde(default)]
    pub symmetries_continuous: Vec<ContinuousSymmetry>,
}

impl Symmetry {
    /// No symmetry: the transformations are the identity alone.
    pub fn none() -> Self {
        Self::default()
    }

    /// An `order`-fold rotational symmetry about `axis` through `offset` (m): the rotations by
    /// `2πk / order` for `k = 1 .. order − 1`. Order 1 gives no transform. Errors on a zero or
    /// non-finite axis, a non-finite offset or order 0.
    pub fn discrete_about(axis: [f64; 3], offset: [f64; 3], order: u32) -> Result<Self, SymmetryError> {
        let axis = unit_axis(axis, "axis")?;
        check_finite(&offset, "offset")?;
        if order == 0 {
            return Err(SymmetryError::BadOrder { order });
        }
        let offset = Vector3::from(offset);
        let discrete = (1..order)
            .map(|k| rotation_about(&axis, &offset, TAU * f64::from(k) / f64::from(order)))
            .collect();
        Ok(Self {
            continuous: Vec::new(),
            discrete,
        })
    }

    /// A continuous rotational symmetry about `axis` through `offset` (m). The axis is stored as
    /// given; [`Symmetry::validate`] reports a zero or non-finite one.
    pub fn continuous_about(axis: [f64; 3], offset: [f64; 3]) -> Self {
        Self {
            continuous: vec![ContinuousSymmetry { axis, offset }],
            discrete: Vec::new(),
        }
    }

    /// Adds discrete symmetry transforms (e.g. the `discrete` list of another [`Symmetry`]).
    pub fn with_discrete(mut self, transforms: impl IntoIterator<Item = Pose>) -> Self {
        self.discrete.extend(transforms);
        self
    }

    /// Adds a continuous rotational symmetry about `axis` through `offset` (m).
    pub fn with_continuous(mut self, axis: [f64; 3], offset: [f64; 3]) -> Self {
        self.continuous.push(ContinuousSymmetry { axis, offset });
        self
    }

    /// Reads the symmetries of a BOP `models_info.json` entry; `metres_per_unit` converts its
    /// translations and offsets (BOP files are in mm: pass `0.001`). Matrices are checked and
    /// projected onto SO(3) (the files print 6 significant digits); the result is validated.
    pub fn from_bop(bop: &BopSymmetries, metres_per_unit: f64) -> Result<Self, SymmetryError> {
        if !(metres_per_unit.is_finite() && metres_per_unit > 0.0) {
            return Err(SymmetryError::BadStep {
                field: "metres_per_unit",
                value: metres_per_unit,
            });
        }
        let discrete = bop
            .symmetries_discrete
            .iter()
            .enumerate()
            .map(|(i, values)| {
                let mut scaled = values.clone();
                for index in [3, 7, 11] {
                    if let Some(v) = scaled.get_mut(index) {
                        *v *= metres_per_unit;
                    }
                }
                decode_discrete(&scaled, &format!("symmetries_discrete[{i}]"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let continuous = bop
            .symmetries_continuous
            .iter()
            .map(|c| ContinuousSymmetry {
                axis: c.axis,
                offset: c.offset.map(|v| v * metres_per_unit),
            })
            .collect();
        let symmetry = Self { continuous, discrete };
        symmetry.validate()?;
        Ok(symmetry)
    }

    /// True when the object has no declared symmetry.
    pub fn is_none(&self) -> bool {
        self.continuous.is_empty() && self.discrete.is_empty()
    }

    /// The kind of symmetry, for display: continuous wins over discrete.
    pub fn kind(&self) -> SymmetryKind {
        if !self.continuous.is_empty() {
            SymmetryKind::Continuous
        } else if !self.discrete.is_empty() {
            SymmetryKind::Discrete
        } else {
            SymmetryKind::None
        }
    }

    /// Checks every field: axes finite and non-zero, offsets finite, discrete transforms finite
    /// with a unit rotation quaternion. The error names the field, e.g. `continuous[0].axis`.
    pub fn validate(&self) -> Result<(), SymmetryError> {
        for (i, c) in self.continuous.iter().enumerate() {
            unit_axis(c.axis, &format!("continuous[{i}].axis"))?;
            check_finite(&c.offset, &format!("continuous[{i}].offset"))?;
        }
        for (i, s) in self.discrete.iter().enumerate() {
            let field = format!("discrete[{i}]");
            check_finite(&s.to_vec16(), &field)?;
            let norm = s.0.rotation.quaternion().norm();
            if (norm - 1.0).abs() > 1e-9 {
                return Err(SymmetryError::NotRigid {
                    field,
                    reason: format!("rotation quaternion has norm {norm} instead of 1"),
                });
            }
        }
        Ok(())
    }

    /// The symmetry transforms to minimise a pose error over, `gt_sym = gt · S`, as
    /// `bop_toolkit_lib.misc.get_symmetry_transformations` builds them:
    ///
    /// - discrete list `D = [I, discrete…]` (identity first);
    /// - for each continuous symmetry, `n = ⌈2π / max_step_rad⌉` rotations by `i · 2π/n`,
    ///   `i = 0 .. n − 1`, about its axis through its offset (`t = o − R·o`), all continuous
    ///   symmetries concatenated into one list `C` (each contributes its own identity, as in BOP);
    /// - result: `C_j · D_i` for every `D_i` (outer) and `C_j` (inner), or `D` when `C` is empty.
    ///
    /// `max_step_rad` is the largest angle between consecutive discretised rotations. (A relative
    /// slack of 1e-12 keeps `2π/n` itself from rounding up to `n + 1` steps.) Validates first.
    pub fn transformations(&self, max_step_rad: f64) -> Result<Vec<Pose>, SymmetryError> {
        self.transformations_with(max_step_rad, TAU / max_step_rad, "max_step_rad")
    }

    /// [`Symmetry::transformations`] with BOP's own argument: `max_sym_disc_step`, the largest
    /// fraction of the object diameter that the vertex furthest from the axis travels between
    /// consecutive rotations (BOP's evaluation default is 0.01). BOP computes
    /// `discrete_steps_count = int(np.ceil(np.pi / max_sym_disc_step))` and
    /// `discrete_step = 2π / discrete_steps_count` (its comment: `(PI * diam.) / (max_sym_disc_step
    /// * diam.)`): the diameter cancels, since no vertex is further than `diam / 2` from the axis.
    /// So this is `transformations(2 · max_sym_disc_step)` and needs no diameter.
    pub fn transformations_bop(&self, max_sym_disc_step: f64) -> Result<Vec<Pose>, SymmetryError> {
        self.transformations_with(max_sym_disc_step, PI / max_sym_disc_step, "max_sym_disc_step")
    }

    fn transformations_with(&self, step: f64, raw_count: f64, field: &'static str) -> Result<Vec<Pose>, SymmetryError> {
        if !(step.is_finite() && step > 0.0) {
            return Err(SymmetryError::BadStep { field, value: step });
        }
        self.validate()?;
        let count = (raw_count * (1.0 - 1e-12)).ceil().max(1.0);
        if count > MAX_STEPS_PER_CONTINUOUS as f64 {
            return Err(SymmetryError::TooManySteps {
                field,
                value: step,
                steps: count,
                max: MAX_STEPS_PER_CONTINUOUS,
            });
        }
        // `count` is an integer in 1..=MAX_STEPS_PER_CONTINUOUS, so the cast is exact.
        let count = count as u32;
        let angle_step = TAU / f64::from(count);
        let mut continuous = Vec::with_capacity(self.continuous.len() * count as usize);
        for c in &self.continuous {
            let axis = unit_axis(c.axis, "axis")?;
            let offset = Vector3::from(c.offset);
            continuous.extend((0..count).map(|i| rotation_about(&axis, &offset, f64::from(i) * angle_step)));
        }
        let discrete = std::iter::once(Pose::identity()).chain(self.discrete.iter().copied());
        if continuous.is_empty() {
            return Ok(discrete.collect());
        }
        Ok(discrete.flat_map(|d| continuous.iter().map(move |c| c * &d)).collect())
    }
}

/// The rotation by `angle` about the axis through `offset`: `x ↦ R·(x − o) + o`.
fn rotation_about(axis: &Unit<Vector3<f64>>, offset: &Vector3<f64>, angle: f64) -> Pose {
    let rotation = UnitQuaternion::from_axis_angle(axis, angle);
    Pose::from_parts(offset - rotation * offset, rotation)
}

fn unit_axis(axis: [f64; 3], field: &str) -> Result<Unit<Vector3<f64>>, SymmetryError> {
    let v = Vector3::from(axis);
    let norm = v.norm();
    if !(norm.is_finite() && norm > 1e-12) {
        return Err(SymmetryError::BadAxis {
            field: field.to_owned(),
            axis,
        });
    }
    Ok(Unit::new_unchecked(v / norm))
}

fn check_finite(values: &[f64], field: &str) -> Result<(), SymmetryError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(&value) => Err(SymmetryError::NotFinite {
            field: field.to_owned(),
            value,
        }),
        None => Ok(()),
    }
}

fn decode_discrete(values: &[f64], field: &str) -> Result<Pose, SymmetryError> {
    if let Some(&value) = values.iter().find(|v| !v.is_finite()) {
        return Err(SymmetryError::NotFinite {
            field: field.to_owned(),
            value,
        });
    }
    Pose::from_vec16_projected(values, FILE_TOLERANCE)
        .map(|decoded| decoded.pose)
        .map_err(|e| SymmetryError::NotRigid {
            field: field.to_owned(),
            reason: e.to_string(),
        })
}

/// Serde for the discrete list as row-major 16-vectors (BOP's layout).
mod discrete_as_vec16 {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    use crate::pose::Pose;

    pub fn serialize<S: Serializer>(poses: &[Pose], serializer: S) -> Result<S::Ok, S::Error> {
        let rows: Vec<[f64; 16]> = poses.iter().map(Pose::to_vec16).collect();
        rows.serialize(serializer)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<Pose>, D::Error> {
        let rows = Vec::<Vec<f64>>::deserialize(deserializer)?;
        rows.iter()
            .enumerate()
            .map(|(i, row)| super::decode_discrete(row, &format!("discrete[{i}]")).map_err(serde::de::Error::custom))
            .collect()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    const Z: [f64; 3] = [0.0, 0.0, 1.0];
    const ORIGIN: [f64; 3] = [0.0, 0.0, 0.0];

    fn angle_deg(p: &Pose) -> f64 {
        Pose::identity().rotation_distance_deg(p)
    }

    #[test]
    fn none_is_identity_only() {
        let s = Symmetry::none();
        assert!(s.is_none());
        assert_eq!(s.kind(), SymmetryKind::None);
        assert_eq!(s.transformations(0.1).unwrap(), vec![Pose::identity()]);
    }

    #[test]
    fn discrete_about_z_gives_quarter_turns() {
        let s = Symmetry::discrete_about(Z, ORIGIN, 4).unwrap();
        assert_eq!(s.kind(), SymmetryKind::Discrete);
        let t = s.transformations(0.1).unwrap();
        let angles: Vec<f64> = t.iter().map(angle_deg).collect();
        // Identity first, then 90°, 180°, 270° (= 90° the other way).
        assert_eq!(angles.len(), 4);
        for (got, want) in angles.iter().zip([0.0, 90.0, 180.0, 90.0]) {
            assert!((got - want).abs() < 1e-9, "{angles:?}");
        }
        let p = t[1].transform_point(&Point3::new(1.0, 0.0, 0.0));
        assert!((p - Point3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        assert!(Symmetry::discrete_about(Z, ORIGIN, 1).unwrap().is_none());
    }

    #[test]
    fn rotation_about_offset_axis_fixes_the_offset() {
        let offset = [0.1, -0.2, 0.3];
        let s = Symmetry::discrete_about(Z, offset, 3).unwrap();
        for t in &s.discrete {
            let o = t.transform_point(&Point3::from(offset));
            assert!((o - Point3::from(offset)).norm() < 1e-12);
        }
        // A point at 5 cm from the axis stays 5 cm from it and on the same height.
        let p = t_point(&s.discrete[0], [0.15, -0.2, 0.4]);
        let radial = ((p[0] - 0.1).powi(2) + (p[1] + 0.2).powi(2)).sqrt();
        assert!((radial - 0.05).abs() < 1e-12 && (p[2] - 0.4).abs() < 1e-12);
    }

    fn t_point(t: &Pose, p: [f64; 3]) -> [f64; 3] {
        let q = t.transform_point(&Point3::from(p));
        [q.x, q.y, q.z]
    }

    #[test]
    fn continuous_counts_follow_bop() {
        let s = Symmetry::continuous_about(Z, ORIGIN);
        // BOP default max_sym_disc_step = 0.01: ceil(pi / 0.01) = 315 rotations.
        assert_eq!(s.transformations_bop(0.01).unwrap().len(), 315);
        // Exactly 2π/8 must give 8 steps, not 9 through rounding.
        let t = s.transformations(TAU / 8.0).unwrap();
        assert_eq!(t.len(), 8);
        assert!((angle_deg(&t[1]) - 45.0).abs() < 1e-9);
        assert_eq!(s.transformations(0.5).unwrap().len(), 13); // ceil(2π / 0.5) = ceil(12.57)
        assert_eq!(s.transformations_bop(0.25).unwrap(), s.transformations(0.5).unwrap());
    }

    #[test]
    fn combination_order_matches_bop() {
        let flip = Symmetry::discrete_about([1.0, 0.0, 0.0], ORIGIN, 2).unwrap();
        let s = Symmetry::continuous_about(Z, ORIGIN).with_discrete(flip.discrete.clone());
        let spins = Symmetry::continuous_about(Z, ORIGIN)
            .transformations(TAU / 4.0)
            .unwrap();
        let t = s.transformations(TAU / 4.0).unwrap();
        assert_eq!(t.len(), 8);
        // Outer loop over [I, flip], inner over spins: C_j · D_i.
        for (k, got) in t.iter().enumerate() {
            let d = if k < 4 { Pose::identity() } else { flip.discrete[0] };
            let want = spins[k % 4] * d;
            assert!(got.translation_distance(&want) < 1e-12 && got.rotation_distance_deg(&want) < 1e-9);
        }
        // Two continuous axes are concatenated (each with its own identity), not multiplied.
        let two = Symmetry::continuous_about(Z, ORIGIN).with_continuous([1.0, 0.0, 0.0], ORIGIN);
        assert_eq!(two.transformations(TAU / 4.0).unwrap().len(), 8);
    }

    #[test]
    fn validate_names_the_field() {
        let s = Symmetry::continuous_about(Z, ORIGIN).with_continuous([0.0; 3], ORIGIN);
        match s.validate() {
            Err(SymmetryError::BadAxis { field, .. }) => assert_eq!(field, "continuous[1].axis"),
            other => panic!("{other:?}"),
        }
        let s = Symmetry::continuous_about(Z, [0.0, f64::NAN, 0.0]);
        match s.transformations(0.1) {
            Err(SymmetryError::NotFinite { field, .. }) => assert_eq!(field, "continuous[0].offset"),
            other => panic!("{other:?}"),
        }
        let s = Symmetry::continuous_about([f64::INFINITY, 0.0, 0.0], ORIGIN);
        assert!(matches!(s.validate(), Err(SymmetryError::BadAxis { .. })));
        let mut bent = Pose::identity();
        bent.0.rotation = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(2.0, 0.0, 0.0, 0.0));
        match Symmetry::none().with_discrete([bent]).validate() {
            Err(SymmetryError::NotRigid { field, .. }) => assert_eq!(field, "discrete[0]"),
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            Symmetry::discrete_about([0.0; 3], ORIGIN, 2),
            Err(SymmetryError::BadAxis { .. })
        ));
        assert!(matches!(
            Symmetry::discrete_about(Z, ORIGIN, 0),
            Err(SymmetryError::BadOrder { order: 0 })
        ));
    }

    #[test]
    fn bad_steps_are_errors() {
        let s = Symmetry::continuous_about(Z, ORIGIN);
        for step in [0.0, -0.1, f64::NAN, f64::INFINITY] {
            assert!(
                matches!(s.transformations(step), Err(SymmetryError::BadStep { .. })),
                "{step}"
            );
        }
        assert!(matches!(
            s.transformations(1e-9),
            Err(SymmetryError::TooManySteps { .. })
        ));
    }

    #[test]
    fn json_round_trip_uses_vec16() {
        let s = Symmetry::discrete_about(Z, [0.0, 0.0, 0.05], 2)
            .unwrap()
            .with_continuous([1.0, 0.0, 0.0], ORIGIN);
        let json = serde_json::to_string(&s).unwrap();
        let value: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(value["discrete"][0].as_array().unwrap().len(), 16);
        let back: Symmetry = serde_json::from_str(&json).unwrap();
        assert_eq!(back.continuous, s.continuous);
        assert!(back.discrete[0].rotation_distance_deg(&s.discrete[0]) < 1e-9);
        assert_eq!(serde_json::from_str::<Symmetry>("{}").unwrap(), Symmetry::none());
        // A reflection in the file is refused, naming the entry.
        let bad = r#"{"discrete": [[-1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]]}"#;
        let err = serde_json::from_str::<Symmetry>(bad).unwrap_err().to_string();
        assert!(err.contains("discrete[0]"), "{err}");
    }

    #[test]
    fn reads_a_bop_models_info_entry() {
        // Shaped like a BOP models_info.json entry (mm, 6 significant digits): a near half turn
        // about z, and a continuous axis z through (0, 0, 10 mm).
        let entry = r#"{"diameter": 120.5, "min_x": -30.0,
            "symmetries_discrete": [[-0.999999, -0.00141421, 0, 0, 0.00141421, -0.999999, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]],
            "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 10]}]}"#;
        let bop: BopSymmetries = serde_json::from_str(entry).unwrap();
        let s = Symmetry::from_bop(&bop, 0.001).unwrap();
        assert_eq!(s.continuous[0].offset, [0.0, 0.0, 0.01]);
        assert!((angle_deg(&s.discrete[0]) - 180.0).abs() < 0.1);
        let not_rigid = BopSymmetries {
            symmetries_discrete: vec![vec![
                2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
            ]],
            symmetries_continuous: Vec::new(),
        };
        match Symmetry::from_bop(&not_rigid, 0.001) {
            Err(SymmetryError::NotRigid { field, .. }) => assert_eq!(field, "symmetries_discrete[0]"),
            other => panic!("{other:?}"),
        }
    }
}
