//! CPU-built draw data for the line renderer: trajectories as screen-independent ribbons, pose
//! axes, and predicted horizons fading along their length.

use nalgebra::{Point3, Vector3};

use crate::gpu::{LineVertex, MeshVertex};

/// Triangles (three vertices each) for the line renderer.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LineBatch {
    /// The vertices, three per triangle.
    pub vertices: Vec<LineVertex>,
}

fn f32x3(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

impl LineBatch {
    /// An empty batch.
    pub fn new() -> Self {
        Self::default()
    }

    /// A polyline through `points` as a ribbon `width` wide (m), facing `view_dir` (from the eye
    /// into the scene), coloured `rgba`; with `fade`, alpha falls linearly to 15% at the end
    /// (a predicted horizon). Segments shorter than 1 µm are skipped.
    pub fn polyline(
        &mut self,
        points: &[Point3<f64>],
        width: f64,
        view_dir: &Vector3<f64>,
        rgba: [f32; 4],
        fade: bool,
    ) {
        let n = points.len();
        if n < 2 {
            return;
        }
        let alpha = |i: usize| {
            if fade {
                rgba[3] * (1.0 - 0.85 * i as f32 / (n - 1) as f32)
            } else {
                rgba[3]
            }
        };
        for (i, pair) in points.windows(2).enumerate() {
            let (a, b) = (pair[0], pair[1]);
            let along = b - a;
            if along.norm() < 1e-6 {
                continue;
            }
            let side = along
                .cross(view_dir)
                .try_normalize(1e-12)
                .unwrap_or_else(|| along.cross(&Vector3::z()).try_normalize(1e-12).unwrap_or(Vector3::x()))
                * (width / 2.0);
            let colour = |k: usize| [rgba[0], rgba[1], rgba[2], alpha(k)];
            let v = |p: Point3<f64>, k: usize| LineVertex {
                position: f32x3(&p),
                colour: colour(k),
            };
            let (a0, a1, b0, b1) = (a - side, a + side, b - side, b + side);
            self.vertices
                .extend([v(a0, i), v(a1, i), v(b1, i + 1), v(a0, i), v(b1, i + 1), v(b0, i + 1)]);
        }
    }

    /// Red, green and blue axes `length` long at a pose given by its origin and axes.
    pub fn axes(&mut self, origin: &Point3<f64>, axes: [Vector3<f64>; 3], length: f64, view_dir: &Vector3<f64>) {
        let colours = [[0.9, 0.15, 0.15, 1.0], [0.15, 0.8, 0.2, 1.0], [0.2, 0.35, 0.95, 1.0]];
        for (axis, colour) in axes.iter().zip(colours) {
            self.polyline(
                &[*origin, origin + axis * length],
                length * 0.06,
                view_dir,
                colour,
                false,
            );
        }
    }

    /// Number of triangles.
    pub fn triangles(&self) -> usize {
        self.vertices.len() / 3
    }
}

/// Triangles of lit meshes for the mesh renderer, three vertices each (flat shading: every
/// corner carries its face's normal).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MeshBatch {
    /// The vertices, three per triangle.
    pub vertices: Vec<MeshVertex>,
}

impl MeshBatch {
    /// An empty batch.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a mesh (`positions` in its own frame, counter-clockwise `triangles` seen from
    /// outside) placed by `world_from_mesh`, coloured `rgba`. Triangles with an index out of
    /// range or no area are skipped; returns how many were added.
    pub fn mesh(
        &mut self,
        positions: &[Point3<f64>],
        triangles: &[[u32; 3]],
        world_from_mesh: &nalgebra::Isometry3<f64>,
        rgba: [f32; 4],
    ) -> usize {
        let mut added = 0;
        for t in triangles {
            let corner = |i: u32| positions.get(i as usize).map(|p| world_from_mesh * p);
            let (Some(a), Some(b), Some(c)) = (corner(t[0]), corner(t[1]), corner(t[2])) else {
                continue;
            };
            let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-18) else {
                continue;
            };
            let normal = [n.x as f32, n.y as f32, n.z as f32];
            for p in [a, b, c] {
                self.vertices.push(MeshVertex {
                    position: f32x3(&p),
                    normal,
                    colour: rgba,
                });
            }
            added += 1;
        }
        added
    }

    /// Number of triangles.
    pub fn triangles(&self) -> usize {
        self.vertices.len() / 3
    }
}

