//! Synthetic human demonstration clips: corpus mix, determinism, episode contents, visibility,
//! hand occlusion, cameras and motion smoothness.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;

use p2pt_engine::episode::{EpisodeReader, ImageFormat, Record, topics};
use p2pt_engine::pose::Pose;
use p2pt_engine::progress::NoProgress;
use p2pt_engine::render::Frame;
use p2pt_engine::sim::hand::{HandGrip, HandModel, HandPosture};
use p2pt_engine::sim::human::{
    self, CAMERA_FRAME, CorpusMix, HAND_INSTANCE, HumanClipConfig, HumanError, TOOL_INSTANCE, ViewKind,
};
use p2pt_engine::tool::{ToolCategory, ToolLibrary};

/// The paper's counts and our assumption for the elided categories, as the issue states them.
const PAPER: [(ToolCategory, usize); 17] = [
    (ToolCategory::Spoon, 479),
    (ToolCategory::Knife, 464),
    (ToolCategory::Roller, 377),
    (ToolCategory::Spatula, 343),
    (ToolCategory::Hammer, 264),
    (ToolCategory::Brush, 248),
    (ToolCategory::Cup, 240),
    (ToolCategory::Screwdriver, 230),
    (ToolCategory::Plate, 16),
    (ToolCategory::Glue, 9),
    (ToolCategory::Soap, 2),
    (ToolCategory::Fork, 120),
    (ToolCategory::Ladle, 100),
    (ToolCategory::Whisk, 80),
    (ToolCategory::Scissors, 60),
    (ToolCategory::Wrench, 40),
    (ToolCategory::Bottle, 22),
];

fn library() -> ToolLibrary {
    ToolLibrary::try_builtin().unwrap()
}

/// Preview clips (160 × 120, 10 fps, 1 s) from one kind of camera.
fn preview(egocentric: bool) -> HumanClipConfig {
    HumanClipConfig {
        egocentric_fraction: if egocentric { 1.0 } else { 0.0 },
        ..HumanClipConfig::preview()
    }
}

#[test]
fn the_mix_is_the_papers_long_tail_and_allocation_follows_it() {
    let mix = CorpusMix::paper().unwrap();
    assert_eq!(mix.total(), 3094);
    for (category, count) in PAPER {
        assert_eq!(mix.count(category), count as u64, "{category}");
    }
    // The file on disk is the one embedded.
    let on_disk = CorpusMix::load(p2pt_engine::assets::asset_path("configs/human_corpus.toml")).unwrap();
    assert_eq!(on_disk, mix);

    // The full corpus is the table itself.
    let full = mix.allocate(3094);
    for (category, count) in PAPER {
        assert!(full.contains(&(category, count)), "{category}: {full:?}");
    }
    // Any size sums exactly, stays within one clip of the exact share and keeps the order.
    for n in [0usize, 1, 2, 7, 100, 333, 1000, 5000] {
        let alloc = mix.allocate(n);
        assert_eq!(alloc.len(), 17);
        assert_eq!(alloc.iter().map(|(_, k)| k).sum::<usize>(), n, "n = {n}");
        for &(category, k) in &alloc {
            let exact = n as f64 * mix.count(category) as f64 / 3094.0;
            assert!((k as f64 - exact).abs() < 1.0, "n = {n}, {category}: {k} vs {exact}");
        }
        for &(a, ka) in &alloc {
            for &(b, kb) in &alloc {
                if mix.count(a) > mix.count(b) {
                    assert!(ka >= kb, "n = {n}: {a} ({ka}) < {b} ({kb})");
                }
            }
        }
    }
    // Small corpora drop the rarest categories.
    let hundred = mix.allocate(100);
    let get = |c| hundred.iter().find(|(k, _)| *k == c).unwrap().1;
    assert_eq!(get(ToolCategory::Spoon), 15);
    assert_eq!(get(ToolCategory::Soap), 0);
    assert_eq!(get(ToolCategory::Glue), 0);
    assert_eq!(mix.allocate(1), {
        let mut one: Vec<_> = ToolCategory::ALL.iter().map(|&c| (c, 0)).collect();
        one[0].1 = 1;
        one
    });
    // The plan lists categories in order with their clip seeds.
    let plan = human::corpus_plan(&mix, 5, 3);
    assert_eq!(plan.len(), 5);
    assert_eq!(plan[0], (ToolCategory::Spoon, 3_000_000));
    assert_eq!(plan[4].1, human::clip_seed(3, 4));
}

