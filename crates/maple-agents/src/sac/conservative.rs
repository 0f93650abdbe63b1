//! CQL(H)'s conservative critic term with importance sampling (Kumar et al. 2020; COMBO, Yu
//! et al. 2021, on mixed batches), the critic step of [`Sac::update_mixed`] when
//! [`SacConfig::conservative`](super::SacConfig::conservative) is set.
//!
//! For each push-down state `s` (rows of [`ConservativeStates`]), `3N` candidate actions, all
//! evaluated at `s`, each with the log-density of its proposal subtracted:
//! `Q_k(s, u_j) − log 0.5^|A|`, `u_j ~ U[−1, 1]^|A|`; `Q_k(s, a_j) − log π(a_j|s)`,
//! `a_j ~ π(·|s)`; `Q_k(s, a′_j) − log π(a′_j|s′)`, `a′_j ~ π(·|s′)` (`s′` the row's next
//! state). Actions and log-densities are detached (the actor gets no gradient). Then
//! `diff_k = mean_down[T · logsumexp(cand/T)] − mean_up[Q_k(s, a)]` (push-up over the real rows:
//! the first `n_real`, or all rows when there are none), and each critic minimises
//! `L_TD,k + L_C,k` with `L_C,k = α_cql · diff_k`, or, in the Lagrange form,
//! `α′ · α_cql · (diff_k − τ)`, after which `log α′` takes one Adam step ascending
//! `(L_C,1 + L_C,2)/2` (JCQL/CORL).
//!
//! Draws from the caller's generator, in this order, after the Bellman target's `a′`: the
//! uniform candidates (`m·N·|A|` uniforms, row by row, sample by sample), then the normal noise
//! of the `π(·|s)` candidates, then that of the `π(·|s′)` candidates (`m·N·|A|` normals each);
//! `m` = push-down rows. Candidate `c` of push-down row `i` sits at `i·3N + c`: `c < N`
//! uniform, `N ≤ c < 2N` from `π(·|s)`, `2N ≤ c` from `π(·|s′)`.

use maple_core::Rng;
use maple_nn::rows::{concat_rows, split_halves};
use maple_nn::{Adam, AdamConfig, GaussianCache, Mlp, MlpCache, ParamArena, TanhGaussian};
use maple_nn::{loss, parallel};

use super::config::{ConservativeConfig, ConservativeStates};
use super::{Batch, Critic, Sac, TwinStats};

/// The largest `α′` of the Lagrange form (JCQL/CORL clamp `exp(log α′)` to `[0, 1e6]`).
const ALPHA_PRIME_MAX: f32 = 1e6;

/// `diff = mean_rows[T · logsumexp_c((q_cand − log_w)/T)] − mean(q_data)` of one critic, with
/// `per_state` candidates per push-down row in `q_cand`/`log_w` (`[rows, per_state]`, row-major)
/// and the push-up values `q_data`; its gradient scaled by `scale` (α_cql, or α′ · α_cql) into
/// `dq_cand` (`scale · softmax_c((q − log_w)/T) / rows`) and `dq_data` (`−scale / len`).
/// The logsumexp subtracts each row's maximum and accumulates in `f64`. An empty `q_data`
/// contributes nothing. Returns `diff` (unscaled).
#[allow(clippy::too_many_arguments)]
pub fn conservative_term(
    q_cand: &[f32],
    log_w: &[f32],
    per_state: usize,
    q_data: &[f32],
    temperature: f32,
    scale: f32,
    dq_cand: &mut [f32],
    dq_data: &mut [f32],
) -> f32 {
    assert!(per_state > 0 && q_cand.len().is_multiple_of(per_state) && q_cand.len() == log_w.len());
    let rows = q_cand.len() / per_state;
    let t = temperature as f64;
    let mut down = 0.0f64;
    for i in 0..rows {
        let r = i * per_state..(i + 1) * per_state;
        let (q, w, dq) = (&q_cand[r.clone()], &log_w[r.clone()], &mut dq_cand[r]);
        let x = |c: usize| (q[c] as f64 - w[c] as f64) / t;
        let max = (0..per_state).map(x).fold(f64::NEG_INFINITY, f64::max);
        let sum: f64 = (0..per_state).map(|c| (x(c) - max).exp()).sum();
        down += t * (max + sum.ln());
        let g = scale as f64 / rows as f64;
        for (c, d) in dq.iter_mut().enumerate() {
            *d = (g * (x(c) - max).exp() / sum) as f32;
        }
    }
    let up = if q_data.is_empty() {
        0.0
    } else {
        q_data.iter().map(|&q| q as f64).sum::<f64>() / q_data.len() as f64
    };
    let g_up = -(scale as f64) / q_data.len().max(1) as f64;
    dq_data.iter_mut().take(q_data.len()).for_each(|d| *d = g_up as f32);
    (down / rows.max(1) as f64 - up) as f32
}

