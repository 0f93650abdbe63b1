//! The plain-SAC algorithms on the run driver ([`SacAlgorithm`]): `mopo` and `mopo-loose` roll
//! a memoryless SAC policy out in the dynamics ensemble ([`crate::rollout`]), flatten the valid
//! steps into a FIFO transition buffer of `model_pool_rows · H` transitions (the same number of
//! imagined steps as MAPLE's window pool), and update plain SAC ([`maple_agents::sac`]) on
//! batches of `int(batch·real_ratio)` real transitions and the rest model transitions (all real
//! while the model buffer is empty); `sac-offline` has no model and every batch is real.
//!
//! `mopo` takes MOPO's own constants ([`crate::config::mopo_config`]: per-task `H` and λ from
//! [`crate::config::mopo_row`],
//! no penalty/reward/state clip, MOPO's termination functions, an elite per step, 7 members);
//! `mopo-loose` keeps MAPLE's ([`RunConfig`]: `H` = 10, λ = 0.25, the clips, 20 members).
//! Settings read from [`RunConfig`]: `epochs`, `updates_per_epoch`, `rollout_batch`, `horizon`,
//! `lambda`, `penalty_clip`, `penalty`, `model_choice`, `reward_clip`, `termination`,
//! `state_clip`, `real_ratio`, `batch_rows`, `eval_episodes`, `eval_max_steps`, `mlp_hidden`,
//! `target_entropy` (−3, MOPO's `base.py`), `seed`; `rnn_hidden`, `refresh_every` and
//! `freeze_policy_extractor` are MAPLE's only.

use std::path::Path;

use maple_agents::sac::{
    Batch, ConservativeConfig, CqlLagrange, ReplayBuffer, Sac, SacConfig, sample_mixed,
};
use maple_core::Rng;
use maple_data::Trajectories;
use maple_data::pools::{EnvPool, PoolDims, RolloutStarts, SequenceBatch, real_rows};
use maple_dynamics::Ensemble;
use maple_env::Task;
use maple_nn::Checkpoint;

use crate::algos::maple::{AGENT_STATE, MODEL_POOL};
use crate::algos::mobile::BellmanPenalty;
use crate::config::RunConfig;
use crate::error::RunError;
use crate::rollout::{
    EnsembleModel, RolloutBounds, RolloutConfig, RolloutPolicy, RolloutStats, StepInput, rollout,
};
use crate::run::metrics::{PartialMean, SuiteTerms};
use crate::run::{Algorithm, RunRngs, UpdateMeans};
/// [`RolloutPolicy`] for plain SAC: sampled actions from [`Sac::act`]; the recurrent state is
/// passed through unchanged (it is unused).
pub struct SacPolicy<'a>(pub &'a Sac);

impl RolloutPolicy for SacPolicy<'_> {
    fn act_batch(
        &mut self,
        input: StepInput<'_>,
        rng: &mut Rng,
        action: &mut [f32],
        new_hidden: &mut [f32],
    ) {
        let (a, _) = self.0.act(input.obs, input.n, false, rng);
        action.copy_from_slice(&a);
        new_hidden.copy_from_slice(input.hidden);
    }
}

/// The plain SAC agent's settings for `task`: `mlp_hidden`, `batch_rows`, `target_entropy`,
/// `lr` (`actor_lr`, `alpha_lr` where set, the actor's annealed over the run with
/// `actor_lr_cosine`); with `[settings.cql]` CQL's conservative term and with
/// `[settings.mobile]` MOBILE's target (both: no entropy in the backup).
pub fn agent_config(cfg: &RunConfig, task: Task) -> SacConfig {
    let a = &cfg.sac;
    let mut c = SacConfig::new(task.obs_dim(), task.act_dim());
    c.hidden = a.mlp_hidden.clone();
    c.batch_size = a.batch_rows;
    c.target_entropy = Some(a.target_entropy);
    (c.actor_lr, c.critic_lr, c.alpha_lr) = (a.actor_rate(), a.lr, a.alpha_lr.unwrap_or(a.lr));
    c.actor_lr_decay_updates = a.actor_decay(&cfg.schedule);
    if let Some(q) = &cfg.baselines.cql {
        c.backup_entropy = false;
        c.conservative = Some(ConservativeConfig {
            weight: q.weight,
            samples: q.samples,
            temperature: q.temperature,
            lagrange: q.lagrange.then(|| CqlLagrange {
                target_gap: q.target_gap,
                lr: a.lr,
                ..CqlLagrange::default()
            }),
            states: q.states,
        });
    }
    if let Some(m) = &cfg.baselines.mobile {
        // MOB `policies/mobile.py`: deterministic backup, target clamped at 0, α ≤ 1.
        c.backup_entropy = false;
        c.q_target_bounds = Some((0.0, f32::MAX));
        c.alpha_max = Some(1.0);
        (c.auto_alpha, c.init_alpha) = (m.auto_alpha, m.alpha);
    }
    c
}

struct Model<'a> {
    ensemble: &'a Ensemble,
    rcfg: RolloutConfig,
    env_pool: EnvPool,
    starts: RolloutStarts,
    windows: SequenceBatch,
    /// MOBILE's penalty of the model rows (`[settings.mobile]`).
    penalty: Option<BellmanPenalty>,
}

