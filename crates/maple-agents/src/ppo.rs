//! PPO (Schulman et al., 2017) for categorical policies, in the order of CleanRL's
//! `ppo.py`: GAE advantages ([`gae`]), then `epochs` passes of shuffled minibatches of whole
//! episodes, each minimising
//!
//! ```text
//! L = L_clip(θ) + c_v · L_V(θ) − c_e · H[π_θ]
//! L_clip = mean_t max(−Â_t r_t, −Â_t clip(r_t, 1 − ε, 1 + ε)),  r_t = π_θ(a_t|·) / π_old(a_t|·)
//! L_V    = ½ mean_t max((V_t − R_t)², (V_old,t + clip(V_t − V_old,t, −ε_V, ε_V) − R_t)²)
//! ```
//!
//! with one Adam over all parameters and global gradient-norm clipping. Minibatches are made of
//! whole episodes so a recurrent policy is trained with full BPTT from a zero state, exactly as
//! it acted.

use crate::{ActorCritic, AgentError, SeqWorkspace};
use maple_core::Rng;
use maple_nn::{Adam, AdamConfig, clip_grad_norm};

/// PPO hyper-parameters. Defaults are the ones the Treasure-Explorer experiment uses
/// (`maple treasure`); each is the usual PPO value unless its line says otherwise.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PpoConfig {
    /// Adam settings; default `torch.optim.Adam(lr = 1e-3)` (β = 0.9, 0.999; ε = 1e−8), a larger
    /// rate than PPO's usual 3e−4 because the networks and the task are tiny.
    pub adam: AdamConfig,
    /// Discount γ. Default 1.0: the task's objective is the undiscounted 5-step return.
    pub gamma: f32,
    /// GAE λ. Default 0.95.
    pub gae_lambda: f32,
    /// Surrogate clip ε. Default 0.2.
    pub clip_eps: f32,
    /// Value clip ε_V around the old value (same units as returns); `None` = unclipped value
    /// loss. Default `Some(1.0)`.
    pub value_clip: Option<f32>,
    /// Value-loss coefficient c_v. Default 0.5.
    pub vf_coef: f32,
    /// Entropy-bonus coefficient c_e. Default 0.01.
    pub ent_coef: f32,
    /// Passes over each batch. Default 4.
    pub epochs: usize,
    /// Minibatches per pass (the batch's episodes are split evenly). Default 4.
    pub minibatches: usize,
    /// Global gradient-norm clip. Default 0.5.
    pub max_grad_norm: f32,
    /// Normalise advantages to zero mean, unit variance within each minibatch. Default true.
    pub normalize_advantages: bool,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            adam: AdamConfig::torch_adam(1e-3),
            gamma: 1.0,
            gae_lambda: 0.95,
            clip_eps: 0.2,
            value_clip: Some(1.0),
            vf_coef: 0.5,
            ent_coef: 0.01,
            epochs: 4,
            minibatches: 4,
            max_grad_norm: 0.5,
            normalize_advantages: true,
        }
    }
}

