//! `p2pt ursim` against an unmodified third-party RTDE client: the PyPI package `ur-rtde`
//! (SDU Robotics), whose `RTDEReceiveInterface` connects to port 30004 and reads the joint
//! positions. Skipped with a message when Python or the package is missing (scripts/test.sh
//! installs it).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

fn python_with_ur_rtde() -> Option<&'static str> {
    let ok = Command::new("python3")
        .args(["-c", "import rtde_receive"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    ok.then_some("python3")
}

/// Kills the emulator when the test ends, however it ends.
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn an_unmodified_ur_rtde_client_reads_the_joint_positions_from_p2pt_ursim() {
    let Some(python) = python_with_ur_rtde() else {
        eprintln!("skipped: python3 with the ur-rtde package is not available (pip install ur-rtde==1.6.5)");
        return;
    };
    // ur_rtde always connects to 30004; the other servers take free ports.
    let mut child = Command::new(assert_cmd::cargo::cargo_bin("p2pt"))
        .args([
            "ursim",
            "--rtde-port",
            "30004",
            "--dashboard-port",
            "0",
            "--secondary-port",
            "0",
            "--gripper-port",
            "0",
            "--seconds",
            "60",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut ready = String::new();
    BufReader::new(stdout).read_line(&mut ready).unwrap();
    let mut ursim = Child(child);
    assert!(
        ready.starts_with("ready rtde=30004"),
        "ursim did not start: '{ready}' {:?}",
        ursim.0.try_wait()
    );
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../scripts/ur_rtde_check.py");
    let out = Command::new(python).args([script, "127.0.0.1"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "ur_rtde check failed: {stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["connected"], true, "{v}");
    let q: Vec<f64> = v["actual_q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let home = p2pt_engine::sim::expert::HOME;
    assert_eq!(q.len(), 6, "{v}");
    for (a, b) in q.iter().zip(&home) {
        assert!(
            (a - b).abs() < 1e-9,
            "actual_q {q:?}, the emulator's arm is at {home:?}"
        );
    }
    // The emulator starts powered off, in normal safety mode (UR's codes).
    assert_eq!(v["robot_mode"], 3, "{v}");
    assert_eq!(v["safety_mode"], 1, "{v}");
    assert!(v["timestamp"].as_f64().unwrap() > 0.0);
}
