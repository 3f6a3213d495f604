//! Model-backed stages: exported PyTorch models (TorchScript, loaded with tch's `CModule`) in
//! place of a built-in method.
//!
//! **Segmenter** ([`TorchScriptSegmenter`], `p2pt pipeline run --segment-model FILE.pt`): the
//! module's `forward` takes
//! - `rgb`: float32 `[1, 3, H, W]`, RGB in `[0, 1]`;
//! - `depth`: float32 `[1, 1, H, W]`, metres, 0 where there is no reading (all 0 for colour
//!   footage);
//!
//! and returns float32 mask logits of the same `H × W` (`[1, 1, H, W]`, `[1, H, W]` or `[H, W]`):
//! a pixel is the tool where its logit is above 0 (probability 0.5). The frame's score is the mean
//! probability over the mask. The prompt is the exporter's business: a Grounded-SAM or SAM 2
//! export bakes its text or its first-frame box into the module (one module per tool), e.g.
//!
//! ```python
//! class Segmenter(torch.nn.Module):
//!     def forward(self, rgb, depth):        # [1,3,H,W] in [0,1], [1,1,H,W] metres
//!         return my_model(rgb)               # [1,1,H,W] logits
//! torch.jit.trace(Segmenter(), (torch.rand(1, 3, 480, 640), torch.zeros(1, 1, 480, 640))).save("segmenter.pt")
//! ```
//!
//! **Mesher** ([`TorchScriptMesher`], `p2pt pipeline run --mesh-model FILE.pt`), the mesh stage
//! of a SAM 3D-like model: its `forward` takes one frame,
//! - `rgb`: float32 `[1, 3, H, W]`, RGB in `[0, 1]`;
//! - `mask`: float32 `[1, 1, H, W]`, 1 on the segment stage's tool pixels, 0 elsewhere;
//! - `depth`: float32 `[1, 1, H, W]`, metres, 0 where there is no reading;
//! - `intrinsics`: float32 `[4]`, `fx, fy, cx, cy` in pixels;
//!
//! and returns the mesh's triangles, float `[F, 3, 3]` (triangle, corner, x y z): in metres **in
//! that frame's camera frame** (x right, y down, z forward: the object where the model sees it,
//! shape and layout together, as SAM 3D gives them), each triangle counter-clockwise seen from
//! outside — `vertices[faces]` of an indexed mesh (one tensor: what `torch.jit.trace` and tch's
//! tracer both export). Corners at the same place become one vertex. The tool frame is then the
//! mesh's own, moved to its surface centroid (the camera's axes kept).
//!
//! **Refiner and scorer** ([`TorchScriptRefiner`], [`TorchScriptScorer`], `--refiner-model`,
//! `--scorer-model`), FoundationPose-like stages of the registration: see their documentation.
//!
//! Every failure names the file: not a TorchScript archive, a `forward` that fails on the frame
//! (wrong arity, its own error), an output of another size or with non-finite values, no
//! triangles.

use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};
use tch::{CModule, Device, Kind, Tensor};

use super::PerceptionError;
use super::clip::Observation;
use super::hypothesis::{OBSERVED_CHANNELS, PoseCrop, PoseRefiner, PoseScorer, PoseUpdate, RENDERED_CHANNELS};
use super::segment::{Mask, Segmenter};
use crate::episode::Intrinsics;
use crate::mesh::TriMesh;

/// A segmenter exported from PyTorch (TorchScript); see the module documentation for its
/// contract.
#[derive(Debug)]
pub struct TorchScriptSegmenter {
    model: Exported,
}

/// An exported module with the file it came from and the name reports give it: what every
/// model-backed stage here holds.
#[derive(Debug)]
struct Exported {
    path: PathBuf,
    module: CModule,
    name: String,
}

impl Exported {
    /// Loads the TorchScript module at `path` on the CPU in eval mode; `what` says what it should
    /// be ("segmenter", "mesher") when the file is missing.
    fn load(path: &Path, what: &str) -> Result<Self, PerceptionError> {
        if !path.is_file() {
            return Err(PerceptionError::BadInput {
                path: path.to_owned(),
                message: format!("no such {what} model (a TorchScript .pt file)"),
            });
        }
        let mut module = CModule::load_on_device(path, Device::Cpu).map_err(|e| PerceptionError::BadInput {
            path: path.to_owned(),
            message: format!("not a TorchScript module: {}", first_line(&e.to_string())),
        })?;
        module.set_eval();
        let name = format!(
            "torchscript {}",
            path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default()
        );
        Ok(Self {
            path: path.to_owned(),
            module,
            name,
        })
    }

