//! Pixels to poses on rendered frames: registration from an unknown start, tracking, symmetric
//! spin, lost tracks, and bad input; then the pipeline end to end on a simulated human clip; the
//! RGB-only tracker on colour frames, and on the real LM-O frames in `../shared/data` (skipped
//! with a message when they are absent).
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};

use p2pt_engine::episode::Intrinsics;
use p2pt_engine::mesh::LengthUnit;
use p2pt_engine::mesh::primitives::box_mesh;
use p2pt_engine::metrics;
use p2pt_engine::perception::clip::{Clip, Observation};
use p2pt_engine::perception::fit::{MeshFitConfig, ScaleFit, fit_scale, scaled};
use p2pt_engine::perception::import::{self, ImportSettings};
use p2pt_engine::perception::mesh::{MeshSource, ToolModel};
use p2pt_engine::perception::pipeline::{self, PipelineConfig, RunOptions};
use p2pt_engine::perception::rgb::{RgbTracker, RgbTrackerConfig};
use p2pt_engine::perception::segment::{DepthSegmenter, DepthSegmenterConfig, Mask, MaskFolder, Segmenter};
use p2pt_engine::perception::track::{Tracker, TrackerConfig};
use p2pt_engine::pose::Pose;
use p2pt_engine::progress::NoProgress;
use p2pt_engine::render::{Camera, Frame, Renderer, Scene};
use p2pt_engine::tool::{ToolCategory, ToolLibrary};

fn library() -> ToolLibrary {
    ToolLibrary::try_builtin().unwrap()
}

fn model(category: ToolCategory) -> ToolModel {
    MeshSource::Template(Some(category)).load(&library(), category).unwrap()
}

/// A camera 0.7 m above a table, looking down at 50°: `camera_from_world`.
fn camera_from_world() -> Pose {
    let camera = Camera::look_at(
        Intrinsics::d435(320, 240),
        nalgebra::Point3::new(-0.45, 0.0, 0.55),
        nalgebra::Point3::new(0.0, 0.0, 0.0),
        Vector3::z(),
    )
    .unwrap();
    camera.world_from_camera.inverse()
}

/// Renders the tool at `world_from_tool` over a table (top at z = 0) into an observation.
fn observe(tool: &ToolModel, world_from_tool: &Pose, show_tool: bool) -> Observation {
    let shown: &[Pose] = if show_tool {
        std::slice::from_ref(world_from_tool)
    } else {
        &[]
    };
    observe_copies(tool, shown)
}

/// Renders a copy of the tool at each of `world_from_tool` over a table (top at z = 0).
fn observe_copies(tool: &ToolModel, world_from_tool: &[Pose]) -> Observation {
    let k = Intrinsics::d435(320, 240);
    let mut scene = Scene::new();
    let table = box_mesh([1.6, 1.6, 0.04]).unwrap();
    scene
        .add(&table, Pose::from_translation(0.0, 0.0, -0.02), 2, [120, 110, 100])
        .unwrap();
    for pose in world_from_tool {
        scene.add(&tool.mesh, *pose, 1, [200, 60, 40]).unwrap();
    }
    let camera = Camera::new(k.clone(), camera_from_world().inverse());
    let mut frame = Frame::new(k.width, k.height);
    Renderer::new().render(&scene, &camera, &mut frame).unwrap();
    Observation {
        t: 0.0,
        rgb: frame.rgb().to_vec(),
        depth: Some(frame.depth().to_vec()),
        world_from_camera: Some(camera.world_from_camera),
    }
}

fn tool_on_table(tool: &ToolModel, x: f64, y: f64, yaw: f64, lift: f64) -> Pose {
    let rest = library().get(tool.category.unwrap()).unwrap().table_from_tool_rest;
    Pose::from_parts(
        Vector3::new(x, y, lift),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    ) * rest
}

fn add_s(tool: &ToolModel, pred: &Pose, gt: &Pose) -> f64 {
    let points = tool.mesh.sample_surface(500, 3);
    metrics::add_s(pred, gt, &points).unwrap()
}

fn candidates(obs: &Observation) -> Mask {
    let mut seg = DepthSegmenter::new(DepthSegmenterConfig::default()).unwrap();
    seg.segment(0, obs, &Intrinsics::d435(320, 240)).unwrap().0
}

