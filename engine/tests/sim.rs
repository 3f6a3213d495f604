//! Simulator tests: dynamics, grasping, the six success tests (passing on the expert, failing
//! on perturbed trajectories), the experts, the replay baseline, determinism.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::sync::Arc;

use nalgebra::Vector3;
use p2pt_engine::episode::EpisodeReader;
use p2pt_engine::pose::Pose;
use p2pt_engine::sim::collect::{CollectConfig, RecordOptions, collect};
use p2pt_engine::sim::eval::{EvalConfig, RolloutOptions, evaluate, quantile, rollout, wilson_interval};
use p2pt_engine::sim::expert::{self, HOME};
use p2pt_engine::sim::policy::{ExpertPolicy, PolicySpec};
use p2pt_engine::sim::world::{Action, ToolState, default_cameras};
use p2pt_engine::sim::{SimAssets, SimConfig, SimError, TaskInstance, TaskKind, Thresholds, World};

fn assets() -> Arc<SimAssets> {
    SimAssets::load().unwrap()
}

fn no_cameras() -> SimConfig {
    SimConfig {
        cameras: Vec::new(),
        ..SimConfig::default()
    }
}

fn instance(assets: &SimAssets, task: TaskKind, seed: u64) -> TaskInstance {
    let tool = assets.tool(task.tool()).unwrap();
    TaskInstance::generate(task, seed, tool, &Thresholds::shipped().unwrap()).unwrap()
}

/// Runs the expert's plan open loop; `slip` (a rotation about the grasp centre) is applied
/// once, a few steps after the first grasp. Returns the final status and the world.
fn run_plan(assets: &Arc<SimAssets>, task: TaskKind, seed: u64, slip: Option<Pose>) -> (bool, String, World) {
    let instance = instance(assets, task, seed);
    let plan = expert::plan(assets, &instance, 30.0).unwrap();
    let mut world = World::new(assets.clone(), no_cameras(), instance, HOME).unwrap();
    let mut held_steps = 0;
    let mut slipped = false;
    for step in &plan.steps {
        world.step(&step.action).unwrap();
        if world.state().holding {
            held_steps += 1;
        }
        if let (Some(rotation), false) = (&slip, slipped)
            && held_steps == 10
        {
            assert!(world.slip(rotation));
            slipped = true;
        }
    }
    let status = world.status();
    (status.success, status.message, world)
}

/// One normal and one awkward-start seed per task.
fn seeds(assets: &SimAssets, task: TaskKind) -> [u64; 2] {
    let normal = (0..100).find(|&s| !instance(assets, task, s).awkward_start).unwrap();
    let awkward = (0..100).find(|&s| instance(assets, task, s).awkward_start).unwrap();
    [normal, awkward]
}

#[test]
fn the_control_rate_is_kept_exactly_and_a_ramp_is_followed_at_a_steady_speed() {
    // 500 Hz physics under 30 Hz control: periods of 17 equal substeps, exactly 1/30 s each.
    let assets = assets();
    let mut world = World::new(assets.clone(), no_cameras(), instance(&assets, TaskKind::Cup, 0), HOME).unwrap();
    let hold = Action {
        joint_targets: HOME,
        gripper: 0.1,
    };
    for step in 1..=300_u32 {
        world.step(&hold).unwrap();
        let t = world.state().t;
        assert!((t - f64::from(step) / 30.0).abs() < 1e-9, "step {step}: t = {t}");
    }
    assert_eq!(world.counters().substeps, 300 * 17, "substeps of at most 2 ms");
    // A steady ramp of targets (0.3 rad/s on the base joint) is followed at a steady speed,
    // each period reaching its target at its end.
    let mut target = HOME;
    let mut speeds = Vec::new();
    for _ in 0..120 {
        target[0] += 0.3 / 30.0;
        world
            .step(&Action {
                joint_targets: target,
                gripper: 0.1,
            })
            .unwrap();
        speeds.push(world.state().qd[0]);
    }
    for (k, v) in speeds.iter().enumerate().skip(30) {
        assert!((v - 0.3).abs() < 0.003, "step {k}: base joint at {v} rad/s");
    }
    let lag = target[0] - world.state().q[0];
    assert!(lag.abs() < 1e-3, "{lag} rad behind the target");
}

