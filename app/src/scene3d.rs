//! Builds the 3D view's [`Scene`] of an episode at a time: the UR10e + gripper posed by its
//! joint state, the tool mesh at its pose, the tool's path so far (and faintly the whole of it),
//! the predicted horizon fading along its length, the action chunk's TCP path with a few
//! translucent "ghost" arm configurations, camera frustums with their pictures, a point cloud
//! from depth, the table, the task's props (simulated episodes, regenerated from their seed)
//! and the ground grid. Shared by the app, `p2pt render` and the screenshot test.

use std::collections::HashMap;
use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Vector3};
use p2pt_engine::episode::Intrinsics;
use p2pt_engine::pose::Pose;
use p2pt_engine::sim::task::TaskInstance;
use p2pt_engine::sim::world::material_colour;
use p2pt_engine::sim::{SimAssets, TaskKind, Thresholds};
use p2pt_engine::tool::Tool;
use p2pt_viewer::draw::{MeshBatch, ShadedMesh, corners_at_depth};
use p2pt_viewer::gpu::PointInstance;
use p2pt_viewer::scene::{ImagePlane, PinholeIntrinsics, Scene, View};

use crate::playback::Playback;

/// What the 3D view shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Layers {
    /// The robot.
    pub robot: bool,
    /// The tool mesh and axes.
    pub tool: bool,
    /// The tool's path (so far, and the whole of it faintly).
    pub trajectory: bool,
    /// The predicted horizon.
    pub predicted: bool,
    /// The action chunk: TCP path and ghost arms.
    pub chunk: bool,
    /// Camera frustums and pictures.
    pub cameras: bool,
    /// Point clouds from depth.
    pub points: bool,
    /// Table and props.
    pub props: bool,
    /// Ground grid.
    pub grid: bool,
}

impl Layers {
    /// Nothing shown.
    pub fn none() -> Self {
        Self {
            robot: false,
            tool: false,
            trajectory: false,
            predicted: false,
            chunk: false,
            cameras: false,
            points: false,
            props: false,
            grid: false,
        }
    }
}

impl Default for Layers {
    fn default() -> Self {
        Self {
            robot: true,
            tool: true,
            trajectory: true,
            predicted: true,
            chunk: true,
            cameras: true,
            points: false,
            props: true,
            grid: true,
        }
    }
}

/// Linear RGBA from 8-bit sRGB.
pub fn linear(rgb: [u8; 3], alpha: f32) -> [f32; 4] {
    let c = |v: u8| {
        let s = v as f32 / 255.0;
        if s <= 0.04045 {
            s / 12.92
        } else {
            ((s + 0.055) / 1.055).powf(2.4)
        }
    };
    [c(rgb[0]), c(rgb[1]), c(rgb[2]), alpha]
}

/// Colours of the overlays (8-bit sRGB), shared with the 2D camera overlays.
pub mod colours {
    /// The tool's executed path.
    pub const PATH: [u8; 3] = [255, 150, 40];
    /// The predicted horizon.
    pub const PREDICTED: [u8; 3] = [60, 200, 255];
    /// The action chunk's TCP path and ghosts.
    pub const CHUNK: [u8; 3] = [170, 120, 255];
    /// The TCP's executed path.
    pub const TCP: [u8; 3] = [235, 235, 235];
    /// Camera frustums.
    pub const FRUSTUM: [u8; 3] = [250, 220, 80];
}

/// Depth of the camera image planes in front of their eye (m).
const IMAGE_PLANE_DEPTH: f64 = 0.15;
/// Ghost configurations drawn per chunk.
const GHOSTS: usize = 3;

