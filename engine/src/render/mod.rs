//! A deterministic CPU rasterizer: RGB, depth and instance masks of triangle meshes seen by a
//! pinhole camera, with no GPU. Sim cameras, synthetic videos and the pose tracker's
//! render-and-compare loop use it.
//!
//! Build a [`Scene`] once (each mesh is converted to `f32` buffers with face normals and a
//! bounding sphere when it is added), move its objects by changing their poses, and draw it with
//! a [`Renderer`] into a [`Frame`] whose buffers are reused from frame to frame:
//! [`Renderer::render`] writes RGB, depth and mask; [`Renderer::render_depth_mask`] is the
//! faster path that writes depth and mask only.
//!
//! # Conventions
//! - Camera frame: the optical convention, +x right, +y down, +z forward; the camera pose is
//!   `world_from_camera`.
//! - Projection: `u = fx·x/z + cx`, `v = fy·y/z + cy`, and pixel `(u, v)` is sampled at its
//!   integer coordinates (OpenCV / RealSense convention: the centre of pixel 0 is at `u = 0`).
//!   [`Intrinsics::distortion`](crate::episode::Intrinsics) is ignored (an ideal pinhole).
//! - Depth: metres along the optical axis (`z` in the camera frame, not the ray length);
//!   **0 where nothing was hit** (the RealSense "no data" value) or the hit is beyond `far`.
//! - Mask: the object's instance id, 0 for background. An object with id 0 still writes depth
//!   (a hold-out occluder).
//! - Coverage: vertices are snapped to 1/256 px, edge functions are exact integers and the
//!   top-left fill rule applies, so two triangles that share an edge never both cover a pixel
//!   and never leave a gap. Depth is perspective-correct (`1/z` is interpolated).
//! - Triangles are clipped against the near plane and a guard band around the image; meshes
//!   need not be closed: both faces are drawn (and lit) unless
//!   [`Renderer::cull_back_faces`] is set, which drops faces whose counter-clockwise side
//!   points away from the camera.
//! - Shading: flat Lambert per triangle, one directional light plus ambient ([`Light`]).
//! - Output is deterministic: one thread, a fixed draw order (scene order), no randomness.

mod raster;
mod renderer;
mod scene;

pub use renderer::Renderer;
pub use scene::{MeshId, ObjectId, PreparedMesh, Scene, SceneObject};

use nalgebra::{Matrix3, Point3, Vector3};

use crate::episode::Intrinsics;
use crate::pose::Pose;

/// Default near plane (m).
pub const DEFAULT_NEAR_M: f64 = 0.05;
/// Default far plane (m).
pub const DEFAULT_FAR_M: f64 = 20.0;

/// Why a scene or camera cannot be rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    /// A camera parameter is out of range.
    #[error("invalid camera: {field} = {value} ({reason})")]
    InvalidCamera {
        /// The parameter (`"fx"`, `"near"`, …).
        field: &'static str,
        /// Its value.
        value: f64,
        /// What was expected.
        reason: &'static str,
    },
    /// A mesh cannot be prepared.
    #[error("invalid mesh: {reason}")]
    InvalidMesh {
        /// What is wrong, with the offending index.
        reason: String,
    },
    /// An object id that is not in the scene.
    #[error("no object {id} in the scene ({count} objects)")]
    UnknownObject {
        /// The id given.
        id: usize,
        /// How many objects the scene has.
        count: usize,
    },
    /// A mesh id that is not in the scene.
    #[error("no mesh {id} in the scene ({count} meshes)")]
    UnknownMesh {
        /// The id given.
        id: usize,
        /// How many meshes the scene has.
        count: usize,
    },
}