impl PpoConfig {
    /// Errors on any value that cannot work, naming the field.
    pub fn validate(&self) -> Result<(), AgentError> {
        let err = |field, value: String, why| Err(AgentError::Config { field, value, why });
        if !positive(self.adam.lr) {
            return err("ppo.adam.lr", self.adam.lr.to_string(), "must be > 0");
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return err("ppo.gamma", self.gamma.to_string(), "must be in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.gae_lambda) {
            return err("ppo.gae_lambda", self.gae_lambda.to_string(), "must be in [0, 1]");
        }
        if !positive(self.clip_eps) {
            return err("ppo.clip_eps", self.clip_eps.to_string(), "must be > 0");
        }
        if let Some(c) = self.value_clip
            && !positive(c)
        {
            return err("ppo.value_clip", c.to_string(), "must be > 0 (or absent)");
        }
        if self.epochs == 0 {
            return err("ppo.epochs", "0".into(), "must be at least 1");
        }
        if self.minibatches == 0 {
            return err("ppo.minibatches", "0".into(), "must be at least 1");
        }
        if !positive(self.max_grad_norm) {
            return err("ppo.max_grad_norm", self.max_grad_norm.to_string(), "must be > 0");
        }
        if self.vf_coef < 0.0 || self.ent_coef < 0.0 {
            return err(
                "ppo.vf_coef/ent_coef",
                format!("{}/{}", self.vf_coef, self.ent_coef),
                "must be ≥ 0",
            );
        }
        Ok(())
    }
}

/// `x > 0` and not NaN.
fn positive(x: f32) -> bool {
    x.partial_cmp(&0.0) == Some(std::cmp::Ordering::Greater)
}

/// Generalised advantage estimation (Schulman et al., 2016) over a sequence of steps, possibly
/// spanning several episodes:
///
/// ```text
/// δ_t = r_t + γ (1 − term_t) V'_t − V_t
/// Â_t = δ_t + γ λ (1 − term_t)(1 − trunc_t) Â_{t+1},   Â_T = 0
/// ```
///
/// where `next_values[t]` = V'_t is the critic's value of the observation after step `t`
/// (ignored where `terminated[t]`), and `truncated[t]` cuts the recursion without dropping the
/// bootstrap (a time limit). Returns `(advantages, returns = Â + V)`.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    next_values: &[f32],
    terminated: &[bool],
    truncated: &[bool],
    gamma: f32,
    lambda: f32,
) -> Result<(Vec<f32>, Vec<f32>), AgentError> {
    let n = rewards.len();
    for (what, len) in [
        ("gae values", values.len()),
        ("gae next_values", next_values.len()),
        ("gae terminated", terminated.len()),
        ("gae truncated", truncated.len()),
    ] {
        if len != n {
            return Err(AgentError::Shape { what, expected: n, actual: len });
        }
    }
    let mut adv = vec![0.0f32; n];
    let mut next_adv = 0.0f32;
    for t in (0..n).rev() {
        let live = if terminated[t] { 0.0 } else { 1.0 };
        let cont = if terminated[t] || truncated[t] { 0.0 } else { 1.0 };
        let delta = rewards[t] + gamma * live * next_values[t] - values[t];
        next_adv = delta + gamma * lambda * cont * next_adv;
        adv[t] = next_adv;
    }
    let ret = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    Ok((adv, ret))
}

/// What one minibatch's clipped surrogate gives.
#[derive(Clone, Debug, PartialEq)]
pub struct Surrogate {
    /// `mean max(−Â r, −Â clip(r, 1−ε, 1+ε))`.
    pub loss: f32,
    /// ∂loss/∂log π_new per sample: `−Â r / n` where the unclipped term is the active one
    /// (inside the trust region, or outside on the side that makes things worse), else 0.
    pub dlogp: Vec<f32>,
    /// Fraction of samples whose gradient was clipped to zero.
    pub clip_frac: f32,
    /// The `(r − 1) − log r` estimator of KL(π_old ‖ π_new), averaged.
    pub approx_kl: f32,
}

/// PPO's clipped surrogate objective (as a loss to minimise) and its gradient with respect to
/// the new log-probabilities. `logp_new`, `logp_old`, `adv` are `[n]`.
pub fn clipped_surrogate(
    logp_new: &[f32],
    logp_old: &[f32],
    adv: &[f32],
    clip_eps: f32,
) -> Surrogate {
    let n = logp_new.len();
    let inv = 1.0 / n.max(1) as f32;
    let (mut loss, mut clipped, mut kl) = (0.0f64, 0usize, 0.0f64);
    let mut dlogp = vec![0.0; n];
    for i in 0..n {
        let log_ratio = logp_new[i] - logp_old[i];
        let r = log_ratio.exp();
        let rc = r.clamp(1.0 - clip_eps, 1.0 + clip_eps);
        let a = adv[i];
        let (l1, l2) = (-a * r, -a * rc);
        loss += l1.max(l2) as f64;
        // The clipped term's gradient is zero outside [1−ε, 1+ε]; the max selects it exactly
        // when r has left the region on the side the advantage pushes towards.
        let zero_grad = (a > 0.0 && r > 1.0 + clip_eps) || (a < 0.0 && r < 1.0 - clip_eps);
        if zero_grad {
            clipped += 1;
        } else {
            dlogp[i] = -a * r * inv;
        }
        kl += ((r - 1.0) - log_ratio) as f64;
    }
    Surrogate {
        loss: (loss * inv as f64) as f32,
        dlogp,
        clip_frac: clipped as f32 * inv,
        approx_kl: (kl * inv as f64) as f32,
    }
}