/// Builds scenes of one episode (caches its decoded pictures and static meshes).
pub struct SceneBuilder {
    assets: Arc<SimAssets>,
    tool: Option<Tool>,
    props: MeshBatch,
    decoded: HashMap<(String, usize), Arc<image::RgbaImage>>,
    decoded_bytes: usize,
    tcp: Option<usize>,
    /// The TCP's executed path, filled as playback reaches it (the joint track only grows):
    /// (joint sample index, world position) for every other sample.
    tcp_path: Vec<(usize, Point3<f64>)>,
    /// Joint samples [`Self::tcp_path`] has looked at.
    tcp_covered: usize,
    /// The robot's link meshes, shaded: (link index, mesh in the link frame, colour).
    links: Vec<(usize, ShadedMesh, [u8; 3])>,
    /// The tool's parts, shaded: (mesh in the part frame, tool_from_part, colour).
    tool_parts: Vec<(ShadedMesh, Pose, [u8; 3])>,
    /// Actions drawn as the chunk instead of the recorded chunk at the playhead (one step's
    /// joint targets then the gripper command each): a denoising iteration being stepped
    /// through in the live view.
    pub chunk_override: Option<Vec<Vec<f64>>>,
}

/// Most bytes of decoded pictures a builder keeps.
const PICTURE_CACHE_BYTES: usize = 256 << 20;

impl std::fmt::Debug for SceneBuilder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneBuilder")
            .field("tool", &self.tool.as_ref().map(|t| &t.name))
            .finish()
    }
}

fn isometry(p: &Pose) -> Isometry3<f64> {
    p.0
}

/// A recorded camera's intrinsics for the viewer, scaled by `[sx, sy]` for an image of another size.
pub fn pinhole(k: &Intrinsics, [sx, sy]: [f64; 2]) -> PinholeIntrinsics {
    PinholeIntrinsics {
        fx: k.fx * sx,
        fy: k.fy * sy,
        cx: k.cx * sx,
        cy: k.cy * sy,
    }
}

/// A camera picture on the quad `corners` (top left, top right, bottom right, bottom left).
fn picture_plane(corners: [Point3<f64>; 4], picture: &image::RgbaImage, opacity: f32) -> ImagePlane {
    ImagePlane {
        corners,
        width: picture.width(),
        height: picture.height(),
        rgba: picture.as_raw().clone(),
        opacity,
    }
}

/// A mesh with the shared crease-aware shading normals (the Rerun logger's), built once.
pub fn shade(mesh: &p2pt_engine::mesh::TriMesh) -> ShadedMesh {
    let mut out = ShadedMesh::default();
    for (f, normals) in mesh
        .corner_normals(p2pt_engine::mesh::CREASE_ANGLE_DEG)
        .into_iter()
        .enumerate()
    {
        if let (Some(corners), Some(normals)) = (mesh.triangle(f), normals) {
            out.corners.push(corners);
            out.normals.push(normals);
        }
    }
    out
}

fn place(batch: &mut MeshBatch, mesh: &ShadedMesh, pose: &Pose, rgba: [f32; 4]) {
    batch.shaded(mesh, &isometry(pose), rgba);
}

impl SceneBuilder {
    /// A builder for `playback`'s episode: its tool from the built-in library, and for
    /// simulated episodes of the six tasks the table and props regenerated from the seed.
    pub fn new(assets: Arc<SimAssets>, playback: &Playback) -> Self {
        let tool = assets.library.get(playback.meta.tool).cloned();
        let mut props = MeshBatch::new();
        let simulated = matches!(
            playback.meta.source,
            p2pt_engine::episode::Source::Robot | p2pt_engine::episode::Source::Rollout
        );
        if simulated {
            if let Ok(table) = p2pt_engine::mesh::primitives::box_mesh([2.4, 2.0, 0.04]) {
                place(
                    &mut props,
                    &shade(&table),
                    &Pose::from_translation(-0.4, 0.0, -0.02),
                    linear(p2pt_engine::sim::props::colours::TABLE, 1.0),
                );
            }
            let instance = playback
                .meta
                .task
                .parse::<TaskKind>()
                .ok()
                .zip(playback.meta.seed)
                .zip(tool.as_ref())
                .zip(Thresholds::shipped().ok())
                .and_then(|(((task, seed), tool), thresholds)| {
                    TaskInstance::generate(task, seed, tool, &thresholds).ok()
                });
            for prop in instance.iter().flat_map(|i| &i.props) {
                place(
                    &mut props,
                    &shade(&prop.mesh),
                    &prop.world_from_prop,
                    linear(prop.colour, 1.0),
                );
            }
        }
        let tcp = assets.model.links.iter().position(|l| l.name == "tcp");
        let links = assets
            .link_meshes()
            .iter()
            .map(|(link, mesh, colour)| (*link, shade(mesh), *colour))
            .collect();
        let tool_parts = tool
            .iter()
            .flat_map(|t| &t.parts)
            .map(|part| {
                (
                    shade(&part.mesh),
                    part.tool_from_part,
                    material_colour(&part.material.name),
                )
            })
            .collect();
        Self {
            assets,
            tool,
            props,
            decoded: HashMap::new(),
            decoded_bytes: 0,
            tcp,
            tcp_path: Vec::new(),
            tcp_covered: 0,
            links,
            tool_parts,
            chunk_override: None,
        }
    }

