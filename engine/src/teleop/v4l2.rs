//! Live cameras through Video4Linux2 (the `v4l` crate): any UVC webcam, and each stream node of
//! a RealSense D435 (its colour node gives YUYV, its depth node `Z16`), as a
//! [`super::camera::CameraSource`].
//!
//! One camera is one device node with its calibration, in a JSON file:
//!
//! ```json
//! { "device": "/dev/video4", "width": 640, "height": 480, "fps": 30,
//!   "fx": 615.0, "fy": 615.0, "cx": 320.0, "cy": 240.0,
//!   "world_from_camera": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1] }
//! ```
//!
//! Colour nodes may give `YUYV`, `MJPG` or `RGB3`. A depth node (`Z16`, `Y16`) gives depth in
//! its own imager's frame: it is a camera of its own (its own intrinsics, `depth_scale` metres
//! per unit, 0.001 on a D435), recorded with a grey picture of its depth. A capture thread keeps
//! the newest frame; [`CameraSource::grab`] takes it.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use serde::Deserialize;

use crate::episode::Intrinsics;
use crate::render::{Camera, Frame};

use super::TeleopError;
use super::camera::{CameraSource, bad, calibrated_camera};

/// A device camera's settings file.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DeviceCameraConfig {
    /// The V4L2 node, e.g. `/dev/video4`.
    pub device: PathBuf,
    /// Image width asked of the device (it must give exactly this).
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Frame rate asked of the device.
    #[serde(default = "thirty")]
    pub fps: u32,
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
    /// Metres per depth unit of a depth node.
    #[serde(default = "millimetre")]
    pub depth_scale: f64,
    /// `world_from_camera` as 16 numbers, row-major (default: identity).
    #[serde(default)]
    pub world_from_camera: Option<Vec<f64>>,
}

fn thirty() -> u32 {
    30
}

fn millimetre() -> f64 {
    0.001
}

impl DeviceCameraConfig {
    /// Reads and checks a settings file: the settings and the camera they describe. Errors name
    /// the file and the field.
    pub fn read(path: &Path) -> Result<(Self, Camera), TeleopError> {
        let text = std::fs::read_to_string(path).map_err(|source| TeleopError::Io {
            path: path.to_owned(),
            source,
        })?;
        let c: Self = serde_json::from_str(&text).map_err(|e| bad(path, e.to_string()))?;
        if !(c.depth_scale.is_finite() && c.depth_scale > 0.0) {
            return Err(bad(
                path,
                format!("field 'depth_scale' must be positive, got {}", c.depth_scale),
            ));
        }
        if c.width == 0 || c.height == 0 || c.fps == 0 {
            return Err(bad(path, "fields 'width', 'height' and 'fps' must be at least 1"));
        }
        if !(0.0..=f64::from(c.width)).contains(&c.cx) || !(0.0..=f64::from(c.height)).contains(&c.cy) {
            return Err(bad(
                path,
                format!(
                    "principal point ({}, {}) outside the {}×{} image",
                    c.cx, c.cy, c.width, c.height
                ),
            ));
        }
        let camera = calibrated_camera(
            path,
            Intrinsics {
                width: c.width,
                height: c.height,
                fx: c.fx,
                fy: c.fy,
                cx: c.cx,
                cy: c.cy,
                distortion: Vec::new(),
            },
            c.world_from_camera.as_deref(),
        )?;
        Ok((c, camera))
    }
}

/// Pixel formats a device may deliver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// YUV 4:2:2, `Y0 U Y1 V`.
    Yuyv,
    /// Motion JPEG.
    Mjpeg,
    /// 8-bit RGB.
    Rgb24,
    /// 16-bit depth, little-endian units of `depth_scale`.
    Depth16,
}

impl PixelFormat {
    /// The format of a V4L2 FourCC, if it is one of these.
    pub fn from_fourcc(code: &[u8; 4]) -> Option<Self> {
        match code {
            b"YUYV" => Some(Self::Yuyv),
            b"MJPG" | b"JPEG" => Some(Self::Mjpeg),
            b"RGB3" => Some(Self::Rgb24),
            b"Z16 " | b"Y16 " => Some(Self::Depth16),
            _ => None,
        }
    }
}