/// The Lagrange step on `log α′` (JCQL/CORL): `α′ = clamp(exp(log α′), 0, 1e6)`, loss
/// `−(L_C,1 + L_C,2)/2 = −α′ · α_cql · mean_k(diff_k − τ)`, one Adam step with
/// `∂/∂log α′ = −exp(log α′) · α_cql · mean_k(diff_k − τ)` (0 where the clamp is active).
/// Returns the loss.
pub fn alpha_prime_step(
    log_alpha_prime: &mut f32,
    opt: &mut Adam,
    diffs: [f32; 2],
    weight: f32,
    target_gap: f32,
) -> f32 {
    let e = log_alpha_prime.exp();
    let alpha_prime = e.clamp(0.0, ALPHA_PRIME_MAX);
    let gap = ((diffs[0] - target_gap) + (diffs[1] - target_gap)) / 2.0;
    let loss = -alpha_prime * weight * gap;
    let g = if e <= ALPHA_PRIME_MAX { -e * weight * gap } else { 0.0 };
    let mut la = [*log_alpha_prime];
    opt.step(&mut la, &[g]);
    *log_alpha_prime = la[0];
    loss
}

/// `α′ = clamp(exp(log α′), 0, 1e6)`.
pub(super) fn alpha_prime(log_alpha_prime: f32) -> f32 {
    log_alpha_prime.exp().clamp(0.0, ALPHA_PRIME_MAX)
}

/// What the conservative critic step measured, for [`super::SacMetrics`].
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct ConservativeMetrics {
    /// `(diff_1 + diff_2)/2`.
    pub cql_diff: f32,
    /// `α′` after its step (0 without the Lagrange form).
    pub alpha_prime: f32,
}

/// One proposal's `m·N` samples: the actor's head repeated `N` times per row, its noise, and
/// the sampled actions and log-densities.
struct Proposal {
    mean: Vec<f32>,
    log_std: Vec<f32>,
    mean_rep: Vec<f32>,
    log_std_rep: Vec<f32>,
    eps: Vec<f32>,
    act: Vec<f32>,
    logp: Vec<f32>,
    head_cache: GaussianCache,
}

impl Proposal {
    fn new(b: usize, n: usize, a: usize) -> Self {
        Proposal {
            mean: vec![0.0; b * a],
            log_std: vec![0.0; b * a],
            mean_rep: vec![0.0; b * n * a],
            log_std_rep: vec![0.0; b * n * a],
            eps: vec![0.0; b * n * a],
            act: vec![0.0; b * n * a],
            logp: vec![0.0; b * n],
            head_cache: GaussianCache::new(b * n, a),
        }
    }

    /// `N` samples `a ~ π(·|s)` for each of the `m` rows of `obs` (detached).
    #[allow(clippy::too_many_arguments)]
    fn sample(
        &mut self,
        net: &Mlp,
        params: &[f32],
        cache: &mut MlpCache,
        head: &TanhGaussian,
        obs: &[f32],
        (m, n, a): (usize, usize, usize),
        rng: &mut Rng,
    ) {
        let out = net.forward(params, obs, m, cache);
        split_halves(out, a, m, &mut self.mean, &mut self.log_std);
        for i in 0..m {
            for j in 0..n {
                let (src, dst) = (i * a..(i + 1) * a, (i * n + j) * a..(i * n + j + 1) * a);
                self.mean_rep[dst.clone()].copy_from_slice(&self.mean[src.clone()]);
                self.log_std_rep[dst].copy_from_slice(&self.log_std[src]);
            }
        }
        let k = m * n * a;
        rng.fill_normal(&mut self.eps[..k]);
        head.sample(
            &self.mean_rep[..k],
            &self.log_std_rep[..k],
            &self.eps[..k],
            m * n,
            &mut self.act[..k],
            &mut self.logp[..m * n],
            &mut self.head_cache,
        );
    }
}

/// One critic's candidate pass: its cache and gradients.
struct CandidateCritic {
    cache: MlpCache,
    dq_cand: Vec<f32>,
    dq_data: Vec<f32>,
}

/// The conservative term's state: `log α′` with its Adam, and scratch for `batch_size · 3N`
/// candidate rows, allocated once in [`Sac::new`].
pub(super) struct Conservative {
    pub(super) log_alpha_prime: f32,
    pub(super) alpha_prime_opt: Adam,
    uniform: Vec<f32>,
    here: Proposal,
    next: Proposal,
    sa: Vec<f32>,
    log_w: Vec<f32>,
    critics: [CandidateCritic; 2],
}

