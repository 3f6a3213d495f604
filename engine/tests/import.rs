//! Inputs other than episodes: a simulated clip written as a BOP scene goes through the pipeline
//! and comes out scored against the scene's own ground truth, keyed by its frame ids; the real
//! LM-O frames in `../shared/data` import with their calibration, poses and millimetre mesh;
//! bad scenes are refused, naming the file and what is wrong.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use p2pt_engine::episode::EpisodeReader;
use p2pt_engine::mesh::LengthUnit;
use p2pt_engine::perception::clip::Clip;
use p2pt_engine::perception::import::{self, ImportSettings, InputKind, Pinhole};
use p2pt_engine::perception::mesh::MeshSource;
use p2pt_engine::perception::pipeline::{self, ImportOptions, Input, PipelineConfig, RunOptions};
use p2pt_engine::pose::Pose;
use p2pt_engine::progress::NoProgress;
use p2pt_engine::tool::{ToolCategory, ToolLibrary};

fn library() -> ToolLibrary {
    ToolLibrary::try_builtin().unwrap()
}

/// Writes a simulated human clip as a BOP scene: frames `first, first + 5, …`, depth PNGs in
/// units of `depth_scale` mm, the tool as object 5 and a second object (id 2) beside it.
fn write_bop_scene(clip: &Clip, dir: &Path, first: u32, depth_scale: f64) -> Vec<u32> {
    std::fs::create_dir_all(dir.join("rgb")).unwrap();
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    let (w, h) = (clip.width() as u32, clip.height() as u32);
    let k = &clip.intrinsics;
    let mut cameras = serde_json::Map::new();
    let mut gt = serde_json::Map::new();
    let mut ids = Vec::new();
    for (i, (frame, truth)) in clip.frames.iter().zip(&clip.ground_truth).enumerate() {
        let id = first + 5 * i as u32;
        ids.push(id);
        let rgb: Vec<u8> = frame.rgb.iter().flatten().copied().collect();
        image::RgbImage::from_raw(w, h, rgb)
            .unwrap()
            .save(dir.join(format!("rgb/{id:06}.png")))
            .unwrap();
        let depth: Vec<u16> = frame
            .depth
            .as_ref()
            .unwrap()
            .iter()
            .map(|&m| (f64::from(m) * 1e3 / depth_scale).round() as u16)
            .collect();
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, depth)
            .unwrap()
            .save(dir.join(format!("depth/{id:06}.png")))
            .unwrap();
        cameras.insert(
            id.to_string(),
            serde_json::json!({
                "cam_K": [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
                "depth_scale": depth_scale,
            }),
        );
        let camera_from_tool = frame.world_from_camera.unwrap().inverse() * truth.unwrap();
        let (r, t) = import::to_bop(&camera_from_tool);
        let (r2, t2) = import::to_bop(&Pose::from_translation(0.1, 0.0, 0.8));
        gt.insert(
            id.to_string(),
            serde_json::json!([
                {"obj_id": 2, "cam_R_m2c": r2, "cam_t_m2c": t2},
                {"obj_id": 5, "cam_R_m2c": r, "cam_t_m2c": t},
            ]),
        );
    }
    std::fs::write(dir.join("scene_camera.json"), serde_json::to_string(&cameras).unwrap()).unwrap();
    std::fs::write(dir.join("scene_gt.json"), serde_json::to_string(&gt).unwrap()).unwrap();
    ids
}

fn simulated_clip(dir: &Path) -> PathBuf {
    let clips = dir.join("clips");
    let config = p2pt_engine::sim::human::HumanClipConfig {
        width: 160,
        height: 120,
        fps: 10.0,
        duration_s: [1.0, 1.0],
        egocentric_fraction: 0.0,
        ..Default::default()
    };
    let mut clip = p2pt_engine::sim::human::generate_clip(&library(), ToolCategory::Cup, 3, &config).unwrap();
    p2pt_engine::sim::human::write_clip(&mut clip, &clips).unwrap()
}

