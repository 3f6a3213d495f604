//! What one frame of the 3D view shows, built on the CPU (by the app, `p2pt render`, the Rerun
//! reader) and handed to [`crate::render::SceneRenderer`]: lit meshes, translucent ghosts,
//! ribbons, point sprites and images on planes, plus the view to draw them from.

use nalgebra::{Isometry3, Matrix4, Point3, Vector3};

use crate::camera::OrbitCamera;
use crate::draw::{LineBatch, MeshBatch};
use crate::gpu::PointInstance;

/// Near and far clip planes of the 3D view (m).
pub const CLIP_RANGE: (f64, f64) = (0.02, 60.0);

/// Draw data of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Opaque lit meshes (robot links, tools, props, the table).
    pub meshes: MeshBatch,
    /// Translucent meshes drawn after everything else without writing depth ("ghost" arm
    /// configurations of an action chunk); their alpha is in the vertex colours.
    pub ghosts: MeshBatch,
    /// Ribbons: trajectories, horizons, axes, the grid, frustums.
    pub lines: LineBatch,
    /// Point sprites (point clouds from depth, markers).
    pub points: Vec<PointInstance>,
    /// Images on planes (camera pictures on their frustums).
    pub images: Vec<ImagePlane>,
    /// Clear colour (linear RGBA).
    pub background: [f32; 4],
}

impl Default for Scene {
    fn default() -> Self {
        Self {
            meshes: MeshBatch::new(),
            ghosts: MeshBatch::new(),
            lines: LineBatch::new(),
            points: Vec::new(),
            images: Vec::new(),
            background: [0.11, 0.12, 0.14, 1.0],
        }
    }
}

impl Scene {
    /// An empty scene on the default background.
    pub fn new() -> Self {
        Self::default()
    }

    /// Triangles in all batches (points count two each, images two each).
    pub fn triangles(&self) -> usize {
        self.meshes.triangles()
            + self.ghosts.triangles()
            + self.lines.triangles()
            + 2 * self.points.len()
            + 2 * self.images.len()
    }
}

/// An RGBA8 (sRGB) image drawn on a quad in the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct ImagePlane {
    /// The quad's corners in the world: top left, top right, bottom right, bottom left of the image.
    pub corners: [Point3<f64>; 4],
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// `width · height · 4` bytes, rows top to bottom.
    pub rgba: Vec<u8>,
    /// Opacity multiplying the image's alpha.
    pub opacity: f32,
}

impl ImagePlane {
    /// Whether the pixel buffer matches the size (the renderer skips a plane that does not).
    pub fn is_valid(&self) -> bool {
        self.width > 0 && self.height > 0 && self.rgba.len() == self.width as usize * self.height as usize * 4
    }
}

/// Where a frame is seen from: the matrices the shaders use plus the eye, for ribbons that face it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Right-handed view frame looking down −z, y up.
    pub view_from_world: Matrix4<f64>,
    /// wgpu clip space (depth 0–1).
    pub clip_from_view: Matrix4<f64>,
    /// The eye (world).
    pub eye: Point3<f64>,
}

impl View {
    /// The orbit camera's view of a `width × height` image.
    pub fn orbit(camera: &OrbitCamera, width: u32, height: u32) -> Self {
        let aspect = width.max(1) as f64 / height.max(1) as f64;
        Self {
            view_from_world: camera.view_from_world(),
            clip_from_view: camera.clip_from_view(aspect, CLIP_RANGE.0, CLIP_RANGE.1),
            eye: camera.eye(),
        }
    }

    /// A pinhole camera's view: `world_from_optical` (x right, y down, z forward) and its
    /// intrinsics for a `width × height` image, so that the render lines up with the camera's
    /// own picture pixel for pixel.
    pub fn pinhole(
        world_from_optical: &Isometry3<f64>,
        intrinsics: PinholeIntrinsics,
        width: u32,
        height: u32,
    ) -> Self {
        let (w, h) = (width.max(1) as f64, height.max(1) as f64);
        let PinholeIntrinsics { fx, fy, cx, cy } = intrinsics;
        let (near, far) = CLIP_RANGE;
        // View frame = optical frame turned half a turn about x (y up, looking down −z).
        let gl_from_optical = Matrix4::from_diagonal(&nalgebra::Vector4::new(1.0, -1.0, -1.0, 1.0));
        let view_from_world = gl_from_optical * world_from_optical.inverse().to_homogeneous();
        let mut m = Matrix4::zeros();
        m[(0, 0)] = 2.0 * fx / w;
        m[(0, 2)] = 1.0 - 2.0 * cx / w;
        m[(1, 1)] = 2.0 * fy / h;
        m[(1, 2)] = 2.0 * cy / h - 1.0;
        m[(2, 2)] = far / (near - far);
        m[(2, 3)] = near * far / (near - far);
        m[(3, 2)] = -1.0;
        Self {
            view_from_world,
            clip_from_view: m,
            eye: Point3::from(world_from_optical.translation.vector),
        }
    }

