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
//! Every failure names the file: not a TorchScript archive, a `forward` that fails on the frame
//! (wrong arity, its own error), an output of another size or with non-finite values.

use std::path::{Path, PathBuf};

use tch::{CModule, Device, Kind, Tensor};

use super::PerceptionError;
use super::clip::Observation;
use super::segment::{Mask, Segmenter};
use crate::episode::Intrinsics;

/// A segmenter exported from PyTorch (TorchScript); see the module documentation for its
/// contract.
#[derive(Debug)]
pub struct TorchScriptSegmenter {
    path: PathBuf,
    module: CModule,
    name: String,
}

impl TorchScriptSegmenter {
    /// Loads the module at `path` (on the CPU, in eval mode).
    pub fn load(path: &Path) -> Result<Self, PerceptionError> {
        if !path.is_file() {
            return Err(PerceptionError::BadInput {
                path: path.to_owned(),
                message: "no such segmenter model (a TorchScript .pt file)".into(),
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

    fn bad(&self, message: String) -> PerceptionError {
        PerceptionError::BadInput {
            path: self.path.clone(),
            message,
        }
    }
}

/// The first line of a libtorch error (the rest is its C++ backtrace).
fn first_line(message: &str) -> &str {
    message.lines().find(|l| !l.trim().is_empty()).unwrap_or(message).trim()
}

impl Segmenter for TorchScriptSegmenter {
    fn name(&self) -> &str {
        &self.name
    }

    fn segment(
        &mut self,
        index: usize,
        frame: &Observation,
        intrinsics: &Intrinsics,
    ) -> Result<(Mask, f64), PerceptionError> {
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        if frame.rgb.len() != w * h {
            return Err(self.bad(format!(
                "frame {index}: {} pixels, the intrinsics say {w}×{h}",
                frame.rgb.len()
            )));
        }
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
        let rgb = Tensor::from_slice(&rgb).view([1, 3, hi, wi]);
        let depth = Tensor::from_slice(&depth).view([1, 1, hi, wi]);
        let logits = tch::no_grad(|| self.module.forward_ts(&[rgb, depth]))
            .map_err(|e| self.bad(format!("frame {index}: forward failed: {}", first_line(&e.to_string()))))?;
        let size = logits.size();
        let ok = matches!(size.as_slice(), [1, 1, a, b] | [1, a, b] | [a, b] if *a == hi && *b == wi);
        if !ok {
            return Err(self.bad(format!(
                "frame {index}: the output is {size:?}, the contract is mask logits [1, 1, {h}, {w}] (or [1, {h}, {w}], [{h}, {w}])"
            )));
        }
        let logits: Vec<f32> = logits
            .to_kind(Kind::Float)
            .contiguous()
            .view([-1])
            .try_into()
            .map_err(|e: tch::TchError| self.bad(format!("frame {index}: reading the output: {e}")))?;
        if let Some(i) = logits.iter().position(|x| x.is_nan()) {
            return Err(self.bad(format!(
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
