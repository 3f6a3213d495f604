//! RGB-only tracking: the tool's pose from colour images alone, for footage without depth (a
//! phone video, the LM-O frames in `../shared/data`), by aligning the model's rendered silhouette
//! with the image.
//!
//! - **Registration** (no initial guess): a bank of silhouette templates — [`RgbTrackerConfig::views`]
//!   viewpoints on a Fibonacci sphere times [`RgbTrackerConfig::in_plane`] rotations about the
//!   optical axis, each rendered once with the engine's CPU renderer — is matched over the image
//!   at a range of distances by the orientation of the image's colour gradients (the
//!   gradient-response matching of LINE-2D, Hinterstoisser et al. 2012: each template point scores
//!   how well the quantized gradient orientations near its pixel agree with the silhouette's
//!   normal there). The best matches are refined (below) and ranked by [`RgbScore::rank`].
//! - **Refinement and tracking**: from a pose, Gauss–Newton on the silhouette's contour points.
//!   Each searches along its normal in the image for the most likely outline: where the image's
//!   gradient across the line is strong and the colours inside and outside differ the way the
//!   tool's and its surroundings' colour histograms (gathered along the same lines) say — the
//!   sparse region-based idea of SRT3D (Stoiber et al. 2022). The distance to it is the
//!   residual; the search range shrinks over the iterations. With a candidate mask that is not
//!   the whole image (`--mask-from`), the mask's inside counts as the tool's colour.
//! - **Symmetry**: as in the depth tracker, spin about a continuous symmetry axis is removed from
//!   every update and after a re-registration the equivalent pose nearest the last is kept.
//!
//! Without depth, distance comes only from apparent size: expect depth errors of a few percent
//! of the distance, larger than the lateral ones.

use nalgebra::{Matrix6, Point3, UnitQuaternion, Vector3, Vector6};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::episode::Intrinsics;
use crate::pose::Pose;

use super::PerceptionError;
use super::clip::Observation;
use super::mesh::ToolModel;
use super::segment::Mask;
use super::track::{
    Comparison, FrameEstimate, ModelView, Score, Symmetries, TOOL_INSTANCE, apply_update, facing_camera,
    fibonacci_sphere, keep_better, reregister_now,
};

/// Settings of the [`RgbTracker`] (`[track_rgb]` in `assets/configs/pipeline.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RgbTrackerConfig {
    /// Template viewpoints (Fibonacci sphere).
    pub views: usize,
    /// Template rotations about the optical axis per viewpoint.
    pub in_plane: usize,
    /// Distances searched (m): nearest and farthest; clamped to where the tool spans between
    /// 24 px and the image's height.
    pub depth_range_m: [f64; 2],
    /// Ratio between neighbouring searched distances.
    pub depth_step: f64,
    /// Points per silhouette template.
    pub template_points: usize,
    /// Template matches scored at full resolution.
    pub screen_top: usize,
    /// Of those, the best refined and ranked in full.
    pub refine_top: usize,
    /// Gauss–Newton iterations per refinement (tracking and registration).
    pub iterations: usize,
    /// Half-length of the search line of the first iteration, in pixels of a 640-pixel-wide
    /// image (scaled with the width); it shrinks to a quarter by the last.
    pub search_px: f64,
    /// Contour points per iteration.
    pub contour_points: usize,
    /// Colour-gradient magnitude (Sobel, 0–255 channels) that counts as an edge.
    pub gradient_threshold: f64,
    /// Below this confidence the track is lost and the frame is registered afresh.
    pub lost_confidence: f64,
    /// After a re-registration that did not recover the track, frames to wait before the next.
    pub retry_after_frames: usize,
}

impl Default for RgbTrackerConfig {
    fn default() -> Self {
        Self {
            views: 42,
            in_plane: 10,
            depth_range_m: [0.25, 1.6],
            depth_step: 1.12,
            template_points: 48,
            screen_top: 300,
            refine_top: 30,
            iterations: 14,
            search_px: 24.0,
            contour_points: 200,
            gradient_threshold: 60.0,
            lost_confidence: 0.5,
            retry_after_frames: 10,
        }
    }
}

impl RgbTrackerConfig {
    /// Checks every field; the error names the one out of range.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        let bad = |field, value: String, reason| Err(PerceptionError::Config { field, value, reason });
        if self.views == 0 || self.in_plane == 0 || self.refine_top == 0 || self.iterations == 0 {
            return bad(
                "track_rgb.views/in_plane/refine_top/iterations",
                format!(
                    "{}/{}/{}/{}",
                    self.views, self.in_plane, self.refine_top, self.iterations
                ),
                "must all be at least 1",
            );
        }
        let [near, far] = self.depth_range_m;
        if !(near > 0.0 && far > near && far < 100.0) {
            return bad(
                "track_rgb.depth_range_m",
                format!("{:?}", self.depth_range_m),
                "must be [near, far] with 0 < near < far < 100",
            );
        }
        if !(self.depth_step > 1.001 && self.depth_step < 2.0) {
            return bad(
                "track_rgb.depth_step",
                self.depth_step.to_string(),
                "must be in (1.001, 2)",
            );
        }
        if self.template_points < 8 || self.contour_points < 12 {
            return bad(
                "track_rgb.template_points/contour_points",
                format!("{}/{}", self.template_points, self.contour_points),
                "must be at least 8 and 12",
            );
        }
        if !(self.search_px >= 2.0 && self.search_px <= 200.0) {
            return bad("track_rgb.search_px", self.search_px.to_string(), "must be in [2, 200]");
        }
        if !(self.gradient_threshold > 0.0 && self.gradient_threshold < 4000.0) {
            return bad(
                "track_rgb.gradient_threshold",
                self.gradient_threshold.to_string(),
                "must be in (0, 4000)",
            );
        }
        if !(0.0..1.0).contains(&self.lost_confidence) {
            return bad(
                "track_rgb.lost_confidence",
                self.lost_confidence.to_string(),
                "must be in [0, 1)",
            );
        }
        Ok(())
    }
}

