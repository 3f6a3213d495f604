//! The renderer: per-frame vertex transform, culling, clipping and the z-buffered raster loop.

use nalgebra::{Point3, Vector3};

use super::raster::{CLIP_PLANES, MAX_CLIPPED, Plane, ScreenVertex, clip_triangle, rasterize, signed_area2};
use super::{Camera, Frame, Light, RenderError, Scene};

const CLIP_BITS: u8 = (1 << CLIP_PLANES) - 1;
const FAR_BIT: u8 = 1 << CLIP_PLANES;

/// A mesh vertex in the camera frame, its outcode (bit k: outside plane k) and, when it is
/// inside every clipping plane, its snapped screen position.
#[derive(Debug, Clone, Copy, Default)]
struct CamVertex {
    p: [f32; 3],
    screen: ScreenVertex,
    code: u8,
}

/// The pinhole projection in `f64`.
#[derive(Debug, Clone, Copy)]
struct Projection {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
}

impl Projection {
    #[inline(always)]
    fn screen(&self, p: &[f32; 3]) -> ScreenVertex {
        let inv_z = 1.0 / f64::from(p[2]);
        ScreenVertex::new(
            self.fx * f64::from(p[0]) * inv_z + self.cx,
            self.fy * f64::from(p[1]) * inv_z + self.cy,
            inv_z,
        )
    }
}

/// The buffers one render writes, with the current object's id and the culling flag.
struct Target<'a> {
    width: usize,
    height: usize,
    depth: &'a mut [f32],
    mask: &'a mut [u16],
    rgb: &'a mut [[u8; 3]],
    cull_back_faces: bool,
}

/// Flat-shading inputs of one object: the light in the object frame and the base colour.
#[derive(Debug, Clone, Copy)]
struct Shade {
    light_in_object: [f32; 3],
    colour: [f32; 3],
    ambient: f32,
    diffuse: f32,
}

impl Shade {
    #[inline(always)]
    fn colour(&self, normal: &[f32; 3], front: bool) -> [u8; 3] {
        let l = &self.light_in_object;
        let mut n_dot_l = normal[0] * l[0] + normal[1] * l[1] + normal[2] * l[2];
        if !front {
            n_dot_l = -n_dot_l;
        }
        let k = self.ambient + self.diffuse * n_dot_l.max(0.0);
        self.colour.map(|c| (c * k).round().clamp(0.0, 255.0) as u8)
    }
}

impl Target<'_> {
    /// Z-tests and writes one screen triangle.
    #[inline(always)]
    fn triangle<const RGB: bool>(&mut self, v: [ScreenVertex; 3], instance: u16, shade: &Shade, normal: &[f32; 3]) {
        let area2 = signed_area2(&v[0], &v[1], &v[2]);
        // Positive area: clockwise on screen, the counter-clockwise side faces away.
        let front = area2 < 0;
        if area2 == 0 || (self.cull_back_faces && !front) {
            return;
        }
        let colour = if RGB { shade.colour(normal, front) } else { [0; 3] };
        let (depth, mask, rgb) = (&mut *self.depth, &mut *self.mask, &mut *self.rgb);
        rasterize(v, area2, self.width, self.height, |i, inv_z| {
            if let Some(d) = depth.get_mut(i)
                && inv_z > *d
            {
                *d = inv_z;
                if let Some(m) = mask.get_mut(i) {
                    *m = instance;
                }
                if RGB && let Some(p) = rgb.get_mut(i) {
                    *p = colour;
                }
            }
        });
    }
}

/// Draws a [`Scene`] seen by a [`Camera`] into a [`Frame`]. Keep one for the whole run: its
/// scratch buffers grow to the largest mesh and are then reused, so rendering allocates nothing
/// once the frame has the camera's size.
#[derive(Debug, Clone, Default)]
pub struct Renderer {
    /// The light for [`Renderer::render`].
    pub light: Light,
    /// Colour of pixels where nothing was hit.
    pub background: [u8; 3],
    /// Skip faces whose counter-clockwise side points away from the camera (only correct for
    /// closed, outward-wound meshes; off by default).
    pub cull_back_faces: bool,
    vertices: Vec<CamVertex>,
}

impl Renderer {
    /// A renderer with the default light, a black background and no culling.
    pub fn new() -> Self {
        Self::default()
    }

    /// Renders RGB (flat Lambert), depth and instance mask.
    pub fn render(&mut self, scene: &Scene, camera: &Camera, frame: &mut Frame) -> Result<(), RenderError> {
        self.draw::<true>(scene, camera, frame)
    }

    /// Renders depth and instance mask only, leaving [`Frame::rgb`] as it was: the fast path
    /// for render-and-compare.
    pub fn render_depth_mask(&mut self, scene: &Scene, camera: &Camera, frame: &mut Frame) -> Result<(), RenderError> {
        self.draw::<false>(scene, camera, frame)
    }

