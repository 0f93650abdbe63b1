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

#[cfg(test)]
mod tests {
    use super::*;
    use maple_nn::AdamConfig;

    #[test]
    fn targets_clip_and_count() {
        let (r, d) = ([1.0, 0.0, 2.0], [0.0, 1.0, 0.0]);
        let (q1, q2, lp) = ([10.0, 5.0, -50.0], [12.0, 4.0, -60.0], [0.0, 0.0, 1.0]);
        let mut y = [0.0; 3];
        let c = bellman_targets(&r, &d, &q1, &q2, &lp, 0.5, 0.5, None, &mut y);
        assert_eq!(y, [6.0, 0.0, 2.0 + 0.5 * (-60.0 - 0.5)]);
        assert_eq!(c, TargetClips::default());
        let c = bellman_targets(&r, &d, &q1, &q2, &lp, 0.5, 0.5, Some((-10.0, 5.0)), &mut y);
        assert_eq!(y, [5.0, 0.0, -10.0]);
        assert_eq!(c, TargetClips { low: 1, high: 1 });
    }

    #[test]
    fn actor_gradient_goes_to_the_smaller_critic_ties_to_the_first() {
        let (q1, q2) = ([1.0, 3.0, 2.0], [2.0, 1.0, 2.0]);
        let (mut d1, mut d2, mut dl) = ([9.0; 3], [9.0; 3], [9.0; 3]);
        let mut terms = Vec::new();
        actor_min_q_gradients(0.5, &[2.0; 3], &q1, &q2, 0.25, &mut d1, &mut d2, &mut dl, |t| {
            terms.push(t)
        });
        assert_eq!(terms, [0.0, 0.0, -1.0]);
        assert_eq!(d1, [-0.25, 0.0, -0.25]);
        assert_eq!(d2, [0.0, -0.25, 0.0]);
        assert_eq!(dl, [0.125; 3]);
    }

    #[test]
    fn temperature_moves_towards_the_target_entropy() {
        // Entropy −mean log π = 1 above H̄ = −1: the loss gradient −(mean log π + H̄) = 2 > 0,
        // so log α falls.
        let mut la = 0.0f32;
        let mut opt = Adam::new(AdamConfig::torch_adam(0.1), 1);
        let l = temperature_step(&mut la, &mut opt, -1.0f64, -1.0, true);
        assert_eq!(l, 0.0);
        assert!(la < 0.0);
        let before = la;
        temperature_step(&mut la, &mut opt, -1.0f32, -1.0, false);
        assert_eq!(la, before);
    }

    #[test]
    fn update_orders_deserialize_by_name() {
        let o: UpdateOrder = serde_json::from_str("\"critic_alpha_actor\"").unwrap();
        assert_eq!(o, UpdateOrder::CriticAlphaActor);
        assert_eq!(
            serde_json::to_string(&UpdateOrder::CriticActorAlpha).unwrap(),
            "\"critic_actor_alpha\""
        );
    }
}