impl Conservative {
    /// Scratch for batches of `b` rows of `s`-dimensional states and `a`-dimensional actions.
    pub(super) fn new(
        cfg: &ConservativeConfig,
        critic_net: &Mlp,
        b: usize,
        s: usize,
        a: usize,
    ) -> Self {
        let n = cfg.samples;
        let rows = b * 3 * n;
        let lag = cfg.lagrange.clone().unwrap_or_default();
        let critic = || CandidateCritic {
            cache: critic_net.cache(rows),
            dq_cand: vec![0.0; rows],
            dq_data: vec![0.0; b],
        };
        Conservative {
            log_alpha_prime: lag.log_alpha_prime_init,
            alpha_prime_opt: Adam::new(AdamConfig::torch_adam(lag.lr), 1),
            uniform: vec![0.0; b * n * a],
            here: Proposal::new(b, n, a),
            next: Proposal::new(b, n, a),
            sa: vec![0.0; rows * (s + a)],
            log_w: vec![0.0; rows],
            critics: [critic(), critic()],
        }
    }

    /// Draws the `3N` candidates of the push-down rows `rows` of `batch` (the order of the
    /// module docs) and lays out `(s, candidate)` in `self.sa` and the proposal log-densities in
    /// `self.log_w`.
    fn draw_candidates(
        &mut self,
        sac: &mut SacParts<'_>,
        batch: &Batch,
        rows: (usize, usize),
        rng: &mut Rng,
    ) {
        let (s, a, n) = (sac.s, sac.a, sac.n);
        let (lo, m) = (rows.0, rows.1 - rows.0);
        for u in &mut self.uniform[..m * n * a] {
            *u = rng.uniform_range(-1.0, 1.0);
        }
        let (obs, next) = (&batch.obs[lo * s..rows.1 * s], &batch.next_obs[lo * s..rows.1 * s]);
        let dims = (m, n, a);
        self.here.sample(sac.actor_net, sac.actor, sac.actor_cache, sac.head, obs, dims, rng);
        self.next.sample(sac.actor_net, sac.actor, sac.actor_cache, sac.head, next, dims, rng);
        let log_uniform = -(a as f32) * std::f32::consts::LN_2;
        let w = s + a;
        for i in 0..m {
            for c in 0..3 * n {
                let (src, j) = match c / n {
                    0 => (&self.uniform, c),
                    1 => (&self.here.act, c - n),
                    _ => (&self.next.act, c - 2 * n),
                };
                let r = i * 3 * n + c;
                self.sa[r * w..r * w + s].copy_from_slice(&obs[i * s..(i + 1) * s]);
                let k = (i * n + j) * a;
                self.sa[r * w + s..(r + 1) * w].copy_from_slice(&src[k..k + a]);
                self.log_w[r] = match c / n {
                    0 => log_uniform,
                    1 => self.here.logp[i * n + j],
                    _ => self.next.logp[i * n + j],
                };
            }
        }
    }
}

/// The pieces of [`Sac`] the candidate draw reads, borrowed apart from its [`Conservative`].
struct SacParts<'a> {
    actor_net: &'a Mlp,
    actor: &'a [f32],
    actor_cache: &'a mut MlpCache,
    head: &'a TanhGaussian,
    s: usize,
    a: usize,
    n: usize,
}

/// Which rows the push-down term runs over (`(lo, hi)`) and how many leading rows the push-up
/// term does, for a batch of `b` rows whose first `n_real` are real.
pub(super) fn conservative_rows(
    states: ConservativeStates,
    b: usize,
    n_real: usize,
) -> ((usize, usize), usize) {
    let down = match states {
        ConservativeStates::Model if n_real < b => (n_real, b),
        _ => (0, b),
    };
    let up = if n_real > 0 { n_real } else { b };
    (down, up)
}

impl Sac {
    /// Draws the candidates of the push-down rows `down` of `batch` into the conservative
    /// scratch (the module docs' order), with the actor's current parameters.
    fn draw_conservative_candidates(&mut self, batch: &Batch, down: (usize, usize), rng: &mut Rng) {
        let cons = self.conservative.as_mut().expect("conservative scratch built in Sac::new");
        let n = self.cfg.conservative.as_ref().map_or(0, |c| c.samples);
        let mut parts = SacParts {
            actor_net: &self.actor_net,
            actor: &self.actor.data,
            actor_cache: &mut self.actor_cache,
            head: &self.head,
            s: self.cfg.obs_dim,
            a: self.cfg.act_dim,
            n,
        };
        cons.draw_candidates(&mut parts, batch, down, rng);
    }