#[test]
fn registration_from_an_unknown_start_converges() {
    for (category, yaw) in [
        (ToolCategory::Hammer, 0.7),
        (ToolCategory::Spatula, -2.0),
        (ToolCategory::Cup, 1.0),
    ] {
        let tool = model(category);
        let gt_world = tool_on_table(&tool, 0.05, -0.04, yaw, 0.03);
        let obs = observe(&tool, &gt_world, true);
        let mask = candidates(&obs);
        assert!(
            mask.count() > 100,
            "{category}: the segmenter found {} pixels",
            mask.count()
        );
        let mut tracker = Tracker::new(&tool, &Intrinsics::d435(320, 240), TrackerConfig::default()).unwrap();
        let estimate = tracker.step(&obs, &mask).unwrap();
        let gt = camera_from_world() * gt_world;
        let error = add_s(&tool, &estimate.camera_from_tool, &gt);
        assert!(estimate.registered);
        assert!(
            error < 0.1 * tool.mesh.diameter(),
            "{category}: ADD-S {:.1} mm after registration (confidence {:.2})",
            error * 1e3,
            estimate.confidence
        );
        assert!(
            estimate.confidence > 0.7,
            "{category}: confidence {:.2}",
            estimate.confidence
        );
        assert!(!estimate.lost);
    }
}

/// Two copies of a tool on the table: one registration cannot say which is "the" tool, so its
/// distinct hypotheses must hold both (anchor tracks start from each and the clip decides).
#[test]
fn registration_hypotheses_are_distinct_and_hold_both_copies_of_a_tool() {
    let tool = model(ToolCategory::Hammer);
    let k = Intrinsics::d435(320, 240);
    let copies = [
        tool_on_table(&tool, 0.06, -0.12, 0.5, 0.0),
        tool_on_table(&tool, -0.02, 0.13, -2.2, 0.0),
    ];
    let obs = observe_copies(&tool, &copies);
    let mask = candidates(&obs);
    let config = TrackerConfig {
        anchor_hypotheses: 3,
        ..TrackerConfig::default()
    };
    let mut tracker = Tracker::new(&tool, &k, config).unwrap();
    let hypotheses = tracker.register_hypotheses(&obs, &mask).unwrap();
    let (best, _) = tracker.register(&obs, &mask).unwrap();
    assert!(hypotheses.len() >= 2, "{} hypotheses", hypotheses.len());
    assert!(hypotheses.len() <= TrackerConfig::default().finalists);
    assert_eq!(hypotheses[0].0, best, "the first hypothesis is the registration's pose");
    for pair in hypotheses.windows(2) {
        assert!(pair[0].1.rank() >= pair[1].1.rank(), "not best first");
    }
    for (i, a) in hypotheses.iter().enumerate() {
        for b in &hypotheses[i + 1..] {
            let apart = tracker.pose_distance(&a.0, &b.0);
            assert!(apart >= 0.02, "two hypotheses {:.1} mm apart", apart * 1e3);
        }
    }
    for (c, copy) in copies.iter().enumerate() {
        let gt = camera_from_world() * *copy;
        let nearest = hypotheses
            .iter()
            .map(|(pose, _)| add_s(&tool, pose, &gt))
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest < 0.01,
            "copy {c}: the nearest of {} hypotheses is {:.1} mm off",
            hypotheses.len(),
            nearest * 1e3
        );
    }
}

#[test]
fn tracking_follows_a_moving_tool_and_flags_a_lost_track() {
    let tool = model(ToolCategory::Hammer);
    let mut tracker = Tracker::new(&tool, &Intrinsics::d435(320, 240), TrackerConfig::default()).unwrap();
    let mut worst: f64 = 0.0;
    for i in 0..12 {
        let s = i as f64;
        let gt_world = tool_on_table(
            &tool,
            -0.05 + 0.008 * s,
            0.01 * s.sin(),
            0.3 + 0.05 * s,
            0.04 + 0.004 * s,
        );
        let obs = observe(&tool, &gt_world, true);
        let estimate = tracker.step(&obs, &candidates(&obs)).unwrap();
        let error = add_s(&tool, &estimate.camera_from_tool, &(camera_from_world() * gt_world));
        worst = worst.max(error);
        assert!(
            !estimate.lost,
            "frame {i}: lost (confidence {:.2})",
            estimate.confidence
        );
        if i > 0 {
            assert!(
                !estimate.registered,
                "frame {i}: re-registered while the tool moved smoothly"
            );
        }
    }
    assert!(worst < 0.01, "worst ADD-S {:.1} mm while tracking", worst * 1e3);
    // The tool leaves the view: nothing explains the frame, the track is lost.
    let gone = observe(&tool, &Pose::identity(), false);
    let estimate = tracker.step(&gone, &candidates(&gone)).unwrap();
    assert!(
        estimate.lost,
        "confidence {:.2} on a frame without the tool",
        estimate.confidence
    );
}

