//! Quality without ground truth: per-frame values, a per-clip summary and the automatic
//! accept / review / reject decision its thresholds give.
//!
//! The thresholds live in one config (`assets/configs/pipeline.toml`, section `[qc]`). The
//! decision is stored through the dataset's verification record, never by deleting files.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::episode::Verification;
use crate::pose::Pose;

use super::PerceptionError;

/// Quality values of one tracked frame (written to `/quality`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameQuality {
    /// Render-and-compare confidence in `[0, 1]`.
    pub confidence: f64,
    /// IoU of the tool's visible silhouette with the segment stage's mask, inside the
    /// silhouette's neighbourhood (so a hand or a prop further away does not count).
    pub mask_iou: f64,
    /// Median |observed − rendered depth| where the tool is seen (mm).
    pub depth_residual_mm: f64,
    /// Matched over matched-or-violating rendered pixels.
    pub inlier_fraction: f64,
    /// Fraction of the tool's rendered pixels hidden by something in front.
    pub occluded_fraction: f64,
    /// 1 when the track was lost on this frame.
    pub lost: f64,
    /// 1 when the pose came from a registration.
    pub registered: f64,
    /// Translational acceleration of the output (m/s²), 0 at the ends.
    pub jitter_m_s2: f64,
    /// Angular acceleration of the output (rad/s²), 0 at the ends.
    pub jitter_rad_s2: f64,
    /// Speed of the tool's surface centroid since the previous frame (m/s), 0 on the first.
    #[serde(default)]
    pub speed_m_s: f64,
    /// 1 when the pose jumped on this frame (see [`fill_jumps`]).
    #[serde(default)]
    pub jump: f64,
}

impl FrameQuality {
    /// Reads back the named values of a `/quality` record ([`FrameQuality::values`]); a name
    /// the record lacks (an older episode's) reads as 0.
    pub fn from_values(values: &[(String, f64)]) -> Self {
        let get = |name: &str| values.iter().find(|(k, _)| k == name).map_or(0.0, |(_, v)| *v);
        Self {
            confidence: get("confidence"),
            mask_iou: get("mask_iou"),
            depth_residual_mm: get("depth_residual_mm"),
            inlier_fraction: get("inlier_fraction"),
            occluded_fraction: get("occluded_fraction"),
            lost: get("lost"),
            registered: get("registered"),
            jitter_m_s2: get("jitter_m_s2"),
            jitter_rad_s2: get("jitter_rad_s2"),
            speed_m_s: get("speed_m_s"),
            jump: get("jump"),
        }
    }

