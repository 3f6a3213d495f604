//! The offscreen renderer on whatever adapter the machine has (Mesa's lavapipe/llvmpipe on CI):
//! every primitive kind lands where the view puts it, in its colour, and a fixed scene matches
//! its golden image within a tolerance.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use nalgebra::{Isometry3, Point3, Vector3};
use p2pt_viewer::camera::OrbitCamera;
use p2pt_viewer::draw::{LineBatch, MeshBatch};
use p2pt_viewer::gpu::PointInstance;
use p2pt_viewer::offscreen::Offscreen;
use p2pt_viewer::scene::{ImagePlane, Scene, View};

fn cube(batch: &mut MeshBatch, centre: [f64; 3], half: f64, rgba: [f32; 4]) {
    let h = half;
    let p: Vec<Point3<f64>> = (0..8)
        .map(|i| {
            Point3::new(
                if i & 1 == 0 { -h } else { h },
                if i & 2 == 0 { -h } else { h },
                if i & 4 == 0 { -h } else { h },
            )
        })
        .collect();
    let faces = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let triangles: Vec<[u32; 3]> = faces
        .iter()
        .flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]])
        .collect();
    batch.mesh(
        &p,
        &triangles,
        &Isometry3::translation(centre[0], centre[1], centre[2]),
        rgba,
    );
}

/// A scene with one of each primitive kind at known places.
fn test_scene(view: &View) -> Scene {
    let mut scene = Scene::new();
    scene.background = [0.0, 0.0, 0.0, 1.0];
    cube(&mut scene.meshes, [0.0, 0.0, 0.0], 0.2, [0.9, 0.1, 0.1, 1.0]);
    let grid_dir = view.direction_to(&Point3::origin());
    scene
        .lines
        .grid(&Point3::new(0.0, 0.0, -0.2), 1.0, 0.25, 0.01, [0.5, 0.5, 0.5, 1.0]);
    let path: Vec<Point3<f64>> = (0..=20)
        .map(|k| {
            let s = k as f64 / 20.0;
            Point3::new(0.6 * (s * 3.0).cos(), 0.6 * (s * 3.0).sin(), 0.3 * s)
        })
        .collect();
    scene.lines.polyline(&path, 0.03, &grid_dir, [0.1, 0.3, 1.0, 1.0], true);
    scene.points.push(PointInstance {
        position: [0.0, 0.0, 0.6],
        size: 0.12,
        colour: [0.1, 0.9, 0.1, 1.0],
    });
    let (w, h) = (4u32, 2u32);
    let mut rgba = Vec::new();
    for k in 0..(w * h) {
        rgba.extend_from_slice(if k % 2 == 0 {
            &[255, 255, 0, 255]
        } else {
            &[255, 0, 255, 255]
        });
    }
    scene.images.push(ImagePlane {
        corners: [
            Point3::new(-0.2, 0.7, 0.5),
            Point3::new(0.2, 0.7, 0.5),
            Point3::new(0.2, 0.7, 0.3),
            Point3::new(-0.2, 0.7, 0.3),
        ],
        width: w,
        height: h,
        rgba,
        opacity: 1.0,
    });
    let mut ghost = MeshBatch::new();
    cube(&mut ghost, [0.0, -0.6, 0.0], 0.1, [1.0, 1.0, 1.0, 0.3]);
    scene.ghosts = ghost;
    scene
}

fn camera() -> OrbitCamera {
    OrbitCamera {
        target: Point3::new(0.0, 0.0, 0.1),
        distance: 2.5,
        yaw: -1.2,
        pitch: 0.5,
        fov_y: 45f64.to_radians(),
    }
}