    /// The tool this builder draws (the episode's category in the built-in library).
    pub fn tool(&self) -> Option<&Tool> {
        self.tool.as_ref()
    }

    /// A camera's picture at `t`, decoded (cached).
    pub fn picture(&mut self, playback: &Playback, camera: &str, t: f64) -> Option<Arc<image::RgbaImage>> {
        let track = playback.cameras.get(camera)?;
        let index = track.images.index_at(t)?;
        let key = (camera.to_owned(), index);
        if let Some(image) = self.decoded.get(&key) {
            return Some(image.clone());
        }
        let (_, (_, bytes)) = track.images.0.get(index)?;
        let decoded = match image::load_from_memory(bytes) {
            Ok(image) => Arc::new(image.to_rgba8()),
            Err(e) => {
                tracing::warn!("{}: camera '{camera}' image at {t:.3} s: {e}", playback.path.display());
                return None;
            }
        };
        // Bounded by bytes (a few seconds of two 640×480 views): dropped whole when full.
        let bytes = decoded.as_raw().len();
        if self.decoded_bytes + bytes > PICTURE_CACHE_BYTES {
            self.decoded.clear();
            self.decoded_bytes = 0;
        }
        self.decoded_bytes += bytes;
        self.decoded.insert(key, decoded.clone());
        Some(decoded)
    }

    /// The robot's link poses (world) for a full configuration at `t`'s base placement.
    fn link_poses(&self, playback: &Playback, q: &[f64], t: f64) -> Option<Vec<Pose>> {
        let model = &self.assets.model;
        let finger = playback.gripper.at(t).map(|g| g.1).unwrap_or(0.0);
        let poses = model
            .forward_kinematics(&model.complete_configuration(q, finger))
            .ok()?;
        let world_from_root = playback.world_from(self.assets.root_link(), t).unwrap_or_default();
        Some(poses.0.iter().map(|p| world_from_root * *p).collect())
    }

    /// The TCP's world positions at every other one of the first `samples` joint samples. Forward
    /// kinematics runs once per sample over the builder's life, not once per frame.
    fn executed_tcp_path(&mut self, playback: &Playback, samples: usize) -> Vec<Point3<f64>> {
        let joints = &playback.joints.0;
        let Some(tcp) = self.tcp else {
            return Vec::new();
        };
        if self.tcp_covered > joints.len() {
            self.tcp_covered = 0;
            self.tcp_path.clear();
        }
        let samples = samples.min(joints.len());
        for i in (self.tcp_covered..samples).filter(|i| i % 2 == 0) {
            let (s, q) = &joints[i];
            if let Some(p) = self
                .link_poses(playback, q, *s)
                .and_then(|poses| poses.get(tcp).copied())
            {
                self.tcp_path.push((i, Point3::from(p.translation())));
            }
        }
        self.tcp_covered = self.tcp_covered.max(samples);
        let n = self.tcp_path.partition_point(|(i, _)| *i < samples);
        self.tcp_path[..n].iter().map(|(_, p)| *p).collect()
    }