#[test]
fn bad_mixes_and_configs_name_the_problem() {
    let err = |text: &str| CorpusMix::from_toml(text, "test.toml").unwrap_err().to_string();
    assert!(err("[clips]\nspoon = 1\nteapot = 2\n").contains("teapot"));
    assert!(err("[clips]\ncup = 1\nmug = 2\n").contains("twice"));
    assert!(err("total = 5\n[clips]\nspoon = 1\n").contains("total"));
    assert!(err("[clips]\nspoon = 0\n").contains("no clips"));
    assert_eq!(CorpusMix::from_toml("[clips]\nspoon = 1\n", "t").unwrap().total(), 1);

    let bad = |c: HumanClipConfig| c.validate().unwrap_err().to_string();
    let ok = HumanClipConfig::default();
    ok.validate().unwrap();
    assert!(bad(HumanClipConfig { width: 0, ..ok.clone() }).contains("width"));
    assert!(
        bad(HumanClipConfig {
            fps: -1.0,
            ..ok.clone()
        })
        .contains("fps")
    );
    assert!(
        bad(HumanClipConfig {
            duration_s: [5.0, 2.0],
            ..ok.clone()
        })
        .contains("duration_s")
    );
    assert!(
        bad(HumanClipConfig {
            egocentric_fraction: 1.5,
            ..ok.clone()
        })
        .contains("egocentric_fraction")
    );
    assert!(
        bad(HumanClipConfig {
            camera_distance_m: [0.0, 1.0],
            ..ok.clone()
        })
        .contains("camera_distance_m")
    );
}

fn write(category: ToolCategory, seed: u64, config: &HumanClipConfig, dir: &Path) -> std::path::PathBuf {
    let mut clip = human::generate_clip(&library(), category, seed, config).unwrap();
    human::write_clip(&mut clip, dir).unwrap()
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes_and_no_overwrite() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let config = HumanClipConfig {
        fps: 5.0,
        ..preview(true)
    };
    let first = write(ToolCategory::Hammer, 7, &config, a.path());
    let second = write(ToolCategory::Hammer, 7, &config, b.path());
    assert_eq!(first.file_name().unwrap(), "human_hammer_00000007.mcap");
    assert_eq!(std::fs::read(&first).unwrap(), std::fs::read(&second).unwrap());
    let other = write(ToolCategory::Hammer, 8, &config, a.path());
    assert_ne!(std::fs::read(&first).unwrap(), std::fs::read(&other).unwrap());

    // Writing the same clip again refuses, naming the file, and leaves it as it was.
    let before = std::fs::read(&first).unwrap();
    let mut clip = human::generate_clip(&library(), ToolCategory::Hammer, 7, &config).unwrap();
    let err = human::write_clip(&mut clip, a.path()).unwrap_err();
    assert!(matches!(err, HumanError::Exists { .. }), "{err}");
    assert!(err.to_string().contains("human_hammer_00000007.mcap"), "{err}");
    assert_eq!(std::fs::read(&first).unwrap(), before);
}

