//! Training views of a dataset: which rows become transitions and where next observations
//! come from.

use serde::{Deserialize, Serialize};

use crate::dataset::{Dataset, NextObsOrigin, Transition};
use crate::error::{DataError, Result};

/// Where a transition's next observation comes from. See `docs/DATASETS.md`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NextObsView {
    /// `d4rl.qlearning_dataset`, which MAPLE, MOPO and polixir's loaders use: for rows
    /// `i = 0 .. N-2`, next obs = `observations[i + 1]` (the file's `next_observations` is
    /// ignored); rows with `timeouts[i]` are dropped; the last row is always dropped. Terminal
    /// rows are kept, so their next obs is the next episode's first observation (MAPLE's
    /// segmentation can overwrite it, see [`crate::TerminalNextObs`]).
    QLearning,
    /// The file's own `next_observations` (or Minari's `observations[t + 1]`): every row is
    /// kept, timeout rows included (their next observation is real; `timeouts` stays set so
    /// episode ends are known). Fails for files without next observations (D4RL v0).
    FileNextObs,
}

/// Flat transitions selected by a [`NextObsView`], ready for a replay pool.
#[derive(Clone, Debug, PartialEq)]
pub struct Transitions {
    /// Observation width S.
    pub obs_dim: usize,
    /// Action width A.
    pub act_dim: usize,
    /// `[M, S]`
    pub observations: Vec<f32>,
    /// `[M, A]`
    pub actions: Vec<f32>,
    /// `[M, S]`
    pub next_observations: Vec<f32>,
    /// `[M]`
    pub rewards: Vec<f32>,
    /// `[M]`
    pub terminals: Vec<bool>,
    /// `[M]` (all false in the [`NextObsView::QLearning`] view, which drops timeout rows).
    pub timeouts: Vec<bool>,
    /// `[M]`: the dataset row each transition came from.
    pub source_rows: Vec<usize>,
}

impl Transitions {
    /// Number of transitions M.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether M = 0.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Observation of transition `i`.
    pub fn observation(&self, i: usize) -> &[f32] {
        &self.observations[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Next observation of transition `i`.
    pub fn next_observation(&self, i: usize) -> &[f32] {
        &self.next_observations[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Action of transition `i`.
    pub fn action(&self, i: usize) -> &[f32] {
        &self.actions[i * self.act_dim..(i + 1) * self.act_dim]
    }

    /// Transition `i`. Panics if `i >= len()`.
    pub fn get(&self, i: usize) -> Transition<'_> {
        Transition {
            observation: self.observation(i),
            action: self.action(i),
            reward: self.rewards[i],
            next_observation: Some(self.next_observation(i)),
            terminal: self.terminals[i],
            timeout: self.timeouts[i],
        }
    }

    fn with_capacity(s: usize, a: usize, m: usize) -> Self {
        Transitions {
            obs_dim: s,
            act_dim: a,
            observations: Vec::with_capacity(m * s),
            actions: Vec::with_capacity(m * a),
            next_observations: Vec::with_capacity(m * s),
            rewards: Vec::with_capacity(m),
            terminals: Vec::with_capacity(m),
            timeouts: Vec::with_capacity(m),
            source_rows: Vec::with_capacity(m),
        }
    }
}

impl Dataset {
    /// The transitions of `view`. Errors only for [`NextObsView::FileNextObs`] on a dataset
    /// without next observations.
    pub fn transitions(&self, view: NextObsView) -> Result<Transitions> {
        let (s, a, n) = (self.obs_dim(), self.act_dim(), self.len());
        let obs = self.observations();
        let act = self.actions();
        match view {
            NextObsView::QLearning => {
                let keep: Vec<usize> =
                    (0..n.saturating_sub(1)).filter(|&i| !self.timeouts()[i]).collect();
                let mut t = Transitions::with_capacity(s, a, keep.len());
                for &i in &keep {
                    t.observations.extend_from_slice(&obs[i * s..(i + 1) * s]);
                    t.next_observations.extend_from_slice(&obs[(i + 1) * s..(i + 2) * s]);
                    t.actions.extend_from_slice(&act[i * a..(i + 1) * a]);
                    t.rewards.push(self.rewards()[i]);
                    t.terminals.push(self.terminals()[i]);
                    t.timeouts.push(false);
                }
                t.source_rows = keep;
                Ok(t)
            }
            NextObsView::FileNextObs => {
                let Some(next) = self.next_observations() else {
                    return Err(DataError::MissingKey {
                        path: self.provenance().path.clone(),
                        key: "next_observations".into(),
                        hint: match self.provenance().next_observations {
                            NextObsOrigin::Absent => {
                                "this file has none (D4RL v0); use NextObsView::QLearning".into()
                            }
                            _ => "needed by NextObsView::FileNextObs".into(),
                        },
                    });
                };
                Ok(Transitions {
                    obs_dim: s,
                    act_dim: a,
                    observations: obs.to_vec(),
                    actions: act.to_vec(),
                    next_observations: next.to_vec(),
                    rewards: self.rewards().to_vec(),
                    terminals: self.terminals().to_vec(),
                    timeouts: self.timeouts().to_vec(),
                    source_rows: (0..n).collect(),
                })
            }
        }
    }
}
