//! The CPU renderer against analytic silhouettes and depths.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::{Point3, Vector3};
use p2pt_engine::episode::Intrinsics;
use p2pt_engine::mesh::{TriMesh, primitives};
use p2pt_engine::pose::Pose;
use p2pt_engine::render::{Camera, Frame, Renderer, Scene};
use p2pt_engine::tool::ToolLibrary;

/// A D435 at the world origin with the world axes as optical axes (+z forward).
fn camera(w: u32, h: u32) -> Camera {
    Camera::new(Intrinsics::d435(w, h), Pose::identity())
}

fn render(scene: &Scene, camera: &Camera) -> Frame {
    let mut frame = Frame::new(1, 1);
    Renderer::new().render(scene, camera, &mut frame).unwrap();
    frame
}

fn cube_scene(distance: f64) -> Scene {
    let mut scene = Scene::new();
    let cube = primitives::box_mesh([1.0, 1.0, 1.0]).unwrap();
    scene
        .add(&cube, Pose::from_translation(0.0, 0.0, distance), 1, [200, 200, 200])
        .unwrap();
    scene
}

#[test]
fn cube_depth_and_silhouette_match_the_analytic_values() {
    let cam = camera(640, 480);
    let frame = render(&cube_scene(3.0), &cam);
    // Front face at z = 2.5; pixel (320, 240) is on the optical axis.
    let d = frame.depth_at(320, 240).unwrap();
    assert!((f64::from(d) - 2.5).abs() <= 1e-4, "centre depth {d}");
    let side = cam.intrinsics.fx / 2.5;
    let expected = side * side;
    let area = frame.count_instance(1) as f64;
    assert!((area / expected - 1.0).abs() < 0.01, "area {area} vs {expected}");
    assert_eq!(frame.count_hits(), frame.count_instance(1));
}

#[test]
fn sphere_silhouette_area_matches_the_disc() {
    let (r, z) = (0.1, 1.5);
    let mut scene = Scene::new();
    let sphere = primitives::uv_sphere(r, 128, 64).unwrap();
    scene
        .add(&sphere, Pose::from_translation(0.0, 0.0, z), 3, [255, 255, 255])
        .unwrap();
    let cam = camera(640, 480);
    let frame = render(&scene, &cam);
    let f = cam.intrinsics.fx;
    // Exact on-axis silhouette radius f·r/√(z²−r²); the small-sphere π r² f² / z² is 0.4 % less.
    let exact = std::f64::consts::PI * r * r * f * f / (z * z - r * r);
    let approx = std::f64::consts::PI * r * r * f * f / (z * z);
    let area = frame.count_instance(3) as f64;
    assert!((area / exact - 1.0).abs() < 0.02, "area {area} vs {exact}");
    assert!((area / approx - 1.0).abs() < 0.02, "area {area} vs {approx}");
    let d = frame.depth_at(320, 240).unwrap();
    assert!((f64::from(d) - (z - r)).abs() < 1e-3, "nearest point depth {d}");
}

#[test]
fn nearer_box_hides_farther_box() {
    let mut scene = Scene::new();
    let small = primitives::box_mesh([0.2, 0.2, 0.2]).unwrap();
    let big = primitives::box_mesh([1.0, 1.0, 0.2]).unwrap();
    // Farther box drawn after the nearer one, so the z-test (not draw order) must decide.
    scene
        .add(&small, Pose::from_translation(0.0, 0.0, 1.0), 1, [255, 0, 0])
        .unwrap();
    scene
        .add(&big, Pose::from_translation(0.0, 0.0, 2.0), 2, [0, 255, 0])
        .unwrap();
    let frame = render(&scene, &camera(640, 480));
    assert_eq!(frame.mask_at(320, 240), Some(1));
    assert!((frame.depth_at(320, 240).unwrap() - 0.9).abs() < 1e-4);
    // 0.3 m off-axis at z = 1.9 is inside the big box only.
    let u = 320 + (615.0 * 0.3 / 1.9) as usize;
    assert_eq!(frame.mask_at(u, 240), Some(2));
    assert!((frame.depth_at(u, 240).unwrap() - 1.9).abs() < 1e-4);
    // The near box occludes the far one where they overlap: its area is the full square.
    let side = 615.0 * 0.2 / 0.9;
    let area = frame.count_instance(1) as f64;
    assert!((area / (side * side) - 1.0).abs() < 0.02, "{area}");
    let rgb = frame.rgb_at(320, 240).unwrap();
    assert!(rgb[0] > 0 && rgb[1] == 0 && rgb[2] == 0, "{rgb:?}");
}