    /// The named values as the episode's `/quality` record stores them.
    pub fn values(&self) -> Vec<(String, f64)> {
        [
            ("confidence", self.confidence),
            ("mask_iou", self.mask_iou),
            ("depth_residual_mm", self.depth_residual_mm),
            ("inlier_fraction", self.inlier_fraction),
            ("occluded_fraction", self.occluded_fraction),
            ("lost", self.lost),
            ("registered", self.registered),
            ("jitter_m_s2", self.jitter_m_s2),
            ("jitter_rad_s2", self.jitter_rad_s2),
            ("speed_m_s", self.speed_m_s),
            ("jump", self.jump),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect()
    }
}

/// Fills each frame's jitter from the output poses: the second difference of the translation
/// and of the rotation over the frame spacing `dt` (s).
pub fn fill_jitter(poses: &[Pose], dt: f64, quality: &mut [FrameQuality]) {
    if dt <= 0.0 {
        return;
    }
    for i in 1..poses.len().saturating_sub(1) {
        let (a, b, c) = (&poses[i - 1], &poses[i], &poses[i + 1]);
        let acc = (c.translation() - 2.0 * b.translation() + a.translation()).norm() / (dt * dt);
        // Angular: the change of the relative rotation between consecutive frames.
        let w1 = (a.rotation().inverse() * b.rotation()).scaled_axis();
        let w2 = (b.rotation().inverse() * c.rotation()).scaled_axis();
        let ang = (w2 - w1).norm() / (dt * dt);
        if let Some(q) = quality.get_mut(i) {
            q.jitter_m_s2 = acc;
            q.jitter_rad_s2 = ang;
        }
    }
}

/// Fills each frame's centroid speed (the tool's surface centroid `centroid`, in the tool frame,
/// moved by the output poses over the frame spacing `dt`, s) and marks the frames where the pose
/// jumped. A jump is a step faster than `jump_speed_m_s` and `jump_ratio` times as long as the
/// steps on either side (where a wrong stretch starts or ends), or a frame that leaps away and
/// back, faster than that each way, while its two neighbours lie within a `jump_ratio`-th of
/// the shorter leap of each other. A tool swung hard speeds up and slows down over a few frames;
/// a pose that leaps onto the forearm and back does not. The centroid is where every symmetric
/// equivalent of a pose puts it, so a symmetric tool's spin is not a jump.
pub fn fill_jumps(
    poses: &[Pose],
    centroid: &Point3<f64>,
    dt: f64,
    thresholds: &QcThresholds,
    quality: &mut [FrameQuality],
) {
    if dt <= 0.0 || poses.len() < 2 {
        return;
    }
    let at: Vec<Point3<f64>> = poses.iter().map(|p| p.transform_point(centroid)).collect();
    // `step[i]`: from frame i to frame i + 1.
    let step: Vec<f64> = at.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
    let fast = thresholds.jump_speed_m_s * dt;
    let ratio = thresholds.jump_ratio;
    let mut jump = vec![false; at.len()];
    for i in 1..step.len().saturating_sub(1) {
        if step[i] > fast && step[i] > ratio * step[i - 1].max(step[i + 1]) {
            jump[i + 1] = true;
        }
    }
    for i in 1..at.len() - 1 {
        let (into, out) = (step[i - 1], step[i]);
        if into > fast && out > fast && ratio * (at[i + 1] - at[i - 1]).norm() < into.min(out) {
            jump[i] = true;
        }
    }
    for (i, q) in quality.iter_mut().enumerate().take(at.len()) {
        q.speed_m_s = if i == 0 { 0.0 } else { step[i - 1] / dt };
        q.jump = f64::from(u8::from(jump[i]));
    }
}

/// The upper median of `values` (the element at `len / 2` once sorted), `None` when empty.
pub fn median(mut values: Vec<f64>) -> Option<f64> {
    values.sort_by(f64::total_cmp);
    values.get(values.len() / 2).copied()
}

/// A clip's quality in a few numbers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ClipQuality {
    /// Frames.
    pub frames: usize,
    /// Mean confidence.
    pub mean_confidence: f64,
    /// Median mask IoU.
    pub median_mask_iou: f64,
    /// Median depth residual (mm).
    pub median_depth_residual_mm: f64,
    /// Fraction of frames where the track was lost.
    pub lost_fraction: f64,
    /// Registrations after the first frame (track losses recovered).
    pub reregistrations: usize,
    /// 95th percentile of the translational jitter (m/s²).
    pub p95_jitter_m_s2: f64,
    /// Frames where the pose jumped ([`fill_jumps`]).
    #[serde(default)]
    pub jumps: usize,
}

impl ClipQuality {
    /// The summary of per-frame values.
    pub fn of(frames: &[FrameQuality]) -> Self {
        let n = frames.len();
        if n == 0 {
            return Self::default();
        }
        let median = |v: Vec<f64>| median(v).unwrap_or(0.0);
        let p95 = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(((v.len() as f64 * 0.95) as usize).min(v.len().saturating_sub(1)))
                .copied()
                .unwrap_or(0.0)
        };
        Self {
            frames: n,
            mean_confidence: frames.iter().map(|f| f.confidence).sum::<f64>() / n as f64,
            median_mask_iou: median(frames.iter().map(|f| f.mask_iou).collect()),
            median_depth_residual_mm: median(frames.iter().map(|f| f.depth_residual_mm).collect()),
            lost_fraction: frames.iter().filter(|f| f.lost > 0.5).count() as f64 / n as f64,
            reregistrations: frames.iter().skip(1).filter(|f| f.registered > 0.5).count(),
            p95_jitter_m_s2: p95(frames.iter().map(|f| f.jitter_m_s2).collect()),
            jumps: frames.iter().filter(|f| f.jump > 0.5).count(),
        }
    }
}

/// Thresholds of the automatic decision (`[qc]` in `assets/configs/pipeline.toml`). A clip is
/// accepted when it passes every `accept_*` bound, rejected when it fails any `reject_*` bound,
/// and left for review otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QcThresholds {
    /// Accept: mean confidence at least this.
    pub accept_confidence: f64,
    /// Accept: lost frames at most this fraction.
    pub accept_lost_fraction: f64,
    /// Accept: median depth residual at most this (mm).
    pub accept_depth_residual_mm: f64,
    /// Accept: 95th-percentile jitter at most this (m/s²).
    pub accept_jitter_m_s2: f64,
    /// Accept: at most this many frames where the pose jumped.
    pub accept_jumps: usize,
    /// A jump is faster than this (m/s) ...
    pub jump_speed_m_s: f64,
    /// ... and this many times as far as the steps beside it ([`fill_jumps`]).
    pub jump_ratio: f64,
    /// Reject: mean confidence below this.
    pub reject_confidence: f64,
    /// Reject: lost frames above this fraction.
    pub reject_lost_fraction: f64,
}

