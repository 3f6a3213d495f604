//! Segment: which pixels of a frame may belong to the tool.
//!
//! [`Segmenter`] is the stage's contract. The built-in [`DepthSegmenter`] needs depth: it fits
//! the supporting plane (the table) with RANSAC, keeps what stands above it within the working
//! range, and drops specks. What it keeps is the tool *and* whatever else stands on or over the
//! table (the hand, props): the tracker's render-and-compare decides which of those pixels the
//! tool explains, and the mask the pipeline stores is the tool's visible silhouette at the
//! tracked pose. [`MaskFolder`] reads masks made elsewhere (one PNG per frame).

use std::path::{Path, PathBuf};

use image::ImageEncoder;
pub use imageproc::region_labelling::Connectivity;
use imageproc::region_labelling::connected_components;
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::episode::Intrinsics;

use super::PerceptionError;
use super::clip::Observation;

/// A binary image, row-major, `true` = tool (or candidate tool) pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mask {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// `width · height` values.
    pub data: Vec<bool>,
}

impl Mask {
    /// An empty (all background) mask.
    pub fn empty(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![false; width * height],
        }
    }

    /// A mask with every pixel set.
    pub fn full(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![true; width * height],
        }
    }

    /// Whether pixel `(u, v)` is set (false outside the image).
    #[inline]
    pub fn get(&self, u: usize, v: usize) -> bool {
        u < self.width && self.data.get(v * self.width + u).copied().unwrap_or(false)
    }

    /// Pixels set.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }

    /// Intersection over union with `other` (1 when both are empty; 0 when sizes differ).
    pub fn iou(&self, other: &Mask) -> f64 {
        if (self.width, self.height) != (other.width, other.height) {
            return 0.0;
        }
        let (mut inter, mut union) = (0usize, 0usize);
        for (&a, &b) in self.data.iter().zip(&other.data) {
            inter += usize::from(a && b);
            union += usize::from(a || b);
        }
        if union == 0 { 1.0 } else { inter as f64 / union as f64 }
    }

    /// The mask grown by `radius` pixels (square neighbourhood; two separable passes).
    pub fn dilated(&self, radius: usize) -> Mask {
        let (w, h) = (self.width, self.height);
        let mut rows = vec![false; w * h];
        for v in 0..h {
            let row = &self.data[v * w..(v + 1) * w];
            let mut last: Option<usize> = None;
            // Distance to the nearest set pixel on the left, then on the right.
            for u in 0..w {
                if row[u] {
                    last = Some(u);
                }
                if last.is_some_and(|l| u - l <= radius) {
                    rows[v * w + u] = true;
                }
            }
            last = None;
            for u in (0..w).rev() {
                if row[u] {
                    last = Some(u);
                }
                if last.is_some_and(|l| l - u <= radius) {
                    rows[v * w + u] = true;
                }
            }
        }
        let mut out = vec![false; w * h];
        for u in 0..w {
            let mut last: Option<usize> = None;
            for v in 0..h {
                if rows[v * w + u] {
                    last = Some(v);
                }
                if last.is_some_and(|l| v - l <= radius) {
                    out[v * w + u] = true;
                }
            }
            last = None;
            for v in (0..h).rev() {
                if rows[v * w + u] {
                    last = Some(v);
                }
                if last.is_some_and(|l| l - v <= radius) {
                    out[v * w + u] = true;
                }
            }
        }
        Mask {
            width: w,
            height: h,
            data: out,
        }
    }

    /// The mask as an 8-bit greyscale PNG (255 = set), the episode's `/camera/<name>/mask`.
    pub fn to_png(&self) -> Result<Vec<u8>, image::ImageError> {
        let pixels: Vec<u8> = self.data.iter().map(|&b| if b { 255 } else { 0 }).collect();
        let mut out = Vec::new();
        image::codecs::png::PngEncoder::new(&mut out).write_image(
            &pixels,
            self.width as u32,
            self.height as u32,
            image::ExtendedColorType::L8,
        )?;
        Ok(out)
    }

    /// Reads a mask image: any pixel whose value is not zero is set (colour images: any channel).
    pub fn read_png(path: &Path) -> Result<Mask, PerceptionError> {
        let img = image::open(path)
            .map_err(|e| PerceptionError::BadInput {
                path: path.to_owned(),
                message: format!("mask: {e}"),
            })?
            .to_luma8();
        let (w, h) = img.dimensions();
        Ok(Mask {
            width: w as usize,
            height: h as usize,
            data: img.pixels().map(|p| p.0[0] != 0).collect(),
        })
    }
}

