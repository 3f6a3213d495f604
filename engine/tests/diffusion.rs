//! The diffusion schedulers against `diffusers` (reference values made by
//! `scripts/diffusion_vectors.py`), against the closed-form Gaussian case, and on a toy 2-D
//! distribution learned by DDPM training with sample prediction.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use p2pt_engine::model::diffusion::{BetaSchedule, Ddpm, DpmSolverPp, NoiseSchedule, Scheduler, sample};
use tch::{Device, Kind, Tensor, nn, nn::Module, nn::OptimizerConfig};

fn reference() -> serde_json::Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/diffusion/dpm_solver.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn schedule() -> NoiseSchedule {
    NoiseSchedule::new(1000, BetaSchedule::SquaredcosCapV2).unwrap()
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

#[test]
fn alphas_cumprod_match_diffusers() {
    let r = reference();
    let s = schedule();
    for (t, want) in r["alphas_cumprod_at"].as_object().unwrap() {
        let t: usize = t.parse().unwrap();
        let want = want.as_f64().unwrap();
        // diffusers keeps its betas in float32.
        assert!(
            (s.alphas_cumprod[t] - want).abs() < 2e-6,
            "ᾱ[{t}] = {} against diffusers' {want}",
            s.alphas_cumprod[t]
        );
    }
}

/// The estimator the reference script used.
fn estimator(x: &Tensor, t: usize) -> Tensor {
    x.tanh() * (0.5 + t as f64 / 2000.0) + (x * 3.0).cos() * 0.1
}

#[test]
fn dpm_solver_follows_diffusers_step_by_step() {
    let r = reference();
    let mut solver = DpmSolverPp::new(schedule(), 5);
    let want_t: Vec<usize> = r["timesteps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_u64().unwrap() as usize)
        .collect();
    assert_eq!(solver.timesteps(), want_t.as_slice());
    let start = Tensor::from_slice(&floats(&r["start"])).view([3, 4]);
    let trajectory: Vec<Vec<f64>> = r["trajectory"].as_array().unwrap().iter().map(floats).collect();
    let mut seen = Vec::new();
    let mut x = start.shallow_clone();
    solver.reset();
    for (i, &t) in want_t.iter().enumerate() {
        let x0 = estimator(&x, t);
        x = solver.step(i, &x, &x0, None);
        seen.push(Vec::<f64>::try_from(x.flatten(0, -1)).unwrap());
    }
    for (i, (got, want)) in seen.iter().zip(&trajectory).enumerate() {
        let worst = got.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-4, "step {i}: off by {worst} from diffusers");
    }
    // The same through `sample`.
    let out = sample(&mut solver, start, estimator, |_, _, _| {});
    let got = Vec::<f64>::try_from(out.flatten(0, -1)).unwrap();
    let worst = got
        .iter()
        .zip(trajectory.last().unwrap())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-4, "sample(): off by {worst}");
}

/// Data `N(μ, s²)` per entry: the exact clean-sample estimator is
/// `E[x₀ | x_t] = μ + α s² / (α² s² + σ²) · (x_t − α μ)`, and the probability-flow ODE carries
/// `x_T = α_T μ + √(α_T² s² + σ_T²) · z` to `μ + s·z`.
#[test]
fn dpm_solver_converges_to_the_exact_gaussian_transport() {
    let s = schedule();
    let (mu, sd) = (0.7, 0.4);
    let z = Tensor::from_slice(&[-2.0f64, -1.0, -0.3, 0.0, 0.5, 1.2, 2.5]);
    let t0 = 999;
    let (a, sg) = s.alpha_sigma(t0);
    let x_t = (&z * (a * a * sd * sd + sg * sg).sqrt()) + a * mu;
    let sc = s.clone();
    let exact = move |x: &Tensor, t: usize| {
        let (a, sg) = sc.alpha_sigma(t);
        (x - a * mu) * (a * sd * sd / (a * a * sd * sd + sg * sg)) + mu
    };
    let want = &z * sd + mu;
    // With the exact estimator the error is the solver's own: it falls fast with the steps
    // (measured 0.27, 0.081, 0.0043, 0.00066, 0.00007 for 5, 10, 25, 50, 100). At 5 steps
    // most of it is the last jump, from t = 200 straight to the clean estimate.
    let errors: Vec<f64> = [5, 10, 25, 50, 100]
        .iter()
        .map(|&n| {
            let mut solver = DpmSolverPp::new(s.clone(), n);
            let got = sample(&mut solver, x_t.shallow_clone(), &exact, |_, _, _| {});
            (&got - &want).abs().max().double_value(&[])
        })
        .collect();
    assert!(errors.windows(2).all(|w| w[1] < w[0] / 2.0), "{errors:?}");
    assert!(errors[0] < 0.35 && errors[2] < 0.01 && errors[4] < 1e-3, "{errors:?}");
    // One step of the first-order update on a point mass is exact: x_t = α_t μ + σ_t z.
    let point = |_: &Tensor, _: usize| Tensor::from_slice(&[mu, mu, mu, mu, mu, mu, mu]);
    let mut one = DpmSolverPp::new(s.clone(), 5);
    let (a, sg) = s.alpha_sigma(999);
    let x = &z * sg + a * mu;
    one.reset();
    let next = one.step(0, &x, &point(&x, 999), None);
    let (a2, s2) = s.alpha_sigma(one.timesteps()[1]);
    let want = &z * s2 + a2 * mu;
    let err = (&next - &want).abs().max().double_value(&[]);
    assert!(err < 1e-9, "one DPM-Solver++ step on a point mass is off by {err}");
}

