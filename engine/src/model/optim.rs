//! The optimizer both training runs share: AdamW with decoupled weight decay on matrices,
//! gradient-norm clipping and an optional EMA of the weights, with its state saved beside the
//! weights so that a resumed run continues exactly.

use std::collections::BTreeMap;
use std::path::Path;

use tch::{Kind, Tensor, nn};

use super::ModelError;

/// AdamW state: first and second moments per parameter.
pub(crate) struct AdamW {
    names: Vec<String>,
    params: Vec<Tensor>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    ema: Option<(f64, Vec<Tensor>)>,
}

impl AdamW {
    pub(crate) fn new(vs: &nn::VarStore, ema: Option<f64>) -> Self {
        let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let names = vars.iter().map(|(n, _)| n.clone()).collect();
        let params: Vec<Tensor> = vars.into_iter().map(|(_, t)| t).collect();
        let m = params.iter().map(Tensor::zeros_like).collect();
        let v = params.iter().map(Tensor::zeros_like).collect();
        let ema = ema.map(|d| (d, params.iter().map(|p| p.detach().copy()).collect()));
        Self {
            names,
            params,
            m,
            v,
            ema,
        }
    }

    /// Clips the gradients to `max_norm` and returns the norm before clipping.
    pub(crate) fn clip(&self, max_norm: f64) -> f64 {
        let grads: Vec<Tensor> = self.params.iter().map(Tensor::grad).filter(Tensor::defined).collect();
        let total: f64 = grads
            .iter()
            .map(|g| g.pow_tensor_scalar(2).sum(Kind::Double).double_value(&[]))
            .sum();
        let norm = total.sqrt();
        if norm > max_norm && norm.is_finite() {
            let scale = max_norm / (norm + 1e-6);
            tch::no_grad(|| {
                for g in &grads {
                    let _ = g.shallow_clone().g_mul_scalar_(scale);
                }
            });
        }
        norm
    }

