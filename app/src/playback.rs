//! An episode loaded for viewing: every record sorted into time-indexed tracks, so that the
//! app, `p2pt render` and the screenshot test can ask "what holds at time t" for any t.
//!
//! Frames: `/tf` transforms are composed from `world` at the asked time (the latest transform
//! of each child at or before it); the robot's root link is the world until a transform says
//! otherwise; poses in unknown frames are left out. A camera's frame is the `/tf` child
//! `<name>_optical`, `camera_<name>` or `<name>` (the optical frame: x right, y down, z forward).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context;
use p2pt_engine::episode::reader::EpisodeReader;
use p2pt_engine::episode::{EpisodeMeta, ImageFormat, Intrinsics, Record};
use p2pt_engine::pose::Pose;

/// Most frames a playback counts (a day at 30 Hz).
pub const MAX_FRAMES: usize = 30 * 86_400;

/// Records of one kind, sorted by time.
#[derive(Debug, Clone)]
pub struct Track<T>(pub Vec<(f64, T)>);

impl<T> Default for Track<T> {
    fn default() -> Self {
        Self(Vec::new())
    }
}

impl<T> Track<T> {
    /// The latest value at or before `t` (`None` before the first one).
    pub fn at(&self, t: f64) -> Option<&T> {
        self.index_at(t).map(|i| &self.0[i].1)
    }

    /// Index of [`at`](Self::at)'s value.
    pub fn index_at(&self, t: f64) -> Option<usize> {
        let after = self.0.partition_point(|(s, _)| *s <= t + 1e-9);
        after.checked_sub(1)
    }