#[test]
fn thresholds_file_parses_and_bad_values_name_the_field() {
    let t = Thresholds::shipped().unwrap();
    assert_eq!(t.hammer.face_normal_max_deg, 15.0);
    assert_eq!(t.hammer.impact_speed_min, 0.3);
    assert_eq!(t.cup.pour_tilt_min_deg, 100.0);
    assert_eq!(t.brush.pushed_fraction_min, 0.8);
    assert_eq!(t.screwdriver.turn_min_deg, 180.0);
    assert_eq!(t.knife.blade_plane_max_deg, 10.0);
    assert_eq!(t.spoon.hold_s, 0.5);
    let text = p2pt_engine::sim::task::DEFAULT_THRESHOLDS_TOML.replace("tip_max = 0.005", "tip_max = -1.0");
    let e = Thresholds::from_toml(&text, "mine.toml").unwrap_err().to_string();
    assert!(e.contains("mine.toml") && e.contains("screwdriver.tip_max"), "{e}");
    let text = p2pt_engine::sim::task::DEFAULT_THRESHOLDS_TOML.replace("hold_s = 0.5", "hold_seconds = 0.5");
    let e = Thresholds::from_toml(&text, "mine.toml").unwrap_err().to_string();
    assert!(e.contains("hold_seconds"), "{e}");
    assert!(matches!("plough".parse::<TaskKind>(), Err(SimError::UnknownTask(_))));
}

#[test]
fn every_expert_succeeds_and_perturbed_runs_fail() {
    let assets = assets();
    let about = |axis: Vector3<f64>, deg: f64| Pose::from_axis_angle(&axis, deg.to_radians());
    // The perturbations: the tool slips in the hand right after the grasp.
    let perturbations = [
        (TaskKind::Hammer, about(Vector3::x(), 45.0)), // face rotated 45° about the handle
        (TaskKind::Cup, about(Vector3::x(), 40.0)),    // cup tilted while carrying
        (TaskKind::Brush, about(Vector3::x(), 30.0)),  // bristles tilted off the table
        (TaskKind::Screwdriver, about(Vector3::y(), 12.0)), // shaft off the screw axis
        (TaskKind::Knife, about(Vector3::x(), 30.0)),  // blade out of the cut plane
        (TaskKind::Spoon, about(Vector3::x(), 60.0)),  // bowl tipped sideways
    ];
    for (task, slip) in perturbations {
        for seed in seeds(&assets, task) {
            let (ok, message, world) = run_plan(&assets, task, seed, None);
            assert!(ok, "{task} seed {seed}: expert failed: {message}");
            let c = world.counters();
            assert_eq!(c.robot_blocked, 0, "{task} seed {seed}: the arm hit something");
            assert!(c.grasps >= 1);
        }
        let seed = seeds(&assets, task)[0];
        let (ok, message, _) = run_plan(&assets, task, seed, Some(slip));
        assert!(!ok, "{task} seed {seed}: perturbed run passed: {message}");
    }
}

#[test]
fn joints_respect_speed_and_acceleration_limits_and_never_teleport() {
    let assets = assets();
    let config = no_cameras();
    let mut world = World::new(
        assets.clone(),
        config.clone(),
        instance(&assets, TaskKind::Brush, 0),
        HOME,
    )
    .unwrap();
    // A 1.5 rad jump on the base and wrist at once.
    let mut target = HOME;
    target[0] += 1.5;
    target[5] -= 1.5;
    let limits = assets.model.dof_limits();
    let mut previous = world.state();
    let mut previous_velocity = [0.0; 6];
    for _ in 0..60 {
        world
            .step(&Action {
                joint_targets: target,
                gripper: 0.14,
            })
            .unwrap();
        let now = world.state();
        let dt = now.t - previous.t;
        for i in 0..6 {
            let v = (now.q[i] - previous.q[i]) / dt;
            assert!(v.abs() <= limits[i].velocity * 1.001, "joint {i} at {v} rad/s");
            let a = (v - previous_velocity[i]) / dt;
            assert!(a.abs() <= config.joint_acceleration * 1.05, "joint {i} at {a} rad/s²");
            previous_velocity[i] = v;
        }
        previous = now;
    }
    // It gets there and stops without overshooting.
    assert!((world.state().q[0] - target[0]).abs() < 1e-3, "{:?}", world.state().q);
    assert!(world.state().qd.iter().all(|v| v.abs() < 1e-3));
}

#[test]
fn the_arm_is_stopped_by_the_table() {
    let assets = assets();
    let mut world = World::new(
        assets.clone(),
        no_cameras(),
        instance(&assets, TaskKind::Brush, 0),
        HOME,
    )
    .unwrap();
    // Drive the shoulder down until the tool flange would be well under the table top.
    let mut target = HOME;
    target[1] += 1.2;
    for _ in 0..90 {
        world
            .step(&Action {
                joint_targets: target,
                gripper: 0.14,
            })
            .unwrap();
    }
    assert!(world.counters().robot_blocked > 0);
    let state = world.state();
    let poses = assets
        .model
        .forward_kinematics(&assets.full_configuration(&state.q, state.finger))
        .unwrap();
    let env = p2pt_engine::sim::world::table_environment(assets.root_link());
    let deepest = assets
        .collider
        .environment_collisions(&poses, &env)
        .iter()
        .map(|c| c.depth)
        .fold(0.0, f64::max);
    assert!(deepest <= SimConfig::default().contact_tolerance + 1e-6, "{deepest}");
    assert!(state.tcp.translation().z > 0.0);
}

