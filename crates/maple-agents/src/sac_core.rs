//! The SAC math both agents share — [`crate::sac::Sac`] (MOPO, offline and online SAC) and
//! [`crate::context_sac::ContextSac`] (MAPLE) — as small functions over per-entry slices:
//!
//! | piece | what |
//! |---|---|
//! | [`twin_min`] | `min(Q1, Q2)`, the clipped double-Q value of the target and of the actor loss |
//! | [`bellman_targets`] | `y = r + γ(1 − d)(min_j Q̄_j(s′, a′) − α log π(a′\|s′))`, optionally clipped to bounds |
//! | [`actor_min_q_gradients`] | the actor objective `α log π(ã\|s) − min_j Q_j(s, ã)` per entry, its `∂/∂Q_j` routed to the smaller critic, and `∂/∂log π` |
//! | [`temperature_step`] | `L_α = −log α (mean log π + H̄)` and one Adam step on `log α` |
//! | [`polyak_targets`] | `Q̄ ← τ Q + (1 − τ) Q̄` |
//! | [`UpdateOrder`] | whether the actor or the temperature is updated first after the critics |
//!
//! Reductions (means over the batch) stay with the agents: [`crate::sac::Sac`] sums in `f32`,
//! [`crate::context_sac::ContextSac`] in `f64` over the valid entries of its windows; the
//! functions here take per-entry values and the batch means, so each agent's arithmetic is
//! exactly what it was before they were shared.

use maple_nn::{Adam, polyak};

/// Which of the actor and the temperature an update trains first, after the critics (both
/// read the same fresh sample `ã ~ π(·|s)`; the actor uses α as it is at its turn).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UpdateOrder {
    /// Critic → actor (with the α of the target) → α: CleanRL / Stable-Baselines3, and
    /// [`crate::sac::Sac`]'s default.
    #[default]
    CriticActorAlpha,
    /// Critic → α → actor (with the new α): polixir's MAPLE, and
    /// [`crate::context_sac::ContextSac`]'s default.
    CriticAlphaActor,
}

impl UpdateOrder {
    /// [`crate::sac::SacConfig::update_order`]'s default (also for configs written before the
    /// field existed).
    pub fn sac_default() -> Self {
        UpdateOrder::CriticActorAlpha
    }

    /// [`crate::context_sac::ContextSacConfig::update_order`]'s default (also for configs
    /// written before the field existed).
    pub fn context_sac_default() -> Self {
        UpdateOrder::CriticAlphaActor
    }
}

/// The clipped double-Q value `min(Q1, Q2)` of one entry.
#[inline]
pub fn twin_min(q1: f32, q2: f32) -> f32 {
    q1.min(q2)
}

/// How many Bellman targets [`bellman_targets`] clipped at each bound.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TargetClips {
    /// Targets raised to the lower bound.
    pub low: usize,
    /// Targets lowered to the upper bound.
    pub high: usize,
}

/// The soft Bellman targets `y_i = r_i + γ(1 − d_i)(min(Q̄1_i, Q̄2_i) − α log π(a′_i|s′_i))` of
/// the entries, each clipped to `bounds = (lo, hi)` when given (MAPLE's data-derived bounds,
/// [`crate::context_sac::q_target_bounds`]), into `y`. `q1`/`q2` are the target critics at
/// `(s′, a′)`, `logp_next` the log-density of the fresh `a′ ~ π(·|s′)`, `done` 1 where the
/// transition ended in a terminal state. Every slice has `y.len()` entries.
#[allow(clippy::too_many_arguments)]
pub fn bellman_targets(
    rew: &[f32],
    done: &[f32],
    q1: &[f32],
    q2: &[f32],
    logp_next: &[f32],
    alpha: f32,
    gamma: f32,
    bounds: Option<(f32, f32)>,
    y: &mut [f32],
) -> TargetClips {
    let mut clips = TargetClips::default();
    for i in 0..y.len() {
        let v = twin_min(q1[i], q2[i]) - alpha * logp_next[i];
        let mut t = rew[i] + gamma * (1.0 - done[i]) * v;
        if let Some((lo, hi)) = bounds {
            clips.low += usize::from(t < lo);
            clips.high += usize::from(t > hi);
            t = t.clamp(lo, hi);
        }
        y[i] = t;
    }
    clips
}