/// Four Gaussian blobs at (±1, ±1), σ = 0.1.
fn toy_batch(n: i64) -> Tensor {
    let corner = Tensor::randint(2, [n, 2], (Kind::Int64, Device::Cpu)).to_kind(Kind::Float) * 2.0 - 1.0;
    corner + Tensor::randn([n, 2], (Kind::Float, Device::Cpu)) * 0.1
}

fn time_features(t: &Tensor) -> Tensor {
    // Sinusoidal features of t / 1000.
    let f = Tensor::from_slice(&[1.0f32, 2.0, 4.0, 8.0, 16.0, 32.0]);
    let phase = t.to_kind(Kind::Float).unsqueeze(1) / 1000.0 * f.unsqueeze(0) * std::f64::consts::PI;
    Tensor::cat(&[phase.sin(), phase.cos()], 1)
}

#[test]
fn ddpm_trained_toy_distribution_is_recovered_by_dpm_solver_in_five_steps() {
    tch::manual_seed(0);
    let s = schedule();
    let vs = nn::VarStore::new(Device::Cpu);
    let p = vs.root();
    let net = nn::seq()
        .add(nn::linear(&p / "l0", 2 + 12, 256, Default::default()))
        .add_fn(|x| x.gelu("tanh"))
        .add(nn::linear(&p / "l1", 256, 256, Default::default()))
        .add_fn(|x| x.gelu("tanh"))
        .add(nn::linear(&p / "l2", 256, 256, Default::default()))
        .add_fn(|x| x.gelu("tanh"))
        .add(nn::linear(&p / "l3", 256, 2, Default::default()));
    let mut opt = nn::Adam::default().build(&vs, 1e-3).unwrap();
    let denoise = |x: &Tensor, t: &Tensor| net.forward(&Tensor::cat(&[x.shallow_clone(), time_features(t)], 1));
    for i in 0..3000 {
        if i == 2000 {
            opt.set_lr(3e-4);
        }
        let x0 = toy_batch(256);
        let t = Tensor::randint(1000, [256], (Kind::Int64, Device::Cpu));
        let noise = x0.randn_like();
        let xt = s.add_noise(&x0, &noise, &t);
        // Sample prediction: the network outputs the clean sample.
        let loss = denoise(&xt, &t).mse_loss(&x0, tch::Reduction::Mean);
        opt.backward_step(&loss);
    }
    let n = 2000;
    let x_t = Tensor::randn([n, 2], (Kind::Float, Device::Cpu));
    let near = |x: &Tensor| {
        // Distance of each sample to its nearest blob centre.
        let centre = x.sign();
        (x - centre).square().sum_dim_intlist(1, false, Kind::Float).sqrt()
    };
    let quality = |x: &Tensor| {
        let d = near(x);
        let close = d.lt(0.3).to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
        let quadrant = (x.select(1, 0).gt(0.0).to_kind(Kind::Int64) * 2 + x.select(1, 1).gt(0.0).to_kind(Kind::Int64))
            .bincount::<Tensor>(None, 4)
            .to_kind(Kind::Float)
            / n as f64;
        (close, Vec::<f64>::try_from(quadrant).unwrap())
    };
    let mut solver = DpmSolverPp::new(s.clone(), 5);
    let out = tch::no_grad(|| {
        sample(
            &mut solver,
            x_t.shallow_clone(),
            |x, t| denoise(x, &Tensor::full([n], t as i64, (Kind::Int64, Device::Cpu))),
            |_, _, _| {},
        )
    });
    let (close, quadrants) = quality(&out);
    let mean_distance = near(&out).mean(Kind::Float).double_value(&[]);
    // The noise it started from is far from the blobs; the samples are on them, all four.
    let (close_noise, _) = quality(&x_t);
    assert!(close_noise < 0.25, "{close_noise}");
    // Recovered: most samples within 3σ of a blob (the 5-step sampler's last jump, from
    // t = 200 to the clean estimate, costs some spread: 25 steps put 97 % there), each blob
    // with its share.
    assert!(close > 0.75, "only {close} of the samples are within 0.3 of a blob");
    assert!(
        mean_distance < 0.25,
        "mean distance to the nearest blob {mean_distance}"
    );
    for (i, q) in quadrants.iter().enumerate() {
        assert!(
            (0.15..0.35).contains(q),
            "blob {i} got {q} of the samples: {quadrants:?}"
        );
    }
    // The slow ancestral DDPM sampler over 100 steps agrees.
    let mut ddpm = Ddpm::new(s, 100);
    let out = tch::no_grad(|| {
        sample(
            &mut ddpm,
            x_t,
            |x, t| denoise(x, &Tensor::full([n], t as i64, (Kind::Int64, Device::Cpu))),
            |_, _, _| {},
        )
    });
    let (close, _) = quality(&out);
    assert!(close > 0.9, "DDPM: only {close} within 0.3 of a blob");
}
