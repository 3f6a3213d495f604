//! Property tests for `pose` (encodings, projection, interpolation, distances) and for the
//! identities the `metrics` must satisfy with `symmetry`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Matrix3, Point3, Quaternion, Rotation3, UnitQuaternion, Vector3};
use p2pt_engine::metrics;
use p2pt_engine::pose::{DecodeTolerance, Euler, Pose, PoseError, rotation_from_6d, rotation_to_6d};
use p2pt_engine::symmetry::Symmetry;
use proptest::prelude::*;

const CASES: u32 = 256;

fn unit_quaternion() -> impl Strategy<Value = UnitQuaternion<f64>> {
    prop::array::uniform4(-1.0..1.0f64)
        .prop_filter("quaternion too short to normalise", |q| {
            q.iter().map(|v| v * v).sum::<f64>() > 1e-2
        })
        .prop_map(|[w, x, y, z]| UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)))
}

fn translation() -> impl Strategy<Value = Vector3<f64>> {
    prop::array::uniform3(-2.0..2.0f64).prop_map(Vector3::from)
}

fn pose() -> impl Strategy<Value = Pose> {
    (translation(), unit_quaternion()).prop_map(|(t, q)| Pose::from_parts(t, q))
}

fn with_block(values: &[f64; 16], m: &Matrix3<f64>) -> [f64; 16] {
    let mut v = *values;
    for r in 0..3 {
        for c in 0..3 {
            v[4 * r + c] = m[(r, c)];
        }
    }
    v
}

fn same_rotation(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    (a.to_rotation_matrix().matrix() - b.to_rotation_matrix().matrix()).norm()
}

/// `n_rings` complete rings of `order` points each about the z axis (radius, height, phase per
/// ring), then moved by `frame` (so the axis is `frame · z` through `frame`'s origin).
fn rings(order: usize, rings: &[(f64, f64, f64)], frame: &Pose) -> Vec<Point3<f64>> {
    rings
        .iter()
        .flat_map(|&(radius, height, phase)| {
            (0..order).map(move |k| {
                let a = phase + TAU * k as f64 / order as f64;
                Point3::new(radius * a.cos(), radius * a.sin(), height)
            })
        })
        .map(|p| frame.transform_point(&p))
        .collect()
}

fn ring_params() -> impl Strategy<Value = Vec<(f64, f64, f64)>> {
    prop::collection::vec((0.01..0.1f64, -0.1..0.1f64, 0.0..TAU), 1..5)
}

