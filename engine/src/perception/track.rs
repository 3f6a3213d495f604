//! Track: the tool's pose in every frame, by render-and-compare against the observed depth.
//!
//! - **Registration** (first frame, or after a lost track; no initial guess): rotation
//!   hypotheses — [`TrackerConfig::views`] viewpoints on a Fibonacci sphere times
//!   [`TrackerConfig::in_plane`] rotations about the optical axis (FoundationPose samples
//!   42 × 6 = 252 the same way) — placed at seed points of the candidate mask, each refined by a
//!   few point-to-plane ICP steps (nearest observed point; a model point with an observation
//!   well in front of it at its pixel, the hand holding the tool, is skipped: its nearest point
//!   would be the hand's); the best ones are rendered, refined further and scored by
//!   render-and-compare (with [`TrackerConfig::flip_top`], the best few also turned half a turn
//!   about each principal axis of the mesh); the best score wins. A re-registration during a
//!   track refines the tracked pose alongside its best hypotheses, so a track that is nearly
//!   right competes on equal terms with poses found afresh.
//! - **Tracking**: from the previous pose (and with `motion_guess` from that pose moved on by the
//!   last frame's translation, the better-ranked refinement kept), point-to-plane ICP with
//!   projective data association (each visible model point meets the observed point at its
//!   pixel; an observation farther in front of the model point than the occluder threshold,
//!   `occluder_m` or `occluder_gate_fraction` of the gate, is an occluder, e.g. the hand, and is
//!   skipped; with `tight_occluder_m` every start is refined under that fixed threshold too, and
//!   the better-ranked refinement kept), visibility from a
//!   render of the model at the current estimate, Geman–McClure weights, a shrinking association
//!   gate. A contour term joins it: the model's outline points (visible, surface seen edge-on)
//!   are pulled onto the observed outline through a distance transform of the candidate mask's
//!   boundary pixels. Depth alone cannot hold a flat tool that slides in its own plane; its
//!   outline can.
//! - **Ranking**: a hypothesis that explains fewer than 20 pixels, or under a tenth of what it
//!   renders, ranks below every hypothesis that does not ([`Comparison::rank`]).
//! - **Scoring** ([`Comparison`]): the model rendered at the pose against the observed depth,
//!   pixel by pixel: matched, occluded (something in front, e.g. the hand), unknown (no depth),
//!   or a violation (the observation sees *through* where the model would be).
//! - **Symmetry**: for a tool with a continuous symmetry axis, the ICP update has its spin about
//!   that axis removed (it is unobservable, so it would only drift), and after a
//!   re-registration the pose is the symmetric equivalent closest to the last one: spin about a
//!   symmetry axis never jitters the output.
//!
//! Depth is needed; RGB-only tracking (silhouette and edge alignment) is not built yet.

use nalgebra::{Matrix6, Point3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::episode::Intrinsics;
use crate::mesh::SurfaceSample;
use crate::pose::Pose;
use crate::render::{Camera, Frame, ObjectId, Renderer, Scene};

use super::PerceptionError;
use super::clip::Observation;
use super::hypothesis::{
    CropWindow, HypothesisModels, OBSERVED_CHANNELS, PoseCrop, PoseRefiner, PoseScorer, RENDERED_CHANNELS, crop,
};
use super::mesh::ToolModel;
use super::segment::{Mask, back_project};

/// Registration finalists and anchor hypotheses nearer than this (m, mean surface distance) are one.
const DISTINCT_M: f64 = 0.02;

/// Settings of the [`Tracker`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Surface points sampled on the model (its visible ones drive ICP).
    pub model_points: usize,
    /// Most visible points used per ICP step.
    pub max_points: usize,
    /// ICP steps per frame while tracking.
    pub track_iterations: usize,
    /// Association gate of the first ICP step and of the last (m); it shrinks in between.
    pub gate_m: [f64; 2],
    /// Scale of the robust (Geman–McClure) kernel of the residuals (m); at least a quarter of
    /// the current gate is used.
    pub huber_m: f64,
    /// Render-and-compare: observed and rendered depth agree within this (m).
    pub match_tolerance_m: f64,
    /// Render-and-compare: each matched pixel counts toward [`Comparison::explained`] by a
    /// Gaussian of its depth residual with this standard deviation (m; 0 counts every matched
    /// pixel fully). A tool laid along a forearm matches within the tolerance but 2–3 mm off
    /// everywhere; the tool where it is matches to the sensor's noise. Set it near the depth
    /// camera's noise at the working distance, not below.
    pub match_sigma_m: f64,
    /// Below this confidence the track is lost and the frame is registered afresh.
    pub lost_confidence: f64,
    /// Registration viewpoints (Fibonacci sphere).
    pub views: usize,
    /// Registration rotations about the optical axis per viewpoint.
    pub in_plane: usize,
    /// Registration seed points in the candidate mask.
    pub seeds: usize,
    /// Registration seeds lie at least this far apart (m), or a third of the tool's diameter if
    /// that is less. A hypothesis converges only from within the coarse gate of the truth, so on
    /// a large mask (arm, hand and a long tool) seeds a third of a 35 cm ladle apart miss it.
    pub seed_spacing_m: f64,
    /// Coarse ICP steps per registration hypothesis.
    pub coarse_iterations: usize,
    /// Registration hypotheses rendered, refined and scored in full.
    pub refine_top: usize,
    /// Of those, the best refined further before the winner is chosen.
    pub finalists: usize,
    /// After a re-registration that did not recover the track, frames to wait before the next.
    pub retry_after_frames: usize,
    /// Evenly spaced frames of a clip registered to choose the one the track starts from.
    pub anchor_frames: usize,
    /// Of each anchor frame's registration, this many of its best distinct poses (at least 2 cm
    /// apart) are followed as anchor tracks: a frame where a wrong pose outranks the truth by a
    /// little still starts a track from the truth, and the whole clip decides between them.
    pub anchor_hypotheses: usize,
    /// Weight of the contour term in ICP (0 turns it off): the model's outline points are
    /// pulled onto the observed outline (depth edges), which point-to-plane alone cannot do for
    /// a flat tool sliding in its own plane.
    pub edge_weight: f64,
    /// Follow every anchor frame's registration through the whole clip as well (tracking only,
    /// no re-registration) and choose, frame by frame, among those tracks and the main one
    /// ([`select_tracks`]); `false` keeps the main track alone.
    pub anchor_tracks: bool,
    /// What a switch between two tracks that disagree costs in that choice, in frames of the
    /// frame's best rank: tracks 2 cm or more apart pay it in full, nearer ones in proportion.
    pub switch_cost: f64,
    /// Start each tracked frame from the motion guess as well ([`constant_motion`]: the last
    /// pose moved on by the last frame's translation), keeping the better-ranked refinement.
    pub motion_guess: bool,
    /// A model point whose pixel shows something more than this in front of it (m) is hidden
    /// (a finger on the handle) and has no partner in ICP; nearer, the observation is taken for
    /// its own surface a little off. At least `occluder_gate_fraction` of the current gate.
    pub occluder_m: f64,
    /// The occluder threshold's share of the current association gate (0: `occluder_m` alone).
    /// Before 2026-12-24 the threshold was half the gate, at least 1 cm: fingers wrapped round a
    /// handle lie nearer than that and pulled the model onto the hand.
    pub occluder_gate_fraction: f64,
    /// Also refine every tracked frame with this fixed occluder threshold (m, no share of the
    /// gate) and keep the better-ranked of the two refinements; 0 turns it off. The loose rule
    /// above keeps hold of a tool that moved toward the camera but lets fingers wrapped round a
    /// handle pass for its surface (a knife pulled 9 mm onto the hand from its true pose); a
    /// tight one holds the handle to the millimetre but lets a track run off when too few points
    /// are left. Render-and-compare tells which went wrong, frame by frame. 6.5 mm by default
    /// since 2026-12-25 (off before): it won on every whole-pipeline set it was run on.
    pub tight_occluder_m: f64,
    /// The held-tool prior (1 turns it off): a matched pixel counts toward the rank by how far
    /// along the observed surface it lies from the image border, relative to the farthest pixel
    /// of that surface, but at least this much. A hand-held tool is at the far end of the arm
    /// that enters the picture; a tool laid along the forearm or the sleeve is not. Surfaces
    /// that do not reach the border (a tool on the table) count in full.
    pub border_floor: f64,
    /// The best this many registration hypotheses (after their first refinement) are also tried
    /// turned half a turn about each of the mesh's principal axes through its centroid, each
    /// refined and ranked with the others (0 turns it off). A knife whose handle is in the hand
    /// shows little more than its blade, and a blade fits the place the wrong way round as well
    /// as the right one: the coarse search seldom holds both. 4 by default since 2026-12-25 (off
    /// before): on the held-out seed-7 clips it raised the ADD-S AUC from 0.832 to 0.869.
    pub flip_top: usize,
    /// Choosing among anchor tracks, a step of the tool's centroid faster than `leap_m_s`
    /// between consecutive frames costs this many frames of best rank, within a track as
    /// between two (0 turns it off). A hand moves a tool smoothly; a track that leaps onto the
    /// forearm and back after a re-registration does not. 5 by default since 2026-12-25 (off
    /// before).
    pub leap_cost: f64,
    /// The speed above which a step is a leap (m/s).
    pub leap_m_s: f64,
    /// With model-backed hypothesis stages (`--refiner-model`, `--scorer-model`,
    /// [`super::hypothesis`]): the side of the crops they see (px).
    pub model_crop_px: usize,
    /// ... and the refiner's steps per registration hypothesis.
    pub model_refine_iterations: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            model_points: 3000,
            max_points: 500,
            track_iterations: 12,
            gate_m: [0.03, 0.008],
            huber_m: 0.004,
            match_tolerance_m: 0.01,
            match_sigma_m: 0.0,
            lost_confidence: 0.4,
            views: 42,
            in_plane: 8,
            seeds: 32,
            seed_spacing_m: 0.05,
            coarse_iterations: 5,
            refine_top: 64,
            finalists: 4,
            retry_after_frames: 10,
            anchor_frames: 6,
            anchor_hypotheses: 1,
            edge_weight: 1.0,
            anchor_tracks: true,
            switch_cost: 2.0,
            motion_guess: false,
            occluder_m: 0.01,
            occluder_gate_fraction: 0.5,
            tight_occluder_m: 0.0065,
            border_floor: 1.0,
            flip_top: 4,
            leap_cost: 5.0,
            leap_m_s: 4.0,
            model_crop_px: 160,
            model_refine_iterations: 4,
        }
    }
}

impl TrackerConfig {
    /// Checks every field; the error names the one out of range.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        let bad = |field, value: String, reason| Err(PerceptionError::Config { field, value, reason });
        if self.model_points < 50 {
            return bad(
                "track.model_points",
                self.model_points.to_string(),
                "must be at least 50",
            );
        }
        if self.max_points < 20 {
            return bad("track.max_points", self.max_points.to_string(), "must be at least 20");
        }
        let [first, last] = self.gate_m;
        if !(last > 0.0 && first >= last && first < 1.0) {
            return bad(
                "track.gate_m",
                format!("{:?}", self.gate_m),
                "must be [first, last] with 1 > first ≥ last > 0",
            );
        }
        if self.huber_m.is_nan() || self.huber_m <= 0.0 {
            return bad("track.huber_m", self.huber_m.to_string(), "must be positive");
        }
        if !(self.match_tolerance_m > 0.0 && self.match_tolerance_m < 0.2) {
            return bad(
                "track.match_tolerance_m",
                self.match_tolerance_m.to_string(),
                "must be in (0, 0.2) m",
            );
        }
        if !(self.match_sigma_m >= 0.0 && self.match_sigma_m <= self.match_tolerance_m) {
            return bad(
                "track.match_sigma_m",
                self.match_sigma_m.to_string(),
                "must be in [0, match_tolerance_m]",
            );
        }
        if !(self.edge_weight >= 0.0 && self.edge_weight <= 100.0) {
            return bad("track.edge_weight", self.edge_weight.to_string(), "must be in [0, 100]");
        }
        if !(self.seed_spacing_m > 0.0 && self.seed_spacing_m <= 1.0) {
            return bad(
                "track.seed_spacing_m",
                self.seed_spacing_m.to_string(),
                "must be in (0, 1] m",
            );
        }
        if !(self.occluder_m > 0.0 && self.occluder_m < 0.2) {
            return bad("track.occluder_m", self.occluder_m.to_string(), "must be in (0, 0.2) m");
        }
        if !(self.tight_occluder_m >= 0.0 && self.tight_occluder_m < 0.2) {
            return bad(
                "track.tight_occluder_m",
                self.tight_occluder_m.to_string(),
                "must be in [0, 0.2) m (0: off)",
            );
        }
        if !(0.0..=1.0).contains(&self.border_floor) {
            return bad(
                "track.border_floor",
                self.border_floor.to_string(),
                "must be in [0, 1] (1: off)",
            );
        }
        if !(0.0..=1.0).contains(&self.occluder_gate_fraction) {
            return bad(
                "track.occluder_gate_fraction",
                self.occluder_gate_fraction.to_string(),
                "must be in [0, 1]",
            );
        }
        if !(self.leap_cost >= 0.0 && self.leap_cost <= 1000.0) {
            return bad(
                "track.leap_cost",
                self.leap_cost.to_string(),
                "must be in [0, 1000] (0: off)",
            );
        }
        if !(self.leap_m_s > 0.0 && self.leap_m_s.is_finite()) {
            return bad("track.leap_m_s", self.leap_m_s.to_string(), "must be positive");
        }
        if !(8..=1024).contains(&self.model_crop_px) {
            return bad(
                "track.model_crop_px",
                self.model_crop_px.to_string(),
                "must be in [8, 1024]",
            );
        }
        if self.model_refine_iterations > 50 {
            return bad(
                "track.model_refine_iterations",
                self.model_refine_iterations.to_string(),
                "must be at most 50",
            );
        }
        if !(self.switch_cost >= 0.0 && self.switch_cost <= 1000.0) {
            return bad(
                "track.switch_cost",
                self.switch_cost.to_string(),
                "must be in [0, 1000]",
            );
        }
        if !(1..=16).contains(&self.anchor_hypotheses) {
            return bad(
                "track.anchor_hypotheses",
                self.anchor_hypotheses.to_string(),
                "must be in 1..=16",
            );
        }
        if !(0.0..1.0).contains(&self.lost_confidence) {
            return bad(
                "track.lost_confidence",
                self.lost_confidence.to_string(),
                "must be in [0, 1)",
            );
        }
        if self.views == 0
            || self.in_plane == 0
            || self.seeds == 0
            || self.refine_top == 0
            || self.finalists == 0
            || self.anchor_frames == 0
        {
            return bad(
                "track.views/in_plane/seeds/refine_top/finalists/anchor_frames",
                format!(
                    "{}/{}/{}/{}/{}/{}",
                    self.views, self.in_plane, self.seeds, self.refine_top, self.finalists, self.anchor_frames
                ),
                "must all be at least 1",
            );
        }
        Ok(())
    }
}

