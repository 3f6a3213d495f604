//! Pixels to poses, frame-to-frame tracking (`cargo bench -p p2pt-engine --bench track`): the
//! built-in tracker's `Tracker::step` on a simulated human clip (a spatula held in a hand, RGB-D),
//! started at the first frame's ground truth, at 320×240 and 640×480. Goal (issue 10): ≥ 30
//! frames/s at 640×480 on one core. Baseline in the same run: one depth-and-mask render of the
//! tool at the same size (the tracker renders about three per frame).
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use p2pt_engine::perception::clip::Clip;
use p2pt_engine::perception::mesh::MeshSource;
use p2pt_engine::perception::pipeline::PipelineConfig;
use p2pt_engine::perception::segment::{DepthSegmenter, Segmenter};
use p2pt_engine::perception::track::Tracker;
use p2pt_engine::pose::Pose;
use p2pt_engine::render::{Camera, Frame, Renderer, Scene};
use p2pt_engine::sim::human::{HumanClipConfig, generate_clip, write_clip};
use p2pt_engine::tool::{ToolCategory, ToolLibrary};

fn bench(c: &mut Criterion) {
    let library = ToolLibrary::builtin();
    let dir = tempfile::tempdir().unwrap();
    let config = PipelineConfig::shipped().unwrap();
    let mut g = c.benchmark_group("track");
    g.sample_size(10);
    for (w, h) in [(320, 240), (640, 480)] {
        let clip_config = HumanClipConfig {
            width: w,
            height: h,
            duration_s: [4.0, 4.0],
            egocentric_fraction: 0.0,
            ..Default::default()
        };
        let mut human = generate_clip(&library, ToolCategory::Spatula, 7_000_017, &clip_config).unwrap();
        let path = write_clip(&mut human, &dir.path().join(format!("{w}x{h}"))).unwrap();
        let mut clip = Clip::read(&path, None).unwrap();
        // One second from the middle of the clip, the tool in the hand and moving (at the start
        // the hand is still closing on it, often hiding it).
        let start = clip.frames.len() / 2 - 15;
        clip.frames = clip.frames[start..start + 30].to_vec();
        clip.ground_truth = clip.ground_truth[start..start + 30].to_vec();
        let tool = MeshSource::Template(None).load(&library, clip.meta.tool).unwrap();
        let mut segmenter = DepthSegmenter::new(config.segment.clone()).unwrap();
        segmenter.prepare(&clip.frames, &clip.intrinsics).unwrap();
        let masks: Vec<_> = clip
            .frames
            .iter()
            .enumerate()
            .map(|(i, f)| segmenter.segment(i, f, &clip.intrinsics).unwrap().0)
            .collect();
        let ground_truth: Vec<Pose> = (0..clip.frames.len())
            .map(|i| clip.ground_truth_in_camera(i).unwrap())
            .collect();
        let mut tracker = Tracker::new(&tool, &clip.intrinsics, config.track.clone()).unwrap();
        // How well it tracks here, so a faster tracker that loses the tool does not pass unseen.
        tracker.start_from(ground_truth[0]);
        let points = tool.mesh.sample_surface(500, 3);
        let mut worst: f64 = 0.0;
        let mut registrations = 0;
        for ((frame, mask), gt) in clip.frames.iter().zip(&masks).zip(&ground_truth) {
            let estimate = tracker.step(frame, mask).unwrap();
            registrations += usize::from(estimate.registered);
            worst = worst.max(p2pt_engine::metrics::add_s(&estimate.camera_from_tool, gt, &points).unwrap());
        }
        eprintln!(
            "{w}x{h}: {} frames of {}, worst ADD-S {:.1} mm, {registrations} re-registrations",
            clip.frames.len(),
            clip.meta.tool,
            worst * 1e3
        );
        assert!(
            worst < 0.02 && registrations == 0,
            "{w}x{h}: the tracker lost the tool (worst ADD-S {:.1} mm, {registrations} re-registrations): \
             its speed here would not be tracking's",
            worst * 1e3
        );
        g.throughput(Throughput::Elements(clip.frames.len() as u64));
        g.bench_function(format!("step/{w}x{h}"), |b| {
            b.iter(|| {
                tracker.start_from(ground_truth[0]);
                for (frame, mask) in clip.frames.iter().zip(&masks) {
                    black_box(tracker.step(black_box(frame), mask).unwrap());
                }
            })
        });
        // The baseline: the tool alone rendered (depth and mask) once per frame at its pose.
        let mut scene = Scene::new();
        let object = scene.add(&tool.mesh, ground_truth[0], 1, [200, 200, 200]).unwrap();
        let camera = Camera::new(clip.intrinsics.clone(), Pose::identity());
        let mut renderer = Renderer::new();
        let mut frame = Frame::new(w, h);
        g.bench_function(format!("render_tool/{w}x{h}"), |b| {
            b.iter(|| {
                for gt in &ground_truth {
                    scene.set_pose(object, *gt).unwrap();
                    renderer.render_depth_mask(&scene, &camera, &mut frame).unwrap();
                }
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