    /// An error naming the file.
    fn bad(&self, message: String) -> PerceptionError {
        PerceptionError::BadInput {
            path: self.path.clone(),
            message,
        }
    }
}

/// A frame's colour and depth as the contracts' `[1, 3, H, W]` and `[1, 1, H, W]` tensors (depth
/// 0 where there is no reading, all 0 without depth).
fn frame_tensors(frame: &Observation, w: usize, h: usize) -> (Tensor, Tensor) {
    let rgb: Vec<f32> = (0..3)
        .flat_map(|c| frame.rgb.iter().map(move |p| f32::from(p[c]) / 255.0))
        .collect();
    let depth: Vec<f32> = match &frame.depth {
        Some(d) if d.len() == w * h => d
            .iter()
            .map(|&z| if z.is_finite() && z > 0.0 { z } else { 0.0 })
            .collect(),
        _ => vec![0.0; w * h],
    };
    let (wi, hi) = (w as i64, h as i64);
    (
        Tensor::from_slice(&rgb).view([1, 3, hi, wi]),
        Tensor::from_slice(&depth).view([1, 1, hi, wi]),
    )
}

impl TorchScriptSegmenter {
    /// Loads the module at `path` (on the CPU, in eval mode).
    pub fn load(path: &Path) -> Result<Self, PerceptionError> {
        Ok(Self {
            model: Exported::load(path, "segmenter")?,
        })
    }
}

/// The first line of a libtorch error (the rest is its C++ backtrace).
fn first_line(message: &str) -> &str {
    message.lines().find(|l| !l.trim().is_empty()).unwrap_or(message).trim()
}

impl Segmenter for TorchScriptSegmenter {
    fn name(&self) -> &str {
        &self.model.name
    }

    fn segment(
        &mut self,
        index: usize,
        frame: &Observation,
        intrinsics: &Intrinsics,
    ) -> Result<(Mask, f64), PerceptionError> {
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        if frame.rgb.len() != w * h {
            return Err(self.model.bad(format!(
                "frame {index}: {} pixels, the intrinsics say {w}×{h}",
                frame.rgb.len()
            )));
        }
        let (wi, hi) = (w as i64, h as i64);
        let (rgb, depth) = frame_tensors(frame, w, h);
        let logits = tch::no_grad(|| self.model.module.forward_ts(&[rgb, depth])).map_err(|e| {
            self.model
                .bad(format!("frame {index}: forward failed: {}", first_line(&e.to_string())))
        })?;
        let size = logits.size();
        let ok = matches!(size.as_slice(), [1, 1, a, b] | [1, a, b] | [a, b] if *a == hi && *b == wi);
        if !ok {
            return Err(self.model.bad(format!(
                "frame {index}: the output is {size:?}, the contract is mask logits [1, 1, {h}, {w}] (or [1, {h}, {w}], [{h}, {w}])"
            )));
        }
        let logits: Vec<f32> = logits
            .to_kind(Kind::Float)
            .contiguous()
            .view([-1])
            .try_into()
            .map_err(|e: tch::TchError| self.model.bad(format!("frame {index}: reading the output: {e}")))?;
        if let Some(i) = logits.iter().position(|x| x.is_nan()) {
            return Err(self.model.bad(format!(
                "frame {index}: the output has NaN at pixel ({}, {})",
                i % w,
                i / w
            )));
        }
        let data: Vec<bool> = logits.iter().map(|&x| x > 0.0).collect();
        let (sum, count) = logits.iter().filter(|&&x| x > 0.0).fold((0.0, 0usize), |(s, n), &x| {
            (s + 1.0 / (1.0 + (-f64::from(x)).exp()), n + 1)
        });
        let score = if count > 0 { sum / count as f64 } else { 0.0 };
        Ok((
            Mask {
                width: w,
                height: h,
                data,
            },
            score,
        ))
    }
}

/// A mesh stage exported from PyTorch (TorchScript, a SAM 3D-like model); see the module
/// documentation for its contract.
#[derive(Debug)]
pub struct TorchScriptMesher {
    model: Exported,
}

impl TorchScriptMesher {
    /// Loads the module at `path` (on the CPU, in eval mode).
    pub fn load(path: &Path) -> Result<Self, PerceptionError> {
        Ok(Self {
            model: Exported::load(path, "mesher")?,
        })
    }

