"""Reference values for the diffusion schedulers (engine/src/model/diffusion.rs).

Run once by hand (not in CI), with PyPI `diffusers` and CPU `torch`:

    python scripts/diffusion_vectors.py engine/tests/data/diffusion/dpm_solver.json

It records diffusers' DDPM noise schedule (squaredcos_cap_v2, 1000 steps) and a whole
DPMSolverMultistepScheduler run (DPM-Solver++, order 2, sample prediction, 5 steps, RDT's
settings) with a fixed deterministic clean-sample estimator, so that the Rust sampler can be
checked step by step.
"""

import json
import sys

import diffusers
import torch
from diffusers import DDPMScheduler, DPMSolverMultistepScheduler


def estimator(x, t):
    # Any fixed, nonlinear function of the sample and the timestep; the Rust test computes the same.
    return torch.tanh(x) * (0.5 + t / 2000.0) + 0.1 * torch.cos(x * 3.0)


def main(out):
    torch.manual_seed(0)
    common = dict(num_train_timesteps=1000, beta_schedule="squaredcos_cap_v2", prediction_type="sample")
    ddpm = DDPMScheduler(**common, clip_sample=False)
    solver = DPMSolverMultistepScheduler(
        **common, algorithm_type="dpmsolver++", solver_order=2, final_sigmas_type="zero"
    )
    solver.set_timesteps(5)
    x = torch.randn(3, 4, dtype=torch.float64)
    start = x.clone()
    trajectory = []
    for t in solver.timesteps:
        x0 = estimator(x, float(t))
        x = solver.step(x0, t, x).prev_sample
        trajectory.append(x.flatten().tolist())
    ac = ddpm.alphas_cumprod.double()
    record = {
        "diffusers": diffusers.__version__,
        "alphas_cumprod_at": {str(i): float(ac[i]) for i in [0, 1, 10, 100, 250, 500, 750, 900, 990, 999]},
        "timesteps": [int(t) for t in solver.timesteps],
        "shape": list(start.shape),
        "start": start.flatten().tolist(),
        "trajectory": trajectory,
    }
    with open(out, "w") as f:
        json.dump(record, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1])
