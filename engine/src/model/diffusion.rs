//! Diffusion over action chunks, apart from the network (paper Sec. III-C, as RDT-1B): DDPM
//! training with sample prediction (the network outputs the clean chunk) and DPM-Solver++
//! multistep sampling.
//!
//! - [`NoiseSchedule`]: the discrete forward process, `ᾱ_t` for `t = 0 … T−1` from
//!   `squaredcos_cap_v2` (or linear) betas, and [`NoiseSchedule::add_noise`] for training.
//! - [`Scheduler`]: a sampler as a sequence of timesteps and one update per step from the
//!   network's clean-sample estimate. [`DpmSolverPp`] is the second-order multistep
//!   DPM-Solver++ (Lu et al. 2022, the `midpoint` form with first-order first and last steps,
//!   which is what `diffusers`' `DPMSolverMultistepScheduler` does for fewer than 15 steps);
//!   [`Ddpm`] is ancestral DDPM sampling, the slow reference.
//!
//! Conventions: `α_t = √ᾱ_t`, `σ_t = √(1 − ᾱ_t)`, `λ_t = ln(α_t / σ_t)`; a sample at timestep
//! t is `x_t = α_t·x_0 + σ_t·ε`. The final step of every scheduler goes to σ = 0, i.e. returns
//! the clean estimate's trajectory end, as `diffusers` does with `final_sigmas_type = "zero"`.

use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use super::ModelError;

/// How β_t grows over the training timesteps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BetaSchedule {
    /// `ᾱ(t) = cos²((t/T + 0.008)/1.008 · π/2)`, betas capped at 0.999 (Nichol & Dhariwal;
    /// `diffusers`' `squaredcos_cap_v2`, RDT's choice).
    SquaredcosCapV2,
    /// β linear from 1e-4 to 0.02 (Ho et al.).
    Linear,
}

/// The discrete forward process.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseSchedule {
    /// Training timesteps T.
    pub steps: usize,
    /// β_t, `t = 0 … T−1`.
    pub betas: Vec<f64>,
    /// ᾱ_t = Π_{s ≤ t} (1 − β_s).
    pub alphas_cumprod: Vec<f64>,
}

