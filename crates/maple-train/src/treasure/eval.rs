//! Evaluating learned policies on Treasure Explorer, exactly.
//!
//! * [`greedy_trajectory`]: the deployed behaviour, argmax action at every step (Figures 4, 5
//!   and Theorem 1 use it);
//! * [`expected_return`]: the exact expected return of the *sampling* policy in one dynamics,
//!   `Σ_seq Π_t π(a_t | history) · R(seq)` over all `2^horizon` action sequences, with one
//!   batched sequence forward (Figure 3's learning curves use it: no evaluation noise).

use super::exact::{all_sequences, rewards_of};
use maple_agents::ActorCritic;
use maple_env::treasure::{Dynamics, Move, Object, TreasureConfig};

/// One deterministic episode.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Trajectory {
    /// The moves, as letters (`"URRRR"`).
    pub actions: String,
    /// Reward per step.
    pub rewards: Vec<f64>,
    /// Up-to-now cumulative reward `Σ_{k≤i} r_k` per step (Figure 4).
    pub cumulative: Vec<f64>,
    /// Total.
    pub total: f64,
}

impl Trajectory {
    /// The trajectory of `moves` in `dynamics` under `cfg`'s rewards.
    pub fn of(cfg: &TreasureConfig, dynamics: Dynamics, moves: &[Move]) -> Self {
        let rewards = rewards_of(cfg, dynamics, moves);
        let mut acc = 0.0;
        let cumulative = rewards
            .iter()
            .map(|r| {
                acc += r;
                acc
            })
            .collect();
        Trajectory {
            actions: moves.iter().map(|m| m.letter()).collect(),
            rewards,
            cumulative,
            total: acc,
        }
    }

    /// The moves back from the letters.
    pub fn moves(&self) -> Vec<Move> {
        self.actions.chars().map(|c| if c == 'U' { Move::Up } else { Move::Right }).collect()
    }
}

/// The observations seen along `moves` (the first from the reset), `[len, OBS_DIM]` flat.
fn observations_along(cfg: &TreasureConfig, dynamics: Dynamics, moves: &[Move]) -> Vec<f32> {
    let mut obs = cfg.observation(Object::None, 0);
    for (t, &m) in moves.iter().enumerate().take(moves.len().saturating_sub(1)) {
        let (obj, _) = cfg.transition(dynamics, m);
        obs.extend(cfg.observation(obj, t + 1));
    }
    obs
}

/// The greedy (argmax) episode of `ac` in `dynamics`, rewards from `cfg` (no penalty).
pub fn greedy_trajectory(ac: &ActorCritic, cfg: &TreasureConfig, dynamics: Dynamics) -> Trajectory {
    let mut state = ac.initial_state(1);
    let mut scratch = ac.act_scratch(1);
    let mut obs = cfg.observation(Object::None, 0);
    let mut moves = Vec::with_capacity(cfg.horizon);
    for t in 0..cfg.horizon {
        ac.act(&obs, 1, &mut state, &mut scratch);
        let m = Move::from_index(scratch.head.argmax(0)).expect("2 actions");
        moves.push(m);
        let (obj, _) = cfg.transition(dynamics, m);
        obs = cfg.observation(obj, t + 1);
    }
    Trajectory::of(cfg, dynamics, &moves)
}

/// The exact expected return of `ac`'s stochastic policy in `dynamics`.
pub fn expected_return(ac: &ActorCritic, cfg: &TreasureConfig, dynamics: Dynamics) -> f64 {
    let h = cfg.horizon;
    let seqs = all_sequences(h);
    let obs: Vec<f32> = seqs.iter().flat_map(|s| observations_along(cfg, dynamics, s)).collect();
    let mut ws = ac.seq_workspace(seqs.len(), h);
    ac.forward_seq(&obs, None, seqs.len(), h, &mut ws);
    seqs.iter()
        .enumerate()
        .map(|(i, s)| {
            let logp: f64 = s
                .iter()
                .enumerate()
                .map(|(t, m)| ws.head.log_prob(i * h + t, m.index()) as f64)
                .sum();
            logp.exp() * rewards_of(cfg, dynamics, s).iter().sum::<f64>()
        })
        .sum()
}
