//! The `p2pt` binary end to end: help texts, JSON output, exit codes on bad input.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use assert_cmd::Command;
use serde_json::Value;

fn p2pt() -> Command {
    Command::cargo_bin("p2pt").unwrap()
}

fn json(args: &[&str]) -> Value {
    let out = p2pt().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Runs and expects exit code 2 with `needle` in the error message; never a panic.
fn bad_input(args: &[&str], needle: &str) {
    let out = p2pt().args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(stderr.contains(needle), "{args:?}: expected '{needle}' in: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// `p2pt sim human --json` of `clips` clips at `size` into `out`, with `extra` arguments.
fn sim_human(clips: usize, size: &str, out: &str, extra: &[&str]) -> Value {
    let clips = clips.to_string();
    let mut args = vec!["sim", "human", "--clips", &clips, "--size", size, "-o", out, "--json"];
    args.extend_from_slice(extra);
    json(&args)
}

#[test]
fn every_subcommand_has_help() {
    let commands: &[&[&str]] = &[
        &[],
        &["robot"],
        &["robot", "fk"],
        &["robot", "ik"],
        &["robot", "check"],
        &["robot", "info"],
        &["robot", "write-urdf"],
        &["tools"],
        &["tools", "list"],
        &["tools", "show"],
        &["robot", "demo"],
        &["demo"],
        &["sim"],
        &["sim", "collect"],
        &["sim", "human"],
        &["eval"],
        &["pipeline"],
        &["pipeline", "run"],
        &["pipeline", "bench"],
        &["pipeline", "decide"],
        &["doctor"],
        &["info"],
        &["recover"],
        &["verify"],
        &["train", "policy"],
        &["bench", "policy"],
        &["bench", "teleop"],
        &["paper"],
        &["paper", "ablation"],
        &["record"],
    ];
    for cmd in commands {
        let mut args = cmd.to_vec();
        args.push("--help");
        let out = p2pt().args(&args).output().unwrap();
        assert!(out.status.success(), "{args:?}");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("Usage:"), "{args:?}: {text}");
        // Every option and argument is followed by its description (long help layout).
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            let item = line.trim_start();
            let indent = line.len() - item.len();
            // Entries are indented by 2 (or 6 for long-only options); descriptions by more.
            if !(indent == 2 || indent == 6) || !(item.starts_with('-') || item.starts_with('<')) {
                continue;
            }
            let next = lines.get(i + 1).map(|l| l.trim()).unwrap_or("");
            let inline = item.split_once("  ").is_some_and(|(_, d)| !d.trim().is_empty());
            assert!(
                inline || (!next.is_empty() && !next.starts_with('-')),
                "{args:?}: '{item}' has no description"
            );
        }
    }
}

#[test]
fn fk_then_ik_round_trip_in_json() {
    let q = ["0.3", "-1.1", "1.4", "-0.7", "1.9", "0.5"];
    let mut args = vec!["robot", "fk", "--json"];
    args.extend(q);
    let fk = json(&args);
    let pose: Vec<String> = fk["pose"]["matrix"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.to_string())
        .collect();
    assert_eq!(pose.len(), 16);
    let mut args = vec![
        "robot".to_owned(),
        "ik".to_owned(),
        "--json".to_owned(),
        "--seed".to_owned(),
        q.join(","),
    ];
    args.extend(pose);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let ik = json(&args);
    assert_eq!(ik["method"], "closed-form");
    let solutions = ik["solutions"].as_array().unwrap();
    assert_eq!(solutions.len(), 8);
    // Nearest to the seed first: the original configuration.
    let first: Vec<f64> = solutions[0]["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (a, b) in first.iter().zip(q) {
        assert!((a - b.parse::<f64>().unwrap()).abs() < 1e-6);
    }
    // The same target through DLS.
    let mut dls = args.clone();
    dls.extend(["--method", "dls"]);
    let out = json(&dls);
    assert_eq!(out["solutions"].as_array().unwrap().len(), 1);
    assert!(out["solutions"][0]["position_error"].as_f64().unwrap() < 1e-6);
}

#[test]
fn fk_prints_pendant_frames() {
    // Zero configuration: tool0 at x = a2 + a3, y = -(d4 + d6), z = d1 - d5.
    let out = json(&["robot", "fk", "--json", "0", "0", "0", "0", "0", "0"]);
    let xyz: Vec<f64> = out["pose"]["xyz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        (xyz[0] + 1.18425).abs() < 1e-9 && (xyz[1] + 0.2907).abs() < 1e-9 && (xyz[2] - 0.06085).abs() < 1e-9,
        "{xyz:?}"
    );
    let deg = json(&["robot", "fk", "--json", "--deg", "90", "0", "0", "0", "0", "0"]);
    let xyz: Vec<f64> = deg["pose"]["xyz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        (xyz[0] - 0.2907).abs() < 1e-9 && (xyz[1] + 1.18425).abs() < 1e-9,
        "{xyz:?}"
    );
}

#[test]
fn bad_input_exits_with_2() {
    let dir = tempfile::tempdir().unwrap();
    // Unreadable URDF.
    bad_input(
        &["robot", "fk", "--urdf", "/nonexistent/robot.urdf", "0", "0"],
        "/nonexistent/robot.urdf",
    );
    // A URDF whose joint names a missing parent.
    let orphan = dir.path().join("orphan.urdf");
    std::fs::write(
        &orphan,
        r#"<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="fixed"><parent link="ghost"/><child link="b"/></joint></robot>"#,
    )
    .unwrap();
    bad_input(&["robot", "info", "--urdf", orphan.to_str().unwrap()], "ghost");
    // Wrong number of joints, NaN joint.
    bad_input(&["robot", "fk", "0", "0", "0"], "expected 6 joint values");
    bad_input(&["robot", "fk", "0", "0", "nan", "0", "0", "0"], "not finite");
    // A non-rigid 16-vector (scaled rotation), a NaN one, one of the wrong length.
    let mut scaled = vec![
        "2", "0", "0", "0.5", "0", "2", "0", "0", "0", "0", "2", "0.5", "0", "0", "0", "1",
    ];
    let mut args = vec!["robot", "ik"];
    args.append(&mut scaled);
    bad_input(&args, "not a rotation");
    let mut args = vec![
        "robot", "ik", "1", "0", "0", "0.5", "0", "1", "0", "0", "0", "0", "1", "NaN", "0", "0", "0", "1",
    ];
    bad_input(&args, "not finite");
    args.truncate(10);
    bad_input(&args, "expected 16 numbers");
    // Unreachable IK target.
    bad_input(&["robot", "ik", "3", "0", "0", "0", "0", "0"], "unreachable");
    // Unknown tool; bad demo config.
    bad_input(&["tools", "show", "lightsaber"], "lightsaber");
    let config = dir.path().join("demo.toml");
    std::fs::write(&config, "rate_hz = -5.0\n").unwrap();
    bad_input(&["robot", "demo", "--config", config.to_str().unwrap()], "rate_hz");
    std::fs::write(&config, "speed_of_light = 1\n").unwrap();
    bad_input(
        &["robot", "demo", "--config", config.to_str().unwrap()],
        "speed_of_light",
    );
    // World model: a missing data folder, an unknown config, a run without a model, a corrupt
    // checkpoint; nothing is left behind in the run folder the command would have made.
    let run = dir.path().join("wm_run");
    bad_input(
        &[
            "train",
            "world-model",
            "--data",
            "/nonexistent/tracked",
            "-o",
            run.to_str().unwrap(),
        ],
        "/nonexistent/tracked",
    );
    bad_input(
        &[
            "train",
            "world-model",
            "--data",
            dir.path().to_str().unwrap(),
            "--config",
            "huge",
            "-o",
            run.to_str().unwrap(),
        ],
        "huge",
    );
    bad_input(
        &[
            "train",
            "world-model",
            "--data",
            dir.path().to_str().unwrap(),
            "-o",
            run.to_str().unwrap(),
        ],
        "no usable clips",
    );
    assert!(!run.exists(), "a failed run left {}", run.display());
    bad_input(
        &[
            "eval",
            "world-model",
            "--run",
            run.to_str().unwrap(),
            "--data",
            dir.path().to_str().unwrap(),
        ],
        "model.safetensors",
    );
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("model.safetensors"), b"\x02\x00\x00\x00\x00\x00\x00\x00{}").unwrap();
    bad_input(
        &[
            "eval",
            "world-model",
            "--run",
            run.to_str().unwrap(),
            "--data",
            dir.path().to_str().unwrap(),
        ],
        "not a world-model checkpoint",
    );
    // A folder that is not a pipeline output has nothing to decide.
    bad_input(
        &["pipeline", "decide", dir.path().to_str().unwrap()],
        "not a `p2pt pipeline run` output folder",
    );
    // Clap's own usage errors are 2 as well.
    let out = p2pt().args(["robot", "frobnicate"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn check_reports_collisions() {
    let free = json(&["robot", "check", "--json", "0", "-1.57", "1.57", "-1.57", "-1.57", "0"]);
    assert_eq!(free["ok"], true, "{free}");
    let folded = json(&["robot", "check", "--json", "0", "-1.57", "3.1", "0", "0", "0"]);
    assert_eq!(folded["ok"], false);
    assert!(!folded["self_collisions"].as_array().unwrap().is_empty());
    let table = json(&["robot", "check", "--json", "0", "1.0", "0", "0", "0", "0"]);
    assert!(!table["environment_collisions"].as_array().unwrap().is_empty());
}

#[test]
fn tools_list_and_show() {
    let list = json(&["tools", "list", "--json"]);
    let tools = list.as_array().unwrap();
    assert_eq!(tools.len(), 17);
    let show = json(&["tools", "show", "screwdriver", "--json"]);
    assert_eq!(show["symmetry"]["kind"], "continuous", "{show}");
    assert_eq!(show["tool_from_grasp"].as_array().unwrap().len(), 16);
}

#[test]
fn demo_picks_and_moves_the_tool() {
    let dir = tempfile::tempdir().unwrap();
    let out = json(&["robot", "demo", "--json", "--out-dir", dir.path().to_str().unwrap()]);
    // The demo records its episode; `info` reads it back.
    let episode = out["episode"].as_str().unwrap().to_owned();
    assert!(episode.ends_with(".mcap") && std::path::Path::new(&episode).starts_with(dir.path()));
    // ... and its Rerun recording beside it.
    let rrd = out["rrd"].as_str().unwrap();
    assert!(rrd.ends_with(".rrd") && std::fs::metadata(rrd).unwrap().len() > 1000);
    let info = json(&["info", "--json", &episode]);
    assert_eq!(info["meta"]["tool"], "hammer");
    assert_eq!(info["meta"]["source"], "robot");
    let steps = out["steps"].as_u64().unwrap();
    let poses = info["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == "/tool/pose")
        .unwrap();
    assert_eq!(poses["count"].as_u64().unwrap(), steps);
    assert_eq!(out["tool"], "hammer");
    assert!(out["steps"].as_u64().unwrap() > 100);
    assert!(out["max_speed_fraction"].as_f64().unwrap() <= 1.0);
    assert!(out["min_clearance_m"].as_f64().unwrap() >= 0.0);
    // The tool moved: the arc carries it 0.2 m * 60° plus lift and place.
    assert!(out["tool_path_length_m"].as_f64().unwrap() > 0.3, "{out}");
    let start: Vec<f64> = out["tool_start"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let end: Vec<f64> = out["tool_end"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let moved = ((start[3] - end[3]).powi(2) + (start[7] - end[7]).powi(2)).sqrt();
    assert!(moved > 0.1, "{moved}");
    // Put back down on the table.
    assert!((start[11] - end[11]).abs() < 0.01);
}

#[test]
fn info_verify_and_recover_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let out = json(&[
        "robot",
        "demo",
        "--json",
        "--tool",
        "screwdriver",
        "--out-dir",
        dir.path().to_str().unwrap(),
    ]);
    let episode = out["episode"].as_str().unwrap().to_owned();
    let before = std::fs::read(&episode).unwrap();
    let status = p2pt()
        .args(["verify", &episode, "--status", "rejected", "--note", "spins"])
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    assert_eq!(
        std::fs::read(&episode).unwrap(),
        before,
        "verification never rewrites the media"
    );
    let ds = json(&["info", "--json", dir.path().to_str().unwrap()]);
    assert_eq!(ds["episodes"][0]["verification"], "rejected");
    assert_eq!(
        ds["stats"]["discard_per_tool"]["screwdriver"],
        serde_json::json!([1, 1])
    );
    let only_accepted = json(&["info", "--json", "--status", "accepted", dir.path().to_str().unwrap()]);
    assert_eq!(only_accepted["episodes"].as_array().unwrap().len(), 0);
    let by_task = json(&["info", "--json", "--task", "demo", dir.path().to_str().unwrap()]);
    assert_eq!(by_task["episodes"].as_array().unwrap().len(), 1);
    let other_task = json(&["info", "--json", "--task", "pour", dir.path().to_str().unwrap()]);
    assert_eq!(other_task["episodes"].as_array().unwrap().len(), 0);

    // A recording cut short: `info` says to recover, `recover` restores what was complete.
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &before[..before.len() - 100]).unwrap();
    bad_input(&["info", cut.to_str().unwrap()], "recover");
    let fixed = dir.path().join("fixed.mcap");
    let report = json(&[
        "recover",
        "--json",
        cut.to_str().unwrap(),
        "-o",
        fixed.to_str().unwrap(),
    ]);
    assert_eq!(report["metadata"], 1);
    let info = json(&["info", "--json", fixed.to_str().unwrap()]);
    assert_eq!(info["messages"], report["messages"]);
    // Garbage and missing files are bad input naming the file.
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"definitely not mcap").unwrap();
    bad_input(&["info", junk.to_str().unwrap()], "junk.mcap");
    bad_input(
        &["recover", dir.path().join("none.mcap").to_str().unwrap()],
        "none.mcap",
    );
}

#[test]
fn sim_collect_human_and_eval_write_what_they_report() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name).to_str().unwrap().to_owned();
    let out = json(&[
        "sim",
        "collect",
        "--task",
        "knife",
        "--episodes",
        "2",
        "--size",
        "64x48",
        "-o",
        &d("robot"),
        "--json",
    ]);
    assert_eq!(out["succeeded"], 2, "{out}");
    let files = out["files"].as_array().unwrap();
    assert_eq!(files.len(), 2);
    // The dataset reads back: two robot episodes of the knife task.
    let info = json(&["info", "--json", &d("robot")]);
    assert_eq!(info["episodes"].as_array().map(Vec::len), Some(2), "{info}");

    let out = sim_human(3, "64x48", &d("human"), &[]);
    assert_eq!(out["files"].as_array().unwrap().len(), 3, "{out}");

    let out = json(&[
        "eval",
        "--task",
        "brush",
        "--trials",
        "2",
        "--save",
        "1",
        "-o",
        &d("eval"),
        "--json",
    ]);
    assert_eq!(out["tasks"][0]["successes"], 2, "{out}");
    assert!(out["execution_rate_hz"].as_f64().unwrap() > 0.0);
    assert!(dir.path().join("eval/eval.json").is_file());
    assert!(
        std::fs::read_to_string(dir.path().join("eval/eval.md"))
            .unwrap()
            .contains("| expert |")
    );
    let saved = out["trials"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|t| t["episode"].as_str())
        .collect::<Vec<_>>();
    assert_eq!(saved.len(), 1);
    assert!(std::path::Path::new(saved[0]).with_extension("rrd").is_file());

    // The replay baseline on the demos just collected.
    let out = json(&[
        "eval",
        "--policy",
        &format!("replay:{}", d("robot")),
        "--task",
        "knife",
        "--trials",
        "1",
        "--save",
        "0",
        "-o",
        &d("eval_replay"),
        "--json",
    ]);
    assert_eq!(out["policy"], "replay", "{out}");

    // Stage 2 on the same demos: the current-pose variant (no world model) with the oracle
    // pose, a few steps; then evaluated and driven by the real-time executor.
    let trained = json(&[
        "train",
        "policy",
        "--data",
        &d("robot"),
        "--variant",
        "current-pose",
        "--pose-source",
        "oracle",
        "--steps",
        "4",
        "--batch-size",
        "4",
        "--chunk",
        "16",
        "--val-every",
        "2",
        "-o",
        &d("policy"),
        "--json",
    ]);
    assert_eq!(trained["info"]["step"], 4, "{trained}");
    assert_eq!(trained["info"]["pose_source"], "oracle", "{trained}");
    assert!(dir.path().join("policy/model.safetensors").is_file());
    assert!(dir.path().join("policy/train.rrd").is_file());
    let out = json(&[
        "eval",
        "--policy",
        &d("policy"),
        "--task",
        "knife",
        "--trials",
        "1",
        "--save",
        "0",
        "--max-seconds",
        "2",
        "-o",
        &d("eval_policy"),
        "--json",
    ]);
    // Trained on the simulator's pose, it acts on the online tracker's unless told otherwise;
    // the report says which, and how far the tracked pose was from the simulator's.
    let name = out["policy"].as_str().unwrap();
    assert!(name.contains("current-pose") && name.contains("tracked pose"), "{out}");
    let knife = &out["tasks"][0];
    assert!(knife["pose_error_cm"].as_f64().is_some_and(|e| e >= 0.0), "{out}");
    assert!(
        out["trials"][0]["pose_tracking"]["plans"].as_u64().unwrap() >= 1,
        "{out}"
    );
    let oracle = json(&[
        "eval",
        "--policy",
        &d("policy"),
        "--oracle-pose",
        "--task",
        "knife",
        "--trials",
        "1",
        "--save",
        "0",
        "--max-seconds",
        "1",
        "-o",
        &d("eval_oracle"),
        "--json",
    ]);
    assert!(oracle["policy"].as_str().unwrap().contains("oracle pose"), "{oracle}");
    assert!(oracle["tasks"][0]["pose_error_cm"].is_null(), "{oracle}");
    let bench = json(&["bench", "policy", "--run", &d("policy"), "--steps", "20", "--json"]);
    assert_eq!(bench["policy"]["steps"], 20, "{bench}");
    assert!(bench["policy"]["plans"].as_u64().unwrap() >= 2, "{bench}");
    assert!(bench["tracking"]["plans"].as_u64().unwrap() >= 2, "{bench}");
    assert_eq!(bench["baseline_hold"]["steps"], 20, "{bench}");
    // The P2P-T variant needs the world model; a world-model run is not a policy.
    bad_input(
        &[
            "train",
            "policy",
            "--data",
            &d("robot"),
            "--pose-source",
            "oracle",
            "-o",
            &d("p2"),
        ],
        "--world-model",
    );
    assert!(!dir.path().join("p2").exists());
    bad_input(
        &[
            "train",
            "policy",
            "--data",
            &d("robot"),
            "--variant",
            "rdt",
            "-o",
            &d("p2"),
        ],
        "rdt",
    );
    // Robot demos have no tracked poses until the pipeline ran on them: the error says so.
    bad_input(
        &[
            "train",
            "policy",
            "--data",
            &d("robot"),
            "--variant",
            "current-pose",
            "-o",
            &d("p2"),
        ],
        "pipeline run",
    );

    // Bad input names what is wrong.
    bad_input(&["sim", "collect", "--task", "plough", "-o", &d("x")], "plough");
    bad_input(
        &["sim", "collect", "--task", "cup", "--size", "0x0", "-o", &d("x")],
        "--size",
    );
    bad_input(&["eval", "--policy", "oracle", "-o", &d("x")], "oracle");
    bad_input(
        &["eval", "--policy", "replay:/nonexistent/demos", "-o", &d("x")],
        "/nonexistent/demos",
    );
    bad_input(
        &[
            "eval",
            "--task",
            "hammer",
            "--thresholds",
            "/nonexistent/t.toml",
            "-o",
            &d("x"),
        ],
        "/nonexistent/t.toml",
    );
}

#[test]
fn sim_human_with_the_balanced_mix_covers_every_category_and_names_a_bad_mix() {
    let dir = tempfile::tempdir().unwrap();
    let mix = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/configs/human_corpus_balanced.toml"
    );
    let out_dir = dir.path().join("human");
    let out = sim_human(17, "32x24", out_dir.to_str().unwrap(), &["--mix", mix]);
    let per_category = out["per_category"].as_array().unwrap();
    assert_eq!(per_category.len(), 17, "{out}");
    for entry in per_category {
        assert_eq!(entry[1], 1, "one clip of each category: {out}");
    }
    assert_eq!(out["files"].as_array().unwrap().len(), 17, "{out}");
    // The paper's mix leaves the rarest categories out at this size.
    let paper = sim_human(17, "32x24", dir.path().join("paper").to_str().unwrap(), &[]);
    let empty = paper["per_category"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e[1] == 0)
        .count();
    assert!(empty > 0, "{paper}");

    let bad = dir.path().join("bad_mix.toml");
    std::fs::write(&bad, "[clips]\nspork = 3\n").unwrap();
    let other = dir.path().join("other").to_str().unwrap().to_owned();
    let args = ["sim", "human", "--mix", bad.to_str().unwrap(), "-o", &other];
    bad_input(&args, "bad_mix.toml");
    bad_input(&args, "spork");
    let missing = dir.path().join("missing.toml");
    bad_input(
        &["sim", "human", "--mix", missing.to_str().unwrap(), "-o", &other],
        "missing.toml",
    );
}

