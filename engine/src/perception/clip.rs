//! The frames the pixels-to-poses stages work on, read from an episode: per frame the colour
//! image, the depth when the camera has one, and the camera's pose in the world when it is on
//! `/tf`. The simulator's ground truth is kept apart ([`Clip::ground_truth`]) and is read only to
//! score; no stage sees it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::episode::{EpisodeMeta, EpisodeReader, ImageFormat, Intrinsics, Record};
use crate::pose::Pose;

use super::PerceptionError;

/// One frame of a clip.
#[derive(Debug, Clone)]
pub struct Observation {
    /// Time from the clip start (s).
    pub t: f64,
    /// Colour image, row-major RGB8, `width · height` pixels.
    pub rgb: Vec<[u8; 3]>,
    /// Depth (m, 0 = no reading), row-major, when the camera has depth.
    pub depth: Option<Vec<f32>>,
    /// The camera's optical frame in the world, when recorded.
    pub world_from_camera: Option<Pose>,
}

impl Observation {
    /// Depth at pixel `(u, v)` (m), `None` without a reading.
    #[inline]
    pub fn depth_at(&self, width: usize, u: usize, v: usize) -> Option<f32> {
        let d = *self.depth.as_ref()?.get(v * width + u)?;
        (d > 0.0 && d.is_finite()).then_some(d)
    }
}

/// A clip: one camera's frames with its intrinsics.
#[derive(Debug, Clone)]
pub struct Clip {
    /// The episode it was read from.
    pub path: PathBuf,
    /// Its metadata.
    pub meta: EpisodeMeta,
    /// The camera's name (`main` for human clips).
    pub camera: String,
    /// The camera's intrinsics.
    pub intrinsics: Intrinsics,
    /// The frames in time order.
    pub frames: Vec<Observation>,
    /// The simulator's `world_from_tool` per frame (same order), only for scoring; empty when the
    /// episode has none.
    pub ground_truth: Vec<Option<Pose>>,
    /// The frame the ground truth is expressed in (`world`).
    pub ground_truth_frame: String,
    /// The robot's recorded joint angles per frame (same order): the arm's six and the
    /// gripper's driven joint (rad), from `/robot/joint_state` and `/robot/gripper`; empty
    /// when the episode has none (human clips, imported footage).
    pub robot: Vec<Option<([f64; 6], f64)>>,
}

impl Clip {
    /// Image width (px).
    pub fn width(&self) -> usize {
        self.intrinsics.width as usize
    }

    /// Image height (px).
    pub fn height(&self) -> usize {
        self.intrinsics.height as usize
    }

    /// Seconds between frames: from the episode's frame rate, 1/30 s when it has none.
    pub fn frame_spacing(&self) -> f64 {
        if self.meta.fps > 0.0 {
            1.0 / self.meta.fps
        } else {
            1.0 / 30.0
        }
    }

    /// Whether every frame has depth.
    pub fn has_depth(&self) -> bool {
        !self.frames.is_empty() && self.frames.iter().all(|f| f.depth.is_some())
    }

    /// Frame `index`'s ground truth as `camera_from_tool` (`None` without one): moved into the
    /// camera frame when it is given in `world` and the frame carries the camera's pose.
    pub fn ground_truth_in_camera(&self, index: usize) -> Option<Pose> {
        let gt = (*self.ground_truth.get(index)?)?;
        Some(
            match (
                &self.frames.get(index)?.world_from_camera,
                self.ground_truth_frame.as_str(),
            ) {
                (Some(world_from_camera), "world") => world_from_camera.inverse() * gt,
                _ => gt,
            },
        )
    }

