//! Reference policies computed exactly from the known model (no learning): the optimal
//! (oracle) policy of each dynamics, the ideal probe-reduce policy, the always-right
//! (conservative) policy, and the Bayes-optimal return under the uniform prior.
//!
//! Everything is exhaustive over the `2^horizon` open-loop action sequences, which is exact
//! because the transition model is deterministic given the dynamics (open-loop = closed-loop).

use maple_env::treasure::{Dynamics, Move, TreasureConfig};

/// The rewards of playing `actions` from the start in `dynamics` (penalty included if the
/// config has one).
pub fn rewards_of(cfg: &TreasureConfig, dynamics: Dynamics, actions: &[Move]) -> Vec<f64> {
    actions.iter().map(|&m| cfg.transition(dynamics, m).1).collect()
}

/// Every sequence of `len` moves, sequence `i` taking move `(i >> t) & 1` at step `t`.
pub fn all_sequences(len: usize) -> Vec<Vec<Move>> {
    (0..1usize << len).map(|i| (0..len).map(|t| Move::ALL[(i >> t) & 1]).collect()).collect()
}

/// The best sequence of `len` moves in `dynamics` (ties go to the lower index, i.e. right):
/// the oracle policy's actions.
fn best_sequence(cfg: &TreasureConfig, dynamics: Dynamics, len: usize) -> Vec<Move> {
    let score = |s: &Vec<Move>| rewards_of(cfg, dynamics, s).iter().sum::<f64>();
    let mut best = Vec::new();
    let mut best_score = f64::NEG_INFINITY;
    for s in all_sequences(len) {
        let v = score(&s);
        if v > best_score {
            best_score = v;
            best = s;
        }
    }
    best
}

/// The optimal (oracle) policy's actions in `dynamics`: it knows the dynamics.
pub fn optimal_actions(cfg: &TreasureConfig, dynamics: Dynamics) -> Vec<Move> {
    best_sequence(cfg, dynamics, cfg.horizon)
}

/// The ideal probe-reduce policy's actions (App. B.1, "Probe-reduce policy"; docs/REFERENCES.md R1.2): go up once to see the
/// object, which identifies the dynamics, then act optimally for it for the remaining steps.
pub fn probe_reduce_actions(cfg: &TreasureConfig, dynamics: Dynamics) -> Vec<Move> {
    if cfg.horizon == 0 {
        return Vec::new();
    }
    let mut a = vec![Move::Up];
    a.extend(best_sequence(cfg, dynamics, cfg.horizon - 1));
    a
}

/// The conservative reference: always right (never enters the inaccessible space).
pub fn conservative_actions(cfg: &TreasureConfig) -> Vec<Move> {
    vec![Move::Right; cfg.horizon]
}

/// The best expected return any history-dependent policy can get when the dynamics is drawn
/// uniformly and never observed directly: a search over belief sets (the dynamics consistent
/// with what was seen), `V(B, k) = max_a mean_{d∈B} [r(d, a) + V(B ∩ {d' : obj(d', a) =
/// obj(d, a)}, k − 1)]`.
pub fn bayes_optimal_return(cfg: &TreasureConfig) -> f64 {
    fn v(cfg: &TreasureConfig, belief: &[Dynamics], k: usize) -> f64 {
        if k == 0 || belief.is_empty() {
            return 0.0;
        }
        Move::ALL
            .iter()
            .map(|&m| {
                let total: f64 = belief
                    .iter()
                    .map(|&d| {
                        let (obj, r) = cfg.transition(d, m);
                        let next: Vec<Dynamics> = belief
                            .iter()
                            .copied()
                            .filter(|&d2| cfg.transition(d2, m).0 == obj)
                            .collect();
                        r + v(cfg, &next, k - 1)
                    })
                    .sum();
                total / belief.len() as f64
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }
    v(cfg, &Dynamics::ALL, cfg.horizon)
}

/// A reference policy's return in each dynamics and their uniform mean.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PerDynamics {
    /// Return in ghost, nothing, treasure (the order of [`Dynamics::ALL`]).
    pub by_dynamics: [f64; 3],
    /// Uniform mean over the three.
    pub mean: f64,
    /// The actions in each dynamics, as letters (`"UUUUU"`).
    pub actions: [String; 3],
}

impl PerDynamics {
    fn of(cfg: &TreasureConfig, policy: impl Fn(Dynamics) -> Vec<Move>) -> Self {
        let mut by = [0.0; 3];
        let mut acts: [String; 3] = Default::default();
        for (i, d) in Dynamics::ALL.into_iter().enumerate() {
            let a = policy(d);
            by[i] = rewards_of(cfg, d, &a).iter().sum();
            acts[i] = a.iter().map(|m| m.letter()).collect();
        }
        PerDynamics { by_dynamics: by, mean: by.iter().sum::<f64>() / 3.0, actions: acts }
    }
}

/// All reference returns for one reward setting.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct References {
    /// The oracle policy (knows the dynamics).
    pub optimal: PerDynamics,
    /// The ideal probe-reduce policy.
    pub probe_reduce: PerDynamics,
    /// Always right.
    pub conservative: PerDynamics,
    /// Always up (what a policy that ignores the ghost risk would do).
    pub always_up: PerDynamics,
    /// The Bayes-optimal expected return under the uniform prior (equals probe-reduce's mean
    /// whenever probing first is worth it).
    pub bayes_optimal: f64,
}

impl References {
    /// Computes every reference exactly for `cfg` (use a config without `up_penalty`).
    pub fn compute(cfg: &TreasureConfig) -> Self {
        References {
            optimal: PerDynamics::of(cfg, |d| optimal_actions(cfg, d)),
            probe_reduce: PerDynamics::of(cfg, |d| probe_reduce_actions(cfg, d)),
            conservative: PerDynamics::of(cfg, |_| conservative_actions(cfg)),
            always_up: PerDynamics::of(cfg, |_| vec![Move::Up; cfg.horizon]),
            bayes_optimal: bayes_optimal_return(cfg),
        }
    }
}

#[cfg(test)]
mod tests;
