//! Robot model tests: the generated UR10e description, FK against the DH table, closed-form and
//! DLS IK round trips, the official ROS description as a cross-check, collisions, bad input.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use p2pt_engine::collision::{CollisionFilter, Environment, RobotCollider};
use p2pt_engine::pose::Pose;
use p2pt_engine::robot::gripper::Robotiq2F140;
use p2pt_engine::robot::ik::{DlsSolver, IkError};
use p2pt_engine::robot::ur::{UrIk, UrParams};
use p2pt_engine::robot::{RobotError, RobotModel, SerialChain, ur10e};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets")
}

fn model() -> RobotModel {
    RobotModel::from_urdf_file(assets().join("robots/ur10e/ur10e_2f140.urdf")).unwrap()
}

fn random_q(rng: &mut ChaCha8Rng) -> [f64; 6] {
    let limits = UrParams::UR10E.position_limit;
    std::array::from_fn(|i| rng.random_range(-limits[i]..limits[i]))
}

#[test]
fn committed_urdfs_match_the_generator() {
    for (name, text) in ur10e::generated_files().unwrap() {
        let path = assets().join("robots/ur10e").join(name);
        if std::env::var_os("P2PT_BLESS").is_some() {
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(&path, &text).unwrap();
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            committed == text,
            "{} is out of date: run `p2pt robot write-urdf` (or this test with P2PT_BLESS=1)",
            path.display()
        );
    }
}

#[test]
fn model_structure() {
    let m = model();
    assert_eq!(m.links[m.root].name, "base");
    // 6 arm joints + the gripper's driven joint; the 5 mimics are derived.
    assert_eq!(
        m.dof_names(),
        [
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint",
            "finger_joint"
        ]
    );
    assert_eq!(m.joints.iter().filter(|j| j.mimic.is_some()).count(), 5);
    let limits = m.dof_limits();
    for (i, l) in limits.iter().take(6).enumerate() {
        let expected = if i == 2 { PI } else { 2.0 * PI };
        assert!((l.upper - expected).abs() < 1e-12 && (l.lower + expected).abs() < 1e-12);
        let speed: f64 = if i < 2 { 120.0 } else { 180.0 };
        assert!((l.velocity - speed.to_radians()).abs() < 1e-12);
    }
    assert!((limits[6].upper - 0.7).abs() < 1e-12);
    // Published UR10e mass is 33.5 kg (with the base); the 2F-140 1.025 kg.
    assert!((m.total_mass() - (33.1 + 1.025)).abs() < 1.5, "mass {}", m.total_mass());
}

#[test]
fn fk_matches_the_dh_table() {
    let m = model();
    let chain = SerialChain::new(&m, "base", "tool0").unwrap();
    let p = UrParams::UR10E;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..1000 {
        let q = random_q(&mut rng);
        let dh = p.forward_kinematics(&q);
        let urdf = chain.forward_kinematics(&q).unwrap();
        assert!(dh.translation_distance(&urdf) <= 1e-9, "q {q:?}");
        assert!((dh.matrix() - urdf.matrix()).abs().max() <= 1e-9);
        // The whole-tree FK agrees with the chain.
        let mut full = q.to_vec();
        full.push(0.3);
        let tree = m.link_pose(&full, "tool0").unwrap();
        assert!(tree.translation_distance(&urdf) <= 1e-12);
    }
    // Zero configuration: the arm stretches along -x (UR convention).
    let t = p.forward_kinematics(&[0.0; 6]).translation();
    assert!((t - Vector3::new(-0.6127 - 0.57155, -0.17415 - 0.11655, 0.1807 - 0.11985)).norm() < 1e-12);
}

