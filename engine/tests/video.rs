//! Video input: an H.264 MP4 made with the system `ffmpeg` from rendered frames is imported
//! frame by frame (sizes, times, colours), tracked by the pipeline without depth, and broken or
//! empty files are refused by name. Skipped with a message where `ffmpeg` is not installed
//! (`scripts/setup.sh` installs it).
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::process::Command;

use nalgebra::{UnitQuaternion, Vector3};

use p2pt_engine::episode::{Intrinsics, Verification};
use p2pt_engine::mesh::primitives::box_mesh;
use p2pt_engine::perception::clip::Clip;
use p2pt_engine::perception::import::{self, ImportSettings, InputKind, Pinhole};
use p2pt_engine::perception::mesh::MeshSource;
use p2pt_engine::perception::pipeline::{self, ImportOptions, PipelineConfig, RunOptions};
use p2pt_engine::pose::Pose;
use p2pt_engine::progress::NoProgress;
use p2pt_engine::render::{Camera, Frame, Renderer, Scene};
use p2pt_engine::tool::{ToolCategory, ToolLibrary};

fn ffmpeg() -> bool {
    let ok = Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        eprintln!("skipped: no ffmpeg program on the PATH (scripts/setup.sh installs it)");
    }
    ok
}

/// Renders `n` frames of a hammer sliding over a table to `dir/000000.png`, … and returns them.
fn render_frames(dir: &Path, n: usize) -> Vec<Vec<[u8; 3]>> {
    let library = ToolLibrary::try_builtin().unwrap();
    let spec = library.get(ToolCategory::Hammer).unwrap();
    let tool = MeshSource::Template(Some(ToolCategory::Hammer))
        .load(&library, ToolCategory::Hammer)
        .unwrap();
    let k = Intrinsics::d435(320, 240);
    let camera = Camera::look_at(
        k.clone(),
        nalgebra::Point3::new(-0.45, 0.0, 0.55),
        nalgebra::Point3::new(0.0, 0.0, 0.0),
        Vector3::z(),
    )
    .unwrap();
    let mut frames = Vec::new();
    for i in 0..n {
        let mut scene = Scene::new();
        let table = box_mesh([1.6, 1.6, 0.04]).unwrap();
        scene
            .add(&table, Pose::from_translation(0.0, 0.0, -0.02), 2, [120, 110, 100])
            .unwrap();
        let pose = Pose::from_parts(
            Vector3::new(0.05 - 0.004 * i as f64, -0.02, 0.02),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5 + 0.02 * i as f64),
        ) * spec.table_from_tool_rest;
        scene.add(&tool.mesh, pose, 1, [200, 60, 40]).unwrap();
        let mut frame = Frame::new(k.width, k.height);
        Renderer::new().render(&scene, &camera, &mut frame).unwrap();
        let image = image::RgbImage::from_raw(k.width, k.height, frame.rgb_bytes().to_vec()).unwrap();
        image.save(dir.join(format!("{i:06}.png"))).unwrap();
        frames.push(frame.rgb().to_vec());
    }
    frames
}

fn settings() -> ImportSettings {
    ImportSettings {
        tool: ToolCategory::Hammer,
        instruction: "hammer".into(),
        fps: 30.0,
        object_id: None,
        intrinsics: Some({
            let k = Intrinsics::d435(320, 240);
            Pinhole::parse(&format!("{},{},{},{}", k.fx, k.fy, k.cx, k.cy)).unwrap()
        }),
    }
}

#[test]
fn an_mp4_is_imported_frame_by_frame_and_tracked_without_depth() {
    if !ffmpeg() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let frames_dir = dir.path().join("frames");
    std::fs::create_dir(&frames_dir).unwrap();
    let rendered = render_frames(&frames_dir, 12);
    let video = dir.path().join("hammer.mp4");
    let status = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-framerate", "30", "-i"])
        .arg(frames_dir.join("%06d.png"))
        .args(["-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "12"])
        .arg(&video)
        .status()
        .unwrap();
    assert!(status.success(), "ffmpeg could not encode the test video");
    assert_eq!(InputKind::of(&video), Some(InputKind::Video));

    let imported = import::import_video(&video, &settings(), &dir.path().join("video.mcap")).unwrap();
    assert_eq!(imported.frame_names.len(), 12);
    assert!(!imported.has_depth);
    let clip = Clip::read(&imported.episode, None).unwrap();
    assert_eq!((clip.width(), clip.height()), (320, 240));
    assert_eq!(clip.frames.len(), 12);
    for (i, (frame, truth)) in clip.frames.iter().zip(&rendered).enumerate() {
        assert!((frame.t - i as f64 / 30.0).abs() < 1e-3, "frame {i} at {} s", frame.t);
        // H.264 at crf 12 and JPEG at 95 are lossy, but not by much.
        let diff: f64 = frame
            .rgb
            .iter()
            .zip(truth)
            .map(|(a, b)| (0..3).map(|c| f64::from(a[c].abs_diff(b[c]))).sum::<f64>() / 3.0)
            .sum::<f64>()
            / truth.len() as f64;
        assert!(diff < 4.0, "frame {i}: mean difference {diff:.1} levels");
    }

    // The pipeline tracks it from colour alone: a pose and a quality record per frame.
    let out = dir.path().join("tracked");
    let options = RunOptions {
        import: ImportOptions {
            tool: Some(ToolCategory::Hammer),
            intrinsics: settings().intrinsics,
            ..ImportOptions::default()
        },
        ..RunOptions::default()
    };
    let library = ToolLibrary::try_builtin().unwrap();
    let report = pipeline::run(
        std::slice::from_ref(&video),
        &options,
        &PipelineConfig::shipped().unwrap(),
        &library,
        &out,
        &NoProgress,
    )
    .unwrap();
    assert!(report.failed.is_empty(), "{:?}", report.failed);
    let tracked = report.clips().next().unwrap();
    assert_eq!(tracked.quality.frames, 12);
    // Without depth a clip goes to a person at best, never accepted unseen.
    assert_ne!(tracked.decision, Verification::Accepted, "{}", tracked.note);
    assert!(out.join("hammer.mp4.scene_gt.json").is_file());
}

#[test]
fn broken_or_empty_videos_are_refused_by_name() {
    if !ffmpeg() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.mp4");
    std::fs::write(&empty, b"").unwrap();
    let err = import::import_video(&empty, &settings(), &dir.path().join("a.mcap"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("empty.mp4") && err.contains("no video frames"), "{err}");
    let text = dir.path().join("notes.mov");
    std::fs::write(&text, "this is not a video\n").unwrap();
    let err = import::import_video(&text, &settings(), &dir.path().join("b.mcap"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("notes.mov"), "{err}");
    // No calibration: refused before decoding.
    let err = import::import_video(
        &text,
        &ImportSettings {
            intrinsics: None,
            ..settings()
        },
        &dir.path().join("c.mcap"),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("--intrinsics") && err.contains("notes.mov"), "{err}");
    assert!(!dir.path().join("a.mcap").exists() && !dir.path().join("b.mcap").exists());
}
