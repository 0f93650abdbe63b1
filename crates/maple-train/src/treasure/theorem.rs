//! Theorem 1 (Appendix A) evaluated on Treasure Explorer for one target dynamics ρ:
//!
//! ```text
//! J_ρ(π_a) − J_ρ(π_c) ≥ Δ_c − Δ_p − γ^{N_m+1} · J_ρΔ(π*)
//! ```
//!
//! computed from the deployed (greedy) trajectories of the learned adaptable policy π_a and
//! conservative policy π_c, with π* the oracle policy of ρ and γ = 1 (the task's returns are
//! undiscounted 5-step sums). Because the environment and both deployed policies are
//! deterministic, each has a single trajectory τ in ρ, so the expectations below are that
//! trajectory's sums and `N_m = max_τ N(τ) = N(τ)`:
//!
//! * `N(τ)`: the last step at which π_a's action differs from π*'s action in the state it is
//!   in (from step `N + 1` on, π_a has reduced to π*); `−1` if it never differs.
//! * `Δ_c = J_ρ(π*) − J_ρ(π_c)`.
//! * `Δ_p = J^par_ρ(ρ_0, π*, N_m) − J^par_ρ(ρ_0, π_a, N_m)`: π*'s reward minus π_a's over steps
//!   `0..=N_m` (the probing phase).
//! * `J_ρΔ(π*) = E_{d*_{N_m+1}}[V*(s)] − E_{d^{π_a}_{N_m+1}}[V*(s)]`: V* is π*'s return over the
//!   remaining `horizon − N_m − 1` steps from the state each policy is in at step `N_m + 1`
//!   (computed by running π* from that state in the model). Here both are the lower-left room at
//!   the same time step, so it is 0 — the agent returns to the start room after every move.

use super::eval::Trajectory;
use super::exact::optimal_actions;
use maple_env::treasure::{Dynamics, Move, TreasureConfig};

/// Every term of Theorem 1 for one dynamics.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Theorem1 {
    /// The target dynamics ρ.
    pub dynamics: Dynamics,
    /// J_ρ(π_a).
    pub j_adaptable: f64,
    /// J_ρ(π_c).
    pub j_conservative: f64,
    /// J_ρ(π*).
    pub j_optimal: f64,
    /// Δ_c.
    pub delta_c: f64,
    /// Δ_p.
    pub delta_p: f64,
    /// N_m (−1: π_a acts as π* from the first step).
    pub n_m: i64,
    /// γ^{N_m+1}.
    pub gamma_pow: f64,
    /// J_ρΔ(π*).
    pub j_rho_delta: f64,
    /// γ^{N_m+1} · J_ρΔ(π*).
    pub discounted_j_rho_delta: f64,
    /// Left-hand side, J_ρ(π_a) − J_ρ(π_c).
    pub lhs: f64,
    /// Right-hand side, Δ_c − Δ_p − γ^{N_m+1}·J_ρΔ(π*).
    pub rhs: f64,
    /// lhs − rhs.
    pub slack: f64,
    /// Whether lhs ≥ rhs (up to 1e−9).
    pub holds: bool,
}

/// π*'s return in `dynamics` over the steps `from..horizon` (its moves do not depend on the
/// last object, and every decision is taken in the lower-left room, so the state at a step is
/// determined by the step index).
fn v_star(cfg: &TreasureConfig, dynamics: Dynamics, star: &[Move], from: usize) -> f64 {
    star[from.min(star.len())..].iter().map(|&m| cfg.transition(dynamics, m).1).sum()
}

/// Theorem 1's terms in `dynamics` for the deployed trajectories of π_a and π_c (rewards
/// from `cfg`, which must have no `up_penalty`), with discount `gamma`.
pub fn theorem1(
    cfg: &TreasureConfig,
    dynamics: Dynamics,
    adaptable: &Trajectory,
    conservative: &Trajectory,
    gamma: f64,
) -> Theorem1 {
    let star = optimal_actions(cfg, dynamics);
    let star_traj = Trajectory::of(cfg, dynamics, &star);
    let a = adaptable.moves();
    let disc =
        |r: &[f64]| -> f64 { r.iter().enumerate().map(|(k, r)| gamma.powi(k as i32) * r).sum() };
    let j_a = disc(&adaptable.rewards);
    let j_c = disc(&conservative.rewards);
    let j_star = disc(&star_traj.rewards);
    let n_m: i64 = (0..a.len()).rev().find(|&k| a[k] != star[k]).map_or(-1, |k| k as i64);
    let probe_end = (n_m + 1) as usize; // steps 0..probe_end are the probing phase
    let delta_c = j_star - j_c;
    let delta_p = disc(&star_traj.rewards[..probe_end]) - disc(&adaptable.rewards[..probe_end]);
    // Both policies are in the lower-left room at step N_m + 1: V* is the same function of the
    // step for both, evaluated at the same step.
    let v_after_star = v_star(cfg, dynamics, &star, probe_end);
    let v_after_a = v_star(cfg, dynamics, &star, probe_end);
    let j_rho_delta = v_after_star - v_after_a;
    let gamma_pow = gamma.powi(probe_end as i32);
    let lhs = j_a - j_c;
    let rhs = delta_c - delta_p - gamma_pow * j_rho_delta;
    Theorem1 {
        dynamics,
        j_adaptable: j_a,
        j_conservative: j_c,
        j_optimal: j_star,
        delta_c,
        delta_p,
        n_m,
        gamma_pow,
        j_rho_delta,
        discounted_j_rho_delta: gamma_pow * j_rho_delta,
        lhs,
        rhs,
        slack: lhs - rhs,
        holds: lhs >= rhs - 1e-9,
    }
}

#[cfg(test)]
mod tests;