/// A pinhole camera: intrinsics, pose (optical convention) and clipping planes.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Image size and pinhole parameters (distortion is ignored).
    pub intrinsics: Intrinsics,
    /// The camera frame (optical: +x right, +y down, +z forward) in the world.
    pub world_from_camera: Pose,
    /// Near plane (m, > 0): geometry closer than this is clipped away.
    pub near: f64,
    /// Far plane (m, > near, may be infinite): hits beyond it are dropped.
    pub far: f64,
}

impl Camera {
    /// A camera with the default near and far planes.
    pub fn new(intrinsics: Intrinsics, world_from_camera: Pose) -> Self {
        Self {
            intrinsics,
            world_from_camera,
            near: DEFAULT_NEAR_M,
            far: DEFAULT_FAR_M,
        }
    }

    /// A camera at `eye` looking at `target`, with `up_in_world` pointing up in the image
    /// (the optical +y axis is its opposite). Fails when the view direction is zero or parallel
    /// to `up_in_world`.
    pub fn look_at(
        intrinsics: Intrinsics,
        eye: Point3<f64>,
        target: Point3<f64>,
        up_in_world: Vector3<f64>,
    ) -> Result<Self, RenderError> {
        let bad = |value| RenderError::InvalidCamera {
            field: "look_at",
            value,
            reason: "the view direction must be non-zero and not parallel to up",
        };
        let z = (target - eye).try_normalize(1e-12).ok_or(bad(0.0))?;
        let x = z
            .cross(&up_in_world)
            .try_normalize(1e-12)
            .ok_or(bad(z.dot(&up_in_world)))?;
        let y = z.cross(&x);
        let rotation = Matrix3::from_columns(&[x, y, z]);
        Ok(Self::new(intrinsics, Pose::from_rotation_matrix(eye.coords, &rotation)))
    }

    /// Pixel coordinates `[u, v]` of a world point, `None` when it is not in front of the near
    /// plane. The point need not fall inside the image.
    pub fn project(&self, point_in_world: &Point3<f64>) -> Option<[f64; 2]> {
        let p = self.world_from_camera.inverse().transform_point(point_in_world);
        if p.z < self.near {
            return None;
        }
        let k = &self.intrinsics;
        Some([k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy])
    }

    /// Checks that the parameters can be rendered.
    pub fn validate(&self) -> Result<(), RenderError> {
        let k = &self.intrinsics;
        let err = |field, value, reason| Err(RenderError::InvalidCamera { field, value, reason });
        if k.width == 0 {
            return err("width", 0.0, "must be at least 1");
        }
        if k.height == 0 {
            return err("height", 0.0, "must be at least 1");
        }
        if k.width > MAX_IMAGE_SIDE {
            return err("width", f64::from(k.width), "at most 16384");
        }
        if k.height > MAX_IMAGE_SIDE {
            return err("height", f64::from(k.height), "at most 16384");
        }
        for (field, value) in [("fx", k.fx), ("fy", k.fy)] {
            if !(value.is_finite() && value > 0.0) {
                return err(field, value, "must be finite and positive");
            }
        }
        for (field, value) in [("cx", k.cx), ("cy", k.cy)] {
            if !value.is_finite() {
                return err(field, value, "must be finite");
            }
        }
        if !(self.near.is_finite() && self.near > 0.0) {
            return err("near", self.near, "must be finite and positive");
        }
        if self.far.is_nan() || self.far <= self.near {
            return err("far", self.far, "must be greater than near");
        }
        if !self.world_from_camera.is_finite() {
            return err("world_from_camera", f64::NAN, "must be finite");
        }
        Ok(())
    }
}

/// Largest image side the renderer accepts (px); keeps the fixed-point edge functions exact.
pub const MAX_IMAGE_SIDE: u32 = 16384;

/// A directional light plus ambient term, for flat Lambert shading:
/// `colour · (ambient + diffuse · max(0, n·l))`, with `n` the face normal turned towards the
/// camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    /// Direction from the surface towards the light, in the world frame (normalized on use).
    pub direction_in_world: Vector3<f64>,
    /// Ambient factor (0–1).
    pub ambient: f32,
    /// Diffuse factor (0–1).
    pub diffuse: f32,
}

