//! The TD3+BC formulas as functions over per-entry slices (baselines.md §2, TD3BC `train`):
//! target policy smoothing, the clipped double-Q Bellman target, and the actor objective with
//! its normalised Q weight λ and behaviour-cloning term.

use crate::sac_core::twin_min;

/// Target policy smoothing: `ã′ = clip(π̄(s̄′) + clip(σ ε, −c, c), −1, 1)` per entry, for the
/// target actor's actions `pi_next`, standard normal draws `eps`, `sigma` = σ
/// ([`super::Td3BcConfig::policy_noise`]) and `clip` = c ([`super::Td3BcConfig::noise_clip`]),
/// into `out`. Every slice has `out.len()` entries.
pub fn smoothed_target_actions(
    pi_next: &[f32],
    eps: &[f32],
    sigma: f32,
    clip: f32,
    out: &mut [f32],
) {
    for ((o, &p), &e) in out.iter_mut().zip(pi_next).zip(eps) {
        let noise = (sigma * e).clamp(-clip, clip);
        *o = (p + noise).clamp(-1.0, 1.0);
    }
}

/// The Bellman targets `y_i = r_i + γ(1 − d_i) min(Q̄1_i, Q̄2_i)` (no entropy term; `q1`, `q2`
/// are the target critics at `(s̄′, ã′)`) into `y`. Every slice has `y.len()` entries.
pub fn bellman_targets(
    rew: &[f32],
    done: &[f32],
    q1: &[f32],
    q2: &[f32],
    gamma: f32,
    y: &mut [f32],
) {
    for i in 0..y.len() {
        y[i] = rew[i] + gamma * (1.0 - done[i]) * twin_min(q1[i], q2[i]);
    }
}

/// What [`actor_objective`] computed on one batch.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActorObjective {
    /// `λ = α / mean_B |Q_1(s̄, π(s̄))|` (treated as a constant in the gradient).
    pub lambda: f32,
    /// `mean_B Q_1(s̄, π(s̄))`.
    pub q_mean: f32,
    /// The behaviour-cloning term `mean_{B,A} (π(s̄) − a)²`.
    pub bc: f32,
    /// `L_π = −λ · q_mean + bc`.
    pub loss: f32,
}

/// The TD3+BC actor objective `L_π = −λ·mean_B Q + mean_{B,A}(π − a)²`, `λ = α / mean_B|Q|`
/// detached, for `q[B]` = `Q_1(s̄, π(s̄))`, the policy's actions `pi[B, A]` and the data's
/// actions `act[B, A]`; reductions in `f64`. Writes `∂L_π/∂Q = −λ/B` into `dq[B]` and the
/// behaviour-cloning part of `∂L_π/∂π`, `2(π − a)/(B·A)`, into `dpi[B, A]` (the caller adds
/// the Q part, `∂L_π/∂Q · ∂Q/∂π`, from the critic's input gradient).
pub fn actor_objective(
    alpha: f32,
    q: &[f32],
    pi: &[f32],
    act: &[f32],
    dq: &mut [f32],
    dpi: &mut [f32],
) -> ActorObjective {
    let b = q.len() as f64;
    let q_sum: f64 = q.iter().map(|&v| v as f64).sum();
    let abs_sum: f64 = q.iter().map(|&v| (v as f64).abs()).sum();
    let lambda = (alpha as f64 / (abs_sum / b)) as f32;
    let dq_i = (-(lambda as f64) / b) as f32;
    dq.iter_mut().for_each(|d| *d = dq_i);
    let ba = pi.len() as f64;
    let mut sq = 0.0f64;
    for ((d, &p), &a) in dpi.iter_mut().zip(pi).zip(act) {
        let diff = p as f64 - a as f64;
        sq += diff * diff;
        *d = (2.0 * diff / ba) as f32;
    }
    let (q_mean, bc) = ((q_sum / b) as f32, (sq / ba) as f32);
    ActorObjective { lambda, q_mean, bc, loss: -lambda * q_mean + bc }
}