#[test]
fn instance_ids_are_written_where_each_object_is() {
    let mut scene = Scene::new();
    let cube = primitives::box_mesh([0.1, 0.1, 0.1]).unwrap();
    let ids = [7u16, 300, 65535];
    let xs = [-0.4, 0.0, 0.4];
    for (&id, &x) in ids.iter().zip(&xs) {
        scene
            .add(&cube, Pose::from_translation(x, 0.1, 1.5), id, [100, 100, 100])
            .unwrap();
    }
    let cam = camera(640, 480);
    let frame = render(&scene, &cam);
    for (&id, &x) in ids.iter().zip(&xs) {
        let [u, v] = cam.project(&Point3::new(x, 0.1, 1.45)).unwrap();
        assert_eq!(frame.mask_at(u.round() as usize, v.round() as usize), Some(id));
    }
    let mut seen: Vec<u16> = frame.mask().to_vec();
    seen.sort_unstable();
    seen.dedup();
    assert_eq!(seen, vec![0, 7, 300, 65535]);
}

#[test]
fn rendering_is_deterministic() {
    let tools = ToolLibrary::builtin();
    let mut scene = cube_scene(4.0);
    for (i, tool) in tools.iter().enumerate() {
        let x = -0.6 + 0.08 * i as f64;
        let pose = Pose::from_xyz_rpy([x, 0.0, 1.2], [0.3 * i as f64, 0.5, 0.1]);
        scene.add(&tool.mesh, pose, 10 + i as u16, [90, 160, 220]).unwrap();
    }
    let cam = camera(320, 240);
    let a = render(&scene, &cam);
    let mut renderer = Renderer::new();
    let mut b = Frame::new(320, 240);
    renderer.render(&scene, &cam, &mut b).unwrap();
    renderer.render(&scene, &cam, &mut b).unwrap();
    assert_eq!(a.rgb(), b.rgb());
    assert_eq!(a.mask(), b.mask());
    let bits = |f: &Frame| f.depth().iter().map(|d| d.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
    // The depth-and-mask path gives the same depth and mask.
    let mut c = Frame::new(320, 240);
    renderer.render_depth_mask(&scene, &cam, &mut c).unwrap();
    assert_eq!(a.mask(), c.mask());
    assert_eq!(bits(&a), bits(&c));
}

#[test]
fn mesh_behind_the_camera_renders_nothing() {
    let frame = render(&cube_scene(-3.0), &camera(320, 240));
    assert_eq!(frame.count_hits(), 0);
    assert_eq!(frame.count_instance(0), 320 * 240);
    assert!(frame.rgb().iter().all(|p| *p == [0, 0, 0]));
}

#[test]
fn triangle_crossing_the_near_plane_is_clipped() {
    // One vertex behind the camera, two in front; the expected depth on the optical axis is
    // the intersection of the axis with the triangle's plane.
    let a = Point3::new(-1.0, -1.0, 2.0);
    let b = Point3::new(1.0, -1.0, 2.0);
    let c = Point3::new(0.0, 1.0, -1.0);
    let tri = TriMesh::new(vec![a, b, c], vec![[0, 1, 2]]);
    let mut scene = Scene::new();
    scene.add(&tri, Pose::identity(), 5, [255, 255, 255]).unwrap();
    let cam = camera(640, 480);
    let frame = render(&scene, &cam);
    assert!(frame.count_instance(5) > 1000);
    for (d, m) in frame.depth().iter().zip(frame.mask()) {
        assert!(d.is_finite());
        if *m == 5 {
            assert!(f64::from(*d) >= cam.near - 1e-6 && *d <= 2.0 + 1e-4, "{d}");
        } else {
            assert_eq!(*d, 0.0);
        }
    }
    // Where the optical axis meets the plane of the triangle.
    let n = (b - a).cross(&(c - a));
    let t = n.dot(&a.coords) / n.z;
    let d = frame.depth_at(320, 240).unwrap();
    assert_eq!(frame.mask_at(320, 240), Some(5));
    assert!((f64::from(d) - t).abs() < 1e-4, "{d} vs {t}");
}

#[test]
fn mask_area_scales_with_resolution() {
    let mut scene = Scene::new();
    let sphere = primitives::uv_sphere(0.15, 48, 24).unwrap();
    let cube = primitives::box_mesh([0.2, 0.3, 0.1]).unwrap();
    scene
        .add(&sphere, Pose::from_translation(0.1, -0.05, 1.3), 1, [255, 255, 255])
        .unwrap();
    scene
        .add(
            &cube,
            Pose::from_xyz_rpy([-0.2, 0.1, 1.1], [0.3, 0.6, 0.2]),
            2,
            [255, 255, 255],
        )
        .unwrap();
    let low = render(&scene, &camera(320, 240));
    let high = render(&scene, &camera(640, 480));
    for id in [1, 2] {
        let ratio = high.count_instance(id) as f64 / low.count_instance(id) as f64;
        assert!((ratio / 4.0 - 1.0).abs() < 0.02, "id {id}: ratio {ratio}");
    }
}

#[test]
fn builtin_tools_render() {
    let cam = Camera::look_at(
        Intrinsics::d435(224, 224),
        Point3::new(0.0, -0.6, 0.4),
        Point3::origin(),
        Vector3::z(),
    )
    .unwrap();
    let mut renderer = Renderer::new();
    let mut frame = Frame::new(224, 224);
    for tool in ToolLibrary::builtin().iter() {
        let mut scene = Scene::new();
        scene.add(&tool.mesh, Pose::identity(), 1, [200, 120, 60]).unwrap();
        renderer.render(&scene, &cam, &mut frame).unwrap();
        assert!(
            frame.count_instance(1) > 50,
            "{} covers {} px",
            tool.name,
            frame.count_instance(1)
        );
    }
}

#[test]
fn lambert_shading_and_background() {
    let mut renderer = Renderer::new();
    renderer.background = [10, 20, 30];
    renderer.light.direction_in_world = Vector3::new(0.0, 0.0, -1.0); // towards the camera
    let mut frame = Frame::new(320, 240);
    renderer
        .render(&cube_scene(3.0), &camera(320, 240), &mut frame)
        .unwrap();
    assert_eq!(frame.rgb_at(0, 0), Some([10, 20, 30]));
    // Front face normal −z faces the light: ambient + diffuse = 1.
    assert_eq!(frame.rgb_at(160, 120), Some([200, 200, 200]));
    renderer.light.direction_in_world = Vector3::new(1.0, 0.0, 0.0); // grazing: ambient only
    renderer
        .render(&cube_scene(3.0), &camera(320, 240), &mut frame)
        .unwrap();
    assert_eq!(frame.rgb_at(160, 120), Some([60, 60, 60]));
}

#[test]
fn back_face_culling_keeps_closed_meshes_and_drops_back_faces() {
    let mut renderer = Renderer::new();
    renderer.cull_back_faces = true;
    let mut frame = Frame::new(320, 240);
    renderer
        .render(&cube_scene(3.0), &camera(320, 240), &mut frame)
        .unwrap();
    assert!((frame.depth_at(160, 120).unwrap() - 2.5).abs() < 1e-4);
    // Inside the cube every face is a back face: nothing is drawn.
    renderer
        .render(&cube_scene(0.0), &camera(320, 240), &mut frame)
        .unwrap();
    assert_eq!(frame.count_hits(), 0);
}

#[test]
fn invalid_cameras_and_meshes_are_errors() {
    let mut cam = camera(320, 240);
    cam.near = 0.0;
    let mut frame = Frame::new(1, 1);
    assert!(Renderer::new().render(&cube_scene(3.0), &cam, &mut frame).is_err());
    let bad = TriMesh::new(vec![Point3::origin()], vec![[0, 1, 2]]);
    assert!(Scene::new().add(&bad, Pose::identity(), 1, [0; 3]).is_err());
}