/// A mesh ready for [`MeshBatch::shaded`]: three corners per triangle with their shading
/// normals, in the mesh's own frame (built once, placed every frame).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ShadedMesh {
    /// Triangle corners.
    pub corners: Vec<[Point3<f64>; 3]>,
    /// Unit shading normal of each corner.
    pub normals: Vec<[Vector3<f64>; 3]>,
}

impl MeshBatch {
    /// Adds a [`ShadedMesh`] placed by `world_from_mesh`, coloured `rgba` (its normals rotated
    /// with it); returns how many triangles were added.
    pub fn shaded(&mut self, mesh: &ShadedMesh, world_from_mesh: &nalgebra::Isometry3<f64>, rgba: [f32; 4]) -> usize {
        let r = world_from_mesh.rotation;
        for (corners, normals) in mesh.corners.iter().zip(&mesh.normals) {
            for (p, n) in corners.iter().zip(normals) {
                let n = r * n;
                self.vertices.push(MeshVertex {
                    position: f32x3(&(world_from_mesh * p)),
                    normal: [n.x as f32, n.y as f32, n.z as f32],
                    colour: rgba,
                });
            }
        }
        mesh.corners.len().min(mesh.normals.len())
    }
}

impl LineBatch {
    /// A square ground grid on z = `height`, `half_extent` (m) either side of `centre`, lines
    /// every `spacing` (m), `width` wide.
    pub fn grid(&mut self, centre: &Point3<f64>, half_extent: f64, spacing: f64, width: f64, rgba: [f32; 4]) {
        if !(spacing > 0.0 && half_extent > 0.0) {
            return;
        }
        let n = (half_extent / spacing).floor() as i64;
        let up = -Vector3::z();
        for k in -n..=n {
            let o = k as f64 * spacing;
            let x0 = Point3::new(centre.x + o, centre.y - half_extent, centre.z);
            let x1 = Point3::new(centre.x + o, centre.y + half_extent, centre.z);
            let y0 = Point3::new(centre.x - half_extent, centre.y + o, centre.z);
            let y1 = Point3::new(centre.x + half_extent, centre.y + o, centre.z);
            self.polyline(&[x0, x1], width, &up, rgba, false);
            self.polyline(&[y0, y1], width, &up, rgba, false);
        }
    }

    /// A camera frustum: the optical centre joined to the four image corners at `depth` (m),
    /// and the image rectangle. `corners_at_one_metre` are the image corners' points 1 m in
    /// front of the eye (top left, top right, bottom right, bottom left), e.g. from the intrinsics.
    pub fn frustum(
        &mut self,
        eye: &Point3<f64>,
        corners_at_one_metre: [Point3<f64>; 4],
        depth: f64,
        width: f64,
        view_dir: &Vector3<f64>,
        rgba: [f32; 4],
    ) {
        let corners = corners_at_depth(eye, corners_at_one_metre, depth);
        for c in &corners {
            self.polyline(&[*eye, *c], width, view_dir, rgba, false);
        }
        let ring = [corners[0], corners[1], corners[2], corners[3], corners[0]];
        self.polyline(&ring, width, view_dir, rgba, false);
    }
}

