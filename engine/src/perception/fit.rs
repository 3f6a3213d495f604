//! The mesh stage's fit of a template to the footage: the tool in a clip is rarely the library's
//! template at its exact size (a longer hammer, a smaller cup), and a model of the wrong size is
//! tracked with a bias (ICP slides it to split the difference). After a first tracking pass,
//! [`fit_scale`] finds the one scale factor (about the tool frame's origin) that best explains the
//! depth seen on the tool over its confidently tracked frames; the pipeline then tracks the clip
//! again with the scaled template (`[mesh] fit_scale`, `p2pt pipeline run --fit-scale`).
//!
//! The fit scores candidate scales with the tracker itself (see [`fit_scale`]): render-and-compare
//! penalises a model too large (the camera sees through where it would be) and one too small
//! (the observed surface carries on past its outline).

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::PerceptionError;
use super::clip::Observation;
use super::mesh::ToolModel;
use super::segment::Mask;
use super::track::{Tracker, TrackerConfig};
use crate::episode::Intrinsics;
use crate::pose::Pose;

/// Settings of the mesh stage's fit (`[mesh]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MeshFitConfig {
    /// Fit the template's scale to the clip's depth and track again with it (clips with depth
    /// only; a user mesh is taken at its stated size).
    pub fit_scale: bool,
    /// Frames tracked at least this confidently are used.
    pub min_confidence: f64,
    /// At most this many of them, evenly spaced.
    pub frames: usize,
    /// Scales outside this range are refused (the template stays as it is).
    pub scale_range: [f64; 2],
    /// A fitted scale within this fraction of 1 leaves the template as it is (no second pass).
    pub min_change: f64,
    /// With a mesh model (`--mesh-model`): of the first this many frames, the one with the most
    /// tool pixels is the one the model reconstructs the tool from.
    pub model_frames: usize,
}

impl Default for MeshFitConfig {
    fn default() -> Self {
        Self {
            fit_scale: false,
            min_confidence: 0.45,
            frames: 12,
            scale_range: [0.6, 1.6],
            min_change: 0.03,
            model_frames: 30,
        }
    }
}

impl MeshFitConfig {
    /// Checks the ranges; the error names the field.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        let bad = |field, value: String, reason| Err(PerceptionError::Config { field, value, reason });
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return bad(
                "mesh.min_confidence",
                self.min_confidence.to_string(),
                "must be in [0, 1]",
            );
        }
        if self.frames == 0 {
            return bad("mesh.frames", "0".into(), "must be at least 1");
        }
        if self.model_frames == 0 {
            return bad("mesh.model_frames", "0".into(), "must be at least 1");
        }
        let [lo, hi] = self.scale_range;
        if !(lo > 0.0 && lo < 1.0 && hi > 1.0 && hi.is_finite()) {
            return bad(
                "mesh.scale_range",
                format!("{:?}", self.scale_range),
                "must be [a, b] with 0 < a < 1 < b",
            );
        }
        if !(0.0..0.5).contains(&self.min_change) {
            return bad("mesh.min_change", self.min_change.to_string(), "must be in [0, 0.5)");
        }
        Ok(())
    }
}

/// What [`fit_scale`] found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScaleFit {
    /// The scale factor of the template (about its frame's origin).
    pub scale: f64,
    /// Frames used.
    pub frames: usize,
    /// Mean render-and-compare score of those frames with the template as it is.
    pub score_before: f64,
    /// The same with the template at `scale`.
    pub score_after: f64,
}

