//! Compute devices for the learning stages, and a libtorch self-test.
//!
//! libtorch is linked dynamically (see `scripts/setup-libtorch.sh`); [`selftest`] proves it
//! loads and trains by fitting a small linear model with autograd and an optimizer, the same
//! machinery the world model and policy use.

use serde::Serialize;
use tch::nn::{self, Module, OptimizerConfig};
use tch::{Device, Kind, Tensor};

/// The device to train on: CUDA when libtorch was built with it and a GPU is present, else CPU.
pub fn best_device() -> Device {
    Device::cuda_if_available()
}

/// What [`selftest`] found.
#[derive(Debug, Clone, Serialize)]
pub struct SelfTest {
    /// Device used.
    pub device: String,
    /// Whether CUDA is usable.
    pub cuda_available: bool,
    /// Intra-op threads libtorch uses.
    pub threads: i32,
    /// Mean squared error before training.
    pub initial_loss: f64,
    /// Mean squared error after training.
    pub final_loss: f64,
    /// Largest error of the fitted weights against the true ones.
    pub weight_error: f64,
    /// Optimizer steps taken.
    pub steps: usize,
}

/// Errors of the self-test.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// libtorch raised an error.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// Training did not converge, so something in libtorch is broken.
    #[error("libtorch self-test did not converge: loss {initial:.3e} -> {last:.3e}")]
    NoConvergence {
        /// Loss before training.
        initial: f64,
        /// Loss after training.
        last: f64,
    },
}

/// Fits `y = W x + b` (4 → 2) with Adam on `device` and checks that the weights are recovered.
pub fn selftest(device: Device, steps: usize) -> Result<SelfTest, DeviceError> {
    tch::manual_seed(0);
    let vs = nn::VarStore::new(device);
    let model = nn::linear(vs.root() / "probe", 4, 2, Default::default());
    let true_w = Tensor::from_slice(&[1.0f32, -2.0, 0.5, 3.0, 0.0, 1.5, -1.0, 2.0])
        .reshape([2, 4])
        .to_device(device);
    let true_b = Tensor::from_slice(&[0.3f32, -0.7]).to_device(device);
    let x = Tensor::randn([256, 4], (Kind::Float, device));
    let y = x.matmul(&true_w.tr()) + &true_b;
    let mut opt = nn::Adam::default().build(&vs, 0.05)?;
    let initial_loss = model.forward(&x).mse_loss(&y, tch::Reduction::Mean).double_value(&[]);
    let mut last = initial_loss;
    for _ in 0..steps {
        let loss = model.forward(&x).mse_loss(&y, tch::Reduction::Mean);
        opt.backward_step(&loss);
        last = loss.double_value(&[]);
    }
    let vars = vs.variables();
    let weight_error = vars
        .get("probe.weight")
        .map(|w| (w - &true_w).abs().max().double_value(&[]))
        .unwrap_or(f64::INFINITY);
    if last.is_nan() || last >= initial_loss * 1e-3 || weight_error > 1e-2 {
        return Err(DeviceError::NoConvergence {
            initial: initial_loss,
            last,
        });
    }
    Ok(SelfTest {
        device: format!("{device:?}"),
        cuda_available: tch::Cuda::is_available(),
        threads: tch::get_num_threads(),
        initial_loss,
        final_loss: last,
        weight_error,
        steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn libtorch_trains_on_cpu() {
        let report = selftest(Device::Cpu, 400).unwrap();
        assert!(report.final_loss < 1e-4, "{report:?}");
        assert!(report.weight_error < 1e-2);
    }
}
