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
    let (_ursim, [rtde, ..]) = start_ursim(30004);
    assert_eq!(rtde, 30004, "ursim did not start on the RTDE port ur_rtde connects to");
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

/// Starts `p2pt ursim` with RTDE on `rtde_port` (0: a free one) and the other servers on free
/// ports; returns it and (rtde, dashboard, secondary, gripper) as it reports them.
fn start_ursim(rtde_port: u16) -> (Child, [u16; 4]) {
    let rtde_port = rtde_port.to_string();
    let mut child = Command::new(assert_cmd::cargo::cargo_bin("p2pt"))
        .args([
            "ursim",
            "--rtde-port",
            &rtde_port,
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
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut ready = String::new();
    BufReader::new(stdout).read_line(&mut ready).unwrap();
    let ports: Vec<u16> = ready
        .split_whitespace()
        .filter_map(|w| w.split_once('=').and_then(|(_, p)| p.parse().ok()))
        .collect();
    assert_eq!(ports.len(), 4, "ursim: '{ready}'");
    (Child(child), [ports[0], ports[1], ports[2], ports[3]])
}

#[test]
fn record_drives_the_emulated_ur10e_through_the_safety_layer_and_records_what_it_reports() {
    let (_ursim, [rtde, dashboard, secondary, gripper]) = start_ursim(0);
    let dir = tempfile::tempdir().unwrap();
    let keys = dir.path().join("keys.txt");
    // Up all along (a press holds 0.7 s), the gripper closes half way.
    std::fs::write(&keys, "0.0 r\n0.5 r\n0.7 space\n1.0 r\n1.5 r\n").unwrap();
    // A camera played from an image folder: three 64×48 pictures, depth for the first only.
    let pictures = dir.path().join("front");
    std::fs::create_dir_all(pictures.join("depth")).unwrap();
    for k in 0..3u8 {
        let img = image::RgbImage::from_pixel(64, 48, image::Rgb([40 * k, 100, 200]));
        img.save(pictures.join(format!("{k:04}.png"))).unwrap();
    }
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(64, 48, image::Luma([850]))
        .save(pictures.join("depth/0000.png"))
        .unwrap();
    std::fs::write(
        pictures.join("intrinsics.json"),
        r#"{"fx": 60, "fy": 60, "cx": 32, "cy": 24}"#,
    )
    .unwrap();
    let camera = format!("front={}", pictures.display());
    // A folder without its calibration is refused, naming the file.
    let nocal = dir.path().join("nocal");
    std::fs::create_dir_all(&nocal).unwrap();
    std::fs::copy(pictures.join("0000.png"), nocal.join("0000.png")).unwrap();
    let refused = Command::new(assert_cmd::cargo::cargo_bin("p2pt"))
        .args(["record", "--driver", "ur", "--task", "hammer", "--keys"])
        .arg(&keys)
        .arg("--camera-folder")
        .arg(format!("side={}", nocal.display()))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("intrinsics.json"), "{stderr}");
    let out = dir.path().join("ur");
    let output = Command::new(assert_cmd::cargo::cargo_bin("p2pt"))
        .args([
            "record",
            "--driver",
            "ur",
            "--task",
            "hammer",
            "--episodes",
            "1",
            "--episode-s",
            "1.5",
        ])
        .args([
            "--countdown-s",
            "0",
            "--rtde-port",
            &rtde.to_string(),
            "--dashboard-port",
        ])
        .arg(dashboard.to_string())
        .args([
            "--secondary-port",
            &secondary.to_string(),
            "--gripper-port",
            &gripper.to_string(),
        ])
        .args(["--camera-folder", &camera])
        .arg("--keys")
        .arg(&keys)
        .arg("-o")
        .arg(&out)
        .arg("--json")
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let episode = &report["episodes"][0];
    assert_eq!(episode["kept"], true, "{report}");
    let steps = episode["steps"].as_u64().unwrap();
    assert!((44..=46).contains(&steps), "{steps} steps in 1.5 s at 30 Hz");
    let path = episode["path"].as_str().unwrap();
    let reader = p2pt_engine::episode::EpisodeReader::open(path).unwrap();
    let info = reader.info().unwrap();
    assert!(info.meta.note.contains("ur 127.0.0.1"), "{:?}", info.meta.note);
    let mut joints = Vec::new();
    let (mut tool_poses, mut images, mut depths, mut calibrations) = (0, 0u64, 0u64, 0);
    for r in reader.records() {
        match r.unwrap() {
            p2pt_engine::episode::Record::JointState { positions, .. } => joints.push(positions),
            p2pt_engine::episode::Record::ToolPose { .. } => tool_poses += 1,
            p2pt_engine::episode::Record::Image { camera, .. } if camera == "front" => images += 1,
            p2pt_engine::episode::Record::Depth {
                camera, millimetres, ..
            } if camera == "front" => {
                assert!(millimetres.iter().all(|d| *d == 850));
                depths += 1;
            }
            p2pt_engine::episode::Record::Calibration { camera, intrinsics, .. } if camera == "front" => {
                assert_eq!((intrinsics.width, intrinsics.fx), (64, 60.0));
                calibrations += 1;
            }
            _ => {}
        }
    }
    assert_eq!(tool_poses, 0, "a real robot reports no tool pose");
    assert_eq!(images, steps, "one picture per period");
    assert_eq!(calibrations, 1);
    // Depth for every third picture (the folder has it for one image of three).
    assert!(
        depths * 3 + 2 >= images && depths * 3 <= images + 3,
        "{depths} depth images of {images}"
    );
    let ik = p2pt_engine::sim::SimAssets::load().unwrap().ik;
    let z = |q: &Vec<f64>| ik.forward_kinematics(&std::array::from_fn(|i| q[i])).translation().z;
    let rise = z(joints.last().unwrap()) - z(&joints[0]);
    assert!(rise > 0.05, "the emulated arm's TCP rose {rise} m");
}
