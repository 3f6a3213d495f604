//! CPU rendering of a full scene: the UR10e + 2F-140 link visuals, a table and a hammer, seen
//! by a D435 in front of the workspace (`cargo bench -p p2pt-engine --bench render`). Goals on
//! one core: ≥ 200 fps at 224×224 and ≥ 30 fps at 640×480.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, Vector3};
use p2pt_engine::episode::Intrinsics;
use p2pt_engine::mesh::primitives;
use p2pt_engine::pose::Pose;
use p2pt_engine::render::{Camera, Frame, Renderer, Scene};
use p2pt_engine::robot::RobotModel;
use p2pt_engine::tool::{ToolCategory, ToolLibrary};

/// The scene and the point the camera looks at.
fn full_scene() -> (Scene, Point3<f64>) {
    let model = RobotModel::from_urdf_file(p2pt_engine::assets::ur10e_urdf()).unwrap();
    let mut q = model.neutral_positions();
    for (qi, home) in q.iter_mut().zip([0.0, -1.8, 1.8, -1.57, -1.57, 0.0]) {
        *qi = home;
    }
    let poses = model.forward_kinematics(&q).unwrap();
    let mut scene = Scene::new();
    let mut id = 1u16;
    for (link, root_from_link) in model.links.iter().zip(&poses.0) {
        for shape in &link.visuals {
            if let Ok(mesh) = shape.geometry.mesh() {
                scene
                    .add(&mesh, root_from_link * &shape.link_from_shape, id, [200, 200, 210])
                    .unwrap();
                id += 1;
            }
        }
    }
    let table = primitives::box_mesh([1.6, 1.2, 0.05]).unwrap();
    let table_top = -0.02;
    scene
        .add(
            &table,
            Pose::from_translation(0.6, 0.0, table_top - 0.025),
            100,
            [150, 110, 70],
        )
        .unwrap();
    let tools = ToolLibrary::builtin();
    let hammer = tools.get(ToolCategory::Hammer).unwrap();
    let world_from_tool = Pose::from_translation(0.7, 0.2, table_top) * hammer.table_from_tool_rest;
    scene.add(&hammer.mesh, world_from_tool, 200, [180, 40, 40]).unwrap();
    (scene, Point3::new(0.4, 0.0, 0.3))
}

fn bench(c: &mut Criterion) {
    let (scene, target) = full_scene();
    let mut renderer = Renderer::new();
    let mut g = c.benchmark_group("render");
    for (w, h) in [(224, 224), (640, 480)] {
        let camera = Camera::look_at(Intrinsics::d435(w, h), Point3::new(2.2, 0.3, 1.1), target, Vector3::z()).unwrap();
        let mut frame = Frame::new(w, h);
        renderer.render(&scene, &camera, &mut frame).unwrap();
        eprintln!(
            "{w}x{h}: {} triangles, {} of {} pixels hit",
            scene.triangle_count(),
            frame.count_hits(),
            w * h
        );
        g.bench_function(format!("rgb_depth_mask/{w}x{h}"), |b| {
            b.iter(|| {
                renderer
                    .render(black_box(&scene), black_box(&camera), &mut frame)
                    .unwrap()
            })
        });
        g.bench_function(format!("depth_mask/{w}x{h}"), |b| {
            b.iter(|| {
                renderer
                    .render_depth_mask(black_box(&scene), black_box(&camera), &mut frame)
                    .unwrap()
            })
        });
    }
    g.finish();
    // JPEG encoding of the 640×480 frame: the encoder `Frame::encode_jpeg` uses against the
    // `image` crate's (the baseline it replaced), same frame, same quality.
    let camera = Camera::look_at(
        Intrinsics::d435(640, 480),
        Point3::new(2.2, 0.3, 1.1),
        target,
        Vector3::z(),
    )
    .unwrap();
    let mut frame = Frame::new(640, 480);
    renderer.render(&scene, &camera, &mut frame).unwrap();
    let mut g = c.benchmark_group("encode_jpeg");
    g.bench_function("jpeg_encoder/640x480/q90", |b| {
        b.iter(|| frame.encode_jpeg(black_box(90)).unwrap())
    });
    g.bench_function("jpeg_encoder_420/640x480/q90", |b| {
        b.iter(|| {
            let mut out = Vec::new();
            let mut e = jpeg_encoder::Encoder::new(&mut out, black_box(90));
            e.set_sampling_factor(jpeg_encoder::SamplingFactor::F_2_2);
            e.encode(frame.rgb_bytes(), 640, 480, jpeg_encoder::ColorType::Rgb)
                .unwrap();
            out
        })
    });
    g.bench_function("image_crate/640x480/q90", |b| {
        b.iter(|| {
            let mut out = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, black_box(90))
                .encode(frame.rgb_bytes(), 640, 480, image::ExtendedColorType::Rgb8)
                .unwrap();
            out
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