impl NoiseSchedule {
    /// `steps` timesteps of `kind`.
    pub fn new(steps: usize, kind: BetaSchedule) -> Result<Self, ModelError> {
        if steps < 2 {
            return Err(ModelError::Config {
                origin: "noise schedule".into(),
                field: "train_timesteps".into(),
                value: steps.to_string(),
                reason: "must be at least 2".into(),
            });
        }
        let n = steps as f64;
        let betas: Vec<f64> = match kind {
            BetaSchedule::SquaredcosCapV2 => {
                let abar = |t: f64| ((t + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2).cos().powi(2);
                (0..steps)
                    .map(|i| (1.0 - abar((i + 1) as f64 / n) / abar(i as f64 / n)).min(0.999))
                    .collect()
            }
            BetaSchedule::Linear => (0..steps)
                .map(|i| 1e-4 + (0.02 - 1e-4) * i as f64 / (n - 1.0))
                .collect(),
        };
        let mut alphas_cumprod = Vec::with_capacity(steps);
        let mut prod = 1.0;
        for b in &betas {
            prod *= 1.0 - b;
            alphas_cumprod.push(prod);
        }
        Ok(Self {
            steps,
            betas,
            alphas_cumprod,
        })
    }

    /// `(α_t, σ_t)` of timestep `t`.
    pub fn alpha_sigma(&self, t: usize) -> (f64, f64) {
        let abar = self.alphas_cumprod[t.min(self.steps - 1)];
        (abar.sqrt(), (1.0 - abar).sqrt())
    }

    /// `x_t = α_t·x_0 + σ_t·ε` for a batch: `x0`, `noise` `[B, …]`, `timesteps` `[B]` (int64).
    pub fn add_noise(&self, x0: &Tensor, noise: &Tensor, timesteps: &Tensor) -> Tensor {
        let abar = Tensor::from_slice(&self.alphas_cumprod)
            .to_kind(Kind::Float)
            .to_device(x0.device())
            .index_select(0, timesteps);
        let mut shape = vec![-1i64];
        shape.extend(std::iter::repeat_n(1, x0.dim() - 1));
        let a = abar.sqrt().view(shape.as_slice());
        let s = (abar.ones_like() - abar).sqrt().view(shape.as_slice());
        x0 * a + noise * s
    }
}

/// A sampler: which timesteps the network is asked at, and how a sample moves from one to the
/// next given the network's clean-sample estimate there. One instance samples one chunk (or
/// one batch) from start to end; [`Scheduler::reset`] starts again.
pub trait Scheduler: Send {
    /// The timesteps, from the noisiest down (each in `0 … T−1`).
    fn timesteps(&self) -> &[usize];
    /// Forgets the previous estimates (call before sampling another chunk).
    fn reset(&mut self);
    /// The sample after step `index` (whose timestep is `timesteps()[index]`), from the sample
    /// `x` at that timestep and the network's clean-sample estimate `x0`. `noise` is consumed
    /// only by stochastic samplers.
    fn step(&mut self, index: usize, x: &Tensor, x0: &Tensor, noise: Option<&Tensor>) -> Tensor;
    /// Whether [`Scheduler::step`] uses `noise`.
    fn stochastic(&self) -> bool {
        false
    }
}

/// Timesteps spaced evenly over `0 … T−1` (diffusers' `linspace` spacing, numpy's rounding of
/// halves to even), noisiest first; at most `T` of them, none repeated.
pub fn linspace_timesteps(train_steps: usize, inference_steps: usize) -> Vec<usize> {
    let n = inference_steps.clamp(1, train_steps.max(1));
    let last = train_steps.saturating_sub(1) as f64;
    let mut out: Vec<usize> = (0..n)
        .map(|i| (last * (n - i) as f64 / n as f64).round_ties_even() as usize)
        .collect();
    out.dedup();
    out
}

/// Second-order multistep DPM-Solver++ with data prediction.
#[derive(Debug)]
pub struct DpmSolverPp {
    schedule: NoiseSchedule,
    timesteps: Vec<usize>,
    /// Clean estimates and the λ of the timestep they came from, newest last.
    history: Vec<(Tensor, f64)>,
}

impl DpmSolverPp {
    /// `inference_steps` steps over `schedule` (RDT samples with 5).
    pub fn new(schedule: NoiseSchedule, inference_steps: usize) -> Self {
        let timesteps = linspace_timesteps(schedule.steps, inference_steps);
        Self {
            schedule,
            timesteps,
            history: Vec::new(),
        }
    }

    fn lambda(&self, t: usize) -> f64 {
        let (a, s) = self.schedule.alpha_sigma(t);
        a.ln() - s.ln()
    }
}

impl Scheduler for DpmSolverPp {
    fn timesteps(&self) -> &[usize] {
        &self.timesteps
    }

    fn reset(&mut self) {
        self.history.clear();
    }

    fn step(&mut self, index: usize, x: &Tensor, x0: &Tensor, _noise: Option<&Tensor>) -> Tensor {
        let s = self.timesteps[index];
        let lambda_s = self.lambda(s);
        let (_, sigma_s) = self.schedule.alpha_sigma(s);
        let last = index + 1 == self.timesteps.len();
        self.history.push((x0.shallow_clone(), lambda_s));
        if self.history.len() > 2 {
            drop(self.history.remove(0));
        }
        if last {
            // σ_next = 0: the solution is the clean estimate (exactly what the first-order
            // update gives in that limit).
            return x0.shallow_clone();
        }
        let t = self.timesteps[index + 1];
        let (alpha_t, sigma_t) = self.schedule.alpha_sigma(t);
        let h = self.lambda(t) - lambda_s;
        let phi = (-h).exp_m1(); // e^{−h} − 1
        let first = x * (sigma_t / sigma_s) - x0 * (alpha_t * phi);
        // Second order once a previous estimate exists (the first step is first order).
        match self.history.as_slice() {
            [(m1, lambda_1), (m0, _)] if index >= 1 && (lambda_s - lambda_1).abs() > 1e-12 => {
                let r0 = (lambda_s - lambda_1) / h;
                let d1 = (m0 - m1) * (1.0 / r0);
                first - d1 * (0.5 * alpha_t * phi)
            }
            _ => first,
        }
    }
}

/// Ancestral DDPM sampling over `timesteps` (every training step by default): the posterior
/// `q(x_{t'} | x_t, x̂_0)` between consecutive timesteps, sampled with the given noise.
#[derive(Debug)]
pub struct Ddpm {
    schedule: NoiseSchedule,
    timesteps: Vec<usize>,
}

impl Ddpm {
    /// `inference_steps` steps over `schedule` (its `steps` for the textbook sampler).
    pub fn new(schedule: NoiseSchedule, inference_steps: usize) -> Self {
        let timesteps = linspace_timesteps(schedule.steps, inference_steps);
        Self { schedule, timesteps }
    }
}

impl Scheduler for Ddpm {
    fn timesteps(&self) -> &[usize] {
        &self.timesteps
    }