#[test]
fn the_episode_holds_images_depth_calibration_camera_poses_and_ground_truth_only() {
    let dir = tempfile::tempdir().unwrap();
    let config = preview(true);
    let mut clip = human::generate_clip(&library(), ToolCategory::Cup, 11, &config).unwrap();
    let path = human::write_clip(&mut clip, dir.path()).unwrap();
    let reader = EpisodeReader::open(&path).unwrap();
    let meta = reader.meta();
    assert_eq!(meta.seed, Some(11));
    assert_eq!(meta.start_unix_ns, 0);
    assert_eq!(meta.task, "cup");
    assert_eq!(meta.tool, ToolCategory::Cup);
    assert!(meta.instruction.contains("pour"));
    assert_eq!(meta.source, p2pt_engine::episode::Source::Human);

    let topic_list = reader.topics();
    assert!(
        topic_list.iter().any(|t| t == topics::TOOL_POSE_GROUND_TRUTH),
        "{topic_list:?}"
    );
    assert!(!topic_list.iter().any(|t| t == topics::TOOL_POSE), "{topic_list:?}");

    let n = clip.frames().len();
    let (mut images, mut depths, mut calibrations, mut cameras, mut poses) = (0, 0, 0, 0, 0);
    for record in reader.records() {
        match record.unwrap() {
            Record::Image {
                format, data, camera, ..
            } => {
                assert_eq!(camera, "main");
                assert_eq!(format, ImageFormat::Jpeg);
                let image = image::load_from_memory(&data).unwrap();
                assert_eq!((image.width(), image.height()), (160, 120));
                images += 1;
            }
            Record::Depth {
                width,
                height,
                millimetres,
                ..
            } => {
                assert_eq!((width, height, millimetres.len()), (160, 120, 160 * 120));
                assert!(millimetres.iter().any(|&d| d > 0));
                depths += 1;
            }
            Record::Calibration { t, .. } => {
                assert_eq!(t, 0.0);
                calibrations += 1;
            }
            Record::Transform {
                parent,
                child,
                parent_from_child,
                t,
            } => {
                assert_eq!((parent.as_str(), child.as_str()), ("world", CAMERA_FRAME));
                let frame = clip.frames().iter().find(|f| (f.t - t).abs() < 1e-6).unwrap();
                assert!(parent_from_child.translation_distance(&frame.world_from_camera) < 1e-9);
                cameras += 1;
            }
            Record::ToolPose {
                ground_truth,
                frame,
                frame_from_tool,
                t,
            } => {
                assert!(ground_truth, "human clips must not write estimated tool poses");
                assert_eq!(frame, "world");
                let truth = clip.frames().iter().find(|f| (f.t - t).abs() < 1e-6).unwrap();
                assert!(frame_from_tool.translation_distance(&truth.world_from_tool) < 1e-9);
                assert!(frame_from_tool.rotation_distance_deg(&truth.world_from_tool) < 1e-6);
                poses += 1;
            }
            other => panic!("unexpected record {other:?}"),
        }
    }
    assert_eq!((images, depths, calibrations, cameras, poses), (n, n, 1, n, n));
}

/// Renders every frame of a clip with and without the hand: per frame, the tool's visible
/// pixels and the share the hand hides.
fn visibility(category: ToolCategory, seed: u64, config: &HumanClipConfig) -> (Vec<usize>, f64, ViewKind) {
    let mut clip = human::generate_clip(&library(), category, seed, config).unwrap();
    let mut frame = Frame::new(1, 1);
    let (mut visible, mut hidden, mut total) = (Vec::new(), 0usize, 0usize);
    for k in 0..clip.frames().len() {
        clip.set_hand_visible(true).unwrap();
        clip.render_frame(k, &mut frame).unwrap();
        let with_hand = frame.count_instance(TOOL_INSTANCE);
        assert!(
            frame.count_instance(HAND_INSTANCE) > 0,
            "{category}: hand out of view in frame {k}"
        );
        clip.set_hand_visible(false).unwrap();
        clip.render_frame(k, &mut frame).unwrap();
        let without = frame.count_instance(TOOL_INSTANCE);
        assert!(with_hand <= without);
        visible.push(with_hand);
        hidden += without - with_hand;
        total += without;
    }
    (visible, hidden as f64 / total.max(1) as f64, clip.view())
}

/// The six tool tasks of the paper.
const TASKS: [ToolCategory; 6] = [
    ToolCategory::Hammer,
    ToolCategory::Cup,
    ToolCategory::Brush,
    ToolCategory::Screwdriver,
    ToolCategory::Knife,
    ToolCategory::Spoon,
];