/// The segment stage: candidate tool pixels of a frame, and a score in `[0, 1]` of how sure the
/// method is. `index` is the frame's position in its clip.
pub trait Segmenter: Send {
    /// A short name for reports.
    fn name(&self) -> &str;
    /// Looks at the whole clip once before its frames are segmented (a background model, say).
    /// The default does nothing.
    fn prepare(&mut self, _frames: &[Observation], _intrinsics: &Intrinsics) -> Result<(), PerceptionError> {
        Ok(())
    }
    /// The candidate mask of frame `index`.
    fn segment(
        &mut self,
        index: usize,
        frame: &Observation,
        intrinsics: &Intrinsics,
    ) -> Result<(Mask, f64), PerceptionError>;
}

/// Every pixel a candidate: the segment stage for colour footage without masks, where the
/// RGB-only tracker's template search looks over the whole image.
#[derive(Debug, Clone, Copy, Default)]
pub struct WholeFrame;

impl Segmenter for WholeFrame {
    fn name(&self) -> &str {
        "whole frame"
    }

    fn segment(
        &mut self,
        _index: usize,
        _frame: &Observation,
        intrinsics: &Intrinsics,
    ) -> Result<(Mask, f64), PerceptionError> {
        Ok((Mask::full(intrinsics.width as usize, intrinsics.height as usize), 0.0))
    }
}

/// Settings of the built-in [`ColourSegmenter`] (`[segment_rgb]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ColourSegmenterConfig {
    /// A pixel is foreground when a colour channel differs from the background by more than this
    /// (0–255).
    pub threshold: u8,
    /// Regions smaller than this fraction of the image are dropped.
    pub min_region_fraction: f64,
    /// Above this fraction of foreground pixels the background model is taken to be wrong (the
    /// camera moved, the light changed) and the frame's candidates are the whole image.
    pub max_foreground_fraction: f64,
}

impl Default for ColourSegmenterConfig {
    fn default() -> Self {
        Self {
            threshold: 30,
            min_region_fraction: 0.0005,
            max_foreground_fraction: 0.5,
        }
    }
}

impl ColourSegmenterConfig {
    /// Checks every field; the error names the one out of range.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        if !(0.0..0.5).contains(&self.min_region_fraction) {
            return Err(PerceptionError::Config {
                field: "segment_rgb.min_region_fraction",
                value: self.min_region_fraction.to_string(),
                reason: "must be in [0, 0.5)",
            });
        }
        if !(self.max_foreground_fraction > 0.0 && self.max_foreground_fraction <= 1.0) {
            return Err(PerceptionError::Config {
                field: "segment_rgb.max_foreground_fraction",
                value: self.max_foreground_fraction.to_string(),
                reason: "must be in (0, 1]",
            });
        }
        Ok(())
    }
}

/// The segment stage for colour footage without depth: a static camera's background colour
/// (per pixel, the median over up to 31 evenly spaced frames) and everything that differs from
/// it — the tool, the hand, whatever was moved. When the camera moves (its pose on `/tf`
/// changes, or most of a frame differs from the background) every pixel is a candidate, and
/// the RGB-only tracker searches the whole image.
#[derive(Debug, Clone)]
pub struct ColourSegmenter {
    config: ColourSegmenterConfig,
    background: Option<Vec<[u8; 3]>>,
}

impl ColourSegmenter {
    /// A segmenter with `config` (checked).
    pub fn new(config: ColourSegmenterConfig) -> Result<Self, PerceptionError> {
        config.validate()?;
        Ok(Self {
            config,
            background: None,
        })
    }
}

impl Segmenter for ColourSegmenter {
    fn name(&self) -> &str {
        "colour background"
    }