    fn draw<const RGB: bool>(&mut self, scene: &Scene, camera: &Camera, frame: &mut Frame) -> Result<(), RenderError> {
        camera.validate()?;
        let k = &camera.intrinsics;
        let (width, height) = (k.width as usize, k.height as usize);
        frame.resize(width, height);
        // The depth buffer holds 1/z while drawing: "nothing" is 1/far, nearer is larger.
        let clear = if camera.far.is_finite() {
            (1.0 / camera.far) as f32
        } else {
            0.0
        };
        frame.depth.fill(clear);
        frame.mask.fill(0);
        if RGB {
            frame.rgb.fill(self.background);
        }
        let projection = Projection {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        };
        let planes = clip_planes(camera);
        let far_plane = Plane {
            n: [0.0, 0.0, -1.0],
            d: camera.far as f32,
        };
        let light = unit_light(&self.light);
        let camera_from_world = camera.world_from_camera.inverse();
        let mut target = Target {
            width,
            height,
            depth: &mut frame.depth,
            mask: &mut frame.mask,
            rgb: &mut frame.rgb,
            cull_back_faces: self.cull_back_faces,
        };
        for object in scene.objects() {
            let Some(mesh) = scene.mesh(object.mesh).filter(|_| object.visible) else {
                continue;
            };
            let camera_from_object = camera_from_world * object.world_from_object;
            let c = camera_from_object.transform_point(&Point3::from(mesh.centre));
            let centre = [c.x as f32, c.y as f32, c.z as f32];
            let r = mesh.radius as f32;
            if planes
                .iter()
                .chain([&far_plane])
                .any(|p| p.eval(&centre) < -r * norm(&p.n))
            {
                continue;
            }
            let m = camera_from_object.matrix().map(|x| x as f32);
            self.vertices.clear();
            self.vertices.extend(mesh.positions.iter().map(|q| {
                let p = [
                    m[(0, 0)] * q[0] + m[(0, 1)] * q[1] + m[(0, 2)] * q[2] + m[(0, 3)],
                    m[(1, 0)] * q[0] + m[(1, 1)] * q[1] + m[(1, 2)] * q[2] + m[(1, 3)],
                    m[(2, 0)] * q[0] + m[(2, 1)] * q[1] + m[(2, 2)] * q[2] + m[(2, 3)],
                ];
                let mut code = 0u8;
                for (bit, plane) in planes.iter().enumerate() {
                    code |= u8::from(plane.eval(&p) < 0.0) << bit;
                }
                code |= u8::from(far_plane.eval(&p) < 0.0) * FAR_BIT;
                let screen = if code & CLIP_BITS == 0 {
                    projection.screen(&p)
                } else {
                    ScreenVertex::default()
                };
                CamVertex { p, screen, code }
            }));
            let l = object.world_from_object.0.inverse_transform_vector(&light);
            let shade = Shade {
                light_in_object: [l.x as f32, l.y as f32, l.z as f32],
                colour: object.colour.map(f32::from),
                ambient: self.light.ambient,
                diffuse: self.light.diffuse,
            };
            let verts = &self.vertices;
            for (tri, normal) in mesh.triangles.iter().zip(&mesh.face_normals) {
                let [Some(a), Some(b), Some(c)] = tri.map(|i| verts.get(i as usize)) else {
                    continue;
                };
                if a.code & b.code & c.code != 0 {
                    continue;
                }
                if (a.code | b.code | c.code) & CLIP_BITS == 0 {
                    target.triangle::<RGB>([a.screen, b.screen, c.screen], object.instance, &shade, normal);
                    continue;
                }
                let mut poly = [[0f32; 3]; MAX_CLIPPED];
                let n = clip_triangle([a.p, b.p, c.p], &planes, &mut poly);
                if n < 3 {
                    continue;
                }
                let s0 = projection.screen(&poly[0]);
                let mut prev = projection.screen(&poly[1]);
                for p in &poly[2..n] {
                    let next = projection.screen(p);
                    target.triangle::<RGB>([s0, prev, next], object.instance, &shade, normal);
                    prev = next;
                }
            }
        }
        for d in frame.depth.iter_mut() {
            *d = if *d > clear { 1.0 / *d } else { 0.0 };
        }
        Ok(())
    }
}

fn norm(n: &[f32; 3]) -> f32 {
    (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
}

/// The light direction in the world, unit length (zero if it was zero).
fn unit_light(light: &Light) -> Vector3<f64> {
    light
        .direction_in_world
        .try_normalize(0.0)
        .unwrap_or_else(Vector3::zeros)
}

/// Near plane, then the four sides of a guard band one image size wide around the image, as
/// camera-space half-spaces through the optical centre. The guard band keeps snapped screen
/// coordinates small; pixels outside the image are skipped by the raster loop anyway.
fn clip_planes(camera: &Camera) -> [Plane; CLIP_PLANES] {
    let k = &camera.intrinsics;
    let (w, h) = (f64::from(k.width), f64::from(k.height));
    let g = w.max(h);
    let plane = |n: [f64; 3], d: f64| Plane {
        n: n.map(|x| x as f32),
        d: d as f32,
    };
    [
        plane([0.0, 0.0, 1.0], -camera.near),
        // u ≥ −g  ⇔  fx·x + (cx + g)·z ≥ 0, and likewise for the other sides.
        plane([k.fx, 0.0, k.cx + g], 0.0),
        plane([-k.fx, 0.0, w - 1.0 + g - k.cx], 0.0),
        plane([0.0, k.fy, k.cy + g], 0.0),
        plane([0.0, -k.fy, h - 1.0 + g - k.cy], 0.0),
    ]
}