#[test]
fn closing_on_nothing_grasps_nothing_and_a_released_tool_comes_to_rest() {
    let assets = assets();
    // Close the gripper at home, far above the tool.
    let mut world = World::new(
        assets.clone(),
        no_cameras(),
        instance(&assets, TaskKind::Spoon, 1),
        HOME,
    )
    .unwrap();
    let start = world.state().tool;
    for _ in 0..30 {
        world
            .step(&Action {
                joint_targets: HOME,
                gripper: 0.0,
            })
            .unwrap();
    }
    assert_eq!(world.counters().grasps, 0);
    assert_eq!(world.state().tool, start);
    assert!(world.state().gripper_width < 0.01);
    // The expert's plan up to its first lift, then open the gripper: the tool drops onto the table.
    let instance = instance(&assets, TaskKind::Spoon, 1);
    let plan = expert::plan(&assets, &instance, 30.0).unwrap();
    let mut world = World::new(assets.clone(), no_cameras(), instance, HOME).unwrap();
    let mut last = None;
    for step in plan
        .steps
        .iter()
        .take_while(|s| s.phase != "to_container" && s.phase != "carry_to_staging")
    {
        world.step(&step.action).unwrap();
        last = Some(step.action);
    }
    assert!(world.state().holding);
    let lifted = world.state().tool.translation().z;
    assert!(lifted > 0.1, "{lifted}");
    let mut open = last.unwrap();
    open.gripper = 0.14;
    for _ in 0..30 {
        world.step(&open).unwrap();
    }
    assert_eq!(world.tool_state(), ToolState::Resting);
    let tool = world.tool();
    let lowest = tool
        .mesh
        .vertices
        .iter()
        .map(|v| world.state().tool.transform_point(v).z)
        .fold(f64::INFINITY, f64::min);
    assert!(lowest.abs() < 1e-6, "lowest point {lowest}");
    // It lies at rest: upright like its rest pose (bowl up).
    let up = world.state().tool.transform_vector(&Vector3::z());
    assert!(up.z > 0.99, "{up:?}");
}

#[test]
fn rendered_views_show_robot_and_tool() {
    let assets = assets();
    let config = SimConfig {
        cameras: default_cameras(160, 120),
        ..SimConfig::default()
    };
    let mut world = World::new(assets.clone(), config, instance(&assets, TaskKind::Hammer, 0), HOME).unwrap();
    let views = world.render().unwrap();
    assert_eq!(views.len(), 2);
    for (name, camera, frame) in &views {
        assert_eq!(camera.intrinsics.width, 160);
        let tool = frame.count_instance(p2pt_engine::sim::world::TOOL_INSTANCE);
        let robot: usize = (0..20)
            .map(|k| frame.count_instance(p2pt_engine::sim::world::ROBOT_INSTANCE + k))
            .sum();
        assert!(tool > 5, "{name}: tool {tool} px");
        assert!(robot > 200, "{name}: robot {robot} px");
        let depth_hits = frame.depth().iter().filter(|d| **d > 0.0).count();
        assert!(depth_hits > 160 * 120 / 2, "{name}: {depth_hits}");
    }
}

#[test]
fn same_seed_same_bytes_and_replay_reproduces_the_demo() {
    let assets = assets();
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    let config = |seed| CollectConfig {
        task: TaskKind::Knife,
        episodes: 2,
        seed,
        sim: SimConfig {
            cameras: default_cameras(64, 48),
            ..SimConfig::default()
        },
        thresholds: Thresholds::shipped().unwrap(),
        record: RecordOptions::default(),
        keep_failures: true,
    };
    let progress = p2pt_engine::progress::NoProgress;
    let a = collect(&assets, &config(3), dirs[0].path(), &progress).unwrap();
    let b = collect(&assets, &config(3), dirs[1].path(), &progress).unwrap();
    assert_eq!(a.files.len(), 2);
    assert_eq!(a.succeeded, 2, "{:?}", a.failures);
    for (x, y) in a.files.iter().zip(&b.files) {
        assert_eq!(x.file_name(), y.file_name());
        assert!(
            std::fs::read(x).unwrap() == std::fs::read(y).unwrap(),
            "{} differs",
            x.display()
        );
    }
    // The episode has both views, depth, joints, gripper, actions, chunks and the pose.
    let reader = EpisodeReader::open(&a.files[0]).unwrap();
    let topics = reader.topics();
    for t in [
        "/camera/front/image",
        "/camera/side/image",
        "/camera/front/depth",
        "/camera/side/calibration",
        "/robot/joint_state",
        "/robot/gripper",
        "/action",
        "/action/chunk",
        "/tool/pose_ground_truth",
    ] {
        assert!(topics.iter().any(|x| x == t), "{t} missing from {topics:?}");
    }
    assert_eq!(reader.meta().seed, Some(3));
    assert_eq!(reader.meta().instruction, TaskKind::Knife.instruction());
    // Another seed gives another file.
    let other = tempfile::tempdir().unwrap();
    let c = collect(&assets, &config(4), other.path(), &progress).unwrap();
    assert!(std::fs::read(&c.files[0]).unwrap() != std::fs::read(&a.files[0]).unwrap());

    // Replaying the nearest demo on a seed it was recorded from succeeds.
    let spec: PolicySpec = format!("replay:{}", dirs[0].path().display()).parse().unwrap();
    let factory = spec.factory(&assets, 30.0, false).unwrap();
    let mut policy = factory.make();
    let mut world = World::new(
        assets.clone(),
        no_cameras(),
        instance(&assets, TaskKind::Knife, 3),
        HOME,
    )
    .unwrap();
    let result = rollout(&mut world, policy.as_mut(), &RolloutOptions::default(), None).unwrap();
    assert!(result.success, "{}", result.message);
    assert!("replay:".parse::<PolicySpec>().is_err());
}