    fn prepare(&mut self, frames: &[Observation], intrinsics: &Intrinsics) -> Result<(), PerceptionError> {
        let pixels = intrinsics.width as usize * intrinsics.height as usize;
        self.background = None;
        let poses: Vec<&crate::pose::Pose> = frames.iter().filter_map(|f| f.world_from_camera.as_ref()).collect();
        if let Some(first) = poses.first()
            && poses
                .iter()
                .any(|p| p.translation_distance(first) > 0.002 || p.rotation_distance_deg(first) > 0.2)
        {
            return Ok(());
        }
        let usable: Vec<&Observation> = frames.iter().filter(|f| f.rgb.len() == pixels).collect();
        if usable.len() < 5 {
            return Ok(());
        }
        let step = usable.len().div_ceil(31).max(1);
        let sample: Vec<&Observation> = usable.into_iter().step_by(step).collect();
        let mut values = Vec::with_capacity(sample.len());
        let mut background = vec![[0u8; 3]; pixels];
        for (i, out) in background.iter_mut().enumerate() {
            for (c, channel) in out.iter_mut().enumerate() {
                values.clear();
                values.extend(sample.iter().map(|f| f.rgb[i][c]));
                let mid = values.len() / 2;
                *channel = *values.select_nth_unstable(mid).1;
            }
        }
        self.background = Some(background);
        Ok(())
    }

    fn segment(
        &mut self,
        _index: usize,
        frame: &Observation,
        intrinsics: &Intrinsics,
    ) -> Result<(Mask, f64), PerceptionError> {
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        let Some(background) = self
            .background
            .as_ref()
            .filter(|b| b.len() == w * h && frame.rgb.len() == w * h)
        else {
            return Ok((Mask::full(w, h), 0.0));
        };
        let t = self.config.threshold;
        let mut mask = Mask::empty(w, h);
        for (i, (p, b)) in frame.rgb.iter().zip(background).enumerate() {
            mask.data[i] = (0..3).any(|c| p[c].abs_diff(b[c]) > t);
        }
        let min_region = ((self.config.min_region_fraction * (w * h) as f64).ceil() as usize).max(1);
        let mask = drop_small_regions(&mask, min_region, Connectivity::Four);
        if mask.count() as f64 > self.config.max_foreground_fraction * (w * h) as f64 {
            return Ok((Mask::full(w, h), 0.0));
        }
        Ok((mask, 1.0))
    }
}

/// Settings of the built-in [`DepthSegmenter`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthSegmenterConfig {
    /// Points closer than this to the supporting plane are the plane (m).
    pub plane_tolerance_m: f64,
    /// What stands less than this above the plane is left out (m): shadows, cloth, noise.
    pub min_height_m: f64,
    /// Nearest and farthest depth considered (m).
    pub depth_range_m: [f64; 2],
    /// RANSAC iterations of the plane fit.
    pub ransac_iterations: usize,
    /// Least fraction of the sampled points on the plane for it to count as the table.
    pub min_plane_fraction: f64,
    /// Connected regions smaller than this fraction of the image are dropped.
    pub min_region_fraction: f64,
    /// Pixels that touch only at a corner belong to one region (8-connected) when dropping
    /// small ones: a whisk's one-pixel wires seen at a slant stay with the handle instead of
    /// falling apart into specks. Off: 4-connected.
    pub diagonal_neighbours: bool,
    /// With a static camera, a pixel is foreground only when it is this much nearer than the
    /// clip's background depth there (m): the table and props that never move drop out.
    pub background_margin_m: f64,
    /// The background depth of a pixel is this quantile of its depth over the clip (0–1; high,
    /// because whatever passes in front is nearer than the background). 0.97: a pixel the tool
    /// leaves for 3 % of the clip still gets the table or prop behind it as its background; at
    /// 0.9 a tool that hardly moves (scissors snipping, a screwdriver spinning in place) became
    /// its own background and dropped out of its mask.
    pub background_quantile: f64,
}