/// The model rendered at a pose against the observed depth (counts of rendered pixels).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Comparison {
    /// Pixels the model covers.
    pub rendered: usize,
    /// Observed depth within the tolerance of the model's.
    pub matched: usize,
    /// Something in front of the model (a hand, a prop).
    pub occluded: usize,
    /// The observation sees farther than the model's surface: the model would be in free space.
    pub violations: usize,
    /// No observed depth.
    pub unknown: usize,
    /// Median |observed − rendered| over matched and violating pixels, each capped at 5 cm (m).
    pub depth_residual_m: f64,
    /// Silhouette boundary pixels where the observed surface ends too (a depth edge, or
    /// something in front): the model's outline lies on an object's outline.
    pub edges: usize,
    /// Silhouette boundary pixels where the observed surface carries on at the model's depth:
    /// the model lies *on* a larger surface (a forearm, a table) rather than being the object.
    pub continued: usize,
    /// Matched pixels weighted by how much of their observed segment (a patch of one colour
    /// and continuous depth) the model covers — a model lying on part of a larger patch (the
    /// sleeve of a forearm) explains little of it — and by how closely each matches
    /// ([`TrackerConfig::match_sigma_m`]).
    pub explained: f64,
}

/// What the re-registration policy needs of a tracker's score.
pub(crate) trait Score {
    /// In `[0, 1]`; below the tracker's `lost_confidence` the track is lost.
    fn confidence(&self) -> f64;
    /// For choosing among poses.
    fn rank(&self) -> f64;
}

impl Score for Comparison {
    fn confidence(&self) -> f64 {
        Comparison::confidence(self)
    }

    fn rank(&self) -> f64 {
        Comparison::rank(self)
    }
}

/// Whether a tracked frame calls for a re-registration now: not registered already, confidence
/// below `lost_below`, and no wait left after a failed one (the wait is counted down here).
pub(crate) fn reregister_now(cooldown: &mut usize, registered: bool, confidence: f64, lost_below: f64) -> bool {
    *cooldown = cooldown.saturating_sub(1);
    !registered && confidence < lost_below && *cooldown == 0
}

/// The better-ranked of the tracked pose and a re-registration's (`true` when the latter), and
/// when even that is lost, a wait of `retry` frames before the next try: track on rather than
/// register every frame.
pub(crate) fn keep_better<S: Score>(
    tracked: (Pose, S),
    again: (Pose, S),
    cooldown: &mut usize,
    lost_below: f64,
    retry: usize,
) -> (Pose, S, bool) {
    let (pose, score, registered) = if again.1.rank() > tracked.1.rank() {
        (again.0, again.1, true)
    } else {
        (tracked.0, tracked.1, false)
    };
    if score.confidence() < lost_below {
        *cooldown = retry;
    }
    (pose, score, registered)
}

impl Comparison {
    /// Confidence in `[0, 1]`: matched pixels over the pixels that could have matched (occluded
    /// ones count a quarter, unknown ones half), times the share of the outline that lies on a
    /// depth edge.
    pub fn confidence(&self) -> f64 {
        let denominator =
            self.matched as f64 + self.violations as f64 + 0.25 * self.occluded as f64 + 0.5 * self.unknown as f64;
        if denominator <= 0.0 {
            return 0.0;
        }
        self.matched as f64 / denominator * self.edge_fraction()
    }

    /// Boundary pixels on a depth edge over all boundary pixels (1 without a boundary).
    pub fn edge_fraction(&self) -> f64 {
        let n = self.edges + self.continued;
        if n == 0 { 1.0 } else { self.edges as f64 / n as f64 }
    }

    /// Ranking score of registration hypotheses: [`Comparison::explained`], minus twice the violations,
    /// minus three times the outline pixels where the observed surface carries on.
    pub fn score(&self) -> f64 {
        self.explained - 2.0 * self.violations as f64 - 0.05 * self.occluded as f64 - 3.0 * self.continued as f64
    }

    /// [`Comparison::score`] for choosing among poses, with every pose that explains next to
    /// nothing (fewer than 20 matched pixels, or under a tenth of what it covers) ranked below
    /// every pose that does: a model pushed behind the table or out of the image has no
    /// violations, so its plain score beats a near miss's.
    pub fn rank(&self) -> f64 {
        if self.matched < 20 || self.matched * 10 < self.rendered {
            self.score() - 1e9
        } else {
            self.score()
        }
    }

    /// Matched pixels over matched and violating ones.
    pub fn inlier_fraction(&self) -> f64 {
        let n = self.matched + self.violations;
        if n == 0 { 0.0 } else { self.matched as f64 / n as f64 }
    }
}

/// The tracker's result for one frame.
#[derive(Debug, Clone)]
pub struct FrameEstimate {
    /// The tool in the camera's optical frame.
    pub camera_from_tool: Pose,
    /// Render-and-compare at that pose.
    pub comparison: Comparison,
    /// [`Comparison::confidence`].
    pub confidence: f64,
    /// The track was lost on this frame (even re-registration found no good pose).
    pub lost: bool,
    /// The pose came from a registration (first frame or after a loss), not from tracking.
    pub registered: bool,
    /// The tool's visible silhouette at the pose: rendered pixels the observation agrees with.
    pub visible: Mask,
    /// All pixels the model covers at the pose (occluded ones included).
    pub silhouette: Mask,
}

/// The observed frame cut into patches of one colour and continuous depth (4-connected
/// candidate pixels whose neighbours differ by at most 14 levels per channel and 8 mm).
#[derive(Debug, Clone, Default)]
struct Segments {
    /// Segment per pixel (`u32::MAX`: none).
    id: Vec<u32>,
    /// Pixels per segment.
    size: Vec<usize>,
}

impl Segments {
    fn of(frame: &Observation, candidates: &Mask, w: usize, h: usize) -> Segments {
        let n = w * h;
        let mut parent: Vec<u32> = (0..n as u32).collect();
        fn find(parent: &mut [u32], mut i: u32) -> u32 {
            while parent[i as usize] != i {
                let next = parent[parent[i as usize] as usize];
                parent[i as usize] = next;
                i = next;
            }
            i
        }
        let usable = |u: usize, v: usize| candidates.get(u, v) && frame.depth_at(w, u, v).is_some();
        let similar = |a: usize, b: usize| {
            let (ca, cb) = (frame.rgb[a], frame.rgb[b]);
            let colour = (0..3).all(|c| ca[c].abs_diff(cb[c]) <= 14);
            let depth = match &frame.depth {
                Some(d) => (d[a] - d[b]).abs() <= 0.008,
                None => false,
            };
            colour && depth
        };
        for v in 0..h {
            for u in 0..w {
                if !usable(u, v) {
                    continue;
                }
                let i = v * w + u;
                for j in [
                    (u + 1 < w && usable(u + 1, v)).then(|| i + 1),
                    (v + 1 < h && usable(u, v + 1)).then(|| i + w),
                ]
                .into_iter()
                .flatten()
                {
                    if similar(i, j) {
                        let (a, b) = (find(&mut parent, i as u32), find(&mut parent, j as u32));
                        if a != b {
                            parent[a.max(b) as usize] = a.min(b);
                        }
                    }
                }
            }
        }
        let mut id = vec![u32::MAX; n];
        let mut label = vec![u32::MAX; n];
        let mut size = Vec::new();
        for v in 0..h {
            for u in 0..w {
                if !usable(u, v) {
                    continue;
                }
                let i = v * w + u;
                let root = find(&mut parent, i as u32) as usize;
                if label[root] == u32::MAX {
                    label[root] = size.len() as u32;
                    size.push(0);
                }
                id[i] = label[root];
                size[label[root] as usize] += 1;
            }
        }
        Segments { id, size }
    }
}

/// The held-tool prior of every pixel (see [`TrackerConfig::border_floor`]): candidate pixels
/// with depth are joined to their 4-neighbours on a continuous surface (depth within 3 cm); on
/// each surface that reaches the image border, a pixel's weight is its breadth-first distance
/// from the border over the surface's largest, at least `floor`; elsewhere 1.
fn border_reach(frame: &Observation, candidates: &Mask, w: usize, h: usize, floor: f32) -> Vec<f32> {
    const UNSEEN: u32 = u32::MAX;
    let n = w * h;
    // Depth of every usable pixel (a candidate with a reading), 0 elsewhere.
    let z: Vec<f32> = (0..n)
        .map(|i| match frame.depth_at(w, i % w, i / w) {
            Some(d) if candidates.data.get(i).copied().unwrap_or(false) => d,
            _ => 0.0,
        })
        .collect();
    let joined = |a: usize, b: usize| z[b] > 0.0 && (z[a] - z[b]).abs() <= 0.03;
    let neighbours = |i: usize| {
        let (u, v) = (i % w, i / w);
        [
            (u > 0).then(|| i - 1),
            (u + 1 < w).then(|| i + 1),
            (v > 0).then(|| i - w),
            (v + 1 < h).then(|| i + w),
        ]
    };
    // Breadth-first from every usable border pixel at once; each pixel reached remembers the
    // border pixel its surface was entered from.
    let mut distance = vec![UNSEEN; n];
    let mut source = vec![UNSEEN; n];
    let mut queue = std::collections::VecDeque::new();
    let border = (0..w)
        .flat_map(|u| [u, (h - 1) * w + u])
        .chain((1..h.saturating_sub(1)).flat_map(|v| [v * w, v * w + w - 1]));
    for i in border {
        if z[i] > 0.0 && distance[i] == UNSEEN {
            distance[i] = 0;
            source[i] = i as u32;
            queue.push_back(i);
        }
    }
    if queue.is_empty() {
        return vec![1.0; n];
    }
    while let Some(i) = queue.pop_front() {
        for j in neighbours(i).into_iter().flatten() {
            if distance[j] == UNSEEN && joined(i, j) {
                distance[j] = distance[i] + 1;
                source[j] = source[i];
                queue.push_back(j);
            }
        }
    }
    // Border pixels of one surface start apart: join them where the pixels they reached meet.
    let mut root: Vec<u32> = (0..n as u32).collect();
    fn find(root: &mut [u32], mut i: u32) -> u32 {
        while root[i as usize] != i {
            let next = root[root[i as usize] as usize];
            root[i as usize] = next;
            i = next;
        }
        i
    }
    for i in 0..n {
        if source[i] == UNSEEN {
            continue;
        }
        // Right and down only: each pair of neighbours once.
        for j in [(i % w + 1 < w).then(|| i + 1), (i / w + 1 < h).then(|| i + w)]
            .into_iter()
            .flatten()
        {
            if source[j] != UNSEEN && source[j] != source[i] && joined(i, j) {
                let (a, b) = (find(&mut root, source[i]), find(&mut root, source[j]));
                if a != b {
                    root[a.max(b) as usize] = a.min(b);
                }
            }
        }
    }
    let mut farthest = vec![0u32; n];
    for i in 0..n {
        if source[i] != UNSEEN {
            let r = find(&mut root, source[i]) as usize;
            farthest[r] = farthest[r].max(distance[i]);
        }
    }
    (0..n)
        .map(|i| {
            if source[i] == UNSEEN {
                return 1.0;
            }
            let r = find(&mut root, source[i]) as usize;
            (distance[i] as f32 / farthest[r].max(1) as f32).max(floor)
        })
        .collect()
}

/// The distance (px) from every pixel to the nearest observed outline pixel: a candidate pixel
/// with depth on the near side of an edge (a 4-neighbour off the candidates, without depth, or
/// farther than the match tolerance). The image border is not an outline.
#[derive(Debug, Clone, Default)]
struct EdgeField {
    width: usize,
    height: usize,
    /// Row-major distances; empty when the frame has no outline pixel.
    distance: Vec<f32>,
}

impl EdgeField {
    fn of(frame: &Observation, candidates: &Mask, w: usize, h: usize, tolerance: f32) -> EdgeField {
        let mut edges = image::GrayImage::new(w as u32, h as u32);
        let mut any = false;
        for v in 0..h {
            for u in 0..w {
                if !candidates.get(u, v) {
                    continue;
                }
                let Some(z) = frame.depth_at(w, u, v) else { continue };
                let outline = [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)].iter().any(|&(du, dv)| {
                    let (nu, nv) = (u as i64 + du, v as i64 + dv);
                    if nu < 0 || nv < 0 || nu >= w as i64 || nv >= h as i64 {
                        return false;
                    }
                    let (nu, nv) = (nu as usize, nv as usize);
                    !candidates.get(nu, nv) || frame.depth_at(w, nu, nv).is_none_or(|n| n > z + tolerance)
                });
                if outline {
                    edges.put_pixel(u as u32, v as u32, image::Luma([255]));
                    any = true;
                }
            }
        }
        if !any {
            return EdgeField::default();
        }
        let squared = imageproc::distance_transform::euclidean_squared_distance_transform(&edges);
        EdgeField {
            width: w,
            height: h,
            distance: squared.pixels().map(|p| p.0[0].sqrt() as f32).collect(),
        }
    }

    /// The distance at `(u, v)` (bilinear) and its gradient (central differences half a pixel
    /// either side); `None` near the border or without an outline.
    fn sample(&self, u: f64, v: f64) -> Option<(f64, f64, f64)> {
        let (w, h) = (self.width as f64, self.height as f64);
        if self.distance.is_empty() || !(u >= 1.0 && v >= 1.0 && u <= w - 2.0 && v <= h - 2.0) {
            return None;
        }
        let at = |u: f64, v: f64| {
            let (u0, v0) = (u.floor(), v.floor());
            let (fu, fv) = (u - u0, v - v0);
            let i = v0 as usize * self.width + u0 as usize;
            let d = |j: usize| f64::from(self.distance.get(j).copied().unwrap_or(0.0));
            (1.0 - fv) * ((1.0 - fu) * d(i) + fu * d(i + 1))
                + fv * ((1.0 - fu) * d(i + self.width) + fu * d(i + self.width + 1))
        };
        Some((
            at(u, v),
            at(u + 0.5, v) - at(u - 0.5, v),
            at(u, v + 0.5) - at(u, v - 0.5),
        ))
    }
}