#[test]
fn closed_form_ik_round_trips() {
    let ik = UrIk::new(UrParams::UR10E);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let n = 10_000;
    let mut solved = 0;
    let mut nearest_is_original = 0;
    for _ in 0..n {
        let q = random_q(&mut rng);
        let target = ik.forward_kinematics(&q);
        let solutions = ik.solve_all(&target, &q);
        let ok: Vec<_> = solutions
            .iter()
            .filter(|s| {
                let reached = ik.forward_kinematics(&s.q);
                reached.translation_distance(&target) <= 1e-6
                    && reached.rotation_distance_deg(&target).to_radians() <= 1e-6
                    && UrParams::UR10E.within_limits(&s.q, 1e-9)
            })
            .collect();
        if !ok.is_empty() {
            solved += 1;
        }
        if let Some(first) = solutions.first()
            && first.q.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-6)
        {
            nearest_is_original += 1;
        }
    }
    let rate = solved as f64 / n as f64;
    eprintln!("closed-form IK: {solved}/{n} solved, nearest = original for {nearest_is_original}/{n}");
    assert!(rate >= 0.999, "solved {solved}/{n}");
    // With the original as seed, the nearest solution is the original itself.
    assert!(
        nearest_is_original as f64 / n as f64 >= 0.999,
        "{nearest_is_original}/{n}"
    );
}

#[test]
fn closed_form_ik_has_eight_branches_and_handles_singularities() {
    let ik = UrIk::new(UrParams::UR10E);
    // Most reachable poses have all 8 branches within the limits (the rest lose some to
    // the elbow's reach); every solution reaches the target.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut with_eight = 0;
    for _ in 0..1000 {
        let q = random_q(&mut rng);
        let target = ik.forward_kinematics(&q);
        let all = ik.solve_all(&target, &q);
        let mut branches: Vec<_> = all
            .iter()
            .map(|s| (s.branch.shoulder_left, s.branch.wrist_up, s.branch.elbow_up))
            .collect();
        branches.sort();
        branches.dedup();
        assert_eq!(branches.len(), all.len(), "duplicate branches {all:?}");
        for s in &all {
            let reached = ik.forward_kinematics(&s.q);
            assert!(reached.translation_distance(&target) < 1e-9 && reached.rotation_distance_deg(&target) < 1e-6);
        }
        if all.len() == 8 {
            with_eight += 1;
        }
    }
    assert!(with_eight > 700, "{with_eight}/1000 poses with 8 solutions");
    // Wrist singularity (θ5 = 0): θ6 comes from the seed and the pose is still reached.
    let singular = [0.3, -1.0, 1.2, -0.5, 0.0, 0.7];
    let target = ik.forward_kinematics(&singular);
    let s = ik.solve_nearest(&target, &singular).unwrap();
    assert!(ik.forward_kinematics(&s.q).translation_distance(&target) < 1e-9);
    assert!(ik.forward_kinematics(&s.q).rotation_distance_deg(&target) < 1e-6);
    // Shoulder singularity: wrist centre at the edge of the d4 cylinder (both θ1 branches merge).
    let edge = [0.0, -PI / 2.0, 0.0, -PI / 2.0, PI / 2.0, 0.0];
    let target = ik.forward_kinematics(&edge);
    let s = ik.solve_nearest(&target, &edge).unwrap();
    assert!(ik.forward_kinematics(&s.q).translation_distance(&target) < 1e-6);
}

#[test]
fn closed_form_ik_with_tcp_offset() {
    let gripper = Robotiq2F140::default();
    let tool0_from_tcp = Pose::from_translation(0.0, 0.0, gripper.tcp_height());
    let ik = UrIk::with_tcp(UrParams::UR10E, tool0_from_tcp);
    let m = model();
    let chain = SerialChain::new(&m, "base", "tcp").unwrap();
    let q = [1.0, -0.8, 1.3, -2.0, -1.5, 0.4];
    // The URDF's tcp frame and the IK's TCP offset agree (the fingers do not move the tcp frame).
    assert_eq!(chain.dof(), 6);
    let target = chain.forward_kinematics(&q).unwrap();
    assert!(target.translation_distance(&ik.forward_kinematics(&q)) < 1e-12);
    let s = ik.solve_nearest(&target, &[0.0; 6]).unwrap();
    assert!(ik.forward_kinematics(&s.q).translation_distance(&target) < 1e-9);
}