/// `mopo`, `mopo-loose` (with a model) and `sac-offline` (without) inside the run driver.
pub struct SacAlgorithm<'a> {
    cfg: RunConfig,
    bounds: RolloutBounds,
    model: Option<Model<'a>>,
    agent: Sac,
    real: ReplayBuffer,
    imagined: ReplayBuffer,
    batch: Batch,
}

impl std::fmt::Debug for SacAlgorithm<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SacAlgorithm")
            .field("model", &self.model.is_some())
            .field("updates", &self.agent.updates())
            .finish()
    }
}

impl<'a> SacAlgorithm<'a> {
    /// Builds the agent from `rng_init` and the buffers; `model` = the ensemble and the rollout
    /// settings (`None`: offline SAC).
    pub fn new(
        cfg: &RunConfig,
        scfg: SacConfig,
        model: Option<(&'a Ensemble, RolloutConfig)>,
        bounds: RolloutBounds,
        traj: &Trajectories,
        rng_init: &mut Rng,
    ) -> Result<Self, RunError> {
        let (s, a) = (scfg.obs_dim, scfg.act_dim);
        let agent = Sac::new(scfg, rng_init)?;
        let real = crate::algos::model_free::real_buffer(&traj.transitions, (s, a), |r| r, None);
        let model = match model {
            Some((ensemble, rcfg)) => {
                crate::config::check_dims(rcfg.task, traj, ensemble)?;
                let dims = PoolDims { hidden: 1, ..PoolDims::new(s, a, rcfg.window()) };
                let windows = cfg.model.rollout_batch * rcfg.windows_per_rollout();
                let penalty = cfg.baselines.mobile.as_ref().map(|m| {
                    let elites = ensemble.elites().len();
                    BellmanPenalty::new(&agent, m.beta, m.samples, elites, cfg.sac.batch_rows)
                });
                Some(Model {
                    ensemble,
                    rcfg,
                    env_pool: EnvPool::new(traj, dims)?,
                    starts: RolloutStarts::new(dims, cfg.model.rollout_batch),
                    windows: SequenceBatch::new(dims, windows),
                    penalty,
                })
            }
            None => None,
        };
        let cap = if model.is_some() { cfg.model.model_pool_rows * cfg.model.window() } else { 1 };
        Ok(SacAlgorithm {
            cfg: cfg.clone(),
            bounds,
            model,
            agent,
            real,
            imagined: ReplayBuffer::new(cap, s, a),
            batch: Batch::new(cfg.sac.batch_rows, s, a),
        })
    }

    /// The agent.
    pub fn agent(&self) -> &Sac {
        &self.agent
    }
}

impl Algorithm for SacAlgorithm<'_> {
    fn rollouts(&mut self, rngs: &mut RunRngs) -> Result<RolloutStats, RunError> {
        let Some(m) = self.model.as_mut() else {
            return Ok(RolloutStats::default());
        };
        m.env_pool.sample_starts(&mut rngs.starts, &mut m.starts)?;
        let mut model = EnsembleModel::new(m.ensemble, self.cfg.model.penalty);
        let stats = rollout(
            &mut SacPolicy(&self.agent),
            &mut model,
            &m.starts,
            &m.rcfg,
            &self.bounds,
            &mut rngs.rollout,
            &mut m.windows,
        )?;
        self.imagined.push_windows(&m.windows);
        Ok(stats)
    }

    fn updates(&mut self, n: usize, rngs: &mut RunRngs) -> Result<UpdateMeans, RunError> {
        let (rows, ratio) = (self.cfg.sac.batch_rows, self.cfg.sac.real_ratio);
        // The batch's real rows, as `sample_mixed` draws them.
        let n_real = if self.imagined.is_empty() { rows } else { real_rows(rows, ratio) };
        let conservative = self.agent.config().conservative.as_ref();
        let (cql, lagrange) =
            (conservative.is_some(), conservative.is_some_and(|c| c.lagrange.is_some()));
        let mut sum = UpdateMeans::default();
        for _ in 0..n {
            sample_mixed(&self.real, &self.imagined, rows, ratio, &mut rngs.batch, &mut self.batch);
            let mut terms = SuiteTerms::default();
            if let Some(m) = self.model.as_mut()
                && let Some(p) = m.penalty.as_mut()
                && n_real < rows
            {
                let u =
                    p.apply(&self.agent, m.ensemble, &mut self.batch, n_real, &mut rngs.update)?;
                terms.bellman_penalty = PartialMean::of(u as f64);
            }
            let m = self.agent.update_mixed(&self.batch, n_real, &mut rngs.update);
            if cql {
                terms.cql_gap = PartialMean::of(m.cql_diff as f64);
            }
            if lagrange {
                terms.cql_alpha_prime = PartialMean::of(m.alpha_prime as f64);
            }
            sum.add(&UpdateMeans { terms, ..UpdateMeans::from(&m) });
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
        if self.model.is_some() { self.imagined.len() } else { 0 }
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
        if self.model.is_some() {
            self.imagined.save(&dir.join(MODEL_POOL))?;
        }
        Ok(())
    }

    fn load_state(&mut self, dir: &Path) -> Result<(), RunError> {
        let agent = Sac::load_state(&dir.join(AGENT_STATE))?;
        if agent.config() != self.agent.config() {
            return Err(RunError::CheckpointMismatch { dir: dir.to_path_buf() });
        }
        self.agent = agent;
        if self.model.is_some() {
            self.imagined = ReplayBuffer::load(&dir.join(MODEL_POOL))?;
        }
        Ok(())
    }
}
