//! The workstation end to end on this machine's software renderer (Mesa lavapipe, installed by
//! `scripts/setup.sh`): `p2pt render` of a simulated episode matches its golden images within
//! a tolerance, and the full app under Xvfb shows the robot and the video panel.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::path::{Path, PathBuf};

use assert_cmd::Command;

fn p2pt() -> Command {
    Command::cargo_bin("p2pt").unwrap()
}

/// One expert hammer demonstration (seed 0: deterministic, byte for byte).
fn episode(dir: &Path) -> PathBuf {
    let out = p2pt()
        .args([
            "sim",
            "collect",
            "--task",
            "hammer",
            "--episodes",
            "1",
            "--seed",
            "0",
            "-o",
        ])
        .arg(dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    dir.join("hammer_000000.mcap")
}

/// Mean absolute difference per channel and the fraction of pixels off by more than 24 levels.
fn difference(a: &image::RgbaImage, b: &image::RgbaImage) -> (f64, f64) {
    p2pt_viewer::offscreen::image_difference(a, b, 24).expect("pictures of one size")
}

/// Compares with `tests/golden/<name>`, (re)writing it when `P2PT_UPDATE_GOLDEN` is set.
fn matches_golden(image: &image::RgbaImage, name: &str) {
    let golden_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(name);
    if std::env::var_os("P2PT_UPDATE_GOLDEN").is_some() {
        image.save(&golden_path).unwrap();
    }
    let golden = image::open(&golden_path)
        .unwrap_or_else(|e| panic!("{}: {e} (P2PT_UPDATE_GOLDEN=1 writes it)", golden_path.display()))
        .to_rgba8();
    let (mean, off) = difference(image, &golden);
    let actual = std::env::temp_dir().join(format!("p2pt-actual-{name}"));
    image.save(&actual).unwrap();
    assert!(
        mean < 2.5 && off < 0.015,
        "{name}: mean difference {mean:.2} levels, {:.2}% of pixels off by > 24 (actual: {})",
        100.0 * off,
        actual.display()
    );
}

/// Pixels of the UR10e's blue joint covers (sRGB ≈ 89, 140, 199, shaded).
fn robot_blue(image: &image::RgbaImage, x: std::ops::Range<u32>, y: std::ops::Range<u32>) -> usize {
    let mut n = 0;
    for v in y {
        for u in x.clone() {
            let p = image.get_pixel(u, v);
            let (r, g, b) = (p[0] as i32, p[1] as i32, p[2] as i32);
            if b > 110 && b > r + 50 && b > g + 25 {
                n += 1;
            }
        }
    }
    n
}

fn render(args: &[&str]) -> image::RgbaImage {
    let out = p2pt().arg("render").args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let path = args.iter().skip_while(|a| **a != "-o").nth(1).unwrap();
    image::open(path).unwrap().to_rgba8()
}

#[test]
fn render_matches_the_golden_images_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let ep = episode(dir.path());
    let ep = ep.to_str().unwrap();
    let out3d = dir.path().join("3d.png");
    // The full scene: robot, gripper, tool in hand, props, trajectories, chunk ghosts, cameras.
    let image = render(&[ep, "--frame", "150", "--size", "640x360", "-o", out3d.to_str().unwrap()]);
    assert_eq!(image.dimensions(), (640, 360));
    assert!(robot_blue(&image, 0..640, 0..360) > 300, "no robot in the 3D render");
    matches_golden(&image, "hammer_frame150_3d.png");
    // Another frame is another picture (the check is not blind).
    let other = render(&[
        ep,
        "--frame",
        "40",
        "--size",
        "640x360",
        "-o",
        dir.path().join("40.png").to_str().unwrap(),
    ]);
    let (_, off) = difference(&image, &other);
    assert!(
        off > 0.01,
        "frames 40 and 150 look the same ({:.2}% differ)",
        100.0 * off
    );
    // A recorded camera's picture with the overlays.
    let front = dir.path().join("front.png");
    let image = render(&[ep, "--frame", "150", "--view", "front", "-o", front.to_str().unwrap()]);
    assert_eq!(image.dimensions(), (320, 240));
    matches_golden(&image, "hammer_frame150_front.png");
    // All frames into a folder.
    let all = dir.path().join("all");
    let out = p2pt()
        .args(["render", ep, "--all", "--size", "64x48", "--samples", "1", "-o"])
        .arg(&all)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let frames = std::fs::read_dir(&all).unwrap().count();
    assert!(frames > 200, "{frames} frames");
    // Bad input: a clear message and exit code 2.
    for (args, needle) in [
        (vec![ep, "--view", "nope", "-o", "x.png"], "no camera 'nope'"),
        (vec![ep, "--size", "12", "-o", "x.png"], "WIDTHxHEIGHT"),
        (vec!["/no/such.mcap", "-o", "x.png"], "no such file"),
        (vec![ep, "--eye", "1,2", "-o", "x.png"], "--eye"),
    ] {
        let out = p2pt().arg("render").args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"not an mcap file").unwrap();
    let out = p2pt()
        .args(["render"])
        .arg(&garbage)
        .args(["-o", "x.png"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("garbage.mcap") && !stderr.contains("panicked"),
        "{stderr}"
    );
}

/// Runs the app under Xvfb for a few frames and returns its screenshot.
fn app_screenshot(open: Option<&Path>, out: &Path) -> String {
    app_screenshot_with(open, out, &[])
}

/// [`app_screenshot`] with more arguments for `p2pt app`.
fn app_screenshot_with(open: Option<&Path>, out: &Path, extra: &[&str]) -> String {
    assert!(
        which("xvfb-run"),
        "xvfb-run is missing: scripts/setup.sh installs it (Debian packages xvfb, xauth)"
    );
    let mut cmd = std::process::Command::new("xvfb-run");
    cmd.args(["-a", "-s", "-screen 0 1600x900x24"])
        .arg(assert_cmd::cargo::cargo_bin("p2pt"))
        .args(["app", "--size", "1600x900", "--frames", "20", "--screenshot"])
        .arg(out);
    if let Some(open) = open {
        cmd.arg("--open").arg(open);
    }
    cmd.args(extra);
    // Relative default folders (recordings/…) land beside the screenshot, never in the repo.
    if let Some(parent) = out.parent() {
        cmd.current_dir(parent);
    }
    let output = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(
        output.status.success(),
        "app: {}\n{stdout}",
        String::from_utf8_lossy(&output.stderr)
    );
    stdout
}

fn which(name: &str) -> bool {
    std::env::var_os("PATH")
        .iter()
        .flat_map(std::env::split_paths)
        .any(|dir| dir.join(name).is_file())
}

#[test]
fn the_app_under_xvfb_shows_the_robot_and_the_video_panel() {
    let dir = tempfile::tempdir().unwrap();
    let ep = episode(dir.path());
    let shot = dir.path().join("app.png");
    let stdout = app_screenshot(Some(&ep), &shot);
    assert!(stdout.contains("ui work p50"), "no frame-time figures: {stdout}");
    let image = image::open(&shot).unwrap().to_rgba8();
    let (w, h) = image.dimensions();
    assert!(w >= 1200 && h >= 700, "{w}x{h}");
    // Layout: the 3D view fills the left 60% of the central area, the camera panels the rest
    // up to the inspector on the right (300 points).
    let central = w - 300;
    let split = central * 6 / 10;
    let top = 30;
    let bottom = h - 260;
    let robot_3d = robot_blue(&image, 8..split - 8, top..bottom);
    assert!(robot_3d > 500, "the 3D view shows no robot ({robot_3d} blue pixels)");
    // The camera panels show the recorded pictures: the light backdrop of the simulated
    // cameras and the robot in them.
    let (x0, x1) = (split + 8, central - 8);
    let mut bright = 0usize;
    for v in top..bottom {
        for u in x0..x1 {
            let p = image.get_pixel(u, v);
            if p[0] > 170 && p[1] > 170 && p[2] > 170 {
                bright += 1;
            }
        }
    }
    let area = ((x1 - x0) * (bottom - top)) as usize;
    assert!(
        bright > area / 10,
        "the video panel shows no picture ({bright} of {area} bright pixels)"
    );
    assert!(
        robot_blue(&image, x0..x1, top..bottom) > 200,
        "no robot in the camera pictures"
    );
    // A Rerun recording of the episode opens too: its 3D content fills the view.
    let rrd = dir.path().join("ep.rrd");
    let out = p2pt().arg("log-rerun").arg(&ep).arg("-o").arg(&rrd).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let from_rrd = dir.path().join("rrd.png");
    app_screenshot(Some(&rrd), &from_rrd);
    let from_rrd = image::open(&from_rrd).unwrap().to_rgba8();
    let robot = robot_blue(&from_rrd, 8..central - 8, top..bottom);
    assert!(
        robot > 500,
        "the 3D view of the .rrd shows no robot ({robot} blue pixels)"
    );
    // Without an episode the same regions are empty: the checks can fail.
    let empty = dir.path().join("empty.png");
    app_screenshot(None, &empty);
    let empty = image::open(&empty).unwrap().to_rgba8();
    assert!(robot_blue(&empty, 8..split - 8, top..bottom) < 50);
    // And the recording's view is not the empty one: a large part of the 3D area changed.
    let mut changed = 0usize;
    for v in top..bottom {
        for u in 8..central - 8 {
            let (p, q) = (from_rrd.get_pixel(u, v), empty.get_pixel(u, v));
            if (0..3).any(|c| (p[c] as i32 - q[c] as i32).abs() > 40) {
                changed += 1;
            }
        }
    }
    let area = ((central - 16) * (bottom - top)) as usize;
    assert!(
        changed * 20 > area,
        "the .rrd view changed only {changed} of {area} pixels"
    );
}

#[test]
fn render_draws_a_rerun_recording_of_an_episode() {
    let dir = tempfile::tempdir().unwrap();
    let ep = episode(dir.path());
    let rrd = dir.path().join("ep.rrd");
    let out = p2pt().arg("log-rerun").arg(&ep).arg("-o").arg(&rrd).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rrd = rrd.to_str().unwrap();
    let a = dir.path().join("a.png");
    let image = render(&[
        rrd,
        "--timeline",
        "frame",
        "--time",
        "150",
        "--size",
        "640x360",
        "-o",
        a.to_str().unwrap(),
    ]);
    assert!(robot_blue(&image, 0..640, 0..360) > 300, "no robot in the .rrd render");
    // The same frame of the episode drawn from the .mcap shows the robot in the same place:
    // most of its blue joint-cover pixels are blue in the .rrd render too (which adds the
    // depth point clouds the episode carries, coloured by depth).
    let b = dir.path().join("b.png");
    let from_mcap = render(&[
        ep.to_str().unwrap(),
        "--frame",
        "150",
        "--size",
        "640x360",
        "-o",
        b.to_str().unwrap(),
    ]);
    let blue = |p: &image::Rgba<u8>| {
        let (r, g, b) = (p[0] as i32, p[1] as i32, p[2] as i32);
        b > 110 && b > r + 50 && b > g + 25
    };
    let (mut both, mut total) = (0usize, 0usize);
    for (x, y, p) in from_mcap.enumerate_pixels() {
        if blue(p) {
            total += 1;
            both += usize::from(blue(image.get_pixel(x, y)));
        }
    }
    assert!(
        total > 300 && both * 10 > total * 6,
        "{both} of {total} robot pixels agree"
    );
    // Another time on the duration timeline is another picture.
    let c = dir.path().join("c.png");
    let early = render(&[
        rrd,
        "--timeline",
        "time",
        "--time",
        "1.0",
        "--size",
        "640x360",
        "-o",
        c.to_str().unwrap(),
    ]);
    let (_, off) = difference(&image, &early);
    assert!(off > 0.01, "{:.2}% differ", 100.0 * off);
    let out = p2pt()
        .args(["render", rrd, "--timeline", "nope", "-o", "x.png"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("no timeline 'nope'") && stderr.contains("frame"),
        "{stderr}"
    );
}

/// Pixels of the teleop panel's E-STOP button (white text on a (180, 20, 20) fill).
fn estop_red(image: &image::RgbaImage, xs: std::ops::Range<u32>, ys: std::ops::Range<u32>) -> usize {
    let mut n = 0;
    for v in ys {
        for u in xs.clone() {
            let p = image.get_pixel(u, v);
            if (p[0] as i32 - 180).abs() < 25 && p[1] < 60 && p[2] < 60 {
                n += 1;
            }
        }
    }
    n
}

#[test]
fn the_teleop_panel_under_xvfb_shows_the_connected_robot_and_its_controls() {
    let dir = tempfile::tempdir().unwrap();
    let shot = dir.path().join("teleop.png");
    // The run's working directory is the temporary one: the default recording folder
    // (recordings/teleop) lands there.
    app_screenshot_with(None, &shot, &["--teleop", "hammer"]);
    let image = image::open(&shot).unwrap().to_rgba8();
    let (w, h) = image.dimensions();
    let inspector = w - 300..w;
    let red = estop_red(&image, inspector.clone(), 0..h);
    assert!(red > 300, "no E-STOP button in the inspector ({red} red pixels)");
    let robot = robot_blue(&image, 8..(w - 300) * 6 / 10 - 8, 30..h - 260);
    assert!(
        robot > 500,
        "the 3D view shows no robot while teleop is connected ({robot} blue pixels)"
    );
    // Without --teleop the panel only offers to connect: no e-stop.
    let idle = dir.path().join("idle.png");
    app_screenshot(None, &idle);
    let idle = image::open(&idle).unwrap().to_rgba8();
    assert!(estop_red(&idle, inspector, 0..h) < 50);
}