#[test]
fn unreachable_targets_are_errors() {
    let ik = UrIk::new(UrParams::UR10E);
    let far = Pose::from_translation(2.5, 0.0, 0.5);
    match ik.solve_nearest(&far, &[0.0; 6]) {
        Err(IkError::Unreachable { detail, .. }) => assert!(detail.contains("no closed-form branch"), "{detail}"),
        other => panic!("expected unreachable, got {other:?}"),
    }
    // Inside the d4 cylinder around the base axis is unreachable too.
    let inside = Pose::from_translation(0.0, 0.0, 0.4);
    assert!(ik.solve_nearest(&inside, &[0.0; 6]).is_err());
    let nan = Pose::from_translation(f64::NAN, 0.0, 0.0);
    assert!(matches!(ik.solve_nearest(&nan, &[0.0; 6]), Err(IkError::NotFinite)));
    let m = model();
    let chain = SerialChain::new(&m, "base", "tool0").unwrap();
    let err = DlsSolver {
        restarts: 2,
        ..Default::default()
    }
    .solve(&chain, &far, &[0.0; 6]);
    assert!(matches!(err, Err(IkError::Unreachable { .. })));
}

#[test]
fn dls_ik_round_trips() {
    let m = model();
    let chain = SerialChain::new(&m, "base", "tool0").unwrap();
    let solver = DlsSolver::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let n = 200;
    let mut solved = 0;
    for _ in 0..n {
        let q = random_q(&mut rng);
        let target = chain.forward_kinematics(&q).unwrap();
        // Seed: a perturbation of the answer, as in tracking.
        let seed: Vec<f64> = q.iter().map(|v| v + rng.random_range(-0.3..0.3)).collect();
        if let Ok(s) = solver.solve(&chain, &target, &seed) {
            let reached = chain.forward_kinematics(&s.q).unwrap();
            assert!(reached.translation_distance(&target) <= 1e-6);
            assert!(chain.within_limits(&s.q, 1e-9));
            solved += 1;
        }
    }
    assert!(solved as f64 >= 0.99 * n as f64, "{solved}/{n}");
}

#[test]
fn jacobian_matches_finite_differences() {
    let m = model();
    let chain = SerialChain::new(&m, "base", "tcp").unwrap();
    let q = vec![0.3, -1.1, 1.4, -0.7, 1.9, 0.5, 0.2];
    let q = chain.from_model_positions(&q);
    let j = chain.jacobian(&q).unwrap();
    let h = 1e-6;
    for c in 0..chain.dof() {
        let mut qp = q.clone();
        let mut qm = q.clone();
        qp[c] += h;
        qm[c] -= h;
        let (pp, pm) = (
            chain.forward_kinematics(&qp).unwrap(),
            chain.forward_kinematics(&qm).unwrap(),
        );
        let v = (pp.translation() - pm.translation()) / (2.0 * h);
        let w = (pp.rotation() * pm.rotation().inverse()).scaled_axis() / (2.0 * h);
        for r in 0..3 {
            assert!((j[(r, c)] - v[r]).abs() < 1e-6, "col {c} row {r}");
            assert!((j[(r + 3, c)] - w[r]).abs() < 1e-6, "col {c} row {}", r + 3);
        }
    }
}

#[test]
fn limits_and_speed_checks() {
    let m = model();
    let mut q = m.neutral_positions();
    assert!(m.check_limits(&q).is_ok());
    q[2] = 3.3; // elbow beyond ±π
    match m.check_limits(&q) {
        Err(RobotError::OutOfLimits { joint, .. }) => assert_eq!(joint, "elbow_joint"),
        other => panic!("{other:?}"),
    }
    let from = m.neutral_positions();
    let mut to = from.clone();
    to[0] = 0.1; // 0.1 rad in 1/30 s = 3 rad/s > 120°/s
    match m.check_speed(&from, &to, 1.0 / 30.0) {
        Err(RobotError::TooFast { joint, .. }) => assert_eq!(joint, "shoulder_pan_joint"),
        other => panic!("{other:?}"),
    }
    to[0] = 0.05; // 1.5 rad/s < 2.09 rad/s
    assert!(m.check_speed(&from, &to, 1.0 / 30.0).is_ok());
    assert!(matches!(
        m.check_dof(&[0.0; 3]),
        Err(RobotError::WrongDof {
            expected: 7,
            got: 3,
            ..
        })
    ));
    let mut bad = m.neutral_positions();
    bad[1] = f64::NAN;
    assert!(matches!(m.check_dof(&bad), Err(RobotError::NotFinite { .. })));
}

fn collider(m: &RobotModel) -> RobotCollider {
    RobotCollider::new(m, &CollisionFilter::ur10e_2f140()).unwrap()
}

fn table() -> Environment {
    Environment::default().with_table(0.0, [0.0, 0.0], [3.0, 3.0], "base")
}