/// The model as the tracker uses it.
#[derive(Debug, Clone)]
struct Model {
    samples: Vec<SurfaceSample>,
    /// Per registration viewpoint: the indices of the samples facing it, and their centroid.
    views: Vec<(UnitQuaternion<f64>, Vec<usize>, Point3<f64>)>,
    /// Per registration viewpoint: the samples on the outline seen from it (normal across the
    /// view direction).
    rims: Vec<Vec<usize>>,
    symmetries: Symmetries,
    diameter: f64,
    /// Surface area one sample stands for (m²).
    area_per_sample: f64,
    /// Half turns about the principal axes of the samples through their centroid, in the tool
    /// frame ([`TrackerConfig::flip_top`]).
    flips: [Pose; 3],
    /// The centroid of the samples (tool frame) and the farthest sample from it (m): the crops
    /// of the model-backed stages are centred on it and cover it.
    centre: Point3<f64>,
    radius: f64,
}

/// Follows one tool through the frames of one camera. Keep one per clip.
pub struct Tracker {
    config: TrackerConfig,
    intrinsics: Intrinsics,
    model: Model,
    view: ModelView,
    previous: Option<Pose>,
    /// The pose of the frame before `previous` when both were tracked (no registration between
    /// them): with `previous` it gives the motion guess of [`Tracker::step_from`].
    before: Option<Pose>,
    /// Frames to wait before the next re-registration attempt.
    cooldown: usize,
    /// The current frame's segments, for [`Comparison::explained`].
    segments: Segments,
    /// The current frame's outline distances, for the contour term of ICP.
    edges: EdgeField,
    /// The current frame's held-tool prior per pixel ([`TrackerConfig::border_floor`]; empty
    /// when off).
    reach: Vec<f32>,
    /// Model-backed refiner and scorer of the registration's hypotheses (none by default).
    models: HypothesisModels,
}

impl std::fmt::Debug for Tracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tracker").field("config", &self.config).finish()
    }
}

/// The tool's instance id in the trackers' renders.
pub(crate) const TOOL_INSTANCE: u16 = 1;

/// Where an observation in front of a model point stops being its surface and becomes an
/// occluder (the hand): `metres`, or `gate_fraction` of the current association gate if larger.
#[derive(Debug, Clone, Copy)]
struct Occluder {
    metres: f64,
    gate_fraction: f64,
}

impl Occluder {
    /// The threshold (m) at association gate `gate`.
    fn at(&self, gate: f64) -> f64 {
        (self.gate_fraction * gate).max(self.metres)
    }
}

/// How a model point finds its observed partner.
#[derive(Clone, Copy)]
enum Association<'a> {
    /// The observed point at the pixel the model point projects to (fast, a narrow basin).
    Projective,
    /// The nearest observed candidate point in 3D (an R*-tree query; a wide basin).
    Nearest(&'a rstar::RTree<[f64; 3]>),
}

impl Tracker {
    /// A tracker for `tool` seen through `intrinsics`.
    pub fn new(tool: &ToolModel, intrinsics: &Intrinsics, config: TrackerConfig) -> Result<Self, PerceptionError> {
        config.validate()?;
        let mut samples = tool.mesh.sample_surface_with_normals(config.model_points, 7);
        if samples.len() < 50 {
            return Err(PerceptionError::Mesh {
                origin: tool.origin.clone(),
                message: "the mesh has no surface area to sample".into(),
            });
        }
        // A fixed shuffle, so that taking every k-th visible point covers the whole surface.
        interleave(&mut samples);
        let directions = fibonacci_sphere(config.views);
        let rims = directions
            .iter()
            .map(|d| {
                samples
                    .iter()
                    .enumerate()
                    .filter(|(_, s)| s.normal.dot(d).abs() < 0.25)
                    .map(|(i, _)| i)
                    .collect()
            })
            .collect();
        let views = directions
            .into_iter()
            .map(|toward_camera| {
                let r = facing_camera(&toward_camera);
                let facing: Vec<usize> = samples
                    .iter()
                    .enumerate()
                    .filter(|(_, s)| s.normal.dot(&toward_camera) > 0.2)
                    .map(|(i, _)| i)
                    .collect();
                let centroid = facing
                    .iter()
                    .fold(Vector3::zeros(), |acc, &i| acc + samples[i].point.coords)
                    / facing.len().max(1) as f64;
                (r, facing, Point3::from(centroid))
            })
            .collect();
        let area_per_sample = tool.mesh.surface_area() / samples.len().max(1) as f64;
        let flips = half_turns(&samples);
        let centre =
            Point3::from(samples.iter().fold(Vector3::zeros(), |acc, s| acc + s.point.coords) / samples.len() as f64);
        let radius = samples.iter().map(|s| (s.point - centre).norm()).fold(0.0, f64::max);
        super::clip::check_intrinsics(std::path::Path::new("intrinsics"), intrinsics)?;
        Ok(Self {
            config,
            intrinsics: intrinsics.clone(),
            model: Model {
                samples,
                views,
                rims,
                symmetries: Symmetries::of(tool)?,
                diameter: tool.mesh.diameter(),
                area_per_sample,
                flips,
                centre,
                radius,
            },
            view: ModelView::new(tool, intrinsics)?,
            previous: None,
            before: None,
            cooldown: 0,
            segments: Segments::default(),
            edges: EdgeField::default(),
            reach: Vec::new(),
            models: HypothesisModels::default(),
        })
    }

    /// Runs `refiner` and `scorer` on the registration's refined hypotheses from now on
    /// (with the crop size and refiner steps of the tracker's config); `None` for both returns
    /// to the built-in rank alone.
    pub fn set_models(&mut self, refiner: Option<Box<dyn PoseRefiner>>, scorer: Option<Box<dyn PoseScorer>>) {
        self.models = HypothesisModels {
            refiner,
            scorer,
            iterations: self.config.model_refine_iterations,
            crop_px: self.config.model_crop_px,
        };
    }

    /// Forgets the track: the next frame is registered afresh.
    pub fn reset(&mut self) {
        self.previous = None;
        self.before = None;
        self.cooldown = 0;
    }

    /// Continues the track from `camera_from_tool` as if the last frame had ended there.
    pub fn start_from(&mut self, camera_from_tool: Pose) {
        self.previous = Some(camera_from_tool);
        self.before = None;
        self.cooldown = 0;
    }

    /// Its settings.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// The pose of the last frame, if any.
    pub fn previous(&self) -> Option<Pose> {
        self.previous
    }

    /// Estimates the pose in `frame`, whose candidate tool pixels are `candidates`: tracking from
    /// the previous frame, or registration when there is none or the track is lost.
    pub fn step(&mut self, frame: &Observation, candidates: &Mask) -> Result<FrameEstimate, PerceptionError> {
        self.step_from(frame, candidates, &[])
    }

    /// [`Tracker::step`] with more starting points than the previous pose: each of `guesses`
    /// (`camera_from_tool`; say, the previous pose carried along by the gripper that may hold
    /// the tool) is refined as well, and the best-ranked result is kept. Without a previous pose
    /// the frame is registered, the first guess joining the hypotheses refined in full.
    ///
    /// With [`TrackerConfig::motion_guess`] the motion guess is among the starting points once
    /// two frames have been tracked in a row: the previous pose moved on by the translation
    /// between the two frames before ([`constant_motion`]). A tool slid along its own flat face
    /// (a knife slicing) gives point-to-plane ICP nothing to pull on but its outline, which a
    /// few millimetres a frame outrun; from the guess there is little left to pull.
    pub fn step_from(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        guesses: &[Pose],
    ) -> Result<FrameEstimate, PerceptionError> {
        self.prepare(frame, candidates)?;
        let mut registered = false;
        let (mut pose, mut comparison) = match self.previous {
            Some(previous) => self.track_from(frame, candidates, previous, self.before, guesses)?,
            None => {
                registered = true;
                self.register_segmented(frame, candidates, guesses.first().copied())?
            }
        };
        let lost_below = self.config.lost_confidence;
        if reregister_now(&mut self.cooldown, registered, comparison.confidence(), lost_below) {
            let again = self.register_segmented(frame, candidates, Some(pose))?;
            let retry = self.config.retry_after_frames;
            (pose, comparison, registered) =
                keep_better((pose, comparison), again, &mut self.cooldown, lost_below, retry);
        }
        if registered && let Some(previous) = self.previous {
            pose = self.closest_equivalent(&pose, &previous);
        }
        // A registration's pose may lie anywhere: no motion is known across it.
        self.before = if registered { None } else { self.previous };
        self.previous = Some(pose);
        self.estimate_at(frame, pose, comparison, registered)
    }

    /// One tracking step on a prepared frame: refined from `last`, from the motion guess when
    /// `before` is known and [`TrackerConfig::motion_guess`] is on, and from each of `guesses`;
    /// the best-ranked refinement (the earliest of equals).
    fn track_from(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        last: Pose,
        before: Option<Pose>,
        guesses: &[Pose],
    ) -> Result<(Pose, Comparison), PerceptionError> {
        let iterations = self.config.track_iterations;
        let motion = before
            .filter(|_| self.config.motion_guess)
            .map(|before| constant_motion(&before, &last));
        let tight = (self.config.tight_occluder_m > 0.0).then_some(Occluder {
            metres: self.config.tight_occluder_m,
            gate_fraction: 0.0,
        });
        let rules: Vec<Occluder> = std::iter::once(self.occluder()).chain(tight).collect();
        // Every start refined under every rule: the configured one, and the tight one when set.
        // The first, the previous pose under the configured rule, is where the best starts.
        let starts = std::iter::once(last).chain(motion).chain(guesses.iter().copied());
        let tries: Vec<(Pose, Occluder)> = starts
            .flat_map(|start| rules.iter().map(move |&rule| (start, rule)))
            .collect();
        let pose = self.refine(frame, candidates, last, iterations)?;
        let mut best = (pose, self.compare(frame, &pose)?);
        for (start, rule) in tries.into_iter().skip(1) {
            let pose = self.refine_with(frame, candidates, start, iterations, Association::Projective, rule)?;
            let comparison = self.compare(frame, &pose)?;
            if comparison.rank() > best.1.rank() {
                best = (pose, comparison);
            }
        }
        Ok(best)
    }

    /// Checks `frame` and computes its segments and outlines for the steps that follow.
    fn prepare(&mut self, frame: &Observation, candidates: &Mask) -> Result<(), PerceptionError> {
        self.check_frame(frame, candidates)?;
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        self.segments = Segments::of(frame, candidates, w, h);
        self.edges = EdgeField::of(frame, candidates, w, h, self.config.match_tolerance_m as f32);
        self.reach = if self.config.border_floor < 1.0 {
            border_reach(frame, candidates, w, h, self.config.border_floor as f32)
        } else {
            Vec::new()
        };
        Ok(())
    }

    fn check_frame(&self, frame: &Observation, candidates: &Mask) -> Result<(), PerceptionError> {
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        let depth_ok = frame.depth.as_ref().is_some_and(|d| d.len() == w * h);
        if !depth_ok {
            return Err(PerceptionError::Config {
                field: "track",
                value: "render-and-compare".into(),
                reason: "the depth tracker needs depth of the image's size (clips without depth go to the RGB-only tracker)",
            });
        }
        if (candidates.width, candidates.height) != (w, h) || frame.rgb.len() != w * h {
            return Err(PerceptionError::Config {
                field: "track",
                value: format!("{}×{}", candidates.width, candidates.height),
                reason: "the mask and the image must have the intrinsics' size",
            });
        }
        Ok(())
    }

    /// Registration with no initial guess (see the module docs): the best pose and its score.
    pub fn register(&mut self, frame: &Observation, candidates: &Mask) -> Result<(Pose, Comparison), PerceptionError> {
        self.prepare(frame, candidates)?;
        self.register_segmented(frame, candidates, None)
    }

    /// [`Tracker::register`]'s finalists, best first: up to [`TrackerConfig::finalists`] poses
    /// at least 2 cm apart (mean surface distance, symmetry-aware), each refined in full and
    /// scored (with [`TrackerConfig::anchor_hypotheses`] at 1, the best hypotheses are refined
    /// as they come and near-duplicates then merged, so there may be only one). The first is
    /// what [`Tracker::register`] returns.
    pub fn register_hypotheses(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
    ) -> Result<Vec<(Pose, Comparison)>, PerceptionError> {
        self.prepare(frame, candidates)?;
        self.registration_finalists(frame, candidates, None)
    }

    /// [`Tracker::register`] on a frame whose segments are computed; `track`, the tracked pose
    /// of this frame when a track is being re-registered, joins the hypotheses refined in full.
    fn register_segmented(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        track: Option<Pose>,
    ) -> Result<(Pose, Comparison), PerceptionError> {
        match self
            .registration_finalists(frame, candidates, track)?
            .into_iter()
            .next()
        {
            Some(best) => Ok(best),
            None => {
                let pose = Pose::from_translation(0.0, 0.0, 0.5);
                Ok((pose, self.compare(frame, &pose)?))
            }
        }
    }