    /// What reports call it.
    pub fn name(&self) -> &str {
        &self.model.name
    }

    /// The tool's surface the model reconstructs from frame `index` and its mask, in that frame's
    /// camera frame (m).
    pub fn mesh(
        &mut self,
        index: usize,
        frame: &Observation,
        mask: &Mask,
        intrinsics: &Intrinsics,
    ) -> Result<TriMesh, PerceptionError> {
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        if frame.rgb.len() != w * h || mask.data.len() != w * h {
            return Err(self.model.bad(format!(
                "frame {index}: {} pixels and a mask of {}, the intrinsics say {w}×{h}",
                frame.rgb.len(),
                mask.data.len()
            )));
        }
        let (rgb, depth) = frame_tensors(frame, w, h);
        let mask_values: Vec<f32> = mask.data.iter().map(|&m| if m { 1.0 } else { 0.0 }).collect();
        let mask_tensor = Tensor::from_slice(&mask_values).view([1, 1, h as i64, w as i64]);
        let k = Tensor::from_slice(&[
            intrinsics.fx as f32,
            intrinsics.fy as f32,
            intrinsics.cx as f32,
            intrinsics.cy as f32,
        ]);
        let out = tch::no_grad(|| self.model.module.forward_ts(&[rgb, mask_tensor, depth, k])).map_err(|e| {
            self.model
                .bad(format!("frame {index}: forward failed: {}", first_line(&e.to_string())))
        })?;
        let size = out.size();
        let &[faces, 3, 3] = size.as_slice() else {
            return Err(self.model.bad(format!(
                "frame {index}: the output is {size:?}: the contract is the triangles' corners [F, 3, 3] (m)"
            )));
        };
        if faces == 0 {
            return Err(self.model.bad(format!("frame {index}: the mesh has no faces")));
        }
        let corners: Vec<f64> = out
            .f_to_kind(Kind::Double)
            .and_then(|t| t.f_contiguous())
            .and_then(|t| t.f_view([-1]))
            .and_then(Vec::<f64>::try_from)
            .map_err(|e| {
                self.model.bad(format!(
                    "frame {index}: reading the output: {}",
                    first_line(&e.to_string())
                ))
            })?;
        if let Some(i) = corners.iter().position(|x| !x.is_finite()) {
            return Err(self.model.bad(format!(
                "frame {index}: a corner of triangle {} is not a finite number",
                i / 9
            )));
        }
        // Corners at the same place are one vertex (adjacent triangles share their normals).
        let mut index_of: std::collections::HashMap<[u64; 3], u32> = std::collections::HashMap::new();
        let mut vertices = Vec::new();
        let mut vertex = |c: &[f64]| {
            let key = [c[0].to_bits(), c[1].to_bits(), c[2].to_bits()];
            *index_of.entry(key).or_insert_with(|| {
                vertices.push(Point3::new(c[0], c[1], c[2]));
                (vertices.len() - 1) as u32
            })
        };
        let triangles: Vec<[u32; 3]> = corners
            .chunks_exact(9)
            .map(|t| [vertex(&t[0..3]), vertex(&t[3..6]), vertex(&t[6..9])])
            .collect();
        Ok(TriMesh::new(vertices, triangles))
    }
}

/// The crops of the hypotheses as the contract's `observed [N, 7, S, S]` and
/// `rendered [N, 4, S, S]` tensors; `None` when the crops are not all of one size with whole
/// channels.
fn crop_tensors(crops: &[PoseCrop]) -> Option<(Tensor, Tensor)> {
    let size = crops.first()?.size;
    let plane = size * size;
    let whole = |c: &PoseCrop| {
        c.size == size && c.observed.len() == OBSERVED_CHANNELS * plane && c.rendered.len() == RENDERED_CHANNELS * plane
    };
    if !crops.iter().all(whole) {
        return None;
    }
    let (n, size) = (crops.len() as i64, size as i64);
    let observed: Vec<f32> = crops.iter().flat_map(|c| c.observed.iter().copied()).collect();
    let rendered: Vec<f32> = crops.iter().flat_map(|c| c.rendered.iter().copied()).collect();
    Some((
        Tensor::from_slice(&observed).view([n, OBSERVED_CHANNELS as i64, size, size]),
        Tensor::from_slice(&rendered).view([n, RENDERED_CHANNELS as i64, size, size]),
    ))
}