/// The (optionally clipped) value loss `½ mean max((V − R)², (V_old + clip(V − V_old) − R)²)`
/// and its gradient with respect to `v_new`. All slices `[n]`.
pub fn clipped_value_loss(
    v_new: &[f32],
    v_old: &[f32],
    returns: &[f32],
    clip: Option<f32>,
) -> (f32, Vec<f32>) {
    let n = v_new.len();
    let inv = 1.0 / n.max(1) as f32;
    let mut loss = 0.0f64;
    let mut dv = vec![0.0; n];
    for i in 0..n {
        let e1 = v_new[i] - returns[i];
        match clip {
            None => {
                loss += 0.5 * (e1 * e1) as f64;
                dv[i] = e1 * inv;
            }
            Some(c) => {
                let d = v_new[i] - v_old[i];
                let vc = v_old[i] + d.clamp(-c, c);
                let e2 = vc - returns[i];
                if e1 * e1 >= e2 * e2 {
                    loss += 0.5 * (e1 * e1) as f64;
                    dv[i] = e1 * inv;
                } else {
                    loss += 0.5 * (e2 * e2) as f64;
                    // The clipped branch depends on V only inside the clip range.
                    dv[i] = if d.abs() < c { e2 * inv } else { 0.0 };
                }
            }
        }
    }
    ((loss * inv as f64) as f32, dv)
}

/// A batch of whole episodes collected with the current policy, rows = episodes padded to
/// `steps`. Every buffer is `[batch, steps]` (or `[batch, steps, obs_dim]` for `obs`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeBatch {
    /// Episodes.
    pub batch: usize,
    /// Steps per row (the longest episode).
    pub steps: usize,
    /// Observations `[batch, steps, obs_dim]`.
    pub obs: Vec<f32>,
    /// Actions taken.
    pub actions: Vec<usize>,
    /// 1 for a real step, 0 for padding.
    pub mask: Vec<f32>,
    /// `log π_old(a_t | history)` at collection time.
    pub logp: Vec<f32>,
    /// `V_old` at collection time.
    pub values: Vec<f32>,
    /// GAE advantages (see [`gae`]).
    pub advantages: Vec<f32>,
    /// Value targets `Â + V_old`.
    pub returns: Vec<f32>,
}

/// Statistics of one [`update`], averaged over its minibatches.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct UpdateStats {
    /// Clipped surrogate loss.
    pub policy_loss: f32,
    /// Value loss.
    pub value_loss: f32,
    /// Mean policy entropy (nats).
    pub entropy: f32,
    /// Approximate KL(old ‖ new).
    pub approx_kl: f32,
    /// Fraction of clipped samples.
    pub clip_frac: f32,
    /// Gradient norm before clipping.
    pub grad_norm: f32,
}

/// PPO's optimisation phase: `cfg.epochs` passes, each over `cfg.minibatches` shuffled
/// minibatches of whole episodes (one `rng.shuffle` per pass), one Adam step each.
pub fn update(
    ac: &mut ActorCritic,
    opt: &mut Adam,
    data: &EpisodeBatch,
    cfg: &PpoConfig,
    rng: &mut Rng,
) -> Result<UpdateStats, AgentError> {
    check_shapes(ac, opt, data)?;
    let (b, t) = (data.batch, data.steps);
    let mb_eps = b.div_ceil(cfg.minibatches);
    let mut ws: SeqWorkspace = ac.seq_workspace(mb_eps, t);
    let mut order: Vec<usize> = (0..b).collect();
    let mut sums = UpdateStats::default();
    let mut count = 0usize;
    let mut mb = Minibatch::default();
    for _ in 0..cfg.epochs {
        rng.shuffle(&mut order);
        for chunk in order.chunks(mb_eps) {
            mb.gather(data, chunk, ac.cfg.obs_dim);
            if mb.valid.is_empty() {
                continue;
            }
            sums.add(&minibatch_step(ac, opt, data, cfg, &mb, &mut ws));
            count += 1;
        }
    }
    Ok(sums.averaged(count))
}