    /// The scene at time `t` seen from `view`.
    pub fn scene(&mut self, playback: &Playback, t: f64, layers: &Layers, view: &View) -> Scene {
        let mut scene = Scene::new();
        let towards = |p: &Point3<f64>| view.direction_to(p);
        if layers.grid {
            scene.lines.grid(
                &Point3::new(-0.4, 0.0, 0.001),
                1.5,
                0.25,
                0.004,
                linear([90, 95, 105], 1.0),
            );
        }
        if layers.props {
            scene.meshes.vertices.extend_from_slice(&self.props.vertices);
        }
        // The robot at its joint state.
        let joints = playback.joints.at(t).cloned();
        if layers.robot
            && let Some(q) = &joints
            && let Some(poses) = self.link_poses(playback, q, t)
        {
            for (link, mesh, colour) in &self.links {
                if let Some(pose) = poses.get(*link) {
                    place(&mut scene.meshes, mesh, pose, linear(*colour, 1.0));
                }
            }
            // The TCP's executed path.
            if self.tcp.is_some() {
                let path = self.executed_tcp_path(playback, playback.joints.until(t).len());
                if let Some(last) = path.last() {
                    scene
                        .lines
                        .polyline(&path, 0.003, &towards(last), linear(colours::TCP, 0.6), false);
                }
            }
        }
        // The tool, its path and its predicted horizon.
        if let Some((world_from_tool, _)) = playback.world_from_tool(t) {
            if layers.tool && self.tool.is_some() {
                for (mesh, tool_from_part, colour) in &self.tool_parts {
                    place(
                        &mut scene.meshes,
                        mesh,
                        &(world_from_tool * *tool_from_part),
                        linear(*colour, 1.0),
                    );
                }
                let origin = Point3::from(world_from_tool.translation());
                let r = world_from_tool.rotation();
                let axes = [r * Vector3::x(), r * Vector3::y(), r * Vector3::z()];
                scene.lines.axes(&origin, axes, 0.08, &towards(&origin));
            }
            if layers.trajectory {
                let (whole, so_far) = playback.tool_path(t);
                if let Some(p) = whole.first() {
                    scene
                        .lines
                        .polyline(&whole, 0.003, &towards(p), linear(colours::PATH, 0.25), false);
                }
                let so_far = &whole[..so_far];
                if let Some(p) = so_far.last() {
                    scene
                        .lines
                        .polyline(so_far, 0.006, &towards(p), linear(colours::PATH, 1.0), false);
                }
            }
        }
        if layers.predicted
            && let Some(horizon) = playback.predicted_at(t)
        {
            let points: Vec<Point3<f64>> = horizon.iter().map(|p| Point3::from(p.translation())).collect();
            if let Some(p) = points.first() {
                scene
                    .lines
                    .polyline(&points, 0.006, &towards(p), linear(colours::PREDICTED, 1.0), true);
            }
            for pose in horizon.iter().step_by(4) {
                let origin = Point3::from(pose.translation());
                let r = pose.rotation();
                scene.lines.axes(
                    &origin,
                    [r * Vector3::x(), r * Vector3::y(), r * Vector3::z()],
                    0.025,
                    &towards(&origin),
                );
            }
        }
        if layers.chunk {
            self.chunk(playback, t, &mut scene, view);
        }
        if layers.cameras || layers.points {
            self.cameras(playback, t, layers, &mut scene, view);
        }
        scene
    }

