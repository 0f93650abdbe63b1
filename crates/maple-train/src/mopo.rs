//! The plain-SAC algorithms of [`crate::run`] ([`SacAlgorithm`]): `mopo` and `mopo-loose` roll
//! a memoryless SAC policy out in the dynamics ensemble ([`crate::rollout`]), flatten the valid
//! steps into a FIFO transition buffer of `model_pool_rows · H` transitions (the same number of
//! imagined steps as MAPLE's window pool), and update plain SAC ([`maple_agents::sac`]) on
//! batches of `int(batch·real_ratio)` real transitions and the rest model transitions (all real
//! while the model buffer is empty); `sac-offline` has no model and every batch is real.
//!
//! `mopo` takes MOPO's own constants ([`mopo_config`]: per-task `H` and λ from [`mopo_row`],
//! no penalty/reward/state clip, MOPO's termination functions, an elite per step, 7 members);
//! `mopo-loose` keeps MAPLE's ([`MapleConfig`]: `H` = 10, λ = 0.25, the clips, 20 members).
//! Settings read from [`MapleConfig`]: `epochs`, `updates_per_epoch`, `rollout_batch`, `horizon`,
//! `lambda`, `penalty_clip`, `penalty`, `model_choice`, `reward_clip`, `termination`,
//! `state_clip`, `real_ratio`, `batch_rows`, `eval_episodes`, `eval_max_steps`, `mlp_hidden`,
//! `target_entropy` (−3, MOPO's `base.py`), `seed`; `rnn_hidden`, `refresh_every` and
//! `freeze_policy_extractor` are MAPLE's only.

use std::path::Path;

use maple_agents::sac::{Batch, ReplayBuffer, Sac, SacConfig};
use maple_core::Rng;
use maple_data::Trajectories;
use maple_data::pools::{EnvPool, PoolDims, RolloutStarts, SequenceBatch, real_rows};
use maple_dynamics::Ensemble;
use maple_env::Task;
use maple_nn::Checkpoint;
use serde::{Deserialize, Serialize};

use crate::maple::{AGENT_STATE, MODEL_POOL, MapleConfig, MapleError};
use crate::rollout::{
    EnsembleModel, RolloutBounds, RolloutConfig, RolloutPolicy, RolloutStats, rollout,
};
use crate::run::{Algorithm, RunRngs, UpdateMeans};
/// [`RolloutPolicy`] for plain SAC: sampled actions from [`Sac::act`]; the recurrent state is
/// passed through unchanged (it is unused).
pub struct SacPolicy<'a>(pub &'a Sac);

impl RolloutPolicy for SacPolicy<'_> {
    fn act_batch(
        &mut self,
        obs: &[f32],
        _last_action: &[f32],
        hidden: &[f32],
        n: usize,
        rng: &mut Rng,
        action: &mut [f32],
        new_hidden: &mut [f32],
    ) {
        let (a, _) = self.0.act(obs, n, false, rng);
        action.copy_from_slice(&a);
        new_hidden.copy_from_slice(hidden);
    }
}

/// The plain SAC agent's settings for `task`: `mlp_hidden`, `batch_rows`, `target_entropy`,
/// `lr`.
pub fn sac_config(cfg: &MapleConfig, task: Task) -> SacConfig {
    let mut c = SacConfig::new(task.obs_dim(), task.act_dim());
    c.hidden = cfg.mlp_hidden.clone();
    c.batch_size = cfg.batch_rows;
    c.target_entropy = Some(cfg.target_entropy);
    (c.actor_lr, c.critic_lr, c.alpha_lr) = (cfg.lr, cfg.lr, cfg.lr);
    c
}

struct Model<'a> {
    ensemble: &'a Ensemble,
    rcfg: RolloutConfig,
    env_pool: EnvPool,
    starts: RolloutStarts,
    windows: SequenceBatch,
}