#[test]
fn every_category_keeps_its_tool_in_view_and_the_hand_hides_part_of_it() {
    // 10 px of 160 × 120 (0.05 %): a 6 mm thick spanner lying flat, a metre away, shows 13–18.
    let min_pixels = 10;
    let mut report = Vec::new();
    let mut hidden_sum = 0.0;
    for (k, category) in ToolCategory::ALL.into_iter().enumerate() {
        let config = preview(k % 2 == 0);
        let (visible, hidden, view) = visibility(category, 100 + k as u64, &config);
        let seen = visible.iter().filter(|&&v| v >= min_pixels).count();
        report.push(format!(
            "{category} ({view:?}): seen {seen}/{} hidden {hidden:.2}",
            visible.len()
        ));
        assert!(
            seen as f64 >= 0.9 * visible.len() as f64,
            "{category} ({view:?}): tool visible in {seen} of {} frames: {visible:?}",
            visible.len()
        );
        // The hand hides part of every tool: at least 1 % (a 25 cm plate held by its rim; 5 %
        // for the tools of the six tasks), at most 75 % (the screwdriver's 30 mm handle, which
        // the fist covers whole, is most of its silhouette; the scissors' loops are in the hand).
        let least = if TASKS.contains(&category) { 0.05 } else { 0.01 };
        assert!(
            (least..=0.75).contains(&hidden),
            "{category}: the hand hides {hidden:.2} of the tool"
        );
        hidden_sum += hidden;
    }
    eprintln!("{}", report.join("\n"));
    let mean = hidden_sum / 17.0;
    assert!(
        (0.05..=0.60).contains(&mean),
        "the hand hides {mean:.2} of the tools on average"
    );
}

#[test]
fn working_ends_do_their_job() {
    let lib = library();
    let config = HumanClipConfig {
        duration_s: [4.0, 4.0],
        width: 16,
        height: 16,
        ..HumanClipConfig::default()
    };
    // The working point (the tool's functional frame) over a clip, densely sampled.
    let path = |category: ToolCategory, seed: u64| -> Vec<(f64, nalgebra::Point3<f64>, Pose)> {
        let clip = human::generate_clip(&lib, category, seed, &config).unwrap();
        let tool = lib.get(category).unwrap();
        (0..=4000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let pose = clip.motion().world_from_tool(t);
                let point = (pose * tool.tool_from_function).translation();
                (t, nalgebra::Point3::from(point), pose)
            })
            .collect()
    };
    for seed in [1, 2] {
        // Hammer: the face comes down fast onto the nail in its block (top 45 mm up).
        let hammer = path(ToolCategory::Hammer, seed);
        let lowest = hammer.iter().map(|(_, p, _)| p.z).fold(f64::MAX, f64::min);
        let fastest_down = hammer
            .windows(2)
            .map(|w| (w[0].1.z - w[1].1.z) / 1e-3)
            .fold(0.0, f64::max);
        assert!((0.045..0.085).contains(&lowest), "hammer face lowest at {lowest}");
        assert!(fastest_down > 1.5, "hammer face comes down at only {fastest_down} m/s");

        // Brush: the bristle tips sweep on the table between coming down and lifting off.
        let brush = path(ToolCategory::Brush, seed);
        let middle: Vec<f64> = brush
            .iter()
            .filter(|(t, _, _)| (0.8..3.2).contains(t))
            .map(|(_, p, _)| p.z)
            .collect();
        assert!(
            middle.iter().all(|z| (-0.001..0.004).contains(z)),
            "bristles leave the table"
        );
        let sideways = middle.len();
        assert!(sideways > 0);

        // Knife: the edge cuts down to the board (top 18 mm up) and saws back and forth.
        let knife = path(ToolCategory::Knife, seed);
        let lowest = knife.iter().map(|(_, p, _)| p.z).fold(f64::MAX, f64::min);
        assert!((0.015..0.025).contains(&lowest), "knife edge lowest at {lowest}");

        // Screwdriver: upright, tip down, turning about its axis.
        let screwdriver = path(ToolCategory::Screwdriver, seed);
        let mut turned: f64 = 0.0;
        for (t, _, pose) in &screwdriver {
            let axis = pose.transform_vector(&nalgebra::Vector3::x());
            if *t > 1.0 {
                assert!(axis.z < -0.99, "screwdriver tilted: axis {axis:?} at t = {t}");
            }
            turned = turned.max(pose.rotation_distance_deg(&screwdriver[0].2));
        }
        assert!(turned > 40.0, "the screwdriver turned only {turned}°");
    }
}

