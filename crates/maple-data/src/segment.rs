//! MAPLE's trajectory segmentation of flat transitions (`docs/REFERENCES.md` R2.2).

use std::ops::Range;

use serde::{Deserialize, Serialize};

use crate::views::Transitions;

/// What to do with the next observation of a terminal transition.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerminalNextObs {
    /// Leave it as the view produced it.
    Keep,
    /// Overwrite it with the row's own observation, as both MAPLE reference implementations
    /// do (in the QLearning view it is the next episode's first observation). The dynamics
    /// model is trained on this data in the official code, so terminal rows teach Δs = 0.
    /// Applied to every terminal row, including a terminal last row (the reference loop only
    /// reaches rows that have a successor).
    OwnObservation,
}

/// Options for [`segment`]. There is no `Default`: the terminal rule changes the data the
/// dynamics model learns from, so callers choose it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SegmentOptions {
    /// The terminal-row rule.
    pub terminal_next_obs: TerminalNextObs,
}

impl SegmentOptions {
    /// The reference implementations' behaviour ([`TerminalNextObs::OwnObservation`]).
    pub fn reference() -> Self {
        SegmentOptions { terminal_next_obs: TerminalNextObs::OwnObservation }
    }
}

/// Transitions cut into trajectories, with the per-step extras MAPLE's context encoder needs.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectories {
    /// The transitions (next observations of terminal rows possibly rewritten).
    pub transitions: Transitions,
    /// `[M, A]`: the previous action within the trajectory; zeros at a trajectory start.
    pub last_actions: Vec<f32>,
    /// `[M]`: the previous reward within the trajectory; zero at a trajectory start.
    pub last_rewards: Vec<f32>,
    /// `[M]`: true at the first step of a trajectory.
    pub first_step: Vec<bool>,
    /// `[M]`: true at the last step of a trajectory (including the very last transition).
    pub end_step: Vec<bool>,
    /// Start index of each trajectory, ascending; trajectory k is
    /// `starts[k] .. starts[k + 1]` (or `.. M` for the last).
    pub starts: Vec<usize>,
}

impl Trajectories {
    /// Row ranges of the trajectories.
    pub fn ranges(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        let m = self.transitions.len();
        self.starts
            .iter()
            .enumerate()
            .map(move |(k, &s)| s..self.starts.get(k + 1).copied().unwrap_or(m))
    }

    /// Number of trajectories.
    pub fn count(&self) -> usize {
        self.starts.len()
    }
}

/// Segments `t` into trajectories. A new trajectory starts at transition `i > 0` when
/// transition `i - 1` is terminal, **or** is a timeout (only possible in the
/// [`crate::NextObsView::FileNextObs`] view; the QLearning view has dropped those rows),
/// **or** `observations[i]` differs from `next_observations[i - 1]` in any dimension
/// (exact float comparison, as the reference does). The discontinuity test is evaluated on
/// the view's next observations before any terminal rewrite.
pub fn segment(mut t: Transitions, opts: SegmentOptions) -> Trajectories {
    let (m, s, a) = (t.len(), t.obs_dim, t.act_dim);
    let mut starts = Vec::new();
    let mut first_step = vec![false; m];
    let mut end_step = vec![false; m];
    let mut last_actions = vec![0.0f32; m * a];
    let mut last_rewards = vec![0.0f32; m];
    for i in 0..m {
        let boundary = i == 0
            || t.terminals[i - 1]
            || t.timeouts[i - 1]
            || t.observation(i) != t.next_observation(i - 1);
        if boundary {
            starts.push(i);
            first_step[i] = true;
            if i > 0 {
                end_step[i - 1] = true;
            }
        } else {
            last_actions[i * a..(i + 1) * a].copy_from_slice(&t.actions[(i - 1) * a..i * a]);
            last_rewards[i] = t.rewards[i - 1];
        }
    }
    if m > 0 {
        end_step[m - 1] = true;
    }
    if opts.terminal_next_obs == TerminalNextObs::OwnObservation {
        for i in 0..m {
            if t.terminals[i] {
                let (obs, next) = (&t.observations, &mut t.next_observations);
                next[i * s..(i + 1) * s].copy_from_slice(&obs[i * s..(i + 1) * s]);
            }
        }
    }
    Trajectories { transitions: t, last_actions, last_rewards, first_step, end_step, starts }
}