/// YUYV (BT.601, limited range, as UVC cameras send it) to RGB.
pub fn yuyv_to_rgb(data: &[u8], width: usize, height: usize) -> Result<Vec<[u8; 3]>, String> {
    let need = width * height * 2;
    if data.len() < need || !width.is_multiple_of(2) {
        return Err(format!(
            "YUYV frame of {} bytes for {width}×{height} (needs {need}, even width)",
            data.len()
        ));
    }
    let to_rgb = |y: u8, u: u8, v: u8| {
        let c = f32::from(y) - 16.0;
        let d = f32::from(u) - 128.0;
        let e = f32::from(v) - 128.0;
        let clamp = |x: f32| x.round().clamp(0.0, 255.0) as u8;
        [
            clamp(1.164 * c + 1.596 * e),
            clamp(1.164 * c - 0.392 * d - 0.813 * e),
            clamp(1.164 * c + 2.017 * d),
        ]
    };
    let mut out = Vec::with_capacity(width * height);
    for quad in data[..need].chunks_exact(4) {
        out.push(to_rgb(quad[0], quad[1], quad[3]));
        out.push(to_rgb(quad[2], quad[1], quad[3]));
    }
    Ok(out)
}

/// 16-bit depth units to metres (0 stays 0: no depth).
pub fn depth16_to_metres(data: &[u8], width: usize, height: usize, scale: f64) -> Result<Vec<f32>, String> {
    let need = width * height * 2;
    if data.len() < need {
        return Err(format!(
            "depth frame of {} bytes for {width}×{height} (needs {need})",
            data.len()
        ));
    }
    Ok(data[..need]
        .chunks_exact(2)
        .map(|b| (f64::from(u16::from_le_bytes([b[0], b[1]])) * scale) as f32)
        .collect())
}

/// A grey picture of depths (near bright, 0.2–3 m), for a depth camera's colour channel.
pub fn depth_picture(depth: &[f32]) -> Vec<[u8; 3]> {
    depth
        .iter()
        .map(|&d| {
            if d > 0.0 {
                let g = (255.0 * (1.0 - ((d - 0.2) / 2.8).clamp(0.0, 1.0))) as u8;
                [g, g, g]
            } else {
                [0; 3]
            }
        })
        .collect()
}

/// One device buffer in `format` → a frame of `width × height`.
pub fn decode(format: PixelFormat, data: &[u8], width: u32, height: u32, depth_scale: f64) -> Result<Frame, String> {
    let (w, h) = (width as usize, height as usize);
    match format {
        PixelFormat::Yuyv => Ok(Frame::from_pixels(width, height, yuyv_to_rgb(data, w, h)?, None)),
        PixelFormat::Rgb24 => {
            if data.len() < w * h * 3 {
                return Err(format!("RGB frame of {} bytes for {width}×{height}", data.len()));
            }
            let rgb = data[..w * h * 3].chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
            Ok(Frame::from_pixels(width, height, rgb, None))
        }
        PixelFormat::Mjpeg => {
            let image = image::load_from_memory_with_format(data, image::ImageFormat::Jpeg)
                .map_err(|e| format!("MJPEG frame: {e}"))?
                .to_rgb8();
            if image.width() != width || image.height() != height {
                return Err(format!(
                    "MJPEG frame of {}×{} in a {width}×{height} stream",
                    image.width(),
                    image.height()
                ));
            }
            Ok(Frame::from_pixels(
                width,
                height,
                image.pixels().map(|p| p.0).collect(),
                None,
            ))
        }
        PixelFormat::Depth16 => {
            let depth = depth16_to_metres(data, w, h, depth_scale)?;
            Ok(Frame::from_pixels(width, height, depth_picture(&depth), Some(depth)))
        }
    }
}

#[derive(Debug, Default)]
struct Latest {
    frame: Option<Frame>,
    frames: u64,
    error: Option<String>,
}

/// A V4L2 device as a camera.
#[derive(Debug)]
pub struct DeviceCamera {
    name: String,
    camera: Camera,
    format: PixelFormat,
    latest: Arc<(Mutex<Latest>, Condvar)>,
}