    /// The registration's distinct finalists, best first (see [`Tracker::register_hypotheses`]).
    fn registration_finalists(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        track: Option<Pose>,
    ) -> Result<Vec<(Pose, Comparison)>, PerceptionError> {
        let seeds = self.seeds(frame, candidates);
        if seeds.is_empty() {
            // Nothing to explain: any pose is as bad as another.
            let pose = self.previous.unwrap_or(Pose::from_translation(0.0, 0.0, 0.5));
            return Ok(vec![(pose, self.compare(frame, &pose)?)]);
        }
        let tree = rstar::RTree::bulk_load(self.candidate_points(frame, candidates, 4000));
        let occluder = self.occluder();
        // Coarse: every hypothesis, a few ICP steps on the points facing its viewpoint.
        let mut coarse: Vec<(f64, Pose)> = Vec::new();
        for view in 0..self.model.views.len() {
            for k in 0..self.config.in_plane {
                let angle = std::f64::consts::TAU * k as f64 / self.config.in_plane as f64;
                let (r_view, _, centroid) = &self.model.views[view];
                let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle) * r_view;
                for seed in &seeds {
                    let translation = seed.coords - rotation * centroid.coords;
                    let mut pose = Pose::from_parts(translation, rotation);
                    let indices = &self.model.views[view].1;
                    for i in 0..self.config.coarse_iterations {
                        let gate = lerp(
                            self.config.gate_m[0] * 2.0,
                            self.config.gate_m[0] * 0.5,
                            i,
                            self.config.coarse_iterations,
                        );
                        if let Some(next) = self.icp_step(
                            frame,
                            candidates,
                            &pose,
                            indices,
                            &self.model.rims[view],
                            gate,
                            150,
                            Association::Nearest(&tree),
                            occluder,
                        ) {
                            pose = next;
                        }
                    }
                    let score = self.point_score(frame, &pose, indices)
                        - 2.0 * self.rim_continued(frame, &pose, &self.model.rims[view]);
                    coarse.push((score, pose));
                }
            }
        }
        coarse.sort_by(|a, b| b.0.total_cmp(&a.0));
        // Medium: the best coarse ones refined with rendered visibility and scored in full.
        let mut medium: Vec<(Pose, Comparison)> = Vec::new();
        for pose in coarse.iter().take(self.config.refine_top).map(|c| c.1).chain(track) {
            medium.push(self.refine_hypothesis(frame, candidates, &tree, pose)?);
        }
        medium.sort_by(|a, b| b.1.rank().total_cmp(&a.1.rank()));
        // The best few turned end for end (and over), each refined as the others were.
        let originals: Vec<Pose> = medium.iter().take(self.config.flip_top).map(|m| m.0).collect();
        if !originals.is_empty() {
            let flipped = self.turned_over(frame, candidates, &tree, &originals)?;
            medium.extend(flipped);
            medium.sort_by(|a, b| b.1.rank().total_cmp(&a.1.rank()));
        }
        // Model-backed: every refined hypothesis moved by the refiner, and ordered by the scorer.
        let medium = self.refined_by_model(frame, candidates, medium)?;
        let medium = self.scored(frame, candidates, medium)?;
        // Fine: the best refined further; the best score wins. When several hypotheses are
        // wanted ([`TrackerConfig::anchor_hypotheses`]), the best *distinct* ones: several seeds
        // often converge on one pose. With one, the best as they come (near-duplicates
        // included: one of them may refine better), as before 2026-12-24 night.
        let distinct = self.config.anchor_hypotheses > 1;
        let mut chosen: Vec<(Pose, Comparison)> = Vec::new();
        for (pose, before) in medium {
            if chosen.len() >= self.config.finalists {
                break;
            }
            if distinct
                && chosen
                    .iter()
                    .any(|(other, _)| self.pose_distance(&pose, other) < DISTINCT_M)
            {
                continue;
            }
            chosen.push((pose, before));
        }
        let mut finalists: Vec<(Pose, Comparison)> = Vec::with_capacity(chosen.len());
        for (pose, before) in chosen {
            let refined = self.refine(frame, candidates, pose, self.config.track_iterations)?;
            let after = self.compare(frame, &refined)?;
            let finalist = if after.rank() >= before.rank() {
                (refined, after)
            } else {
                (pose, before)
            };
            // Refined onto a better-ranked finalist: that one stands for both.
            if let Some(other) = finalists
                .iter_mut()
                .find(|(other, _)| self.pose_distance(&finalist.0, other) < DISTINCT_M)
            {
                if finalist.1.rank() > other.1.rank() {
                    *other = finalist;
                }
                continue;
            }
            finalists.push(finalist);
        }
        // Best first; the earliest of equals (a stable sort). The scorer's order when there is one.
        finalists.sort_by(|a, b| b.1.rank().total_cmp(&a.1.rank()));
        self.scored(frame, candidates, finalists)
    }

    /// Runs `f` with the model-backed stages lent out of the tracker (the crops need the tracker
    /// itself), and puts them back whatever `f` returns.
    fn with_models<T>(
        &mut self,
        f: impl FnOnce(&mut Self, &mut HypothesisModels) -> Result<T, PerceptionError>,
    ) -> Result<T, PerceptionError> {
        let mut models = std::mem::take(&mut self.models);
        let result = f(self, &mut models);
        self.models = models;
        result
    }

    /// `hypotheses` moved by the refiner's steps, each compared again after and ranked; as they
    /// are without a refiner.
    fn refined_by_model(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        hypotheses: Vec<(Pose, Comparison)>,
    ) -> Result<Vec<(Pose, Comparison)>, PerceptionError> {
        self.with_models(|tracker, models| {
            let (Some(refiner), true) = (models.refiner.as_mut(), models.iterations > 0) else {
                return Ok(hypotheses);
            };
            let mut poses: Vec<Pose> = hypotheses.iter().map(|h| h.0).collect();
            for _ in 0..models.iterations {
                let crops = tracker.crops(frame, candidates, &poses, models.crop_px)?;
                let updates = refiner.refine(&crops)?;
                if updates.len() != crops.len() {
                    return Err(PerceptionError::BadInput {
                        path: refiner.name().into(),
                        message: format!("{} updates for {} hypotheses", updates.len(), crops.len()),
                    });
                }
                poses = poses
                    .iter()
                    .zip(&updates)
                    .zip(&crops)
                    .map(|((pose, update), crop)| update.apply(pose, &crop.centre))
                    .collect();
            }
            let mut moved = poses
                .into_iter()
                .map(|pose| Ok((pose, tracker.compare(frame, &pose)?)))
                .collect::<Result<Vec<_>, PerceptionError>>()?;
            moved.sort_by(|a, b| b.1.rank().total_cmp(&a.1.rank()));
            Ok(moved)
        })
    }

    /// `hypotheses` in the scorer's order, best first (a stable sort: the earlier of equals); as
    /// they are without a scorer.
    fn scored(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        hypotheses: Vec<(Pose, Comparison)>,
    ) -> Result<Vec<(Pose, Comparison)>, PerceptionError> {
        self.with_models(|tracker, models| {
            let Some(scorer) = models.scorer.as_mut() else {
                return Ok(hypotheses);
            };
            let poses: Vec<Pose> = hypotheses.iter().map(|h| h.0).collect();
            let crops = tracker.crops(frame, candidates, &poses, models.crop_px)?;
            let scores = scorer.score(&crops)?;
            if scores.len() != crops.len() {
                return Err(PerceptionError::BadInput {
                    path: scorer.name().into(),
                    message: format!("{} scores for {} hypotheses", scores.len(), crops.len()),
                });
            }
            let mut order: Vec<(f64, (Pose, Comparison))> = scores.into_iter().zip(hypotheses).collect();
            order.sort_by(|a, b| b.0.total_cmp(&a.0));
            Ok(order.into_iter().map(|(_, h)| h).collect())
        })
    }

    /// The crop pair of each pose ([`super::hypothesis::crop`]), `size` pixels square.
    pub fn crops(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        poses: &[Pose],
        size: usize,
    ) -> Result<Vec<PoseCrop>, PerceptionError> {
        let mut out = Vec::with_capacity(poses.len());
        for pose in poses {
            let centre = pose.transform_point(&self.model.centre);
            let window = CropWindow::around(&centre, self.model.radius, &self.intrinsics, size);
            let view = self.view.render(pose)?;
            out.push(match window {
                Some(window) => {
                    let mask = view.mask();
                    let tool = |i: usize| mask.get(i) == Some(&TOOL_INSTANCE);
                    crop(
                        frame,
                        candidates,
                        view.depth(),
                        &tool,
                        &self.intrinsics,
                        &window,
                        centre,
                    )
                }
                // Behind the camera: nothing to see in either view.
                None => PoseCrop {
                    size,
                    observed: vec![0.0; OBSERVED_CHANNELS * size * size],
                    rendered: vec![0.0; RENDERED_CHANNELS * size * size],
                    centre,
                },
            });
        }
        Ok(out)
    }

    /// A registration hypothesis refined with rendered visibility and compared: ICP on the
    /// nearest observed points, then a few projective steps (the nearest observed point pulls a
    /// thin tool toward whatever is beside it, the hand; the point at its pixel does not).
    fn refine_hypothesis(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        tree: &rstar::RTree<[f64; 3]>,
        pose: Pose,
    ) -> Result<(Pose, Comparison), PerceptionError> {
        let occluder = self.occluder();
        let pose = self.refine_with(
            frame,
            candidates,
            pose,
            self.config.track_iterations,
            Association::Nearest(tree),
            occluder,
        )?;
        let pose = self.refine(frame, candidates, pose, self.config.track_iterations / 2)?;
        let comparison = self.compare(frame, &pose)?;
        Ok((pose, comparison))
    }

    /// `originals` turned half a turn about each of the mesh's principal axes
    /// ([`TrackerConfig::flip_top`]), each refined as a registration hypothesis
    /// ([`Tracker::refine_hypothesis`]).
    /// A turn that lands on a symmetric equivalent of its original (within 2 mm) is not tried;
    /// a knife turned over about its length moves by less than 2 cm and is.
    fn turned_over(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        tree: &rstar::RTree<[f64; 3]>,
        originals: &[Pose],
    ) -> Result<Vec<(Pose, Comparison)>, PerceptionError> {
        let mut turned = Vec::new();
        for original in originals {
            for flip in self.model.flips {
                let start = *original * flip;
                if self.pose_distance(&start, original) < 0.002 {
                    continue;
                }
                turned.push(self.refine_hypothesis(frame, candidates, tree, start)?);
            }
        }
        Ok(turned)
    }

    /// Up to [`TrackerConfig::seeds`] observed candidate points, spread out: the one nearest the
    /// candidates' centroid, then farthest-point sampling.
    fn seeds(&self, frame: &Observation, candidates: &Mask) -> Vec<Point3<f64>> {
        let points: Vec<Point3<f64>> = self
            .candidate_points(frame, candidates, 4000)
            .into_iter()
            .map(Point3::from)
            .collect();
        if points.is_empty() {
            return Vec::new();
        }
        let centroid = points.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / points.len() as f64;
        let first = points
            .iter()
            .min_by(|a, b| {
                (a.coords - centroid)
                    .norm_squared()
                    .total_cmp(&(b.coords - centroid).norm_squared())
            })
            .copied()
            .unwrap_or(points[0]);
        let mut seeds = vec![first];
        let mut nearest: Vec<f64> = points.iter().map(|p| (p - first).norm()).collect();
        // Seeds closer than a third of the tool apart add nothing; farther than the coarse
        // stage's reach apart, the tool may lie between them.
        let spacing = (self.model.diameter / 3.0).min(self.config.seed_spacing_m);
        while seeds.len() < self.config.seeds {
            let Some((i, &d)) = nearest.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) else {
                break;
            };
            if d < spacing {
                break;
            }
            let next = points[i];
            seeds.push(next);
            for (n, p) in nearest.iter_mut().zip(&points) {
                *n = n.min((p - next).norm());
            }
        }
        seeds
    }

    /// The observed candidate points (camera frame), about `most` of them on a regular grid.
    fn candidate_points(&self, frame: &Observation, candidates: &Mask, most: usize) -> Vec<[f64; 3]> {
        let k = &self.intrinsics;
        let w = k.width as usize;
        let stride = ((candidates.count() / most.max(1)) as f64).sqrt().ceil().max(1.0) as usize;
        let mut points = Vec::new();
        for v in (0..candidates.height).step_by(stride) {
            for u in (0..w).step_by(stride) {
                if candidates.get(u, v)
                    && let Some(z) = frame.depth_at(w, u, v)
                {
                    let p = back_project(k, u, v, f64::from(z));
                    points.push([p.x, p.y, p.z]);
                }
            }
        }
        points
    }

    /// ICP from `pose`: `iterations` steps with the visible points re-rendered halfway,
    /// projective association.
    fn refine(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        pose: Pose,
        iterations: usize,
    ) -> Result<Pose, PerceptionError> {
        let rule = self.occluder();
        self.refine_with(frame, candidates, pose, iterations, Association::Projective, rule)
    }

    /// The configured occluder rule ([`TrackerConfig::occluder_m`],
    /// [`TrackerConfig::occluder_gate_fraction`]).
    fn occluder(&self) -> Occluder {
        Occluder {
            metres: self.config.occluder_m,
            gate_fraction: self.config.occluder_gate_fraction,
        }
    }

    fn refine_with(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        mut pose: Pose,
        iterations: usize,
        association: Association<'_>,
        occluder: Occluder,
    ) -> Result<Pose, PerceptionError> {
        let rounds = 2;
        let per_round = iterations.div_ceil(rounds);
        let mut done = 0;
        for _ in 0..rounds {
            let visible = self.visible_points(&pose)?;
            if visible.len() < 6 {
                break;
            }
            let rims = self.outline_points(&pose, &visible);
            for _ in 0..per_round {
                if done >= iterations {
                    break;
                }
                let gate = lerp(self.config.gate_m[0], self.config.gate_m[1], done, iterations);
                match self.icp_step(
                    frame,
                    candidates,
                    &pose,
                    &visible,
                    &rims,
                    gate,
                    self.config.max_points,
                    association,
                    occluder,
                ) {
                    Some(next) => pose = next,
                    None => break,
                }
                done += 1;
            }
        }
        Ok(pose)
    }

    /// Indices of the model points visible at `pose`: in the image, facing the camera, and on
    /// the rendered surface (not hidden behind another part of the tool).
    fn visible_points(&mut self, pose: &Pose) -> Result<Vec<usize>, PerceptionError> {
        self.render(pose)?;
        let k = &self.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let rotation = pose.rotation_matrix();
        let depth = self.view.frame().depth();
        let mut visible = Vec::new();
        for (i, s) in self.model.samples.iter().enumerate() {
            let c = pose.transform_point(&s.point);
            if c.z <= 1e-3 {
                continue;
            }
            let n = rotation * s.normal;
            if n.dot(&c.coords) >= 0.0 {
                continue;
            }
            let (u, v) = ((k.fx * c.x / c.z + k.cx).round(), (k.fy * c.y / c.z + k.cy).round());
            if u < 0.0 || v < 0.0 || u >= w as f64 || v >= h as f64 {
                continue;
            }
            let rendered = depth.get(v as usize * w + u as usize).copied().unwrap_or(0.0);
            if rendered > 0.0 && (f64::from(rendered) - c.z).abs() < 0.004 {
                visible.push(i);
            }
        }
        Ok(visible)
    }

    /// Of the `visible` model points at `pose`, those on its outline: their normal nearly
    /// perpendicular to the line of sight (a curved surface seen edge-on), or their pixel on the
    /// boundary of the model's silhouette in the render at `pose` (the rim of a flat face: a
    /// blade, a box). Call it after [`Tracker::visible_points`] at the same pose.
    fn outline_points(&self, pose: &Pose, visible: &[usize]) -> Vec<usize> {
        let rotation = pose.rotation_matrix();
        let k = &self.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let mask = self.view.frame().mask();
        let covered = |u: i64, v: i64| {
            u >= 0
                && v >= 0
                && (u as usize) < w
                && (v as usize) < h
                && mask[v as usize * w + u as usize] == TOOL_INSTANCE
        };
        visible
            .iter()
            .copied()
            .filter(|&i| {
                let s = &self.model.samples[i];
                let c = pose.transform_point(&s.point);
                let n = rotation * s.normal;
                if n.dot(&c.coords).abs() < 0.3 * c.coords.norm() {
                    return true;
                }
                let (u, v) = (
                    (k.fx * c.x / c.z + k.cx).round() as i64,
                    (k.fy * c.y / c.z + k.cy).round() as i64,
                );
                covered(u, v)
                    && [(-1, 0), (1, 0), (0, -1), (0, 1)]
                        .iter()
                        .any(|(du, dv)| !covered(u + du, v + dv))
            })
            .collect()
    }

    /// One Gauss–Newton step over the points `indices` (point-to-plane, at most `max_points`,
    /// evenly spread) and the outline points `rims` (their image distance to the observed
    /// outline, in metres at their depth, weighted by [`TrackerConfig::edge_weight`]);
    /// associations farther than `gate` dropped; `None` when too few remain.
    #[allow(clippy::too_many_arguments)]
    fn icp_step(
        &self,
        frame: &Observation,
        candidates: &Mask,
        pose: &Pose,
        indices: &[usize],
        rims: &[usize],
        gate: f64,
        max_points: usize,
        association: Association<'_>,
        occluder: Occluder,
    ) -> Option<Pose> {
        let k = &self.intrinsics;
        let w = k.width as usize;
        let rotation = pose.rotation_matrix();
        let stride = indices.len().div_ceil(max_points).max(1);
        let mut jtj = Matrix6::<f64>::zeros();
        let mut jtr = Vector6::<f64>::zeros();
        let mut used = 0usize;
        let huber = self.config.huber_m;
        // The robust scale follows the gate: wide while the pose is far off, the Huber threshold
        // at the end.
        let sigma = huber.max(0.25 * gate);
        // How far in front of a model point the observation may be and still be its surface
        // (the tool has moved toward the camera), rather than an occluder.
        let occluder = occluder.at(gate);
        for &i in indices.iter().step_by(stride) {
            let s = &self.model.samples[i];
            let c = pose.transform_point(&s.point);
            if c.z <= 1e-3 {
                continue;
            }
            let (u, v) = ((k.fx * c.x / c.z + k.cx).round(), (k.fy * c.y / c.z + k.cy).round());
            let pixel = (u >= 0.0 && v >= 0.0 && u < w as f64).then_some((u as usize, v as usize));
            let observed = pixel.and_then(|(u, v)| frame.depth_at(w, u, v));
            // Something in front of the model point at its pixel (the hand holding it): not its
            // partner in either association; its nearest observed point would be the hand's,
            // which pulls the model toward the camera and onto the hand.
            if observed.is_some_and(|z| c.z - f64::from(z) > occluder) {
                continue;
            }
            let q = match association {
                Association::Projective => {
                    let (Some((u, v)), Some(z)) = (pixel, observed) else {
                        continue;
                    };
                    if !candidates.get(u, v) {
                        continue;
                    }
                    back_project(k, u, v, f64::from(z))
                }
                Association::Nearest(tree) => match tree.nearest_neighbor([c.x, c.y, c.z]) {
                    Some(q) => Point3::new(q[0], q[1], q[2]),
                    None => continue,
                },
            };
            let diff = c - q;
            if diff.norm() > gate {
                continue;
            }
            let n = rotation * s.normal;
            let r = diff.dot(&n);
            let weight = robust(r, sigma);
            let jr = c.coords.cross(&n);
            let j = Vector6::new(jr.x, jr.y, jr.z, n.x, n.y, n.z);
            jtj += weight * j * j.transpose();
            jtr += weight * j * r;
            used += 1;
        }
        let edge_weight = self.config.edge_weight;
        if edge_weight > 0.0 && !rims.is_empty() {
            let focal = 0.5 * (k.fx + k.fy);
            let tolerance = self.config.match_tolerance_m;
            let stride = rims.len().div_ceil(max_points.div_ceil(2)).max(1);
            for &i in rims.iter().step_by(stride) {
                let c = pose.transform_point(&self.model.samples[i].point);
                if c.z <= 1e-3 {
                    continue;
                }
                let (u, v) = (k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy);
                let Some((d, du, dv)) = self.edges.sample(u, v) else {
                    continue;
                };
                // An outline behind something (the hand) says nothing about where it lies.
                if frame
                    .depth_at(w, u.round() as usize, v.round() as usize)
                    .is_some_and(|z| f64::from(z) < c.z - tolerance)
                {
                    continue;
                }
                let scale = c.z / focal;
                let r = d * scale;
                if r > gate {
                    continue;
                }
                let du_dc = Vector3::new(k.fx / c.z, 0.0, -k.fx * c.x / (c.z * c.z));
                let dv_dc = Vector3::new(0.0, k.fy / c.z, -k.fy * c.y / (c.z * c.z));
                let a = (du_dc * du + dv_dc * dv) * scale;
                let weight = edge_weight * robust(r, sigma);
                let jr = c.coords.cross(&a);
                let j = Vector6::new(jr.x, jr.y, jr.z, a.x, a.y, a.z);
                jtj += weight * j * j.transpose();
                jtr += weight * j * r;
                used += 1;
            }
        }
        if used < 6 {
            return None;
        }
        let damping = 1e-6 * jtj.trace().max(1e-9);
        for d in 0..6 {
            jtj[(d, d)] += damping;
        }
        let mut xi = jtj.cholesky()?.solve(&(-jtr));
        self.model.symmetries.remove_spin(&mut xi, pose);
        if !xi.iter().all(|x| x.is_finite()) {
            return None;
        }
        Some(apply_update(
            pose,
            Vector3::new(xi[0], xi[1], xi[2]),
            Vector3::new(xi[3], xi[4], xi[5]),
        ))
    }

    /// The point-space counterpart of [`Comparison::score`] for the coarse stage: the points
    /// `indices` that land on an observed point within the match tolerance, each weighted by how
    /// much of its observed segment the model would cover, minus half those that would sit in
    /// front of what the camera sees through them and a quarter of those hidden behind it. The
    /// penalties are milder than the full score's: a coarse pose is a few millimetres off, and
    /// for a thin tool that alone puts many of its points in front of the table.
    fn point_score(&self, frame: &Observation, pose: &Pose, indices: &[usize]) -> f64 {
        let k = &self.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let tol = self.config.match_tolerance_m;
        let stride = indices.len().div_ceil(200).max(1);
        let mut score = 0.0;
        // Ordered, so the sums below add in the same order on every run (a hash map's order
        // changes per process and, with it, the last bits of near-tied scores).
        let mut per_segment: std::collections::BTreeMap<u32, (usize, f64, f64)> = std::collections::BTreeMap::new();
        for &i in indices.iter().step_by(stride) {
            let c = pose.transform_point(&self.model.samples[i].point);
            if c.z <= 1e-3 {
                score -= 1.0;
                continue;
            }
            let (u, v) = ((k.fx * c.x / c.z + k.cx).round(), (k.fy * c.y / c.z + k.cy).round());
            if u < 0.0 || v < 0.0 || u >= w as f64 || v >= h as f64 {
                score -= 0.5;
                continue;
            }
            let (u, v) = (u as usize, v as usize);
            let Some(z) = frame.depth_at(w, u, v) else { continue };
            let dz = f64::from(z) - c.z;
            if dz.abs() < tol {
                let reach = f64::from(self.reach.get(v * w + u).copied().unwrap_or(1.0));
                match self.segments.id.get(v * w + u) {
                    Some(&s) if s != u32::MAX => {
                        let entry = per_segment.entry(s).or_insert((0usize, 0.0f64, 0.0f64));
                        entry.0 += 1;
                        entry.1 += c.z;
                        entry.2 += reach;
                    }
                    _ => score += 0.25 * reach,
                }
            } else if dz > tol {
                score -= 0.5;
            } else {
                // Behind what the camera sees: hidden, so no evidence either way, but a pose
                // hidden entirely (behind the table) must not beat one that explains something.
                score -= 0.25;
            }
        }
        // Matched samples weighted by the share of their segment the model would cover, from
        // the pixels one sample stands for at its depth (surface area per sample, projected).
        // Each counts by its held-tool prior (1 when off).
        for (s, (m, z_sum, weighted)) in per_segment {
            let z = z_sum / m as f64;
            let pixels_per_sample = self.model.area_per_sample * stride as f64 * (k.fx / z).powi(2) * 0.6;
            let size = self.segments.size.get(s as usize).copied().unwrap_or(1).max(1) as f64;
            let coverage = (m as f64 * pixels_per_sample / size).min(1.0);
            score += weighted * coverage;
        }
        score
    }

    /// How many of (at most 100 of) the outline samples `rims` have the observed surface carry
    /// on just outside them at their depth: the point-space twin of [`Comparison::continued`].
    fn rim_continued(&self, frame: &Observation, pose: &Pose, rims: &[usize]) -> f64 {
        let k = &self.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let tol = self.config.match_tolerance_m;
        let rotation = pose.rotation_matrix();
        let stride = rims.len().div_ceil(100).max(1);
        let mut continued = 0.0;
        for &i in rims.iter().step_by(stride) {
            let s = &self.model.samples[i];
            let c = pose.transform_point(&s.point);
            if c.z <= 1e-3 {
                continue;
            }
            let n = rotation * s.normal;
            let Some(out) = nalgebra::Vector2::new(n.x, n.y).try_normalize(1e-9) else {
                continue;
            };
            let u = (k.fx * c.x / c.z + k.cx + 3.0 * out.x).round();
            let v = (k.fy * c.y / c.z + k.cy + 3.0 * out.y).round();
            if u < 0.0 || v < 0.0 || u >= w as f64 || v >= h as f64 {
                continue;
            }
            if frame
                .depth_at(w, u as usize, v as usize)
                .is_some_and(|z| (f64::from(z) - c.z).abs() < tol)
            {
                continued += 1.0;
            }
        }
        continued
    }

    /// Renders the model at `camera_from_tool` (see [`ModelView::render`]).
    fn render(&mut self, camera_from_tool: &Pose) -> Result<(), PerceptionError> {
        self.view.render(camera_from_tool).map(|_| ())
    }

    /// Render-and-compare at `pose` (see [`Comparison`]).
    pub fn compare(&mut self, frame: &Observation, pose: &Pose) -> Result<Comparison, PerceptionError> {
        self.render(pose)?;
        let w = self.intrinsics.width as usize;
        let tol = self.config.match_tolerance_m as f32;
        let mut c = Comparison::default();
        let mut residuals = Vec::new();
        // Ordered for a sum that is the same on every run (see `point_score`).
        let mut per_segment: std::collections::BTreeMap<u32, f32> = std::collections::BTreeMap::new();
        let (mut unsegmented, use_segments) = (0f32, self.segments.id.len() == w * self.intrinsics.height as usize);
        let sigma = self.config.match_sigma_m as f32;
        let view = self.view.frame();
        for (i, (&rendered, &id)) in view.depth().iter().zip(view.mask()).enumerate() {
            if id != TOOL_INSTANCE || rendered <= 0.0 {
                continue;
            }
            c.rendered += 1;
            match frame.depth_at(w, i % w, i / w) {
                None => c.unknown += 1,
                Some(z) => {
                    let dz = z - rendered;
                    if dz < -tol {
                        c.occluded += 1;
                    } else if dz > tol {
                        c.violations += 1;
                        residuals.push(dz.min(0.05));
                    } else {
                        c.matched += 1;
                        residuals.push(dz.abs());
                        let weight = if sigma > 0.0 {
                            (-(dz * dz) / (2.0 * sigma * sigma)).exp()
                        } else {
                            1.0
                        } * self.reach.get(i).copied().unwrap_or(1.0);
                        match self.segments.id.get(i) {
                            Some(&s) if use_segments && s != u32::MAX => *per_segment.entry(s).or_default() += weight,
                            _ => unsegmented += weight,
                        }
                    }
                }
            }
        }
        c.explained = if use_segments {
            // Pixels outside every segment (matched but not candidates) count a quarter.
            0.25 * f64::from(unsegmented)
                + per_segment
                    .iter()
                    .map(|(&s, &m)| {
                        let m = f64::from(m);
                        let size = (self.segments.size.get(s as usize).copied().unwrap_or(0) as f64).max(m);
                        m * m / size
                    })
                    .sum::<f64>()
        } else {
            f64::from(unsegmented)
        };
        // The outline: rendered pixels with a 4-neighbour the model does not cover; the
        // observation two pixels outside says whether the surface ends there.
        let h = self.intrinsics.height as usize;
        let (depth, mask) = (self.view.frame().depth(), self.view.frame().mask());
        let covered = |u: usize, v: usize| mask.get(v * w + u).is_some_and(|&id| id == TOOL_INSTANCE);
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                if !covered(u, v) {
                    continue;
                }
                let z_model = depth.get(i).copied().unwrap_or(0.0);
                for (du, dv) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                    let (nu, nv) = (u as i64 + du, v as i64 + dv);
                    if nu < 0 || nv < 0 || nu >= w as i64 || nv >= h as i64 || covered(nu as usize, nv as usize) {
                        continue;
                    }
                    let (ou, ov) = (u as i64 + 2 * du, v as i64 + 2 * dv);
                    if ou < 0 || ov < 0 || ou >= w as i64 || ov >= h as i64 {
                        continue;
                    }
                    match frame.depth_at(w, ou as usize, ov as usize) {
                        Some(z) if (z - z_model).abs() <= tol => c.continued += 1,
                        _ => c.edges += 1,
                    }
                    break;
                }
            }
        }
        if !residuals.is_empty() {
            let mid = residuals.len() / 2;
            residuals.select_nth_unstable_by(mid, f32::total_cmp);
            c.depth_residual_m = f64::from(residuals[mid]);
        }
        Ok(c)
    }

    /// The visible silhouette (rendered and agreeing with the observation) and the whole one.
    fn masks(&mut self, frame: &Observation, pose: &Pose) -> Result<(Mask, Mask), PerceptionError> {
        self.render(pose)?;
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        let tol = self.config.match_tolerance_m as f32;
        let mut visible = Mask::empty(w, h);
        let mut silhouette = Mask::empty(w, h);
        let view = self.view.frame();
        for (i, (&rendered, &id)) in view.depth().iter().zip(view.mask()).enumerate() {
            if id != TOOL_INSTANCE || rendered <= 0.0 {
                continue;
            }
            silhouette.data[i] = true;
            if frame
                .depth_at(w, i % w, i / w)
                .is_some_and(|z| (z - rendered).abs() <= tol)
            {
                visible.data[i] = true;
            }
        }
        Ok((visible, silhouette))
    }

    /// Among the poses that look the same as `pose` (its symmetries), the one nearest `reference`.
    pub fn closest_equivalent(&self, pose: &Pose, reference: &Pose) -> Pose {
        self.model.symmetries.closest_equivalent(pose, reference)
    }

    /// The symmetry transform `s` (tool frame) that makes `pose * s` the equivalent of `pose`
    /// nearest `reference` (the identity for an asymmetric tool).
    pub fn closest_symmetry(&self, pose: &Pose, reference: &Pose) -> Pose {
        self.model.symmetries.closest_transform(pose, reference)
    }

    /// Refines each of `tracks` in `frame` by one tracking step (no re-registration) and
    /// renders it against the frame: several hypotheses followed through a clip side by side, the
    /// frame's segments and outlines computed once for all of them. Each track is its last pose
    /// and, when known, the pose of the frame before; with it the motion guess is refined too
    /// (as in [`Tracker::step_from`]) and the better-ranked result kept.
    pub fn follow(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        tracks: &[(Pose, Option<Pose>)],
    ) -> Result<Vec<(Pose, Comparison)>, PerceptionError> {
        self.prepare(frame, candidates)?;
        tracks
            .iter()
            .map(|&(last, before)| self.track_from(frame, candidates, last, before, &[]))
            .collect()
    }

    /// The estimate of `frame` at a pose found and compared elsewhere (say, by
    /// [`Tracker::follow`]): its masks rendered, lost when below the lost confidence.
    pub fn estimate_at(
        &mut self,
        frame: &Observation,
        camera_from_tool: Pose,
        comparison: Comparison,
        registered: bool,
    ) -> Result<FrameEstimate, PerceptionError> {
        let (visible, silhouette) = self.masks(frame, &camera_from_tool)?;
        let confidence = comparison.confidence();
        Ok(FrameEstimate {
            camera_from_tool,
            comparison,
            confidence,
            lost: confidence < self.config.lost_confidence,
            registered,
            visible,
            silhouette,
        })
    }

    /// The centroid of the model's surface samples (tool frame): where every symmetric
    /// equivalent of a pose puts the tool.
    pub fn centroid(&self) -> Point3<f64> {
        self.model.centre
    }

    /// Mean distance (m) between the model's surface at `a` and at the symmetric equivalent of
    /// `b` nearest `a`, over 64 of its sample points.
    pub fn pose_distance(&self, a: &Pose, b: &Pose) -> f64 {
        let b = self.closest_equivalent(b, a);
        let samples = &self.model.samples;
        let step = (samples.len() / 64).max(1);
        let (sum, n) = samples.iter().step_by(step).fold((0.0, 0usize), |(sum, n), s| {
            (
                sum + (a.transform_point(&s.point) - b.transform_point(&s.point)).norm(),
                n + 1,
            )
        });
        if n == 0 { 0.0 } else { sum / n as f64 }
    }
}

