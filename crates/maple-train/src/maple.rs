//! MAPLE (Algorithm 1; §1.1 of `shared/spec/reference-implementations.md`): its settings
//! ([`MapleConfig`], the presets, shared by every algorithm of [`crate::run`]) and what MAPLE
//! does inside the run driver ([`MapleAlgorithm`]): real data in an [`EnvPool`] with per-step
//! hidden states, and per epoch
//! 1. `rollout_batch` model rollouts of `H` steps from starts uniform over the real steps
//!    ([`crate::rollout`]) pushed into the FIFO model pool;
//! 2. `updates_per_epoch` context-SAC updates on mixed batches (`int(rows·real_ratio)` real
//!    rows, the rest model rows);
//! 3. a deterministic evaluation in the real task ([`crate::eval::evaluate`]: recurrent state and previous
//!    action zero at every reset);
//! 4. when `epoch % refresh_every == 0`, both extractors' hidden states of the env pool are
//!    recomputed with the current GRUs (also once before epoch 0, with the initial GRUs).
//!
//! The run directory, metrics, checkpoints, guard and resume are [`crate::run`]'s.

use std::path::{Path, PathBuf};

use maple_agents::context_sac::{ContextSac, ContextSacConfig, ContextSacError, q_target_bounds};
use maple_core::Rng;
use maple_data::Trajectories;
use maple_data::pools::{
    EnvPool, Extractor, PoolDims, PoolError, REFRESH_BATCH_TRAJECTORIES, RolloutStarts,
    SequenceBatch, SequencePool, sample_mixed,
};
use maple_dynamics::{Ensemble, MemberSet, Penalty};
use maple_env::Task;
use maple_env::mujoco::MujocoError;
use maple_env::termination::Variant;
use serde::{Deserialize, Serialize};

use maple_nn::Checkpoint;

use crate::rollout::{
    ContextSacPolicy, EnsembleModel, ModelChoice, RewardClip, RolloutBounds, RolloutConfig,
    RolloutError, RolloutStats, rollout,
};
use crate::run::{Algorithm, RunRngs, UpdateMeans};