/// Every buffer of `data` and the optimiser's state against the agent's sizes.
fn check_shapes(ac: &ActorCritic, opt: &Adam, data: &EpisodeBatch) -> Result<(), AgentError> {
    let rows = data.batch * data.steps;
    for (what, expected, actual) in [
        ("batch.obs", rows * ac.cfg.obs_dim, data.obs.len()),
        ("batch.actions", rows, data.actions.len()),
        ("batch.mask", rows, data.mask.len()),
        ("batch.logp", rows, data.logp.len()),
        ("batch.values", rows, data.values.len()),
        ("batch.advantages", rows, data.advantages.len()),
        ("batch.returns", rows, data.returns.len()),
        ("adam state", ac.arena.len(), opt.m.len()),
    ] {
        if expected != actual {
            return Err(AgentError::Shape { what, expected, actual });
        }
    }
    Ok(())
}

/// One minibatch's episodes gathered from an [`EpisodeBatch`] (buffers reused between
/// minibatches).
#[derive(Default)]
struct Minibatch {
    /// Episodes in the minibatch.
    episodes: usize,
    /// `[nb, steps, obs_dim]` observations, `[nb, steps]` actions and mask.
    obs: Vec<f32>,
    act: Vec<usize>,
    mask: Vec<f32>,
    /// The valid rows, as indices into the gathered `[nb·steps]` layout and into the full
    /// batch.
    valid: Vec<(usize, usize)>,
}

impl Minibatch {
    /// Gathers the episodes `chunk` of `data` (observations `o` wide) and lists their valid
    /// rows.
    fn gather(&mut self, data: &EpisodeBatch, chunk: &[usize], o: usize) {
        let t = data.steps;
        self.episodes = chunk.len();
        self.obs.clear();
        self.act.clear();
        self.mask.clear();
        for &e in chunk {
            self.obs.extend_from_slice(&data.obs[e * t * o..(e + 1) * t * o]);
            self.act.extend_from_slice(&data.actions[e * t..(e + 1) * t]);
            self.mask.extend_from_slice(&data.mask[e * t..(e + 1) * t]);
        }
        self.valid.clear();
        self.valid.extend(
            chunk
                .iter()
                .enumerate()
                .flat_map(|(j, &e)| (0..t).map(move |s| (j * t + s, e * t + s)))
                .filter(|&(_, full)| data.mask[full] > 0.0),
        );
    }
}

/// The losses of one minibatch at its valid rows, and the value loss's gradient.
struct MinibatchLosses {
    /// The clipped surrogate and its gradient.
    sur: Surrogate,
    /// The value loss and `∂L_V/∂V` per valid row.
    value_loss: f32,
    dv: Vec<f32>,
    /// Mean policy entropy.
    entropy: f32,
}