    pub(crate) fn step(&mut self, step: usize, lr: f64, weight_decay: f64) {
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8);
        let t = (step + 1) as f64;
        let (c1, c2) = (1.0 - b1.powf(t), 1.0 - b2.powf(t));
        tch::no_grad(|| {
            for ((p, m), v) in self.params.iter().zip(&mut self.m).zip(&mut self.v) {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let mut p = p.shallow_clone();
                // Decoupled weight decay on matrices only (not biases, norms, embeddings of one row).
                if p.dim() >= 2 {
                    let _ = p.g_mul_scalar_(1.0 - lr * weight_decay);
                }
                let _ = m.g_mul_scalar_(b1).g_add_(&(&g * (1.0 - b1)));
                let _ = v.g_mul_scalar_(b2).g_add_(&(&g * &g * (1.0 - b2)));
                let update = (&*m / c1) / ((&*v / c2).sqrt() + eps);
                let _ = p.g_sub_(&(update * lr));
            }
            if let Some((decay, shadow)) = &mut self.ema {
                for (s, p) in shadow.iter_mut().zip(&self.params) {
                    let _ = s.g_mul_scalar_(*decay).g_add_(&(p * (1.0 - *decay)));
                }
            }
        });
    }

    /// Restarts the EMA at the current parameters (after they were set other than by a step).
    pub(crate) fn resync_ema(&mut self) {
        if let Some((_, shadow)) = &mut self.ema {
            tch::no_grad(|| {
                for (s, p) in shadow.iter_mut().zip(&self.params) {
                    s.copy_(p);
                }
            });
        }
    }

    /// The parameters, in the optimizer's order.
    pub(crate) fn params(&self) -> &[Tensor] {
        &self.params
    }

    pub(crate) fn zero_grad(&mut self) {
        for p in &mut self.params {
            p.zero_grad();
        }
    }

    pub(crate) fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (i, name) in self.names.iter().enumerate() {
            out.push((format!("optim.m.{name}"), self.m[i].shallow_clone()));
            out.push((format!("optim.v.{name}"), self.v[i].shallow_clone()));
            if let Some((_, shadow)) = &self.ema {
                out.push((format!("ema.{name}"), shadow[i].shallow_clone()));
            }
        }
        out
    }

    pub(crate) fn restore(&mut self, state: &BTreeMap<String, Tensor>, origin: &Path) -> Result<(), ModelError> {
        for (i, name) in self.names.iter().enumerate() {
            let get = |key: String| {
                state.get(&key).ok_or_else(|| ModelError::Weights {
                    path: origin.to_owned(),
                    message: format!("missing key {key}: the checkpoint cannot resume this run"),
                })
            };
            tch::no_grad(|| -> Result<(), ModelError> {
                self.m[i].f_copy_(get(format!("optim.m.{name}"))?)?;
                self.v[i].f_copy_(get(format!("optim.v.{name}"))?)?;
                if let Some((_, shadow)) = &mut self.ema {
                    shadow[i].f_copy_(get(format!("ema.{name}"))?)?;
                }
                Ok(())
            })?;
        }
        Ok(())
    }

    /// Runs `f` with the inference weights in the parameters (the EMA shadow when on), so that
    /// what is validated is what [`AdamW::inference`] saves; the parameters are restored after.
    pub(crate) fn with_inference<R>(&self, f: impl FnOnce() -> R) -> R {
        let Some((_, shadow)) = &self.ema else {
            return f();
        };
        let kept: Vec<Tensor> = tch::no_grad(|| {
            self.params
                .iter()
                .zip(shadow)
                .map(|(p, s)| {
                    let kept = p.detach().copy();
                    p.shallow_clone().copy_(s);
                    kept
                })
                .collect()
        });
        let out = f();
        tch::no_grad(|| {
            for (p, k) in self.params.iter().zip(&kept) {
                p.shallow_clone().copy_(k);
            }
        });
        out
    }

    /// Inference weights: the EMA shadow when on, else the parameters.
    pub(crate) fn inference(&self) -> Vec<(String, Tensor)> {
        match &self.ema {
            Some((_, shadow)) => self
                .names
                .iter()
                .cloned()
                .zip(shadow.iter().map(Tensor::shallow_clone))
                .collect(),
            None => self
                .names
                .iter()
                .cloned()
                .zip(self.params.iter().map(Tensor::shallow_clone))
                .collect(),
        }
    }
}

/// Dynamic loss scaling for float16 autocast: the loss is multiplied by `scale` before the
/// backward pass so that small gradients do not underflow in half precision, and the gradients
/// are divided by it before clipping and the step. A step whose gradients came out non-finite is
/// skipped and the scale halved; after [`LossScale::GROWTH_INTERVAL`] good steps in a row it is
/// doubled. Off, the scale is 1 and nothing is checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossScale {
    enabled: bool,
    scale: f64,
    good_steps: usize,
}

impl LossScale {
    /// The first scale.
    pub const START: f64 = 65536.0;
    /// Good steps in a row before the scale doubles.
    pub const GROWTH_INTERVAL: usize = 2000;

    /// A loss scale, on or off.
    pub fn new(enabled: bool) -> Self {
        Self {
            enabled,
            scale: if enabled { Self::START } else { 1.0 },
            good_steps: 0,
        }
    }

    /// What to multiply the loss by before the backward pass.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Divides the gradients of `params` by the scale and says whether they are all finite
    /// (the step is to be taken); adjusts the scale. Off: true, gradients untouched.
    pub fn unscale(&mut self, params: &[Tensor]) -> bool {
        if !self.enabled {
            return true;
        }
        let inverse = 1.0 / self.scale;
        let finite = tch::no_grad(|| {
            let mut finite = true;
            for g in params.iter().map(Tensor::grad).filter(Tensor::defined) {
                let _ = g.shallow_clone().g_mul_scalar_(inverse);
                finite &= bool::try_from(g.isfinite().all()).unwrap_or(false);
            }
            finite
        });
        if finite {
            self.good_steps += 1;
            if self.good_steps >= Self::GROWTH_INTERVAL {
                self.scale *= 2.0;
                self.good_steps = 0;
            }
        } else {
            self.scale = (self.scale / 2.0).max(1.0);
            self.good_steps = 0;
        }
        finite
    }
}