    /// Reads camera `camera` of the episode at `path` (the first camera with images when `None`).
    /// Refuses clips without frames, without calibration, or whose images, depth and
    /// calibration disagree in size, naming the file and what is wrong.
    pub fn read(path: &Path, camera: Option<&str>) -> Result<Clip, PerceptionError> {
        let reader = EpisodeReader::open(path)?;
        let bad = |message: String| PerceptionError::BadInput {
            path: path.to_owned(),
            message,
        };
        let topics = reader.topics();
        let camera = match camera {
            Some(c) => c.to_owned(),
            None => topics
                .iter()
                .filter_map(|t| t.strip_prefix("/camera/")?.strip_suffix("/image"))
                .next()
                .map(str::to_owned)
                .ok_or_else(|| bad("no camera images (/camera/<name>/image): nothing to track".into()))?,
        };
        let image_topic = format!("/camera/{camera}/image");
        if !topics.contains(&image_topic) {
            return Err(bad(format!("no channel {image_topic}")));
        }
        let calibration_topic = format!("/camera/{camera}/calibration");
        let intrinsics = reader
            .records_on(&calibration_topic)
            .find_map(|r| match r {
                Ok(Record::Calibration { intrinsics, .. }) => Some(Ok(intrinsics)),
                Ok(_) => None,
                Err(e) => Some(Err(e)),
            })
            .transpose()?
            .ok_or_else(|| bad(format!("no intrinsics on {calibration_topic}")))?;
        check_intrinsics(path, &intrinsics)?;
        let (width, height) = (intrinsics.width, intrinsics.height);

        // Keyed by the time's bits: times are non-negative, so the order is the time order.
        let mut images: BTreeMap<u64, Vec<[u8; 3]>> = BTreeMap::new();
        let mut depths: BTreeMap<u64, Vec<f32>> = BTreeMap::new();
        let mut cameras: Vec<(f64, Pose)> = Vec::new();
        let mut truth: Vec<(f64, Pose)> = Vec::new();
        let mut truth_frame = String::from("world");
        let mut joints: Vec<(f64, [f64; 6])> = Vec::new();
        let mut fingers: Vec<(f64, f64)> = Vec::new();
        let optical = [format!("camera_{camera}"), format!("{camera}_optical")];
        let depth_topic = format!("/camera/{camera}/depth");
        for record in reader.records() {
            match record? {
                Record::Image {
                    t,
                    camera: c,
                    format,
                    data,
                } if c == camera => {
                    let rgb = decode_image(path, t, format, &data, width, height)?;
                    images.insert(t.max(0.0).to_bits(), rgb);
                }
                Record::Depth {
                    t,
                    camera: c,
                    width: w,
                    height: h,
                    millimetres,
                } if c == camera => {
                    if (w, h) != (width, height) || millimetres.len() != (w * h) as usize {
                        return Err(bad(format!(
                            "{depth_topic} at t = {t:.3} s is {w}×{h} ({} values), the calibration says {width}×{height}",
                            millimetres.len()
                        )));
                    }
                    depths.insert(
                        t.max(0.0).to_bits(),
                        millimetres.iter().map(|&mm| f32::from(mm) * 1e-3).collect(),
                    );
                }
                Record::Transform {
                    t,
                    child,
                    parent_from_child,
                    ..
                } if optical.contains(&child) => cameras.push((t, parent_from_child)),
                Record::ToolPose {
                    t,
                    frame,
                    frame_from_tool,
                    ground_truth: true,
                } => {
                    truth_frame = frame;
                    truth.push((t, frame_from_tool));
                }
                Record::JointState { t, positions, .. } if positions.len() >= 6 => {
                    let mut q = [0.0; 6];
                    q.copy_from_slice(&positions[..6]);
                    joints.push((t, q));
                }
                Record::Gripper { t, angle, .. } => fingers.push((t, angle)),
                _ => {}
            }
        }
        if images.is_empty() {
            return Err(bad(format!("{image_topic} has no frames")));
        }
        let mut frames = Vec::with_capacity(images.len());
        let mut ground_truth = Vec::with_capacity(images.len());
        let mut robot = Vec::with_capacity(images.len());
        // The robot at a frame: its latest reading at or before the frame's time (within a
        // control period or two), the gripper closed-open angle 0 when it was never reported.
        let reading = |t: f64| -> Option<([f64; 6], f64)> {
            let (s, q) = joints.iter().take_while(|(s, _)| *s <= t + 1e-6).last()?;
            if t - s > 0.1 {
                return None;
            }
            let finger = fingers
                .iter()
                .take_while(|(s, _)| *s <= t + 1e-6)
                .last()
                .map_or(0.0, |(_, a)| *a);
            Some((*q, finger))
        };
        for (bits, rgb) in images {
            let t = f64::from_bits(bits);
            if !joints.is_empty() {
                robot.push(reading(t));
            }
            frames.push(Observation {
                t,
                rgb,
                depth: depths.remove(&bits),
                world_from_camera: latest(&cameras, t),
            });
            ground_truth.push(at_time(&truth, t));
        }
        if truth.is_empty() {
            ground_truth.clear();
        }
        Ok(Clip {
            path: path.to_owned(),
            meta: reader.meta().clone(),
            camera,
            intrinsics,
            frames,
            ground_truth,
            ground_truth_frame: truth_frame,
            robot,
        })
    }
}