    fn reset(&mut self) {}

    fn step(&mut self, index: usize, x: &Tensor, x0: &Tensor, noise: Option<&Tensor>) -> Tensor {
        let t = self.timesteps[index];
        let Some(&prev) = self.timesteps.get(index + 1) else {
            return x0.shallow_clone();
        };
        let abar_t = self.schedule.alphas_cumprod[t];
        let abar_p = self.schedule.alphas_cumprod[prev];
        let alpha = abar_t / abar_p; // the step's ∏(1 − β)
        let beta = 1.0 - alpha;
        let c0 = abar_p.sqrt() * beta / (1.0 - abar_t);
        let ct = alpha.sqrt() * (1.0 - abar_p) / (1.0 - abar_t);
        let mean = x0 * c0 + x * ct;
        let var = beta * (1.0 - abar_p) / (1.0 - abar_t);
        match noise {
            Some(z) => mean + z * var.max(0.0).sqrt(),
            None => mean,
        }
    }

    fn stochastic(&self) -> bool {
        true
    }
}

/// Runs `scheduler` from `x` (pure noise at the first timestep) with the clean-sample
/// estimator `denoise(x_t, t)`; `on_step(index, x_t, x̂_0)` sees every iteration (for the app's
/// denoising viewer). Stochastic schedulers draw their noise from libtorch's generator.
pub fn sample(
    scheduler: &mut dyn Scheduler,
    x: Tensor,
    mut denoise: impl FnMut(&Tensor, usize) -> Tensor,
    mut on_step: impl FnMut(usize, &Tensor, &Tensor),
) -> Tensor {
    scheduler.reset();
    let steps = scheduler.timesteps().to_vec();
    let mut x = x;
    for (i, &t) in steps.iter().enumerate() {
        let x0 = denoise(&x, t);
        on_step(i, &x, &x0);
        let noise = scheduler.stochastic().then(|| x.randn_like());
        x = scheduler.step(i, &x, &x0, noise.as_ref());
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linspace_matches_diffusers_for_five_steps() {
        // diffusers: np.linspace(0, 999, 6).round()[::-1][:-1]
        assert_eq!(linspace_timesteps(1000, 5), vec![999, 799, 599, 400, 200]);
    }

    #[test]
    fn timesteps_never_repeat_and_round_halves_to_even() {
        // numpy: np.linspace(0, 999, 7).round() has 166.5 → 166.
        assert_eq!(linspace_timesteps(1000, 6), vec![999, 832, 666, 500, 333, 166]);
        // More steps than timesteps: every timestep at most once (rounding merges one pair).
        let all = linspace_timesteps(1000, 5000);
        assert!((990..=1000).contains(&all.len()), "{}", all.len());
        assert!(all.windows(2).all(|w| w[1] < w[0]));
    }

    #[test]
    fn schedule_is_monotone_and_ends_near_zero() {
        let s = NoiseSchedule::new(1000, BetaSchedule::SquaredcosCapV2).unwrap();
        assert!(s.alphas_cumprod.windows(2).all(|w| w[1] < w[0]));
        assert!(s.alphas_cumprod[999] < 1e-4 && s.alphas_cumprod[0] > 0.999);
    }
}