/// The minibatch's losses from the forward pass in `ws`: the clipped surrogate on the
/// (optionally normalised) advantages, the clipped value loss and the mean entropy.
fn minibatch_losses(
    data: &EpisodeBatch,
    cfg: &PpoConfig,
    mb: &Minibatch,
    ws: &SeqWorkspace,
) -> MinibatchLosses {
    let valid = &mb.valid;
    let logp_new: Vec<f32> = valid.iter().map(|&(r, _)| ws.head.log_prob(r, mb.act[r])).collect();
    let logp_old: Vec<f32> = valid.iter().map(|&(_, f)| data.logp[f]).collect();
    let mut adv: Vec<f32> = valid.iter().map(|&(_, f)| data.advantages[f]).collect();
    if cfg.normalize_advantages && adv.len() > 1 {
        normalize_advantages(&mut adv);
    }
    let sur = clipped_surrogate(&logp_new, &logp_old, &adv, cfg.clip_eps);
    let v_new: Vec<f32> = valid.iter().map(|&(r, _)| ws.values()[r]).collect();
    let v_old: Vec<f32> = valid.iter().map(|&(_, f)| data.values[f]).collect();
    let ret: Vec<f32> = valid.iter().map(|&(_, f)| data.returns[f]).collect();
    let (value_loss, dv) = clipped_value_loss(&v_new, &v_old, &ret, cfg.value_clip);
    let n = valid.len() as f32;
    let entropy = valid.iter().map(|&(r, _)| ws.head.entropy(r)).sum::<f32>() / n;
    MinibatchLosses { sur, value_loss, dv, entropy }
}

/// `(Â − mean) / (std + 1e−8)` in place, with the unbiased std of `torch.Tensor.std`.
fn normalize_advantages(adv: &mut [f32]) {
    let n = adv.len() as f32;
    let mean = adv.iter().sum::<f32>() / n;
    let var = adv.iter().map(|a| (a - mean) * (a - mean)).sum::<f32>() / (n - 1.0);
    let sd = var.sqrt() + 1e-8;
    adv.iter_mut().for_each(|a| *a = (*a - mean) / sd);
}

/// One minibatch's Adam step: forward over its episodes, the losses, their gradients
/// scattered back to the `[nb·t]` rows (zero on padding), backward, global-norm clip, Adam.
/// Returns its statistics.
fn minibatch_step(
    ac: &mut ActorCritic,
    opt: &mut Adam,
    data: &EpisodeBatch,
    cfg: &PpoConfig,
    mb: &Minibatch,
    ws: &mut SeqWorkspace,
) -> UpdateStats {
    let (nb, t) = (mb.episodes, data.steps);
    ac.forward_seq(&mb.obs, Some(&mb.mask), nb, t, ws);
    let l = minibatch_losses(data, cfg, mb, ws);
    let n = mb.valid.len() as f32;
    let (mut dlogp, mut dent, mut dval) = (vec![0.0; nb * t], vec![0.0; nb * t], vec![0.0; nb * t]);
    for (k, &(r, _)) in mb.valid.iter().enumerate() {
        dlogp[r] = l.sur.dlogp[k];
        dent[r] = -cfg.ent_coef / n;
        dval[r] = cfg.vf_coef * l.dv[k];
    }
    ac.arena.zero_grad();
    ac.backward_seq(&mb.obs, &mb.act, &dlogp, &dent, &dval, ws);
    let grad_norm = clip_grad_norm(&mut ac.arena.grad, cfg.max_grad_norm);
    let maple_nn::ParamArena { data: params, grad, .. } = &mut ac.arena;
    opt.step(params, grad);
    UpdateStats {
        policy_loss: l.sur.loss,
        value_loss: l.value_loss,
        entropy: l.entropy,
        approx_kl: l.sur.approx_kl,
        clip_frac: l.sur.clip_frac,
        grad_norm,
    }
}

impl UpdateStats {
    /// Adds one minibatch's statistics, field by field.
    fn add(&mut self, o: &UpdateStats) {
        self.policy_loss += o.policy_loss;
        self.value_loss += o.value_loss;
        self.entropy += o.entropy;
        self.approx_kl += o.approx_kl;
        self.clip_frac += o.clip_frac;
        self.grad_norm += o.grad_norm;
    }

    /// The sums divided by `count` minibatches (at least 1).
    fn averaged(mut self, count: usize) -> UpdateStats {
        let c = count.max(1) as f32;
        for s in [
            &mut self.policy_loss,
            &mut self.value_loss,
            &mut self.entropy,
            &mut self.approx_kl,
            &mut self.clip_frac,
            &mut self.grad_norm,
        ] {
            *s /= c;
        }
        self
    }
}

#[cfg(test)]
mod tests;