fn axis_of(frame: &Pose) -> ([f64; 3], [f64; 3]) {
    let axis = frame.transform_vector(&Vector3::z());
    let origin = frame.translation();
    ([axis.x, axis.y, axis.z], [origin.x, origin.y, origin.z])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    #[test]
    fn vec16_round_trip(p in pose()) {
        let v = p.to_vec16();
        prop_assert_eq!(&v[12..], &[0.0, 0.0, 0.0, 1.0]);
        let back = Pose::from_vec16(&v).unwrap().to_vec16();
        for (i, (a, b)) in v.iter().zip(&back).enumerate() {
            prop_assert!((a - b).abs() < 1e-12, "entry {}: {} vs {}", i, a, b);
        }
    }

    #[test]
    fn projected_decode_is_the_nearest_rotation(p in pose(), noise in prop::array::uniform9(-0.2..0.2f64)) {
        let r0 = p.rotation_matrix();
        let m = r0 + Matrix3::from_row_slice(&noise);
        let decoded = Pose::from_vec16_projected(&with_block(&p.to_vec16(), &m), DecodeTolerance::PREDICTION).unwrap();
        let r = decoded.pose.rotation_matrix();
        prop_assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-9);
        prop_assert!((r.determinant() - 1.0).abs() < 1e-9);
        // The reported residual is ‖M − R‖, and no worse than the rotation the noise was added to.
        prop_assert!((decoded.rotation_residual - (m - r).norm()).abs() < 1e-9);
        prop_assert!(decoded.rotation_residual <= (m - r0).norm() + 1e-12);
        prop_assert!((decoded.pose.translation() - p.translation()).norm() < 1e-15);
        // Strict decoding refuses what is visibly non-rigid.
        if decoded.rotation_residual > 1e-6 {
            let strict = Pose::from_vec16(&with_block(&p.to_vec16(), &m));
            prop_assert!(
                matches!(strict, Err(PoseError::NotRigid { .. })),
                "strict decoding accepted a non-rigid block: {:?}", strict
            );
        }
    }

    #[test]
    fn non_finite_values_name_their_index(p in pose(), index in 0..16usize, kind in 0..3usize) {
        let bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][kind];
        let mut v = p.to_vec16();
        v[index] = bad;
        for tolerance in [DecodeTolerance::STRICT, DecodeTolerance::PREDICTION] {
            match Pose::from_vec16_projected(&v, tolerance) {
                Err(PoseError::NotFinite { index: got, .. }) => prop_assert_eq!(got, index),
                other => prop_assert!(false, "index {}: {:?}", index, other),
            }
        }
        let mut v9 = p.to_9d();
        v9[index % 9] = bad;
        match Pose::from_9d(&v9) {
            Err(PoseError::NotFinite { index: got, .. }) => prop_assert_eq!(got, index % 9),
            other => prop_assert!(false, "9d index {}: {:?}", index % 9, other),
        }
        let mut q = p.quaternion_wxyz();
        q[index % 4] = bad;
        match Pose::from_translation_quaternion([0.0; 3], q) {
            Err(PoseError::NotFinite { index: got, .. }) => prop_assert_eq!(got, 3 + index % 4),
            other => prop_assert!(false, "quaternion index {}: {:?}", index % 4, other),
        }
    }

    #[test]
    fn reflections_and_rank_deficient_blocks_are_refused(
        p in pose(),
        u in unit_quaternion(),
        w in unit_quaternion(),
        s in prop::array::uniform2(0.5..2.0f64),
        smallest in prop_oneof![Just(0.0), Just(1e-5)],
        noise in prop::array::uniform9(-0.05..0.05f64),
    ) {
        let reflection = p.rotation_matrix() * Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0))
            + Matrix3::from_row_slice(&noise);
        let collapsed = u.to_rotation_matrix().matrix()
            * Matrix3::from_diagonal(&Vector3::new(s[0], s[1], smallest * s[0]))
            * w.to_rotation_matrix().matrix().transpose();
        for m in [reflection, collapsed, Matrix3::zeros()] {
            for tolerance in [DecodeTolerance::STRICT, DecodeTolerance::PREDICTION] {
                let got = Pose::from_vec16_projected(&with_block(&p.to_vec16(), &m), tolerance);
                prop_assert!(matches!(got, Err(PoseError::NotRigid { .. })), "{:?} accepted: {:?}", m, got);
            }
        }
    }

    #[test]
    fn any_finite_input_decodes_to_a_rigid_pose_or_an_error(
        values in prop::array::uniform12(prop_oneof![-1e200..1e200f64, -1e-200..1e-200f64, -10.0..10.0f64]),
    ) {
        let mut v = [0.0, 0.0, 0.0, 1.0].repeat(4);
        v[..12].copy_from_slice(&values);
        if let Ok(decoded) = Pose::from_vec16_projected(&v, DecodeTolerance::PREDICTION) {
            let r = decoded.pose.rotation_matrix();
            prop_assert!(decoded.pose.is_finite());
            prop_assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-9);
            prop_assert!((r.determinant() - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn quaternion_round_trip(p in pose(), scale in 0.1..10.0f64) {
        let q = p.quaternion_wxyz();
        prop_assert!(q[0] >= 0.0);
        prop_assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
        let t = p.translation();
        let back = Pose::from_translation_quaternion([t.x, t.y, t.z], q.map(|v| v * scale)).unwrap();
        prop_assert!(same_rotation(&back.rotation(), &p.rotation()) < 1e-12);
        prop_assert!((back.translation() - t).norm() < 1e-15);
    }

    #[test]
    fn euler_round_trip_away_from_gimbal_lock(
        roll in -PI + 1e-3..PI - 1e-3,
        pitch in -FRAC_PI_2 + 1e-2..FRAC_PI_2 - 1e-2,
        yaw in -PI + 1e-3..PI - 1e-3,
    ) {
        let rotation = Euler { roll, pitch, yaw }.to_rotation();
        // The documented convention: R = Rz(yaw) · Ry(pitch) · Rx(roll).
        let expected = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), pitch)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), roll);
        prop_assert!((rotation.to_rotation_matrix().matrix() - expected.matrix()).norm() < 1e-12);
        let back = Pose::from_rotation(rotation).euler();
        prop_assert!((back.roll - roll).abs() < 1e-9, "roll {} vs {}", back.roll, roll);
        prop_assert!((back.pitch - pitch).abs() < 1e-9, "pitch {} vs {}", back.pitch, pitch);
        prop_assert!((back.yaw - yaw).abs() < 1e-9, "yaw {} vs {}", back.yaw, yaw);
        let urdf = Pose::from_xyz_rpy([0.0; 3], [roll, pitch, yaw]);
        prop_assert!(same_rotation(&urdf.rotation(), &rotation) < 1e-12);
    }

    #[test]
    fn euler_reproduces_every_rotation_even_at_gimbal_lock(
        p in pose(),
        roll in -PI..PI,
        yaw in -PI..PI,
        delta in prop_oneof![Just(0.0), 0.0..1e-6f64],
        up in any::<bool>(),
    ) {
        // Arbitrary rotations, and ones at or within 1e-6 rad of pitch = ±90°, where only
        // roll ∓ yaw is determined: the angles may differ, the rotation must not.
        let pitch = if up { FRAC_PI_2 - delta } else { delta - FRAC_PI_2 };
        let near_lock = Euler { roll, pitch, yaw }.to_rotation();
        for rotation in [p.rotation(), near_lock] {
            let e = Pose::from_rotation(rotation).euler();
            prop_assert!(e.pitch.abs() <= FRAC_PI_2, "pitch {}", e.pitch);
            prop_assert!(same_rotation(&e.to_rotation(), &rotation) < 1e-12, "{:?}", e);
        }
    }

    #[test]
    fn axis_angle_round_trip(axis in prop::array::uniform3(-1.0..1.0f64), angle in 1e-6..PI - 1e-3, t in translation()) {
        let axis = Vector3::from(axis);
        prop_assume!(axis.norm() > 1e-2);
        let rotation_vector = axis.normalize() * angle;
        let p = Pose::from_translation_axis_angle(t, rotation_vector);
        prop_assert!((p.axis_angle() - rotation_vector).norm() < 1e-9);
        let q = Pose::from_axis_angle(&axis, angle);
        prop_assert!(same_rotation(&q.rotation(), &p.rotation()) < 1e-12);
        prop_assert!((Pose::identity().rotation_distance_deg(&p) - angle.to_degrees()).abs() < 1e-9);
    }

    #[test]
    fn six_d_and_nine_d_round_trip(p in pose(), s in prop::array::uniform2(0.1..10.0f64), shear in -3.0..3.0f64) {
        let r6 = rotation_to_6d(&p.rotation());
        prop_assert!(same_rotation(&rotation_from_6d(&r6).unwrap(), &p.rotation()) < 1e-12);
        // Gram–Schmidt ignores column scale and the part of a2 along a1.
        let skewed = [
            r6[0] * s[0], r6[1] * s[0], r6[2] * s[0],
            s[1] * r6[3] + shear * r6[0], s[1] * r6[4] + shear * r6[1], s[1] * r6[5] + shear * r6[2],
        ];
        prop_assert!(same_rotation(&rotation_from_6d(&skewed).unwrap(), &p.rotation()) < 1e-9);
        let back = Pose::from_9d(&p.to_9d()).unwrap();
        prop_assert!(same_rotation(&back.rotation(), &p.rotation()) < 1e-12);
        prop_assert!((back.translation() - p.translation()).norm() < 1e-15);
        let parallel = [r6[0], r6[1], r6[2], 2.0 * r6[0], 2.0 * r6[1], 2.0 * r6[2]];
        prop_assert!(matches!(rotation_from_6d(&parallel), Err(PoseError::NotRigid { .. })), "parallel columns accepted");
    }

    #[test]
    fn interpolation_is_geodesic(a in pose(), b in pose(), t in 0.0..1.0f64) {
        let start = a.interpolate(&b, 0.0);
        let end = a.interpolate(&b, 1.0);
        prop_assert!(start.translation_distance(&a) < 1e-12 && start.rotation_distance_deg(&a) < 1e-7);
        prop_assert!(end.translation_distance(&b) < 1e-12 && end.rotation_distance_deg(&b) < 1e-7);
        let mid = a.interpolate(&b, t);
        let total = a.rotation_distance_deg(&b);
        prop_assert!((a.rotation_distance_deg(&mid) - t * total).abs() < 1e-6,
            "{} vs {}", a.rotation_distance_deg(&mid), t * total);
        prop_assert!((mid.rotation_distance_deg(&b) - (1.0 - t) * total).abs() < 1e-6);
        let lerp = a.translation() + t * (b.translation() - a.translation());
        prop_assert!((mid.translation() - lerp).norm() < 1e-12);
    }

    #[test]
    fn rotation_distance_is_a_metric(a in pose(), b in pose(), c in pose()) {
        let ab = a.rotation_distance_deg(&b);
        prop_assert!((ab - b.rotation_distance_deg(&a)).abs() < 1e-9);
        prop_assert!((0.0..=180.0 + 1e-9).contains(&ab));
        prop_assert!(a.rotation_distance_deg(&c) <= ab + b.rotation_distance_deg(&c) + 1e-9);
        // Agrees with BOP's trace formula (whose arccos loses precision near 0 and 180°).
        prop_assert!((metrics::rotation_error_deg(&a, &b) - ab).abs() < 1e-4);
    }

    #[test]
    fn add_s_never_exceeds_add(
        pred in pose(),
        gt in pose(),
        points in prop::collection::vec(prop::array::uniform3(-0.1..0.1f64), 1..80),
    ) {
        let points: Vec<Point3<f64>> = points.into_iter().map(Point3::from).collect();
        let add = metrics::add(&pred, &gt, &points).unwrap();
        let add_s = metrics::add_s(&pred, &gt, &points).unwrap();
        prop_assert!(add_s <= add + 1e-12, "ADD-S {} > ADD {}", add_s, add);
        // The k-d tree answer equals the brute-force mean nearest distance from gt to pred points.
        let brute = points
            .iter()
            .map(|p| {
                let g = gt.transform_point(p);
                points.iter().map(|q| (pred.transform_point(q) - g).norm()).fold(f64::INFINITY, f64::min)
            })
            .sum::<f64>()
            / points.len() as f64;
        prop_assert!((add_s - brute).abs() < 1e-12, "{} vs brute force {}", add_s, brute);
        prop_assert_eq!(metrics::add(&gt, &gt, &points).unwrap(), 0.0);
        prop_assert!(metrics::add_s(&gt, &gt, &points).unwrap() < 1e-12);
        // ADD of a pure offset is the offset, whatever the shape.
        let shifted = Pose::from_translation(0.0, 0.0, 0.02) * gt;
        prop_assert!((metrics::add(&shifted, &gt, &points).unwrap() - 0.02).abs() < 1e-12);
    }

    #[test]
    fn cylinder_symmetry_makes_spins_free(
        frame in pose(),
        order in prop_oneof![Just(4usize), Just(6), Just(8), Just(12)],
        params in ring_params(),
        pred in pose(),
        gt in pose(),
        which in 0..12usize,
    ) {
        let points = rings(order, &params, &frame);
        let (axis, offset) = axis_of(&frame);
        let transforms = Symmetry::continuous_about(axis, offset).transformations(TAU / order as f64).unwrap();
        prop_assert_eq!(transforms.len(), order);
        let s = transforms[which % order];
        let spun = pred * s;
        let add_s = metrics::add_s(&pred, &gt, &points).unwrap();
        prop_assert!((metrics::add_s(&spun, &gt, &points).unwrap() - add_s).abs() < 1e-9);
        let add_sym = metrics::add_sym(&pred, &gt, &points, &transforms).unwrap();
        prop_assert!((metrics::add_sym(&spun, &gt, &points, &transforms).unwrap() - add_sym).abs() < 1e-9);
        prop_assert!(add_sym <= metrics::add(&pred, &gt, &points).unwrap() + 1e-12);
        prop_assert!(add_s <= add_sym + 1e-12);
        // A ground truth spun about the axis is a perfect prediction for the symmetric metrics.
        prop_assert!(metrics::add_sym(&(gt * s), &gt, &points, &transforms).unwrap() < 1e-9);
        prop_assert!(metrics::mssd(&(gt * s), &gt, &points, &transforms).unwrap() < 1e-9);
        prop_assert!(metrics::rotation_error_sym_deg(&(gt * s), &gt, &transforms) < 1e-4);
    }

    #[test]
    fn square_prism_symmetry_makes_quarter_turns_free(
        frame in pose(),
        params in ring_params(),
        pred in pose(),
        gt in pose(),
        which in 0..4usize,
    ) {
        let points = rings(4, &params, &frame);
        let (axis, offset) = axis_of(&frame);
        let transforms = Symmetry::discrete_about(axis, offset, 4).unwrap().transformations(0.1).unwrap();
        prop_assert_eq!(transforms.len(), 4);
        let spun = pred * transforms[which];
        let add_s = metrics::add_s(&pred, &gt, &points).unwrap();
        prop_assert!((metrics::add_s(&spun, &gt, &points).unwrap() - add_s).abs() < 1e-9);
        let add_sym = metrics::add_sym(&pred, &gt, &points, &transforms).unwrap();
        prop_assert!((metrics::add_sym(&spun, &gt, &points, &transforms).unwrap() - add_sym).abs() < 1e-9);
        let mssd = metrics::mssd(&pred, &gt, &points, &transforms).unwrap();
        prop_assert!((metrics::mssd(&spun, &gt, &points, &transforms).unwrap() - mssd).abs() < 1e-9);
        let re_sym = metrics::rotation_error_sym_deg(&pred, &gt, &transforms);
        prop_assert!((metrics::rotation_error_sym_deg(&spun, &gt, &transforms) - re_sym).abs() < 1e-4);
        // An eighth turn is not a symmetry of a square: it costs something.
        let eighth = Symmetry::discrete_about(axis, offset, 8).unwrap().discrete[0];
        prop_assert!(metrics::add_sym(&(gt * eighth), &gt, &points, &transforms).unwrap() > 1e-4);
    }

    #[test]
    fn symmetric_rotation_error_never_exceeds_plain(
        pred in pose(),
        gt in pose(),
        order in 1..7u32,
        spin_about_x in any::<bool>(),
        alpha in 0.0..TAU,
    ) {
        let mut symmetry = Symmetry::discrete_about([0.0, 0.0, 1.0], [0.0; 3], order).unwrap();
        if spin_about_x {
            symmetry = symmetry.with_continuous([1.0, 0.0, 0.0], [0.0; 3]);
        }
        let transforms = symmetry.transformations(0.3).unwrap();
        let plain = metrics::rotation_error_deg(&pred, &gt);
        let sym = metrics::rotation_error_sym_deg(&pred, &gt, &transforms);
        prop_assert!(sym <= plain + 1e-9, "{} > {}", sym, plain);
        // With n-fold symmetry about z, a z rotation by any angle is within 180/n degrees of a
        // symmetric one.
        let z_spin = gt * Pose::from_axis_angle(&Vector3::z(), alpha);
        let bound = 180.0 / f64::from(order);
        prop_assert!(metrics::rotation_error_sym_deg(&z_spin, &gt, &transforms) <= bound + 1e-6);
    }
}