    /// Step 2 with the conservative term: draws the candidates, then each critic (in parallel)
    /// minimises `L_TD,k + L_C,k` in one Adam step; then, in the Lagrange form, the `log α′`
    /// step. Returns each critic's `(TD loss, mean Q)` and the term's metrics.
    pub(super) fn conservative_critic_step(
        &mut self,
        batch: &Batch,
        n_real: usize,
        rng: &mut Rng,
    ) -> (TwinStats, ConservativeMetrics) {
        let cc = self.cfg.conservative.clone().expect("conservative_critic_step without config");
        let (s, a, b) = (self.cfg.obs_dim, self.cfg.act_dim, batch.len);
        let (down, up) = conservative_rows(cc.states, b, n_real);
        self.draw_conservative_candidates(batch, down, rng);
        let mut cons = self.conservative.take().expect("conservative scratch built in Sac::new");
        let multiplier = cc.lagrange.as_ref().map_or(1.0, |_| alpha_prime(cons.log_alpha_prime));
        let scale = multiplier * cc.weight;
        let sc = &mut self.scratch;
        concat_rows(&batch.obs, s, &batch.act, a, b, &mut sc.sa);
        let rows = (down.1 - down.0) * 3 * cc.samples;
        let cand = Candidates {
            sa: &cons.sa[..rows * (s + a)],
            log_w: &cons.log_w[..rows],
            per_state: 3 * cc.samples,
            up,
            temperature: cc.temperature,
            scale,
        };
        let (net, sa, y) = (&self.critic_net, &sc.sa[..b * (s + a)], &sc.y[..b]);
        let [c1, c2] = &mut self.critics;
        let [k1, k2] = &mut cons.critics;
        let [d1, d2] = &mut sc.dq;
        let ((l1, m1, diff1), (l2, m2, diff2)) = parallel::join(
            || regress_conservative(c1, k1, net, sa, y, &mut d1[..b], &cand),
            || regress_conservative(c2, k2, net, sa, y, &mut d2[..b], &cand),
        );
        let mut metrics = ConservativeMetrics { cql_diff: (diff1 + diff2) / 2.0, alpha_prime: 0.0 };
        if let Some(lag) = &cc.lagrange {
            let opt = &mut cons.alpha_prime_opt;
            let diffs = [diff1, diff2];
            alpha_prime_step(&mut cons.log_alpha_prime, opt, diffs, cc.weight, lag.target_gap);
            metrics.alpha_prime = alpha_prime(cons.log_alpha_prime);
        }
        self.conservative = Some(cons);
        (((l1, m1), (l2, m2)), metrics)
    }
}

/// The candidate rows every critic evaluates, and how the term weighs them.
struct Candidates<'a> {
    sa: &'a [f32],
    log_w: &'a [f32],
    per_state: usize,
    up: usize,
    temperature: f32,
    scale: f32,
}

/// One critic's step on `L_TD + L_C` ([`conservative_gradient`], then one Adam step). Returns
/// `(TD loss, mean Q on the batch, diff)`.
fn regress_conservative(
    c: &mut Critic,
    k: &mut CandidateCritic,
    net: &Mlp,
    sa: &[f32],
    y: &[f32],
    dq: &mut [f32],
    cand: &Candidates<'_>,
) -> (f32, f32, f32) {
    let out = conservative_gradient(c, k, net, sa, y, dq, cand);
    let ParamArena { data, grad, .. } = &mut c.arena;
    c.opt.step(data, grad);
    out
}

/// The gradient of one critic's `L_TD + L_C` into its arena: the data pass (TD regression on
/// `y`, push-up on the first `cand.up` rows) and the candidate pass accumulate into one
/// gradient. Returns `(TD loss, mean Q on the batch, diff)`.
fn conservative_gradient(
    c: &mut Critic,
    k: &mut CandidateCritic,
    net: &Mlp,
    sa: &[f32],
    y: &[f32],
    dq: &mut [f32],
    cand: &Candidates<'_>,
) -> (f32, f32, f32) {
    let b = y.len();
    let rows = cand.log_w.len();
    c.arena.zero_grad();
    let q = net.forward(&c.arena.data, sa, b, &mut c.cache);
    let q_mean = q.iter().sum::<f32>() / b as f32;
    let td = loss::mse(q, y, None, dq);
    let q_cand = net.forward(&c.arena.data, cand.sa, rows, &mut k.cache);
    let diff = conservative_term(
        q_cand,
        cand.log_w,
        cand.per_state,
        &q[..cand.up],
        cand.temperature,
        cand.scale,
        &mut k.dq_cand[..rows],
        &mut k.dq_data[..cand.up],
    );
    for (d, g) in dq.iter_mut().zip(&k.dq_data[..cand.up]) {
        *d += g;
    }
    let (p, g) = c.arena.split();
    net.backward(p, g, sa, dq, &mut c.cache, None);
    net.backward(p, g, cand.sa, &k.dq_cand[..rows], &mut k.cache, None);
    (td, q_mean, diff)
}

#[cfg(test)]
mod tests;