/// Runs a crop-pair model and reads its output as `n × width` finite numbers.
fn run_on_crops(model: &Exported, crops: &[PoseCrop], width: i64, contract: &str) -> Result<Vec<f64>, PerceptionError> {
    let bad = |message: String| model.bad(message);
    if crops.is_empty() {
        return Ok(Vec::new());
    }
    let n = crops.len() as i64;
    let (observed, rendered) = crop_tensors(crops).ok_or_else(|| {
        bad(format!(
            "the {n} crops are not all of one size with {OBSERVED_CHANNELS} observed and {RENDERED_CHANNELS} rendered channels"
        ))
    })?;
    let out = tch::no_grad(|| model.module.forward_ts(&[observed, rendered]))
        .map_err(|e| bad(format!("forward failed: {}", first_line(&e.to_string()))))?;
    let size = out.size();
    let ok = match width {
        1 => matches!(size.as_slice(), [a] | [a, 1] if *a == n),
        _ => matches!(size.as_slice(), [a, b] if *a == n && *b == width),
    };
    if !ok {
        return Err(bad(format!(
            "the output is {size:?} for {n} hypotheses: the contract is {contract}"
        )));
    }
    let values: Vec<f64> = out
        .f_to_kind(Kind::Double)
        .and_then(|t| t.f_contiguous())
        .and_then(|t| t.f_view([-1]))
        .and_then(Vec::<f64>::try_from)
        .map_err(|e| bad(format!("reading the output: {}", first_line(&e.to_string()))))?;
    if let Some(i) = values.iter().position(|x| !x.is_finite()) {
        return Err(bad(format!(
            "the output of hypothesis {} is not a finite number",
            i / width as usize
        )));
    }
    Ok(values)
}

/// A pose refiner exported from PyTorch (TorchScript, FoundationPose-like), for the
/// registration's hypotheses ([`super::hypothesis`]). Its `forward` takes
/// - `observed`: float32 `[N, 7, S, S]`, per hypothesis the frame's crop around it: RGB in
///   `[0, 1]`, the observed point (x, y, z in metres, camera frame, minus the tool's centre at
///   the hypothesis; 0 without depth) and the segment stage's mask;
/// - `rendered`: float32 `[N, 4, S, S]`, the same crop of the hypothesis rendered: the rendered
///   point (likewise relative; 0 off the tool) and its silhouette;
///
/// and returns float `[N, 6]`: per hypothesis a turn about the tool's centre (rotation vector,
/// rad) and a move (m), both in the camera frame, applied as
/// `camera_from_tool ← T(centre + t) · R · T(−centre) · camera_from_tool`.
#[derive(Debug)]
pub struct TorchScriptRefiner {
    model: Exported,
}

impl TorchScriptRefiner {
    /// Loads the module at `path` (on the CPU, in eval mode).
    pub fn load(path: &Path) -> Result<Self, PerceptionError> {
        Ok(Self {
            model: Exported::load(path, "refiner")?,
        })
    }
}

impl PoseRefiner for TorchScriptRefiner {
    fn name(&self) -> &str {
        &self.model.name
    }

    fn refine(&mut self, crops: &[PoseCrop]) -> Result<Vec<PoseUpdate>, PerceptionError> {
        let values = run_on_crops(
            &self.model,
            crops,
            6,
            "[N, 6]: a rotation vector (rad) and a translation (m) per hypothesis",
        )?;
        Ok(values
            .chunks_exact(6)
            .map(|u| PoseUpdate {
                rotation: Vector3::new(u[0], u[1], u[2]),
                translation: Vector3::new(u[3], u[4], u[5]),
            })
            .collect())
    }
}

/// A pose scorer exported from PyTorch (TorchScript, FoundationPose-like): `forward(observed,
/// rendered)` on the crops of [`TorchScriptRefiner`]'s contract returns float `[N]` (or
/// `[N, 1]`), the higher the better; the registration takes its hypotheses in that order.
#[derive(Debug)]
pub struct TorchScriptScorer {
    model: Exported,
}

impl TorchScriptScorer {
    /// Loads the module at `path` (on the CPU, in eval mode).
    pub fn load(path: &Path) -> Result<Self, PerceptionError> {
        Ok(Self {
            model: Exported::load(path, "scorer")?,
        })
    }
}

impl PoseScorer for TorchScriptScorer {
    fn name(&self) -> &str {
        &self.model.name
    }

    fn score(&mut self, crops: &[PoseCrop]) -> Result<Vec<f64>, PerceptionError> {
        run_on_crops(&self.model, crops, 1, "[N] (or [N, 1]): one score per hypothesis")
    }
}