#[test]
fn evaluation_reports_rates_intervals_and_latencies() {
    let assets = assets();
    let config = EvalConfig {
        tasks: vec![TaskKind::Brush, TaskKind::Spoon],
        trials: 2,
        seed: 7,
        sim: no_cameras(),
        thresholds: Thresholds::shipped().unwrap(),
        rollout: RolloutOptions::default(),
        save_trials: 0,
        save_dir: None,
    };
    let factory = PolicySpec::Expert.factory(&assets, 30.0, false).unwrap();
    let report = evaluate(&assets, &factory, &config, &p2pt_engine::progress::NoProgress).unwrap();
    assert_eq!(report.tasks.len(), 2);
    assert_eq!(report.trials.len(), 4);
    assert!((report.average - 1.0).abs() < 1e-12, "{}", report.table());
    assert!(report.execution_rate_hz > 0.0 && report.step_latency_p99_ms >= report.step_latency_p50_ms);
    let table = report.table();
    assert!(
        table.contains("| method | brush | spoon | average | execution rate |"),
        "{table}"
    );
    assert!(
        table.contains("| expert | 100% (2/2) | 100% (2/2) | 100.0% |"),
        "{table}"
    );
    // The expert policy serves its plan in 64-step chunks.
    let mut policy = ExpertPolicy::new(assets.clone(), 30.0);
    let instance = instance(&assets, TaskKind::Brush, 7);
    p2pt_engine::sim::policy::Policy::reset(&mut policy, &instance).unwrap();
    assert!(policy.plan().unwrap().steps.len() > 100);
}

#[test]
fn wilson_interval_and_quantiles_match_reference_values() {
    // Reference: statsmodels proportion_confint(45, 50, method="wilson") = (0.7864, 0.9565).
    let (lo, hi) = wilson_interval(45, 50);
    assert!((lo - 0.7864).abs() < 1e-4 && (hi - 0.9565).abs() < 1e-4, "{lo} {hi}");
    let (lo, hi) = wilson_interval(0, 10);
    assert!(lo == 0.0 && (hi - 0.2775).abs() < 1e-4, "{lo} {hi}");
    assert_eq!(quantile(&[3.0, 1.0, 2.0, 4.0], 0.5), 2.5);
    assert_eq!(quantile(&[1.0, 2.0], 1.0), 2.0);
    assert!(quantile(&[], 0.5).is_nan());
}

#[test]
#[ignore = "slow: cargo test --release -p p2pt-engine --test sim -- --ignored --nocapture"]
fn expert_success_over_many_seeds() {
    let assets = assets();
    let n: u64 = std::env::var("P2PT_PROBE_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let only = std::env::var("P2PT_PROBE_TASK").ok();
    for task in TaskKind::ALL {
        if only.as_deref().is_some_and(|o| o != task.name()) {
            continue;
        }
        let mut ok = 0;
        for seed in 0..n {
            let mut world = World::new(assets.clone(), no_cameras(), instance(&assets, task, seed), HOME).unwrap();
            let mut policy = ExpertPolicy::new(assets.clone(), 30.0);
            let options = RolloutOptions {
                max_seconds: 60.0,
                stop_after_success_s: None,
            };
            match rollout(&mut world, &mut policy, &options, None) {
                Ok(r) if r.success => ok += 1,
                Ok(r) => println!("{task} seed {seed}: FAIL {} {:?}", r.message, r.counters),
                Err(e) => println!("{task} seed {seed}: ERROR {e}"),
            }
        }
        println!("{task}: {ok}/{n}");
    }
}
