//! Damped-least-squares inverse kinematics for any [`SerialChain`].
//!
//! Levenberg–Marquardt with Sugihara's adaptive damping (λ = ½‖e‖² + λ₀): each step solves
//! `(JᵀJ + λI) Δq = Jᵀe`, is clamped into the joint limits and kept only if it lowers the
//! error. When it stalls in a local minimum the solver restarts from a random configuration
//! within the limits (seeded, so results are reproducible).

use nalgebra::{DMatrix, DVector, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::{RobotError, SerialChain};
use crate::pose::Pose;

/// Errors of an IK query.
#[derive(Debug, thiserror::Error)]
pub enum IkError {
    /// No configuration within the limits reaches the target.
    #[error(
        "target is unreachable: best residual {position_error:.3e} m / {rotation_error_deg:.3e} deg after {attempts} attempts{detail}"
    )]
    Unreachable {
        /// Best position residual found (m).
        position_error: f64,
        /// Best rotation residual found (deg).
        rotation_error_deg: f64,
        /// Starts tried.
        attempts: usize,
        /// Extra information (e.g. why a closed-form solver found nothing).
        detail: String,
    },
    /// The target pose is not finite.
    #[error("IK target pose is not finite")]
    NotFinite,
    /// A problem with the seed or chain.
    #[error(transparent)]
    Robot(#[from] RobotError),
}

/// Settings of the damped-least-squares solver.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct DlsSolver {
    /// Iterations per start.
    pub max_iterations: usize,
    /// Restarts from random configurations after the seed fails.
    pub restarts: usize,
    /// Accepted position residual (m).
    pub position_tolerance: f64,
    /// Accepted rotation residual (rad).
    pub rotation_tolerance: f64,
    /// Constant part of the damping (λ₀).
    pub damping: f64,
    /// Metres per radian when weighting rotation against position errors.
    pub rotation_weight: f64,
    /// Largest joint step per iteration (rad or m).
    pub max_step: f64,
    /// Seed of the restart generator.
    pub seed: u64,
}

impl Default for DlsSolver {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            restarts: 20,
            position_tolerance: 1e-9,
            rotation_tolerance: 1e-9,
            damping: 1e-6,
            rotation_weight: 0.5,
            max_step: 0.5,
            seed: 0,
        }
    }
}

/// A configuration that reaches the target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IkSolution {
    /// Chain variables.
    pub q: Vec<f64>,
    /// Position residual (m).
    pub position_error: f64,
    /// Rotation residual (rad).
    pub rotation_error: f64,
    /// Iterations used in total.
    pub iterations: usize,
}

/// The 6-vector error `[p_target − p, log(R_target · Rᵀ)]` in the base frame.
pub fn pose_error(current: &Pose, target: &Pose) -> Vector6<f64> {
    let dp = target.translation() - current.translation();
    let dr = (target.rotation() * current.rotation().inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

impl DlsSolver {
    /// Solves for `base_from_tcp = target`, starting from `seed_q` (chain variables).
    pub fn solve(&self, chain: &SerialChain, target: &Pose, seed_q: &[f64]) -> Result<IkSolution, IkError> {
        if !target.is_finite() {
            return Err(IkError::NotFinite);
        }
        chain.forward_kinematics(seed_q)?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut best: Option<IkSolution> = None;
        let mut iterations = 0;
        let attempts = self.restarts + 1;
        for attempt in 0..attempts {
            let start: Vec<f64> = if attempt == 0 {
                seed_q
                    .iter()
                    .zip(chain.lower().iter().zip(chain.upper()))
                    .map(|(v, (lo, hi))| v.clamp(*lo, *hi))
                    .collect()
            } else {
                chain
                    .lower()
                    .iter()
                    .zip(chain.upper())
                    .map(|(lo, hi)| {
                        let (lo, hi) = (lo.max(-std::f64::consts::PI), hi.min(std::f64::consts::PI));
                        if lo < hi { rng.random_range(lo..hi) } else { lo }
                    })
                    .collect()
            };
            let candidate = self.descend(chain, target, start, &mut iterations);
            let done = candidate.position_error <= self.position_tolerance
                && candidate.rotation_error <= self.rotation_tolerance;
            let better = best.as_ref().is_none_or(|b| self.cost(&candidate) < self.cost(b));
            if better {
                best = Some(candidate);
            }
            if done {
                break;
            }
        }
        match best {
            Some(mut b)
                if b.position_error <= self.position_tolerance && b.rotation_error <= self.rotation_tolerance =>
            {
                b.iterations = iterations;
                Ok(b)
            }
            other => Err(IkError::Unreachable {
                position_error: other.as_ref().map_or(f64::NAN, |b| b.position_error),
                rotation_error_deg: other.as_ref().map_or(f64::NAN, |b| b.rotation_error.to_degrees()),
                attempts,
                detail: String::new(),
            }),
        }
    }

    fn cost(&self, s: &IkSolution) -> f64 {
        s.position_error.powi(2) + (self.rotation_weight * s.rotation_error).powi(2)
    }

    fn weighted(&self, e: &Vector6<f64>) -> DVector<f64> {
        let w = self.rotation_weight;
        DVector::from_column_slice(&[e[0], e[1], e[2], w * e[3], w * e[4], w * e[5]])
    }

    fn descend(&self, chain: &SerialChain, target: &Pose, mut q: Vec<f64>, iterations: &mut usize) -> IkSolution {
        let n = chain.dof();
        let (mut pose, mut jac) = chain.jacobian_unchecked(&q);
        let mut e = self.weighted(&pose_error(&pose, target));
        let mut energy = 0.5 * e.norm_squared();
        let mut extra = 1.0;
        for _ in 0..self.max_iterations {
            *iterations += 1;
            let raw = pose_error(&pose, target);
            if Vector3::new(raw[0], raw[1], raw[2]).norm() <= self.position_tolerance
                && Vector3::new(raw[3], raw[4], raw[5]).norm() <= self.rotation_tolerance
            {
                break;
            }
            let mut jw = jac.clone();
            for r in 3..6 {
                for c in 0..n {
                    jw[(r, c)] *= self.rotation_weight;
                }
            }
            let lambda = (energy + self.damping) * extra;
            let jt = jw.transpose();
            let h = &jt * &jw + DMatrix::identity(n, n) * lambda;
            let g = &jt * &e;
            let Some(step) = h.cholesky().map(|c| c.solve(&g)) else {
                extra *= 10.0;
                continue;
            };
            let scale = {
                let largest = step.amax();
                if largest > self.max_step {
                    self.max_step / largest
                } else {
                    1.0
                }
            };
            let trial: Vec<f64> = q
                .iter()
                .zip(step.iter())
                .zip(chain.lower().iter().zip(chain.upper()))
                .map(|((v, d), (lo, hi))| (v + d * scale).clamp(*lo, *hi))
                .collect();
            let (trial_pose, trial_jac) = chain.jacobian_unchecked(&trial);
            let trial_e = self.weighted(&pose_error(&trial_pose, target));
            let trial_energy = 0.5 * trial_e.norm_squared();
            if trial_energy < energy {
                q = trial;
                pose = trial_pose;
                jac = trial_jac;
                e = trial_e;
                energy = trial_energy;
                extra = (extra * 0.5).max(1e-3);
            } else {
                extra *= 4.0;
                if extra > 1e8 {
                    break;
                }
            }
        }
        let raw = pose_error(&pose, target);
        IkSolution {
            q,
            position_error: Vector3::new(raw[0], raw[1], raw[2]).norm(),
            rotation_error: Vector3::new(raw[3], raw[4], raw[5]).norm(),
            iterations: 0,
        }
    }
}