#[test]
fn sim_human_with_depth_noise_changes_only_the_depth_and_names_a_bad_setting() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name).to_str().unwrap().to_owned();
    let plain = sim_human(1, "32x24", &d("plain"), &[]);
    let noisy = sim_human(1, "32x24", &d("noisy"), &["--depth-noise", "d435"]);
    let again = sim_human(1, "32x24", &d("again"), &["--depth-noise", "d435"]);
    let file = |out: &Value| std::fs::read(out["files"][0].as_str().unwrap()).unwrap();
    assert_ne!(file(&plain), file(&noisy), "the noise changed nothing");
    assert_eq!(
        file(&noisy),
        file(&again),
        "the noise of a clip is drawn from its seed alone"
    );
    assert_eq!(plain["frames"], noisy["frames"], "{plain} {noisy}");

    let bad = dir.path().join("noise.toml");
    std::fs::write(&bad, "correlated_share = 2.0\n").unwrap();
    let args = ["sim", "human", "--depth-noise", bad.to_str().unwrap(), "-o", &d("bad")];
    bad_input(&args, "depth_noise.correlated_share");
    std::fs::write(&bad, "baseline = 0.05\n").unwrap();
    bad_input(&args, "noise.toml");
    bad_input(&args, "baseline");
    let missing = dir.path().join("missing.toml");
    bad_input(
        &[
            "sim",
            "human",
            "--depth-noise",
            missing.to_str().unwrap(),
            "-o",
            &d("bad"),
        ],
        "missing.toml",
    );
}