/// `last` moved on by the translation from `before` to it (both `camera_from_tool`, one frame
/// apart), its rotation kept: the pose a constant velocity of the tool's origin predicts for the
/// next frame. The rotation is not carried on: a thin tool's rotation is known to a degree or
/// two per frame, and extrapolating that noise (twice the last change, about the origin, which
/// may lie far from the visible part) put the guess farther off than the previous pose.
pub fn constant_motion(before: &Pose, last: &Pose) -> Pose {
    Pose::from_parts(2.0 * last.translation() - before.translation(), last.rotation())
}

/// One track's estimate of one frame, for [`select_tracks`]: its rank and its pose.
#[derive(Debug, Clone, Copy)]
pub struct TrackFrame {
    /// The tool in the camera frame.
    pub pose: Pose,
    /// [`Comparison::rank`] at the pose.
    pub rank: f64,
}

/// Chooses one track per frame (Viterbi): the sequence with the greatest sum of ranks, each
/// frame's ranks divided by the magnitude of its best (so that every frame counts alike, a
/// small distant tool as a large near one; a rank of "explains nothing" counts as −2), less
/// `switch_cost` for every switch between tracks whose poses at the switch lie 2 cm or more
/// apart (`distance`, in metres) and in proportion below that, less `leap(before, after)` for
/// every step from a pose on one frame to the chosen pose on the next (within a track or
/// across). `tracks[s][t]` is track `s` at frame `t` (`None`: not followed there). Returns the
/// chosen track per frame (track 0 where no track has the frame).
pub fn select_tracks(
    tracks: &[Vec<Option<TrackFrame>>],
    switch_cost: f64,
    distance: &dyn Fn(&Pose, &Pose) -> f64,
    leap: &dyn Fn(&Pose, &Pose) -> f64,
) -> Vec<usize> {
    let n = tracks.iter().map(Vec::len).max().unwrap_or(0);
    let states = tracks.len();
    if states == 0 {
        return vec![0; n];
    }
    let at = |s: usize, t: usize| tracks[s].get(t).copied().flatten();
    let mut value = vec![f64::NEG_INFINITY; states];
    let mut from = vec![vec![0usize; states]; n];
    for (t, back) in from.iter_mut().enumerate() {
        let best = (0..states)
            .filter_map(|s| at(s, t).map(|f| f.rank))
            .fold(f64::NEG_INFINITY, f64::max);
        let scale = best.abs().max(1.0);
        let mut next = vec![f64::NEG_INFINITY; states];
        for s in 0..states {
            let Some(here) = at(s, t) else { continue };
            let gain = (here.rank / scale).max(-2.0);
            if t == 0 || value.iter().all(|v| v.is_infinite()) {
                next[s] = gain;
                back[s] = s;
                continue;
            }
            let mut best_prev = (f64::NEG_INFINITY, s);
            for (p, &v) in value.iter().enumerate() {
                if v.is_infinite() {
                    continue;
                }
                let switch = if p == s {
                    0.0
                } else {
                    match at(p, t) {
                        Some(there) => switch_cost * (distance(&there.pose, &here.pose) / 0.02).min(1.0),
                        None => switch_cost,
                    }
                };
                let step = at(p, t - 1).map_or(0.0, |before| leap(&before.pose, &here.pose));
                let cost = switch + step;
                if v - cost > best_prev.0 {
                    best_prev = (v - cost, p);
                }
            }
            next[s] = best_prev.0 + gain;
            back[s] = best_prev.1;
        }
        if next.iter().any(|v| v.is_finite()) {
            value = next;
        } else {
            // No track has this frame: carry the values over it.
            for (s, b) in back.iter_mut().enumerate() {
                *b = s;
            }
        }
    }
    let mut chosen = vec![0usize; n];
    let Some(mut s) = (0..states)
        .filter(|&s| value[s].is_finite())
        .max_by(|&a, &b| value[a].total_cmp(&value[b]))
    else {
        return chosen;
    };
    for t in (0..n).rev() {
        chosen[t] = s;
        s = from[t][s];
    }
    chosen
}