/// CRC-32 over the names and fingerprints of a run's training files (the data hash both runs
/// record).
pub(crate) fn data_hash(files: &[std::path::PathBuf]) -> Result<String, ModelError> {
    let mut hasher = crc32fast::Hasher::new();
    for f in files {
        hasher.update(
            f.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
                .as_bytes(),
        );
        hasher.update(super::encoder::file_fingerprint(f)?.as_bytes());
    }
    Ok(format!("{:08x}", hasher.finalize()))
}

/// The model's weights of a checkpoint: everything but the optimizer's moments and the EMA.
pub(crate) fn weights_only(tensors: &BTreeMap<String, Tensor>) -> BTreeMap<String, Tensor> {
    tensors
        .iter()
        .filter(|(k, _)| !k.starts_with("optim.") && !k.starts_with("ema."))
        .map(|(k, v)| (k.clone(), v.shallow_clone()))
        .collect()
}

/// The run folder's `scalars.csv`, appended to; a fresh run (`resumed_from == 0`) starts it
/// anew with `header`.
pub(crate) fn scalars_csv(
    out: &Path,
    header: &str,
    resumed_from: usize,
) -> Result<(std::fs::File, std::path::PathBuf), ModelError> {
    use std::io::Write;
    let path = out.join("scalars.csv");
    let mut csv = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(ModelError::io(&path))?;
    if resumed_from == 0 {
        csv.set_len(0).map_err(ModelError::io(&path))?;
        writeln!(csv, "{header}").map_err(ModelError::io(&path))?;
    }
    Ok((csv, path))
}

/// Saves a run: the checkpoint (weights + optimizer state) to resume from, the inference
/// weights when `inference` (or when there are none yet), and `run.json`.
pub(crate) fn save_run(
    out: &Path,
    vs: &nn::VarStore,
    opt: &AdamW,
    metadata: &BTreeMap<String, String>,
    inference: bool,
    info_json: &str,
) -> Result<(), ModelError> {
    let mut all: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    all.extend(opt.state());
    all.sort_by(|a, b| a.0.cmp(&b.0));
    super::store::write_tensors(&out.join("checkpoint.safetensors"), &all, metadata)?;
    let model = out.join("model.safetensors");
    if inference || !model.is_file() {
        super::store::write_tensors(&model, &opt.inference(), metadata)?;
    }
    crate::outputs::write_atomic(&out.join("run.json"), info_json.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loss_scale_unscales_skips_non_finite_steps_and_grows() {
        let mut p = Tensor::ones([3], (Kind::Float, tch::Device::Cpu)).set_requires_grad(true);
        let mut scale = LossScale::new(true);
        (&p * 2.0 * scale.scale()).sum(Kind::Float).backward();
        assert!(scale.unscale(std::slice::from_ref(&p)));
        let g = Vec::<f32>::try_from(p.grad()).unwrap();
        assert_eq!(g, vec![2.0; 3], "gradients divided back by the scale");
        // An overflow: the step is skipped and the scale halved.
        p.zero_grad();
        (&p * f64::INFINITY).sum(Kind::Float).backward();
        assert!(!scale.unscale(std::slice::from_ref(&p)));
        assert_eq!(scale.scale(), LossScale::START / 2.0);
        // Good steps in a row double it.
        for _ in 0..LossScale::GROWTH_INTERVAL {
            p.zero_grad();
            p.sum(Kind::Float).backward();
            assert!(scale.unscale(std::slice::from_ref(&p)));
        }
        assert_eq!(scale.scale(), LossScale::START);
        // Off: scale 1, gradients untouched, every step taken.
        let mut off = LossScale::new(false);
        p.zero_grad();
        (&p * f64::INFINITY).sum(Kind::Float).backward();
        assert_eq!(off.scale(), 1.0);
        assert!(off.unscale(std::slice::from_ref(&p)));
    }
}