/// The image corners `depth` metres in front of `eye`, from their points 1 m in front (e.g.
/// [`crate::scene::PinholeIntrinsics::corners_at_one_metre`]): a frustum's far rectangle, an image
/// plane's quad.
pub fn corners_at_depth(eye: &Point3<f64>, corners_at_one_metre: [Point3<f64>; 4], depth: f64) -> [Point3<f64>; 4] {
    corners_at_one_metre.map(|c| eye + (c - eye) * depth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_polyline_is_two_triangles_per_segment_of_the_given_width() {
        let mut batch = LineBatch::new();
        let points = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
        ];
        batch.polyline(&points, 0.02, &-Vector3::z(), [1.0, 0.5, 0.0, 1.0], false);
        assert_eq!(batch.triangles(), 4);
        // The first segment's corners are 1 cm either side of the x axis.
        let ys: Vec<f32> = batch.vertices[..6].iter().map(|v| v.position[1]).collect();
        assert!(ys.iter().all(|y| (y.abs() - 0.01).abs() < 1e-6), "{ys:?}");
        // Degenerate input draws nothing.
        let mut empty = LineBatch::new();
        empty.polyline(&points[..1], 0.02, &-Vector3::z(), [1.0; 4], false);
        empty.polyline(&[points[0], points[0]], 0.02, &-Vector3::z(), [1.0; 4], false);
        assert_eq!(empty.triangles(), 0);
    }

    #[test]
    fn a_faded_horizon_loses_alpha_along_its_length() {
        let mut batch = LineBatch::new();
        let points: Vec<Point3<f64>> = (0..5).map(|k| Point3::new(k as f64 * 0.1, 0.0, 0.0)).collect();
        batch.polyline(&points, 0.01, &-Vector3::z(), [0.0, 0.6, 1.0, 1.0], true);
        let first = batch.vertices.first().unwrap().colour[3];
        let last = batch.vertices.last().unwrap().colour[3];
        assert_eq!(first, 1.0);
        assert!((last - 0.15).abs() < 1e-6, "{last}");
        let mut axes = LineBatch::new();
        axes.axes(
            &Point3::origin(),
            [Vector3::x(), Vector3::y(), Vector3::z()],
            0.1,
            &Vector3::new(1.0, 1.0, -1.0),
        );
        assert_eq!(axes.triangles(), 6);
    }

    #[test]
    fn meshes_are_placed_with_face_normals_and_bad_triangles_are_skipped() {
        let positions = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ];
        let triangles = [[0, 1, 2], [0, 1, 7], [0, 0, 1]];
        let pose = nalgebra::Isometry3::translation(0.0, 0.0, 2.0);
        let mut batch = MeshBatch::new();
        assert_eq!(batch.mesh(&positions, &triangles, &pose, [1.0; 4]), 1);
        assert_eq!(batch.triangles(), 1);
        assert!(
            batch
                .vertices
                .iter()
                .all(|v| v.position[2] == 2.0 && v.normal == [0.0, 0.0, 1.0])
        );
    }

    #[test]
    fn shaded_meshes_carry_their_normals_rotated_with_the_pose() {
        let mesh = ShadedMesh {
            corners: vec![[Point3::origin(), Point3::new(1.0, 0.0, 0.0), Point3::new(0.0, 1.0, 0.0)]],
            normals: vec![[Vector3::z(), Vector3::new(0.6, 0.0, 0.8), Vector3::z()]],
        };
        // A quarter turn about x: +z normals become −y, points move with the translation.
        let pose = nalgebra::Isometry3::new(Vector3::new(0.0, 0.0, 1.0), Vector3::x() * std::f64::consts::FRAC_PI_2);
        let mut batch = MeshBatch::new();
        assert_eq!(batch.shaded(&mesh, &pose, [1.0; 4]), 1);
        let n = batch.vertices[0].normal;
        assert!(
            n[0].abs() < 1e-6 && (n[1] + 1.0).abs() < 1e-6 && n[2].abs() < 1e-6,
            "{n:?}"
        );
        let n = batch.vertices[1].normal;
        assert!((n[0] - 0.6).abs() < 1e-6 && (n[1] + 0.8).abs() < 1e-6, "{n:?}");
        assert_eq!(batch.vertices[1].position, [1.0, 0.0, 1.0]);
    }

    #[test]
    fn grid_and_frustum_have_the_expected_lines() {
        let mut grid = LineBatch::new();
        grid.grid(&Point3::origin(), 1.0, 0.5, 0.005, [0.5; 4]);
        // 5 lines each way, 2 triangles each.
        assert_eq!(grid.triangles(), 20);
        let mut none = LineBatch::new();
        none.grid(&Point3::origin(), 1.0, 0.0, 0.005, [0.5; 4]);
        assert_eq!(none.triangles(), 0);
        let eye = Point3::new(0.0, 0.0, 1.0);
        let corners = [
            Point3::new(-0.5, 0.4, 0.0),
            Point3::new(0.5, 0.4, 0.0),
            Point3::new(0.5, -0.4, 0.0),
            Point3::new(-0.5, -0.4, 0.0),
        ];
        let mut frustum = LineBatch::new();
        frustum.frustum(&eye, corners, 0.5, 0.004, &Vector3::new(1.0, 0.0, -1.0), [1.0; 4]);
        assert_eq!(frustum.triangles(), 2 * (4 + 4));
        // The image rectangle sits halfway to the 1 m corners.
        let lowest = frustum
            .vertices
            .iter()
            .map(|v| v.position[2])
            .fold(f32::INFINITY, f32::min);
        assert!((lowest - 0.5).abs() < 0.01, "{lowest}");
    }
}