#[test]
fn known_free_and_colliding_configurations() {
    let m = model();
    let c = collider(&m);
    assert!(c.checked_pairs().len() > 10);
    // No adjacent pair is checked.
    assert!(!c.checked_pairs().contains(&("upper_arm_link", "forearm_link")));
    let env = table();
    let at = |q: [f64; 7]| m.forward_kinematics(&q).unwrap();
    // Free: the home pose and a working pose above the table.
    for q in [
        [0.0, -1.57, 1.57, -1.57, -1.57, 0.0, 0.0],
        [1.0, -1.2, 1.5, -1.9, -1.57, 0.3, 0.3],
    ] {
        let poses = at(q);
        assert!(
            c.self_collisions(&poses).is_empty(),
            "{q:?}: {:?}",
            c.self_collisions(&poses)
        );
        assert!(c.environment_collisions(&poses, &env).is_empty(), "{q:?}");
        assert!(c.min_distance(&poses, &env).unwrap().distance > 0.01);
    }
    // Elbow folded back: the wrist runs into the upper arm / shoulder.
    let folded = at([0.0, -1.57, 3.1, 0.0, 0.0, 0.0, 0.0]);
    assert!(!c.self_collisions(&folded).is_empty());
    assert!(c.in_self_collision(&folded));
    // The zero pose puts the wrist 6 cm above the base plane: the gripper's fingers are in the table.
    assert!(
        c.environment_collisions(&at([0.0; 7]), &env)
            .iter()
            .any(|h| h.a.contains("knuckle"))
    );
    // Shoulder lifted downwards: the arm goes through the table.
    let down = at([0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let hits = c.environment_collisions(&down, &env);
    assert!(hits.iter().any(|h| h.b == "table"), "{hits:?}");
    // The clearance shrinks as the flange approaches the table.
    let high = c
        .min_distance(&at([0.0, -1.57, 1.57, -1.57, -1.57, 0.0, 0.0]), &env)
        .unwrap();
    let low = c
        .min_distance(&at([0.0, -0.6, 1.9, -2.9, -1.57, 0.0, 0.0]), &env)
        .unwrap();
    assert!(low.distance < high.distance, "{low:?} {high:?}");
}

#[test]
fn gripper_linkage_in_the_urdf() {
    let m = model();
    let g = Robotiq2F140::default();
    let pads = |theta: f64| {
        let mut q = vec![0.0; 7];
        q[6] = theta;
        let poses = m.forward_kinematics(&q).unwrap();
        let l = poses.0[m.link_id("left_inner_finger").unwrap()];
        let r = poses.0[m.link_id("right_inner_finger").unwrap()];
        let base = poses.0[m.link_id("gripper_base_link").unwrap()];
        (base.inverse() * l, base.inverse() * r)
    };
    for theta in [0.0, 0.2, 0.45, 0.7] {
        let (l, r) = pads(theta);
        // Fingers stay parallel to the base (the parallelogram's counter-rotation).
        assert!(l.rotation_distance_deg(&Pose::identity()) < 1e-9);
        // Finger-frame separation minus both pad insets is the opening.
        let sep = (r.translation().y - l.translation().y) - 2.0 * g.pad_inset();
        assert!(
            (sep - g.width_at(theta)).abs() < 1e-9,
            "theta {theta}: {sep} vs {}",
            g.width_at(theta)
        );
        // Mirror symmetric.
        assert!((l.translation().y + r.translation().y).abs() < 1e-12);
        // The inner knuckle tip closes the loop at the finger's hinge offset.
        let mut q = vec![0.0; 7];
        q[6] = theta;
        let poses = m.forward_kinematics(&q).unwrap();
        let base = poses.0[m.link_id("gripper_base_link").unwrap()];
        let inner = base.inverse() * poses.0[m.link_id("left_inner_knuckle").unwrap()];
        let tip = inner.transform_point(&nalgebra::Point3::new(0.0, 0.0, g.knuckle_length));
        let expected = l.transform_point(&nalgebra::Point3::new(
            0.0,
            g.outer_pivot[0] - g.inner_pivot[0],
            g.inner_pivot[1] - g.outer_pivot[1],
        ));
        assert!((tip - expected).norm() < 1e-9);
    }
}

#[test]
fn joint_states_of_the_arm_only_get_the_finger() {
    let m = model();
    let arm = [0.1, -1.2, 1.3, -0.4, 1.5, 0.6];
    // The arm alone: the finger goes to the driven joint.
    let q = m.complete_configuration(&arm, 0.3);
    assert_eq!(q.len(), m.dof());
    assert_eq!(&q[..6], &arm);
    assert_eq!(q[m.dof_index("finger_joint").unwrap()], 0.3);
    // A full state is kept as it is (and anything beyond the model's DoFs dropped).
    let full = [0.1, -1.2, 1.3, -0.4, 1.5, 0.6, 0.5, 9.0];
    assert_eq!(m.complete_configuration(&full, 0.3), full[..7].to_vec());
    // Too short to be the arm: left short, so forward kinematics refuses it.
    let short = m.complete_configuration(&arm[..4], 0.3);
    assert_eq!(short.len(), 4);
    assert!(m.forward_kinematics(&short).is_err());
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn bad_urdfs_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    // Unreadable.
    let missing = dir.path().join("nope.urdf");
    let e = RobotModel::from_urdf_file(&missing).unwrap_err();
    assert!(
        matches!(e, RobotError::Io { .. }) && e.to_string().contains("nope.urdf"),
        "{e}"
    );
    // Not XML.
    let p = write(dir.path(), "garbage.urdf", "this is not xml <<<");
    let e = RobotModel::from_urdf_file(&p).unwrap_err();
    assert!(
        matches!(e, RobotError::Parse { .. }) && e.to_string().contains("garbage.urdf"),
        "{e}"
    );
    // A joint naming a missing parent.
    let p = write(
        dir.path(),
        "orphan.urdf",
        r#"<robot name="r"><link name="a"/><link name="b"/>
           <joint name="j" type="revolute"><parent link="ghost"/><child link="b"/>
           <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#,
    );
    let e = RobotModel::from_urdf_file(&p).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("'j'") && msg.contains("'ghost'") && msg.contains("orphan.urdf"),
        "{msg}"
    );
    // Missing mesh, named with where it was looked for.
    let p = write(
        dir.path(),
        "mesh.urdf",
        r#"<robot name="r"><link name="a"><visual><geometry><mesh filename="meshes/arm.stl"/></geometry></visual></link></robot>"#,
    );
    let e = RobotModel::from_urdf_file(&p).unwrap_err();
    assert!(
        matches!(e, RobotError::MissingMesh { .. }) && e.to_string().contains("meshes/arm.stl"),
        "{e}"
    );
    // Two roots; unsupported joint type; mimic of an unknown joint; a cycle of mimics.
    let cases = [
        (
            r#"<robot name="r"><link name="a"/><link name="b"/></robot>"#,
            "several root links",
        ),
        (
            r#"<robot name="r"><link name="a"/><link name="b"/><joint name="f" type="floating"><parent link="a"/><child link="b"/></joint></robot>"#,
            "not supported",
        ),
        (
            r#"<robot name="r"><link name="a"/><link name="b"/><joint name="m" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="nobody"/></joint></robot>"#,
            "'nobody'",
        ),
        (
            r#"<robot name="r"><link name="a"/><link name="b"/><joint name="z" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#,
            "zero or non-finite axis",
        ),
    ];
    for (i, (text, needle)) in cases.iter().enumerate() {
        let p = write(dir.path(), &format!("case{i}.urdf"), text);
        let e = RobotModel::from_urdf_file(&p).unwrap_err();
        assert!(e.to_string().contains(needle), "case {i}: {e}");
    }
}

#[test]
fn general_trees_with_prismatic_continuous_and_mimic_joints() {
    let text = r#"<robot name="gantry">
      <link name="world"/><link name="carriage"/><link name="spindle"/><link name="finger_a"/><link name="finger_b"/>
      <joint name="slide" type="prismatic"><parent link="world"/><child link="carriage"/>
        <origin xyz="0 0 1"/><axis xyz="1 0 0"/><limit lower="-0.5" upper="0.5" effort="10" velocity="1"/></joint>
      <joint name="spin" type="continuous"><parent link="carriage"/><child link="spindle"/><axis xyz="0 0 1"/></joint>
      <joint name="a" type="prismatic"><parent link="spindle"/><child link="finger_a"/><origin xyz="0.1 0 0"/>
        <axis xyz="0 1 0"/><limit lower="0" upper="0.05" effort="1" velocity="1"/></joint>
      <joint name="b" type="prismatic"><parent link="spindle"/><child link="finger_b"/><origin xyz="0.1 0 0"/>
        <axis xyz="0 1 0"/><limit lower="-0.05" upper="0" effort="1" velocity="1"/><mimic joint="a" multiplier="-1"/></joint>
    </robot>"#;
    let m = RobotModel::from_urdf_str(text).unwrap();
    assert_eq!(m.dof_names(), ["slide", "spin", "a"]);
    let poses = m.forward_kinematics(&[0.2, PI / 2.0, 0.03]).unwrap();
    let a = poses.0[m.link_id("finger_a").unwrap()].translation();
    let b = poses.0[m.link_id("finger_b").unwrap()].translation();
    // slide 0.2 along x, spin 90°: the fingers' +y axis now points along -x.
    assert!((a - Vector3::new(0.2 - 0.03, 0.1, 1.0)).norm() < 1e-12, "{a}");
    assert!((b - Vector3::new(0.2 + 0.03, 0.1, 1.0)).norm() < 1e-12, "{b}");
    let chain = SerialChain::new(&m, "world", "finger_a").unwrap();
    let target = chain.forward_kinematics(&[0.1, 0.4, 0.02]).unwrap();
    let s = DlsSolver::default().solve(&chain, &target, &[0.0, 0.0, 0.0]).unwrap();
    assert!(chain.forward_kinematics(&s.q).unwrap().translation_distance(&target) < 1e-8);
    assert!(SerialChain::new(&m, "finger_a", "world").is_err());
}

/// The official ROS description (../shared/reference), when present, must agree with ours.
#[test]
fn official_ur10e_description_matches() {
    let reference = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference/ur10e/urdf/ur10e.urdf");
    if !reference.exists() {
        eprintln!("skipping: {} is absent", reference.display());
        return;
    }
    // Its package:// mesh URIs resolve through package.xml, and every mesh exists.
    let official = RobotModel::from_urdf_file(&reference).unwrap();
    let base_link_from_tool0 = SerialChain::new(&official, "base_link", "tool0").unwrap();
    let base_link_from_base = SerialChain::new(&official, "base_link", "base").unwrap();
    let base_from_base_link = base_link_from_base.forward_kinematics(&[]).unwrap().inverse();
    let ours = model();
    let chain = SerialChain::new(&ours, "base", "tool0").unwrap();
    assert_eq!(base_link_from_tool0.dof_names(), chain.dof_names());
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..500 {
        let q = random_q(&mut rng);
        let theirs = base_from_base_link * base_link_from_tool0.forward_kinematics(&q).unwrap();
        let mine = chain.forward_kinematics(&q).unwrap();
        assert!(
            theirs.translation_distance(&mine) < 1e-6,
            "q {q:?}: {} m",
            theirs.translation_distance(&mine)
        );
        assert!(theirs.rotation_distance_deg(&mine) < 1e-5);
    }
    // Same limits.
    for (a, b) in official.dof_limits().iter().zip(ours.dof_limits()) {
        assert!(
            (a.upper - b.upper).abs() < 1e-6 && (a.velocity - b.velocity).abs() < 1e-3,
            "{a:?} {b:?}"
        );
    }
    // Their collision meshes load and give a collider.
    let c = RobotCollider::new(&official, &CollisionFilter::default()).unwrap();
    let poses = official
        .forward_kinematics(&[0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
        .unwrap();
    assert!(c.self_collisions(&poses).is_empty());
}

/// The official Robotiq 2F-140 description has the same joint structure as ours.
#[test]
fn official_2f140_description_matches_structure() {
    let reference = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/reference/robotiq/robotiq_2f_140_gripper_visualization/urdf/robotiq_arg2f_140_model.urdf");
    if !reference.exists() {
        eprintln!("skipping: {} is absent", reference.display());
        return;
    }
    let official = RobotModel::from_urdf_file(&reference).unwrap();
    assert_eq!(official.dof_names(), ["finger_joint"]);
    assert_eq!(official.joints.iter().filter(|j| j.mimic.is_some()).count(), 5);
    let ours = model();
    let limit = official.dof_limits()[0];
    assert!((limit.upper - ours.dof_limits()[6].upper).abs() < 1e-9);
}