#[test]
fn demo_collects_evaluates_and_writes_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let out = json(&[
        "demo",
        "--demos",
        "1",
        "--clips",
        "2",
        "--trials",
        "1",
        "--wm-steps",
        "20",
        "--policy-steps",
        "5",
        "--out",
        dir.path().to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(out["robot_demos"].as_array().unwrap().len(), 6, "{out}");
    // Pixels to poses ran on the robot demonstrations too (scored against the simulator's).
    assert_eq!(
        out["robot_tracking"]["processed"].as_array().map(Vec::len),
        Some(6),
        "{out}"
    );
    // Stage 2 on the robot demonstrations with the frozen world model, evaluated on every task;
    // or skipped, with the reason, when no world model could be trained.
    match out["policy"].get("info") {
        Some(info) => {
            assert_eq!(info["step"], 5, "{out}");
            // Trained on the robot demonstrations' tracked poses, not the simulator's.
            assert_eq!(info["pose_source"], "tracked", "{out}");
            assert_eq!(out["policy_eval"]["tasks"].as_array().map(Vec::len), Some(6), "{out}");
        }
        None => assert!(
            out["policy"]["skipped"].as_str().is_some_and(|s| !s.is_empty()),
            "{out}"
        ),
    }
    // Stage 1 on the tracked clips: trained for the steps asked, or skipped with the reason
    // (e.g. every clip rejected by the tracker's QC).
    let world = &out["world_model"];
    match world.get("train") {
        Some(train) => assert_eq!(train["info"]["step"], 20, "{world}"),
        None => assert!(world["skipped"].as_str().is_some_and(|s| !s.is_empty()), "{world}"),
    }
    assert_eq!(out["human_clips"].as_array().unwrap().len(), 2);
    let tasks = out["eval"]["tasks"].as_array().unwrap();
    assert_eq!(tasks.len(), 6);
    assert!(tasks.iter().all(|t| t["successes"] == 1), "{out}");
    let folder = std::path::PathBuf::from(out["folder"].as_str().unwrap());
    assert!(folder.join("eval/eval.md").is_file());
    let rrds = std::fs::read_dir(folder.join("eval/episodes"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "rrd"))
        .count();
    assert_eq!(rrds, 6);
}

/// The most ordinary rerun: `p2pt eval` twice with the same arguments in one folder. Each run gets
/// its own run folder under `recordings/eval/`, and both succeed.
#[test]
fn eval_runs_twice_with_the_same_arguments() {
    let dir = tempfile::tempdir().unwrap();
    let run = || {
        let out = p2pt()
            .current_dir(dir.path())
            .args(["eval", "--task", "knife", "--trials", "1", "--seed", "5", "--json"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let out: Value = serde_json::from_slice(&out.stdout).unwrap();
        let folder = dir.path().join(out["folder"].as_str().unwrap());
        assert!(folder.join("eval.json").is_file(), "{}", folder.display());
        assert_eq!(out["trials"].as_array().unwrap().len(), 1, "{out}");
        folder
    };
    let (first, second) = (run(), run());
    assert_ne!(first, second);
    for folder in [&first, &second] {
        assert!(
            folder.starts_with(dir.path().join("recordings/eval")),
            "{}",
            folder.display()
        );
        let saved = std::fs::read_dir(folder.join("episodes")).unwrap().count();
        assert_eq!(saved, 2, "an episode and its .rrd in {}", folder.display());
    }
}

/// A named output folder that holds an earlier run's files: refused before any work, naming the
/// files and the flag that allows it, the earlier files untouched; `--overwrite` replaces them.
#[test]
fn existing_outputs_are_refused_before_the_work_or_replaced_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name).to_str().unwrap().to_owned();
    let eval = |extra: &[&str]| {
        let mut args = vec!["eval", "--task", "knife", "--trials", "1", "-o"];
        let out = d("eval");
        args.push(&out);
        args.extend_from_slice(extra);
        p2pt().args(&args).output().unwrap()
    };
    assert!(eval(&[]).status.success());
    let report = dir.path().join("eval/eval.json");
    let before = std::fs::read(&report).unwrap();
    let listing = |dir: &std::path::Path| {
        let mut names: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        names.sort();
        names
    };
    let episodes_before = listing(&dir.path().join("eval/episodes"));
    let again = eval(&[]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert_eq!(again.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("eval.json") && stderr.contains("--overwrite"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("(os error"),
        "no raw I/O error after the work: {stderr}"
    );
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert_eq!(
        std::fs::read(&report).unwrap(),
        before,
        "a refused run must not touch the report"
    );
    assert_eq!(
        listing(&dir.path().join("eval/episodes")),
        episodes_before,
        "nor write an episode"
    );
    let replaced = eval(&["--overwrite"]);
    assert!(
        replaced.status.success(),
        "{}",
        String::from_utf8_lossy(&replaced.stderr)
    );

    let collect = |extra: &[&str]| {
        let out = d("robot");
        let mut args = vec![
            "sim",
            "collect",
            "--task",
            "knife",
            "--episodes",
            "1",
            "--no-images",
            "-o",
            &out,
        ];
        args.extend_from_slice(extra);
        p2pt().args(&args).output().unwrap()
    };
    // Exit code 2 with `needle` in the message, and no panic.
    let refused = |out: std::process::Output, needle: &str| {
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(needle) && !stderr.contains("panicked"), "{stderr}");
    };
    assert!(collect(&[]).status.success());
    refused(collect(&[]), "knife_000000.mcap");
    assert!(collect(&["--overwrite"]).status.success());

    let human = |extra: &[&str]| {
        let out = d("human");
        let mut args = vec!["sim", "human", "--clips", "1", "--size", "32x24", "-o", &out];
        args.extend_from_slice(extra);
        p2pt().args(&args).output().unwrap()
    };
    assert!(human(&[]).status.success());
    refused(human(&[]), "--overwrite");
    assert!(human(&["--overwrite"]).status.success());
}

#[test]
fn record_with_scripted_keys_keeps_re_records_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("teleop");
    let keys = dir.path().join("keys.txt");
    // Up and forward from the start; the first take is discarded at 0.6 s ('b').
    std::fs::write(
        &keys,
        "# t key\n0.0 r\n0.0 w\n0.4 r\n0.6 b\n1.0 space\n1.2 x_plus\n1.6 r\n",
    )
    .unwrap();
    let (o, k) = (out.to_str().unwrap(), keys.to_str().unwrap());
    let args = [
        "record",
        "--task",
        "hammer",
        "--episodes",
        "2",
        "--episode-s",
        "1",
        "--countdown-s",
        "0.2",
        "--reset-s",
        "0.2",
        "--no-images",
        "--keys",
        k,
        "-o",
        o,
        "--json",
    ];
    // The first session is watched live: every take (the discarded one too) is a recording.
    let live = dir.path().join("live.rrd");
    let mut watched: Vec<&str> = args.to_vec();
    watched.extend(["--rerun", live.to_str().unwrap()]);
    let report = json(&watched);
    assert!(
        std::fs::metadata(&live).is_ok_and(|m| m.len() > 10_000),
        "no live view in {}",
        live.display()
    );
    let episodes = report["episodes"].as_array().unwrap();
    let kept: Vec<bool> = episodes.iter().map(|e| e["kept"].as_bool().unwrap()).collect();
    assert_eq!(kept, [false, true, true], "{report}");
    assert!(out.join("discarded/hammer_000000.mcap").is_file());
    assert!(out.join("hammer_000001.mcap").is_file() && out.join("hammer_000002.mcap").is_file());
    assert_eq!(episodes[1]["steps"].as_u64(), Some(30), "{report}");
    assert!(
        report["limited"].as_u64().unwrap() > 0,
        "the acceleration limit shapes the first steps: {report}"
    );
    // `info` reads what was recorded; a second session numbers on.
    let info = json(&["info", out.join("hammer_000001.mcap").to_str().unwrap(), "--json"]);
    assert!(info.to_string().contains("teleoperated"), "{info}");
    let again = json(&args);
    let first = again["episodes"][0]["path"].as_str().unwrap();
    assert!(first.ends_with("hammer_000003.mcap"), "{again}");

    bad_input(
        &["record", "--task", "hammer", "--driver", "lathe", "--keys", k],
        "'sim' or 'ur'",
    );
    // A UR driver with no controller behind the address: a clear error naming what it tried.
    let free = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = free.local_addr().unwrap().port().to_string();
    drop(free);
    let out = p2pt()
        .args([
            "record",
            "--task",
            "hammer",
            "--driver",
            "ur",
            "--dashboard-port",
            &port,
            "--keys",
            k,
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!("dashboard 127.0.0.1:{port}")) && stderr.contains("cannot connect"),
        "{stderr}"
    );
    bad_input(&["record", "--task", "hammer", "-o", o], "needs a terminal");
    bad_input(
        &[
            "record",
            "--task",
            "hammer",
            "--keys",
            k,
            "--spacemouse",
            "/nonexistent/hidraw9",
        ],
        "/nonexistent/hidraw9",
    );
    bad_input(&["record", "--task", "lathe", "--keys", k], "lathe");
    let broken = dir.path().join("broken.txt");
    std::fs::write(&broken, "0.0 w\nsoon q\n").unwrap();
    bad_input(
        &["record", "--task", "hammer", "--keys", broken.to_str().unwrap()],
        "broken.txt line 2",
    );
    std::fs::write(&broken, "0.5 ?\n").unwrap();
    bad_input(
        &["record", "--task", "hammer", "--keys", broken.to_str().unwrap()],
        "unknown key '?'",
    );
    let safety = dir.path().join("safety.toml");
    std::fs::write(&safety, "watchdog_s = -1").unwrap();
    bad_input(
        &[
            "record",
            "--task",
            "hammer",
            "--keys",
            k,
            "--safety",
            safety.to_str().unwrap(),
        ],
        "safety.toml",
    );
}

#[test]
fn paper_ablation_runs_end_to_end_resumes_and_refuses_other_settings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ablation");
    let out = out.to_str().unwrap();
    let tiny = [
        "paper",
        "ablation",
        "--demos",
        "1",
        "--clips",
        "2",
        "--wm-steps",
        "4",
        "--policy-steps",
        "3",
        "--trials",
        "1",
        "--max-seconds",
        "1",
        "--variants",
        "p2pt,none",
        "-o",
        out,
        "--json",
    ];
    let first = json(&tiny);
    let variants = first["variants"].as_object().unwrap();
    assert_eq!(variants.len(), 2, "{first}");
    for (name, v) in variants {
        assert_eq!(v["tasks"].as_array().map(Vec::len), Some(6), "{name}: {v}");
        assert_eq!(v["trials"], 6, "{name}: {v}");
        assert_eq!(v["train_steps"], 3, "{name}: {v}");
    }
    // The pose-reading variant acts on the online tracker's pose; `none` reads no pose.
    let p2pt_name = variants["p2pt"]["policy"].as_str().unwrap();
    assert!(p2pt_name.contains("tracked pose"), "{p2pt_name}");
    assert!(
        variants["p2pt"]["tasks"][0]["pose_error_cm"].as_f64().is_some(),
        "{first}"
    );
    assert!(variants["none"]["tasks"][0]["pose_error_cm"].is_null(), "{first}");
    let stages = first["stages"].as_object().unwrap();
    for stage in [
        "collect robot demonstrations",
        "track robot demonstrations",
        "train the world model",
        "train p2pt",
        "evaluate none",
    ] {
        assert!(stages.contains_key(stage), "{stage}: {first}");
    }
    let report = std::fs::read_to_string(dir.path().join("ablation/report.md")).unwrap();
    assert!(report.contains("| p2pt |") && report.contains("| none |"), "{report}");
    let svg = std::fs::read_to_string(dir.path().join("ablation/success.svg")).unwrap();
    assert!(
        svg.contains("<svg") && svg.contains("</svg>") && svg.contains("p2pt"),
        "{svg}"
    );
    // The world model's horizon plot, or the reason it was not evaluated (two clips may leave
    // none held out).
    if first["horizon"].as_array().is_some_and(|h| !h.is_empty()) {
        let svg = std::fs::read_to_string(dir.path().join("ablation/horizon.svg")).unwrap();
        assert!(svg.contains("<svg") && svg.contains("</svg>"), "{svg}");
    } else {
        assert!(report.contains("not evaluated ("), "{report}");
    }
    // A rerun continues: every stage is done, nothing is trained or evaluated again.
    let again = p2pt().args(&tiny[..tiny.len() - 1]).output().unwrap();
    assert!(again.status.success());
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(stderr.contains("done in an earlier run"), "{stderr}");
    let second: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("ablation/report.json")).unwrap()).unwrap();
    assert_eq!(second["stages"], first["stages"]);
    // Other settings in the same folder are refused, naming the folder.
    let mut other = tiny.to_vec();
    other[3] = "2";
    bad_input(&other, "other settings");
    bad_input(&["paper", "ablation", "--variants", "rdt", "-o", out], "rdt");
}