    /// Pixel coordinates (origin top left) of a world point in a `width × height` image, `None`
    /// nearer than the near plane (behind the eye, or so close it would land far outside).
    pub fn project(&self, p: &Point3<f64>, width: u32, height: u32) -> Option<[f64; 2]> {
        let clip = self.clip_from_view * self.view_from_world * p.to_homogeneous();
        if clip.w < CLIP_RANGE.0 {
            return None;
        }
        let (x, y) = (clip.x / clip.w, clip.y / clip.w);
        Some([(x + 1.0) / 2.0 * width as f64, (1.0 - y) / 2.0 * height as f64])
    }

    /// The direction from the eye towards `p` (for ribbons facing the view).
    pub fn direction_to(&self, p: &Point3<f64>) -> Vector3<f64> {
        (p - self.eye).try_normalize(1e-12).unwrap_or(-Vector3::z())
    }
}

/// Pinhole intrinsics (pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeIntrinsics {
    /// Focal length x.
    pub fx: f64,
    /// Focal length y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
}

impl PinholeIntrinsics {
    /// The image corners 1 m in front of the eye in `world_from_optical` (top left, top right,
    /// bottom right, bottom left), for [`LineBatch::frustum`] and image planes.
    pub fn corners_at_one_metre(
        &self,
        world_from_optical: &Isometry3<f64>,
        width: u32,
        height: u32,
    ) -> [Point3<f64>; 4] {
        let (w, h) = (width as f64, height as f64);
        [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
            .map(|(u, v)| world_from_optical * Point3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pinhole_view_projects_like_the_camera() {
        let intrinsics = PinholeIntrinsics {
            fx: 615.0,
            fy: 615.0,
            cx: 320.0,
            cy: 240.0,
        };
        // A camera 2 m up looking straight down (optical z = world −z), image x = world x.
        let world_from_optical = Isometry3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, 2.0),
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let view = View::pinhole(&world_from_optical, intrinsics, 640, 480);
        for p in [Point3::new(0.1, 0.2, 0.0), Point3::new(-0.3, 0.05, 0.5)] {
            let optical = world_from_optical.inverse() * p;
            let expected = [
                intrinsics.fx * optical.x / optical.z + intrinsics.cx,
                intrinsics.fy * optical.y / optical.z + intrinsics.cy,
            ];
            let got = view.project(&p, 640, 480).unwrap();
            assert!(
                (got[0] - expected[0]).abs() < 1e-6 && (got[1] - expected[1]).abs() < 1e-6,
                "{got:?} {expected:?}"
            );
        }
        // Behind the camera: nothing.
        assert!(view.project(&Point3::new(0.0, 0.0, 3.0), 640, 480).is_none());
        // The corners at 1 m project onto the image corners.
        let corners = intrinsics.corners_at_one_metre(&world_from_optical, 640, 480);
        let got = view.project(&corners[2], 640, 480).unwrap();
        assert!(
            (got[0] - 640.0).abs() < 1e-6 && (got[1] - 480.0).abs() < 1e-6,
            "{got:?}"
        );
    }

    #[test]
    fn the_orbit_view_agrees_with_the_camera() {
        let camera = OrbitCamera::default();
        let view = View::orbit(&camera, 800, 600);
        let p = Point3::new(-0.5, 0.2, 0.1);
        let a = view.project(&p, 800, 600).unwrap();
        let b = camera.project(&p, 800.0, 600.0).unwrap();
        assert!((a[0] - b[0]).abs() < 1e-3 && (a[1] - b[1]).abs() < 1e-3, "{a:?} {b:?}");
    }
}