/// Refuses intrinsics that cannot describe the image: zero size, non-positive focal lengths, or
/// a principal point outside the image.
pub fn check_intrinsics(path: &Path, k: &Intrinsics) -> Result<(), PerceptionError> {
    let bad = |message: String| PerceptionError::BadInput {
        path: path.to_owned(),
        message,
    };
    if k.width == 0 || k.height == 0 {
        return Err(bad(format!("intrinsics: image size {}×{} is empty", k.width, k.height)));
    }
    for (name, v) in [("fx", k.fx), ("fy", k.fy)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(format!(
                "intrinsics: {name} = {v} must be a positive number of pixels"
            )));
        }
    }
    let (w, h) = (f64::from(k.width), f64::from(k.height));
    if !(k.cx.is_finite() && (0.0..=w).contains(&k.cx) && k.cy.is_finite() && (0.0..=h).contains(&k.cy)) {
        return Err(bad(format!(
            "intrinsics: principal point ({}, {}) lies outside the {}×{} image (intrinsics of another resolution?)",
            k.cx, k.cy, k.width, k.height
        )));
    }
    Ok(())
}

/// Decodes a colour image and checks its size against the calibration.
pub fn decode_image(
    path: &Path,
    t: f64,
    format: ImageFormat,
    data: &[u8],
    width: u32,
    height: u32,
) -> Result<Vec<[u8; 3]>, PerceptionError> {
    let decode = |message: String| PerceptionError::Decode {
        path: path.to_owned(),
        t,
        message,
    };
    let kind = match format {
        ImageFormat::Jpeg => image::ImageFormat::Jpeg,
        ImageFormat::Png => image::ImageFormat::Png,
    };
    let img = image::load_from_memory_with_format(data, kind)
        .map_err(|e| decode(format!("{} image: {e}", format.as_str())))?
        .to_rgb8();
    if img.dimensions() != (width, height) {
        return Err(decode(format!(
            "the image is {}×{} but the intrinsics are for {width}×{height}",
            img.width(),
            img.height()
        )));
    }
    Ok(img.pixels().map(|p| p.0).collect())
}

/// The last pose at or before `t` (the first one before any).
fn latest(poses: &[(f64, Pose)], t: f64) -> Option<Pose> {
    poses
        .iter()
        .take_while(|(s, _)| *s <= t + 1e-9)
        .last()
        .or(poses.first())
        .map(|(_, p)| *p)
}

/// The pose recorded at `t` (within half a millisecond).
pub(crate) fn at_time(poses: &[(f64, Pose)], t: f64) -> Option<Pose> {
    poses.iter().find(|(s, _)| (s - t).abs() < 5e-4).map(|(_, p)| *p)
}