#[test]
fn the_hand_surrounds_the_handle_without_cutting_into_it() {
    for width in [0.01, 0.02, 0.03, 0.05] {
        let hand = HandModel::new(width).unwrap();
        let r = width / 2.0;
        let mut bins = [false; 12];
        for p in &hand.mesh().vertices {
            let radial = (p.y * p.y + p.z * p.z).sqrt();
            assert!(
                radial >= r - 0.0015 || p.x.abs() > 0.2,
                "width {width}: vertex {p:?} is {:.1} mm inside the handle",
                (r - radial) * 1000.0
            );
            if p.x.abs() < 0.05 && radial < r + 0.025 {
                let angle = p.z.atan2(p.y) + std::f64::consts::PI;
                bins[((angle / std::f64::consts::TAU * 12.0) as usize).min(11)] = true;
            }
        }
        let covered = bins.iter().filter(|&&b| b).count();
        assert!(
            covered >= 10,
            "width {width}: skin round only {covered} of 12 sectors: {bins:?}"
        );
        // The forearm leaves the handle: the elbow is a forearm's length away.
        assert!(hand.elbow_in_grasp().coords.norm() > 0.2);
    }
    // An elliptical grip (a soap bar) keeps the fingers on its sides.
    let grip = HandGrip {
        width_m: 0.055,
        height_m: 0.025,
        max_curl_rad: 100f64.to_radians(),
    };
    let soap = HandModel::with_grip(grip, HandPosture::default()).unwrap();
    let deepest = soap
        .mesh()
        .vertices
        .iter()
        .filter(|p| p.x.abs() < 0.05 && p.y.abs() < 0.06)
        .map(|p| p.z)
        .fold(f64::MIN, f64::max);
    assert!(
        deepest < 0.0125 + 0.01,
        "fingers reach {deepest} m beyond the bar's axis"
    );
}

#[test]
fn the_egocentric_camera_moves_and_the_allocentric_one_does_not() {
    let lib = library();
    for category in [ToolCategory::Knife, ToolCategory::Spoon] {
        let ego = human::generate_clip(&lib, category, 5, &preview(true)).unwrap();
        assert_eq!(ego.view(), ViewKind::Egocentric);
        let first = ego.frames()[0].world_from_camera;
        let travel = ego
            .frames()
            .iter()
            .map(|f| f.world_from_camera.translation_distance(&first))
            .fold(0.0, f64::max);
        let turn = ego
            .frames()
            .iter()
            .map(|f| f.world_from_camera.rotation_distance_deg(&first))
            .fold(0.0, f64::max);
        assert!(
            travel > 0.005 && turn > 0.5,
            "{category}: moved {travel} m, turned {turn}°"
        );

        let allo = human::generate_clip(&lib, category, 5, &preview(false)).unwrap();
        assert_eq!(allo.view(), ViewKind::Allocentric);
        let still = allo.frames()[0].world_from_camera;
        assert!(allo.frames().iter().all(|f| f.world_from_camera == still));
        let distance = (still.translation() - allo.frames()[0].world_from_tool.translation()).norm();
        assert!(
            (0.3..3.0).contains(&distance),
            "{category}: camera {distance} m from the tool"
        );
    }
}

/// Linear and angular velocity between two poses `h` apart (world frame).
fn velocity(a: &Pose, b: &Pose, h: f64) -> ([f64; 3], [f64; 3]) {
    let v = (b.translation() - a.translation()) / h;
    let w = (b.rotation() * a.rotation().inverse()).scaled_axis() / h;
    ([v.x, v.y, v.z], [w.x, w.y, w.z])
}