/// A tool's symmetries as both trackers use them.
#[derive(Debug, Clone)]
pub(crate) struct Symmetries {
    /// The first continuous symmetry axis (unit, tool frame) and a point on it.
    spin_axis: Option<(Vector3<f64>, Point3<f64>)>,
    /// Symmetry transforms (identity first) for choosing among equivalent poses.
    transforms: Vec<Pose>,
}

impl Symmetries {
    pub(crate) fn of(tool: &ToolModel) -> Result<Self, PerceptionError> {
        let spin_axis = tool.symmetry.continuous.first().and_then(|c| {
            let axis = Vector3::from(c.axis).try_normalize(1e-12)?;
            Some((axis, Point3::from(c.offset)))
        });
        let transforms = tool
            .symmetry
            .transformations(2f64.to_radians())
            .map_err(|e| PerceptionError::Mesh {
                origin: tool.origin.clone(),
                message: format!("symmetry: {e}"),
            })?;
        Ok(Self { spin_axis, transforms })
    }

    /// Removes from the update `xi` (rotation, translation; camera frame) of `pose` its spin
    /// about the symmetry axis: it moves no point of the surface, so it would only drift.
    pub(crate) fn remove_spin(&self, xi: &mut Vector6<f64>, pose: &Pose) {
        if let Some((axis, on_axis)) = &self.spin_axis {
            let a = pose.rotation_matrix() * axis;
            let o = pose.transform_point(on_axis);
            let theta = Vector3::new(xi[0], xi[1], xi[2]).dot(&a);
            let v_spin = o.coords.cross(&a) * theta;
            for d in 0..3 {
                xi[d] -= theta * a[d];
                xi[d + 3] -= v_spin[d];
            }
        }
    }

    /// Among the poses that look the same as `pose`, the one nearest `reference`.
    pub(crate) fn closest_equivalent(&self, pose: &Pose, reference: &Pose) -> Pose {
        pose * &self.closest_transform(pose, reference)
    }

    /// The symmetry transform that makes `pose * s` the equivalent nearest `reference`.
    pub(crate) fn closest_transform(&self, pose: &Pose, reference: &Pose) -> Pose {
        self.transforms
            .iter()
            .min_by(|a, b| {
                (pose * a)
                    .rotation_distance_deg(reference)
                    .total_cmp(&(pose * b).rotation_distance_deg(reference))
            })
            .copied()
            .unwrap_or(Pose::identity())
    }
}

/// The tool alone rendered (depth and mask) at a pose, the last render kept: a frame's score
/// and its masks are taken at the same pose.
pub(crate) struct ModelView {
    intrinsics: Intrinsics,
    renderer: Renderer,
    scene: Scene,
    object: ObjectId,
    frame: Frame,
    rendered: Option<Pose>,
}

impl ModelView {
    pub(crate) fn new(tool: &ToolModel, intrinsics: &Intrinsics) -> Result<Self, PerceptionError> {
        let mut scene = Scene::new();
        let object = scene.add(&tool.mesh, Pose::identity(), TOOL_INSTANCE, [200, 200, 200])?;
        Ok(Self {
            intrinsics: intrinsics.clone(),
            renderer: Renderer::new(),
            scene,
            object,
            frame: Frame::new(intrinsics.width, intrinsics.height),
            rendered: None,
        })
    }

    /// The render at `camera_from_tool` (the tool's pixels carry [`TOOL_INSTANCE`]).
    pub(crate) fn render(&mut self, camera_from_tool: &Pose) -> Result<&Frame, PerceptionError> {
        if self.rendered != Some(*camera_from_tool) {
            self.rendered = None;
            self.scene.set_pose(self.object, *camera_from_tool)?;
            let camera = Camera::new(self.intrinsics.clone(), Pose::identity());
            self.renderer.render_depth_mask(&self.scene, &camera, &mut self.frame)?;
            self.rendered = Some(*camera_from_tool);
        }
        Ok(&self.frame)
    }

    /// The last render.
    pub(crate) fn frame(&self) -> &Frame {
        &self.frame
    }
}

/// The rotation that turns a model's `toward_camera` direction to face the camera (optical −z).
pub(crate) fn facing_camera(toward_camera: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(toward_camera, &-Vector3::z())
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI))
}

/// `pose` moved by the update `xi` (rotation vector, then translation; camera frame).
pub(crate) fn apply_update(pose: &Pose, omega: Vector3<f64>, translation: Vector3<f64>) -> Pose {
    let dr = UnitQuaternion::from_scaled_axis(omega);
    Pose::from_parts(dr * pose.translation() + translation, dr * pose.rotation())
}

/// Geman–McClure weight of a residual `r` at scale `sigma`: 1 for small residuals, falling to
/// nothing for large ones, so that an occluder or a neighbouring object cannot pull the model.
fn robust(r: f64, sigma: f64) -> f64 {
    let x = r / sigma;
    1.0 / (1.0 + x * x).powi(2)
}