/// What can go wrong in a MAPLE run.
#[derive(Debug, thiserror::Error)]
pub enum MapleError {
    /// A configuration field is out of range.
    #[error("invalid MAPLE config: {field} = {value}: {why}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
        /// What a valid value is.
        why: &'static str,
    },
    /// A setting from a file or an override names no field of the config, or has a value of
    /// the wrong type ([`crate::config::with_settings`]).
    #[error("{reason}")]
    Setting {
        /// The dotted key (empty when the whole text is wrong).
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// The data, the ensemble and the environment disagree.
    #[error("inputs do not fit together: {0}")]
    Mismatch(String),
    /// A pool refused a setting or a batch.
    #[error(transparent)]
    Pool(#[from] PoolError),
    /// The agent refused its config or a batch.
    #[error(transparent)]
    Agent(#[from] ContextSacError),
    /// The plain SAC agent (MOPO) refused its config.
    #[error(transparent)]
    Sac(#[from] maple_agents::sac::SacError),
    /// A rollout failed.
    #[error(transparent)]
    Rollout(#[from] RolloutError),
    /// The evaluation environment could not be built.
    #[error(transparent)]
    Mujoco(#[from] MujocoError),
    /// A run-directory file could not be written.
    #[error("writing {path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The divergence guard stopped the run ([`crate::run::check_updates`]); the checkpoints
    /// on disk are from before this epoch.
    #[error(
        "training diverged at epoch {epoch}: {metric} = {value} ({why}); the run stopped and \
         the last good checkpoint in checkpoints/ is untouched"
    )]
    Diverged {
        /// The 0-based epoch.
        epoch: usize,
        /// Which metric (a `metrics.csv` column, or `parameter <tensor>`).
        metric: String,
        /// Its value.
        value: f64,
        /// What is wrong with it.
        why: String,
    },
}

/// Which reference the constants follow (`shared/spec/design.md`, "Presets").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// The paper's appendix: penalty clip 40, one dynamics member per rollout trajectory.
    #[default]
    Paper,
    /// The official code: clip 20, a fresh elite per sample per step.
    Official,
}

/// Every setting of a MAPLE run (defaults: [`MapleConfig::paper`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapleConfig {
    /// The preset these values started from.
    pub preset: Preset,
    /// Epochs. Reference: 1000 (halfcheetah-medium-expert 2000).
    pub epochs: usize,
    /// SAC updates per epoch. Reference: 1000.
    pub updates_per_epoch: usize,
    /// Model rollouts started per epoch. Reference: 50,000.
    pub rollout_batch: usize,
    /// Rollout horizon `H` (also the window length of both pools). Reference: 10.
    pub horizon: usize,
    /// Penalty coefficient λ. Reference: 0.25.
    pub lambda: f32,
    /// Clip of the penalty `U` (paper 40, official 20).
    pub penalty_clip: f32,
    /// The penalty `U(s, a)`. Default: max std norm over all members (official).
    pub penalty: Penalty,
    /// Model-pool capacity in windows (FIFO). Reference: 250,000.
    pub model_pool_rows: usize,
    /// Fraction of real rows in a batch, in `[0, 1]`. Reference: 0.05.
    pub real_ratio: f64,
    /// Windows per SAC batch. Reference: 256.
    pub batch_rows: usize,
    /// Refresh the env pool's hidden states when `epoch % refresh_every == 0`. Reference: 4.
    pub refresh_every: usize,
    /// Deterministic evaluation episodes per epoch (0 = no evaluation). Reference: 10.
    pub eval_episodes: usize,
    /// Evaluate after every this many epochs and after the last (other rows have NaN `eval/*`).
    /// Reference: 1 (every epoch).
    #[serde(default = "default_eval_every")]
    pub eval_every: usize,
    /// Step cap of an evaluation episode. Reference: 1000.
    pub eval_max_steps: usize,
    /// Dynamics member per trajectory (paper) or per step (official).
    pub model_choice: ModelChoice,
    /// The model-reward clip.
    pub reward_clip: RewardClip,
    /// The termination rule of model rollouts.
    pub termination: Variant,
    /// Clip imagined states to the widened data range (MAPLE, both codes); MOPO does not.
    #[serde(default = "yes")]
    pub state_clip: bool,
    /// GRU width of both extractors. Reference: 128.
    pub rnn_hidden: usize,
    /// Hidden widths of the actor and of each critic. Reference: `[256, 256]`.
    pub mlp_hidden: Vec<usize>,
    /// Target entropy H̄. Official: −3 on every task.
    pub target_entropy: f32,
    /// Keep the policy extractor at its initialisation (reproduces the official code's bug).
    pub freeze_policy_extractor: bool,
    /// The run's seed (split as in [`crate::run`]'s docs).
    pub seed: u64,
    /// Write a resume checkpoint every this many epochs (and after the last; 0 = only after
    /// the last). Default 10.
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: usize,
    /// Adam learning rate of the actor, the critics and α (both agents). Reference: 3e-4.
    #[serde(default = "default_lr")]
    pub lr: f32,
    /// Divergence bound on `|train/q1_mean|` and `|train/target_q_mean|`. Default 1e6: with
    /// γ = 0.99 a Q of 1e6 needs per-step rewards near 1e4, far beyond any D4RL locomotion
    /// reward (≤ 10) minus its penalty (λ·clip ≤ 200).
    #[serde(default = "default_q_abs_limit")]
    pub q_abs_limit: f64,
}

fn default_checkpoint_every() -> usize {
    10
}

fn default_eval_every() -> usize {
    1
}

fn default_lr() -> f32 {
    3e-4
}

fn default_q_abs_limit() -> f64 {
    1e6
}

fn yes() -> bool {
    true
}

impl Default for MapleConfig {
    fn default() -> Self {
        MapleConfig::paper()
    }
}

impl MapleConfig {
    /// The paper preset: clip 40, a member per trajectory, the penalty over the elites, the
    /// two-sided state bound of D.2; the rest as the official code.
    pub fn paper() -> Self {
        MapleConfig {
            preset: Preset::Paper,
            epochs: 1000,
            updates_per_epoch: 1000,
            rollout_batch: 50_000,
            horizon: 10,
            lambda: 0.25,
            penalty_clip: 40.0,
            // Appendix E: 20 models are trained and "the 14 selected models" learn the policy.
            penalty: Penalty::MaxStdNorm { members: MemberSet::Elites },
            model_pool_rows: maple_data::pools::MODEL_POOL_ROWS,
            real_ratio: 0.05,
            batch_rows: 256,
            refresh_every: 4,
            eval_episodes: 10,
            eval_every: default_eval_every(),
            eval_max_steps: 1000,
            model_choice: ModelChoice::PerTrajectory,
            reward_clip: RewardClip::Official { lower_scale: 1.0 },
            // D.2: truncate outside [−100, 100], two-sided for every task.
            termination: Variant::Paper,
            state_clip: true,
            rnn_hidden: 128,
            mlp_hidden: vec![256, 256],
            target_entropy: -3.0,
            freeze_policy_extractor: false,
            seed: 88,
            checkpoint_every: default_checkpoint_every(),
            lr: default_lr(),
            q_abs_limit: default_q_abs_limit(),
        }
    }

    /// The official preset: clip 20, a fresh elite per step, the penalty over all 20 members
    /// and the official termination test (Hopper's bound one-sided).
    pub fn official() -> Self {
        MapleConfig {
            preset: Preset::Official,
            penalty_clip: 20.0,
            model_choice: ModelChoice::PerStep,
            penalty: Penalty::MaxStdNorm { members: MemberSet::All },
            termination: Variant::MapleOfficial,
            ..MapleConfig::paper()
        }
    }

    /// The preset's defaults.
    pub fn from_preset(p: Preset) -> Self {
        match p {
            Preset::Paper => MapleConfig::paper(),
            Preset::Official => MapleConfig::official(),
        }
    }

    /// A reduced budget for smoke runs on a laptop: 2 epochs × 50 updates, 1000 rollouts into
    /// a 10,000-window pool, 64-wide GRUs and `[64, 64]` MLPs, 2 evaluation episodes of at most
    /// 200 steps. Every other setting (penalty, clips, mixing, refresh) is kept.
    pub fn reduced(self) -> Self {
        MapleConfig {
            epochs: 2,
            updates_per_epoch: 50,
            rollout_batch: 1000,
            model_pool_rows: 10_000,
            rnn_hidden: 64,
            mlp_hidden: vec![64, 64],
            eval_episodes: 2,
            eval_max_steps: 200,
            ..self
        }
    }

    /// Checks every field; the message says what a valid value is.
    pub fn validate(&self) -> Result<(), MapleError> {
        let bad = |field, value: String, why| Err(MapleError::Config { field, value, why });
        for (f, v) in [
            ("epochs", self.epochs),
            ("updates_per_epoch", self.updates_per_epoch),
            ("rollout_batch", self.rollout_batch),
            ("horizon", self.horizon),
            ("model_pool_rows", self.model_pool_rows),
            ("batch_rows", self.batch_rows),
            ("refresh_every", self.refresh_every),
            ("eval_max_steps", self.eval_max_steps),
            ("eval_every", self.eval_every),
            ("rnn_hidden", self.rnn_hidden),
        ] {
            if v == 0 {
                return bad(f, "0".into(), "must be positive");
            }
        }
        if !(0.0..=1.0).contains(&self.real_ratio) {
            return bad("real_ratio", self.real_ratio.to_string(), "must lie in [0, 1]");
        }
        if !(self.lambda.is_finite() && self.lambda >= 0.0) {
            return bad("lambda", self.lambda.to_string(), "must be finite and >= 0");
        }
        if !(self.penalty_clip.is_finite() && self.penalty_clip > 0.0) {
            return bad("penalty_clip", self.penalty_clip.to_string(), "must be finite and > 0");
        }
        if self.mlp_hidden.is_empty() || self.mlp_hidden.contains(&0) {
            return bad(
                "mlp_hidden",
                format!("{:?}", self.mlp_hidden),
                "need at least one positive width",
            );
        }
        if self.rollout_batch > self.model_pool_rows {
            return bad(
                "rollout_batch",
                self.rollout_batch.to_string(),
                "must not exceed model_pool_rows (one epoch's rollouts would overwrite themselves)",
            );
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("lr", self.lr.to_string(), "must be finite and > 0");
        }
        if self.q_abs_limit.is_nan() || self.q_abs_limit <= 0.0 {
            return bad("q_abs_limit", self.q_abs_limit.to_string(), "must be positive");
        }
        if !self.target_entropy.is_finite() {
            return bad("target_entropy", self.target_entropy.to_string(), "must be finite");
        }
        Ok(())
    }

    /// The rollout settings for `task`.
    pub fn rollout_config(&self, task: Task) -> RolloutConfig {
        RolloutConfig {
            task,
            termination: self.termination,
            horizon: self.horizon,
            lambda: self.lambda,
            penalty_clip: self.penalty_clip,
            model_choice: self.model_choice,
            reward_clip: self.reward_clip,
        }
    }

    /// The agent's settings for `task` given the data's reward range (the Q-target clip of
    /// §1.7 uses the same lower bound as the reward clip).
    pub fn agent_config(&self, task: Task, bounds: &RolloutBounds) -> ContextSacConfig {
        let mut c = ContextSacConfig::new(task.obs_dim(), task.act_dim());
        c.rnn_hidden = self.rnn_hidden;
        c.actor_hidden = self.mlp_hidden.clone();
        c.critic_hidden = self.mlp_hidden.clone();
        c.batch_rows = self.batch_rows;
        c.horizon = self.horizon;
        c.target_entropy = self.target_entropy;
        c.freeze_policy_extractor = self.freeze_policy_extractor;
        (c.actor_lr, c.critic_lr, c.alpha_lr) = (self.lr, self.lr, self.lr);
        let b = match self.reward_clip {
            RewardClip::Official { lower_scale } => lower_scale,
            _ => 1.0,
        };
        c.q_target_bounds = Some(q_target_bounds(
            bounds.reward_min,
            bounds.reward_max,
            self.penalty_clip,
            self.lambda,
            b,
            c.gamma,
        ));
        c
    }
}

/// The task's `(S, A)`, after checking that the data have them.
pub(crate) fn check_data_dims(
    task: Task,
    traj: &Trajectories,
) -> Result<(usize, usize), MapleError> {
    let (s, a) = (task.obs_dim(), task.act_dim());
    let t = &traj.transitions;
    if (t.obs_dim, t.act_dim) != (s, a) {
        return Err(MapleError::Mismatch(format!(
            "{} needs S = {s}, A = {a}; data has ({}, {})",
            task.name(),
            t.obs_dim,
            t.act_dim
        )));
    }
    Ok((s, a))
}

/// The task's `(S, A)`, after checking that the data and the ensemble have the same dims.
pub(crate) fn check_dims(
    task: Task,
    traj: &Trajectories,
    ensemble: &Ensemble,
) -> Result<(usize, usize), MapleError> {
    let (s, a) = (task.obs_dim(), task.act_dim());
    let t = &traj.transitions;
    if (t.obs_dim, t.act_dim) != (s, a) || (ensemble.obs_dim(), ensemble.act_dim()) != (s, a) {
        return Err(MapleError::Mismatch(format!(
            "{} needs S = {s}, A = {a}; data has ({}, {}), ensemble ({}, {})",
            task.name(),
            t.obs_dim,
            t.act_dim,
            ensemble.obs_dim(),
            ensemble.act_dim()
        )));
    }
    Ok((s, a))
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
    cfg: MapleConfig,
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
        cfg: &MapleConfig,
        acfg: ContextSacConfig,
        rcfg: RolloutConfig,
        bounds: RolloutBounds,
        traj: &Trajectories,
        ensemble: &'a Ensemble,
        rng_init: &mut Rng,
    ) -> Result<Self, MapleError> {
        let (s, a) = check_dims(rcfg.task, traj, ensemble)?;
        let agent = ContextSac::new(acfg, rng_init)?;
        let dims = PoolDims { hidden: cfg.rnn_hidden, ..PoolDims::new(s, a, cfg.horizon) };
        let mut m = MapleAlgorithm {
            cfg: cfg.clone(),
            rcfg,
            bounds,
            ensemble,
            agent,
            env_pool: EnvPool::new(traj, dims)?,
            model_pool: SequencePool::new(dims, cfg.model_pool_rows)?,
            starts: RolloutStarts::new(dims, cfg.rollout_batch),
            windows: SequenceBatch::new(dims, cfg.rollout_batch),
            batch: SequenceBatch::new(dims, cfg.batch_rows),
        };
        m.refresh()?;
        Ok(m)
    }

    /// The agent.
    pub fn agent(&self) -> &ContextSac {
        &self.agent
    }

    /// Both extractors' hidden states of the env pool, recomputed with the current GRUs.
    fn refresh(&mut self) -> Result<(), MapleError> {
        for which in [Extractor::Policy, Extractor::Value] {
            let mut enc = self.agent.encoder(which);
            self.env_pool.refresh_hidden(which, REFRESH_BATCH_TRAJECTORIES, &mut enc)?;
        }
        Ok(())
    }
}

