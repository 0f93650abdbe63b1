//! The model-free comparison algorithms on the run driver ([`ModelFree`]): no rollouts, every
//! batch drawn uniformly from the real transitions, one agent update per step. TD3+BC and IQL
//! plug in through [`BatchLearner`] (`algos/td3bc.rs`, `algos/iql.rs`); CQL is plain SAC with
//! its term and runs in [`crate::algos::sac::SacAlgorithm`].

use std::path::Path;

use maple_agents::MemorylessPolicy;
use maple_agents::sac::{Batch, ReplayBuffer};
use maple_core::Rng;
use maple_data::Transitions;
use maple_nn::Checkpoint;

use crate::algos::maple::AGENT_STATE;
use crate::error::RunError;
use crate::rollout::RolloutStats;
use crate::run::{Algorithm, RunRngs, UpdateMeans};

/// An agent that learns from batches of real transitions and keeps its own files.
pub trait BatchLearner: MemorylessPolicy + Sized {
    /// One update on `batch`; its metrics in the driver's columns.
    fn learn(&mut self, batch: &Batch, rng: &mut Rng) -> UpdateMeans;
    /// The parameters (checked finite before anything is saved).
    fn params(&self) -> Checkpoint;
    /// Writes the inference checkpoint.
    fn save_inference(&self, path: &Path) -> Result<(), RunError>;
    /// Writes the full training state (optimisers included).
    fn save_training(&self, path: &Path) -> Result<(), RunError>;
    /// Reads a state written by [`BatchLearner::save_training`]; an error when its settings are
    /// not `self`'s.
    fn load_training(&self, path: &Path) -> Result<Self, RunError>;
}

/// The four file methods of a [`BatchLearner`] whose agent type `$agent` has `checkpoint`,
/// `save`, `save_state`, `load_state` and `config` of the usual shapes (TD3+BC, IQL): a resumed
/// state of other settings is [`RunError::CheckpointMismatch`].
macro_rules! agent_files {
    ($agent:ty) => {
        fn params(&self) -> maple_nn::Checkpoint {
            self.checkpoint()
        }

        fn save_inference(&self, path: &std::path::Path) -> Result<(), RunError> {
            Ok(self.save(path)?)
        }

        fn save_training(&self, path: &std::path::Path) -> Result<(), RunError> {
            Ok(self.save_state(path)?)
        }

        fn load_training(&self, path: &std::path::Path) -> Result<Self, RunError> {
            let agent = <$agent>::load_state(path)?;
            if agent.config() != self.config() {
                return Err(RunError::CheckpointMismatch { dir: path.to_path_buf() });
            }
            Ok(agent)
        }
    };
}
pub(crate) use agent_files;

/// An algorithm's own settings table, or an error naming it (`why` says which is missing).
pub fn required_table<'a, T>(
    table: &'a Option<T>,
    field: &'static str,
    why: &'static str,
) -> Result<&'a T, RunError> {
    table.as_ref().ok_or(RunError::Config { field, value: "absent".into(), why })
}

/// The real transitions as a replay buffer, each reward through `reward` and each action
/// clipped to `±action_clip` (`None`: as stored).
pub fn real_buffer(
    t: &Transitions,
    (s, a): (usize, usize),
    reward: impl Fn(f32) -> f32,
    action_clip: Option<f32>,
) -> ReplayBuffer {
    let mut real = ReplayBuffer::new(t.len().max(1), s, a);
    let mut act = vec![0.0; a];
    for i in 0..t.len() {
        act.copy_from_slice(&t.actions[i * a..(i + 1) * a]);
        if let Some(c) = action_clip {
            act.iter_mut().for_each(|x| *x = x.clamp(-c, c));
        }
        real.push(
            &t.observations[i * s..(i + 1) * s],
            &act,
            reward(t.rewards[i]),
            &t.next_observations[i * s..(i + 1) * s],
            t.terminals[i],
        );
    }
    real
}

/// A [`BatchLearner`] with its real buffer and batch.
#[derive(Debug)]
pub struct ModelFree<A> {
    agent: A,
    real: ReplayBuffer,
    batch: Batch,
}

impl<A: BatchLearner> ModelFree<A> {
    /// `agent` learning from `real` in batches of `rows`.
    pub fn new(agent: A, real: ReplayBuffer, rows: usize) -> Self {
        let batch = Batch::new(rows, agent.obs_dim(), agent.act_dim());
        ModelFree { agent, real, batch }
    }

    /// The agent.
    pub fn agent(&self) -> &A {
        &self.agent
    }
}

impl<A: BatchLearner> Algorithm for ModelFree<A> {
    fn rollouts(&mut self, _rngs: &mut RunRngs) -> Result<RolloutStats, RunError> {
        Ok(RolloutStats::default())
    }

    fn updates(&mut self, n: usize, rngs: &mut RunRngs) -> Result<UpdateMeans, RunError> {
        let rows = self.batch.len;
        let mut sum = UpdateMeans::default();
        for _ in 0..n {
            self.real.sample(rows, &mut rngs.batch, &mut self.batch);
            sum.add(&self.agent.learn(&self.batch, &mut rngs.update));
        }
        sum.scale(n);
        Ok(sum)
    }

    fn policy(&self) -> crate::eval::Policy<'_> {
        crate::eval::Policy::Plain(&self.agent)
    }

    fn end_epoch(&mut self, _epoch: usize) -> Result<bool, RunError> {
        Ok(false)
    }

    fn model_rows(&self) -> usize {
        0
    }

    fn updates_done(&self) -> u64 {
        self.agent.updates()
    }

    fn agent_checkpoint(&self) -> Checkpoint {
        self.agent.params()
    }

    fn save_agent(&self, path: &Path) -> Result<(), RunError> {
        self.agent.save_inference(path)
    }

    fn save_state(&self, dir: &Path) -> Result<(), RunError> {
        self.agent.save_training(&dir.join(AGENT_STATE))
    }

    fn load_state(&mut self, dir: &Path) -> Result<(), RunError> {
        self.agent = self.agent.load_training(&dir.join(AGENT_STATE))?;
        Ok(())
    }
}