/// `a` at step 0 to `b` at the last of `n` steps.
fn lerp(a: f64, b: f64, i: usize, n: usize) -> f64 {
    if n <= 1 {
        return b;
    }
    a + (b - a) * (i as f64 / (n - 1) as f64).min(1.0)
}

/// Half turns about the three principal axes of `samples` (area-uniform surface points) through
/// their centroid, as tool-frame transforms: the end-for-end and face-over flips of a long tool.
fn half_turns(samples: &[SurfaceSample]) -> [Pose; 3] {
    let n = samples.len().max(1) as f64;
    let centroid = samples.iter().fold(Vector3::zeros(), |acc, s| acc + s.point.coords) / n;
    let covariance = samples.iter().fold(nalgebra::Matrix3::zeros(), |acc, s| {
        let d = s.point.coords - centroid;
        acc + d * d.transpose()
    }) / n;
    let axes = nalgebra::SymmetricEigen::new(covariance).eigenvectors;
    std::array::from_fn(|k| {
        let axis = nalgebra::Unit::new_normalize(axes.column(k).into_owned());
        let rotation = UnitQuaternion::from_axis_angle(&axis, std::f64::consts::PI);
        // About the centroid: x -> c + R (x - c).
        Pose::from_parts(centroid - rotation * centroid, rotation)
    })
}

/// `n` unit vectors spread evenly over the sphere (golden-angle spiral).
pub fn fibonacci_sphere(n: usize) -> Vec<Vector3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - y * y).max(0.0).sqrt();
            let phi = golden * i as f64;
            Vector3::new(r * phi.cos(), y, r * phi.sin())
        })
        .collect()
}

