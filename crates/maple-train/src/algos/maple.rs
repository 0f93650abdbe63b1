//! MAPLE (Algorithm 1; docs/REFERENCES.md R2.1) inside the run driver ([`MapleAlgorithm`]): its
//! agent's settings ([`agent_config`]), real data in an [`EnvPool`] with per-step hidden
//! states, and per epoch
//! 1. `rollout_batch` model rollouts of `H` steps from starts uniform over the real steps
//!    ([`crate::rollout`]) pushed into the FIFO model pool, one window each (or, with a
//!    `bptt_window` `W < H`, `⌈H/W⌉` windows each, the env pool's windows being `W` long too);
//! 2. `updates_per_epoch` context-SAC updates on mixed batches (`int(rows·real_ratio)` real
//!    rows, the rest model rows);
//! 3. a deterministic evaluation in the real task ([`crate::eval::evaluate`]: recurrent state and previous
//!    action zero at every reset);
//! 4. when `epoch % refresh_every == 0`, both extractors' hidden states of the env pool are
//!    recomputed with the current GRUs (also once before epoch 0, with the initial GRUs).
//!
//! The run directory, metrics, checkpoints, guard and resume are [`crate::run`]'s.

use std::path::Path;

use maple_agents::context_sac::{ContextSac, ContextSacConfig, q_target_bounds};
use maple_core::Rng;
use maple_data::Trajectories;
use maple_data::pools::{
    EnvPool, Extractor, PoolDims, REFRESH_BATCH_TRAJECTORIES, RolloutStarts, SequenceBatch,
    SequencePool, sample_mixed,
};
use maple_dynamics::Ensemble;
use maple_env::Task;
use maple_nn::Checkpoint;

use crate::config::{RunConfig, check_dims};
use crate::error::RunError;
use crate::rollout::{
    ContextSacPolicy, EnsembleModel, RewardClip, RolloutBounds, RolloutConfig, RolloutStats,
    rollout,
};
use crate::run::{Algorithm, RunRngs, UpdateMeans};

/// MAPLE's agent settings for `task` given the data's reward range (the Q-target clip uses the
/// same lower bound as the reward clip; docs/REFERENCES.md).
pub fn agent_config(cfg: &RunConfig, task: Task, bounds: &RolloutBounds) -> ContextSacConfig {
    let mut c = ContextSacConfig::new(task.obs_dim(), task.act_dim());
    c.rnn_hidden = cfg.context.rnn_hidden;
    c.embed_dim = cfg.context.embed_dim;
    c.actor_hidden = cfg.sac.mlp_hidden.clone();
    c.critic_hidden = cfg.sac.mlp_hidden.clone();
    c.batch_rows = cfg.sac.batch_rows;
    c.horizon = cfg.model.window();
    c.target_entropy = cfg.sac.target_entropy;
    c.freeze_policy_extractor = cfg.context.freeze_policy_extractor;
    c.reward_input = cfg.context.reward_input;
    c.vae = cfg.context.vae.clone();
    (c.actor_lr, c.critic_lr, c.alpha_lr) = (cfg.sac.lr, cfg.sac.lr, cfg.sac.lr);
    // The Bellman targets are bounded by `[r_min, r_max]/(1 − γ)` only because the model
    // rewards are clipped to that range: without a reward clip (`varibad`) they are not.
    let b = match cfg.model.reward_clip {
        RewardClip::None => None,
        RewardClip::Official { lower_scale } => Some(lower_scale),
        RewardClip::Polixir => Some(1.0),
    };
    c.q_target_bounds = b.map(|b| {
        q_target_bounds(
            bounds.reward_min,
            bounds.reward_max,
            cfg.model.penalty_clip,
            cfg.model.lambda,
            b,
            c.gamma,
        )
    });
    c
}

/// The agent's training state in a checkpoint folder.
pub const AGENT_STATE: &str = "agent_state.safetensors";
/// The model pool in a checkpoint folder.
pub const MODEL_POOL: &str = "model_pool.safetensors";
/// The env pool's hidden states in a checkpoint folder.
pub const ENV_POOL_HIDDEN: &str = "env_pool_hidden.safetensors";

/// MAPLE inside the run driver: the context-aware SAC, the env pool with its hidden states, the
/// model pool and the preallocated batches.
pub struct MapleAlgorithm<'a> {
    cfg: RunConfig,
    rcfg: RolloutConfig,
    bounds: RolloutBounds,
    ensemble: &'a Ensemble,
    agent: ContextSac,
    env_pool: EnvPool,
    model_pool: SequencePool,
    starts: RolloutStarts,
    windows: SequenceBatch,
    batch: SequenceBatch,
}

impl std::fmt::Debug for MapleAlgorithm<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MapleAlgorithm").field("updates", &self.agent.updates()).finish()
    }
}