/// Tracks `shown` (the tool the frames show) with the template `tracked` from the truth, then
/// fits the template's scale to the frames' depth.
fn fit_on_frames(shown: &ToolModel, tracked: &ToolModel) -> (ScaleFit, f64) {
    let (fit, worst) = fit_on_frames_shifted(shown, tracked, 0.0);
    (fit.expect("enough confident frames and points"), worst)
}

/// [`fit_on_frames`] with the tracked poses moved `shift` metres sideways before the fit (a
/// first pass that put the tool where it is not).
fn fit_on_frames_shifted(shown: &ToolModel, tracked: &ToolModel, shift: f64) -> (Option<ScaleFit>, f64) {
    let k = Intrinsics::d435(320, 240);
    let mut tracker = Tracker::new(tracked, &k, TrackerConfig::default()).unwrap();
    let (mut frames, mut poses, mut confidence, mut masks) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut worst: f64 = 0.0;
    for i in 0..8 {
        let s = i as f64;
        // Held 6 cm above the table, so a larger tool does not sink into it.
        let gt_world = tool_on_table(shown, -0.04 + 0.01 * s, 0.005 * s, 0.4 + 0.06 * s, 0.06);
        let gt = camera_from_world() * gt_world;
        if i == 0 {
            tracker.start_from(gt);
        }
        let obs = observe(shown, &gt_world, true);
        let estimate = tracker.step(&obs, &candidates(&obs)).unwrap();
        worst = worst.max(add_s(shown, &estimate.camera_from_tool, &gt));
        poses.push(Pose::from_translation(shift, 0.0, 0.0) * estimate.camera_from_tool);
        confidence.push(estimate.confidence);
        masks.push(candidates(&obs));
        frames.push(obs);
    }
    let config = MeshFitConfig {
        fit_scale: true,
        ..Default::default()
    };
    let fit = fit_scale(
        &frames,
        &k,
        tracked,
        &poses,
        &confidence,
        &masks,
        &TrackerConfig::default(),
        &config,
    )
    .unwrap();
    (fit, worst)
}

#[test]
fn a_template_of_the_wrong_size_is_fitted_to_the_depth() {
    let template = model(ToolCategory::Hammer);
    // A hammer 20% larger than the library's: tracked with the template, then fitted.
    let larger = scaled(&template, 1.2);
    let (fit, worst) = fit_on_frames(&larger, &template);
    assert!(
        (fit.scale - 1.2).abs() < 0.04,
        "fitted scale {:.3} for a 1.2× hammer",
        fit.scale
    );
    assert!(fit.score_after > fit.score_before, "{fit:?}");
    // Tracked again with the fitted template, it sits closer to the truth.
    let (refit, worst_refit) = fit_on_frames(&larger, &scaled(&template, fit.scale));
    assert!(
        worst_refit < worst,
        "worst ADD-S {:.1} mm with the fitted template, {:.1} mm with the library's",
        worst_refit * 1e3,
        worst * 1e3
    );
    assert!(
        (refit.scale - 1.0).abs() < 0.03,
        "the fitted template refits at {:.3}",
        refit.scale
    );
    // A hammer of the template's size leaves it as it is; so does a smaller cup, fitted down.
    let (same, _) = fit_on_frames(&template, &template);
    assert!(
        (same.scale - 1.0).abs() < 0.03,
        "fitted scale {:.3} for the template's own size",
        same.scale
    );
    let cup = model(ToolCategory::Cup);
    let (smaller, _) = fit_on_frames(&scaled(&cup, 0.85), &cup);
    // Poses 6 cm off the tool (a first pass on the hand) are not fitted: the template is kept.
    let (off, _) = fit_on_frames_shifted(&larger, &template, 0.06);
    assert!(off.is_none(), "a fit on poses 6 cm off the tool: {off:?}");
    eprintln!(
        "fitted: 1.2x hammer {:.3} (worst ADD-S {:.1} -> {:.1} mm), refit {:.3}, 1x hammer {:.3}, 0.85x cup {:.3}",
        fit.scale,
        worst * 1e3,
        worst_refit * 1e3,
        refit.scale,
        same.scale,
        smaller.scale
    );
    assert!(
        (smaller.scale - 0.85).abs() < 0.04,
        "fitted scale {:.3} for a 0.85× cup",
        smaller.scale
    );
}

