//! The real-robot path against the controller emulator: the RTDE handshake and recipes, the
//! state stream at 500 Hz, joint-target streaming through the servo program, the gripper
//! socket, a disconnect mid-stream (reported, reconnected), a safety-state change (the safety
//! layer refuses to move) and malformed packets both ways (clear errors, no panic).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use p2pt_engine::sim::SimAssets;
use p2pt_engine::sim::expert::HOME;
use p2pt_engine::sim::world::table_environment;
use p2pt_engine::teleop::rtde::{self, code};
use p2pt_engine::teleop::ur::{UrConfig, UrDriver};
use p2pt_engine::teleop::ursim::{Ursim, UrsimConfig};
use p2pt_engine::teleop::{
    JointCommand, Limit, RobotDriver, RobotMode, SafetyConfig, SafetyLayer, SafetyStatus, TeleopError,
};

fn assets() -> Arc<SimAssets> {
    static ASSETS: OnceLock<Arc<SimAssets>> = OnceLock::new();
    ASSETS.get_or_init(|| SimAssets::load().unwrap()).clone()
}

fn emulator() -> Ursim {
    Ursim::start(assets(), &UrsimConfig::ephemeral()).unwrap()
}

fn driver_config(sim: &Ursim) -> UrConfig {
    let p = sim.ports();
    UrConfig {
        rtde_port: p.rtde,
        dashboard_port: p.dashboard,
        secondary_port: p.secondary,
        gripper_port: Some(p.gripper),
        ..UrConfig::default()
    }
}