impl Default for DepthSegmenterConfig {
    fn default() -> Self {
        Self {
            plane_tolerance_m: 0.008,
            min_height_m: 0.006,
            depth_range_m: [0.1, 3.0],
            ransac_iterations: 200,
            min_plane_fraction: 0.2,
            min_region_fraction: 0.0005,
            diagonal_neighbours: true,
            background_margin_m: 0.012,
            background_quantile: 0.97,
        }
    }
}

impl DepthSegmenterConfig {
    /// Checks every field; the error names the one out of range.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        let bad = |field, value: f64, reason| PerceptionError::Config {
            field,
            value: value.to_string(),
            reason,
        };
        if !(self.plane_tolerance_m > 0.0 && self.plane_tolerance_m < 0.2) {
            return Err(bad(
                "segment.plane_tolerance_m",
                self.plane_tolerance_m,
                "must be in (0, 0.2) m",
            ));
        }
        if !(self.min_height_m >= 0.0 && self.min_height_m < 0.5) {
            return Err(bad("segment.min_height_m", self.min_height_m, "must be in [0, 0.5) m"));
        }
        let [near, far] = self.depth_range_m;
        if !(near >= 0.0 && far > near && far.is_finite()) {
            return Err(bad(
                "segment.depth_range_m",
                far,
                "must be [near, far] with 0 ≤ near < far",
            ));
        }
        if self.ransac_iterations == 0 {
            return Err(bad("segment.ransac_iterations", 0.0, "must be at least 1"));
        }
        if !(0.0..=1.0).contains(&self.min_plane_fraction) {
            return Err(bad(
                "segment.min_plane_fraction",
                self.min_plane_fraction,
                "must be in [0, 1]",
            ));
        }
        if !(self.background_margin_m > 0.0 && self.background_margin_m < 0.5) {
            return Err(bad(
                "segment.background_margin_m",
                self.background_margin_m,
                "must be in (0, 0.5) m",
            ));
        }
        if !(0.5..=1.0).contains(&self.background_quantile) {
            return Err(bad(
                "segment.background_quantile",
                self.background_quantile,
                "must be in [0.5, 1]",
            ));
        }
        if !(0.0..1.0).contains(&self.min_region_fraction) {
            return Err(bad(
                "segment.min_region_fraction",
                self.min_region_fraction,
                "must be in [0, 1)",
            ));
        }
        Ok(())
    }
}

/// The built-in segmenter: depth above the supporting plane (see the module docs).
#[derive(Debug, Clone)]
pub struct DepthSegmenter {
    config: DepthSegmenterConfig,
    rng: ChaCha8Rng,
    /// The static camera's background depth per pixel (m, 0 = unknown), when the clip has one.
    background: Option<Vec<f32>>,
}

/// A plane `n·x + d = 0` in the camera frame, `n` unit and pointing towards the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal, towards the camera side.
    pub normal: Vector3<f64>,
    /// Offset.
    pub d: f64,
}

impl Plane {
    /// Signed distance of `p` (positive on the camera's side).
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) + self.d
    }
}

impl DepthSegmenter {
    /// A segmenter with `config` (checked).
    pub fn new(config: DepthSegmenterConfig) -> Result<Self, PerceptionError> {
        config.validate()?;
        Ok(Self {
            config,
            rng: ChaCha8Rng::seed_from_u64(0x5e9),
            background: None,
        })
    }

    /// The background depth of a static camera's clip: per pixel, the configured quantile of
    /// its valid depths over (up to 60 evenly spaced) frames; `None` when the camera moves
    /// (its pose on `/tf` changes) or there are fewer than 5 frames with depth.
    pub fn background_model(&self, frames: &[Observation], pixels: usize) -> Option<Vec<f32>> {
        let with_depth: Vec<&Vec<f32>> = frames
            .iter()
            .filter_map(|f| f.depth.as_ref())
            .filter(|d| d.len() == pixels)
            .collect();
        if with_depth.len() < 5 {
            return None;
        }
        let poses: Vec<&crate::pose::Pose> = frames.iter().filter_map(|f| f.world_from_camera.as_ref()).collect();
        if let (Some(first), Some(_)) = (poses.first(), poses.last()) {
            let moves = poses
                .iter()
                .any(|p| p.translation_distance(first) > 0.002 || p.rotation_distance_deg(first) > 0.2);
            if moves {
                return None;
            }
        }
        let step = with_depth.len().div_ceil(60).max(1);
        let sample: Vec<&Vec<f32>> = with_depth.into_iter().step_by(step).collect();
        let mut values = Vec::with_capacity(sample.len());
        let mut background = vec![0f32; pixels];
        for (i, b) in background.iter_mut().enumerate() {
            values.clear();
            values.extend(sample.iter().map(|d| d[i]).filter(|&z| z > 0.0 && z.is_finite()));
            if values.is_empty() {
                continue;
            }
            let rank = ((values.len() - 1) as f64 * self.config.background_quantile).round() as usize;
            values.select_nth_unstable_by(rank, f32::total_cmp);
            *b = values[rank];
        }
        Some(background)
    }