#[test]
fn motions_are_smooth_and_stay_above_the_table() {
    let lib = library();
    let config = HumanClipConfig {
        duration_s: [3.0, 3.0],
        fps: 2.0,
        width: 16,
        height: 16,
        ..HumanClipConfig::default()
    };
    let h = 1e-4;
    for category in ToolCategory::ALL {
        let clip = human::generate_clip(&lib, category, 21, &config).unwrap();
        let motion = clip.motion();
        let tool = lib.get(category).unwrap();
        let steps = (motion.duration_s() / h) as usize;
        let mut previous = motion.world_from_tool(0.0);
        let mut last_velocity: Option<([f64; 3], [f64; 3])> = None;
        let (mut max_speed, mut max_accel) = (0.0f64, 0.0f64);
        for k in 1..=steps {
            let pose = motion.world_from_tool(k as f64 * h);
            let (v, w) = velocity(&previous, &pose, h);
            let speed = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            max_speed = max_speed.max(speed);
            assert!(speed < 8.0, "{category}: {speed} m/s at t = {}", k as f64 * h);
            if let Some((v0, w0)) = last_velocity {
                let dv = (0..3).map(|i| (v[i] - v0[i]).powi(2)).sum::<f64>().sqrt();
                let dw = (0..3).map(|i| (w[i] - w0[i]).powi(2)).sum::<f64>().sqrt();
                max_accel = max_accel.max(dv / h);
                // A velocity jump (a C¹ break) shows as a Δv that does not shrink with h; smooth
                // motions change by at most ~0.002 m/s and ~0.03 rad/s per step (the hammer).
                assert!(
                    dv < 0.01,
                    "{category}: velocity jumps by {dv} m/s at t = {}",
                    k as f64 * h
                );
                assert!(
                    dw < 0.1,
                    "{category}: angular velocity jumps by {dw} rad/s at t = {}",
                    k as f64 * h
                );
            }
            last_velocity = Some((v, w));
            previous = pose;
        }
        // The tool never sinks into the table (a few millimetres for the bristles' flex).
        for f in clip.frames() {
            let lowest = tool
                .mesh
                .vertices
                .iter()
                .map(|p| f.world_from_tool.transform_point(p).z)
                .fold(f64::MAX, f64::min);
            assert!(
                lowest > -0.004,
                "{category}: tool {lowest} m below the table at t = {}",
                f.t
            );
        }
        assert!(max_speed > 0.02, "{category}: the tool hardly moves ({max_speed} m/s)");
        eprintln!("{category}: peak speed {max_speed:.2} m/s, peak acceleration {max_accel:.0} m/s²");
    }
}

#[test]
fn the_rolling_pin_rolls_without_slipping() {
    let lib = library();
    let config = HumanClipConfig {
        width: 16,
        height: 16,
        ..HumanClipConfig::default()
    };
    let clip = human::generate_clip(&lib, ToolCategory::Roller, 3, &config).unwrap();
    let motion = clip.motion();
    let h = 1e-4;
    let mut checked = 0;
    for k in 1..40 {
        let t = k as f64 * 0.1;
        let pose = motion.world_from_tool(t);
        // The material point of the barrel touching the dough now.
        let axis_point = pose.transform_point(&nalgebra::Point3::new(0.2, 0.0, 0.0));
        let contact_in_world = axis_point - nalgebra::Vector3::z() * 0.025;
        let contact_in_tool = pose.inverse().transform_point(&contact_in_world);
        let later = motion.world_from_tool(t + h).transform_point(&contact_in_tool);
        let centre_later = motion
            .world_from_tool(t + h)
            .transform_point(&nalgebra::Point3::new(0.2, 0.0, 0.0));
        let slip = ((later - contact_in_world).xy()).norm() / h;
        let speed = ((centre_later - axis_point).xy()).norm() / h;
        if speed > 0.02 {
            assert!(
                slip < 0.02 * speed + 1e-3,
                "t = {t}: contact slides at {slip} m/s, centre moves at {speed}"
            );
            checked += 1;
        }
    }
    assert!(checked > 10);
}

#[test]
fn a_corpus_writes_the_planned_clips() {
    let dir = tempfile::tempdir().unwrap();
    let config = HumanClipConfig {
        fps: 4.0,
        ..preview(false)
    };
    let report = human::generate_corpus(&library(), 3, 1, &config, dir.path(), &NoProgress).unwrap();
    assert_eq!(report.files.len(), 3);
    let names: Vec<String> = report
        .files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "human_spoon_01000000.mcap",
            "human_knife_01000001.mcap",
            "human_roller_01000002.mcap"
        ]
    );
    assert_eq!(report.per_category.iter().map(|(_, n)| n).sum::<usize>(), 3);
    assert_eq!(report.frames, 12);
    assert!((report.seconds - 3.0).abs() < 1e-9);
    assert_eq!(report.egocentric, 0);
    for file in &report.files {
        assert!(file.exists());
    }
    // A second run into the same folder refuses to overwrite.
    let err = human::generate_corpus(&library(), 3, 1, &config, dir.path(), &NoProgress).unwrap_err();
    assert!(matches!(err, HumanError::Exists { .. }), "{err}");
}