/// Waits until `f` holds (or fails after `secs`).
fn eventually(secs: f64, mut f: impl FnMut() -> bool) -> bool {
    let until = Instant::now() + Duration::from_secs_f64(secs);
    while Instant::now() < until {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    f()
}

#[test]
fn the_driver_powers_up_streams_at_500_hz_and_servos_the_arm() {
    let sim = emulator();
    assert_eq!(sim.mode(), RobotMode::PowerOff);
    let mut driver = UrDriver::connect(driver_config(&sim)).unwrap();
    assert_eq!(
        sim.mode(),
        RobotMode::Running,
        "power on and brake release via the dashboard"
    );
    assert_eq!(driver.version()[0], 5);
    let state = driver.state().unwrap();
    assert!(state.ready(), "{state:?}");
    assert!(
        state.q.iter().zip(&HOME).all(|(a, b)| (a - b).abs() < 1e-6),
        "{:?}",
        state.q
    );
    // The TCP the controller reports is the arm's forward kinematics.
    let tcp = assets().ik.forward_kinematics(&state.q);
    assert!(tcp.translation_distance(&state.tcp) < 1e-6);
    // Stream 1.5 s of targets at 30 Hz: the wrist turns by 0.3 rad, the gripper closes.
    let before = driver.stream_stats();
    let start = Instant::now();
    let mut k = 0;
    while start.elapsed() < Duration::from_millis(1500) {
        let s = (k as f64 / 30.0 / 1.0).min(1.0);
        let mut q = HOME;
        q[5] += 0.3 * s;
        driver.command(&JointCommand { q, gripper: 0.02 }).unwrap();
        k += 1;
        std::thread::sleep(Duration::from_millis(33));
    }
    let after = driver.stream_stats();
    let rate = (after.packages - before.packages) as f64 / (after.seconds - before.seconds);
    // 500 Hz asked; the bounds leave room for a loaded CI machine running these tests side by side.
    assert!(rate > 300.0 && rate < 560.0, "state stream at {rate:.0} Hz");
    let q = sim.q();
    assert!(
        (q[5] - (HOME[5] + 0.3)).abs() < 0.01,
        "wrist 3 at {}, wanted {}",
        q[5],
        HOME[5] + 0.3
    );
    assert!(
        eventually(2.0, || sim.gripper_width() < 0.03),
        "gripper at {}",
        sim.gripper_width()
    );
    // One more command reads the gripper back: the opening is what the gripper reports.
    driver
        .command(&JointCommand {
            q: sim.q(),
            gripper: 0.02,
        })
        .unwrap();
    driver
        .command(&JointCommand {
            q: sim.q(),
            gripper: 0.02,
        })
        .unwrap();
    driver
        .command(&JointCommand {
            q: sim.q(),
            gripper: 0.02,
        })
        .unwrap();
    let state = driver.state().unwrap();
    assert!(
        (state.q[5] - q[5]).abs() < 0.01,
        "the driver reads what the controller did"
    );
    assert!(
        (state.gripper_width - sim.gripper_width()).abs() < 0.002,
        "gripper read back at {} m, the controller's at {} m",
        state.gripper_width,
        sim.gripper_width()
    );
    // When the commands stop, the servo program's heartbeat check holds the arm.
    let held = sim.q();
    std::thread::sleep(Duration::from_millis(300));
    assert!(sim.q().iter().zip(&held).all(|(a, b)| (a - b).abs() < 1e-3));
}

#[test]
fn a_disconnect_mid_stream_is_reported_and_the_driver_reconnects() {
    let sim = emulator();
    let mut driver = UrDriver::connect(driver_config(&sim)).unwrap();
    driver.command(&JointCommand { q: HOME, gripper: 0.14 }).unwrap();
    sim.drop_clients();
    assert!(
        eventually(1.0, || driver.state().is_err()),
        "the driver kept reporting a state after the connection closed"
    );
    let err = driver.state().unwrap_err();
    assert!(matches!(err, TeleopError::Disconnected(_)), "{err}");
    assert!(!driver.take_faults().is_empty() || err.to_string().contains("RTDE"));
    driver.reconnect().unwrap();
    assert!(driver.state().unwrap().ready());
}

#[test]
fn a_protective_stop_is_reported_and_the_safety_layer_refuses_to_move() {
    let sim = emulator();
    let mut driver = UrDriver::connect(driver_config(&sim)).unwrap();
    sim.set_safety(SafetyStatus::ProtectiveStop);
    assert!(eventually(1.0, || driver
        .state()
        .is_ok_and(|s| s.safety == SafetyStatus::ProtectiveStop)));
    let mut safety = SafetyLayer::new(
        assets(),
        table_environment(assets().root_link()),
        SafetyConfig::shipped().unwrap(),
    )
    .unwrap();
    let state = driver.state().unwrap();
    let mut q = state.q;
    q[0] += 0.1;
    let verdict = safety.filter(state.t, Some(&JointCommand { q, gripper: 0.14 }), &state, 1.0 / 30.0);
    assert!(matches!(verdict.stopped, Some(Limit::NotReady { .. })), "{verdict:?}");
    assert_eq!(verdict.command.q, state.q);
    driver.command(&verdict.command).unwrap();
    // And the controller itself does not move while stopped.
    let mut far = state.q;
    far[0] += 0.5;
    driver.command(&JointCommand { q: far, gripper: 0.14 }).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    assert!((sim.q()[0] - state.q[0]).abs() < 1e-3);
}

/// A raw client of the emulator's RTDE port that has asked for an output recipe of `names`
/// (comma-separated) at 500 Hz, and the emulator's reply.
fn setup_outputs(sim: &Ursim, names: &str) -> (TcpStream, (u8, Vec<u8>)) {
    let mut raw = TcpStream::connect(("127.0.0.1", sim.ports().rtde)).unwrap();
    raw.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let mut body = 500.0f64.to_be_bytes().to_vec();
    body.extend(names.as_bytes());
    rtde::write_packet(&mut raw, code::SETUP_OUTPUTS, &body, "test").unwrap();
    let reply = rtde::read_packet(&mut raw, "ursim").unwrap();
    (raw, reply)
}

#[test]
fn malformed_packets_get_a_clear_error_and_no_panic() {
    let sim = emulator();
    // A packet whose size is below the header's: a text message names it, the connection closes.
    let mut raw = TcpStream::connect(("127.0.0.1", sim.ports().rtde)).unwrap();
    raw.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    raw.write_all(&[0, 1, b'V']).unwrap();
    let (kind, payload) = rtde::read_packet(&mut raw, "ursim").unwrap();
    assert_eq!(kind, code::TEXT_MESSAGE);
    let text = String::from_utf8_lossy(&payload);
    assert!(text.contains("packet size 1"), "{text}");
    let mut rest = Vec::new();
    let _ = raw.read_to_end(&mut rest);
    // A data package for a recipe never set up, and an unknown variable.
    let (mut raw, (kind, payload)) = setup_outputs(&sim, "actual_q,no_such_variable");
    assert_eq!(kind, code::SETUP_OUTPUTS);
    assert_eq!(payload[0], 0, "a recipe with an unknown name gets id 0");
    assert_eq!(String::from_utf8_lossy(&payload[1..]), "VECTOR6D,NOT_FOUND");
    rtde::write_packet(&mut raw, code::DATA_PACKAGE, &[7, 0, 0], "test").unwrap();
    let (kind, payload) = rtde::read_packet(&mut raw, "ursim").unwrap();
    assert_eq!(kind, code::TEXT_MESSAGE);
    assert!(String::from_utf8_lossy(&payload).contains("recipe 7"));
    // The emulator still serves a well-behaved client.
    let mut driver = UrDriver::connect(driver_config(&sim)).unwrap();
    assert!(driver.state().is_ok());

    // The driver against a server that answers garbage: an error naming the peer.
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let server = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap();
        let mut buf = [0u8; 64];
        let _ = s.read(&mut buf);
        let _ = s.write_all(&[0xff, 0xff, b'V', 1, 2, 3]);
        std::thread::sleep(Duration::from_millis(200));
    });
    let config = UrConfig {
        rtde_port: port,
        dashboard_port: sim.ports().dashboard,
        secondary_port: sim.ports().secondary,
        gripper_port: None,
        timeout: Duration::from_secs(2),
        ..UrConfig::default()
    };
    let err = UrDriver::connect(config).unwrap_err().to_string();
    assert!(
        err.contains(&format!("RTDE 127.0.0.1:{port}")) && err.contains("packet size 65535"),
        "{err}"
    );
    server.join().unwrap();
}