    /// Fits the dominant plane to back-projected points by RANSAC, refined by least squares on
    /// its inliers; `None` when fewer than `min_plane_fraction` of the points lie on it.
    pub fn fit_plane(&mut self, points: &[Point3<f64>]) -> Option<Plane> {
        if points.len() < 3 {
            return None;
        }
        let tol = self.config.plane_tolerance_m;
        let mut best: Option<(usize, Plane)> = None;
        for _ in 0..self.config.ransac_iterations {
            let pick = |rng: &mut ChaCha8Rng| points[rng.random_range(0..points.len())];
            let (a, b, c) = (pick(&mut self.rng), pick(&mut self.rng), pick(&mut self.rng));
            let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-9) else {
                continue;
            };
            let plane = oriented(n, -n.dot(&a.coords));
            let inliers = points.iter().filter(|p| plane.distance(p).abs() < tol).count();
            if best.is_none_or(|(count, _)| inliers > count) {
                best = Some((inliers, plane));
            }
        }
        let (count, plane) = best?;
        if (count as f64) < self.config.min_plane_fraction * points.len() as f64 {
            return None;
        }
        // Least squares on the inliers: the normal is the covariance's smallest eigenvector.
        let inliers: Vec<&Point3<f64>> = points.iter().filter(|p| plane.distance(p).abs() < tol).collect();
        let mean = inliers.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / inliers.len() as f64;
        let cov = inliers.iter().fold(nalgebra::Matrix3::zeros(), |s, p| {
            let d = p.coords - mean;
            s + d * d.transpose()
        });
        let eig = cov.symmetric_eigen();
        let (i, _) =
            eig.eigenvalues.iter().enumerate().fold(
                (0, f64::INFINITY),
                |(bi, bv), (i, &v)| if v < bv { (i, v) } else { (bi, bv) },
            );
        let n = eig.eigenvectors.column(i).into_owned();
        Some(oriented(n, -n.dot(&mean)))
    }
}

/// The plane with its normal turned towards the camera (the origin on the positive side).
fn oriented(n: Vector3<f64>, d: f64) -> Plane {
    if d < 0.0 {
        Plane { normal: -n, d: -d }
    } else {
        Plane { normal: n, d }
    }
}

/// The camera-frame point seen at pixel `(u, v)` with depth `z` (pixel centres at integers).
#[inline]
pub fn back_project(k: &Intrinsics, u: usize, v: usize, z: f64) -> Point3<f64> {
    Point3::new((u as f64 - k.cx) * z / k.fx, (v as f64 - k.cy) * z / k.fy, z)
}

impl Segmenter for DepthSegmenter {
    fn name(&self) -> &str {
        "depth-above-plane"
    }

    fn prepare(&mut self, frames: &[Observation], k: &Intrinsics) -> Result<(), PerceptionError> {
        self.background = self.background_model(frames, (k.width * k.height) as usize);
        Ok(())
    }