impl Default for QcThresholds {
    fn default() -> Self {
        Self {
            accept_confidence: 0.7,
            accept_lost_fraction: 0.02,
            accept_depth_residual_mm: 6.0,
            accept_jitter_m_s2: 60.0,
            accept_jumps: 0,
            jump_speed_m_s: 2.0,
            jump_ratio: 3.0,
            reject_confidence: 0.45,
            reject_lost_fraction: 0.2,
        }
    }
}

impl QcThresholds {
    /// Checks every field; the error names the one out of range.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        let fractions = [
            ("qc.accept_confidence", self.accept_confidence),
            ("qc.accept_lost_fraction", self.accept_lost_fraction),
            ("qc.reject_confidence", self.reject_confidence),
            ("qc.reject_lost_fraction", self.reject_lost_fraction),
        ];
        for (field, value) in fractions {
            if !(0.0..=1.0).contains(&value) {
                return Err(PerceptionError::Config {
                    field,
                    value: value.to_string(),
                    reason: "must be a fraction in [0, 1]",
                });
            }
        }
        for (field, value) in [
            ("qc.accept_depth_residual_mm", self.accept_depth_residual_mm),
            ("qc.accept_jitter_m_s2", self.accept_jitter_m_s2),
            ("qc.jump_speed_m_s", self.jump_speed_m_s),
        ] {
            if value.is_nan() || value <= 0.0 {
                return Err(PerceptionError::Config {
                    field,
                    value: value.to_string(),
                    reason: "must be positive",
                });
            }
        }
        if self.jump_ratio.is_nan() || self.jump_ratio < 1.0 {
            return Err(PerceptionError::Config {
                field: "qc.jump_ratio",
                value: self.jump_ratio.to_string(),
                reason: "must be at least 1",
            });
        }
        if self.reject_confidence > self.accept_confidence {
            return Err(PerceptionError::Config {
                field: "qc.reject_confidence",
                value: self.reject_confidence.to_string(),
                reason: "must not exceed qc.accept_confidence",
            });
        }
        Ok(())
    }

    /// The decision for a clip and the reason, in words.
    pub fn decide(&self, q: &ClipQuality) -> (Verification, String) {
        let mut reject = Vec::new();
        if q.mean_confidence < self.reject_confidence {
            reject.push(format!(
                "confidence {:.2} < {:.2}",
                q.mean_confidence, self.reject_confidence
            ));
        }
        if q.lost_fraction > self.reject_lost_fraction {
            reject.push(format!(
                "lost on {:.0}% of frames > {:.0}%",
                100.0 * q.lost_fraction,
                100.0 * self.reject_lost_fraction
            ));
        }
        if !reject.is_empty() {
            return (Verification::Rejected, format!("auto: {}", reject.join("; ")));
        }
        let mut review = Vec::new();
        if q.mean_confidence < self.accept_confidence {
            review.push(format!(
                "confidence {:.2} < {:.2}",
                q.mean_confidence, self.accept_confidence
            ));
        }
        if q.lost_fraction > self.accept_lost_fraction {
            review.push(format!("lost on {:.1}% of frames", 100.0 * q.lost_fraction));
        }
        if q.median_depth_residual_mm > self.accept_depth_residual_mm {
            review.push(format!("depth residual {:.1} mm", q.median_depth_residual_mm));
        }
        if q.p95_jitter_m_s2 > self.accept_jitter_m_s2 {
            review.push(format!("jitter {:.0} m/s²", q.p95_jitter_m_s2));
        }
        if q.jumps > self.accept_jumps {
            review.push(format!(
                "the pose jumped on {} frames (faster than {:.1} m/s)",
                q.jumps, self.jump_speed_m_s
            ));
        }
        if review.is_empty() {
            (
                Verification::Accepted,
                format!(
                    "auto: confidence {:.2}, lost {:.1}%, residual {:.1} mm",
                    q.mean_confidence,
                    100.0 * q.lost_fraction,
                    q.median_depth_residual_mm
                ),
            )
        } else {
            (Verification::NeedsReview, format!("auto: {}", review.join("; ")))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clip(confidence: f64, lost: f64) -> ClipQuality {
        ClipQuality {
            frames: 100,
            mean_confidence: confidence,
            median_mask_iou: 0.8,
            median_depth_residual_mm: 2.0,
            lost_fraction: lost,
            reregistrations: 0,
            p95_jitter_m_s2: 5.0,
            jumps: 0,
        }
    }

    #[test]
    fn decisions_follow_the_thresholds() {
        let t = QcThresholds::default();
        t.validate().unwrap();
        assert_eq!(t.decide(&clip(0.9, 0.0)).0, Verification::Accepted);
        assert_eq!(t.decide(&clip(0.6, 0.0)).0, Verification::NeedsReview);
        let (status, why) = t.decide(&clip(0.9, 0.5));
        assert_eq!(status, Verification::Rejected);
        assert!(why.contains("lost on 50%"), "{why}");
        assert_eq!(t.decide(&clip(0.2, 0.0)).0, Verification::Rejected);
        let (status, why) = t.decide(&ClipQuality {
            jumps: 2,
            ..clip(0.9, 0.0)
        });
        assert_eq!(status, Verification::NeedsReview);
        assert!(why.contains("jumped on 2 frames"), "{why}");
    }

    /// Centroid positions (x only, m) at 30 fps turned into poses whose centroid is there; the
    /// centroid sits 10 cm along the tool's x axis and every pose is turned about z as it goes,
    /// so a jump must be found at the centroid, not at the origin.
    fn jumps_of(xs: &[f64]) -> Vec<usize> {
        let centroid = Point3::new(0.1, 0.0, 0.0);
        let poses: Vec<Pose> = xs
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                let turn = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), 0.05 * i as f64);
                Pose::from_parts(nalgebra::Vector3::new(x, 0.0, 0.0) - turn * centroid.coords, turn)
            })
            .collect();
        let mut q = vec![FrameQuality::default(); poses.len()];
        fill_jumps(&poses, &centroid, 1.0 / 30.0, &QcThresholds::default(), &mut q);
        let jumps: Vec<usize> = q
            .iter()
            .enumerate()
            .filter(|(_, f)| f.jump > 0.5)
            .map(|(i, _)| i)
            .collect();
        assert_eq!(ClipQuality::of(&q).jumps, jumps.len());
        jumps
    }

    #[test]
    fn a_hard_swing_is_not_a_jump_and_a_leap_away_and_back_is() {
        // A hammer blow: still, a few frames up to 5 m/s (17 cm a frame), stopped dead at the
        // nail, still again.
        let mut swing = vec![0.0; 5];
        for step in [0.02, 0.08, 0.17, 0.17, 0.1] {
            swing.push(swing.last().unwrap() + step);
        }
        swing.extend([*swing.last().unwrap(); 5]);
        assert_eq!(jumps_of(&swing), Vec::<usize>::new());
        // Slow motion with a stretch of three frames 40 cm off: the leap there and the leap back.
        let mut stretch: Vec<f64> = (0..12).map(|i| 0.005 * i as f64).collect();
        for x in &mut stretch[5..8] {
            *x += 0.4;
        }
        assert_eq!(jumps_of(&stretch), vec![5, 8]);
        // One frame 30 cm off.
        let mut spike: Vec<f64> = (0..12).map(|i| 0.005 * i as f64).collect();
        spike[6] += 0.3;
        assert_eq!(jumps_of(&spike), vec![6]);
        // The speed is the centroid's: 0.005 m a frame at 30 fps.
        let centroid = Point3::new(0.1, 0.0, 0.0);
        let poses: Vec<Pose> = (0..3)
            .map(|i| Pose::from_translation(0.005 * i as f64, 0.0, 0.0))
            .collect();
        let mut q = vec![FrameQuality::default(); 3];
        fill_jumps(&poses, &centroid, 1.0 / 30.0, &QcThresholds::default(), &mut q);
        assert_eq!(q[0].speed_m_s, 0.0);
        assert!((q[2].speed_m_s - 0.15).abs() < 1e-9, "{}", q[2].speed_m_s);
    }

    #[test]
    fn bad_thresholds_name_the_field() {
        let t = QcThresholds {
            accept_lost_fraction: 2.0,
            ..QcThresholds::default()
        };
        assert!(
            t.validate()
                .unwrap_err()
                .to_string()
                .contains("qc.accept_lost_fraction")
        );
        let t = QcThresholds {
            jump_ratio: 0.5,
            ..QcThresholds::default()
        };
        assert!(t.validate().unwrap_err().to_string().contains("qc.jump_ratio"));
    }

    #[test]
    fn jitter_is_zero_for_constant_velocity_and_not_for_a_jump() {
        let poses: Vec<Pose> = (0..5)
            .map(|i| Pose::from_translation(0.01 * i as f64, 0.0, 0.0))
            .collect();
        let mut q = vec![FrameQuality::default(); 5];
        fill_jitter(&poses, 1.0 / 30.0, &mut q);
        assert!(q.iter().all(|f| f.jitter_m_s2 < 1e-9));
        let mut jumpy = poses.clone();
        jumpy[2] = Pose::from_translation(0.05, 0.0, 0.0);
        fill_jitter(&jumpy, 1.0 / 30.0, &mut q);
        assert!(q[2].jitter_m_s2 > 10.0, "{}", q[2].jitter_m_s2);
        let summary = ClipQuality::of(&q);
        assert_eq!(summary.frames, 5);
    }
}