/// Fits the scale of `tool` to `frames` (their depth and candidate masks `candidates`) around
/// the first pass's poses `camera_from_tool` and their `confidence`; `track` is that pass's
/// tracker settings. `None` (the template is then kept) when no frame was tracked confidently,
/// when even the best scale scores below zero (the first pass's poses contradict the depth more
/// than they explain it: a pose on the hand says nothing of the tool's size, and a smaller model
/// would only contradict less), or when the best scale lies within a coarse step of the range's
/// ends (no optimum inside it).
///
/// Each candidate scale is scored on every chosen frame by the tracker itself: the template
/// scaled about its centre (so that a pose right for one size is nearly right for the others),
/// one tracking step from the first pass's pose, and the render-and-compare score at the end —
/// which falls for a model too large (the camera sees through where it would be) and for one too
/// small (the observed surface carries on past its outline). A coarse search in steps of 4%
/// over `scale_range`, then 1% steps about the best.
#[allow(clippy::too_many_arguments)]
pub fn fit_scale(
    frames: &[Observation],
    intrinsics: &Intrinsics,
    tool: &ToolModel,
    camera_from_tool: &[Pose],
    confidence: &[f64],
    candidates: &[Mask],
    track: &TrackerConfig,
    config: &MeshFitConfig,
) -> Result<Option<ScaleFit>, PerceptionError> {
    config.validate()?;
    let n = camera_from_tool
        .len()
        .min(confidence.len())
        .min(candidates.len())
        .min(frames.len());
    let good: Vec<usize> = (0..n)
        .filter(|&i| confidence[i] >= config.min_confidence && frames[i].depth.is_some())
        .collect();
    if good.is_empty() {
        return Ok(None);
    }
    let take = config.frames.min(good.len());
    let chosen: Vec<usize> = (0..take).map(|k| good[k * good.len() / take]).collect();
    let centre = tool.mesh.bounds().map_or(Vector3::zeros(), |b| b.center().coords);
    let mut track = track.clone();
    track.lost_confidence = 0.0;
    let evaluate = |s: f64| -> Result<f64, PerceptionError> {
        let model = scaled(tool, s);
        // Scaled about the centre: the origin-scaled model moved back by (1 − s)·centre.
        let shift = (1.0 - s) * centre;
        let recentre = Pose::from_translation(shift.x, shift.y, shift.z);
        let mut tracker = Tracker::new(&model, intrinsics, track.clone())?;
        let mut total = 0.0;
        for &i in &chosen {
            tracker.start_from(camera_from_tool[i] * recentre);
            // A few steps on the frame: the first pass's pose is biased by the wrong size.
            tracker.step(&frames[i], &candidates[i])?;
            tracker.step(&frames[i], &candidates[i])?;
            let c = tracker.step(&frames[i], &candidates[i])?.comparison;
            total += c.score();
        }
        Ok(total / chosen.len() as f64)
    };
    let [lo, hi] = config.scale_range;
    let mut best = (1.0, evaluate(1.0)?);
    let before = best.1;
    let coarse = 1.04f64;
    let steps = ((hi / lo).ln() / coarse.ln()).ceil() as i32;
    for k in 0..=steps {
        let s = lo * coarse.powi(k);
        if s > hi || (s - 1.0).abs() < 1e-9 {
            continue;
        }
        let score = evaluate(s)?;
        if score > best.1 {
            best = (s, score);
        }
    }
    let around = best.0;
    for k in -3..=3 {
        let s = around * 1.01f64.powi(k);
        if k == 0 || !(lo..=hi).contains(&s) {
            continue;
        }
        let score = evaluate(s)?;
        if score > best.1 {
            best = (s, score);
        }
    }
    if best.1 <= 0.0 || best.0 < lo * coarse || best.0 > hi / coarse {
        // Even the best size contradicts the depth more than it explains it (the first pass's
        // poses are on a hand or a forearm: they say nothing of the tool's size, and a smaller
        // model only contradicts less), or there is no optimum inside the range.
        return Ok(None);
    }
    Ok(Some(ScaleFit {
        scale: best.0,
        frames: chosen.len(),
        score_before: before,
        score_after: best.1,
    }))
}

/// `tool` scaled by `s` about its frame's origin, its symmetries with it.
pub fn scaled(tool: &ToolModel, s: f64) -> ToolModel {
    let mut out = tool.clone();
    for v in &mut out.mesh.vertices {
        *v = Point3::from(v.coords * s);
    }
    for c in &mut out.symmetry.continuous {
        c.offset = c.offset.map(|x| x * s);
    }
    for d in &mut out.symmetry.discrete {
        *d = Pose::from_parts(d.translation() * s, d.rotation());
    }
    out.origin = format!("{} × {s:.3}", tool.origin);
    out
}