    fn segment(&mut self, _index: usize, frame: &Observation, k: &Intrinsics) -> Result<(Mask, f64), PerceptionError> {
        let (w, h) = (k.width as usize, k.height as usize);
        let Some(depth) = frame.depth.as_ref() else {
            return Err(PerceptionError::Config {
                field: "segment",
                value: "depth-above-plane".into(),
                reason: "needs depth; give masks with --mask-from for RGB-only footage",
            });
        };
        let [near, far] = self.config.depth_range_m.map(|x| x as f32);
        let in_range = |d: f32| d > near && d < far && d.is_finite();
        // The plane from every 4th pixel in both directions.
        let mut samples = Vec::new();
        for v in (0..h).step_by(4) {
            for u in (0..w).step_by(4) {
                let d = depth[v * w + u];
                if in_range(d) {
                    samples.push(back_project(k, u, v, f64::from(d)));
                }
            }
        }
        let plane = self.fit_plane(&samples);
        let min_height = self.config.min_height_m.max(self.config.plane_tolerance_m);
        let margin = self.config.background_margin_m as f32;
        let mut mask = Mask::empty(w, h);
        for v in 0..h {
            for u in 0..w {
                let d = depth[v * w + u];
                if !in_range(d) {
                    continue;
                }
                let above = match &plane {
                    Some(p) => p.distance(&back_project(k, u, v, f64::from(d))) > min_height,
                    None => true,
                };
                let moved = match &self.background {
                    Some(b) => b.get(v * w + u).is_none_or(|&z| z <= 0.0 || d < z - margin),
                    None => true,
                };
                mask.data[v * w + u] = above && moved;
            }
        }
        let min_region = ((self.config.min_region_fraction * (w * h) as f64).ceil() as usize).max(1);
        let mask = drop_small_regions(
            &mask,
            min_region,
            if self.config.diagonal_neighbours {
                Connectivity::Eight
            } else {
                Connectivity::Four
            },
        );
        Ok((mask, if plane.is_some() { 1.0 } else { 0.5 }))
    }
}

/// `mask` without its connected regions of fewer than `min_pixels` pixels. With
/// `Connectivity::Eight`, pixels that touch only at a corner are connected, so that a thin part
/// seen at a slant (a whisk's wire: one pixel wide, a staircase of pixels) stays one region with
/// the rest of the tool instead of falling apart into specks that are dropped.
pub fn drop_small_regions(mask: &Mask, min_pixels: usize, connectivity: Connectivity) -> Mask {
    let (w, h) = (mask.width, mask.height);
    let image = image::GrayImage::from_fn(w as u32, h as u32, |u, v| {
        image::Luma([u8::from(mask.data[v as usize * w + u as usize])])
    });
    let labels = connected_components(&image, connectivity, image::Luma([0u8]));
    // Labels run 1, 2, … (0: not in the mask): pixels per label.
    let regions = labels.pixels().map(|l| l.0[0] as usize).max().unwrap_or(0);
    let mut size = vec![0usize; regions + 1];
    for label in labels.pixels() {
        size[label.0[0] as usize] += 1;
    }
    let mut out = mask.clone();
    for (keep, label) in out.data.iter_mut().zip(labels.pixels()) {
        let l = label.0[0] as usize;
        *keep = l > 0 && size[l] >= min_pixels;
    }
    out
}

/// Masks made elsewhere: `<folder>/<name>.png` per frame, nonzero = tool, where the names are
/// given per frame (the RGB frames' file names, or `000000`, `000001`, … for episodes).
#[derive(Debug, Clone)]
pub struct MaskFolder {
    folder: PathBuf,
    names: Vec<String>,
}

impl MaskFolder {
    /// Masks in `folder` named `names[i]` (without extension) for frame `i`.
    pub fn new(folder: impl Into<PathBuf>, names: Vec<String>) -> Result<Self, PerceptionError> {
        let folder = folder.into();
        if !folder.is_dir() {
            return Err(PerceptionError::BadInput {
                path: folder,
                message: "--mask-from: not a folder".into(),
            });
        }
        Ok(Self { folder, names })
    }

    /// Frame names `000000`, `000001`, … for a clip of `frames` frames.
    pub fn numbered(frames: usize) -> Vec<String> {
        (0..frames).map(|i| format!("{i:06}")).collect()
    }
}

impl Segmenter for MaskFolder {
    fn name(&self) -> &str {
        "mask-folder"
    }

