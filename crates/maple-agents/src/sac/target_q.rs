//! The target critics' clipped double-Q value under fresh policy actions,
//! `min_k Q̄_k(s, ã)`, `ã ~ π(·|s)`, for many states at once: MOBILE's uncertainty penalty
//! (Sun et al. 2023; MOB `policies/mobile.py::compute_lcb`) evaluates it at every model
//! sample's next states each update.

use maple_core::Rng;
use maple_nn::rows::{concat_rows, split_halves};
use maple_nn::{GaussianCache, MlpCache, parallel};

use super::Sac;
use crate::sac_core::twin_min;

/// Scratch of [`Sac::target_min_q`] for up to a number of rows fixed at
/// [`Sac::q_scratch`]: the actor's and both target critics' activations, the noise, actions and
/// critic inputs.
#[derive(Clone, Debug)]
pub struct QScratch {
    rows: usize,
    actor_cache: MlpCache,
    critic_caches: [MlpCache; 2],
    mean: Vec<f32>,
    log_std: Vec<f32>,
    eps: Vec<f32>,
    act: Vec<f32>,
    logp: Vec<f32>,
    head_cache: GaussianCache,
    sa: Vec<f32>,
}

impl QScratch {
    /// The most rows [`Sac::target_min_q`] takes without allocating.
    pub fn max_rows(&self) -> usize {
        self.rows
    }
}

impl Sac {
    /// Scratch for [`Sac::target_min_q`] on up to `max_rows` states.
    pub fn q_scratch(&self, max_rows: usize) -> QScratch {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        let n = max_rows;
        QScratch {
            rows: n,
            actor_cache: self.actor_net.cache(n),
            critic_caches: [self.critic_net.cache(n), self.critic_net.cache(n)],
            mean: vec![0.0; n * a],
            log_std: vec![0.0; n * a],
            eps: vec![0.0; n * a],
            act: vec![0.0; n * a],
            logp: vec![0.0; n],
            head_cache: GaussianCache::new(n, a),
            sa: vec![0.0; n * (s + a)],
        }
    }

    /// For `obs[n, S]`: draws `ã ~ π(·|s)` (the tanh-Gaussian of the actor's current
    /// parameters; `n·A` normals from `rng`, the draws of [`Sac::act`] with `deterministic =
    /// false`) and writes `min_k Q̄_k(s, ã)` of the two TARGET critics into `out[..n]`.
    /// Allocates nothing when `n ≤ scratch.max_rows()` (a larger `n` regrows `scratch`).
    pub fn target_min_q(
        &self,
        obs: &[f32],
        n: usize,
        rng: &mut Rng,
        scratch: &mut QScratch,
        out: &mut [f32],
    ) {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        assert!(obs.len() >= n * s && out.len() >= n, "target_min_q: {n} rows do not fit");
        if n > scratch.rows {
            *scratch = self.q_scratch(n);
        }
        let sc = scratch;
        let head_out =
            self.actor_net.forward(&self.actor.data, &obs[..n * s], n, &mut sc.actor_cache);
        split_halves(head_out, a, n, &mut sc.mean, &mut sc.log_std);
        rng.fill_normal(&mut sc.eps[..n * a]);
        self.head.sample(
            &sc.mean[..n * a],
            &sc.log_std[..n * a],
            &sc.eps[..n * a],
            n,
            &mut sc.act[..n * a],
            &mut sc.logp[..n],
            &mut sc.head_cache,
        );
        concat_rows(&obs[..n * s], s, &sc.act[..n * a], a, n, &mut sc.sa);
        let sa = &sc.sa[..n * (s + a)];
        let [k1, k2] = &mut sc.critic_caches;
        let (t1, t2) = (&self.critics[0].target.data, &self.critics[1].target.data);
        let net = &self.critic_net;
        let (q1, q2) = parallel::join(|| net.forward(t1, sa, n, k1), || net.forward(t2, sa, n, k2));
        for ((o, &x), &y) in out[..n].iter_mut().zip(q1).zip(q2) {
            *o = twin_min(x, y);
        }
    }
}
