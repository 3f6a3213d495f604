//! `.rrd` recordings written with the Rerun SDK, read back as scenes: the transform hierarchy,
//! static and temporal data, clears, every supported archetype, errors for bad input, and a
//! render of the result.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::path::{Path, PathBuf};

use nalgebra::Point3;
use p2pt_viewer::camera::OrbitCamera;
use p2pt_viewer::rrd::{RrdError, RrdFile, TimelineKind, scene_bounds};
use p2pt_viewer::scene::{Scene, View};

/// sRGB red as the scene holds it (linear).
const RED: [f32; 4] = [1.0, 0.0, 0.0, 1.0];

fn png(width: u32, height: u32) -> Vec<u8> {
    let img = image::RgbaImage::from_fn(width, height, |x, _| {
        if x % 2 == 0 {
            image::Rgba([255, 255, 0, 255])
        } else {
            image::Rgba([255, 0, 255, 255])
        }
    });
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

/// A binary STL tetrahedron (4 triangles).
fn stl_tetrahedron() -> Vec<u8> {
    let v = [[0.0f32, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]];
    let faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&(faces.len() as u32).to_le_bytes());
    for f in faces {
        out.extend_from_slice(&[0u8; 12]);
        for i in f {
            for c in v[i] {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        out.extend_from_slice(&[0u8; 2]);
    }
    out
}

/// A GLB with one triangle (0,0,0), (1,0,0), (0,1,0) in a node moved 3 m down, material green.
fn glb_triangle() -> Vec<u8> {
    let json = r#"{"asset":{"version":"2.0"},"buffers":[{"byteLength":36}],"bufferViews":[{"buffer":0,"byteLength":36}],"accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}],"materials":[{"pbrMetallicRoughness":{"baseColorFactor":[0,1,0,1]}}],"meshes":[{"primitives":[{"attributes":{"POSITION":0},"material":0}]}],"nodes":[{"mesh":0,"translation":[0,0,-3]}],"scenes":[{"nodes":[0]}],"scene":0}"#;
    let mut json = json.as_bytes().to_vec();
    while !json.len().is_multiple_of(4) {
        json.push(b' ');
    }
    let bin: Vec<u8> = [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
        .iter()
        .flat_map(|f| f.to_le_bytes())
        .collect();
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

/// Writes the test recording:
///
/// - `world/parent`: `Transform3D` at frame 0 (t = 0 s): +1 m x, 90° about z (axis-angle); at
///   frame 1 (t = 0.5 s): +2 m y, 180° about z (quaternion).
/// - `world/parent/child`: static `Transform3D` +1 m z and a static red `Mesh3D` triangle
///   (0,0,0), (1,0,0), (0,1,0).
/// - `world/points`: static `Points3D`, 3 points of radius 5 cm at z = 3.5.
/// - `world/strip`: `LineStrips3D`, 3 points at frame 0, two strips of 2 points at frame 1.
/// - `world/predicted` + `world/predicted/axes`: a strip and arrows at frame 0, a recursive
///   `Clear` of `world/predicted` at frame 1.
/// - `world/box`: static `Boxes3D` half size 0.5 centred at z = −1.
/// - `world/asset`: static `Asset3D` STL tetrahedron; `world/glb` a GLB triangle at z = −3.
/// - `world/axes`: static `TransformAxes3D`.
/// - `world/camera`: static `Pinhole` (fx = fy = 100, 200×100, image plane at 0.5 m),
///   `Transform3D` 5 m up looking down; `world/camera/image` a 4×2 PNG at frame 1 only;
///   `world/camera/raw` a static 2×2 RGB `Image`; `world/camera/depth` a static 2×2 depth image
///   (u16 mm) 2 m deep.
fn write_recording(path: &Path) {
    let rec = rerun::RecordingStreamBuilder::new("p2pt_rrd_test")
        .enabled(true)
        .save(path)
        .unwrap();
    rec.log_static(
        "world/parent/child",
        &rerun::Transform3D::from_translation([0.0, 0.0, 1.0]),
    )
    .unwrap();
    rec.log_static(
        "world/parent/child",
        &rerun::Mesh3D::new([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
            .with_triangle_indices([[0, 1, 2]])
            .with_albedo_factor(rerun::Rgba32::from_rgb(255, 0, 0)),
    )
    .unwrap();
    rec.log_static(
        "world/points",
        &rerun::Points3D::new([[0.0, 0.0, 3.5], [0.5, 0.0, 3.5], [1.0, 0.0, 3.5]])
            .with_radii([0.05])
            .with_colors([rerun::Color::from_rgb(0, 255, 0)]),
    )
    .unwrap();
    rec.log_static(
        "world/box",
        &rerun::Boxes3D::from_centers_and_half_sizes([[0.0, 0.0, -1.0]], [[0.5, 0.5, 0.5]]),
    )
    .unwrap();
    rec.log_static(
        "world/asset",
        &rerun::Asset3D::from_file_contents(stl_tetrahedron(), Some(rerun::MediaType::stl())),
    )
    .unwrap();
    rec.log_static(
        "world/glb",
        &rerun::Asset3D::from_file_contents(glb_triangle(), Some(rerun::MediaType::glb())),
    )
    .unwrap();
    rec.log_static("world/axes", &rerun::TransformAxes3D::new(0.3)).unwrap();
    rec.log_static(
        "world/camera",
        &rerun::Pinhole::from_focal_length_and_resolution([100.0, 100.0], [200.0, 100.0])
            .with_image_plane_distance(0.5),
    )
    .unwrap();
    rec.log_static(
        "world/camera",
        &rerun::Transform3D::from_translation_rotation(
            [0.0, 0.0, 5.0],
            rerun::RotationAxisAngle::new([1.0, 0.0, 0.0], rerun::Angle::from_degrees(180.0)),
        ),
    )
    .unwrap();
    rec.log_static(
        "world/camera/raw",
        &rerun::Image::from_rgb24(vec![255u8; 2 * 2 * 3], [2, 2]).with_draw_order(5.0),
    )
    .unwrap();
    let depth: Vec<u8> = [2000u16; 4].iter().flat_map(|d| d.to_le_bytes()).collect();
    rec.log_static(
        "world/camera/depth",
        &rerun::DepthImage::from_gray16(depth, [2, 2]).with_meter(1000.0),
    )
    .unwrap();

    rec.set_time_sequence("frame", 0);
    rec.set_duration_secs("time", 0.0);
    rec.log(
        "world/parent",
        &rerun::Transform3D::from_translation_rotation(
            [1.0, 0.0, 0.0],
            rerun::RotationAxisAngle::new([0.0, 0.0, 1.0], rerun::Angle::from_degrees(90.0)),
        ),
    )
    .unwrap();
    rec.log(
        "world/strip",
        &rerun::LineStrips3D::new([[[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [1.0, 1.0, 2.0]]]).with_radii([0.01]),
    )
    .unwrap();
    rec.log(
        "world/predicted",
        &rerun::LineStrips3D::new([[[0.0, 0.0, 0.5], [0.0, 1.0, 0.5]]]),
    )
    .unwrap();
    rec.log(
        "world/predicted/axes",
        &rerun::Arrows3D::from_vectors([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]).with_origins([[0.0, 0.0, 0.5]]),
    )
    .unwrap();

    rec.set_time_sequence("frame", 1);
    rec.set_duration_secs("time", 0.5);
    rec.log(
        "world/parent",
        &rerun::Transform3D::from_translation_rotation(
            [0.0, 2.0, 0.0],
            rerun::Quaternion::from_xyzw([0.0, 0.0, 1.0, 0.0]),
        ),
    )
    .unwrap();
    rec.log(
        "world/strip",
        &rerun::LineStrips3D::new([
            vec![[0.0, 0.0, 2.0], [1.0, 0.0, 2.0]],
            vec![[0.0, 1.0, 2.0], [1.0, 1.0, 2.0]],
        ]),
    )
    .unwrap();
    rec.log("world/predicted", &rerun::Clear::recursive()).unwrap();
    rec.log(
        "world/camera/image",
        &rerun::EncodedImage::new(png(4, 2)).with_media_type(rerun::MediaType::png()),
    )
    .unwrap();
    rec.flush_blocking().unwrap();
    drop(rec);
}

struct Fixture {
    _dir: tempfile::TempDir,
    path: PathBuf,
    rrd: RrdFile,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("test.rrd");
    write_recording(&path);
    let rrd = RrdFile::open(&path).unwrap_or_else(|e| panic!("{e}"));
    Fixture { _dir: dir, path, rrd }
}

fn view() -> View {
    let camera = OrbitCamera {
        target: Point3::new(0.0, 0.0, 1.0),
        distance: 8.0,
        yaw: -0.8,
        pitch: 0.6,
        fov_y: 45f64.to_radians(),
    };
    View::orbit(&camera, 320, 240)
}

/// The red triangle's corners, sorted.
fn red_triangle(scene: &Scene) -> Vec<[f32; 3]> {
    let mut corners: Vec<[f32; 3]> = scene
        .meshes
        .vertices
        .iter()
        .filter(|v| v.colour == RED)
        .map(|v| v.position)
        .collect();
    corners.sort_by(|a, b| a.partial_cmp(b).unwrap());
    corners
}

fn assert_close(got: &[[f32; 3]], want: &[[f32; 3]]) {
    assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
    let close = |a: &[f32; 3], b: &[f32; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5);
    for w in want {
        assert!(got.iter().any(|g| close(g, w)), "{w:?} not in {got:?}");
    }
}

#[test]
fn timelines_span_what_was_logged() {
    let f = fixture();
    assert_eq!(f.rrd.recordings().len(), 1);
    let rec = f.rrd.first();
    assert_eq!(rec.application_id(), "p2pt_rrd_test");
    let entities = rec.entities();
    for e in ["/world/parent", "/world/parent/child", "/world/camera/image"] {
        assert!(entities.iter().any(|x| x == e), "{e} missing from {entities:?}");
    }
    let timelines = f.rrd.timelines();
    let frame = timelines.iter().find(|t| t.name == "frame").unwrap();
    assert_eq!((frame.kind, frame.min, frame.max), (TimelineKind::Sequence, 0.0, 1.0));
    let time = timelines.iter().find(|t| t.name == "time").unwrap();
    assert_eq!((time.kind, time.min, time.max), (TimelineKind::Duration, 0.0, 0.5));
}

#[test]
fn the_transform_hierarchy_places_the_mesh_at_each_frame() {
    let f = fixture();
    let view = view();
    // Frame 0: child +1 z, then 90° about z, then +1 x.
    let frame0 = f.rrd.scene_at("frame", 0.0, &view).unwrap();
    assert_close(
        &red_triangle(&frame0),
        &[[1.0, 0.0, 1.0], [1.0, 1.0, 1.0], [0.0, 0.0, 1.0]],
    );
    // Frame 1: child +1 z, then 180° about z, then +2 y.
    let frame1 = f.rrd.scene_at("frame", 1.0, &view).unwrap();
    assert_close(
        &red_triangle(&frame1),
        &[[0.0, 2.0, 1.0], [-1.0, 2.0, 1.0], [0.0, 1.0, 1.0]],
    );
    assert_ne!(frame0, frame1);
    // Latest at or before: frame 7 shows frame 1's pose; the duration timeline agrees.
    assert_eq!(
        red_triangle(&f.rrd.scene_at("frame", 7.0, &view).unwrap()),
        red_triangle(&frame1)
    );
    assert_eq!(
        red_triangle(&f.rrd.scene_at("time", 0.25, &view).unwrap()),
        red_triangle(&frame0)
    );
    assert_eq!(
        red_triangle(&f.rrd.scene_at("time", 0.5, &view).unwrap()),
        red_triangle(&frame1)
    );
    // Before anything temporal was logged the parent has no transform yet: only the child's.
    let before = f.rrd.scene_at("frame", -1.0, &view).unwrap();
    assert_close(
        &red_triangle(&before),
        &[[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]],
    );
}

#[test]
fn static_data_shows_at_all_times_and_counts_are_right() {
    let f = fixture();
    let view = view();
    for (timeline, time) in [("frame", -5.0), ("frame", 0.0), ("frame", 1.0), ("time", 100.0)] {
        let scene = f.rrd.scene_at(timeline, time, &view).unwrap();
        // Triangle + box (12) + tetrahedron (4) + GLB triangle.
        assert_eq!(scene.meshes.triangles(), 1 + 12 + 4 + 1, "{timeline} {time}");
        let glb: Vec<_> = scene.meshes.vertices.iter().filter(|v| v.position[2] == -3.0).collect();
        assert_eq!(glb.len(), 3);
        assert!(
            glb.iter()
                .all(|v| v.colour == [0.0, 1.0, 0.0, 1.0] && v.normal == [0.0, 0.0, 1.0]),
            "{glb:?}"
        );
        assert!(scene.ghosts.vertices.is_empty());
        // 3 points plus the 2×2 depth image.
        assert_eq!(scene.points.len(), 3 + 4, "{timeline} {time}");
        let ours: Vec<_> = scene.points.iter().filter(|p| p.position[2] == 3.5).collect();
        assert_eq!(ours.len(), 3);
        assert!(
            ours.iter()
                .all(|p| (p.size - 0.1).abs() < 1e-6 && p.colour == [0.0, 1.0, 0.0, 1.0])
        );
        // The box spans z −1.5 to −0.5.
        let box_z: Vec<f32> = scene
            .meshes
            .vertices
            .iter()
            .map(|v| v.position[2])
            .filter(|z| *z < -0.1 && *z > -2.0)
            .collect();
        assert_eq!(box_z.len(), 36);
        assert!(box_z.iter().all(|z| (z + 1.5).abs() < 1e-6 || (z + 0.5).abs() < 1e-6));
        // Depth points 2 m in front of the camera at z = 5, looking down.
        let depth: Vec<_> = scene
            .points
            .iter()
            .filter(|p| (p.position[2] - 3.0).abs() < 1e-4)
            .collect();
        assert_eq!(depth.len(), 4);
        // The static raw image is on the camera's plane at every time.
        assert!(
            scene
                .images
                .iter()
                .any(|i| i.width == 2 && i.height == 2 && i.rgba.iter().all(|b| *b == 255))
        );
    }
}

#[test]
fn temporal_lines_images_and_clears_follow_the_frame() {
    let f = fixture();
    let view = view();
    let frame0 = f.rrd.scene_at("frame", 0.0, &view).unwrap();
    let frame1 = f.rrd.scene_at("frame", 1.0, &view).unwrap();
    let lines = |s: &Scene, z: f32| {
        s.lines
            .vertices
            .iter()
            .filter(|v| (v.position[2] - z).abs() < 0.05)
            .count()
            / 3
    };
    // The strip at z = 2: two segments at frame 0, two one-segment strips at frame 1 (2 triangles each).
    assert_eq!(lines(&frame0, 2.0), 4);
    assert_eq!(lines(&frame1, 2.0), 4);
    let strip_ys = |s: &Scene| {
        let mut ys: Vec<i32> = s
            .lines
            .vertices
            .iter()
            .filter(|v| (v.position[2] - 2.0).abs() < 0.05)
            .map(|v| v.position[1].round() as i32)
            .collect();
        ys.dedup();
        ys
    };
    assert_ne!(strip_ys(&frame0), strip_ys(&frame1));
    // The predicted strip (1 segment) and its two arrows (shaft + two head strokes each) at
    // z = 0.5 exist at frame 0 and are cleared, recursively, at frame 1.
    assert_eq!(lines(&frame0, 0.5), 2 + 2 * 3 * 2);
    assert_eq!(lines(&frame1, 0.5), 0);
    // The encoded image appears at frame 1 only, on the image plane 0.5 m below the camera.
    let encoded = |s: &Scene| s.images.iter().filter(|i| i.width == 4 && i.height == 2).count();
    assert_eq!(encoded(&frame0), 0);
    assert_eq!(encoded(&frame1), 1);
    let plane = frame1.images.iter().find(|i| i.width == 4).unwrap();
    assert!(plane.is_valid());
    assert!(
        plane.corners.iter().all(|c| (c.z - 4.5).abs() < 0.01),
        "{:?}",
        plane.corners
    );
    // Its top-left pixel is at image (0, 0): x = −cx/fx · 0.5 m = −0.5; y flipped by the camera's half turn.
    assert!(
        (plane.corners[0].x + 0.5).abs() < 0.01 && (plane.corners[0].y - 0.25).abs() < 0.01,
        "{:?}",
        plane.corners
    );
    assert_eq!(&plane.rgba[..4], &[255, 255, 0, 255]);
    // Frustum and axes lines are there at all times (frustum: 8 segments, axes: 3).
    assert!(frame0.lines.triangles() >= 2 * (8 + 3) + 4 + 14);
    // The depth image back-projects 2 m below the camera, inside the frustum's footprint, one
    // pixel's footprint (1 cm at 2 m) wide.
    let depth: Vec<_> = frame1.points.iter().filter(|p| p.position[2] != 3.5).collect();
    assert_eq!(depth.len(), 4);
    for p in depth {
        assert!((p.position[2] - 3.0).abs() < 1e-4, "{p:?}");
        assert!(p.position[0].abs() < 2.0 && p.position[1].abs() < 1.0, "{p:?}");
        assert!((p.size - 0.02).abs() < 1e-4, "{p:?}");
    }
}

#[test]
fn bounds_cover_everything_drawn() {
    let f = fixture();
    let (lo, hi) = f.rrd.bounds("frame", 1.0).unwrap().unwrap();
    // The GLB at z = −3, the camera at z = 5, the mesh at x = −1.
    assert!(lo.z <= -3.0 + 1e-6 && hi.z >= 5.0 - 1e-3, "{lo} {hi}");
    assert!(lo.x <= -1.0 + 1e-6, "{lo}");
    let scene = f.rrd.scene_at("frame", 1.0, &view()).unwrap();
    let (lo2, hi2) = scene_bounds(&scene).unwrap();
    assert!((lo2.z - lo.z).abs() < 0.05 && (hi2.z - hi.z).abs() < 0.05);
    assert!(scene_bounds(&Scene::new()).is_none());
}

#[test]
fn bad_input_gives_errors_not_panics() {
    let f = fixture();
    let view = view();
    match f.rrd.scene_at("nope", 0.0, &view) {
        Err(RrdError::UnknownTimeline { name, known }) => {
            assert_eq!(name, "nope");
            assert!(
                known.contains(&"frame".to_owned()) && known.contains(&"time".to_owned()),
                "{known:?}"
            );
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        f.rrd.bounds("nope", 0.0),
        Err(RrdError::UnknownTimeline { .. })
    ));
    assert!(matches!(
        f.rrd.scene_at("frame", f64::NAN, &view),
        Err(RrdError::InvalidTime { .. })
    ));
    assert!(matches!(
        f.rrd.recording("other"),
        Err(RrdError::UnknownRecording { .. })
    ));
    let id = f.rrd.first().id().to_owned();
    assert_eq!(f.rrd.recording(&id).unwrap().id(), id);

    let dir = f.path.parent().unwrap();
    // Missing file.
    let missing = dir.join("missing.rrd");
    match RrdFile::open(&missing) {
        Err(e @ RrdError::Io { .. }) => assert!(e.to_string().contains("missing.rrd"), "{e}"),
        other => panic!("{other:?}"),
    }
    // Garbage.
    let garbage = dir.join("garbage.rrd");
    std::fs::write(&garbage, b"this is not a rerun file at all, just text\n".repeat(20)).unwrap();
    match RrdFile::open(&garbage) {
        Err(e @ RrdError::Decode { .. }) => assert!(e.to_string().contains("garbage.rrd"), "{e}"),
        other => panic!("{other:?}"),
    }
    // Truncated at several places: an error, or (cut between messages) fewer messages; never a panic.
    let bytes = std::fs::read(&f.path).unwrap();
    let mut errors = 0;
    for cut in [5, 20, bytes.len() / 3, bytes.len() / 2, bytes.len() - 7] {
        let path = dir.join(format!("cut{cut}.rrd"));
        std::fs::write(&path, &bytes[..cut]).unwrap();
        match RrdFile::open(&path) {
            Err(e @ RrdError::Decode { .. }) => {
                assert!(e.to_string().contains(&format!("cut{cut}.rrd")), "{e}");
                errors += 1;
            }
            Err(e) => panic!("{e}"),
            Ok(_) => {}
        }
    }
    assert!(errors >= 4, "only {errors} truncations were noticed");
    // A corrupted middle.
    let mut corrupt = bytes.clone();
    let mid = corrupt.len() / 2;
    for b in &mut corrupt[mid..mid + 64] {
        *b ^= 0x5a;
    }
    let _ = RrdFile::from_bytes("corrupt.rrd", &corrupt).map(|rrd| rrd.scene_at("frame", 1.0, &view));
    // Empty input.
    assert!(matches!(
        RrdFile::from_bytes("empty.rrd", &[]),
        Err(RrdError::Decode { .. })
    ));
}

#[test]
fn the_scene_renders_offscreen() {
    let f = fixture();
    // Needs a graphics adapter: Mesa's lavapipe, which scripts/setup.sh installs.
    let mut renderer = p2pt_viewer::offscreen::Offscreen::new(1).unwrap_or_else(|e| panic!("{e}"));
    let (w, h) = (320u32, 240u32);
    let view = view();
    let scene = f.rrd.scene_at("frame", 1.0, &view).unwrap();
    let image = renderer.render(&scene, &view, w, h).unwrap();
    // Kept for a look when the checks below fail.
    image.save(std::env::temp_dir().join("p2pt-rrd-frame1.png")).unwrap();
    // The red triangle's centroid at frame 1.
    let centroid = Point3::new(-1.0 / 3.0, 5.0 / 3.0, 1.0);
    let [u, v] = view.project(&centroid, w, h).unwrap();
    let px = image.get_pixel(u as u32, v as u32);
    assert!(px[0] > 100 && px[1] < 60 && px[2] < 60, "triangle pixel {px:?}");
    // At frame 0 the triangle is elsewhere: that pixel is not red any more.
    let scene0 = f.rrd.scene_at("frame", 0.0, &view).unwrap();
    let image0 = renderer.render(&scene0, &view, w, h).unwrap();
    let px0 = image0.get_pixel(u as u32, v as u32);
    assert!(!(px0[0] > 100 && px0[1] < 60 && px0[2] < 60), "frame 0 pixel {px0:?}");
}