#[test]
fn a_symmetric_tools_spin_is_neither_error_nor_jitter() {
    // The screwdriver is symmetric about its shaft (x): spin it about that axis while it moves.
    let tool = model(ToolCategory::Screwdriver);
    assert!(!tool.symmetry.continuous.is_empty());
    let symmetries = tool.symmetry.transformations(1f64.to_radians()).unwrap();
    let mut tracker = Tracker::new(&tool, &Intrinsics::d435(320, 240), TrackerConfig::default()).unwrap();
    let mut previous: Option<Pose> = None;
    for i in 0..10 {
        let s = i as f64;
        let spin = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.35 * s);
        let gt_world = Pose::from_parts(
            Vector3::new(0.02 * s.cos(), 0.004 * s, 0.09),
            UnitQuaternion::from_euler_angles(0.0, -0.5, 0.4 + 0.02 * s),
        ) * Pose::from_rotation(spin);
        let obs = observe(&tool, &gt_world, true);
        let estimate = tracker.step(&obs, &candidates(&obs)).unwrap();
        let gt = camera_from_world() * gt_world;
        let pred = estimate.camera_from_tool;
        let sym_error = metrics::rotation_error_sym_deg(&pred, &gt, &symmetries);
        assert!(
            sym_error < 4.0,
            "frame {i}: symmetry-aware rotation error {sym_error:.1}°"
        );
        assert!(add_s(&tool, &pred, &gt) < 0.006, "frame {i}");
        if let Some(p) = previous {
            // The output follows the tool's axis but not its spin: 0.35 rad per frame of spin
            // would be 20°; the output turns by little more than the axis does (≈ 1°).
            let turn = p.rotation_distance_deg(&pred);
            assert!(turn < 5.0, "frame {i}: the output turned {turn:.1}° (spin leaked in)");
        }
        previous = Some(pred);
    }
}

#[test]
fn bad_input_gives_errors_naming_the_cause() {
    // A mesh with no faces.
    let empty = ToolModel {
        origin: "empty.obj".into(),
        category: None,
        mesh: p2pt_engine::mesh::TriMesh::new(vec![], vec![]),
        symmetry: Default::default(),
    };
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("empty.obj");
    std::fs::write(&obj, "# nothing\n").unwrap();
    let source = MeshSource::File {
        path: obj.clone(),
        unit: p2pt_engine::mesh::LengthUnit::Metre,
        symmetry: Default::default(),
    };
    let err = source.load(&library(), ToolCategory::Hammer).unwrap_err().to_string();
    assert!(err.contains("empty.obj"), "{err}");
    assert!(Tracker::new(&empty, &Intrinsics::d435(320, 240), TrackerConfig::default()).is_err());

    // Intrinsics that do not match the image size.
    let tool = model(ToolCategory::Hammer);
    let mut k = Intrinsics::d435(320, 240);
    k.cx = 500.0;
    let err = Tracker::new(&tool, &k, TrackerConfig::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("principal point"), "{err}");

    // An all-zero mask from a mask folder.
    let masks = dir.path().join("masks");
    std::fs::create_dir(&masks).unwrap();
    std::fs::write(masks.join("000000.png"), Mask::empty(320, 240).to_png().unwrap()).unwrap();
    let mut folder = MaskFolder::new(&masks, MaskFolder::numbered(1)).unwrap();
    let obs = observe(&tool, &tool_on_table(&tool, 0.0, 0.0, 0.0, 0.0), true);
    let err = folder
        .segment(0, &obs, &Intrinsics::d435(320, 240))
        .unwrap_err()
        .to_string();
    assert!(err.contains("000000.png") && err.contains("all zero"), "{err}");

    // A frame without depth.
    let mut tracker = Tracker::new(&tool, &Intrinsics::d435(320, 240), TrackerConfig::default()).unwrap();
    let rgb_only = Observation { depth: None, ..obs };
    let err = tracker.step(&rgb_only, &Mask::full(320, 240)).unwrap_err().to_string();
    assert!(err.contains("depth"), "{err}");
}

