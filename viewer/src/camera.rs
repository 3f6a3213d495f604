//! The 3D view's camera: orbit about a target, pan, zoom, with defaults framing the UR10e work
//! cell, its matrices for wgpu, and picking rays from pixels.

use nalgebra::{Matrix4, Point3, Vector3};

/// An orbit camera: `distance` from `target`, at `yaw` about world +z and `pitch` above the
/// horizontal (rad). World z is up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    /// The point orbited and looked at (world, m).
    pub target: Point3<f64>,
    /// Distance from the target (m).
    pub distance: f64,
    /// Heading of the eye about +z, from +x (rad).
    pub yaw: f64,
    /// Elevation of the eye above the target's horizontal plane (rad).
    pub pitch: f64,
    /// Vertical field of view (rad).
    pub fov_y: f64,
}

/// Closest and farthest zoom (m).
pub const DISTANCE_RANGE: (f64, f64) = (0.05, 50.0);
/// Pitch is kept off the poles (rad).
const PITCH_LIMIT: f64 = 1.55;

impl Default for OrbitCamera {
    /// The work cell seen from the front left, above the table: the robot at the origin and
    /// the task area at −x in view.
    fn default() -> Self {
        Self {
            target: Point3::new(-0.4, 0.0, 0.25),
            distance: 2.4,
            yaw: (-150f64).to_radians(),
            pitch: 30f64.to_radians(),
            fov_y: 45f64.to_radians(),
        }
    }
}

/// A ray in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Start (the eye).
    pub origin: Point3<f64>,
    /// Unit direction.
    pub direction: Vector3<f64>,
}

impl OrbitCamera {
    /// The eye position.
    pub fn eye(&self) -> Point3<f64> {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        self.target + Vector3::new(cp * cy, cp * sy, sp) * self.distance
    }

    /// Orbits by `d_yaw`, `d_pitch` (rad); pitch stays off the poles.
    pub fn orbit(&mut self, d_yaw: f64, d_pitch: f64) {
        self.yaw = (self.yaw + d_yaw).rem_euclid(std::f64::consts::TAU);
        self.pitch = (self.pitch + d_pitch).clamp(-PITCH_LIMIT, PITCH_LIMIT);
    }

    /// Zooms by `factor` (< 1 closer), within [`DISTANCE_RANGE`].
    pub fn zoom(&mut self, factor: f64) {
        if factor.is_finite() && factor > 0.0 {
            self.distance = (self.distance * factor).clamp(DISTANCE_RANGE.0, DISTANCE_RANGE.1);
        }
    }

    /// Pans the target by a fraction of the view (`dx` right, `dy` up, in view heights).
    pub fn pan(&mut self, dx: f64, dy: f64) {
        let (right, up) = self.right_up();
        let scale = 2.0 * self.distance * (self.fov_y / 2.0).tan();
        self.target += (right * dx + up * dy) * scale;
    }

    fn right_up(&self) -> (Vector3<f64>, Vector3<f64>) {
        let forward = (self.target - self.eye()).normalize();
        let right = forward
            .cross(&Vector3::z())
            .try_normalize(1e-12)
            .unwrap_or(Vector3::x());
        (right, right.cross(&forward))
    }

    /// `view_from_world` (right-handed, looking down −z).
    pub fn view_from_world(&self) -> Matrix4<f64> {
        Matrix4::look_at_rh(&self.eye(), &self.target, &Vector3::z())
    }

    /// `clip_from_view` for wgpu (depth 0 at `near`, 1 at `far`).
    pub fn clip_from_view(&self, aspect: f64, near: f64, far: f64) -> Matrix4<f64> {
        let f = 1.0 / (self.fov_y / 2.0).tan();
        let mut m = Matrix4::zeros();
        m[(0, 0)] = f / aspect.max(1e-9);
        m[(1, 1)] = f;
        m[(2, 2)] = far / (near - far);
        m[(2, 3)] = near * far / (near - far);
        m[(3, 2)] = -1.0;
        m
    }

