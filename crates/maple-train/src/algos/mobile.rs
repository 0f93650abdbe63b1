//! MOBILE's model-Bellman-inconsistency penalty (Sun et al. 2023; MOB `policies/mobile.py`
//! `compute_lcb`), applied to a mixed batch before [`maple_agents::sac::Sac::update_mixed`].
//!
//! For each model row `(s, a)`: every elite `i` of the ensemble predicts a Gaussian over the
//! next state; `N` next states `s′_ij = μ_i + σ_i ε` are drawn from each; the current actor
//! samples `a′_ij ~ π(·|s′_ij)` and the target critics give `q_ij = min_k Q̄_k(s′_ij, a′_ij)`;
//! the penalty is `u = Std_i(mean_j q_ij)` (Bessel's `M − 1`), and the row's reward becomes
//! `r − β·u`. Real rows keep their reward (penalty 0). As in the reference the spread covers
//! the critics' part of the Bellman estimate only (no model reward, no γ).
//!
//! Draws, from the caller's generator: the `ε` of every elite, row and sample (elite-major,
//! then row, then sample, then state dimension), then the actor's samples
//! ([`maple_agents::sac::Sac::target_min_q`]).

use maple_agents::sac::{Batch, QScratch, Sac};
use maple_core::Rng;
use maple_dynamics::{Ensemble, Prediction};

use crate::error::RunError;

/// The penalty's settings and buffers.
pub struct BellmanPenalty {
    beta: f32,
    samples: usize,
    pred: Prediction,
    next_obs: Vec<f32>,
    q: Vec<f32>,
    scratch: QScratch,
}

impl std::fmt::Debug for BellmanPenalty {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BellmanPenalty")
            .field("beta", &self.beta)
            .field("samples", &self.samples)
            .finish_non_exhaustive()
    }
}

impl BellmanPenalty {
    /// Buffers for batches of up to `rows` model rows over `elites` elites, `samples` next
    /// states each.
    pub fn new(agent: &Sac, beta: f32, samples: usize, elites: usize, rows: usize) -> Self {
        let n = rows * elites * samples;
        BellmanPenalty {
            beta,
            samples,
            pred: Prediction::default(),
            next_obs: vec![0.0; n * agent.config().obs_dim],
            q: vec![0.0; n],
            scratch: agent.q_scratch(n),
        }
    }

    /// Subtracts `β·u` from the rewards of `batch`'s model rows (`n_real..len`); returns the
    /// mean `u` over them (0 when there are none).
    pub fn apply(
        &mut self,
        agent: &Sac,
        ensemble: &Ensemble,
        batch: &mut Batch,
        n_real: usize,
        rng: &mut Rng,
    ) -> Result<f32, RunError> {
        let (s, a) = (agent.config().obs_dim, agent.config().act_dim);
        let m = batch.len - n_real;
        if m == 0 {
            return Ok(0.0);
        }
        let elites = ensemble.elites();
        let obs = &batch.obs[n_real * s..batch.len * s];
        let act = &batch.act[n_real * a..batch.len * a];
        ensemble
            .predict_members_into(obs, act, m, elites, &mut self.pred)
            .map_err(crate::rollout::RolloutError::from)?;
        let n = self.sample_next_states(elites, m, s, rng);
        agent.target_min_q(&self.next_obs[..n * s], n, rng, &mut self.scratch, &mut self.q[..n]);
        let mut total = 0.0f64;
        for r in 0..m {
            let u = self.spread(elites.len(), m, r);
            batch.rew[n_real + r] -= self.beta * u;
            total += u as f64;
        }
        Ok((total / m as f64) as f32)
    }

    /// `s′_ij = μ_i + σ_i ε` for every elite `i`, row and sample `j` into `next_obs`, elite
    /// major; returns their count.
    fn sample_next_states(&mut self, elites: &[usize], m: usize, s: usize, rng: &mut Rng) -> usize {
        let o = self.pred.out_dim;
        let mut at = 0;
        for &e in elites {
            let (mean, logvar) = (self.pred.member_mean(e), self.pred.member_logvar(e));
            for r in 0..m {
                let (mu, lv) = (&mean[r * o + 1..(r + 1) * o], &logvar[r * o + 1..(r + 1) * o]);
                for _ in 0..self.samples {
                    let out = &mut self.next_obs[at * s..(at + 1) * s];
                    for ((x, &mu), &lv) in out.iter_mut().zip(mu).zip(lv) {
                        *x = mu + (0.5 * lv).exp() * rng.normal();
                    }
                    at += 1;
                }
            }
        }
        at
    }

    /// `Std_i(mean_j q_ij)` of row `r` (of `m`) over `elites` elites, Bessel-corrected
    /// (Welford's update, in `f64`; 0 for a single elite).
    fn spread(&self, elites: usize, m: usize, r: usize) -> f32 {
        let n = self.samples;
        let (mut mean, mut m2) = (0.0f64, 0.0f64);
        for i in 0..elites {
            let q = &self.q[(i * m + r) * n..(i * m + r + 1) * n];
            let x = q.iter().map(|&x| x as f64).sum::<f64>() / n as f64;
            let d = x - mean;
            mean += d / (i + 1) as f64;
            m2 += d * (x - mean);
        }
        if elites < 2 { 0.0 } else { (m2 / (elites - 1) as f64).sqrt() as f32 }
    }
}

#[cfg(test)]
mod tests;