impl Algorithm for MapleAlgorithm<'_> {
    fn rollouts(&mut self, rngs: &mut RunRngs) -> Result<RolloutStats, MapleError> {
        self.env_pool.sample_starts(&mut rngs.starts, &mut self.starts)?;
        let mut policy = ContextSacPolicy::new(&self.agent);
        let mut model = EnsembleModel::new(self.ensemble, self.cfg.penalty);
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

    fn updates(&mut self, n: usize, rngs: &mut RunRngs) -> Result<UpdateMeans, MapleError> {
        let mut sum = UpdateMeans { target_q_mean: Some(0.0), ..UpdateMeans::default() };
        for _ in 0..n {
            sample_mixed(
                &self.env_pool,
                &self.model_pool,
                self.cfg.batch_rows,
                self.cfg.real_ratio,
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

    fn end_epoch(&mut self, epoch: usize) -> Result<bool, MapleError> {
        let refresh = epoch.is_multiple_of(self.cfg.refresh_every);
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

    fn save_agent(&self, path: &Path) -> Result<(), MapleError> {
        Ok(self.agent.save(path)?)
    }

    fn save_state(&self, dir: &Path) -> Result<(), MapleError> {
        self.agent.save_state(&dir.join(AGENT_STATE))?;
        self.model_pool.save(&dir.join(MODEL_POOL))?;
        self.env_pool.save_hidden(&dir.join(ENV_POOL_HIDDEN))?;
        Ok(())
    }

    fn load_state(&mut self, dir: &Path) -> Result<(), MapleError> {
        let agent = ContextSac::load_state(&dir.join(AGENT_STATE))?;
        if agent.config() != self.agent.config() {
            return Err(MapleError::Mismatch(format!(
                "{}: the saved agent's config differs from the run's",
                dir.display()
            )));
        }
        self.agent = agent;
        self.model_pool = SequencePool::load(&dir.join(MODEL_POOL))?;
        self.env_pool.load_hidden(&dir.join(ENV_POOL_HIDDEN))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_and_validation() {
        let p = MapleConfig::paper();
        assert_eq!((p.penalty_clip, p.model_choice), (40.0, ModelChoice::PerTrajectory));
        assert_eq!((p.updates_per_epoch, p.rollout_batch, p.horizon), (1000, 50_000, 10));
        assert_eq!(
            (p.lambda, p.model_pool_rows, p.real_ratio, p.refresh_every),
            (0.25, 250_000, 0.05, 4)
        );
        assert_eq!(p.eval_episodes, 10);
        let o = MapleConfig::official();
        assert_eq!((o.penalty_clip, o.model_choice), (20.0, ModelChoice::PerStep));
        assert!(p.validate().is_ok() && o.validate().is_ok());
        assert!(p.clone().reduced().validate().is_ok());
        let field = |c: MapleConfig| match c.validate() {
            Err(MapleError::Config { field, .. }) => field,
            other => panic!("expected a config error, got {other:?}"),
        };
        assert_eq!(field(MapleConfig { real_ratio: 1.5, ..p.clone() }), "real_ratio");
        assert_eq!(field(MapleConfig { real_ratio: -0.1, ..p.clone() }), "real_ratio");
        assert_eq!(field(MapleConfig { horizon: 0, ..p.clone() }), "horizon");
        assert_eq!(field(MapleConfig { epochs: 0, ..p.clone() }), "epochs");
        assert_eq!(field(MapleConfig { penalty_clip: f32::NAN, ..p.clone() }), "penalty_clip");
        assert_eq!(field(MapleConfig { mlp_hidden: vec![], ..p.clone() }), "mlp_hidden");
        assert_eq!(field(MapleConfig { rollout_batch: 300_000, ..p.clone() }), "rollout_batch");
        let msg = MapleConfig { real_ratio: 2.0, ..p }.validate().unwrap_err().to_string();
        assert!(msg.contains("real_ratio") && msg.contains("[0, 1]"), "{msg}");
    }
}