/// Reorders `items` by bit-reversed index, so that every k-th element of any prefix is spread
/// over the whole list (samples come ordered by triangle).
fn interleave<T: Clone>(items: &mut Vec<T>) {
    let n = items.len();
    if n < 2 {
        return;
    }
    let bits = usize::BITS - (n - 1).leading_zeros();
    let mut order: Vec<usize> = (0..(1usize << bits))
        .map(|i| i.reverse_bits() >> (usize::BITS - bits))
        .filter(|&i| i < n)
        .collect();
    order.truncate(n);
    *items = order.into_iter().map(|i| items[i].clone()).collect();
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rendered pixels of the objects `ids`: what the segment stage would keep of them.
    fn mask_of(frame: &Frame, ids: &[u16]) -> Mask {
        Mask {
            width: frame.width(),
            height: frame.height(),
            data: frame.mask().iter().map(|id| ids.contains(id)).collect(),
        }
    }

    /// A bar of `size` (m) at `world_from_tool` on a table, with `others` (mesh, pose, instance
    /// id) beside it, seen from 45 cm behind and 55 cm above: the tool, the camera, the
    /// observation and the rendered frame (its instance ids for masks).
    fn bar_on_a_table(
        size: [f64; 3],
        world_from_tool: Pose,
        others: &[(crate::mesh::TriMesh, Pose, u16)],
    ) -> (ToolModel, Camera, Observation, Frame) {
        let tool = ToolModel {
            origin: "bar".into(),
            category: None,
            mesh: crate::mesh::primitives::box_mesh(size).unwrap(),
            symmetry: Default::default(),
        };
        tool_on_a_table(tool, world_from_tool, others)
    }

    /// [`bar_on_a_table`] with any tool.
    fn tool_on_a_table(
        tool: ToolModel,
        world_from_tool: Pose,
        others: &[(crate::mesh::TriMesh, Pose, u16)],
    ) -> (ToolModel, Camera, Observation, Frame) {
        let k = Intrinsics::d435(320, 240);
        let camera = Camera::look_at(
            k.clone(),
            Point3::new(-0.45, 0.0, 0.55),
            Point3::new(0.0, 0.0, 0.0),
            Vector3::z(),
        )
        .unwrap();
        let mut scene = Scene::new();
        let table = crate::mesh::primitives::box_mesh([1.6, 1.6, 0.04]).unwrap();
        scene
            .add(&table, Pose::from_translation(0.0, 0.0, -0.02), 2, [120, 110, 100])
            .unwrap();
        scene.add(&tool.mesh, world_from_tool, 1, [200, 60, 40]).unwrap();
        for (mesh, pose, id) in others {
            scene.add(mesh, *pose, *id, [190, 140, 110]).unwrap();
        }
        let mut frame = Frame::new(k.width, k.height);
        Renderer::new().render(&scene, &camera, &mut frame).unwrap();
        let observation = Observation {
            t: 0.0,
            rgb: frame.rgb().to_vec(),
            depth: Some(frame.depth().to_vec()),
            world_from_camera: Some(camera.world_from_camera),
        };
        (tool, camera, observation, frame)
    }

    /// A bar (12 × 5 × 1.2 cm: a bar of soap, a brush's back) slid 8 mm and 4° along the
    /// table from where it is seen. Point-to-plane on its top face cannot see that slide (every
    /// point still lies on the observed face); with the contour term — the model's outline onto
    /// the observed one — the same steps pull it back: the edge field, its gradient and the
    /// Jacobian point the right way.
    #[test]
    fn the_outline_pulls_back_a_slide_the_face_cannot_see() {
        let world_from_tool = Pose::from_parts(
            Vector3::new(0.02, 0.01, 0.03),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.6),
        );
        let (tool, camera, observation, frame) = bar_on_a_table([0.12, 0.05, 0.012], world_from_tool, &[]);
        let k = camera.intrinsics.clone();
        let mask = mask_of(&frame, &[1]);
        let camera_from_world = camera.world_from_camera.inverse();
        let truth = camera_from_world * world_from_tool;
        let slid = Pose::from_parts(
            Vector3::new(0.006, 0.005, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 4f64.to_radians()),
        ) * world_from_tool;
        let points = tool.mesh.sample_surface(300, 5);
        let error = |pose: &Pose| crate::metrics::add(pose, &truth, &points).unwrap();
        let start = camera_from_world * slid;

        let mut errors = Vec::new();
        for edge_weight in [0.0, 1.0] {
            let config = TrackerConfig {
                edge_weight,
                ..TrackerConfig::default()
            };
            let mut tracker = Tracker::new(&tool, &k, config).unwrap();
            let (w, h) = (k.width as usize, k.height as usize);
            tracker.edges = EdgeField::of(&observation, &mask, w, h, tracker.config.match_tolerance_m as f32);
            let mut pose = start;
            for step in 0..12 {
                let visible = tracker.visible_points(&pose).unwrap();
                let rims = tracker.outline_points(&pose, &visible);
                assert!(rims.len() > 20, "{} outline points", rims.len());
                // The top face only (normal along the tool's z).
                let face: Vec<usize> = visible
                    .iter()
                    .copied()
                    .filter(|&i| tracker.model.samples[i].normal.z > 0.99)
                    .collect();
                let gate = lerp(0.03, 0.008, step, 12);
                pose = tracker
                    .icp_step(
                        &observation,
                        &mask,
                        &pose,
                        &face,
                        &rims,
                        gate,
                        500,
                        Association::Projective,
                        tracker.occluder(),
                    )
                    .expect("enough points");
            }
            errors.push(error(&pose));
        }
        let start = error(&start);
        assert!(
            errors[0] > 0.7 * start,
            "the face alone moved ADD {:.1} mm → {:.1} mm: the slide is not unobservable to it",
            start * 1e3,
            errors[0] * 1e3
        );
        assert!(
            errors[1] < 0.25 * start,
            "with the outline ADD {:.1} mm → {:.1} mm",
            start * 1e3,
            errors[1] * 1e3
        );
    }

    /// The motion guess carries the tool's origin on by its last step and keeps the last
    /// rotation (a thin tool's rotation noise is not extrapolated).
    #[test]
    fn the_motion_guess_carries_the_translation_on_and_keeps_the_rotation() {
        let before = Pose::from_parts(
            Vector3::new(0.10, -0.02, 0.60),
            UnitQuaternion::from_euler_angles(0.1, 0.0, 0.3),
        );
        let last = Pose::from_parts(
            Vector3::new(0.106, -0.017, 0.59),
            UnitQuaternion::from_euler_angles(0.1, 0.05, 0.35),
        );
        let guess = constant_motion(&before, &last);
        assert!((guess.translation() - Vector3::new(0.112, -0.014, 0.58)).norm() < 1e-12);
        assert!(guess.rotation_distance_deg(&last) < 1e-9);
    }

    /// A bar on the table with a finger 1 mm above one end of it, 5 mm thick: seen from 39°
    /// off vertical, the finger lies about 8 mm in front of the bar's face along the rays — nearer
    /// than the default threshold (half the gate, at least 1 cm), farther than 6.5 mm
    /// (`pipeline_paper_mix.toml`). Tracking from the true pose on this one frame by the depth
    /// term alone (the contour term is off: it is pulled by the finger's outline whatever the
    /// threshold), the default takes the finger for the bar's own surface and drags the bar off
    /// by centimetres (47 mm ADD when written); 6.5 mm leaves it within a millimetre or so
    /// (0.95 mm); and the default with `tight_occluder_m` = 6.5 mm keeps the better-ranked of the
    /// two refinements, the tight one.
    #[test]
    fn a_finger_just_above_the_tool_is_an_occluder_not_its_surface() {
        let world_from_tool = Pose::from_translation(0.0, 0.0, 0.006);
        // Over the bar's far end: its top face at 1.2 cm + 1 mm + 5 mm.
        let finger = crate::mesh::primitives::box_mesh([0.05, 0.06, 0.005]).unwrap();
        let (tool, camera, observation, frame) = bar_on_a_table(
            [0.14, 0.03, 0.012],
            world_from_tool,
            &[(finger, Pose::from_translation(0.05, 0.0, 0.0155), 3)],
        );
        let k = camera.intrinsics.clone();
        // The segment stage keeps whatever stands above the table: the bar and the finger.
        let mask = mask_of(&frame, &[1, 3]);
        let truth = camera.world_from_camera.inverse() * world_from_tool;
        let points = tool.mesh.sample_surface(300, 5);
        let mut errors = Vec::new();
        for (occluder_m, occluder_gate_fraction, tight_occluder_m) in
            [(0.01, 0.5, 0.0), (0.0065, 0.0, 0.0), (0.01, 0.5, 0.0065)]
        {
            let config = TrackerConfig {
                occluder_m,
                occluder_gate_fraction,
                tight_occluder_m,
                edge_weight: 0.0,
                // Tracking only: the finger hides a third of the bar, and a re-registration
                // would test something else.
                lost_confidence: 0.0,
                ..TrackerConfig::default()
            };
            let mut tracker = Tracker::new(&tool, &k, config).unwrap();
            tracker.start_from(truth);
            let estimate = tracker.step(&observation, &mask).unwrap();
            assert!(!estimate.registered, "tracked, not registered afresh");
            errors.push(crate::metrics::add(&estimate.camera_from_tool, &truth, &points).unwrap());
        }
        assert!(
            errors[0] > 10e-3,
            "the default threshold moved the bar only {:.2} mm: the finger does not test it",
            errors[0] * 1e3
        );
        assert!(
            errors[1] < 0.1 * errors[0] && errors[1] < 1.5e-3,
            "the 6.5 mm threshold moved the bar {:.2} mm (the default {:.2} mm)",
            errors[1] * 1e3,
            errors[0] * 1e3
        );
        assert!(
            errors[2] < 1.5e-3,
            "with the tight refinement beside the default one the bar moved {:.2} mm",
            errors[2] * 1e3
        );
    }

    /// What `off` explains of what `truth` explains in `frame` (observation and candidate mask)
    /// under `config`, and whether it ranks below the truth; the truth must explain more than
    /// `at_least`.
    fn explained_against_truth(
        tool: &ToolModel,
        k: &Intrinsics,
        config: TrackerConfig,
        (observation, mask): (&Observation, &Mask),
        (truth, off): (Pose, Pose),
        at_least: f64,
    ) -> (f64, bool) {
        let mut tracker = Tracker::new(tool, k, config).unwrap();
        tracker.prepare(observation, mask).unwrap();
        let at_truth = tracker.compare(observation, &truth).unwrap();
        let off = tracker.compare(observation, &off).unwrap();
        assert!(at_truth.explained > at_least, "{at_truth:?}");
        (off.explained / at_truth.explained, off.rank() < at_truth.rank())
    }

    /// A bar (14 cm, 3 × 3 cm across: a handle) at the end of a slab of its cross-section that
    /// runs out of the picture (the forearm), all of one colour, so that only depth tells them
    /// apart: the bar moved 25 cm along the slab, inside it, matches the frame as well as the
    /// truth does. The held-tool prior weighs each matched pixel by its reach from the border
    /// along the surface: the far end of the bar counts in full, the slab near the border at
    /// the floor, a block off the arm in full; and the truth then explains clearly more.
    #[test]
    fn the_held_tool_prior_prefers_the_far_end_of_the_arm() {
        let world_from_tool = Pose::from_parts(
            Vector3::new(0.0, 0.0, 0.015),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        );
        let arm = crate::mesh::primitives::box_mesh([0.03, 0.73, 0.03]).unwrap();
        let block = crate::mesh::primitives::box_mesh([0.05, 0.05, 0.05]).unwrap();
        let (tool, camera, mut observation, frame) = bar_on_a_table(
            [0.14, 0.03, 0.03],
            world_from_tool,
            &[
                (arm, Pose::from_translation(0.0, -0.435, 0.015), 3),
                (block, Pose::from_translation(0.1, 0.25, 0.025), 4),
            ],
        );
        for px in &mut observation.rgb {
            *px = [150, 150, 150];
        }
        let k = camera.intrinsics.clone();
        let mask = mask_of(&frame, &[1, 3, 4]);
        let (w, h) = (k.width as usize, k.height as usize);
        let reach = border_reach(&observation, &mask, w, h, 0.1);
        let pixel = |x: f64, y: f64, z: f64| {
            let [u, v] = camera.project(&Point3::new(x, y, z)).unwrap();
            (v.round() as usize) * w + u.round() as usize
        };
        let (near_border, along, far_end, off_arm) = (
            reach[pixel(0.0, -0.34, 0.03)],
            reach[pixel(0.0, -0.15, 0.03)],
            reach[pixel(0.0, 0.065, 0.03)],
            reach[pixel(0.1, 0.25, 0.05)],
        );
        assert!(
            near_border < 0.2 && near_border < along && along < far_end && far_end > 0.9 && off_arm == 1.0,
            "reach near the border {near_border:.2}, along the arm {along:.2}, at the far end {far_end:.2}, off the arm {off_arm:.2}"
        );
        let truth = camera.world_from_camera.inverse() * world_from_tool;
        let along_arm = camera.world_from_camera.inverse() * Pose::from_translation(0.0, -0.25, 0.0) * world_from_tool;
        let ratios: Vec<(f64, bool)> = [1.0, 0.1]
            .into_iter()
            .map(|border_floor| {
                let config = TrackerConfig {
                    border_floor,
                    ..TrackerConfig::default()
                };
                explained_against_truth(&tool, &k, config, (&observation, &mask), (truth, along_arm), 50.0)
            })
            .collect();
        assert!(
            ratios[0].0 > 0.8,
            "without the prior the bar along the arm explains {:.2} of the truth's: the scene does not test it",
            ratios[0].0
        );
        assert!(
            ratios[1].0 < 0.6 && ratios[1].1,
            "with the prior the bar along the arm still explains {:.2} of the truth's (ranked below it: {})",
            ratios[1].0,
            ratios[1].1
        );
    }

    /// A table knife seen flat, registered the wrong way round: its blade's place taken by the
    /// handle and the other way about. Refined from there it stays wrong; turned half a turn
    /// about one of its short principal axes (through its middle, in its own frame) and refined,
    /// it is where it lies. One of the three turns is about its length.
    #[test]
    fn a_knife_registered_end_for_end_is_turned_back() {
        use crate::perception::mesh::MeshSource;
        use crate::tool::{ToolCategory, ToolLibrary};
        let knife = MeshSource::Template(None)
            .load(&ToolLibrary::builtin(), ToolCategory::Knife)
            .unwrap();
        let world_from_tool = Pose::from_parts(
            Vector3::new(-0.08, 0.02, 0.03),
            UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.4),
        );
        let (tool, camera, observation, frame) = tool_on_a_table(knife, world_from_tool, &[]);
        let k = camera.intrinsics.clone();
        let mask = mask_of(&frame, &[1]);
        let truth = camera.world_from_camera.inverse() * world_from_tool;
        let mut tracker = Tracker::new(&tool, &k, TrackerConfig::default()).unwrap();
        tracker.prepare(&observation, &mask).unwrap();

        let flips = tracker.model.flips;
        let along = flips
            .iter()
            .filter(|f| f.rotation().axis().is_some_and(|a| a.x.abs() > 0.99))
            .count();
        assert_eq!(along, 1, "one half turn about the knife's length (its x): {flips:?}");
        for flip in &flips {
            assert!(
                (flip.rotation().angle() - std::f64::consts::PI).abs() < 1e-9,
                "{flip:?}"
            );
        }

        let tree = rstar::RTree::bulk_load(tracker.candidate_points(&observation, &mask, 4000));
        let occluder = tracker.occluder();
        for flip in flips
            .iter()
            .filter(|f| f.rotation().axis().is_some_and(|a| a.x.abs() < 0.5))
        {
            let wrong = truth * *flip;
            let stays = tracker
                .refine_with(&observation, &mask, wrong, 12, Association::Nearest(&tree), occluder)
                .unwrap();
            let stays = tracker.refine(&observation, &mask, stays, 6).unwrap();
            assert!(
                tracker.pose_distance(&stays, &truth) > 0.03,
                "refined, the knife end for end comes within {:.1} mm of the truth: the scene does not test the turn",
                tracker.pose_distance(&stays, &truth) * 1e3
            );
            let turned = tracker.turned_over(&observation, &mask, &tree, &[wrong]).unwrap();
            let best = turned.iter().max_by(|a, b| a.1.rank().total_cmp(&b.1.rank())).unwrap();
            let off = tracker.pose_distance(&best.0, &truth);
            assert!(
                off < 0.003,
                "turned back, the best-ranked pose is {:.1} mm off",
                off * 1e3
            );
        }
    }

    /// The bar 6 mm nearer the camera than where it lies still matches within the 1 cm
    /// tolerance at every pixel (a tool laid along a forearm does the same): counted plainly
    /// it explains the frame as well as the truth; weighted by its residual it does not.
    #[test]
    fn a_pose_matching_a_few_millimetres_off_explains_less_than_the_truth() {
        let world_from_tool = Pose::from_translation(0.0, 0.0, 0.006);
        let (tool, camera, observation, frame) = bar_on_a_table([0.14, 0.05, 0.012], world_from_tool, &[]);
        let mask = mask_of(&frame, &[1]);
        let truth = camera.world_from_camera.inverse() * world_from_tool;
        let nearer = Pose::from_translation(0.0, 0.0, -0.006) * truth;
        let ratios: Vec<(f64, bool)> = [0.0, 0.003]
            .into_iter()
            .map(|match_sigma_m| {
                let config = TrackerConfig {
                    match_sigma_m,
                    ..TrackerConfig::default()
                };
                explained_against_truth(
                    &tool,
                    &camera.intrinsics,
                    config,
                    (&observation, &mask),
                    (truth, nearer),
                    100.0,
                )
            })
            .collect();
        assert!(
            ratios[0].0 > 0.8,
            "counted plainly the nearer pose explains {:.2} of the truth's: the offset does not test the weighting",
            ratios[0].0
        );
        assert!(
            ratios[1].0 < 0.3 && ratios[1].1,
            "weighted, the nearer pose still explains {:.2} of the truth's (ranked below it: {})",
            ratios[1].0,
            ratios[1].1
        );
    }

    /// A 35 cm bar (a ladle's handle) beside a 45 × 12 cm slab (the forearm), both kept by the
    /// segment stage. Seeds a third of the bar apart leave candidate points farther than the
    /// coarse stage's reach from every seed; with `seed_spacing_m` every candidate lies within
    /// it of a seed, and no two seeds are closer.
    #[test]
    fn registration_seeds_cover_the_candidates_within_the_spacing() {
        let world_from_tool = Pose::from_parts(
            Vector3::new(0.0, -0.05, 0.0075),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
        );
        let arm = crate::mesh::primitives::box_mesh([0.45, 0.12, 0.08]).unwrap();
        let (tool, camera, observation, frame) = bar_on_a_table(
            [0.35, 0.02, 0.015],
            world_from_tool,
            &[(arm, Pose::from_translation(0.05, 0.12, 0.04), 3)],
        );
        let k = camera.intrinsics.clone();
        let mask = mask_of(&frame, &[1, 3]);
        let reach = |spacing: f64| {
            let config = TrackerConfig {
                seeds: 200,
                seed_spacing_m: spacing,
                ..TrackerConfig::default()
            };
            let tracker = Tracker::new(&tool, &k, config).unwrap();
            let seeds = tracker.seeds(&observation, &mask);
            let points = tracker.candidate_points(&observation, &mask, 4000);
            let farthest = points
                .iter()
                .map(|p| {
                    let p = Point3::new(p[0], p[1], p[2]);
                    seeds.iter().map(|s| (s - p).norm()).fold(f64::INFINITY, f64::min)
                })
                .fold(0.0, f64::max);
            let closest_pair = seeds
                .iter()
                .enumerate()
                .flat_map(|(i, a)| seeds[i + 1..].iter().map(move |b| (a - b).norm()))
                .fold(f64::INFINITY, f64::min);
            (seeds.len(), farthest, closest_pair)
        };
        let (old_seeds, old_farthest, _) = reach(1.0);
        assert!(
            old_farthest > 0.08,
            "a third of the bar apart ({old_seeds} seeds) already reaches every point within {old_farthest:.3} m"
        );
        let (seeds, farthest, closest_pair) = reach(0.05);
        assert!(
            farthest <= 0.05,
            "{seeds} seeds leave a point {farthest:.3} m from the nearest"
        );
        assert!(closest_pair >= 0.05, "two seeds {closest_pair:.3} m apart");
        assert!(seeds > old_seeds, "{seeds} seeds against {old_seeds}");
    }

    #[test]
    fn fibonacci_points_are_unit_and_spread() {
        let points = fibonacci_sphere(42);
        assert!(points.iter().all(|p| (p.norm() - 1.0).abs() < 1e-12));
        let mean = points.iter().fold(Vector3::zeros(), |s, p| s + p) / 42.0;
        assert!(mean.norm() < 0.05, "{mean}");
        let closest = points
            .iter()
            .enumerate()
            .flat_map(|(i, a)| points[i + 1..].iter().map(move |b| (a - b).norm()))
            .fold(f64::INFINITY, f64::min);
        assert!(closest > 0.3, "{closest}");
    }

    #[test]
    fn interleaving_is_a_permutation() {
        let mut items: Vec<usize> = (0..37).collect();
        interleave(&mut items);
        let mut sorted = items.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..37).collect::<Vec<_>>());
        assert_eq!(&items[..4], &[0, 32, 16, 8]);
    }

    #[test]
    fn confidence_counts_occlusion_lightly() {
        let c = Comparison {
            rendered: 100,
            matched: 60,
            occluded: 40,
            ..Comparison::default()
        };
        assert!((c.confidence() - 60.0 / 70.0).abs() < 1e-12);
        let bad = Comparison {
            rendered: 100,
            matched: 40,
            violations: 60,
            ..Comparison::default()
        };
        assert!(bad.confidence() < 0.5 && bad.score() < 0.0);
    }

    /// Tracks of `ranks[s][t]`, track `s` sitting at `x = offsets[s]` metres.
    fn tracks_of(ranks: &[Vec<f64>], offsets: &[f64]) -> Vec<Vec<Option<TrackFrame>>> {
        ranks
            .iter()
            .zip(offsets)
            .map(|(r, &x)| {
                r.iter()
                    .map(|&rank| {
                        Some(TrackFrame {
                            pose: Pose::from_translation(x, 0.0, 0.5),
                            rank,
                        })
                    })
                    .collect()
            })
            .collect()
    }

    fn apart(a: &Pose, b: &Pose) -> f64 {
        (a.translation() - b.translation()).norm()
    }

    fn no_leap(_: &Pose, _: &Pose) -> f64 {
        0.0
    }

    #[test]
    fn a_track_that_leaps_away_and_back_loses_to_one_that_stays() {
        // Track 0 leaps 40 cm away on frames 4..8 where it ranks a little higher than track 1,
        // which stays where both are on the other frames.
        let mut tracks = tracks_of(&[vec![100.0; 12], vec![90.0; 12]], &[0.0, 0.0]);
        for frame in tracks[0].iter_mut().take(8).skip(4) {
            frame.as_mut().unwrap().pose = Pose::from_translation(0.4, 0.0, 0.5);
        }
        for frame in tracks[1].iter_mut().take(8).skip(4) {
            frame.as_mut().unwrap().rank = 80.0;
        }
        // Without a leap cost the higher rank wins (the tracks agree elsewhere: no switch cost).
        assert_eq!(select_tracks(&tracks, 2.0, &apart, &no_leap), vec![0; 12]);
        let leap = |a: &Pose, b: &Pose| if apart(a, b) > 0.1 { 3.0 } else { 0.0 };
        let chosen = select_tracks(&tracks, 2.0, &apart, &leap);
        assert_eq!(&chosen[4..8], &[1, 1, 1, 1], "{chosen:?}");
    }

    #[test]
    fn a_better_track_is_taken_over_a_stretch_but_not_for_one_frame() {
        let good_late = [vec![-50.0; 5], vec![100.0; 5]].concat();
        let good_early = [vec![100.0; 5], vec![-50.0; 5]].concat();
        // Against a track good throughout, the late one is never taken.
        let tracks = tracks_of(&[vec![100.0; 10], good_late.clone()], &[0.0, 0.1]);
        assert_eq!(select_tracks(&tracks, 2.0, &apart, &no_leap), vec![0; 10]);
        // Track 1 is far better over the second half: one switch, there.
        let tracks = tracks_of(&[good_early, good_late], &[0.0, 0.1]);
        assert_eq!(
            select_tracks(&tracks, 2.0, &apart, &no_leap),
            [vec![0; 5], vec![1; 5]].concat()
        );
        // One frame where the other track ranks higher is not worth two switches.
        let mut blip = vec![60.0; 10];
        blip[4] = 160.0;
        let tracks = tracks_of(&[vec![100.0; 10], blip.clone()], &[0.0, 0.1]);
        assert_eq!(select_tracks(&tracks, 2.0, &apart, &no_leap), vec![0; 10]);
        // Unless the tracks agree there: then switching costs nothing.
        let tracks = tracks_of(&[vec![100.0; 10], blip], &[0.0, 0.0]);
        let chosen = select_tracks(&tracks, 2.0, &apart, &no_leap);
        assert_eq!(chosen[4], 1);
        // Without a switch cost every frame takes its best track.
        let tracks = tracks_of(&[vec![100.0, 10.0, 100.0], vec![10.0, 100.0, 10.0]], &[0.0, 0.5]);
        assert_eq!(select_tracks(&tracks, 0.0, &apart, &no_leap), vec![0, 1, 0]);
    }

    #[test]
    fn frames_a_track_does_not_have_are_left_to_the_others() {
        let mut tracks = tracks_of(&[vec![10.0; 6], vec![100.0; 6]], &[0.0, 0.1]);
        for frame in tracks[1].iter_mut().take(3) {
            *frame = None;
        }
        let chosen = select_tracks(&tracks, 1.0, &apart, &no_leap);
        assert_eq!(&chosen[..3], &[0, 0, 0]);
        assert_eq!(&chosen[3..], &[1, 1, 1]);
        // A pose that explains nothing (rank − 1e9) counts as −2, not as minus a billion.
        let tracks = tracks_of(&[vec![100.0, -1e9, 100.0], vec![-1e9, 100.0, -1e9]], &[0.0, 0.1]);
        assert_eq!(select_tracks(&tracks, 2.5, &apart, &no_leap), vec![0, 0, 0]);
        assert!(select_tracks(&[], 1.0, &apart, &no_leap).is_empty());
    }
}