/// `mopo`, `mopo-loose` (with a model) and `sac-offline` (without) inside the run driver.
pub struct SacAlgorithm<'a> {
    cfg: MapleConfig,
    bounds: RolloutBounds,
    model: Option<Model<'a>>,
    agent: Sac,
    real: ReplayBuffer,
    imagined: ReplayBuffer,
    part_real: Batch,
    part_model: Batch,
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
        cfg: &MapleConfig,
        scfg: SacConfig,
        model: Option<(&'a Ensemble, RolloutConfig)>,
        bounds: RolloutBounds,
        traj: &Trajectories,
        rng_init: &mut Rng,
    ) -> Result<Self, MapleError> {
        let t = &traj.transitions;
        let (s, a) = (scfg.obs_dim, scfg.act_dim);
        let agent = Sac::new(scfg, rng_init)?;
        let mut real = ReplayBuffer::new(t.len().max(1), s, a);
        for i in 0..t.len() {
            real.push(
                &t.observations[i * s..(i + 1) * s],
                &t.actions[i * a..(i + 1) * a],
                t.rewards[i],
                &t.next_observations[i * s..(i + 1) * s],
                t.terminals[i],
            );
        }
        let model = match model {
            Some((ensemble, rcfg)) => {
                crate::maple::check_dims(rcfg.task, traj, ensemble)?;
                let dims = PoolDims { hidden: 1, ..PoolDims::new(s, a, cfg.horizon) };
                Some(Model {
                    ensemble,
                    rcfg,
                    env_pool: EnvPool::new(traj, dims)?,
                    starts: RolloutStarts::new(dims, cfg.rollout_batch),
                    windows: SequenceBatch::new(dims, cfg.rollout_batch),
                })
            }
            None => None,
        };
        let cap = if model.is_some() { cfg.model_pool_rows * cfg.horizon } else { 1 };
        Ok(SacAlgorithm {
            cfg: cfg.clone(),
            bounds,
            model,
            agent,
            real,
            imagined: ReplayBuffer::new(cap, s, a),
            part_real: Batch::new(cfg.batch_rows, s, a),
            part_model: Batch::new(cfg.batch_rows, s, a),
            batch: Batch::new(cfg.batch_rows, s, a),
        })
    }

    /// The agent.
    pub fn agent(&self) -> &Sac {
        &self.agent
    }
}

impl Algorithm for SacAlgorithm<'_> {
    fn rollouts(&mut self, rngs: &mut RunRngs) -> Result<RolloutStats, MapleError> {
        let Some(m) = self.model.as_mut() else {
            return Ok(RolloutStats::default());
        };
        m.env_pool.sample_starts(&mut rngs.starts, &mut m.starts)?;
        let mut model = EnsembleModel::new(m.ensemble, self.cfg.penalty);
        let stats = rollout(
            &mut SacPolicy(&self.agent),
            &mut model,
            &m.starts,
            &m.rcfg,
            &self.bounds,
            &mut rngs.rollout,
            &mut m.windows,
        )?;
        let (s, a, w) = (self.agent.config().obs_dim, self.agent.config().act_dim, &m.windows);
        for k in 0..stats.rows * self.cfg.horizon {
            if w.valid[k] > 0.0 {
                self.imagined.push(
                    &w.observations[k * s..(k + 1) * s],
                    &w.actions[k * a..(k + 1) * a],
                    w.rewards[k],
                    &w.next_observations[k * s..(k + 1) * s],
                    w.terminals[k] > 0.0,
                );
            }
        }
        Ok(stats)
    }

    fn updates(&mut self, n: usize, rngs: &mut RunRngs) -> Result<UpdateMeans, MapleError> {
        let rows = self.cfg.batch_rows;
        let (s, a) = (self.agent.config().obs_dim, self.agent.config().act_dim);
        let n_real = real_rows(rows, self.cfg.real_ratio);
        let mut sum = UpdateMeans::default();
        for _ in 0..n {
            let nr = if self.imagined.is_empty() { rows } else { n_real };
            self.real.sample(nr, &mut rngs.batch, &mut self.part_real);
            if nr < rows {
                self.imagined.sample(rows - nr, &mut rngs.batch, &mut self.part_model);
            }
            let b = &mut self.batch;
            for r in 0..rows {
                let (src, j) =
                    if r < nr { (&self.part_real, r) } else { (&self.part_model, r - nr) };
                b.obs[r * s..(r + 1) * s].copy_from_slice(&src.obs[j * s..(j + 1) * s]);
                b.act[r * a..(r + 1) * a].copy_from_slice(&src.act[j * a..(j + 1) * a]);
                b.rew[r] = src.rew[j];
                b.next_obs[r * s..(r + 1) * s].copy_from_slice(&src.next_obs[j * s..(j + 1) * s]);
                b.done[r] = src.done[j];
            }
            b.len = rows;
            let m = self.agent.update(b, &mut rngs.update);
            sum.add(&UpdateMeans::from(&m));
        }
        sum.scale(n);
        Ok(sum)
    }

    fn policy(&self) -> crate::eval::Policy<'_> {
        crate::eval::Policy::Plain(&self.agent)
    }

    fn end_epoch(&mut self, _epoch: usize) -> Result<bool, MapleError> {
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

    fn save_agent(&self, path: &Path) -> Result<(), MapleError> {
        Ok(self.agent.save(path)?)
    }

    fn save_state(&self, dir: &Path) -> Result<(), MapleError> {
        self.agent.save_state(&dir.join(AGENT_STATE))?;
        if self.model.is_some() {
            self.imagined.save(&dir.join(MODEL_POOL))?;
        }
        Ok(())
    }

    fn load_state(&mut self, dir: &Path) -> Result<(), MapleError> {
        let agent = Sac::load_state(&dir.join(AGENT_STATE))?;
        if agent.config() != self.agent.config() {
            return Err(MapleError::Mismatch(format!(
                "{}: the saved agent's config differs from the run's",
                dir.display()
            )));
        }
        self.agent = agent;
        if self.model.is_some() {
            self.imagined = ReplayBuffer::load(&dir.join(MODEL_POOL))?;
        }
        Ok(())
    }
}