impl<'a> MapleAlgorithm<'a> {
    /// Builds the agent from `rng_init`, the pools, and infers the env pool's hidden states
    /// with the initial GRUs (as the reference does).
    pub fn new(
        cfg: &RunConfig,
        acfg: ContextSacConfig,
        rcfg: RolloutConfig,
        bounds: RolloutBounds,
        traj: &Trajectories,
        ensemble: &'a Ensemble,
        rng_init: &mut Rng,
    ) -> Result<Self, RunError> {
        let (s, a) = check_dims(rcfg.task, traj, ensemble)?;
        let agent = ContextSac::new(acfg, rng_init)?;
        // Both pools hold windows of the BPTT length (`H` unless `bptt_window` is set).
        let dims =
            PoolDims { hidden: cfg.context.rnn_hidden, ..PoolDims::new(s, a, cfg.model.window()) };
        let windows = cfg.model.rollout_batch * cfg.model.windows_per_rollout();
        let mut m = MapleAlgorithm {
            cfg: cfg.clone(),
            rcfg,
            bounds,
            ensemble,
            agent,
            env_pool: EnvPool::new(traj, dims)?,
            model_pool: SequencePool::new(dims, cfg.model.model_pool_rows)?,
            starts: RolloutStarts::new(dims, cfg.model.rollout_batch),
            windows: SequenceBatch::new(dims, windows),
            batch: SequenceBatch::new(dims, cfg.sac.batch_rows),
        };
        m.refresh()?;
        Ok(m)
    }

    /// The agent.
    pub fn agent(&self) -> &ContextSac {
        &self.agent
    }

    /// Both extractors' hidden states of the env pool, recomputed with the current GRUs.
    fn refresh(&mut self) -> Result<(), RunError> {
        for which in [Extractor::Policy, Extractor::Value] {
            let mut enc = self.agent.encoder(which);
            self.env_pool.refresh_hidden(which, REFRESH_BATCH_TRAJECTORIES, &mut enc)?;
        }
        Ok(())
    }
}

impl Algorithm for MapleAlgorithm<'_> {
    fn rollouts(&mut self, rngs: &mut RunRngs) -> Result<RolloutStats, RunError> {
        self.env_pool.sample_starts(&mut rngs.starts, &mut self.starts)?;
        let mut policy = ContextSacPolicy::new(&self.agent);
        let mut model = EnsembleModel::new(self.ensemble, self.cfg.model.penalty);
        let stats = rollout(
            &mut policy,
            &mut model,
            &self.starts,
            &self.rcfg,
            &self.bounds,
            &mut rngs.rollout,
            &mut self.windows,
        )?;
        self.model_pool.push(&self.windows)?;
        Ok(stats)
    }

    fn updates(&mut self, n: usize, rngs: &mut RunRngs) -> Result<UpdateMeans, RunError> {
        let mut sum = UpdateMeans { target_q_mean: Some(0.0), ..UpdateMeans::default() };
        for _ in 0..n {
            sample_mixed(
                &self.env_pool,
                &self.model_pool,
                self.cfg.sac.batch_rows,
                self.cfg.sac.real_ratio,
                &mut rngs.batch,
                &mut self.batch,
            )?;
            let m = self.agent.update(&self.batch, &mut rngs.update)?;
            sum.add(&UpdateMeans::from(&m));
        }
        sum.scale(n);
        Ok(sum)
    }

    fn policy(&self) -> crate::eval::Policy<'_> {
        crate::eval::Policy::Context(&self.agent)
    }

    fn end_epoch(&mut self, epoch: usize) -> Result<bool, RunError> {
        let refresh = epoch.is_multiple_of(self.cfg.context.refresh_every);
        if refresh {
            self.refresh()?;
        }
        Ok(refresh)
    }

    fn model_rows(&self) -> usize {
        self.model_pool.len()
    }

    fn updates_done(&self) -> u64 {
        self.agent.updates()
    }

    fn agent_checkpoint(&self) -> Checkpoint {
        self.agent.checkpoint()
    }

    fn save_agent(&self, path: &Path) -> Result<(), RunError> {
        Ok(self.agent.save(path)?)
    }

    fn save_state(&self, dir: &Path) -> Result<(), RunError> {
        self.agent.save_state(&dir.join(AGENT_STATE))?;
        self.model_pool.save(&dir.join(MODEL_POOL))?;
        self.env_pool.save_hidden(&dir.join(ENV_POOL_HIDDEN))?;
        Ok(())
    }

    fn load_state(&mut self, dir: &Path) -> Result<(), RunError> {
        let agent = ContextSac::load_state(&dir.join(AGENT_STATE))?;
        if agent.config() != self.agent.config() {
            return Err(RunError::CheckpointMismatch { dir: dir.to_path_buf() });
        }
        self.agent = agent;
        self.model_pool = SequencePool::load(&dir.join(MODEL_POOL))?;
        self.env_pool.load_hidden(&dir.join(ENV_POOL_HIDDEN))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests;