impl Default for Light {
    /// Light from above and slightly in front of a z-up world: ambient 0.3, diffuse 0.7.
    fn default() -> Self {
        Self {
            direction_in_world: Vector3::new(0.3, -0.4, 1.0),
            ambient: 0.3,
            diffuse: 0.7,
        }
    }
}

/// The images of one render: RGB8, depth (m, 0 = no hit) and instance mask, row-major, index
/// `v · width + u`. The renderer resizes it to the camera's image when needed and otherwise
/// reuses its buffers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    width: usize,
    height: usize,
    rgb: Vec<[u8; 3]>,
    depth: Vec<f32>,
    mask: Vec<u16>,
}

impl Frame {
    /// A black, empty frame of `width × height` pixels.
    pub fn new(width: u32, height: u32) -> Self {
        let mut frame = Self::default();
        frame.resize(width as usize, height as usize);
        frame
    }

    /// A frame from a camera's pixels (row-major RGB) and, where it has them, depths (m,
    /// 0 = none); the mask is empty. Lengths other than `width · height` are padded or cut.
    pub fn from_pixels(width: u32, height: u32, mut rgb: Vec<[u8; 3]>, depth: Option<Vec<f32>>) -> Self {
        let n = width as usize * height as usize;
        rgb.resize(n, [0; 3]);
        let mut depth = depth.unwrap_or_default();
        depth.resize(n, 0.0);
        Self {
            width: width as usize,
            height: height as usize,
            rgb,
            depth,
            mask: vec![0; n],
        }
    }

    pub(crate) fn resize(&mut self, width: usize, height: usize) {
        let n = width * height;
        self.width = width;
        self.height = height;
        self.rgb.resize(n, [0; 3]);
        self.depth.resize(n, 0.0);
        self.mask.resize(n, 0);
    }

    /// Image width (px).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Image height (px).
    pub fn height(&self) -> usize {
        self.height
    }

    /// RGB pixels (not written by [`Renderer::render_depth_mask`]).
    pub fn rgb(&self) -> &[[u8; 3]] {
        &self.rgb
    }

    /// RGB as interleaved bytes (`3 · width · height`), e.g. for an image encoder.
    pub fn rgb_bytes(&self) -> &[u8] {
        self.rgb.as_flattened()
    }

    /// Depth along the optical axis (m), 0 where nothing was hit.
    pub fn depth(&self) -> &[f32] {
        &self.depth
    }

    /// Instance ids, 0 for background.
    pub fn mask(&self) -> &[u16] {
        &self.mask
    }

    /// Depth in whole millimetres, as episodes store it (`Record::Depth`): 0 where nothing was
    /// hit, at least 1 for any hit, saturating at 65,535.
    pub fn depth_millimetres(&self) -> Vec<u16> {
        self.depth
            .iter()
            .map(|&d| {
                if d.is_finite() && d > 0.0 {
                    (d * 1000.0).round().clamp(1.0, 65535.0) as u16
                } else {
                    0
                }
            })
            .collect()
    }

    /// The colour image as JPEG at `quality` (1–100), chroma at full resolution (4:4:4, as the
    /// `image` crate's encoder writes it).
    ///
    /// Encoded by `jpeg-encoder` (AVX2 where the CPU has it) rather than the `image` crate's
    /// encoder: recording two 640×480 views at 30 Hz spends most of its time here, and the
    /// `encode_jpeg` group of `cargo bench -p p2pt-engine --bench render` measures both.
    pub fn encode_jpeg(&self, quality: u8) -> Result<Vec<u8>, image::ImageError> {
        let too_large = || {
            image::ImageError::Parameter(image::error::ParameterError::from_kind(
                image::error::ParameterErrorKind::DimensionMismatch,
            ))
        };
        let width = u16::try_from(self.width).map_err(|_| too_large())?;
        let height = u16::try_from(self.height).map_err(|_| too_large())?;
        let mut out = Vec::with_capacity(self.rgb.len() * 3 / 8);
        let mut encoder = jpeg_encoder::Encoder::new(&mut out, quality.clamp(1, 100));
        encoder.set_sampling_factor(jpeg_encoder::SamplingFactor::F_1_1);
        encoder
            .encode(self.rgb_bytes(), width, height, jpeg_encoder::ColorType::Rgb)
            .map_err(|e| {
                image::ImageError::Encoding(image::error::EncodingError::new(
                    image::error::ImageFormatHint::Exact(image::ImageFormat::Jpeg),
                    e,
                ))
            })?;
        Ok(out)
    }