/// A D4RL dataset kind that MOPO's per-task table has a row for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DatasetKind {
    /// `*-random`.
    Random,
    /// `*-medium`.
    Medium,
    /// `*-medium-replay` (v0 file names: `*_mixed`).
    MediumReplay,
    /// `*-medium-expert`.
    MediumExpert,
}

impl DatasetKind {
    /// All kinds.
    pub const ALL: [DatasetKind; 4] = [
        DatasetKind::Random,
        DatasetKind::Medium,
        DatasetKind::MediumReplay,
        DatasetKind::MediumExpert,
    ];

    /// The D4RL spelling (`medium-replay`).
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::Random => "random",
            DatasetKind::Medium => "medium",
            DatasetKind::MediumReplay => "medium-replay",
            DatasetKind::MediumExpert => "medium-expert",
        }
    }

    /// Parses a kind name (`medium-replay`, `medium_replay`, `mixed`, …).
    pub fn parse(s: &str) -> Option<DatasetKind> {
        match s.to_ascii_lowercase().replace('_', "-").as_str() {
            "random" => Some(DatasetKind::Random),
            "medium" => Some(DatasetKind::Medium),
            "medium-replay" | "mixed" => Some(DatasetKind::MediumReplay),
            "medium-expert" => Some(DatasetKind::MediumExpert),
            _ => None,
        }
    }

    /// The kind in a dataset file or folder name: `hopper-medium-v2.hdf5` → `Medium`,
    /// `walker_mixed.hdf5` → `MediumReplay`, `mujoco/hopper/medium-expert-v0` →
    /// `MediumExpert`. The task prefix and a `-vN` suffix are dropped; anything else
    /// (`full-replay`, `expert`, a custom name) is `None`.
    pub fn from_file_name(path: &Path) -> Option<DatasetKind> {
        let stem = path.file_stem()?.to_str()?.to_ascii_lowercase().replace('_', "-");
        let mut rest = stem.as_str();
        for prefix in
            ["halfcheetah-", "half-cheetah-", "cheetah-", "hopper-", "walker2d-", "walker-"]
        {
            if let Some(r) = rest.strip_prefix(prefix) {
                rest = r;
                break;
            }
        }
        if let Some((head, v)) = rest.rsplit_once("-v")
            && !v.is_empty()
            && v.bytes().all(|b| b.is_ascii_digit())
        {
            rest = head;
        }
        DatasetKind::parse(rest)
    }
}

