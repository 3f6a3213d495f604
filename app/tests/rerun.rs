//! `log-rerun` end to end: episodes written with the engine's writer, logged to `.rrd` files,
//! read back with Rerun's own decoder (and `rerun rrd verify` where the CLI is installed).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

// The app is a binary crate; its logging module is compiled into this test as it is.
#[path = "../src/rerun_log.rs"]
#[allow(dead_code)]
mod rerun_log;

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufReader;
use std::path::{Path, PathBuf};

use assert_cmd::Command;
use nalgebra::Vector3;
use p2pt_engine::episode::{
    EpisodeError, EpisodeMeta, EpisodeWriter, ImageFormat, Intrinsics, Record, Source, WriterOptions,
};
use p2pt_engine::pose::Pose;
use p2pt_engine::robot::RobotModel;
use p2pt_engine::tool::ToolCategory;
use rerun::log::{Chunk, LogMsg};

const FPS: f64 = 15.0;
const CAMERAS: [&str; 2] = ["front", "wrist"];

fn jpeg(width: u32, height: u32, shade: u8) -> Vec<u8> {
    let img = image::RgbImage::from_fn(width, height, |x, y| image::Rgb([shade, (x * 8) as u8, (y * 8) as u8]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Jpeg).unwrap();
    out.into_inner()
}

fn png_mask(width: u32, height: u32) -> Vec<u8> {
    let img = image::GrayImage::from_fn(width, height, |x, _| image::Luma([if x < width / 2 { 0 } else { 255 }]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

fn tool_pose(k: usize) -> Pose {
    let s = k as f64 * 0.01;
    Pose::from_translation_axis_angle(Vector3::new(0.5 + s, 0.1, 0.3 + s / 2.0), Vector3::new(0.0, 0.0, s))
}

/// A rollout of `frames` frames at [`FPS`]: two cameras (JPEG, one with depth and mask), joint
/// states, gripper, actions, tool poses (and ground truth), quality; one prediction and one
/// action chunk at frame 1.
fn write_episode(dir: &Path, name: &str, frames: usize) -> PathBuf {
    let path = dir.join(format!("{name}.mcap"));
    let meta = EpisodeMeta::new("hammer", ToolCategory::Hammer, "hammer the nail", Source::Rollout, FPS);
    let writer = EpisodeWriter::create(&path, &meta, WriterOptions::default()).unwrap();
    let (w, h) = (16, 12);
    writer
        .write(Record::Transform {
            t: 0.0,
            parent: "world".into(),
            child: "base".into(),
            parent_from_child: Pose::from_translation(0.0, 0.0, 0.8),
        })
        .unwrap();
    writer
        .write(Record::Transform {
            t: 0.0,
            parent: "world".into(),
            child: "camera_front".into(),
            parent_from_child: Pose::from_translation(1.0, 0.0, 1.5),
        })
        .unwrap();
    writer
        .write(Record::Transform {
            t: 0.0,
            parent: "base".into(),
            child: "wrist".into(),
            parent_from_child: Pose::from_translation(0.2, 0.0, 0.4),
        })
        .unwrap();
    for camera in CAMERAS {
        writer
            .write(Record::Calibration {
                t: 0.0,
                camera: camera.into(),
                intrinsics: Intrinsics::d435(w, h),
            })
            .unwrap();
    }
    for k in 0..frames {
        let t = k as f64 / FPS;
        for (c, camera) in CAMERAS.iter().enumerate() {
            writer
                .write(Record::Image {
                    t,
                    camera: (*camera).into(),
                    format: ImageFormat::Jpeg,
                    data: jpeg(w, h, (40 * c + k) as u8),
                })
                .unwrap();
        }
        writer
            .write(Record::Depth {
                t,
                camera: "front".into(),
                width: w,
                height: h,
                millimetres: (0..w * h).map(|i| 500 + i as u16).collect(),
            })
            .unwrap();
        writer
            .write(Record::Mask {
                t,
                camera: "front".into(),
                png: png_mask(w, h),
            })
            .unwrap();
        let q: Vec<f64> = (0..6).map(|j| 0.1 * j as f64 + 0.01 * k as f64).collect();
        let mut positions = q.clone();
        positions.push(0.2);
        writer
            .write(Record::JointState {
                t,
                positions,
                velocities: vec![0.0; 7],
            })
            .unwrap();
        writer
            .write(Record::Gripper {
                t,
                width: 0.08,
                angle: 0.2,
            })
            .unwrap();
        writer
            .write(Record::Action {
                t,
                joint_targets: q.clone(),
                gripper: 0.08,
            })
            .unwrap();
        writer
            .write(Record::ToolPose {
                t,
                frame: "world".into(),
                frame_from_tool: tool_pose(k),
                ground_truth: false,
            })
            .unwrap();
        writer
            .write(Record::ToolPose {
                t,
                frame: "world".into(),
                frame_from_tool: tool_pose(k),
                ground_truth: true,
            })
            .unwrap();
        writer
            .write(Record::Quality {
                t,
                values: vec![("mask_iou".into(), 0.9), ("depth residual".into(), 0.004)],
            })
            .unwrap();
        if k == 1 {
            writer
                .write(Record::PredictedPoses {
                    t,
                    frame: "world".into(),
                    poses: (k..k + 4).map(tool_pose).collect(),
                })
                .unwrap();
            writer
                .write(Record::ActionChunk {
                    t,
                    dt: 1.0 / FPS,
                    actions: (0..4)
                        .map(|i| {
                            let mut a: Vec<f64> = q.iter().map(|v| v + 0.05 * i as f64).collect();
                            a.push(0.08);
                            a
                        })
                        .collect(),
                })
                .unwrap();
        }
    }
    writer.finish().unwrap();
    path
}

/// What one recording of an `.rrd` holds.
#[derive(Debug, Default)]
struct Recording {
    /// Rows per entity, static and temporal apart.
    static_rows: BTreeMap<String, usize>,
    temporal_rows: BTreeMap<String, usize>,
    /// Component identifiers per entity (e.g. `EncodedImage:blob`).
    components: BTreeMap<String, BTreeSet<String>>,
    /// Values of the `frame` and `time` timelines per entity.
    frames: BTreeMap<String, Vec<i64>>,
    times_ns: BTreeMap<String, Vec<i64>>,
}

impl Recording {
    fn temporal(&self, entity: &str) -> usize {
        self.temporal_rows.get(entity).copied().unwrap_or(0)
    }

    fn is_static(&self, entity: &str) -> bool {
        self.static_rows.get(entity).copied().unwrap_or(0) > 0
    }

    fn has_component(&self, entity: &str, component: &str) -> bool {
        self.components.get(entity).is_some_and(|c| c.contains(component))
    }

    /// Entities logged by us (the SDK's own `__properties` left out).
    fn entities(&self) -> BTreeSet<String> {
        self.static_rows
            .keys()
            .chain(self.temporal_rows.keys())
            .filter(|e| !e.starts_with("/__"))
            .cloned()
            .collect()
    }

    fn rows(&self) -> usize {
        let ours = |m: &BTreeMap<String, usize>| {
            m.iter()
                .filter(|(e, _)| !e.starts_with("/__"))
                .map(|(_, n)| n)
                .sum::<usize>()
        };
        ours(&self.static_rows) + ours(&self.temporal_rows)
    }
}

/// Reads an `.rrd` with Rerun's decoder: each recording by id.
fn read_rrd(path: &Path) -> BTreeMap<String, Recording> {
    let file = std::fs::File::open(path).unwrap();
    let decoder = re_log_encoding::DecoderApp::decode_eager(BufReader::new(file)).unwrap();
    let mut out: BTreeMap<String, Recording> = BTreeMap::new();
    for msg in decoder {
        let LogMsg::ArrowMsg(store_id, arrow) = msg.unwrap() else {
            continue;
        };
        assert!(store_id.is_recording(), "unexpected store {store_id}");
        let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
        let rec = out.entry(store_id.recording_id().to_string()).or_default();
        let entity = chunk.entity_path().to_string();
        let rows = if chunk.is_static() {
            &mut rec.static_rows
        } else {
            &mut rec.temporal_rows
        };
        *rows.entry(entity.clone()).or_default() += chunk.num_rows();
        let components = rec.components.entry(entity.clone()).or_default();
        for descriptor in chunk.component_descriptors() {
            components.insert(descriptor.component.to_string());
        }
        for (timeline, column) in chunk.timelines() {
            let values = match timeline.as_str() {
                "frame" => rec.frames.entry(entity.clone()).or_default(),
                "time" => rec.times_ns.entry(entity.clone()).or_default(),
                other => panic!("unexpected timeline '{other}' on {entity}"),
            };
            values.extend_from_slice(column.times_raw());
        }
    }
    for rec in out.values_mut() {
        rec.frames.values_mut().for_each(|v| v.sort_unstable());
        rec.times_ns.values_mut().for_each(|v| v.sort_unstable());
    }
    out
}

fn model() -> RobotModel {
    RobotModel::from_urdf_file(p2pt_engine::assets::ur10e_urdf()).unwrap()
}

#[test]
fn an_episode_becomes_an_rrd_with_the_documented_layout() {
    let dir = tempfile::tempdir().unwrap();
    let frames = 5;
    let episode = write_episode(dir.path(), "rollout", frames);
    let out = dir.path().join("rollout.rrd");
    let log = rerun_log::log_path(&episode, Some(&out), None).unwrap();
    assert_eq!(log.destination, rerun_log::Destination::File(out.clone()));
    assert_eq!(log.episodes.len(), 1);
    let summary = log.episodes[0].summary;
    assert_eq!(summary.frames, frames);

    let recordings = read_rrd(&out);
    assert_eq!(recordings.len(), 1, "{:?}", recordings.keys());
    let (id, rec) = recordings.iter().next().unwrap();
    assert_eq!(id, &log.episodes[0].recording_id);

    // Static: a mesh per robot link with visuals (with normals and colour), the tool, the text.
    let model = model();
    let visual_links: Vec<&str> = model
        .links
        .iter()
        .filter(|l| !l.visuals.is_empty())
        .map(|l| l.name.as_str())
        .collect();
    assert!(visual_links.len() >= 8, "{visual_links:?}");
    for link in &visual_links {
        let e = format!("/world/robot/{link}");
        assert!(rec.is_static(&e), "no static mesh at {e}");
        assert!(rec.has_component(&e, "Mesh3D:vertex_positions"), "{e}");
        assert!(rec.has_component(&e, "Mesh3D:vertex_normals"), "{e}");
        assert!(
            rec.has_component(&e, "Mesh3D:albedo_factor") || rec.has_component(&e, "Mesh3D:vertex_colors"),
            "{e}"
        );
        // One FK transform per joint state.
        assert_eq!(rec.temporal(&e), frames, "{e}");
        assert!(rec.has_component(&e, "Transform3D:quaternion"), "{e}");
    }
    assert!(rec.is_static("/world/tool/mesh"));
    assert!(rec.has_component("/world/tool/mesh", "Mesh3D:triangle_indices"));
    assert!(rec.is_static("/instruction"));
    assert!(rec.has_component("/instruction", "TextDocument:text"));

    // Cameras: pinhole + transform, one image per frame each, depth and mask.
    for camera in CAMERAS {
        let e = format!("/world/camera/{camera}");
        assert!(rec.has_component(&e, "Pinhole:image_from_camera"), "{e}");
        assert!(
            rec.has_component(&e, "Transform3D:translation"),
            "{e}: no camera transform"
        );
        let image = format!("{e}/image");
        assert_eq!(rec.temporal(&image), frames, "{image}");
        assert!(rec.has_component(&image, "EncodedImage:blob"));
        assert!(rec.has_component(&image, "EncodedImage:media_type"));
        assert_eq!(rec.frames[&image], (0..frames as i64).collect::<Vec<_>>(), "{image}");
    }
    assert_eq!(rec.temporal("/world/camera/front/depth"), frames);
    assert!(rec.has_component("/world/camera/front/depth", "DepthImage:meter"));
    assert_eq!(rec.temporal("/world/camera/front/mask"), frames);

    // The `time` timeline holds t = k / fps as nanoseconds; `frame` = round(t · fps).
    let expected_ns: Vec<i64> = (0..frames).map(|k| (k as f64 / FPS * 1e9).round() as i64).collect();
    let got_ns = &rec.times_ns["/world/camera/front/image"];
    assert_eq!(got_ns.len(), frames);
    for (got, want) in got_ns.iter().zip(&expected_ns) {
        assert!((got - want).abs() <= 1_000, "time {got} ns, expected {want} ns");
    }

    // Robot base from /tf, tool, ground truth as axes, trajectory, predictions, chunk.
    assert_eq!(rec.temporal("/world/robot"), 1);
    assert_eq!(rec.temporal("/world/tool"), frames);
    assert!(rec.has_component("/world/tool", "TransformAxes3D:axis_length"));
    assert_eq!(rec.temporal("/world/tool_ground_truth"), frames);
    assert!(!rec.components.contains_key("/world/tool_ground_truth/mesh"));
    assert_eq!(rec.temporal("/world/tool_trajectory/0"), frames);
    assert!(rec.has_component("/world/tool_trajectory/0", "LineStrips3D:strips"));
    assert_eq!(rec.temporal("/world/predicted"), 1);
    assert!(rec.has_component("/world/predicted", "LineStrips3D:strips"));
    assert!(rec.has_component("/world/predicted/axes", "Arrows3D:vectors"));
    assert_eq!(rec.frames["/world/predicted"], vec![1]);
    assert_eq!(rec.temporal("/world/action_chunk"), 1);
    assert!(rec.has_component("/world/action_chunk", "LineStrips3D:strips"));

    // Plots.
    for name in model.dof_names() {
        assert_eq!(rec.temporal(&format!("/plots/joints/{name}")), frames, "{name}");
    }
    for e in [
        "/plots/gripper/width",
        "/plots/action/shoulder_pan_joint",
        "/plots/action/gripper",
        "/plots/tool/x",
        "/plots/tool/rz",
        "/plots/quality/mask_iou",
    ] {
        assert_eq!(rec.temporal(e), frames, "{e}");
        assert!(rec.has_component(e, "Scalars:scalars"), "{e}");
    }
    // A name with a space is one escaped path part, not two.
    assert!(
        rec.entities()
            .iter()
            .any(|e| e.starts_with("/plots/quality/depth") && e.contains("residual")),
        "{:?}",
        rec.entities()
    );

    // The summary counts what the file holds.
    assert_eq!(summary.entities, rec.entities().len(), "{:?}", rec.entities());
    assert_eq!(summary.messages, rec.rows());
}

#[test]
fn frames_follow_the_episode_frame_rate() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("slow.mcap");
    let fps = 4.0;
    let meta = EpisodeMeta::new("pour", ToolCategory::Cup, "pour", Source::Human, fps);
    let writer = EpisodeWriter::create(&path, &meta, WriterOptions::default()).unwrap();
    // t = 0, 0.25, 0.5 and a jittered 0.76 s → frames 0, 1, 2, 3.
    for t in [0.0, 0.25, 0.5, 0.76] {
        writer
            .write(Record::Quality {
                t,
                values: vec![("iou".into(), t)],
            })
            .unwrap();
    }
    writer.finish().unwrap();
    let out = dir.path().join("slow.rrd");
    let log = rerun_log::log_path(&path, Some(&out), None).unwrap();
    assert_eq!(log.episodes[0].summary.frames, 4);
    let recordings = read_rrd(&out);
    let rec = recordings.values().next().unwrap();
    assert_eq!(rec.frames["/plots/quality/iou"], vec![0, 1, 2, 3]);
    // No robot or tool in an episode without joint states or tool poses.
    assert!(
        rec.entities()
            .iter()
            .all(|e| !e.starts_with("/world/robot") && !e.starts_with("/world/tool"))
    );
}

#[test]
fn a_folder_becomes_one_recording_per_episode_in_one_file() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir(&data).unwrap();
    write_episode(&data, "a", 3);
    write_episode(&data, "b", 4);
    std::fs::write(data.join("notes.txt"), "not an episode").unwrap();
    let out = dir.path().join("all.rrd");
    let log = rerun_log::log_path(&data, Some(&out), None).unwrap();
    let names: Vec<&str> = log.episodes.iter().map(|e| e.recording_name.as_str()).collect();
    assert_eq!(names, ["a", "b"]);
    let recordings = read_rrd(&out);
    assert_eq!(recordings.len(), 2);
    for (episode, frames) in log.episodes.iter().zip([3, 4]) {
        let rec = &recordings[&episode.recording_id];
        assert_eq!(
            rec.temporal("/world/camera/front/image"),
            frames,
            "{}",
            episode.recording_name
        );
        assert_eq!(episode.summary.frames, frames);
    }
}

#[test]
fn bad_inputs_are_reported_as_such() {
    let dir = tempfile::tempdir().unwrap();
    let is_input = |e: &anyhow::Error| e.downcast_ref::<rerun_log::InputError>().is_some();

    let missing = rerun_log::log_path(&dir.path().join("missing.mcap"), None, None).unwrap_err();
    assert!(is_input(&missing), "{missing:#}");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let e = rerun_log::log_path(&empty, Some(&dir.path().join("x.rrd")), None).unwrap_err();
    assert!(is_input(&e) && e.to_string().contains("no *.mcap"), "{e:#}");

    let episode = write_episode(dir.path(), "ok", 1);
    let out = dir.path().join("both.rrd");
    let e = rerun_log::log_path(&episode, Some(&out), Some("127.0.0.1:9876".into())).unwrap_err();
    assert!(is_input(&e), "{e:#}");
    assert!(!out.exists(), "nothing is written when the arguments conflict");

    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, "this is not mcap").unwrap();
    let e = rerun_log::log_path(&garbage, Some(&dir.path().join("g.rrd")), None).unwrap_err();
    assert!(e.downcast_ref::<EpisodeError>().is_some(), "{e:#}");

    let zero_fps = dir.path().join("zero.mcap");
    let meta = EpisodeMeta::new("pour", ToolCategory::Cup, "pour", Source::Human, 0.0);
    EpisodeWriter::create(&zero_fps, &meta, WriterOptions::default())
        .unwrap()
        .finish()
        .unwrap();
    let e = rerun_log::log_path(&zero_fps, Some(&dir.path().join("z.rrd")), None).unwrap_err();
    assert!(is_input(&e) && format!("{e:#}").contains("fps"), "{e:#}");
}

#[test]
fn streaming_without_a_viewer_fails_instead_of_hanging() {
    let dir = tempfile::tempdir().unwrap();
    let episode = write_episode(dir.path(), "ep", 2);
    // Port 1 on the loopback: nothing listens there.
    let e = rerun_log::log_path(&episode, None, Some("127.0.0.1:1".into())).unwrap_err();
    assert!(e.downcast_ref::<rerun_log::InputError>().is_none(), "{e:#}");
    assert!(format!("{e:#}").contains("127.0.0.1:1"), "{e:#}");
}

fn p2pt() -> Command {
    Command::cargo_bin("p2pt").unwrap()
}

#[test]
fn the_cli_writes_the_default_rrd_and_reports_json() {
    let dir = tempfile::tempdir().unwrap();
    let episode = write_episode(dir.path(), "cli_episode", 2);
    let work = dir.path().join("work");
    std::fs::create_dir(&work).unwrap();
    let out = p2pt()
        .current_dir(&work)
        .args(["log-rerun", episode.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["destination"]["file"], "cli_episode.rrd");
    assert_eq!(json["episodes"][0]["summary"]["frames"], 2);
    let rrd = work.join("cli_episode.rrd");
    assert_eq!(
        read_rrd(&rrd)
            .values()
            .next()
            .unwrap()
            .temporal("/world/camera/wrist/image"),
        2
    );

    // Bad input exits 2: a missing episode, and -o together with --connect.
    for args in [
        vec!["log-rerun", "missing.mcap"],
        vec![
            "log-rerun",
            episode.to_str().unwrap(),
            "-o",
            "x.rrd",
            "--connect",
            "127.0.0.1:9876",
        ],
    ] {
        let out = p2pt().current_dir(&work).args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    assert!(!work.join("x.rrd").exists());
}

/// `rerun rrd verify` from the Rerun CLI (PyPI `rerun-sdk==0.36.3`), where it is installed.
#[test]
fn the_rerun_cli_verifies_the_rrd() {
    let found = std::process::Command::new("rerun")
        .arg("--version")
        .stdin(std::process::Stdio::null())
        .output();
    // A pyenv shim without the package runs but fails: that is "absent" too.
    let version = match found {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).into_owned(),
        _ => {
            eprintln!("skipped: the `rerun` CLI is not on PATH (pip install rerun-sdk==0.36.3)");
            return;
        }
    };
    if !version.contains("0.36.3") {
        eprintln!("note: `rerun --version` says {version:?}, the SDK is 0.36.3");
    }
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir(&data).unwrap();
    write_episode(&data, "a", 3);
    write_episode(&data, "b", 2);
    let out = dir.path().join("verify.rrd");
    rerun_log::log_path(&data, Some(&out), None).unwrap();
    let verify = |path: &Path| {
        let o = std::process::Command::new("rerun")
            .args(["rrd", "verify"])
            .arg(path)
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap();
        format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        )
    };
    let text = verify(&out);
    assert!(
        text.contains("1 file verified without error"),
        "rerun rrd verify said:\n{text}"
    );
    // The check can fail: a file that is not an .rrd is not verified.
    let fake = dir.path().join("fake.rrd");
    std::fs::write(&fake, "not an rrd").unwrap();
    let text = verify(&fake);
    assert!(!text.contains("1 file verified without error"), "{text}");
}

/// The live view (what `p2pt record --rerun` writes): episodes sent a period at a time become
/// one recording each, with the same layout as a logged episode file.
#[test]
fn the_live_view_logs_each_episode_as_it_is_sent() {
    let dir = tempfile::tempdir().unwrap();
    let frames = 4;
    let episode = write_episode(dir.path(), "take", frames);
    let reader = p2pt_engine::episode::EpisodeReader::open(&episode).unwrap();
    let records: Vec<Record> = reader.records().map(|r| r.unwrap()).collect();
    let meta = reader.meta().clone();
    // Periods: the records of each time together, as the rig's tick gives them.
    let mut periods: Vec<Vec<Record>> = Vec::new();
    for r in records {
        match periods.last_mut() {
            Some(p) if p[0].time() == r.time() => p.push(r),
            _ => periods.push(vec![r]),
        }
    }
    assert_eq!(periods.len(), frames);
    let out = dir.path().join("live.rrd");
    let mut view = rerun_log::LiveView::open(rerun_log::Destination::File(out.clone())).unwrap();
    for take in ["take 1", "take 2"] {
        view.begin(take, &meta, &periods[0]).unwrap();
        for p in &periods[1..] {
            view.send(p);
        }
        let summary = view.end().unwrap().unwrap();
        assert_eq!(summary.frames, frames, "{take}");
    }
    assert_eq!(view.dropped, 0);
    view.close().unwrap();
    let recordings = read_rrd(&out);
    assert_eq!(recordings.len(), 2);
    for rec in recordings.values() {
        let link = model()
            .links
            .iter()
            .find(|l| !l.visuals.is_empty())
            .map(|l| format!("/world/robot/{}", l.name))
            .unwrap();
        assert!(rec.is_static(&link), "{link}");
        assert_eq!(rec.temporal(&link), frames, "{link}");
        assert_eq!(rec.temporal("/world/camera/front/image"), frames);
        assert!(rec.is_static("/instruction"));
    }
}
