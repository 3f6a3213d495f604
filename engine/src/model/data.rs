//! The world model's data: tracked clips (the pixels-to-poses pipeline's `/tool/pose`, never the
//! simulator's ground truth, which is kept apart only to score), chosen by their verification.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::ModelError;
use crate::episode::dataset::Dataset;
use crate::episode::{EpisodeReader, Record, Verification};
use crate::perception::clip::at_time;
use crate::pose::Pose;
use crate::tool::ToolCategory;

/// One tracked clip: per image frame its time, the tracked tool pose and whether the tracker
/// lost it there; the ground truth only to score.
#[derive(Debug, Clone)]
pub struct TrackedClip {
    /// File name in its dataset.
    pub file: String,
    /// The episode.
    pub path: PathBuf,
    /// The camera the images come from.
    pub camera: String,
    /// Tool category.
    pub category: ToolCategory,
    /// The instruction.
    pub instruction: String,
    /// Frame the poses are in.
    pub frame: String,
    /// Image times (s), in order.
    pub times: Vec<f64>,
    /// Tracked `frame_from_tool` per image frame.
    pub poses: Vec<Pose>,
    /// Frames the tracker marked lost or where the pose jumped (`/quality` `lost`, `jump`): a
    /// training window holds none.
    pub lost: Vec<bool>,
    /// The simulator's ground truth per frame, only for scoring (empty without it).
    pub truth: Vec<Option<Pose>>,
}

impl TrackedClip {
    /// Reads an episode that went through the pipeline: its first camera's image times, and
    /// `/tool/pose` at each. Refuses episodes without tracked poses (untracked human clips:
    /// run `p2pt pipeline run` first), naming the file.
    pub fn read(path: &Path) -> Result<Self, ModelError> {
        let reader = EpisodeReader::open(path)?;
        let bad = |message: String| ModelError::Data {
            path: path.to_owned(),
            message,
        };
        let camera = reader
            .topics()
            .iter()
            .filter_map(|t| t.strip_prefix("/camera/")?.strip_suffix("/image"))
            .next()
            .map(str::to_owned)
            .ok_or_else(|| bad("no camera images (/camera/<name>/image)".into()))?;
        let image_topic = format!("/camera/{camera}/image");
        let mut times = Vec::new();
        let mut tracked: Vec<(f64, Pose)> = Vec::new();
        let mut truth: Vec<(f64, Pose)> = Vec::new();
        let mut lost: Vec<(f64, bool)> = Vec::new();
        let mut frame = None;
        for record in reader.records() {
            match record? {
                Record::Image { t, camera: c, .. } if c == camera => times.push(t),
                Record::ToolPose {
                    t,
                    frame: f,
                    frame_from_tool,
                    ground_truth,
                } => {
                    if ground_truth {
                        truth.push((t, frame_from_tool));
                    } else {
                        frame.get_or_insert(f);
                        tracked.push((t, frame_from_tool));
                    }
                }
                Record::Quality { t, values } => {
                    let is_lost = values.iter().any(|(k, v)| (k == "lost" || k == "jump") && *v > 0.5);
                    lost.push((t, is_lost));
                }
                _ => {}
            }
        }
        if times.is_empty() {
            return Err(bad(format!("{image_topic} has no frames")));
        }
        if tracked.is_empty() {
            return Err(bad(
                "no tracked tool poses on /tool/pose: run `p2pt pipeline run` on it first (the simulator's ground truth is never used for training)".into(),
            ));
        }
        times.sort_by(f64::total_cmp);
        let mut poses = Vec::with_capacity(times.len());
        for &t in &times {
            let pose =
                at_time(&tracked, t).ok_or_else(|| bad(format!("no /tool/pose at the image of t = {t:.3} s")))?;
            poses.push(pose);
        }
        let lost = times
            .iter()
            .map(|&t| lost.iter().any(|(s, l)| *l && (s - t).abs() < 5e-4))
            .collect();
        let truth = if truth.is_empty() {
            Vec::new()
        } else {
            times.iter().map(|&t| at_time(&truth, t)).collect()
        };
        let meta = reader.meta();
        Ok(Self {
            file: path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            path: path.to_owned(),
            camera,
            category: meta.tool,
            instruction: meta.instruction.clone(),
            frame: frame.unwrap_or_else(|| "world".into()),
            times,
            poses,
            lost,
            truth,
        })
    }

    /// Frames.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether it has no frames.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }
}

/// Which clips of a dataset a run uses.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// Also clips nobody has reviewed (automatic "needs review"); rejected ones never.
    pub include_unreviewed: bool,
}

/// What [`select`] chose.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Selected {
    /// The episodes used, sorted by name.
    pub files: Vec<PathBuf>,
    /// Rejected clips left out.
    pub rejected: usize,
    /// Unreviewed clips left out.
    pub unreviewed: usize,
    /// Files that could not be read (named in the log).
    pub unreadable: Vec<String>,
}

/// The clips of the dataset folder `root` a run may use: accepted ones, and with
/// [`Selection::include_unreviewed`] those still needing review; rejected clips never (the
/// verification record decides: nothing is deleted).
pub fn select(root: &Path, selection: &Selection) -> Result<Selected, ModelError> {
    if !root.is_dir() {
        return Err(ModelError::Data {
            path: root.to_owned(),
            message: "not a folder of episodes".into(),
        });
    }
    let dataset = Dataset::open(root)?;
    let mut out = Selected {
        unreadable: dataset.bad.iter().map(|b| format!("{}: {}", b.file, b.error)).collect(),
        ..Default::default()
    };
    for entry in &dataset.entries {
        match entry.verification {
            Verification::Rejected => out.rejected += 1,
            Verification::NeedsReview if !selection.include_unreviewed => out.unreviewed += 1,
            _ => out.files.push(root.join(&entry.file)),
        }
    }
    out.files.sort();
    if out.files.is_empty() {
        return Err(ModelError::Data {
            path: root.to_owned(),
            message: format!(
                "no usable clips: {} rejected, {} not reviewed yet (review them, or pass --include-unreviewed), {} unreadable",
                out.rejected,
                out.unreviewed,
                out.unreadable.len()
            ),
        });
    }
    Ok(out)
}

/// Whether clip `file` falls in the validation split (a hash of its name: the same clip always
/// lands on the same side, whatever else the folder holds).
pub fn is_validation(file: &str, fraction: f64, seed: u64) -> bool {
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(&seed.to_le_bytes());
    hasher.update(file.as_bytes());
    f64::from(hasher.finalize()) / f64::from(u32::MAX) < fraction
}