    /// A recorded camera's view at `t` as a `width × height` image: its picture behind
    /// everything, with the overlays drawn over it from the camera's own pose and intrinsics —
    /// the tool mesh as a translucent silhouette at its pose, its axes, its path and the
    /// predicted horizon. `None` when the episode has no such camera or no pose/intrinsics for it.
    pub fn camera_view(
        &mut self,
        playback: &Playback,
        camera: &str,
        t: f64,
        layers: &Layers,
        size: Option<[u32; 2]>,
    ) -> Option<(Scene, View, [u32; 2])> {
        let k = playback.cameras.get(camera)?.intrinsics.at(t)?.clone();
        let world_from_optical = isometry(&playback.world_from_camera(camera, t)?);
        let [w, h] = size.unwrap_or([k.width, k.height]);
        let (sx, sy) = (w as f64 / k.width as f64, h as f64 / k.height as f64);
        let intrinsics = pinhole(&k, [sx, sy]);
        let view = View::pinhole(&world_from_optical, intrinsics, w, h);
        let overlay = Layers {
            robot: false,
            chunk: false,
            tool: false,
            cameras: false,
            points: false,
            props: false,
            grid: false,
            ..*layers
        };
        let mut scene = self.scene(playback, t, &overlay, &view);
        scene.background = [0.0, 0.0, 0.0, 1.0];
        if let Some(picture) = self.picture(playback, camera, t) {
            let depth = 0.9 * p2pt_viewer::scene::CLIP_RANGE.1;
            let eye = Point3::from(world_from_optical.translation.vector);
            let corners = intrinsics.corners_at_one_metre(&world_from_optical, w, h);
            scene
                .images
                .push(picture_plane(corners_at_depth(&eye, corners, depth), &picture, 1.0));
        }
        if layers.tool
            && let Some((world_from_tool, _)) = playback.world_from_tool(t)
            && self.tool.is_some()
        {
            for (mesh, tool_from_part, _) in &self.tool_parts {
                place(
                    &mut scene.ghosts,
                    mesh,
                    &(world_from_tool * *tool_from_part),
                    linear(colours::PATH, 0.45),
                );
            }
            let origin = Point3::from(world_from_tool.translation());
            let r = world_from_tool.rotation();
            scene.lines.axes(
                &origin,
                [r * Vector3::x(), r * Vector3::y(), r * Vector3::z()],
                0.06,
                &view.direction_to(&origin),
            );
        }
        Some((scene, view, [w, h]))
    }

    /// The action chunk at `t`: the TCP path of its joint targets and ghost arms along it.
    fn chunk(&self, playback: &Playback, t: f64, scene: &mut Scene, view: &View) {
        let Some(actions) = self
            .chunk_override
            .as_ref()
            .or_else(|| playback.chunks.at(t).map(|c| &c.actions))
        else {
            return;
        };
        let Some(tcp) = self.tcp else {
            return;
        };
        let configurations: Vec<Vec<Pose>> = actions
            .iter()
            .filter_map(|a| {
                let arm: [f64; 6] = a.get(..6)?.try_into().ok()?;
                let finger = self.assets.gripper.angle_for_width(a.get(6).copied().unwrap_or(0.1));
                self.link_poses(playback, &self.assets.full_configuration(&arm, finger), t)
            })
            .collect();
        let path: Vec<Point3<f64>> = configurations
            .iter()
            .filter_map(|poses| poses.get(tcp))
            .map(|p| Point3::from(p.translation()))
            .collect();
        if let Some(p) = path.first() {
            scene
                .lines
                .polyline(&path, 0.005, &view.direction_to(p), linear(colours::CHUNK, 1.0), true);
        }
        let n = configurations.len();
        for g in 1..=GHOSTS.min(n) {
            let Some(poses) = configurations.get((g * n / GHOSTS.min(n)).saturating_sub(1)) else {
                continue;
            };
            let alpha = 0.22 - 0.05 * g as f32;
            for (link, mesh, _) in &self.links {
                if let Some(pose) = poses.get(*link) {
                    place(&mut scene.ghosts, mesh, pose, linear(colours::CHUNK, alpha));
                }
            }
        }
    }

