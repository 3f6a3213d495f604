//! Teleoperation: the UR10e's Jacobian, the safety layer (limits, workspace, collisions,
//! watchdog, e-stop, robot safety states), the keyboard controller and the recording workflow.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::sync::{Arc, OnceLock};

use p2pt_engine::collision::Environment;
use p2pt_engine::episode::dataset::Dataset;
use p2pt_engine::episode::{EpisodeReader, Record};
use p2pt_engine::sim::collect::RecordOptions;
use p2pt_engine::sim::expert::HOME;
use p2pt_engine::sim::world::{instance_environment, table_environment};
use p2pt_engine::sim::{SimAssets, SimConfig, TaskInstance, TaskKind, Thresholds};
use p2pt_engine::teleop::session::DISCARDED_DIR;
use p2pt_engine::teleop::{
    DriverState, JointCommand, KeyState, Limit, Phase, RobotMode, SafetyConfig, SafetyLayer, SafetyStatus, SimTeleop,
    SimTeleopConfig, TeleopConfig, TeleopController, TeleopInput, TeleopKey, Transition, TwistFrame, Workflow,
    WorkflowCommand, WorkflowConfig,
};
use proptest::prelude::*;

fn assets() -> Arc<SimAssets> {
    static ASSETS: OnceLock<Arc<SimAssets>> = OnceLock::new();
    ASSETS.get_or_init(|| SimAssets::load().unwrap()).clone()
}

const DT: f64 = 1.0 / 30.0;

fn state_at(assets: &SimAssets, q: [f64; 6], qd: [f64; 6], t: f64) -> DriverState {
    DriverState {
        t,
        q,
        qd,
        tcp: assets.ik.forward_kinematics(&q),
        gripper_width: assets.gripper.stroke,
        gripper_object: false,
        mode: RobotMode::Running,
        safety: SafetyStatus::Normal,
    }
}

fn layer(env: Environment) -> SafetyLayer {
    SafetyLayer::new(assets(), env, SafetyConfig::shipped().unwrap()).unwrap()
}

#[test]
fn jacobian_matches_finite_differences_of_the_forward_kinematics() {
    let ik = assets().ik;
    for q in [
        HOME,
        [0.3, -1.2, 1.9, -2.1, -1.4, 0.7],
        [-1.0, -0.6, 0.8, 0.2, 1.1, -2.0],
    ] {
        let jac = ik.jacobian(&q);
        let base = ik.forward_kinematics(&q);
        for j in 0..6 {
            let h = 1e-6;
            let mut qp = q;
            qp[j] += h;
            let moved = ik.forward_kinematics(&qp);
            let dp = (moved.translation() - base.translation()) / h;
            let dr = (moved.rotation() * base.rotation().inverse()).scaled_axis() / h;
            for r in 0..3 {
                assert!((jac[(r, j)] - dp[r]).abs() < 1e-4, "q {q:?} joint {j} row {r}");
                assert!(
                    (jac[(r + 3, j)] - dr[r]).abs() < 1e-4,
                    "q {q:?} joint {j} row {}",
                    r + 3
                );
            }
        }
    }
}