#[test]
fn the_pipeline_tracks_simulated_clips_and_leaves_bad_ones_aside() {
    let dir = tempfile::tempdir().unwrap();
    let clips = dir.path().join("clips");
    let config = p2pt_engine::sim::human::HumanClipConfig {
        width: 160,
        height: 120,
        fps: 10.0,
        duration_s: [1.0, 1.0],
        egocentric_fraction: 0.0,
        ..Default::default()
    };
    let report = p2pt_engine::sim::human::generate_corpus(&library(), 2, 3, &config, &clips, &NoProgress).unwrap();
    assert_eq!(report.files.len(), 2);
    // A broken file beside them: reported, the others finish.
    std::fs::write(clips.join("broken.mcap"), b"not an episode").unwrap();
    let out = dir.path().join("tracked");
    let options = RunOptions::default();
    let pipeline_config = PipelineConfig::shipped().unwrap();
    let run_once = || {
        pipeline::run(
            std::slice::from_ref(&clips),
            &options,
            &pipeline_config,
            &library(),
            &out,
            &NoProgress,
        )
        .unwrap()
    };
    let run = run_once();
    assert_eq!(run.processed.len(), 2, "{:?}", run.failed);
    assert_eq!(run.failed.len(), 1);
    assert!(run.failed[0].error.contains("broken.mcap"), "{}", run.failed[0].error);
    assert!(run.failed[0].bad_input);
    for clip in &run.processed {
        // Scored against the ground truth (the accuracy itself is `p2pt pipeline bench`'s figure).
        let errors = clip.errors.as_ref().expect("simulated clips have ground truth");
        assert_eq!(errors.errors.add_s_m.len(), clip.quality.frames);
        assert!(errors.errors.auc_add_s.is_finite());
        // The tracked episode has a pose, a mask and quality per frame.
        let reader = p2pt_engine::episode::EpisodeReader::open(&clip.output).unwrap();
        let frames = clip.quality.frames;
        assert_eq!(reader.records_on("/tool/pose").count(), frames);
        assert_eq!(reader.records_on("/camera/main/mask").count(), frames);
        assert_eq!(reader.records_on("/quality").count(), frames);
        assert!(reader.records_on("/tool/pose_ground_truth").count() == frames);
        let scene_gt: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(clip.output.with_extension("scene_gt.json")).unwrap())
                .unwrap();
        assert_eq!(scene_gt.as_object().unwrap().len(), frames);
        assert_eq!(scene_gt["0"][0]["cam_R_m2c"].as_array().unwrap().len(), 9);
    }
    // The decisions went into the verification record.
    let sidecar = p2pt_engine::episode::dataset::read_sidecar(&out).unwrap();
    assert_eq!(sidecar.len(), 2);
    // A rerun skips the finished clips.
    let again = run_once();
    assert_eq!(again.skipped.len(), 2);
    assert!(again.processed.is_empty());
    // A run interrupted before it wrote the record (here: the record is gone) gets the decisions
    // of its finished clips back on the rerun, and a person's review stays as it is.
    let record = out.join("verification.json");
    std::fs::remove_file(&record).unwrap();
    let first = sidecar.keys().next().unwrap().clone();
    p2pt_engine::episode::dataset::set_verification(
        &out,
        &first,
        p2pt_engine::episode::Verification::Rejected,
        "by hand",
    )
    .unwrap();
    run_once();
    let restored = p2pt_engine::episode::dataset::read_sidecar(&out).unwrap();
    assert_eq!(restored.len(), 2);
    assert_eq!(restored[&first].note, "by hand");
    for (name, entry) in &sidecar {
        if *name != first {
            assert_eq!(restored[name].status, entry.status, "{name}");
            assert_eq!(restored[name].note, entry.note, "{name}");
        }
    }
    // Decided again under other thresholds, without tracking again: the quality is the one the
    // run measured, the decisions follow the thresholds, and the person's review stays.
    let mut strict = pipeline_config.clone();
    strict.qc.accept_confidence = 1.0;
    strict.qc.reject_confidence = 1.0;
    let decided = pipeline::redecide(&out, &strict).unwrap();
    assert!(decided.failed.is_empty(), "{:?}", decided.failed);
    assert_eq!(decided.processed.len(), 2);
    for clip in &decided.processed {
        let earlier = run.processed.iter().find(|c| c.output == clip.output).unwrap();
        assert_eq!(clip.quality.frames, earlier.quality.frames);
        assert!((clip.quality.mean_confidence - earlier.quality.mean_confidence).abs() < 1e-9);
        assert!((clip.quality.median_mask_iou - earlier.quality.median_mask_iou).abs() < 1e-9);
        assert_eq!(clip.quality.jumps, earlier.quality.jumps);
        assert_eq!(
            clip.decision,
            p2pt_engine::episode::Verification::Rejected,
            "{}",
            clip.note
        );
        assert!(clip.note.starts_with("auto: confidence"), "{}", clip.note);
    }
    let record = p2pt_engine::episode::dataset::read_sidecar(&out).unwrap();
    assert_eq!(record[&first].note, "by hand");
    for (name, entry) in &record {
        if *name != first {
            assert_eq!(entry.status, p2pt_engine::episode::Verification::Rejected, "{name}");
        }
    }
    // The summaries on disk were rewritten: a rerun reads the new decisions back.
    let reread = run_once();
    assert!(
        reread
            .skipped
            .iter()
            .all(|c| c.decision == p2pt_engine::episode::Verification::Rejected)
    );
    // A folder that is not a pipeline output is refused by name.
    let message = pipeline::redecide(&clips, &strict).unwrap_err().to_string();
    assert!(
        message.contains("clips") && message.contains("pipeline.json"),
        "{message}"
    );
}