#[test]
fn the_emulator_answers_start_before_it_streams() {
    // The driver once read a data package where the start reply was due: the emulator's
    // stream thread wrote before the reply. Many starts in a row find the reply first.
    let sim = emulator();
    for _ in 0..30 {
        let (mut raw, (kind, _)) = setup_outputs(&sim, "timestamp,actual_q");
        assert_eq!(kind, code::SETUP_OUTPUTS);
        rtde::write_packet(&mut raw, code::START, &[], "test").unwrap();
        let (kind, payload) = rtde::read_packet(&mut raw, "ursim").unwrap();
        assert_eq!(kind, code::START, "packet {kind:#04x} came before the start reply");
        assert_eq!(payload, [1]);
        let (kind, _) = rtde::read_packet(&mut raw, "ursim").unwrap();
        assert_eq!(kind, code::DATA_PACKAGE);
    }
}

/// A proxy in front of the emulator's RTDE port that sends the client a data package of its own
/// just before it passes the client's start request on: a stream already running when the
/// reply is due (a controller that streams before it answers).
fn streaming_before_start_reply(rtde_port: u16) -> u16 {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    std::thread::spawn(move || {
        let (client, _) = listener.accept().unwrap();
        let server = TcpStream::connect(("127.0.0.1", rtde_port)).unwrap();
        let (mut client_in, mut client_out) = (client.try_clone().unwrap(), client);
        let (mut server_in, mut server_out) = (server.try_clone().unwrap(), server);
        std::thread::spawn(move || std::io::copy(&mut server_in, &mut client_out));
        while let Ok((kind, payload)) = rtde::read_packet(&mut client_in, "client") {
            if kind == code::START {
                let mut early = client_in.try_clone().unwrap();
                rtde::write_packet(&mut early, code::DATA_PACKAGE, &[1, 0, 0, 0], "proxy").unwrap();
            }
            if rtde::write_packet(&mut server_out, kind, &payload, "proxy").is_err() {
                break;
            }
        }
    });
    port
}

#[test]
fn a_data_package_before_the_start_reply_is_skipped() {
    let sim = emulator();
    let config = UrConfig {
        rtde_port: streaming_before_start_reply(sim.ports().rtde),
        ..driver_config(&sim)
    };
    let mut driver = UrDriver::connect(config).unwrap();
    assert!(eventually(1.0, || driver.state().is_ok_and(|s| s.ready())));
}

#[test]
fn nothing_listens_is_a_clear_error() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    drop(listener);
    let config = UrConfig {
        dashboard_port: port,
        timeout: Duration::from_millis(500),
        ..UrConfig::default()
    };
    let err = UrDriver::connect(config).unwrap_err().to_string();
    assert!(
        err.contains(&format!("dashboard 127.0.0.1:{port}")) && err.contains("cannot connect"),
        "{err}"
    );
}