    /// The ray through pixel (`u`, `v`) of a `width × height` view (origin top left).
    pub fn ray(&self, u: f64, v: f64, width: f64, height: f64) -> Ray {
        let forward = (self.target - self.eye()).normalize();
        let (right, up) = self.right_up();
        let half = (self.fov_y / 2.0).tan();
        let aspect = width / height.max(1e-9);
        let x = (2.0 * u / width.max(1e-9) - 1.0) * half * aspect;
        let y = (1.0 - 2.0 * v / height.max(1e-9)) * half;
        Ray {
            origin: self.eye(),
            direction: (forward + right * x + up * y).normalize(),
        }
    }

    /// Pixel coordinates of a world point in a `width × height` view, `None` behind the eye.
    pub fn project(&self, p: &Point3<f64>, width: f64, height: f64) -> Option<[f64; 2]> {
        let clip =
            self.clip_from_view(width / height.max(1e-9), 0.01, 100.0) * self.view_from_world() * p.to_homogeneous();
        if clip.w <= 1e-12 {
            return None;
        }
        let (x, y) = (clip.x / clip.w, clip.y / clip.w);
        Some([(x + 1.0) / 2.0 * width, (1.0 - y) / 2.0 * height])
    }
}

/// The index of the point nearest to `ray` within `radius` (m) of it, if any: what a click
/// picks among pose origins.
pub fn pick(ray: &Ray, points: &[Point3<f64>], radius: f64) -> Option<usize> {
    points
        .iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let along = (p - ray.origin).dot(&ray.direction);
            if along <= 0.0 {
                return None;
            }
            let off = ((p - ray.origin) - ray.direction * along).norm();
            (off <= radius).then_some((i, along))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_target_projects_to_the_centre_and_the_centre_ray_hits_it() {
        let camera = OrbitCamera::default();
        let [u, v] = camera.project(&camera.target, 1280.0, 720.0).unwrap();
        assert!((u - 640.0).abs() < 1e-6 && (v - 360.0).abs() < 1e-6, "{u} {v}");
        let ray = camera.ray(640.0, 360.0, 1280.0, 720.0);
        let to_target = (camera.target - ray.origin).normalize();
        assert!((ray.direction - to_target).norm() < 1e-9);
        // A pixel's ray passes through the points that project to it.
        let p = Point3::new(-0.7, 0.2, 0.05);
        let [u, v] = camera.project(&p, 1280.0, 720.0).unwrap();
        let ray = camera.ray(u, v, 1280.0, 720.0);
        let off = ((p - ray.origin) - ray.direction * (p - ray.origin).dot(&ray.direction)).norm();
        assert!(off < 1e-9, "{off}");
    }

    #[test]
    fn orbit_keeps_distance_zoom_clamps_pan_moves_the_target() {
        let mut camera = OrbitCamera::default();
        camera.orbit(0.7, 2.0);
        assert!(((camera.eye() - camera.target).norm() - camera.distance).abs() < 1e-12);
        assert!(camera.pitch <= PITCH_LIMIT);
        camera.zoom(1e-9);
        assert_eq!(camera.distance, DISTANCE_RANGE.0);
        camera.zoom(f64::NAN);
        assert_eq!(camera.distance, DISTANCE_RANGE.0);
        let before = camera.target;
        camera.pan(0.5, 0.0);
        assert!((camera.target - before).norm() > 0.0);
        assert!((camera.target - before).z.abs() < 1e-12, "panning right stays level");
    }

    #[test]
    fn pick_takes_the_nearest_point_on_the_ray() {
        let camera = OrbitCamera::default();
        let near = camera.target + (camera.eye() - camera.target) * 0.5;
        let points = [Point3::new(5.0, 5.0, 5.0), camera.target, near];
        let ray = camera.ray(640.0, 360.0, 1280.0, 720.0);
        assert_eq!(pick(&ray, &points, 0.01), Some(2));
        assert_eq!(pick(&ray, &points[..2], 0.01), Some(1));
        assert_eq!(pick(&ray, &points[..1], 0.01), None);
    }
}