/// How well the silhouette at a pose fits the image.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RgbScore {
    /// Contour points scored (in the image, off its border).
    pub contour: usize,
    /// Of those, the ones with an image edge of the outline's orientation within 2 px.
    pub on_edge: usize,
    /// Mean probability of the tool's colour inside the outline minus outside it, along the
    /// contour's normals (−1 … 1).
    pub separation: f64,
    /// Of the contour points, the share with such an edge 4–6 px inside or outside instead (half
    /// each): what the same outline finds off its place, so in texture or clutter, where edges
    /// are everywhere, agreement alone proves nothing.
    pub off_edge: f64,
    /// Pixels the model covers.
    pub rendered: usize,
    /// Of those, the share outside the candidate mask (0 when the candidates are the whole
    /// image): a silhouette spilling over what differs from the background is not the tool.
    pub outside_mask: f64,
}

impl Score for RgbScore {
    fn confidence(&self) -> f64 {
        RgbScore::confidence(self)
    }

    fn rank(&self) -> f64 {
        RgbScore::rank(self)
    }
}

impl RgbScore {
    /// Confidence in `[0, 1]`: the share of the outline on an image edge of its orientation,
    /// times the share of the silhouette on the candidate mask.
    pub fn confidence(&self) -> f64 {
        if self.contour == 0 {
            0.0
        } else {
            self.on_edge as f64 / self.contour as f64 * (1.0 - self.outside_mask)
        }
    }

    /// Ranking score of hypotheses: the confidence less what the outline finds off its place,
    /// plus half the colour separation.
    pub fn rank(&self) -> f64 {
        if self.contour < 12 {
            return -1e9;
        }
        self.confidence() - self.off_edge + 0.5 * self.separation
    }

    /// The score in the depth tracker's terms, for the pipeline's quality record: every rendered
    /// pixel is "unknown" (no depth).
    pub fn comparison(&self) -> Comparison {
        Comparison {
            rendered: self.rendered,
            unknown: self.rendered,
            edges: self.on_edge,
            continued: self.contour - self.on_edge,
            ..Comparison::default()
        }
    }
}

/// One silhouette template: outline points relative to the principal point, rendered with the
/// tool's origin on the optical axis at the reference distance.
#[derive(Debug, Clone)]
struct Template {
    rotation: UnitQuaternion<f64>,
    /// `(du, dv, orientation bin)` at the reference distance (px).
    points: Vec<(f32, f32, u8)>,
}

/// Per-frame image features.
#[derive(Debug, Clone, Default)]
struct Features {
    width: usize,
    height: usize,
    /// Colour gradient per pixel (the channel of largest magnitude), full resolution.
    gx: Vec<f32>,
    gy: Vec<f32>,
    /// Downsampling of the search image.
    factor: usize,
    coarse_width: usize,
    coarse_height: usize,
    /// Per coarse pixel, the quantized gradient orientations present near it (bit per bin).
    spread: Vec<u8>,
    /// The candidate mask, when it is not the whole image (full and coarse resolution).
    mask: Option<(Mask, Vec<bool>)>,
}

/// Orientation bins over 0–180°.
const BINS: usize = 8;

/// Score of a template orientation against the orientations present at a pixel (0–4).
fn response_table() -> Vec<[u8; 256]> {
    (0..BINS)
        .map(|o| {
            let mut row = [0u8; 256];
            for (m, r) in row.iter_mut().enumerate() {
                let mut best = 0u8;
                for b in 0..BINS {
                    if m & (1 << b) == 0 {
                        continue;
                    }
                    let d = (o as i64 - b as i64).rem_euclid(BINS as i64);
                    let d = d.min(BINS as i64 - d);
                    best = best.max([4u8, 3, 1, 0, 0][d as usize]);
                }
                *r = best;
            }
            row
        })
        .collect()
}

/// Orientation bin of a direction (mod 180°).
fn bin_of(x: f64, y: f64) -> u8 {
    let a = y.atan2(x).rem_euclid(std::f64::consts::PI);
    ((a / std::f64::consts::PI * BINS as f64) as usize).min(BINS - 1) as u8
}

/// Sobel gradient of an RGB image after a [1 2 1] blur, per pixel the channel with the largest
/// magnitude.
fn colour_gradient(rgb: &[[u8; 3]], w: usize, h: usize) -> (Vec<f32>, Vec<f32>) {
    let mut blurred = vec![[0f32; 3]; w * h];
    let at = |u: i64, v: i64| (v.clamp(0, h as i64 - 1) as usize) * w + u.clamp(0, w as i64 - 1) as usize;
    let mut tmp = vec![[0f32; 3]; w * h];
    for v in 0..h as i64 {
        for u in 0..w as i64 {
            let (a, b, c) = (rgb[at(u - 1, v)], rgb[at(u, v)], rgb[at(u + 1, v)]);
            let out = &mut tmp[at(u, v)];
            for k in 0..3 {
                out[k] = (f32::from(a[k]) + 2.0 * f32::from(b[k]) + f32::from(c[k])) * 0.25;
            }
        }
    }
    for v in 0..h as i64 {
        for u in 0..w as i64 {
            let (a, b, c) = (tmp[at(u, v - 1)], tmp[at(u, v)], tmp[at(u, v + 1)]);
            let out = &mut blurred[at(u, v)];
            for k in 0..3 {
                out[k] = (a[k] + 2.0 * b[k] + c[k]) * 0.25;
            }
        }
    }
    let mut gx = vec![0f32; w * h];
    let mut gy = vec![0f32; w * h];
    for v in 0..h as i64 {
        for u in 0..w as i64 {
            let p = |du: i64, dv: i64| blurred[at(u + du, v + dv)];
            let mut best = (0f32, 0f32, -1f32);
            for k in 0..3 {
                let x =
                    (p(1, -1)[k] + 2.0 * p(1, 0)[k] + p(1, 1)[k]) - (p(-1, -1)[k] + 2.0 * p(-1, 0)[k] + p(-1, 1)[k]);
                let y =
                    (p(-1, 1)[k] + 2.0 * p(0, 1)[k] + p(1, 1)[k]) - (p(-1, -1)[k] + 2.0 * p(0, -1)[k] + p(1, -1)[k]);
                let m = x * x + y * y;
                if m > best.2 {
                    best = (x, y, m);
                }
            }
            let i = at(u, v);
            gx[i] = best.0;
            gy[i] = best.1;
        }
    }
    (gx, gy)
}