/// A brush held in a hand, seen with the forearm that holds it (a simulated human clip on which
/// the tracker once fitted the brush to the forearm: registration's nearest-point ICP pulled the
/// model points hidden in the hand onto the hand in front of them).
#[test]
fn a_held_tool_is_found_beside_the_arm_that_holds_it() {
    let dir = tempfile::tempdir().unwrap();
    let clips = dir.path().join("clips");
    let config = p2pt_engine::sim::human::HumanClipConfig {
        duration_s: [1.0, 1.0],
        ..Default::default()
    };
    let mut clip = p2pt_engine::sim::human::generate_clip(&library(), ToolCategory::Brush, 7_000_025, &config).unwrap();
    p2pt_engine::sim::human::write_clip(&mut clip, &clips).unwrap();
    let options = RunOptions::default();
    let out = dir.path().join("tracked");
    let run = pipeline::run(
        std::slice::from_ref(&clips),
        &options,
        &PipelineConfig::shipped().unwrap(),
        &library(),
        &out,
        &NoProgress,
    )
    .unwrap();
    assert_eq!(run.processed.len(), 1, "{:?}", run.failed);
    let errors = run.processed[0].errors.as_ref().unwrap();
    let median = {
        let mut e = errors.errors.add_s_m.clone();
        e.sort_by(f64::total_cmp);
        e[e.len() / 2]
    };
    assert!(
        errors.errors.auc_add_s > 0.9,
        "ADD-S AUC {:.3}, median ADD-S {:.1} mm",
        errors.errors.auc_add_s,
        median * 1e3
    );
}

/// The observation without its depth: what a colour camera sees.
fn colour_only(obs: Observation) -> Observation {
    Observation { depth: None, ..obs }
}