    /// Values up to and including `t`.
    pub fn until(&self, t: f64) -> &[(f64, T)] {
        let after = self.0.partition_point(|(s, _)| *s <= t + 1e-9);
        &self.0[..after]
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Sorts by time.
    pub fn sort(&mut self) {
        self.0.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
}

/// A depth image (mm).
#[derive(Debug, Clone)]
pub struct DepthImage {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Row-major millimetres (0 = no reading).
    pub millimetres: Arc<Vec<u16>>,
}

/// One camera's records.
#[derive(Debug, Clone, Default)]
pub struct CameraTrack {
    /// Intrinsics (the latest calibration).
    pub intrinsics: Track<Intrinsics>,
    /// Encoded colour images.
    pub images: Track<(ImageFormat, Arc<Vec<u8>>)>,
    /// Tool masks (PNG).
    pub masks: Track<Arc<Vec<u8>>>,
    /// Depth images.
    pub depth: Track<DepthImage>,
}

/// A `/tf` transform.
#[derive(Debug, Clone)]
pub struct FrameTransform {
    /// Parent frame.
    pub parent: String,
    /// `parent_from_child`.
    pub parent_from_child: Pose,
}

/// A tool pose in a named frame.
#[derive(Debug, Clone)]
pub struct FramedPose {
    /// The frame.
    pub frame: String,
    /// `frame_from_tool`.
    pub pose: Pose,
}

/// A predicted action chunk.
#[derive(Debug, Clone)]
pub struct Chunk {
    /// Spacing (s).
    pub dt: f64,
    /// Each step: joint targets then the gripper command.
    pub actions: Vec<Vec<f64>>,
}

/// An episode, loaded.
#[derive(Debug, Clone)]
pub struct Playback {
    /// The file.
    pub path: PathBuf,
    /// Its metadata.
    pub meta: EpisodeMeta,
    /// Time of the last record (s).
    pub duration: f64,
    /// Cameras by name.
    pub cameras: BTreeMap<String, CameraTrack>,
    /// `/tf` by child frame.
    pub transforms: BTreeMap<String, Track<FrameTransform>>,
    /// Tracked / recorded tool pose.
    pub tool: Track<FramedPose>,
    /// The simulator's ground truth.
    pub tool_ground_truth: Track<FramedPose>,
    /// Predicted horizons (all poses of each prediction).
    pub predicted_horizons: Track<(String, Vec<Pose>)>,
    /// Joint positions.
    pub joints: Track<Vec<f64>>,
    /// Gripper opening (m) and driven angle (rad).
    pub gripper: Track<(f64, f64)>,
    /// Actions: joint targets then the gripper command.
    pub actions: Track<Vec<f64>>,
    /// Action chunks.
    pub chunks: Track<Chunk>,
    /// Quality values.
    pub quality: Track<Vec<(String, f64)>>,
}

impl Playback {
    /// Reads every record of `path` (an episode `.mcap`).
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        let reader = EpisodeReader::open(path).with_context(|| format!("opening {}", path.display()))?;
        let mut out = Self::live("", reader.meta().clone());
        out.path = path.to_owned();
        for record in reader.records() {
            let record = record.with_context(|| format!("reading {}", path.display()))?;
            out.add(record);
        }
        for camera in out.cameras.values_mut() {
            camera.intrinsics.sort();
            camera.images.sort();
            camera.masks.sort();
            camera.depth.sort();
        }
        for track in out.transforms.values_mut() {
            track.sort();
        }
        out.tool.sort();
        out.tool_ground_truth.sort();
        out.predicted_horizons.sort();
        out.joints.sort();
        out.gripper.sort();
        out.actions.sort();
        out.chunks.sort();
        out.quality.sort();
        Ok(out)
    }

    /// An empty playback that records are added to as they arrive (a live rollout).
    pub fn live(label: &str, meta: EpisodeMeta) -> Self {
        Self {
            path: PathBuf::from(label),
            meta,
            duration: 0.0,
            cameras: BTreeMap::new(),
            transforms: BTreeMap::new(),
            tool: Track::default(),
            tool_ground_truth: Track::default(),
            predicted_horizons: Track::default(),
            joints: Track::default(),
            gripper: Track::default(),
            actions: Track::default(),
            chunks: Track::default(),
            quality: Track::default(),
        }
    }

    /// Adds a record (records must come in time order per track; [`open`](Self::open) sorts).
    pub fn add(&mut self, record: Record) {
        let t = record.time();
        if !t.is_finite() {
            tracing::warn!(
                "{}: a {} record at t = {t} skipped",
                self.path.display(),
                record.topic()
            );
            return;
        }
        self.duration = self.duration.max(t);
        match record {
            Record::Image {
                camera, format, data, ..
            } => self.camera(camera).images.0.push((t, (format, Arc::new(data)))),
            Record::Depth {
                camera,
                width,
                height,
                millimetres,
                ..
            } => self.camera(camera).depth.0.push((
                t,
                DepthImage {
                    width,
                    height,
                    millimetres: Arc::new(millimetres),
                },
            )),
            Record::Calibration { camera, intrinsics, .. } => self.camera(camera).intrinsics.0.push((t, intrinsics)),
            Record::Mask { camera, png, .. } => self.camera(camera).masks.0.push((t, Arc::new(png))),
            Record::Transform {
                parent,
                child,
                parent_from_child,
                ..
            } => self.transforms.entry(child).or_default().0.push((
                t,
                FrameTransform {
                    parent,
                    parent_from_child,
                },
            )),
            Record::ToolPose {
                frame,
                frame_from_tool,
                ground_truth,
                ..
            } => {
                let pose = FramedPose {
                    frame,
                    pose: frame_from_tool,
                };
                if ground_truth {
                    self.tool_ground_truth.0.push((t, pose));
                } else {
                    self.tool.0.push((t, pose));
                }
            }
            Record::JointState { positions, .. } => self.joints.0.push((t, positions)),
            Record::Gripper { width, angle, .. } => self.gripper.0.push((t, (width, angle))),
            Record::Action {
                joint_targets, gripper, ..
            } => {
                let mut a = joint_targets;
                a.push(gripper);
                self.actions.0.push((t, a));
            }
            Record::ActionChunk { dt, actions, .. } => self.chunks.0.push((t, Chunk { dt, actions })),
            Record::PredictedPoses { frame, poses, .. } => self.predicted_horizons.0.push((t, (frame, poses))),
            Record::Quality { values, .. } => self.quality.0.push((t, values)),
        }
    }

    fn camera(&mut self, name: String) -> &mut CameraTrack {
        self.cameras.entry(name).or_default()
    }

    /// Frames at the episode's rate (at least 1, at most [`MAX_FRAMES`]: a file with absurd
    /// times cannot make a viewer allocate without bound).
    pub fn frames(&self) -> usize {
        let n = (self.duration.max(0.0) * self.fps()).round();
        if n.is_finite() {
            (n as usize).min(MAX_FRAMES - 1) + 1
        } else {
            1
        }
    }

    /// The nominal rate (Hz), 30 when the metadata has none (or a non-finite one).
    pub fn fps(&self) -> f64 {
        if self.meta.fps.is_finite() && self.meta.fps > 0.0 {
            self.meta.fps
        } else {
            30.0
        }
    }

    /// Time of frame `k` (s).
    pub fn time_of(&self, frame: usize) -> f64 {
        frame as f64 / self.fps()
    }

    /// The frame at time `t`.
    pub fn frame_at(&self, t: f64) -> usize {
        ((t * self.fps()).round().max(0.0) as usize).min(self.frames() - 1)
    }

    /// `world_from_<frame>` at time `t`, composing `/tf` (`None` when no chain reaches `world`).
    pub fn world_from(&self, frame: &str, t: f64) -> Option<Pose> {
        let mut pose = Pose::identity();
        let mut current = frame.to_owned();
        for _ in 0..32 {
            if current == "world" {
                return Some(pose);
            }
            match self.transforms.get(&current).and_then(|track| track.at(t)) {
                Some(tf) => {
                    pose = tf.parent_from_child * pose;
                    current = tf.parent.clone();
                }
                // The robot's base is the world until a transform places it.
                None if current == "base" || current == "base_link" => return Some(pose),
                None => return None,
            }
        }
        None
    }

    /// The camera's optical frame in the world at `t`.
    pub fn world_from_camera(&self, camera: &str, t: f64) -> Option<Pose> {
        [
            format!("{camera}_optical"),
            format!("camera_{camera}"),
            camera.to_owned(),
        ]
        .iter()
        .find(|f| self.transforms.contains_key(f.as_str()))
        .and_then(|f| self.world_from(f, t))
    }

    /// The tool's pose in the world at `t`: tracked when the episode has it, else the ground
    /// truth; with which one it is.
    pub fn world_from_tool(&self, t: f64) -> Option<(Pose, bool)> {
        let (track, ground_truth) = self.tool_track();
        let framed = track.at(t)?;
        Some((self.world_from(&framed.frame, t)? * framed.pose, ground_truth))
    }

    /// The simulator's ground-truth tool pose in the world at `t`, when recorded.
    pub fn ground_truth_world_from_tool(&self, t: f64) -> Option<Pose> {
        let framed = self.tool_ground_truth.at(t)?;
        Some(self.world_from(&framed.frame, t)? * framed.pose)
    }

    /// The track driving the tool (tracked, else ground truth) and whether it is ground truth.
    pub fn tool_track(&self) -> (&Track<FramedPose>, bool) {
        if self.tool.is_empty() {
            (&self.tool_ground_truth, true)
        } else {
            (&self.tool, false)
        }
    }

    /// The tool's world poses with their times from the start to `t` (`f64::INFINITY`: all).
    pub fn tool_poses(&self, t: f64) -> Vec<(f64, Pose)> {
        let (track, _) = self.tool_track();
        track
            .until(t)
            .iter()
            .filter_map(|(s, p)| self.world_from(&p.frame, *s).map(|w| (*s, w * p.pose)))
            .collect()
    }

    /// World positions of the tool over the whole episode, and how many of them are at or before
    /// `t` (the path so far is that prefix): the poses are composed once for both.
    pub fn tool_path(&self, t: f64) -> (Vec<nalgebra::Point3<f64>>, usize) {
        let poses = Track(self.tool_poses(f64::INFINITY));
        let so_far = poses.until(t).len();
        let path = poses
            .0
            .into_iter()
            .map(|(_, p)| nalgebra::Point3::from(p.translation()))
            .collect();
        (path, so_far)
    }

    /// The predicted horizon at `t`, in the world.
    pub fn predicted_at(&self, t: f64) -> Option<Vec<Pose>> {
        let (s, (frame, poses)) = self.predicted_horizons.0.get(self.predicted_horizons.index_at(t)?)?;
        let world_from_frame = self.world_from(frame, *s)?;
        Some(poses.iter().map(|p| world_from_frame * *p).collect())
    }

    /// One line for lists and titles.
    pub fn title(&self) -> String {
        let name = self
            .path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        format!(
            "{name} — {} ({}, {:?}), {:.1} s",
            self.meta.task, self.meta.tool, self.meta.source, self.duration
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use p2pt_engine::tool::ToolCategory;

    fn live() -> Playback {
        let meta = EpisodeMeta::new(
            "hammer",
            ToolCategory::Hammer,
            "strike",
            p2pt_engine::episode::Source::Human,
            10.0,
        );
        Playback::live("test", meta)
    }

    #[test]
    fn tracks_answer_the_latest_value_at_or_before_a_time() {
        let mut track = Track::default();
        for (t, v) in [(0.0, 'a'), (0.5, 'b'), (1.0, 'c')] {
            track.0.push((t, v));
        }
        assert_eq!(track.at(-0.1), None);
        assert_eq!(track.at(0.0), Some(&'a'));
        assert_eq!(track.at(0.49), Some(&'a'));
        assert_eq!(track.at(0.5), Some(&'b'));
        assert_eq!(track.at(7.0), Some(&'c'));
        assert_eq!(track.until(0.5).len(), 2);
        assert!(Track::<u8>::default().at(1.0).is_none());
    }

    #[test]
    fn frames_compose_from_world_and_the_tool_follows_its_frame() {
        let mut p = live();
        // world ← camera_main moves at t = 1; the tool is given in the camera frame.
        p.add(Record::Transform {
            t: 0.0,
            parent: "world".into(),
            child: "camera_main".into(),
            parent_from_child: Pose::from_translation(1.0, 0.0, 0.0),
        });
        p.add(Record::Transform {
            t: 1.0,
            parent: "world".into(),
            child: "camera_main".into(),
            parent_from_child: Pose::from_translation(2.0, 0.0, 0.0),
        });
        for t in [0.0, 1.0] {
            p.add(Record::ToolPose {
                t,
                frame: "camera_main".into(),
                frame_from_tool: Pose::from_translation(0.0, 0.5, 0.0),
                ground_truth: false,
            });
        }
        let (pose, ground_truth) = p.world_from_tool(0.5).unwrap();
        assert!(!ground_truth);
        assert!((pose.translation() - nalgebra::Vector3::new(1.0, 0.5, 0.0)).norm() < 1e-12);
        let (pose, _) = p.world_from_tool(1.0).unwrap();
        assert!((pose.translation().x - 2.0).abs() < 1e-12);
        let (path, so_far) = p.tool_path(f64::INFINITY);
        assert_eq!(path.len(), 2);
        assert_eq!(so_far, 2);
        // Half way: the same whole path, one point of it so far.
        assert_eq!(p.tool_path(0.5), (path, 1));
        assert!((p.world_from_camera("main", 1.0).unwrap().translation().x - 2.0).abs() < 1e-12);
        // A frame nothing reaches: no pose rather than a wrong one.
        p.add(Record::ToolPose {
            t: 2.0,
            frame: "nowhere".into(),
            frame_from_tool: Pose::identity(),
            ground_truth: false,
        });
        assert!(p.world_from_tool(2.0).is_none());
        assert_eq!(p.frames(), 21);
        assert_eq!(p.frame_at(0.26), 3);
        assert_eq!(p.frame_at(99.0), 20);
    }
}