/// MOPO's per-task rollout horizon `H` and penalty coefficient λ, from the official configs
/// `tianheyu927/mopo` `examples/config/d4rl/<task>_<kind>.py` (commit `3d632fc`; the table
/// is in `docs/ALGORITHM.md`).
pub fn mopo_row(task: maple_env::Task, kind: DatasetKind) -> (usize, f32) {
    use DatasetKind::*;
    use maple_env::Task::*;
    match (task, kind) {
        (Hopper, Random) => (5, 1.0),
        (Hopper, Medium) => (5, 5.0),
        (Hopper, MediumReplay) => (5, 1.0),
        (Hopper, MediumExpert) => (5, 1.0),
        (Walker2d, Random) => (1, 1.0),
        (Walker2d, Medium) => (5, 5.0),
        (Walker2d, MediumReplay) => (1, 1.0),
        (Walker2d, MediumExpert) => (1, 2.0),
        (HalfCheetah, Random) => (5, 0.5),
        (HalfCheetah, Medium) => (1, 1.0),
        (HalfCheetah, MediumReplay) => (5, 1.0),
        (HalfCheetah, MediumExpert) => (5, 5.0),
    }
}

/// MOPO's own settings on `base` (budget, batch, evaluation and networks are kept):
/// `H` and λ from [`mopo_row`], MOPO's penalty (`max_k ‖σ_k‖₂` over all members, reward
/// included, **no clip**: `penalty_clip = f32::MAX`), no reward clip, no state clip, MOPO's
/// termination functions, a fresh elite per sample per step, target entropy −3
/// (`examples/config/d4rl/base.py`). The ensemble (7 members, 5 elites) is the caller's.
pub fn mopo_config(base: &MapleConfig, task: maple_env::Task, kind: DatasetKind) -> MapleConfig {
    let (horizon, lambda) = mopo_row(task, kind);
    MapleConfig {
        horizon,
        lambda,
        penalty_clip: f32::MAX,
        penalty: maple_dynamics::Penalty::MaxStdNorm { members: maple_dynamics::MemberSet::All },
        reward_clip: crate::rollout::RewardClip::None,
        state_clip: false,
        termination: maple_env::termination::Variant::Mopo,
        model_choice: crate::rollout::ModelChoice::PerStep,
        target_entropy: -3.0,
        ..base.clone()
    }
}

/// MOPO's ensemble size (`num_networks = 7`, `num_elites = 5`).
pub const MOPO_MEMBERS: usize = 7;

#[cfg(test)]
mod tests {
    use super::*;
    use maple_env::Task;

    #[test]
    fn dataset_kinds_from_file_names() {
        let k = |p: &str| DatasetKind::from_file_name(Path::new(p));
        assert_eq!(k("data/hopper-medium-v2.hdf5"), Some(DatasetKind::Medium));
        assert_eq!(k("hopper-medium-replay-v2.hdf5"), Some(DatasetKind::MediumReplay));
        assert_eq!(k("walker_mixed.hdf5"), Some(DatasetKind::MediumReplay));
        assert_eq!(k("halfcheetah_medium_expert.hdf5"), Some(DatasetKind::MediumExpert));
        assert_eq!(k("/x/mujoco/hopper/random-v0"), Some(DatasetKind::Random));
        assert_eq!(k("hopper-full-replay-v2.hdf5"), None);
        assert_eq!(k("hopper-expert-v2.hdf5"), None);
        assert_eq!(k("mine.npz"), None);
    }

    #[test]
    fn mopo_rows_and_config() {
        assert_eq!(mopo_row(Task::Hopper, DatasetKind::Medium), (5, 5.0));
        assert_eq!(mopo_row(Task::Walker2d, DatasetKind::MediumExpert), (1, 2.0));
        let c = mopo_config(&MapleConfig::paper(), Task::HalfCheetah, DatasetKind::Random);
        assert_eq!((c.horizon, c.lambda), (5, 0.5));
        assert!(c.validate().is_ok());
        assert!(!c.state_clip);
        assert_eq!(c.reward_clip, crate::rollout::RewardClip::None);
    }
}