#[test]
fn rgb_registration_from_an_unknown_start_converges() {
    for (category, yaw) in [(ToolCategory::Hammer, 0.7), (ToolCategory::Spatula, -2.0)] {
        let tool = model(category);
        let gt_world = tool_on_table(&tool, 0.05, -0.04, yaw, 0.03);
        let obs = colour_only(observe(&tool, &gt_world, true));
        let mut tracker = RgbTracker::new(&tool, &Intrinsics::d435(320, 240), RgbTrackerConfig::default()).unwrap();
        let estimate = tracker.step(&obs, &Mask::full(320, 240)).unwrap();
        let gt = camera_from_world() * gt_world;
        let error = add_s(&tool, &estimate.camera_from_tool, &gt);
        println!(
            "{category}: ADD-S {:.1} mm, confidence {:.2}, depth error {:.1} mm",
            error * 1e3,
            estimate.confidence,
            (estimate.camera_from_tool.translation().z - gt.translation().z) * 1e3
        );
        assert!(estimate.registered);
        // Without depth, distance comes from apparent size alone: the bound is loose.
        assert!(
            error < 0.05,
            "{category}: ADD-S {:.1} mm after registration (confidence {:.2})",
            error * 1e3,
            estimate.confidence
        );
        assert!(
            estimate.confidence > 0.7,
            "{category}: confidence {:.2}",
            estimate.confidence
        );
    }
}

#[test]
fn rgb_tracking_follows_a_sliding_turning_tool() {
    let tool = model(ToolCategory::Hammer);
    let mut tracker = RgbTracker::new(&tool, &Intrinsics::d435(320, 240), RgbTrackerConfig::default()).unwrap();
    let pose_at = |i: usize| {
        tool_on_table(
            &tool,
            0.06 - 0.004 * i as f64,
            -0.03 + 0.002 * i as f64,
            0.4 + 0.03 * i as f64,
            0.02,
        )
    };
    tracker.start_from(camera_from_world() * pose_at(0));
    let mut worst = 0.0f64;
    for i in 1..25 {
        let obs = colour_only(observe(&tool, &pose_at(i), true));
        let estimate = tracker.step(&obs, &Mask::full(320, 240)).unwrap();
        let error = add_s(&tool, &estimate.camera_from_tool, &(camera_from_world() * pose_at(i)));
        worst = worst.max(error);
        assert!(
            !estimate.lost,
            "frame {i}: lost (confidence {:.2})",
            estimate.confidence
        );
    }
    println!("worst ADD-S over 24 frames: {:.1} mm", worst * 1e3);
    assert!(worst < 0.01, "worst ADD-S {:.1} mm", worst * 1e3);
}

/// On the real LM-O frames (Kinect colour, clutter, occluders), started at each frame's ground
/// truth, refinement must stay on the drill: the outline's place in the image holds the lateral
/// position and the rotation, its size the distance. A bias in the outline search (half a pixel
/// moves the drill about 7 mm in depth) or a runaway step fails this.
#[test]
fn rgb_refinement_from_the_truth_holds_on_real_lmo_frames() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/lmo_driller");
    if !scene.join("scene_camera.json").is_file() {
        eprintln!("skipped: {} is not here (the shared LM-O test frames)", scene.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let settings = ImportSettings {
        tool: ToolCategory::Hammer,
        instruction: "drill".into(),
        fps: 30.0,
        object_id: Some(8),
        intrinsics: None,
    };
    let imported = import::import_bop_scene(&scene, &settings, &dir.path().join("lmo.mcap")).unwrap();
    let clip = Clip::read(&imported.episode, None).unwrap();
    let tool = MeshSource::File {
        path: scene.join("models/obj_000008.ply"),
        unit: LengthUnit::Millimetre,
        symmetry: Default::default(),
    }
    .load(&library(), ToolCategory::Hammer)
    .unwrap();
    let mut errors = Vec::new();
    for index in (0..clip.frames.len()).step_by(3) {
        let gt = clip.ground_truth_in_camera(index).unwrap();
        let mut tracker = RgbTracker::new(&tool, &clip.intrinsics, RgbTrackerConfig::default()).unwrap();
        let full = Mask::full(clip.width(), clip.height());
        let (pose, _) = tracker.refine_and_score(&clip.frames[index], &full, gt).unwrap();
        errors.push(add_s(&tool, &pose, &gt));
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    let within = errors.iter().filter(|&&e| e < 0.1 * tool.mesh.diameter()).count();
    println!(
        "LM-O, refined from the truth: median ADD-S {:.1} mm, {within} of {} within 10% of the diameter",
        median * 1e3,
        errors.len()
    );
    assert!(median < 0.015, "median ADD-S {:.1} mm", median * 1e3);
    assert!(
        within * 10 >= errors.len() * 8,
        "{within} of {} within 10% of the diameter",
        errors.len()
    );
}