fn offscreen() -> Offscreen {
    Offscreen::new(1).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn every_primitive_lands_where_the_view_puts_it() {
    let mut renderer = offscreen();
    let (w, h) = (320u32, 240u32);
    let camera = camera();
    let view = View::orbit(&camera, w, h);
    let scene = test_scene(&view);
    let image = renderer.render(&scene, &view, w, h).unwrap();
    assert_eq!(image.dimensions(), (w, h));
    let at = |p: Point3<f64>| {
        let [u, v] = view.project(&p, w, h).unwrap();
        *image.get_pixel(u as u32, v as u32)
    };
    // The red cube's centre.
    let cube = at(Point3::new(0.0, 0.0, 0.0));
    assert!(cube[0] > 120 && cube[1] < 60 && cube[2] < 60, "cube {cube:?}");
    // The green point sprite.
    let point = at(Point3::new(0.0, 0.0, 0.6));
    assert!(point[1] > 150 && point[0] < 100, "point {point:?}");
    // Near the start of the blue trajectory (full alpha): halfway along its first segment.
    let (c, s) = (0.15f64.cos(), 0.15f64.sin());
    let path = at(Point3::new(0.3 + 0.3 * c, 0.3 * s, 0.0075));
    assert!(path[2] > 150 && path[0] < 120, "path {path:?}");
    // The image plane's top-left texel is yellow, its top-right-but-one magenta.
    let yellow = at(Point3::new(-0.15, 0.7, 0.45));
    assert!(yellow[0] > 200 && yellow[1] > 200 && yellow[2] < 80, "image {yellow:?}");
    let magenta = at(Point3::new(-0.05, 0.7, 0.45));
    assert!(
        magenta[0] > 200 && magenta[1] < 80 && magenta[2] > 200,
        "image {magenta:?}"
    );
    // The translucent ghost lets the background through: grey, not white.
    let ghost = at(Point3::new(0.0, -0.6, 0.0));
    assert!(ghost[0] > 60 && ghost[0] < 220, "ghost {ghost:?}");
    // A corner far from everything is the background.
    assert_eq!(*image.get_pixel(2, 2), image::Rgba([0, 0, 0, 255]));
    // A pinhole view from −x looking at the cube sees it in the image centre.
    let world_from_optical = Isometry3::face_towards(
        &Point3::new(-2.0, 0.0, 0.0),
        &Point3::origin(),
        &Vector3::new(0.0, 0.0, -1.0),
    );
    let intrinsics = p2pt_viewer::scene::PinholeIntrinsics {
        fx: 300.0,
        fy: 300.0,
        cx: 160.0,
        cy: 120.0,
    };
    let pinhole = View::pinhole(&world_from_optical, intrinsics, w, h);
    let image = renderer.render(&scene, &pinhole, w, h).unwrap();
    let centre = image.get_pixel(160, 120);
    assert!(centre[0] > 120 && centre[1] < 60, "pinhole centre {centre:?}");
}

/// Mean absolute difference per channel and the fraction of pixels off by more than 24 levels.
fn difference(a: &image::RgbaImage, b: &image::RgbaImage) -> (f64, f64) {
    p2pt_viewer::offscreen::image_difference(a, b, 24).expect("pictures of one size")
}

#[test]
fn the_primitive_scene_matches_its_golden_image() {
    let golden_path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/primitives.png");
    let mut renderer = offscreen();
    let (w, h) = (320u32, 240u32);
    let view = View::orbit(&camera(), w, h);
    let image = renderer.render(&test_scene(&view), &view, w, h).unwrap();
    if std::env::var_os("P2PT_UPDATE_GOLDEN").is_some() {
        image.save(&golden_path).unwrap();
    }
    let golden = image::open(&golden_path)
        .unwrap_or_else(|e| panic!("{}: {e} (P2PT_UPDATE_GOLDEN=1 writes it)", golden_path.display()))
        .to_rgba8();
    assert_eq!(golden.dimensions(), image.dimensions());
    let (mean, off) = difference(&image, &golden);
    let out = std::env::temp_dir().join("p2pt-primitives-actual.png");
    image.save(&out).unwrap();
    assert!(
        mean < 2.0 && off < 0.01,
        "differs from {}: mean {mean:.2} levels, {:.2}% of pixels off by > 24 (actual image: {})",
        golden_path.display(),
        100.0 * off,
        out.display()
    );
    // The comparison is not blind: a scene without the cube is far off.
    let mut changed = test_scene(&view);
    changed.meshes = MeshBatch::new();
    let other = renderer.render(&changed, &view, w, h).unwrap();
    let (_, off) = difference(&other, &golden);
    assert!(
        off > 0.02,
        "removing the cube changed only {:.2}% of pixels",
        100.0 * off
    );
    let _ = LineBatch::new();
}