    /// Camera frustums with their pictures, and point clouds from depth.
    fn cameras(&mut self, playback: &Playback, t: f64, layers: &Layers, scene: &mut Scene, view: &View) {
        let names: Vec<String> = playback.cameras.keys().cloned().collect();
        for name in names {
            let Some(world_from_camera) = playback.world_from_camera(&name, t) else {
                continue;
            };
            let Some(k) = playback.cameras.get(&name).and_then(|c| c.intrinsics.at(t)).cloned() else {
                continue;
            };
            let intrinsics = pinhole(&k, [1.0, 1.0]);
            let world_from_optical = isometry(&world_from_camera);
            let corners = intrinsics.corners_at_one_metre(&world_from_optical, k.width, k.height);
            let eye = Point3::from(world_from_optical.translation.vector);
            if layers.cameras {
                scene.lines.frustum(
                    &eye,
                    corners,
                    IMAGE_PLANE_DEPTH,
                    0.003,
                    &view.direction_to(&eye),
                    linear(colours::FRUSTUM, 1.0),
                );
                if let Some(picture) = self.picture(playback, &name, t) {
                    scene.images.push(picture_plane(
                        corners_at_depth(&eye, corners, IMAGE_PLANE_DEPTH),
                        &picture,
                        0.9,
                    ));
                }
            }
            if layers.points
                && let Some(depth) = playback.cameras.get(&name).and_then(|c| c.depth.at(t)).cloned()
            {
                let picture = self.picture(playback, &name, t);
                let step = ((depth.width * depth.height) as f64 / 40_000.0).sqrt().ceil().max(1.0) as u32;
                let (sx, sy) = (
                    k.width as f64 / depth.width as f64,
                    k.height as f64 / depth.height as f64,
                );
                for v in (0..depth.height).step_by(step as usize) {
                    for u in (0..depth.width).step_by(step as usize) {
                        let mm = depth
                            .millimetres
                            .get((v * depth.width + u) as usize)
                            .copied()
                            .unwrap_or(0);
                        if mm == 0 {
                            continue;
                        }
                        let z = mm as f64 / 1000.0;
                        let (pu, pv) = ((u as f64 + 0.5) * sx, (v as f64 + 0.5) * sy);
                        let p = world_from_optical * Point3::new((pu - k.cx) / k.fx * z, (pv - k.cy) / k.fy * z, z);
                        let rgb = picture
                            .as_ref()
                            .and_then(|img| img.get_pixel_checked(pu as u32, pv as u32))
                            .map(|px| [px[0], px[1], px[2]])
                            .unwrap_or([200, 200, 200]);
                        scene.points.push(PointInstance {
                            position: [p.x as f32, p.y as f32, p.z as f32],
                            size: (0.004 * z * step as f64) as f32,
                            colour: linear(rgb, 1.0),
                        });
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use p2pt_engine::episode::{EpisodeMeta, Record, Source};

    fn playback() -> Playback {
        let mut meta = EpisodeMeta::new(
            "hammer",
            p2pt_engine::tool::ToolCategory::Hammer,
            "strike",
            Source::Robot,
            30.0,
        );
        meta.seed = Some(3);
        let mut p = Playback::live("test", meta);
        let home = p2pt_engine::sim::expert::HOME;
        let mut q = home.to_vec();
        q.push(0.0);
        p.add(Record::JointState {
            t: 0.0,
            positions: q.clone(),
            velocities: vec![0.0; 7],
        });
        p.add(Record::ToolPose {
            t: 0.0,
            frame: "world".into(),
            frame_from_tool: Pose::from_translation(-0.6, 0.0, 0.05),
            ground_truth: true,
        });
        let actions: Vec<Vec<f64>> = (0..64)
            .map(|k| {
                let mut a = home.to_vec();
                a[0] += 0.3 * k as f64 / 63.0;
                a.push(0.1);
                a
            })
            .collect();
        p.add(Record::ActionChunk {
            t: 0.0,
            dt: 1.0 / 30.0,
            actions,
        });
        p
    }

    #[test]
    fn the_scene_has_what_the_layers_ask_for() {
        let assets = SimAssets::load().unwrap();
        let p = playback();
        let mut builder = SceneBuilder::new(assets, &p);
        let view = View::orbit(&p2pt_viewer::camera::OrbitCamera::default(), 640, 480);
        let all = builder.scene(&p, 0.0, &Layers::default(), &view);
        let none = Layers::none();
        let empty = builder.scene(&p, 0.0, &none, &view);
        assert_eq!(empty.triangles(), 0);
        // Robot alone: the links' meshes, placed by FK (the TCP far from the base).
        let robot = builder.scene(&p, 0.0, &Layers { robot: true, ..none }, &view);
        assert!(robot.meshes.triangles() > 1000, "{}", robot.meshes.triangles());
        let tool = builder.scene(&p, 0.0, &Layers { tool: true, ..none }, &view);
        let tool_triangles = builder
            .tool()
            .unwrap()
            .parts
            .iter()
            .map(|p| p.mesh.triangles.len())
            .sum::<usize>();
        assert_eq!(tool.meshes.triangles(), tool_triangles);
        // The tool sits where its pose says: the same bounds as its mesh placed at the pose.
        let placed = builder
            .tool()
            .unwrap()
            .mesh_at(&Pose::from_translation(-0.6, 0.0, 0.05));
        for axis in 0..3 {
            let lo = placed.vertices.iter().map(|v| v[axis]).fold(f64::INFINITY, f64::min);
            let hi = placed
                .vertices
                .iter()
                .map(|v| v[axis])
                .fold(f64::NEG_INFINITY, f64::max);
            let got_lo = tool
                .meshes
                .vertices
                .iter()
                .map(|v| v.position[axis] as f64)
                .fold(f64::INFINITY, f64::min);
            let got_hi = tool
                .meshes
                .vertices
                .iter()
                .map(|v| v.position[axis] as f64)
                .fold(f64::NEG_INFINITY, f64::max);
            assert!(
                (lo - got_lo).abs() < 1e-4 && (hi - got_hi).abs() < 1e-4,
                "axis {axis}: {lo} {hi} vs {got_lo} {got_hi}"
            );
        }
        // The chunk: three translucent ghost arms and a fading TCP path.
        let chunk = builder.scene(&p, 0.0, &Layers { chunk: true, ..none }, &view);
        assert_eq!(chunk.ghosts.triangles(), 3 * robot.meshes.triangles());
        assert!(chunk.ghosts.vertices.iter().all(|v| v.colour[3] < 0.3));
        assert!(chunk.lines.triangles() > 0);
        // A denoising iteration stepped to replaces the recorded chunk: other ghosts.
        let mut other = p.chunks.at(0.0).unwrap().actions.clone();
        for a in &mut other {
            a[0] += 0.5;
        }
        builder.chunk_override = Some(other);
        let stepped = builder.scene(&p, 0.0, &Layers { chunk: true, ..none }, &view);
        assert_eq!(stepped.ghosts.triangles(), chunk.ghosts.triangles());
        let moved = stepped
            .ghosts
            .vertices
            .iter()
            .zip(&chunk.ghosts.vertices)
            .filter(|(a, b)| (a.position[0] - b.position[0]).abs() > 1e-3)
            .count();
        assert!(moved > stepped.ghosts.vertices.len() / 2, "{moved}");
        builder.chunk_override = None;
        // Props: the table and the hammer task's nail block, regenerated from the seed.
        let props = builder.scene(&p, 0.0, &Layers { props: true, ..none }, &view);
        assert!(props.meshes.triangles() > 12, "{}", props.meshes.triangles());
        assert!(all.triangles() > robot.triangles() + tool.triangles());
    }

    #[test]
    fn the_executed_tcp_path_is_cached_and_follows_the_playhead() {
        let assets = SimAssets::load().unwrap();
        let mut p = playback();
        let home = p2pt_engine::sim::expert::HOME;
        for k in 1..40 {
            let mut q = home.to_vec();
            q[0] += 0.01 * k as f64;
            q.push(0.0);
            p.add(Record::JointState {
                t: k as f64 / 30.0,
                positions: q,
                velocities: vec![0.0; 7],
            });
        }
        let mut builder = SceneBuilder::new(assets, &p);
        let tcp = builder.tcp.unwrap();
        let direct = |builder: &SceneBuilder, t: f64| -> Vec<Point3<f64>> {
            p.joints
                .until(t)
                .iter()
                .step_by(2)
                .filter_map(|(s, q)| builder.link_poses(&p, q, *s)?.get(tcp).copied())
                .map(|pose| Point3::from(pose.translation()))
                .collect()
        };
        // Forward, back (scrubbing) and forward again: always what full FK gives.
        for t in [0.5, 1.2, 0.2, 0.0, 1.3, 1.3] {
            let samples = p.joints.until(t).len();
            let cached = builder.executed_tcp_path(&p, samples);
            assert_eq!(cached, direct(&builder, t), "t = {t}");
        }
        assert_eq!(builder.tcp_path.len(), 20);
        // The path moves: the base joint turns by 0.01 rad per sample.
        let path = builder.executed_tcp_path(&p, 40);
        assert!((path[0] - path[19]).norm() > 0.1);
    }
}