#[test]
fn a_twist_moves_the_tcp_along_it_in_the_base_and_the_tool_frame() {
    let a = assets();
    let controller = TeleopController::new(a.ik, a.gripper.stroke, TeleopConfig::default());
    let start = a.ik.forward_kinematics(&HOME);
    let up = TeleopInput {
        twist: [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        ..TeleopInput::default()
    };
    let cmd = controller.request(&HOME, &up, DT);
    let moved = a.ik.forward_kinematics(&cmd.q).translation() - start.translation();
    let expected = TeleopConfig::default().linear_speed * TeleopConfig::default().speed_scale * DT;
    assert!(
        (moved.z - expected).abs() < 0.05 * expected,
        "moved {moved:?}, expected {expected}"
    );
    assert!(
        moved.x.abs() < 0.05 * expected && moved.y.abs() < 0.05 * expected,
        "{moved:?}"
    );
    // Along the tool's z (the approach) the TCP moves along its own z axis.
    let approach = TeleopInput {
        twist: [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        frame: TwistFrame::Tool,
        ..TeleopInput::default()
    };
    let cmd = controller.request(&HOME, &approach, DT);
    let moved = a.ik.forward_kinematics(&cmd.q).translation() - start.translation();
    let axis = start.transform_vector(&nalgebra::Vector3::z());
    assert!(
        (moved.normalize().dot(&axis) - 1.0).abs() < 1e-3,
        "{moved:?} vs {axis:?}"
    );
}

#[test]
fn terminal_keys_hold_for_a_while_and_opposites_cancel() {
    let mut keys = KeyState::default();
    keys.press(TeleopKey::XPlus, 0.0);
    assert_eq!(keys.input(0.1).twist[0], 1.0);
    keys.press(TeleopKey::XMinus, 0.2);
    assert_eq!(keys.input(0.3).twist[0], -1.0, "the opposite key replaces the held one");
    assert_eq!(keys.input(2.0).twist, [0.0; 6], "released after the hold time");
    keys.press(TeleopKey::Frame, 2.0);
    assert_eq!(keys.input(2.0).frame, TwistFrame::Tool);
    for key in TeleopKey::ALL {
        assert_eq!(TeleopKey::from_char(key.char()), Some(key), "{key:?}");
    }
}

/// One step of an arbitrary command source: an operator's twist, home, or a raw joint request
/// (a buggy script), or silence.
#[derive(Debug, Clone)]
enum Source {
    Twist([f64; 6], bool),
    Home,
    Raw([f64; 6]),
    Silent,
}

fn source() -> impl Strategy<Value = Source> {
    prop_oneof![
        6 => (prop::array::uniform6(-1.0f64..1.0), any::<bool>()).prop_map(|(t, tool)| Source::Twist(t, tool)),
        1 => Just(Source::Home),
        2 => prop::array::uniform6(-1.5f64..1.5).prop_map(Source::Raw),
        1 => Just(Source::Silent),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// Whatever the input — an operator's twists, home, a script's raw joint requests, silence —
    /// and however the arm follows (lagging, blocked for a while, starting outside the
    /// position margin), no command leaves the joint limits, exceeds the velocity limits or the
    /// acceleration limit (unless it holds still at once), leaves the workspace, or enters a
    /// collision with the robot itself, the table or the task's props.
    #[test]
    fn random_teleop_input_never_yields_an_unsafe_command(
        segments in prop::collection::vec((source(), 1usize..40, prop::bool::weighted(0.15)), 12),
        scale in 0.2f64..1.0,
        follow in 0.3f64..1.0,
        outside in any::<bool>(),
        seed in 0u64..20,
    ) {
        // Each input is held for a while, as an operator holds a key: motions add up.
        let steps: Vec<(Source, bool)> = segments
            .iter()
            .flat_map(|(s, n, blocked)| std::iter::repeat_n((s.clone(), *blocked), *n))
            .collect();
        let a = assets();
        let tool = a.tool(TaskKind::Hammer.tool()).unwrap();
        let instance = TaskInstance::generate(TaskKind::Hammer, seed, tool, &Thresholds::shipped().unwrap()).unwrap();
        let env = instance_environment(&instance, a.root_link());
        let mut safety = layer(env.clone());
        let config = safety.config().clone();
        let (lower, upper) = safety.bounds();
        let mut controller = TeleopController::new(
            a.ik,
            a.gripper.stroke,
            TeleopConfig { speed_scale: scale, ..TeleopConfig::default() },
        );
        controller.config.speed_scale = scale;
        let limits = a.model.dof_limits();
        let mut start = HOME;
        if outside {
            // Wrist 3 moved by hand past the margin (within the hard limit).
            start[5] = upper[5] + 0.5 * config.position_margin;
        }
        let (mut measured, mut command, mut v, mut gripper) = (start, start, [0.0; 6], a.gripper.stroke);
        for (k, (step, blocked)) in steps.iter().enumerate() {
            let t = k as f64 * DT;
            let mut state = state_at(&a, measured, [0.0; 6], t);
            state.gripper_width = gripper;
            let from = safety.reference().unwrap_or(measured);
            let request = match step {
                Source::Twist(twist, tool) => Some(controller.request(&from, &TeleopInput {
                    twist: *twist,
                    frame: if *tool { TwistFrame::Tool } else { TwistFrame::Base },
                    home: false,
                }, DT)),
                Source::Home => Some(controller.request(&from, &TeleopInput { home: true, ..TeleopInput::default() }, DT)),
                Source::Raw(dq) => Some(JointCommand { q: std::array::from_fn(|i| from[i] + dq[i]), gripper: 0.05 }),
                Source::Silent => None,
            };
            let verdict = safety.filter(t, request.as_ref(), &state, DT);
            let next = verdict.command.q;
            for i in 0..6 {
                prop_assert!(next[i] >= limits[i].lower && next[i] <= limits[i].upper, "joint {i} at {}", next[i]);
                let (lo, hi) = (lower[i].min(start[i]), upper[i].max(start[i]));
                prop_assert!(next[i] >= lo - 1e-12 && next[i] <= hi + 1e-12, "joint {i} at {} beyond [{lo}, {hi}]", next[i]);
                let speed = (next[i] - command[i]) / DT;
                prop_assert!(speed.abs() <= limits[i].velocity * config.velocity_scale + 1e-9,
                    "joint {i} speed {speed} at step {k}: {verdict:?}");
                if !verdict.hold {
                    prop_assert!((speed - v[i]).abs() <= config.acceleration * DT + 1e-9,
                        "joint {i} accelerates {} rad/s² at step {k}: {verdict:?}", (speed - v[i]) / DT);
                }
                v[i] = speed;
            }
            let tcp = a.ik.forward_kinematics(&next).translation();
            for axis in 0..3 {
                prop_assert!(tcp[axis] >= config.workspace.min[axis] - 1e-9 && tcp[axis] <= config.workspace.max[axis] + 1e-9,
                    "TCP {tcp:?} outside the workspace at step {k}");
            }
            let finger = a.gripper.angle_for_width(verdict.command.gripper);
            let poses = a.model.forward_kinematics(&a.full_configuration(&next, finger)).unwrap();
            prop_assert!(a.collider.self_collisions(&poses).is_empty(), "self-collision at step {k}");
            let contacts = a.collider.environment_collisions(&poses, &env);
            prop_assert!(contacts.is_empty(), "collision at step {k}: {contacts:?}");
            command = next;
            gripper = verdict.command.gripper;
            // The arm follows part of the way, or not at all while blocked.
            if !blocked {
                measured = std::array::from_fn(|i| measured[i] + follow * (command[i] - measured[i]));
            }
        }
    }
}

#[test]
fn driving_down_stops_at_the_workspace_floor_or_the_table() {
    let a = assets();
    let env = table_environment(a.root_link());
    let mut safety = layer(env);
    let mut controller = TeleopController::new(a.ik, a.gripper.stroke, TeleopConfig::default());
    controller.config.speed_scale = 1.0;
    let down = TeleopInput {
        twist: [0.0, 0.0, -1.0, 0.0, 0.0, 0.0],
        ..TeleopInput::default()
    };
    let mut q = HOME;
    let mut stops = Vec::new();
    for k in 0..600 {
        let state = state_at(&a, q, [0.0; 6], k as f64 * DT);
        let request = controller.request(&safety.reference().unwrap_or(q), &down, DT);
        let verdict = safety.filter(k as f64 * DT, Some(&request), &state, DT);
        stops.extend(verdict.stopped.clone());
        q = verdict.command.q;
    }
    let z = a.ik.forward_kinematics(&q).translation().z;
    assert!((0.01 - 1e-9..0.1).contains(&z), "the TCP came to rest at z = {z}");
    assert!(
        stops
            .iter()
            .any(|s| matches!(s, Limit::Workspace { axis: 2, .. } | Limit::Collision { .. })),
        "{stops:?}"
    );
}

#[test]
fn the_watchdog_stops_a_silent_source_within_its_period_plus_one_tick() {
    let a = assets();
    let mut safety = layer(table_environment(a.root_link()));
    let config = safety.config().clone();
    let controller = TeleopController::new(a.ik, a.gripper.stroke, TeleopConfig::default());
    let forward = TeleopInput {
        twist: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ..TeleopInput::default()
    };
    let (mut q, mut t) = (HOME, 0.0);
    for _ in 0..30 {
        let request = controller.request(&safety.reference().unwrap_or(q), &forward, DT);
        q = safety
            .filter(t, Some(&request), &state_at(&a, q, [0.0; 6], t), DT)
            .command
            .q;
        t += DT;
    }
    let last_fresh = t - DT;
    let mut tripped = None;
    let mut still = None;
    for _ in 0..60 {
        let verdict = safety.filter(t, None, &state_at(&a, q, [0.0; 6], t), DT);
        if tripped.is_none() && matches!(verdict.stopped, Some(Limit::Watchdog { .. })) {
            tripped = Some(t - last_fresh);
        }
        if tripped.is_some() && still.is_none() && verdict.velocity.iter().all(|v| *v == 0.0) {
            still = Some(t - last_fresh);
        }
        // Before the watchdog the arm carries on: moving, never stopped.
        if tripped.is_none() {
            assert!(verdict.stopped.is_none(), "{verdict:?}");
            assert!(verdict.velocity.iter().any(|v| *v != 0.0));
        }
        q = verdict.command.q;
        t += DT;
    }
    let tripped = tripped.expect("the watchdog never fired");
    assert!(
        tripped > config.watchdog_s && tripped <= config.watchdog_s + DT + 1e-9,
        "tripped after {tripped} s"
    );
    let still = still.expect("the arm never stood still");
    assert!(still < tripped + 1.0, "standstill after {still} s");
    assert!(safety.counters().watchdog > 0);
}

#[test]
fn the_robot_is_not_moved_unless_it_reports_normal_safety_or_while_the_estop_is_engaged() {
    let a = assets();
    let mut safety = layer(table_environment(a.root_link()));
    let request = JointCommand {
        q: std::array::from_fn(|i| HOME[i] + 0.01),
        gripper: 0.0,
    };
    for status in [
        SafetyStatus::ProtectiveStop,
        SafetyStatus::Reduced,
        SafetyStatus::RobotEmergencyStop,
    ] {
        let mut state = state_at(&a, HOME, [0.0; 6], 0.0);
        state.safety = status;
        let verdict = safety.filter(0.0, Some(&request), &state, DT);
        assert_eq!(verdict.command.q, HOME, "{status}");
        assert!(matches!(verdict.stopped, Some(Limit::NotReady { .. })), "{verdict:?}");
    }
    let mut state = state_at(&a, HOME, [0.0; 6], 0.0);
    state.mode = RobotMode::Idle;
    assert!(matches!(
        safety.filter(0.0, Some(&request), &state, DT).stopped,
        Some(Limit::NotReady { .. })
    ));
    safety.engage_estop();
    let verdict = safety.filter(0.1, Some(&request), &state_at(&a, HOME, [0.0; 6], 0.1), DT);
    assert_eq!((verdict.command.q, verdict.stopped), (HOME, Some(Limit::EStop)));
    safety.release_estop();
    let verdict = safety.filter(0.2, Some(&request), &state_at(&a, HOME, [0.0; 6], 0.2), DT);
    assert!(verdict.stopped.is_none(), "{verdict:?}");
    assert_ne!(verdict.command.q, HOME);
    let bad = JointCommand {
        q: [f64::NAN; 6],
        gripper: 0.0,
    };
    let verdict = safety.filter(0.3, Some(&bad), &state_at(&a, verdict.command.q, [0.0; 6], 0.3), DT);
    assert_eq!(verdict.stopped, Some(Limit::NonFinite));
    assert!(verdict.command.q.iter().all(|v| v.is_finite()));
}

#[test]
fn a_bad_safety_file_names_its_field() {
    let text = SafetyConfig::shipped().unwrap();
    let toml_text = toml::to_string(&text).unwrap();
    let err = SafetyConfig::from_toml(
        &toml_text.replace("velocity_scale = 0.5", "velocity_scale = 3.0"),
        "my.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("my.toml") && err.contains("velocity_scale"), "{err}");
    let err = SafetyConfig::from_toml("watchdog = 1", "other.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("other.toml") && err.contains("watchdog"), "{err}");
}

fn workflow(episodes: usize, episode_s: Option<f64>) -> Workflow {
    Workflow::new(WorkflowConfig {
        episodes,
        episode_s,
        countdown_s: 1.0,
        reset_s: 2.0,
    })
    .unwrap()
}

#[test]
fn the_workflow_counts_down_records_resets_and_re_records() {
    let mut w = workflow(2, Some(3.0));
    assert_eq!(w.step(0.5, &[]), vec![Transition::Prepare(0)]);
    assert_eq!(w.step(0.5, &[]), vec![Transition::Start(0)]);
    assert!(w.recording());
    // Re-record: the take is discarded and the same episode comes again after the reset.
    assert_eq!(
        w.step(0.5, &[WorkflowCommand::ReRecord]).first(),
        Some(&Transition::End { keep: false })
    );
    assert!(matches!(w.phase(), Phase::Reset { .. }));
    assert_eq!(w.step(0.1, &[WorkflowCommand::Next]), vec![Transition::Prepare(0)]);
    assert!(matches!(w.phase(), Phase::Countdown { episode: 0, .. }));
    assert_eq!(w.step(0.0, &[WorkflowCommand::Next]), vec![Transition::Start(0)]);
    // A fixed length ends it and keeps it.
    let mut ended = Vec::new();
    for _ in 0..40 {
        ended.extend(w.step(0.1, &[]));
        if !ended.is_empty() {
            break;
        }
    }
    assert_eq!(ended, vec![Transition::End { keep: true }]);
    assert_eq!((w.kept(), w.discarded()), (1, 1));
    // The reset period runs out, the countdown starts the second episode; end early finishes.
    let mut seen = Vec::new();
    for _ in 0..40 {
        seen.extend(w.step(0.1, &[]));
        if w.recording() {
            break;
        }
    }
    assert_eq!(seen, vec![Transition::Prepare(1), Transition::Start(1)]);
    assert_eq!(
        w.step(0.1, &[WorkflowCommand::EndEarly]),
        vec![Transition::End { keep: true }, Transition::Finished]
    );
    assert_eq!(w.phase(), Phase::Done);
}

#[test]
fn an_open_episode_runs_until_ended_and_quit_keeps_the_take() {
    // Started and ended in the same step: nothing was recorded, the take is not kept.
    let mut w = workflow(3, None);
    assert_eq!(
        w.step(0.0, &[WorkflowCommand::Next, WorkflowCommand::EndEarly]),
        vec![
            Transition::Prepare(0),
            Transition::Start(0),
            Transition::End { keep: false }
        ]
    );
    assert_eq!((w.kept(), w.discarded()), (0, 1));
    let mut w = workflow(3, None);
    w.step(0.0, &[WorkflowCommand::Next]);
    for _ in 0..1000 {
        assert!(w.step(0.1, &[]).is_empty());
    }
    assert!(w.recording());
    assert_eq!(
        w.step(0.1, &[WorkflowCommand::Quit]),
        vec![Transition::End { keep: true }, Transition::Finished]
    );
    assert_eq!(w.kept(), 1);
    assert!(
        Workflow::new(WorkflowConfig {
            episodes: 0,
            episode_s: None,
            countdown_s: 0.0,
            reset_s: 0.0
        })
        .is_err()
    );
}

/// A rig on the hammer scene without cameras.
fn rig_config(instruction: Option<&str>) -> SimTeleopConfig {
    SimTeleopConfig {
        task: TaskKind::Hammer,
        seed: 3,
        sim: SimConfig {
            cameras: Vec::new(),
            ..SimConfig::default()
        },
        thresholds: Thresholds::shipped().unwrap(),
        safety: SafetyConfig::shipped().unwrap(),
        teleop: TeleopConfig::default(),
        record: RecordOptions {
            images: false,
            ..RecordOptions::default()
        },
        instruction: instruction.map(str::to_owned),
    }
}

#[test]
fn the_sim_rig_records_numbered_episodes_and_moves_discarded_takes_aside() {
    let dir = tempfile::tempdir().unwrap();
    let config = rig_config(Some("strike the nail"));
    let mut rig = SimTeleop::new(assets(), config, dir.path()).unwrap();
    let mut w = workflow(2, Some(1.0));
    let period = rig.period();
    let mut t = 0.0;
    let mut presses = 0;
    while w.phase() != Phase::Done && t < 30.0 {
        let mut commands = Vec::new();
        // Forward and up all along; the first take is discarded half way.
        if ((t / period).round() as usize).is_multiple_of(10) {
            commands.extend(rig.press(TeleopKey::XPlus, t));
            commands.extend(rig.press(TeleopKey::ZPlus, t));
            presses += 1;
        }
        if w.recording()
            && rig.saved().is_empty()
            && matches!(w.phase(), Phase::Recording { elapsed, .. } if elapsed > 0.5)
        {
            commands.push(WorkflowCommand::ReRecord);
        }
        for tr in w.step(period, &commands) {
            rig.apply(tr).unwrap();
        }
        if w.phase() == Phase::Done {
            break;
        }
        rig.tick(t, true).unwrap();
        t += period;
    }
    assert!(presses > 0);
    let saved = rig.saved();
    assert_eq!(
        saved.iter().map(|s| s.kept).collect::<Vec<_>>(),
        vec![false, true, true],
        "{saved:?}"
    );
    assert!(saved[0].path.starts_with(dir.path().join(DISCARDED_DIR)));
    let names: Vec<String> = saved
        .iter()
        .map(|s| s.path.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        ["hammer_000000.mcap", "hammer_000001.mcap", "hammer_000002.mcap"]
    );
    // The dataset lists the kept episodes only; each is complete and moved the arm.
    let dataset = Dataset::open(dir.path()).unwrap();
    let listed: Vec<&str> = dataset.entries.iter().map(|e| e.file.as_str()).collect();
    assert_eq!(listed, ["hammer_000001.mcap", "hammer_000002.mcap"]);
    let reader = EpisodeReader::open(&saved[1].path).unwrap();
    assert_eq!(reader.info().unwrap().meta.instruction, "strike the nail");
    let joints: Vec<Vec<f64>> = reader
        .records()
        .filter_map(|r| match r.unwrap() {
            Record::JointState { positions, .. } => Some(positions),
            _ => None,
        })
        .collect();
    assert_eq!(joints.len(), saved[1].steps);
    assert!(
        (saved[1].steps as f64 - 1.0 / period).abs() <= 1.0,
        "{} steps",
        saved[1].steps
    );
    let tcp0 = assets().ik.forward_kinematics(&std::array::from_fn(|i| joints[0][i]));
    let tcp1 = assets()
        .ik
        .forward_kinematics(&std::array::from_fn(|i| joints[joints.len() - 1][i]));
    assert!(
        tcp1.translation().z > tcp0.translation().z + 0.02,
        "{tcp0:?} → {tcp1:?}"
    );
    // A new rig in the same folder numbers on.
    let again = p2pt_engine::teleop::session::next_episode_number(dir.path(), "hammer");
    assert_eq!(again, 3);
    // A protective stop on the driver: the rig does not move.
    let before = rig.driver_mut().state().unwrap().q;
    rig.sim_mut().unwrap().set_safety(SafetyStatus::ProtectiveStop);
    rig.press(TeleopKey::XPlus, t);
    let report = rig.tick(t, true).unwrap();
    assert!(matches!(report.verdict.stopped, Some(Limit::NotReady { .. })));
    assert_eq!(
        report.verdict.command.q, report.state.q,
        "the command holds the measured position"
    );
    let after = rig.driver_mut().state().unwrap().q;
    assert!(
        before.iter().zip(&after).all(|(a, b)| (a - b).abs() < 0.01),
        "{before:?} → {after:?}"
    );
}

/// A SpaceMouse (its HID reports through a datagram socket, one report per message as
/// `hidraw` gives them) drives the rig: pushed away, the TCP moves along +x; its left button
/// closes the gripper; when the device fails, the rig says so and the arm stops.
#[test]
fn a_spacemouse_drives_the_rig_and_losing_it_stops_the_arm() {
    use p2pt_engine::teleop::input::{AxisMapping, SpaceMouse};
    let dir = tempfile::tempdir().unwrap();
    let config = rig_config(None);
    let mut rig = SimTeleop::new(assets(), config, dir.path()).unwrap();
    let (device, reader) = std::os::unix::net::UnixDatagram::pair().unwrap();
    let mouse = SpaceMouse::from_source("test puck".into(), reader, AxisMapping::spacemouse());
    let report = |id: u8, v: [i16; 3]| {
        let mut r = vec![id];
        v.iter().for_each(|x| r.extend_from_slice(&x.to_le_bytes()));
        r
    };
    device.send(&report(1, [0, -350, 0])).unwrap();
    device.send(&[3, 1, 0, 0]).unwrap();
    for _ in 0..400 {
        if mouse.state().0.reports >= 2 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    rig.add_input(Box::new(mouse));
    let period = rig.period();
    let mut t = 0.0;
    let start = rig.tick(t, true).unwrap().state.tcp;
    let mut last = start;
    for _ in 0..30 {
        t += period;
        let poll = rig.poll_inputs(t);
        assert_eq!((poll.connected, poll.current, poll.lost.len()), (1, 1, 0));
        last = rig.tick(t, true).unwrap().state.tcp;
    }
    let moved = last.translation() - start.translation();
    assert!(moved.x > 0.05, "the TCP moved {moved:?}");
    assert!(
        moved.y.abs() < 0.2 * moved.x && moved.z.abs() < 0.2 * moved.x,
        "{moved:?}"
    );
    assert_eq!(rig.controller().gripper(), 0.0, "the button closes the gripper");
    // The device fails (a garbled report, as an unplugged device's last read fails): reported
    // once, then the arm brakes to a stop.
    device.send(&[1, 9]).unwrap();
    let mut lost = Vec::new();
    for _ in 0..400 {
        lost = rig.poll_inputs(t).lost;
        if !lost.is_empty() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert_eq!(lost, ["test puck"]);
    assert_eq!(rig.poll_inputs(t).connected, 0);
    let mut speed = f64::INFINITY;
    for _ in 0..30 {
        t += period;
        rig.poll_inputs(t);
        let state = rig.tick(t, true).unwrap().state;
        speed = state.qd.iter().map(|v| v.abs()).fold(0.0, f64::max);
    }
    assert!(speed < 1e-3, "joint speed {speed} rad/s after the device went");
}