    fn index(&self, u: usize, v: usize) -> Option<usize> {
        (u < self.width && v < self.height).then_some(v * self.width + u)
    }

    /// Depth at pixel `(u, v)`, `None` outside the image.
    pub fn depth_at(&self, u: usize, v: usize) -> Option<f32> {
        self.index(u, v).and_then(|i| self.depth.get(i).copied())
    }

    /// Instance id at pixel `(u, v)`, `None` outside the image.
    pub fn mask_at(&self, u: usize, v: usize) -> Option<u16> {
        self.index(u, v).and_then(|i| self.mask.get(i).copied())
    }

    /// Colour at pixel `(u, v)`, `None` outside the image.
    pub fn rgb_at(&self, u: usize, v: usize) -> Option<[u8; 3]> {
        self.index(u, v).and_then(|i| self.rgb.get(i).copied())
    }

    /// Number of pixels whose mask is `id`.
    pub fn count_instance(&self, id: u16) -> usize {
        self.mask.iter().filter(|&&m| m == id).count()
    }

    /// Number of pixels where something was hit (depth > 0).
    pub fn count_hits(&self) -> usize {
        self.depth.iter().filter(|&&d| d > 0.0).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_is_written_in_millimetres_with_zero_for_none() {
        let mut frame = Frame::new(5, 1);
        frame.depth = vec![0.0, f32::NAN, 0.5004, 0.0001, 100.0];
        assert_eq!(frame.depth_millimetres(), vec![0, 0, 500, 1, 65535]);
    }

    #[test]
    fn the_colour_image_encodes_as_a_decodable_jpeg() {
        let mut frame = Frame::new(16, 8);
        frame.rgb.fill([200, 30, 40]);
        let jpeg = frame.encode_jpeg(90).unwrap();
        let decoded = image::load_from_memory(&jpeg).unwrap().to_rgb8();
        assert_eq!(decoded.dimensions(), (16, 8));
        let p = decoded.get_pixel(8, 4).0;
        assert!(
            p[0].abs_diff(200) < 8 && p[1].abs_diff(30) < 8 && p[2].abs_diff(40) < 8,
            "{p:?}"
        );
    }

    #[test]
    fn a_detailed_image_survives_jpeg_within_a_few_levels() {
        let (w, h) = (64usize, 48usize);
        let mut frame = Frame::new(w as u32, h as u32);
        for v in 0..h {
            for u in 0..w {
                frame.rgb[v * w + u] = [
                    (u * 4) as u8,
                    (v * 5) as u8,
                    if (u / 8 + v / 8) % 2 == 0 { 40 } else { 220 },
                ];
            }
        }
        let decoded = image::load_from_memory(&frame.encode_jpeg(90).unwrap())
            .unwrap()
            .to_rgb8();
        let error: f64 = frame
            .rgb
            .iter()
            .zip(decoded.pixels())
            .map(|(a, b)| (0..3).map(|c| f64::from(a[c].abs_diff(b.0[c]))).sum::<f64>())
            .sum::<f64>()
            / (3 * w * h) as f64;
        assert!(error < 2.0, "mean absolute error {error:.2} levels");
    }
}