/// The actor objective `α log π(ã_i|s_i) − min(Q1_i, Q2_i)` of each entry, reported through
/// `term` (the caller reduces it), and its gradients for an objective that weighs every entry
/// by `weight` (`1/N` for a mean): `∂/∂Q_j` is `−weight` for the smaller critic (ties: Q1) and
/// 0 for the other, into `dq1`/`dq2`; `∂/∂log π = α · weight` into `dlogp`. Every slice has
/// `q1.len()` entries.
#[allow(clippy::too_many_arguments)]
pub fn actor_min_q_gradients(
    alpha: f32,
    logp: &[f32],
    q1: &[f32],
    q2: &[f32],
    weight: f32,
    dq1: &mut [f32],
    dq2: &mut [f32],
    dlogp: &mut [f32],
    mut term: impl FnMut(f32),
) {
    for i in 0..q1.len() {
        term(alpha * logp[i] - twin_min(q1[i], q2[i]));
        let first = q1[i] <= q2[i];
        dq1[i] = if first { -weight } else { 0.0 };
        dq2[i] = if first { 0.0 } else { -weight };
        dlogp[i] = alpha * weight;
    }
}

/// A float a batch statistic is reduced in: `f32` ([`crate::sac::Sac`]) or `f64`
/// ([`crate::context_sac::ContextSac`]). [`temperature_step`] computes in it.
pub trait Real:
    Copy + std::ops::Add<Output = Self> + std::ops::Mul<Output = Self> + std::ops::Neg<Output = Self>
{
    /// `x` widened (exactly) to this type.
    fn of(x: f32) -> Self;
    /// The nearest `f32`.
    fn to_f32(self) -> f32;
}

impl Real for f32 {
    fn of(x: f32) -> Self {
        x
    }
    fn to_f32(self) -> f32 {
        self
    }
}

impl Real for f64 {
    fn of(x: f32) -> Self {
        x as f64
    }
    fn to_f32(self) -> f32 {
        self as f32
    }
}

/// The temperature loss `L_α = −log α · (mean log π + H̄)` (log π detached; `mean_logp` is the
/// batch mean of the fresh actions' log-densities, `target_entropy` H̄), computed in `T`, and,
/// when `auto_alpha`, one Adam step on `log α` with `∂L_α/∂log α = −(mean log π + H̄)`.
/// Returns the loss.
pub fn temperature_step<T: Real>(
    log_alpha: &mut f32,
    opt: &mut Adam,
    mean_logp: T,
    target_entropy: f32,
    auto_alpha: bool,
) -> f32 {
    let h_bar = T::of(target_entropy);
    let loss = (-T::of(*log_alpha) * (mean_logp + h_bar)).to_f32();
    if auto_alpha {
        let g = [(-(mean_logp + h_bar)).to_f32()];
        let mut la = [*log_alpha];
        opt.step(&mut la, &g);
        *log_alpha = la[0];
    }
    loss
}

/// Polyak averaging of target-critic parameters, `Q̄ ← Q̄ + τ (Q − Q̄)`, element by element.
pub fn polyak_targets(target: &mut [f32], online: &[f32], tau: f32) {
    polyak(target, online, tau);
}

/// The settings checks plain and context SAC share: the Polyak rate `τ` in `(0, 1]`, the actor,
/// critic and temperature learning rates and the initial temperature `[actor_lr, critic_lr,
/// alpha_lr, init_alpha]` positive and finite. `Err((field, why))` names the first that fails.
pub fn check_rates(tau: f32, rates: [f32; 4]) -> Result<(), (&'static str, String)> {
    if !(tau > 0.0 && tau <= 1.0) {
        return Err(("tau", format!("{tau} is outside (0, 1]")));
    }
    let names = ["actor_lr", "critic_lr", "alpha_lr", "init_alpha"];
    for (f, v) in names.into_iter().zip(rates) {
        if !(v.is_finite() && v > 0.0) {
            return Err((f, format!("{v} must be positive and finite")));
        }
    }
    Ok(())
}

/// The actor's learning rate at update `t` (counted from 0): `base·(1 + cos(π·min(t, T)/T))/2`
/// for `decay_updates = Some(T)`, in `f64` (IQLo `cosine_decay_schedule(−lr, max_steps)`; CORL
/// `CosineAnnealingLR(T_max = max_steps)`; COMBO's and MOBILE's actor, per update), `base` for `None`. `T` must be positive
/// (each config's `validate`).
pub fn cosine_lr(base: f32, t: u64, decay_updates: Option<u64>) -> f32 {
    match decay_updates {
        None => base,
        Some(big_t) => {
            let frac = t.min(big_t) as f64 / big_t.max(1) as f64;
            (base as f64 * 0.5 * (1.0 + (std::f64::consts::PI * frac).cos())) as f32
        }
    }
}

#[cfg(test)]
mod tests;