    fn segment(&mut self, index: usize, _frame: &Observation, k: &Intrinsics) -> Result<(Mask, f64), PerceptionError> {
        let name = self.names.get(index).ok_or_else(|| PerceptionError::BadInput {
            path: self.folder.clone(),
            message: format!("no mask name for frame {index}"),
        })?;
        let path = self.folder.join(format!("{name}.png"));
        let mask = Mask::read_png(&path)?;
        if (mask.width, mask.height) != (k.width as usize, k.height as usize) {
            return Err(PerceptionError::BadInput {
                path,
                message: format!(
                    "mask is {}×{}, the frame is {}×{}",
                    mask.width, mask.height, k.width, k.height
                ),
            });
        }
        if mask.count() == 0 {
            return Err(PerceptionError::BadInput {
                path,
                message: "the mask is all zero: no tool pixel in this frame".into(),
            });
        }
        Ok((mask, 1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masks_dilate_and_compare() {
        let mut m = Mask::empty(7, 5);
        m.data[2 * 7 + 3] = true;
        let d = m.dilated(1);
        assert_eq!(d.count(), 9);
        assert!(d.get(2, 1) && d.get(4, 3) && !d.get(5, 2));
        assert!((m.iou(&d) - 1.0 / 9.0).abs() < 1e-12);
        assert_eq!(Mask::empty(3, 3).iou(&Mask::empty(3, 3)), 1.0);
    }

    #[test]
    fn masks_round_trip_through_png() {
        let dir = tempfile::tempdir().unwrap();
        let mut m = Mask::empty(5, 4);
        m.data[6] = true;
        m.data[13] = true;
        let path = dir.path().join("m.png");
        std::fs::write(&path, m.to_png().unwrap()).unwrap();
        assert_eq!(Mask::read_png(&path).unwrap(), m);
    }

    #[test]
    fn small_regions_are_dropped() {
        let mut m = Mask::empty(10, 10);
        for i in [0, 1, 10, 11, 55, 88] {
            m.data[i] = true;
        }
        let out = drop_small_regions(&m, 2, Connectivity::Eight);
        assert_eq!(out.count(), 4);
        assert!(!out.data[55] && !out.data[88]);
    }

    #[test]
    fn a_thin_slanted_part_stays_with_the_tool() {
        // A 3x3 block (the handle) and a one-pixel diagonal wire leaving its corner: the
        // wire's pixels touch only at their corners.
        let mut m = Mask::empty(12, 12);
        for v in 0..3 {
            for u in 0..3 {
                m.data[v * 12 + u] = true;
            }
        }
        for k in 3..10 {
            m.data[k * 12 + k] = true;
        }
        let out = drop_small_regions(&m, 12, Connectivity::Eight);
        assert_eq!(out, m, "the wire is part of a 16-pixel region");
        // Four-connected, the wire's pixels are specks of one.
        let out = drop_small_regions(&m, 12, Connectivity::Four);
        assert_eq!(out.count(), 0, "the handle alone is 9 pixels");
        // Cut off from the handle, the wire alone is a speck of 6 and goes; the handle stays.
        m.data[3 * 12 + 3] = false;
        let out = drop_small_regions(&m, 8, Connectivity::Eight);
        assert_eq!(out.count(), 9);
        assert!(out.data[2 * 12 + 2] && !out.data[4 * 12 + 4]);
    }

    #[test]
    fn the_plane_fit_finds_a_tilted_table() {
        let mut seg = DepthSegmenter::new(DepthSegmenterConfig::default()).unwrap();
        let n = Vector3::new(0.0, -0.6, -0.8);
        let mut points = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                let (x, y) = (i as f64 * 0.02 - 0.4, j as f64 * 0.02 - 0.4);
                // On the plane n·p = -1 (z solved from x, y).
                let z = (-1.0 - n.x * x - n.y * y) / n.z;
                points.push(Point3::new(x, y, z));
            }
        }
        points.push(Point3::new(0.0, 0.0, 0.5));
        let plane = seg.fit_plane(&points).unwrap();
        assert!((plane.normal.dot(&n).abs() - 1.0).abs() < 1e-6, "{plane:?}");
        assert!(plane.distance(&Point3::origin()) > 0.0, "normal towards the camera");
        assert!(plane.distance(&Point3::new(0.0, 0.0, 0.5)) > 0.1);
    }
}