impl DeviceCamera {
    /// Opens the camera of the settings file `config_path` as `name`: the device must give the
    /// size asked in a format above (errors name the device and what it offered).
    pub fn open(name: &str, config_path: &Path) -> Result<Self, TeleopError> {
        use v4l::video::Capture;
        let (config, camera) = DeviceCameraConfig::read(config_path)?;
        let dev_err = |what: &str, e: std::io::Error| bad(&config.device, format!("{what}: {e}"));
        let device = v4l::Device::with_path(&config.device).map_err(|e| dev_err("cannot open the video device", e))?;
        let mut wanted = device.format().map_err(|e| dev_err("cannot read its format", e))?;
        wanted.width = config.width;
        wanted.height = config.height;
        // Colour nodes are asked for YUYV (uncompressed, no decode cost); depth nodes keep theirs.
        if PixelFormat::from_fourcc(&wanted.fourcc.repr) != Some(PixelFormat::Depth16) {
            wanted.fourcc = v4l::FourCC::new(b"YUYV");
        }
        let got = device
            .set_format(&wanted)
            .map_err(|e| dev_err("cannot set the format", e))?;
        let format = PixelFormat::from_fourcc(&got.fourcc.repr).ok_or_else(|| {
            bad(
                &config.device,
                format!("gives {} frames; YUYV, MJPG, RGB3 or Z16 are read", got.fourcc),
            )
        })?;
        if got.width != config.width || got.height != config.height {
            return Err(bad(
                &config.device,
                format!(
                    "gives {}×{} frames, {}×{} asked by {}",
                    got.width,
                    got.height,
                    config.width,
                    config.height,
                    config_path.display()
                ),
            ));
        }
        // The rate is a wish: a device that cannot keep it gives its own.
        let _ = device.set_params(&v4l::video::capture::Parameters::with_fps(config.fps));
        let mut stream = v4l::io::mmap::Stream::with_buffers(&device, v4l::buffer::Type::VideoCapture, 4)
            .map_err(|e| dev_err("cannot map its buffers", e))?;
        let latest = Arc::new((Mutex::new(Latest::default()), Condvar::new()));
        let writer = Arc::downgrade(&latest);
        let (width, height, scale) = (config.width, config.height, config.depth_scale);
        let label = config.device.display().to_string();
        let thread_label = label.clone();
        std::thread::Builder::new()
            .name(format!("camera {name}"))
            .spawn(move || {
                use v4l::io::traits::CaptureStream;
                // The device stays open as long as the stream: both live in this thread.
                let _device = device;
                loop {
                    let next = stream.next().map(|(buf, _)| decode(format, buf, width, height, scale));
                    let Some(latest) = writer.upgrade() else { return };
                    let (lock, ready) = &*latest;
                    let mut l = lock.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                    match next {
                        Ok(Ok(frame)) => {
                            l.frame = Some(frame);
                            l.frames += 1;
                        }
                        Ok(Err(e)) => l.error = Some(format!("{thread_label}: {e}")),
                        Err(e) => l.error = Some(format!("{thread_label}: capture stopped: {e}")),
                    }
                    let stop = l.error.is_some();
                    ready.notify_all();
                    if stop {
                        return;
                    }
                }
            })
            .map_err(|e| TeleopError::Disconnected(format!("{label}: cannot start its capture: {e}")))?;
        Ok(Self {
            name: name.to_owned(),
            camera,
            format,
            latest,
        })
    }

    /// The pixel format the device gives.
    pub fn format(&self) -> PixelFormat {
        self.format
    }
}

impl CameraSource for DeviceCamera {
    fn name(&self) -> &str {
        &self.name
    }

    fn camera(&self) -> &Camera {
        &self.camera
    }