#[test]
fn a_bop_scene_is_tracked_and_scored_against_its_own_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let episode = simulated_clip(dir.path());
    let clip = Clip::read(&episode, None).unwrap();
    let scene = dir.path().join("test").join("000048");
    let ids = write_bop_scene(&clip, &scene, 7, 0.1);

    // A BOP split folder expands to its scenes.
    let inputs = pipeline::expand_inputs(&[dir.path().join("test")]).unwrap();
    assert_eq!(
        inputs,
        vec![Input::Import {
            source: scene.clone(),
            kind: InputKind::BopScene
        }]
    );

    let out = dir.path().join("tracked");
    let mut options = RunOptions::default();
    // Two objects and no object id: refused, listing them; no tool category: refused.
    let config = PipelineConfig::shipped().unwrap();
    options.import.tool = Some(clip.meta.tool);
    let report = pipeline::run(
        std::slice::from_ref(&scene),
        &options,
        &config,
        &library(),
        &out,
        &NoProgress,
    )
    .unwrap();
    assert_eq!(report.failed.len(), 1, "{report:?}");
    assert!(
        report.failed[0].error.contains("[2, 5]") && report.failed[0].bad_input,
        "{:?}",
        report.failed
    );
    options.import.tool = None;
    options.import.object_id = Some(5);
    let report = pipeline::run(
        std::slice::from_ref(&scene),
        &options,
        &config,
        &library(),
        &out,
        &NoProgress,
    )
    .unwrap();
    assert!(report.failed[0].error.contains("--tool"), "{:?}", report.failed);

    options.import.tool = Some(clip.meta.tool);
    let report = pipeline::run(
        std::slice::from_ref(&scene),
        &options,
        &config,
        &library(),
        &out,
        &NoProgress,
    )
    .unwrap();
    assert!(report.failed.is_empty(), "{:?}", report.failed);
    let outcome = &report.processed[0];
    // The scene's depth (0.1 mm units) and ground truth came through: the track is scored and close.
    let errors = outcome.errors.as_ref().expect("scored against scene_gt.json");
    // The import is faithful: the episode it came from tracks the same (depth rounded to 0.1 mm).
    let direct = pipeline::run(
        std::slice::from_ref(&episode),
        &options,
        &config,
        &library(),
        &dir.path().join("direct"),
        &NoProgress,
    )
    .unwrap();
    let direct = direct.processed[0].errors.as_ref().unwrap().mean_add_s_m;
    assert!(
        (direct - errors.mean_add_s_m).abs() < 1e-3,
        "mean ADD-S {:.2} mm from the episode, {:.2} mm from its BOP scene",
        direct * 1e3,
        errors.mean_add_s_m * 1e3
    );
    assert_eq!(errors.errors.add_s_m.len(), ids.len());
    assert!(
        errors.mean_add_s_m < 0.02,
        "mean ADD-S {:.1} mm",
        errors.mean_add_s_m * 1e3
    );

    // The imported episode keeps the frame spacing of the ids, and the BOP output its ids and object.
    let imported = out.join("imported").join("000048.mcap");
    let times: Vec<f64> = Clip::read(&imported, None)
        .unwrap()
        .frames
        .iter()
        .map(|f| f.t)
        .collect();
    assert!((times[1] - 5.0 / 30.0).abs() < 1e-9, "{times:?}");
    let scene_gt: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(out.join("000048.scene_gt.json")).unwrap()).unwrap();
    let keys: Vec<u32> = scene_gt.keys().map(|k| k.parse().unwrap()).collect();
    assert_eq!(keys.len(), ids.len());
    assert!(keys.iter().all(|k| ids.contains(k)), "{keys:?} vs {ids:?}");
    assert_eq!(scene_gt["7"][0]["obj_id"], 5);
    // The tracked episode carries the source media.
    let tracked = EpisodeReader::open(out.join("000048.mcap")).unwrap();
    assert!(tracked.topics().contains(&"/camera/main/depth".to_owned()));
    assert!(tracked.topics().contains(&"/tool/pose".to_owned()));

    // A rerun skips it without importing again.
    let report = pipeline::run(&[scene], &options, &config, &library(), &out, &NoProgress).unwrap();
    assert_eq!(report.skipped.len(), 1);
}