impl Features {
    fn of(frame: &Observation, candidates: &Mask, w: usize, h: usize, threshold: f64) -> Features {
        let (gx, gy) = colour_gradient(&frame.rgb, w, h);
        // The search image: about 320 px wide.
        let factor = (w / 320).max(1);
        let (cw, ch) = (w / factor, h / factor);
        let mut small = vec![[0u8; 3]; cw * ch];
        for v in 0..ch {
            for u in 0..cw {
                let mut sum = [0u32; 3];
                for dv in 0..factor {
                    for du in 0..factor {
                        let p = frame.rgb[(v * factor + dv) * w + u * factor + du];
                        for k in 0..3 {
                            sum[k] += u32::from(p[k]);
                        }
                    }
                }
                let n = (factor * factor) as u32;
                small[v * cw + u] = sum.map(|s| (s / n) as u8);
            }
        }
        let (sx, sy) = colour_gradient(&small, cw, ch);
        let threshold = threshold as f32;
        let mut raw = vec![u8::MAX; cw * ch];
        for i in 0..cw * ch {
            if sx[i] * sx[i] + sy[i] * sy[i] >= threshold * threshold {
                raw[i] = bin_of(f64::from(sx[i]), f64::from(sy[i]));
            }
        }
        // Each pixel keeps the orientation most of its 3 × 3 neighbourhood agrees on (at least
        // 4 of 9), as LINE-2D does: noise and texture give no stable orientation.
        let mut bins = vec![0u8; cw * ch];
        for v in 1..ch.saturating_sub(1) {
            for u in 1..cw.saturating_sub(1) {
                if raw[v * cw + u] == u8::MAX {
                    continue;
                }
                let mut votes = [0u8; BINS];
                for dv in 0..3 {
                    for du in 0..3 {
                        let b = raw[(v + dv - 1) * cw + u + du - 1];
                        if b != u8::MAX {
                            votes[b as usize] += 1;
                        }
                    }
                }
                let (best, &count) = votes.iter().enumerate().max_by_key(|(_, c)| **c).unwrap_or((0, &0));
                if count >= 4 {
                    bins[v * cw + u] = 1 << best;
                }
            }
        }
        // Spread over a 3 × 3 neighbourhood, so that a template a pixel off still scores.
        let radius = 1i64;
        let mut spread = vec![0u8; cw * ch];
        for v in 0..ch as i64 {
            for u in 0..cw as i64 {
                let mut m = 0u8;
                for dv in -radius..=radius {
                    for du in -radius..=radius {
                        let (x, y) = (u + du, v + dv);
                        if x >= 0 && y >= 0 && x < cw as i64 && y < ch as i64 {
                            m |= bins[y as usize * cw + x as usize];
                        }
                    }
                }
                spread[v as usize * cw + u as usize] = m;
            }
        }
        let informative = candidates.count() < w * h * 9 / 10;
        let mask = informative.then(|| {
            let near = candidates.dilated(2 * factor);
            let coarse: Vec<bool> = (0..cw * ch)
                .map(|i| near.get((i % cw) * factor, (i / cw) * factor))
                .collect();
            (candidates.clone(), coarse)
        });
        // With a candidate mask, only orientations on it count: a template over the table's
        // edges scores nothing.
        if let Some((_, coarse)) = &mask {
            for (m, &inside) in spread.iter_mut().zip(coarse) {
                if !inside {
                    *m = 0;
                }
            }
        }
        Features {
            width: w,
            height: h,
            gx,
            gy,
            factor,
            coarse_width: cw,
            coarse_height: ch,
            spread,
            mask,
        }
    }

    fn gradient(&self, u: i64, v: i64) -> Option<(f64, f64)> {
        if u < 0 || v < 0 || u >= self.width as i64 || v >= self.height as i64 {
            return None;
        }
        let i = v as usize * self.width + u as usize;
        Some((f64::from(self.gx[i]), f64::from(self.gy[i])))
    }
}

/// A contour point of the rendered silhouette.
struct ContourPoint {
    /// Its pixel.
    pixel: (f64, f64),
    /// Outward unit normal in the image.
    normal: (f64, f64),
    /// The model point seen there (camera frame).
    point: Point3<f64>,
}

/// Colour histograms (8 levels per channel) of the tool and its surroundings.
struct Histograms {
    inside: Vec<f32>,
    outside: Vec<f32>,
}

fn colour_bin(c: [u8; 3]) -> usize {
    (usize::from(c[0] >> 5) << 6) | (usize::from(c[1] >> 5) << 3) | usize::from(c[2] >> 5)
}

impl Histograms {
    /// `self` moved a share `rate` toward `other`.
    fn blended(&self, other: &Histograms, rate: f32) -> Histograms {
        let mix = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (1.0 - rate) * x + rate * y).collect();
        Histograms {
            inside: mix(&self.inside, &other.inside),
            outside: mix(&self.outside, &other.outside),
        }
    }

    /// Probability that a pixel of colour `c` is the tool's.
    fn p_inside(&self, c: [u8; 3]) -> f64 {
        let b = colour_bin(c);
        let (f, g) = (f64::from(self.inside[b]), f64::from(self.outside[b]));
        (f / (f + g)).clamp(0.02, 0.98)
    }
}

