//! Cameras behind one trait, for rigs whose pictures do not come from the simulator's renderer:
//! [`CameraSource`] gives the newest frame of a calibrated camera. [`ImageFolderCamera`] plays
//! an image folder (PNG or JPEG, sorted by name; optional 16-bit depth PNGs in millimetres in
//! `depth/` with the same names), with its calibration in `intrinsics.json`. Live devices are
//! [`super::v4l2::DeviceCamera`]s.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::episode::Intrinsics;
use crate::pose::Pose;
use crate::render::{Camera, Frame};

use super::TeleopError;

/// A calibrated camera that delivers frames.
pub trait CameraSource: Send {
    /// Its name (the episode's camera name).
    fn name(&self) -> &str;
    /// Its intrinsics and pose in the robot's world.
    fn camera(&self) -> &Camera;
    /// The newest frame (colour, and depth where the camera has it; 0 = no depth).
    fn grab(&mut self) -> Result<Frame, TeleopError>;
}

/// `intrinsics.json` of an image folder.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FolderCalibration {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    /// `world_from_camera` as 16 numbers, row-major (default: identity).
    #[serde(default)]
    world_from_camera: Option<Vec<f64>>,
}

/// An image folder played as a camera, one image per [`CameraSource::grab`], looping.
#[derive(Debug)]
pub struct ImageFolderCamera {
    name: String,
    camera: Camera,
    files: Vec<PathBuf>,
    depth_dir: Option<PathBuf>,
    next: usize,
}

/// A settings error naming its file.
pub(super) fn bad(path: &Path, message: impl Into<String>) -> TeleopError {
    TeleopError::Config {
        origin: path.display().to_string(),
        message: message.into(),
    }
}

/// A camera argument `NAME=PATH` (`p2pt record --camera-folder/--camera-device`, the app's
/// panel): the name and the path, both non-empty.
pub fn named_path(spec: &str) -> Option<(&str, &Path)> {
    spec.split_once('=')
        .filter(|(name, path)| !name.is_empty() && !path.is_empty())
        .map(|(name, path)| (name, Path::new(path)))
}

/// The camera of a calibration file `origin`: its focal lengths must be positive, and its
/// `world_from_camera` (16 numbers, row-major; identity when absent) a rigid pose. Errors name
/// the file and the field.
pub(super) fn calibrated_camera(
    origin: &Path,
    intrinsics: Intrinsics,
    world_from_camera: Option<&[f64]>,
) -> Result<Camera, TeleopError> {
    for (field, v) in [("fx", intrinsics.fx), ("fy", intrinsics.fy)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(origin, format!("field '{field}' must be positive, got {v}")));
        }
    }
    let world_from_camera = match world_from_camera {
        Some(values) => Pose::from_vec16(values).map_err(|e| bad(origin, format!("field 'world_from_camera': {e}")))?,
        None => Pose::identity(),
    };
    Ok(Camera::new(intrinsics, world_from_camera))
}

impl ImageFolderCamera {
    /// Opens `dir` as camera `name`: its images and its `intrinsics.json`.
    pub fn open(name: &str, dir: &Path) -> Result<Self, TeleopError> {
        let entries = std::fs::read_dir(dir).map_err(|source| TeleopError::Io {
            path: dir.to_owned(),
            source,
        })?;
        let mut files: Vec<PathBuf> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.is_file()
                    && p.extension()
                        .and_then(|e| e.to_str())
                        .is_some_and(|e| ["png", "jpg", "jpeg"].contains(&e.to_ascii_lowercase().as_str()))
            })
            .collect();
        files.sort();
        let first = files
            .first()
            .ok_or_else(|| bad(dir, "no PNG or JPEG images in the folder"))?
            .clone();
        let calibration_path = dir.join("intrinsics.json");
        let text = std::fs::read_to_string(&calibration_path).map_err(|source| TeleopError::Io {
            path: calibration_path.clone(),
            source,
        })?;
        let c: FolderCalibration = serde_json::from_str(&text).map_err(|e| bad(&calibration_path, e.to_string()))?;
        let (width, height) = image::image_dimensions(&first).map_err(|e| bad(&first, e.to_string()))?;
        let camera = calibrated_camera(
            &calibration_path,
            Intrinsics {
                width,
                height,
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                distortion: Vec::new(),
            },
            c.world_from_camera.as_deref(),
        )?;
        let depth_dir = Some(dir.join("depth")).filter(|d| d.is_dir());
        Ok(Self {
            name: name.to_owned(),
            camera,
            files,
            depth_dir,
            next: 0,
        })
    }

    /// Images in the folder.
    pub fn len(&self) -> usize {
        self.files.len()
    }

    /// Whether the folder has no images (never: [`ImageFolderCamera::open`] refuses it).
    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }
}

impl CameraSource for ImageFolderCamera {
    fn name(&self) -> &str {
        &self.name
    }

    fn camera(&self) -> &Camera {
        &self.camera
    }

    fn grab(&mut self) -> Result<Frame, TeleopError> {
        let path = &self.files[self.next % self.files.len()];
        self.next += 1;
        let rgb = image::open(path).map_err(|e| bad(path, e.to_string()))?.to_rgb8();
        let k = &self.camera.intrinsics;
        if rgb.width() != k.width || rgb.height() != k.height {
            return Err(bad(
                path,
                format!(
                    "{}×{} image in a {}×{} camera (every image of a folder has one size)",
                    rgb.width(),
                    rgb.height(),
                    k.width,
                    k.height
                ),
            ));
        }
        let pixels: Vec<[u8; 3]> = rgb.pixels().map(|p| p.0).collect();
        let depth = match &self.depth_dir {
            Some(dir) => {
                let depth_path = dir.join(path.file_name().unwrap_or_default()).with_extension("png");
                match image::open(&depth_path) {
                    Ok(d) => {
                        let d = d.to_luma16();
                        if d.width() != k.width || d.height() != k.height {
                            return Err(bad(&depth_path, "depth image of another size than its colour image"));
                        }
                        Some(d.pixels().map(|p| f32::from(p.0[0]) / 1000.0).collect())
                    }
                    Err(_) => None,
                }
            }
            None => None,
        };
        Ok(Frame::from_pixels(k.width, k.height, pixels, depth))
    }
}