    fn grab(&mut self) -> Result<Frame, TeleopError> {
        let (lock, ready) = &*self.latest;
        let l = lock.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        // The first frame may take a moment (the device starts streaming); later ones are there.
        let (l, _) = ready
            .wait_timeout_while(l, Duration::from_secs(2), |l| l.frame.is_none() && l.error.is_none())
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(e) = &l.error {
            return Err(TeleopError::Disconnected(e.clone()));
        }
        l.frame
            .clone()
            .ok_or_else(|| TeleopError::Disconnected(format!("camera {}: no frame within 2 s", self.name)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yuyv_decodes_to_the_colours_it_encodes() {
        // Black, white and a saturated red in BT.601 limited range.
        let data = [16, 128, 16, 128, 235, 128, 235, 128, 81, 90, 81, 240];
        let rgb = yuyv_to_rgb(&data, 6, 1).unwrap();
        assert_eq!(rgb[0], [0, 0, 0]);
        assert_eq!(rgb[2], [255, 255, 255]);
        let red = rgb[4];
        assert!(red[0] > 250 && red[1] < 5 && red[2] < 5, "{red:?}");
        assert!(yuyv_to_rgb(&data, 8, 1).unwrap_err().contains("needs 16"));
    }

    #[test]
    fn depth_nodes_give_metres_and_a_picture() {
        let data: Vec<u8> = [0u16, 500, 3000, 65535].iter().flat_map(|v| v.to_le_bytes()).collect();
        let frame = decode(PixelFormat::Depth16, &data, 2, 2, 0.001).unwrap();
        assert_eq!(frame.depth_millimetres(), vec![0, 500, 3000, 65535]);
        let grey = depth_picture(&[0.0, 0.2, 3.0]);
        assert_eq!(grey, vec![[0; 3], [255; 3], [0; 3]]);
        assert!(decode(PixelFormat::Depth16, &data[..6], 2, 2, 0.001).is_err());
    }

    #[test]
    fn mjpeg_and_rgb_frames_decode_and_a_wrong_size_is_named() {
        let pixels = (0..32 * 16).map(|i| [(i % 32 * 8) as u8, 100, 50]).collect();
        let frame = Frame::from_pixels(32, 16, pixels, None);
        let jpeg = frame.encode_jpeg(95).unwrap();
        let decoded = decode(PixelFormat::Mjpeg, &jpeg, 32, 16, 0.001).unwrap();
        let (a, b) = (frame.rgb_bytes(), decoded.rgb_bytes());
        let error = a.iter().zip(b).map(|(x, y)| f64::from(x.abs_diff(*y))).sum::<f64>() / a.len() as f64;
        assert!(error < 4.0, "{error}");
        let wrong = decode(PixelFormat::Mjpeg, &jpeg, 64, 16, 0.001).unwrap_err();
        assert!(wrong.contains("32×16 in a 64×16"), "{wrong}");
        let rgb = decode(PixelFormat::Rgb24, frame.rgb_bytes(), 32, 16, 0.001).unwrap();
        assert_eq!(rgb.rgb_bytes(), frame.rgb_bytes());
        assert_eq!(PixelFormat::from_fourcc(b"Z16 "), Some(PixelFormat::Depth16));
        assert_eq!(PixelFormat::from_fourcc(b"H264"), None);
    }

    #[test]
    fn settings_are_checked_and_a_missing_device_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("front.json");
        let write = |text: &str| std::fs::write(&path, text).unwrap();
        write(
            r#"{"device": "/nonexistent/video7", "width": 640, "height": 480, "fx": 600, "fy": 600, "cx": 320, "cy": 240}"#,
        );
        let (c, _) = DeviceCameraConfig::read(&path).unwrap();
        assert_eq!((c.fps, c.depth_scale), (30, 0.001));
        let e = DeviceCamera::open("front", &path).unwrap_err().to_string();
        assert!(
            e.starts_with("/nonexistent/video7: cannot open the video device"),
            "{e}"
        );
        write(r#"{"device": "/dev/video0", "width": 640, "height": 480, "fx": -1, "fy": 600, "cx": 320, "cy": 240}"#);
        let e = DeviceCameraConfig::read(&path).unwrap_err().to_string();
        assert!(e.contains("front.json") && e.contains("'fx'"), "{e}");
        write(r#"{"device": "/dev/video0", "width": 640, "height": 480, "fx": 1, "fy": 1, "cx": 900, "cy": 240}"#);
        assert!(
            DeviceCameraConfig::read(&path)
                .unwrap_err()
                .to_string()
                .contains("principal point")
        );
        write(
            r#"{"device": "/dev/video0", "width": 640, "height": 480, "fx": 1, "fy": 1, "cx": 9, "cy": 2, "lens": 3}"#,
        );
        assert!(
            DeviceCameraConfig::read(&path)
                .unwrap_err()
                .to_string()
                .contains("lens")
        );
    }
}