/// Follows one tool through the colour frames of one camera. Keep one per clip.
pub struct RgbTracker {
    config: RgbTrackerConfig,
    intrinsics: Intrinsics,
    templates: Vec<Template>,
    reference_z: f64,
    diameter: f64,
    response: Vec<[u8; 256]>,
    symmetries: Symmetries,
    view: ModelView,
    previous: Option<Pose>,
    cooldown: usize,
    features: Features,
    /// The tool's and its surroundings' colours, learnt along the outline of the frames tracked
    /// so far (a slow running average): a model taken afresh at each pose would call whatever the
    /// silhouette covers the tool's colour, the hand over it included.
    colours: Option<Histograms>,
}

impl std::fmt::Debug for RgbTracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RgbTracker").field("config", &self.config).finish()
    }
}

impl RgbTracker {
    /// A tracker for `tool` seen through `intrinsics`; renders its template bank.
    pub fn new(tool: &ToolModel, intrinsics: &Intrinsics, config: RgbTrackerConfig) -> Result<Self, PerceptionError> {
        config.validate()?;
        super::clip::check_intrinsics(std::path::Path::new("intrinsics"), intrinsics)?;
        let diameter = tool.mesh.diameter();
        if !(diameter.is_finite() && diameter > 1e-4) {
            return Err(PerceptionError::Mesh {
                origin: tool.origin.clone(),
                message: "the mesh has no extent to track".into(),
            });
        }
        let h = intrinsics.height as usize;
        // The reference distance: the tool spans about 40 % of the image's height.
        let reference_z = (diameter * intrinsics.fy / (0.4 * h as f64)).max(2.0 * diameter);
        let mut tracker = Self {
            config,
            intrinsics: intrinsics.clone(),
            templates: Vec::new(),
            reference_z,
            diameter,
            response: response_table(),
            symmetries: Symmetries::of(tool)?,
            view: ModelView::new(tool, intrinsics)?,
            previous: None,
            cooldown: 0,
            features: Features::default(),
            colours: None,
        };
        let mut templates = Vec::new();
        for toward_camera in fibonacci_sphere(tracker.config.views) {
            let r_view = facing_camera(&toward_camera);
            for k in 0..tracker.config.in_plane {
                let angle = std::f64::consts::TAU * k as f64 / tracker.config.in_plane as f64;
                let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle) * r_view;
                let pose = Pose::from_parts(Vector3::new(0.0, 0.0, reference_z), rotation);
                let contour = tracker.contour(&pose, usize::MAX)?;
                let points = spread_out(&contour, tracker.config.template_points)
                    .into_iter()
                    .map(|c| {
                        (
                            (c.pixel.0 - intrinsics.cx) as f32,
                            (c.pixel.1 - intrinsics.cy) as f32,
                            bin_of(c.normal.0, c.normal.1),
                        )
                    })
                    .collect::<Vec<_>>();
                if points.len() >= 8 {
                    templates.push(Template { rotation, points });
                }
            }
        }
        if templates.is_empty() {
            return Err(PerceptionError::Mesh {
                origin: tool.origin.clone(),
                message: "no view of the mesh has an outline to match".into(),
            });
        }
        tracker.templates = templates;
        Ok(tracker)
    }

    /// Forgets the track: the next frame is registered afresh.
    pub fn reset(&mut self) {
        self.previous = None;
        self.cooldown = 0;
        self.colours = None;
    }

    /// Continues the track from `camera_from_tool` as if the last frame had ended there.
    pub fn start_from(&mut self, camera_from_tool: Pose) {
        self.previous = Some(camera_from_tool);
        self.cooldown = 0;
    }

    fn check_frame(&self, frame: &Observation, candidates: &Mask) -> Result<(), PerceptionError> {
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        if (candidates.width, candidates.height) != (w, h) || frame.rgb.len() != w * h {
            return Err(PerceptionError::Config {
                field: "track_rgb",
                value: format!("{}×{}", candidates.width, candidates.height),
                reason: "the mask and the image must have the intrinsics' size",
            });
        }
        Ok(())
    }

    fn prepare(&mut self, frame: &Observation, candidates: &Mask) {
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        self.features = Features::of(frame, candidates, w, h, self.config.gradient_threshold);
    }

    /// Estimates the pose in `frame`: refinement from the previous frame, or registration when
    /// there is none or the track is lost.
    pub fn step(&mut self, frame: &Observation, candidates: &Mask) -> Result<FrameEstimate, PerceptionError> {
        self.check_frame(frame, candidates)?;
        self.prepare(frame, candidates);
        let mut registered = false;
        let (mut pose, mut score) = match self.previous {
            Some(previous) => {
                let pose = self.refine(frame, previous, self.config.iterations)?;
                (pose, self.score(frame, &pose)?)
            }
            None => {
                registered = true;
                self.register_prepared(frame, None)?
            }
        };
        let lost_below = self.config.lost_confidence;
        if reregister_now(&mut self.cooldown, registered, score.confidence(), lost_below) {
            let again = self.register_prepared(frame, Some(pose))?;
            let retry = self.config.retry_after_frames;
            (pose, score, registered) = keep_better((pose, score), again, &mut self.cooldown, lost_below, retry);
        }
        if registered && let Some(previous) = self.previous {
            pose = self.closest_equivalent(&pose, &previous);
        }
        let confidence = score.confidence();
        // Learn the colours at the final pose, unless the track is lost there.
        if confidence >= self.config.lost_confidence {
            let length = (8.0 * self.intrinsics.width as f64 / 640.0).round().max(3.0) as i64;
            let contour = self.contour(&pose, self.config.contour_points)?;
            let fresh = self.histograms(frame, &contour, length);
            self.colours = Some(match &self.colours {
                Some(learnt) if !registered => learnt.blended(&fresh, 0.1),
                _ => fresh,
            });
        }
        self.view.render(&pose)?;
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        let mut silhouette = Mask::empty(w, h);
        for (i, &id) in self.view.frame().mask().iter().enumerate() {
            silhouette.data[i] = id == TOOL_INSTANCE;
        }
        self.previous = Some(pose);
        Ok(FrameEstimate {
            camera_from_tool: pose,
            comparison: score.comparison(),
            confidence,
            lost: confidence < self.config.lost_confidence,
            registered,
            visible: silhouette.clone(),
            silhouette,
        })
    }

    /// Registration with no initial guess (see the module docs): the best pose and its score.
    pub fn register(&mut self, frame: &Observation, candidates: &Mask) -> Result<(Pose, RgbScore), PerceptionError> {
        self.check_frame(frame, candidates)?;
        self.prepare(frame, candidates);
        self.register_prepared(frame, None)
    }

    /// Registration's first stage on `frame`: the template matches, best first, as
    /// `(score in [0, 1], pose)` (one per template and distance).
    pub fn template_matches(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
    ) -> Result<Vec<(f64, Pose)>, PerceptionError> {
        self.check_frame(frame, candidates)?;
        self.prepare(frame, candidates);
        Ok(self.matches())
    }

    /// The template matches of the prepared frame, best first: `(score, pose)`.
    fn matches(&self) -> Vec<(f64, Pose)> {
        let f = &self.features;
        let k = &self.intrinsics;
        let (cw, ch) = (f.coarse_width as i64, f.coarse_height as i64);
        let h = self.intrinsics.height as f64;
        let [near, far] = self.config.depth_range_m;
        // The tool spans at most the image's height and at least 40 px.
        let near = near.max(self.diameter * k.fy / h);
        let far = far.min(self.diameter * k.fy / 40.0).max(near);
        let mut depths = vec![near];
        while let Some(&z) = depths.last() {
            if z * self.config.depth_step > far {
                break;
            }
            depths.push(z * self.config.depth_step);
        }
        let factor = f.factor as f64;
        let mut found: Vec<(f64, Pose)> = self
            .templates
            .par_iter()
            .flat_map_iter(|t| {
                let mut out = Vec::new();
                for &z in &depths {
                    let s = self.reference_z / z / factor;
                    let points: Vec<(i64, i64, u8)> = t
                        .points
                        .iter()
                        .map(|&(du, dv, o)| {
                            (
                                (f64::from(du) * s).round() as i64,
                                (f64::from(dv) * s).round() as i64,
                                o,
                            )
                        })
                        .collect();
                    let (min_u, max_u) = points
                        .iter()
                        .fold((i64::MAX, i64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
                    let (min_v, max_v) = points
                        .iter()
                        .fold((i64::MAX, i64::MIN), |a, p| (a.0.min(p.1), a.1.max(p.1)));
                    let (mean_u, mean_v) = (
                        points.iter().map(|p| p.0).sum::<i64>() / points.len() as i64,
                        points.iter().map(|p| p.1).sum::<i64>() / points.len() as i64,
                    );
                    let early = (points.len() / 8).max(4);
                    let mut best = (0u32, 0i64, 0i64);
                    let mut v = -min_v;
                    while v < ch - max_v {
                        let mut u = -min_u;
                        while u < cw - max_u {
                            let inside = f.mask.as_ref().is_none_or(|(_, coarse)| {
                                coarse
                                    .get(((v + mean_v) * cw + u + mean_u) as usize)
                                    .copied()
                                    .unwrap_or(false)
                            });
                            if inside {
                                // The first eighth of the points (spread over the outline)
                                // must already score half marks, else the rest is skipped.
                                let mut sum = 0u32;
                                for (j, &(du, dv, o)) in points.iter().enumerate() {
                                    let m = f.spread[((v + dv) * cw + u + du) as usize];
                                    sum += u32::from(self.response[o as usize][m as usize]);
                                    if j + 1 == early && sum < 2 * early as u32 {
                                        break;
                                    }
                                }
                                if sum > best.0 {
                                    best = (sum, u, v);
                                }
                            }
                            u += 2;
                        }
                        v += 2;
                    }
                    if best.0 == 0 {
                        continue;
                    }
                    let score = f64::from(best.0) / (4.0 * points.len() as f64);
                    // The tool's origin at that pixel and distance; the template's rotation
                    // turned with the line of sight.
                    let (u, v) = (
                        best.1 as f64 * factor + 0.5 * (factor - 1.0),
                        best.2 as f64 * factor + 0.5 * (factor - 1.0),
                    );
                    let ray = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0).normalize();
                    let turn =
                        UnitQuaternion::rotation_between(&Vector3::z(), &ray).unwrap_or_else(UnitQuaternion::identity);
                    out.push((score, Pose::from_parts(ray * z, turn * t.rotation)));
                }
                out
            })
            .collect();
        found.sort_by(|a, b| b.0.total_cmp(&a.0));
        found
    }

    fn register_prepared(
        &mut self,
        frame: &Observation,
        track: Option<Pose>,
    ) -> Result<(Pose, RgbScore), PerceptionError> {
        let matches = self.matches();
        // The best matches re-ranked by the full-resolution score at their pose (the coarse
        // search saturates in texture), the best of those refined.
        let mut screened = Vec::new();
        for &(_, pose) in matches.iter().take(self.config.screen_top) {
            screened.push((self.score(frame, &pose)?.rank(), pose));
        }
        screened.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut best: Option<(Pose, RgbScore)> = None;
        let starts: Vec<Pose> = screened
            .iter()
            .take(self.config.refine_top)
            .map(|m| m.1)
            .chain(track)
            .collect();
        let mut refined = Vec::new();
        for start in starts {
            let pose = self.refine(frame, start, self.config.iterations)?;
            let score = self.score(frame, &pose)?;
            refined.push((pose, score));
        }
        refined.sort_by(|a, b| b.1.rank().total_cmp(&a.1.rank()));
        // Distance is the least held: the three best are also tried nearer and farther along
        // their line of sight (the outline keeps its place in the image, it only grows or
        // shrinks), refined again.
        for (pose, score) in refined.into_iter().take(3) {
            if best.as_ref().is_none_or(|(_, b)| score.rank() > b.rank()) {
                best = Some((pose, score));
            }
            for factor in [0.8, 0.87, 0.93, 1.07, 1.15, 1.25] {
                let start = Pose::from_parts(pose.translation() * factor, pose.rotation());
                let pose = self.refine(frame, start, self.config.iterations / 2)?;
                let score = self.score(frame, &pose)?;
                if best.as_ref().is_none_or(|(_, b)| score.rank() > b.rank()) {
                    best = Some((pose, score));
                }
            }
        }
        match best {
            Some(b) => Ok(b),
            None => {
                let pose = Pose::from_translation(0.0, 0.0, 0.5);
                Ok((pose, self.score(frame, &pose)?))
            }
        }
    }

    /// The outline of the model rendered at `pose`: at most `most` covered pixels with an
    /// uncovered 4-neighbour, evenly taken, with their outward normals and model points.
    fn contour(&mut self, pose: &Pose, most: usize) -> Result<Vec<ContourPoint>, PerceptionError> {
        self.view.render(pose)?;
        let k = &self.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let mask = self.view.frame().mask();
        let depth = self.view.frame().depth();
        let covered = |u: i64, v: i64| {
            u >= 0
                && v >= 0
                && (u as usize) < w
                && (v as usize) < h
                && mask[v as usize * w + u as usize] == TOOL_INSTANCE
        };
        let mut all = Vec::new();
        for v in 1..h.saturating_sub(1) as i64 {
            for u in 1..w.saturating_sub(1) as i64 {
                if !covered(u, v) {
                    continue;
                }
                if covered(u - 1, v) && covered(u + 1, v) && covered(u, v - 1) && covered(u, v + 1) {
                    continue;
                }
                // Outward normal: against the gradient of coverage over the 3 × 3 neighbourhood.
                let c = |du: i64, dv: i64| f64::from(u8::from(covered(u + du, v + dv)));
                let gx = (c(1, -1) + 2.0 * c(1, 0) + c(1, 1)) - (c(-1, -1) + 2.0 * c(-1, 0) + c(-1, 1));
                let gy = (c(-1, 1) + 2.0 * c(0, 1) + c(1, 1)) - (c(-1, -1) + 2.0 * c(0, -1) + c(1, -1));
                let norm = (gx * gx + gy * gy).sqrt();
                if norm < 1e-9 {
                    continue;
                }
                let z = f64::from(depth[v as usize * w + u as usize]);
                if z <= 0.0 {
                    continue;
                }
                let (pu, pv) = (u as f64, v as f64);
                all.push(ContourPoint {
                    pixel: (pu, pv),
                    normal: (-gx / norm, -gy / norm),
                    point: Point3::new((pu - k.cx) / k.fx * z, (pv - k.cy) / k.fy * z, z),
                });
            }
        }
        if all.len() > most {
            let stride = all.len() as f64 / most as f64;
            all = (0..most)
                .map(|i| (i as f64 * stride) as usize)
                .filter_map(|i| all.get(i))
                .map(|c| ContourPoint {
                    pixel: c.pixel,
                    normal: c.normal,
                    point: c.point,
                })
                .collect();
        }
        Ok(all)
    }

    /// Colour of the frame at a pixel, `None` off the image.
    fn colour(frame: &Observation, w: usize, h: usize, u: i64, v: i64) -> Option<[u8; 3]> {
        (u >= 0 && v >= 0 && (u as usize) < w && (v as usize) < h).then(|| frame.rgb[v as usize * w + u as usize])
    }

    /// Tool and surroundings histograms from the pixels just inside and just outside `contour`.
    fn histograms(&self, frame: &Observation, contour: &[ContourPoint], length: i64) -> Histograms {
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        let mut inside = vec![1f32; 512];
        let mut outside = vec![1f32; 512];
        for c in contour {
            for d in 1..=length {
                let (ui, vi) = (
                    (c.pixel.0 - c.normal.0 * d as f64).round() as i64,
                    (c.pixel.1 - c.normal.1 * d as f64).round() as i64,
                );
                if let Some(col) = Self::colour(frame, w, h, ui, vi) {
                    inside[colour_bin(col)] += 1.0;
                }
                let (uo, vo) = (
                    (c.pixel.0 + c.normal.0 * d as f64).round() as i64,
                    (c.pixel.1 + c.normal.1 * d as f64).round() as i64,
                );
                if let Some(col) = Self::colour(frame, w, h, uo, vo) {
                    outside[colour_bin(col)] += 1.0;
                }
            }
        }
        let (si, so) = (inside.iter().sum::<f32>(), outside.iter().sum::<f32>());
        inside.iter_mut().for_each(|x| *x /= si);
        outside.iter_mut().for_each(|x| *x /= so);
        Histograms { inside, outside }
    }

    /// Probability that the pixel is the tool's: its colour, and the candidate mask when there is one.
    fn p_tool(&self, hist: &Histograms, frame: &Observation, u: i64, v: i64) -> Option<f64> {
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        let col = Self::colour(frame, w, h, u, v)?;
        let p = hist.p_inside(col);
        Some(match &self.features.mask {
            Some((mask, _)) => 0.5 * p + if mask.get(u as usize, v as usize) { 0.45 } else { 0.05 },
            None => p,
        })
    }

    /// Refines `pose` by `iterations` Gauss–Newton steps on the contour (see the module docs).
    fn refine(&mut self, frame: &Observation, mut pose: Pose, iterations: usize) -> Result<Pose, PerceptionError> {
        let k = self.intrinsics.clone();
        let scale = k.width as f64 / 640.0;
        let first = (self.config.search_px * scale).max(4.0);
        let last = (first / 4.0).max(3.0);
        for it in 0..iterations {
            let length = if iterations <= 1 {
                last
            } else {
                first + (last - first) * it as f64 / (iterations - 1) as f64
            };
            let contour = self.contour(&pose, self.config.contour_points)?;
            if contour.len() < 12 {
                break;
            }
            let l = length.round() as i64;
            let fresh = self.histograms(frame, &contour, l);
            let hist = match &self.colours {
                Some(learnt) => learnt.blended(&fresh, 0.2),
                None => fresh,
            };
            let mut jtj = Matrix6::<f64>::zeros();
            let mut jtr = Vector6::<f64>::zeros();
            let mut used = 0;
            let sigma = (0.25 * length).max(2.0);
            for c in &contour {
                let Some(d) = self.best_outline(frame, &hist, c, l) else {
                    continue;
                };
                let p = c.point;
                let (u, v) = (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
                let (nu, nv) = c.normal;
                let r = nu * (u - c.pixel.0) + nv * (v - c.pixel.1) - d;
                let du_dc = Vector3::new(k.fx / p.z, 0.0, -k.fx * p.x / (p.z * p.z));
                let dv_dc = Vector3::new(0.0, k.fy / p.z, -k.fy * p.y / (p.z * p.z));
                let a = du_dc * nu + dv_dc * nv;
                let x = r / sigma;
                let weight = 1.0 / (1.0 + x * x).powi(2);
                let jr = p.coords.cross(&a);
                let j = Vector6::new(jr.x, jr.y, jr.z, a.x, a.y, a.z);
                jtj += weight * j * j.transpose();
                jtr += weight * j * r;
                used += 1;
            }
            if used < 12 {
                break;
            }
            // Levenberg–Marquardt damping: contours leave distance and some rotations weakly
            // held, and a damped step cannot fly off.
            for d in 0..6 {
                jtj[(d, d)] += 1e-3 * jtj[(d, d)] + 1e-9;
            }
            let Some(cholesky) = jtj.cholesky() else { break };
            let mut xi = cholesky.solve(&(-jtr));
            self.symmetries.remove_spin(&mut xi, &pose);
            if !xi.iter().all(|x| x.is_finite()) {
                break;
            }
            // At most a tenth of the distance and 0.3 rad per step.
            let omega = Vector3::new(xi[0], xi[1], xi[2]);
            let omega = if omega.norm() > 0.3 {
                omega * (0.3 / omega.norm())
            } else {
                omega
            };
            let mut dt = Vector3::new(xi[3], xi[4], xi[5]);
            let limit = 0.1 * pose.translation().norm().max(0.05);
            if dt.norm() > limit {
                dt *= limit / dt.norm();
            }
            let next = apply_update(&pose, omega, dt);
            let [near, far] = self.config.depth_range_m;
            if !(near..=far).contains(&next.translation().z) {
                break;
            }
            pose = next;
        }
        Ok(pose)
    }

    /// The most likely outline along `c`'s normal within ±`l` px: signed distance (px, outward
    /// positive), or `None` when the line leaves the image.
    fn best_outline(&self, frame: &Observation, hist: &Histograms, c: &ContourPoint, l: i64) -> Option<f64> {
        let n = (2 * l + 1) as usize;
        let mut p_tool = Vec::with_capacity(n);
        let mut edge = Vec::with_capacity(n);
        for d in -l..=l {
            let (u, v) = (
                (c.pixel.0 + c.normal.0 * d as f64).round() as i64,
                (c.pixel.1 + c.normal.1 * d as f64).round() as i64,
            );
            p_tool.push(self.p_tool(hist, frame, u, v)?);
            let (gx, gy) = self.features.gradient(u, v)?;
            edge.push((gx * c.normal.0 + gy * c.normal.1).abs());
        }
        // Candidate outlines between samples j − 1 and j (j = 1 … n − 1; tool before, surroundings
        // after): the region term's cost, and the gradient across the line either side.
        let mut cost_in = vec![0.0; n + 1];
        let mut cost_out = vec![0.0; n + 1];
        for j in 0..n {
            cost_in[j + 1] = cost_in[j] - p_tool[j].max(0.02).ln();
        }
        for j in (0..n).rev() {
            cost_out[j] = cost_out[j + 1] - (1.0 - p_tool[j]).max(0.02).ln();
        }
        let region: Vec<f64> = (1..n).map(|j| cost_in[j] + cost_out[j]).collect();
        let between: Vec<f64> = (1..n).map(|j| 0.5 * (edge[j - 1] + edge[j])).collect();
        let (lo, hi) = region
            .iter()
            .fold((f64::MAX, f64::MIN), |a, &x| (a.0.min(x), a.1.max(x)));
        let max_edge = between.iter().copied().fold(0.0, f64::max);
        let strong = max_edge >= self.config.gradient_threshold;
        // The rendered outline lies half a pixel outside the contour pixel, between samples l
        // and l + 1: candidate j is a move of j − l − 1 px (index j − 1 in the arrays).
        let total: Vec<f64> = (0..n - 1)
            .map(|i| {
                let r = if hi - lo > 1e-9 {
                    (region[i] - lo) / (hi - lo)
                } else {
                    0.5
                };
                let e = if strong { between[i] / max_edge } else { 0.0 };
                let d = i as f64 - l as f64;
                r - e + 0.2 * d.abs() / l as f64
            })
            .collect();
        let m = total.len();
        let (i, _) = total.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
        // Sub-pixel: a parabola through the minimum and its neighbours.
        let offset = if i > 0 && i + 1 < m {
            let (a, b, cc) = (total[i - 1], total[i], total[i + 1]);
            let denom = a - 2.0 * b + cc;
            if denom > 1e-9 {
                (0.5 * (a - cc) / denom).clamp(-0.5, 0.5)
            } else {
                0.0
            }
        } else {
            0.0
        };
        Some(i as f64 - l as f64 + offset)
    }

    /// How well the silhouette at `pose` fits the prepared frame (see [`RgbScore`]).
    fn score(&mut self, frame: &Observation, pose: &Pose) -> Result<RgbScore, PerceptionError> {
        let contour = self.contour(pose, self.config.contour_points)?;
        let rendered = self
            .view
            .frame()
            .mask()
            .iter()
            .filter(|&&id| id == TOOL_INSTANCE)
            .count();
        let outside = match &self.features.mask {
            Some((mask, _)) => self
                .view
                .frame()
                .mask()
                .iter()
                .zip(&mask.data)
                .filter(|(id, inside)| **id == TOOL_INSTANCE && !**inside)
                .count(),
            None => 0,
        };
        let length = (8.0 * self.intrinsics.width as f64 / 640.0).round().max(3.0) as i64;
        let fresh = self.histograms(frame, &contour, length);
        let hist = match &self.colours {
            Some(learnt) => learnt.blended(&fresh, 0.2),
            None => fresh,
        };
        let threshold = self.config.gradient_threshold;
        let mut score = RgbScore {
            rendered,
            outside_mask: if rendered == 0 {
                0.0
            } else {
                outside as f64 / rendered as f64
            },
            ..RgbScore::default()
        };
        let (mut inside, mut outside, mut count) = (0.0, 0.0, 0usize);
        let mut off = 0usize;
        for c in &contour {
            let mut on_edge = false;
            let mut all_in = true;
            let (mut inner, mut outer) = (false, false);
            for d in (-6i64..=-4).chain(4..=6) {
                let (u, v) = (
                    (c.pixel.0 + c.normal.0 * d as f64).round() as i64,
                    (c.pixel.1 + c.normal.1 * d as f64).round() as i64,
                );
                if let Some((gx, gy)) = self.features.gradient(u, v) {
                    let m = (gx * gx + gy * gy).sqrt();
                    if m >= threshold && (gx * c.normal.0 + gy * c.normal.1).abs() >= 0.85 * m {
                        if d < 0 {
                            inner = true;
                        } else {
                            outer = true;
                        }
                    }
                }
            }
            for d in -2i64..=2 {
                let (u, v) = (
                    (c.pixel.0 + c.normal.0 * d as f64).round() as i64,
                    (c.pixel.1 + c.normal.1 * d as f64).round() as i64,
                );
                let Some((gx, gy)) = self.features.gradient(u, v) else {
                    all_in = false;
                    break;
                };
                let m = (gx * gx + gy * gy).sqrt();
                if m >= threshold && (gx * c.normal.0 + gy * c.normal.1).abs() >= 0.85 * m {
                    on_edge = true;
                }
            }
            if !all_in {
                continue;
            }
            score.contour += 1;
            score.on_edge += usize::from(on_edge);
            off += usize::from(inner) + usize::from(outer);
            for d in 1..=length {
                let at = |s: f64| {
                    (
                        (c.pixel.0 + c.normal.0 * s).round() as i64,
                        (c.pixel.1 + c.normal.1 * s).round() as i64,
                    )
                };
                let (ui, vi) = at(-(d as f64));
                let (uo, vo) = at(d as f64);
                if let (Some(a), Some(b)) = (self.p_tool(&hist, frame, ui, vi), self.p_tool(&hist, frame, uo, vo)) {
                    inside += a;
                    outside += b;
                    count += 1;
                }
            }
        }
        if count > 0 {
            score.separation = (inside - outside) / count as f64;
        }
        if score.contour > 0 {
            score.off_edge = 0.5 * off as f64 / score.contour as f64;
        }
        Ok(score)
    }

    /// Among the poses that look the same as `pose` (its symmetries), the one nearest `reference`.
    pub fn closest_equivalent(&self, pose: &Pose, reference: &Pose) -> Pose {
        self.symmetries.closest_equivalent(pose, reference)
    }

    /// Refines `pose` on `frame` and scores it (for tracking from a known start, and tests).
    pub fn refine_and_score(
        &mut self,
        frame: &Observation,
        candidates: &Mask,
        pose: Pose,
    ) -> Result<(Pose, RgbScore), PerceptionError> {
        self.check_frame(frame, candidates)?;
        self.prepare(frame, candidates);
        let pose = self.refine(frame, pose, self.config.iterations)?;
        let score = self.score(frame, &pose)?;
        let length = (8.0 * self.intrinsics.width as f64 / 640.0).round().max(3.0) as i64;
        let contour = self.contour(&pose, self.config.contour_points)?;
        let fresh = self.histograms(frame, &contour, length);
        self.colours = Some(match &self.colours {
            Some(learnt) => learnt.blended(&fresh, 0.1),
            None => fresh,
        });
        Ok((pose, score))
    }
}

/// At most `n` of `points`, spread out (farthest-point sampling from the first).
fn spread_out(points: &[ContourPoint], n: usize) -> Vec<&ContourPoint> {
    if points.len() <= n {
        return points.iter().collect();
    }
    let mut chosen = vec![0usize];
    let d2 = |a: &ContourPoint, b: &ContourPoint| (a.pixel.0 - b.pixel.0).powi(2) + (a.pixel.1 - b.pixel.1).powi(2);
    let mut nearest: Vec<f64> = points.iter().map(|p| d2(p, &points[0])).collect();
    while chosen.len() < n {
        let Some((i, _)) = nearest.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) else {
            break;
        };
        chosen.push(i);
        for (m, p) in nearest.iter_mut().zip(points) {
            *m = m.min(d2(p, &points[i]));
        }
    }
    chosen.into_iter().map(|i| &points[i]).collect()
}