#[test]
fn bad_bop_scenes_and_image_folders_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let episode = simulated_clip(dir.path());
    let clip = Clip::read(&episode, None).unwrap();
    let settings = ImportSettings {
        tool: ToolCategory::Hammer,
        instruction: String::new(),
        fps: 30.0,
        object_id: Some(5),
        intrinsics: None,
    };
    let out = |name: &str| dir.path().join(format!("{name}.mcap"));

    // A frame whose calibration differs from the others.
    let scene = dir.path().join("k");
    let ids = write_bop_scene(&clip, &scene, 0, 1.0);
    let path = scene.join("scene_camera.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut cameras: serde_json::Value = serde_json::from_str(&text).unwrap();
    cameras[ids[3].to_string()]["cam_K"][0] = serde_json::json!(999.0);
    std::fs::write(&path, cameras.to_string()).unwrap();
    let err = import::import_bop_scene(&scene, &settings, &out("k"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("scene_camera.json") && err.contains(&format!("frame {}", ids[3])),
        "{err}"
    );

    // A missing colour image.
    let scene = dir.path().join("rgb");
    let ids = write_bop_scene(&clip, &scene, 0, 1.0);
    std::fs::remove_file(scene.join(format!("rgb/{:06}.png", ids[2]))).unwrap();
    let err = import::import_bop_scene(&scene, &settings, &out("rgb"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&format!("{:06}.png", ids[2])) && err.contains("no colour image"),
        "{err}"
    );

    // An object id the scene lacks; a rotation that is not one.
    let scene = dir.path().join("gt");
    write_bop_scene(&clip, &scene, 0, 1.0);
    let err = import::import_bop_scene(
        &scene,
        &ImportSettings {
            object_id: Some(9),
            ..settings.clone()
        },
        &out("gt9"),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("object id 9") && err.contains("[2, 5]"), "{err}");
    let path = scene.join("scene_gt.json");
    let mut gt: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    gt["5"][1]["cam_R_m2c"] = serde_json::json!([1, 0, 0, 0, 1, 0, 0, 0, -1]);
    std::fs::write(&path, gt.to_string()).unwrap();
    let err = import::import_bop_scene(&scene, &settings, &out("gt"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("scene_gt.json") && err.contains("frame 5"), "{err}");

    // Broken JSON names the file.
    std::fs::write(&path, "{\"0\": [").unwrap();
    let err = import::import_bop_scene(&scene, &settings, &out("json"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("scene_gt.json"), "{err}");

    // An image folder: without intrinsics refused; with them imported, colour only, and
    // tracked without depth.
    let images = scene.join("rgb");
    let err = import::import_image_folder(&images, &settings, &out("images"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("--intrinsics"), "{err}");
    let pinhole = Pinhole::parse("150.0, 150.0, 80, 60").unwrap();
    let imported = import::import_image_folder(
        &images,
        &ImportSettings {
            intrinsics: Some(pinhole),
            ..settings.clone()
        },
        &out("images"),
    )
    .unwrap();
    assert_eq!(imported.frame_names.len(), clip.frames.len());
    assert_eq!(imported.frame_names[1], "000005");
    assert!(!imported.has_depth);
    let report = pipeline::run(
        &[images],
        &RunOptions {
            import: ImportOptions {
                tool: Some(ToolCategory::Hammer),
                intrinsics: Some(pinhole),
                ..Default::default()
            },
            ..RunOptions::default()
        },
        &PipelineConfig::shipped().unwrap(),
        &library(),
        &dir.path().join("out"),
        &NoProgress,
    )
    .unwrap();
    // Colour only: the RGB-only tracker follows it, one pose and quality record per frame.
    assert!(report.failed.is_empty(), "{:?}", report.failed);
    let tracked = report.clips().next().unwrap();
    assert_eq!(tracked.quality.frames, clip.frames.len());
    let poses = Clip::read(&tracked.output, None).unwrap();
    assert_eq!(poses.frames.len(), clip.frames.len());
    for bad in ["150,150,80", "fx,150,80,60"] {
        let err = Pinhole::parse(bad).unwrap_err().to_string();
        assert!(err.contains("--intrinsics") && err.contains(bad), "{err}");
    }
}

#[test]
fn the_real_lmo_frames_import_with_their_calibration_poses_and_millimetre_mesh() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/lmo_driller");
    if !scene.join("scene_camera.json").is_file() {
        eprintln!("skipped: {} is not here (the shared LM-O test frames)", scene.display());
        return;
    }
    assert_eq!(InputKind::of(&scene), Some(InputKind::BopScene));
    let dir = tempfile::tempdir().unwrap();
    let settings = ImportSettings {
        tool: ToolCategory::Hammer,
        instruction: "drill".into(),
        fps: 30.0,
        object_id: None,
        intrinsics: None,
    };
    // Several objects: the drill's id has to be named.
    let err = import::import_bop_scene(&scene, &settings, &dir.path().join("a.mcap"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("--object-id") && err.contains('8'), "{err}");
    let imported = import::import_bop_scene(
        &scene,
        &ImportSettings {
            object_id: Some(8),
            ..settings
        },
        &dir.path().join("lmo.mcap"),
    )
    .unwrap();
    assert_eq!(imported.frame_names.len(), 60);
    assert_eq!(imported.frame_names[0], "000003");
    assert!(!imported.has_depth);
    assert_eq!(imported.ground_truth_frames, 60);
    let clip = Clip::read(&imported.episode, None).unwrap();
    assert_eq!((clip.width(), clip.height()), (640, 480));
    assert!((clip.intrinsics.fx - 572.4).abs() < 0.5, "{:?}", clip.intrinsics);
    // The drill stands about 1 m in front of the Kinect.
    let gt = clip.ground_truth[0].unwrap();
    assert!((0.5..1.5).contains(&gt.translation().z), "{gt:?}");

    // Its model is ASCII PLY in millimetres: 261.5 mm across per models_info.json.
    let tool = MeshSource::File {
        path: scene.join("models/obj_000008.ply"),
        unit: LengthUnit::Millimetre,
        symmetry: Default::default(),
    }
    .load(&library(), ToolCategory::Hammer)
    .unwrap();
    let v = &tool.mesh.vertices;
    let mut diameter: f64 = 0.0;
    for a in v.iter().step_by(5) {
        for b in v.iter().step_by(5) {
            diameter = diameter.max((a - b).norm());
        }
    }
    assert!((diameter - 0.2615).abs() < 0.003, "diameter {:.1} mm", diameter * 1e3);
}
