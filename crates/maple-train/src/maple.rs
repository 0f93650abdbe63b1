//! MAPLE's training loop (Algorithm 1; §1.1 of `shared/spec/reference-implementations.md`):
//! real data in an [`EnvPool`] with per-step hidden states, a fitted dynamics ensemble, and per
//! epoch:
//! 1. `rollout_batch` model rollouts of `H` steps from starts uniform over the real steps
//!    ([`crate::rollout`]) pushed into the FIFO model pool;
//! 2. `updates_per_epoch` context-SAC updates on mixed batches (`int(rows·real_ratio)` real
//!    rows, the rest model rows);
//! 3. a deterministic evaluation in the real MuJoCo task (recurrent state and previous action
//!    zero at every reset) and its D4RL-normalised score;
//! 4. when `epoch % refresh_every == 0`, both extractors' hidden states of the env pool are
//!    recomputed with the current GRUs (also once before epoch 0, with the initial GRUs);
//! 5. one row of `metrics.csv`.
//!
//! The run directory ([`train`]): `config.toml` (the resolved [`ResolvedConfig`]: this config,
//! the agent's and the rollout's, the data bounds), `metrics.csv` (rewritten atomically after
//! every epoch; column names in [`METRIC_COLUMNS`]), and at the end
//! `checkpoints/agent.safetensors` (atomic) with a JSON sidecar `checkpoints/agent.json`.
//!
//! Seed split (`Rng::new(seed)`, one stream per purpose): `fork(1)` agent initialisation,
//! `fork(2)` rollout start draws, `fork(3)` rollout noise (actions, members, model samples),
//! `fork(4)` batch row draws, `fork(5)` update noise, `fork(6)` evaluation resets (episode `e`
//! of epoch `k` resets from `fork(6).fork(k).fork(e)`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use maple_agents::context_sac::{ContextSac, ContextSacConfig, ContextSacError, q_target_bounds};
use maple_core::Rng;
use maple_data::pools::{
    EnvPool, Extractor, PoolDims, PoolError, REFRESH_BATCH_TRAJECTORIES, RolloutStarts,
    SequenceBatch, SequencePool, sample_mixed,
};
use maple_data::{Trajectories, normalized_score};
use maple_dynamics::{Ensemble, MemberSet, Penalty};
use maple_env::mujoco::{MujocoConfig, MujocoError, VecEnv};
use maple_env::termination::Variant;
use maple_env::{Env, Task};
use serde::{Deserialize, Serialize};

use crate::rollout::{
    ContextSacPolicy, EnsembleModel, ModelChoice, RewardClip, RolloutBounds, RolloutConfig,
    RolloutError, RolloutStats, rollout,
};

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
    /// A metric went non-finite (divergence guard).
    #[error("training diverged at epoch {epoch}: {what} is not finite")]
    Diverged {
        /// The epoch.
        epoch: usize,
        /// Which metric.
        what: &'static str,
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
    /// The run's seed (split as in the module docs).
    pub seed: u64,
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
    /// The paper preset: clip 40, a member per trajectory, the rest as the official code.
    pub fn paper() -> Self {
        MapleConfig {
            preset: Preset::Paper,
            epochs: 1000,
            updates_per_epoch: 1000,
            rollout_batch: 50_000,
            horizon: 10,
            lambda: 0.25,
            penalty_clip: 40.0,
            penalty: Penalty::MaxStdNorm { members: MemberSet::All },
            model_pool_rows: maple_data::pools::MODEL_POOL_ROWS,
            real_ratio: 0.05,
            batch_rows: 256,
            refresh_every: 4,
            eval_episodes: 10,
            eval_max_steps: 1000,
            model_choice: ModelChoice::PerTrajectory,
            reward_clip: RewardClip::Official { lower_scale: 1.0 },
            termination: Variant::MapleOfficial,
            state_clip: true,
            rnn_hidden: 128,
            mlp_hidden: vec![256, 256],
            target_entropy: -3.0,
            freeze_policy_extractor: false,
            seed: 88,
        }
    }

    /// The official preset: clip 20, a fresh elite per step.
    pub fn official() -> Self {
        MapleConfig {
            preset: Preset::Official,
            penalty_clip: 20.0,
            model_choice: ModelChoice::PerStep,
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

/// What `config.toml` holds: everything a run was started with, resolved.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResolvedConfig {
    /// The algorithm (`maple`).
    pub algo: String,
    /// The task.
    pub task: Task,
    /// Where the data came from (as given by the caller).
    pub dataset: String,
    /// The loop's settings.
    pub maple: MapleConfig,
    /// The rollout settings derived from them.
    pub rollout: RolloutConfig,
    /// The agent's settings derived from them.
    pub agent: ContextSacConfig,
    /// The data-derived clip ranges.
    pub bounds: RolloutBounds,
    /// The evaluation environment.
    pub env: MujocoConfig,
}

/// The columns of `metrics.csv`, in order (stable names).
pub const METRIC_COLUMNS: [&str; 25] = [
    "epoch",
    "updates",
    "time/epoch_secs",
    "rollout/rows",
    "rollout/valid_steps",
    "rollout/terminated_frac",
    "rollout/mean_length",
    "rollout/penalty_mean",
    "rollout/penalty_max",
    "rollout/reward_raw_mean",
    "rollout/reward_mean",
    "rollout/state_clipped",
    "model_pool/rows",
    "train/qf1_loss",
    "train/qf2_loss",
    "train/q1_mean",
    "train/target_q_mean",
    "train/actor_loss",
    "train/alpha",
    "train/alpha_loss",
    "train/entropy",
    "eval/return_mean",
    "eval/return_std",
    "eval/length_mean",
    "eval/normalized_score",
];

/// One epoch's metrics (a `metrics.csv` row).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    /// The epoch (from 0).
    pub epoch: usize,
    /// Total SAC updates so far.
    pub updates: u64,
    /// Wall seconds of this epoch.
    pub epoch_secs: f64,
    /// This epoch's rollouts.
    pub rollout: RolloutStats,
    /// Windows in the model pool after the rollouts.
    pub model_pool_rows: usize,
    /// Means over this epoch's updates: qf1, qf2, q1, target, actor, alpha, alpha loss,
    /// entropy.
    pub train: [f64; 8],
    /// Mean evaluation return (NaN without evaluation).
    pub eval_return_mean: f64,
    /// Its population std.
    pub eval_return_std: f64,
    /// Mean evaluation episode length.
    pub eval_length_mean: f64,
    /// D4RL-normalised score of the mean return (×100).
    pub eval_normalized_score: f64,
    /// Whether the env pool's hidden states were refreshed after this epoch.
    pub refreshed: bool,
}

impl EpochMetrics {
    pub(crate) fn csv_row(&self) -> String {
        let r = &self.rollout;
        let rows = r.rows.max(1) as f64;
        let mut v: Vec<String> = vec![
            self.epoch.to_string(),
            self.updates.to_string(),
            format!("{:.3}", self.epoch_secs),
            r.rows.to_string(),
            r.valid_steps.to_string(),
            (r.terminated as f64 / rows).to_string(),
            (r.valid_steps as f64 / rows).to_string(),
            r.penalty_mean.to_string(),
            r.penalty_max.to_string(),
            r.reward_raw_mean.to_string(),
            r.reward_mean.to_string(),
            r.state_clipped.to_string(),
            self.model_pool_rows.to_string(),
        ];
        v.extend(self.train.iter().map(|x| x.to_string()));
        v.extend([
            self.eval_return_mean.to_string(),
            self.eval_return_std.to_string(),
            self.eval_length_mean.to_string(),
            self.eval_normalized_score.to_string(),
        ]);
        v.join(",")
    }
}

/// Progress hooks of [`train`].
pub trait MapleObserver {
    /// After every epoch.
    fn on_epoch(&mut self, _m: &EpochMetrics, _cfg: &MapleConfig) {}
}

/// An observer that does nothing.
pub struct Quiet;
impl MapleObserver for Quiet {}

/// What a finished run returns.
#[derive(Debug)]
pub struct MapleOutcome {
    /// The trained agent.
    pub agent: ContextSac,
    /// Every epoch's metrics.
    pub epochs: Vec<EpochMetrics>,
    /// The run directory.
    pub run_dir: PathBuf,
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

pub(crate) fn io_err(path: &Path, e: impl std::fmt::Display) -> MapleError {
    MapleError::Io { path: path.to_path_buf(), reason: e.to_string() }
}

pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), MapleError> {
    maple_core::atomic_write(path, bytes).map_err(|e| io_err(path, e))
}

/// Deterministic evaluation of `agent` on `episodes` episodes of at most `max_steps` steps:
/// `tanh(μ)` actions, hidden state and previous action zero at every reset, carried step to
/// step; episode `e` resets from `rng.fork(e)`. Returns `(returns, lengths)`.
pub fn evaluate(
    agent: &ContextSac,
    venv: &mut VecEnv,
    episodes: usize,
    max_steps: usize,
    rng: &Rng,
) -> (Vec<f64>, Vec<usize>) {
    let c = agent.config();
    let (s, a, d) = (c.obs_dim, c.act_dim, c.rnn_hidden);
    let mut returns = vec![0.0; episodes];
    let mut lengths = vec![0usize; episodes];
    let k_max = venv.len().max(1);
    let mut sc = agent.act_scratch(k_max);
    let mut noise = Rng::new(0); // deterministic acting draws nothing
    let mut next = 0;
    while next < episodes {
        let k = k_max.min(episodes - next);
        let mut obs: Vec<Vec<f32>> = Vec::with_capacity(k);
        for (i, env) in venv.envs_mut()[..k].iter_mut().enumerate() {
            obs.push(env.reset(&mut rng.fork((next + i) as u64)));
        }
        let mut last = vec![0.0f32; k * a];
        let mut hid = vec![0.0f32; k * d];
        let mut live: Vec<usize> = (0..k).collect();
        let (mut xo, mut xl, mut xh) = (Vec::new(), Vec::new(), Vec::new());
        let mut act = vec![0.0f32; k * a];
        let mut nh = vec![0.0f32; k * d];
        while !live.is_empty() {
            let m = live.len();
            xo.clear();
            xl.clear();
            xh.clear();
            for &i in &live {
                xo.extend_from_slice(&obs[i]);
                xl.extend_from_slice(&last[i * a..(i + 1) * a]);
                xh.extend_from_slice(&hid[i * d..(i + 1) * d]);
            }
            debug_assert_eq!(xo.len(), m * s);
            agent.act_into(
                &xo,
                &xl,
                &xh,
                m,
                true,
                &mut noise,
                &mut sc,
                &mut act[..m * a],
                &mut nh[..m * d],
            );
            let results = venv.step_some(&live, &act[..m * a]);
            let mut still = Vec::with_capacity(m);
            for (j, (&i, r)) in live.iter().zip(results).enumerate() {
                returns[next + i] += r.reward;
                lengths[next + i] += 1;
                last[i * a..(i + 1) * a].copy_from_slice(&act[j * a..(j + 1) * a]);
                hid[i * d..(i + 1) * d].copy_from_slice(&nh[j * d..(j + 1) * d]);
                if !r.done() && lengths[next + i] < max_steps {
                    still.push(i);
                }
                obs[i] = r.obs;
            }
            live = still;
        }
        next += k;
    }
    (returns, lengths)
}

/// Runs MAPLE: `traj` are the segmented real trajectories, `ensemble` the fitted dynamics on
/// the same data, `env` the evaluation task; writes the run directory `run_dir` (see the
/// module docs). `dataset` only labels `config.toml`.
pub fn train(
    cfg: &MapleConfig,
    traj: &Trajectories,
    ensemble: &Ensemble,
    env: &MujocoConfig,
    dataset: &str,
    run_dir: &Path,
    observer: &mut dyn MapleObserver,
) -> Result<MapleOutcome, MapleError> {
    cfg.validate()?;
    let task = env.task;
    let (s, a) = check_dims(task, traj, ensemble)?;
    let t = &traj.transitions;
    std::fs::create_dir_all(run_dir.join("checkpoints")).map_err(|e| io_err(run_dir, e))?;

    let root = Rng::new(cfg.seed);
    let mut rng_init = root.fork(1);
    let mut rng_starts = root.fork(2);
    let mut rng_roll = root.fork(3);
    let mut rng_batch = root.fork(4);
    let mut rng_update = root.fork(5);
    let rng_eval = root.fork(6);

    let bounds = RolloutBounds::from_transitions(t);
    let rcfg = cfg.rollout_config(task);
    let acfg = cfg.agent_config(task, &bounds);
    let resolved = ResolvedConfig {
        algo: "maple".into(),
        task,
        dataset: dataset.into(),
        maple: cfg.clone(),
        rollout: rcfg,
        agent: acfg.clone(),
        bounds: bounds.clone(),
        env: env.clone(),
    };
    let cfg_path = run_dir.join("config.toml");
    let text = toml::to_string(&resolved).map_err(|e| io_err(&cfg_path, e))?;
    write_atomic(&cfg_path, text.as_bytes())?;

    let mut agent = ContextSac::new(acfg, &mut rng_init)?;
    let dims = PoolDims { hidden: cfg.rnn_hidden, ..PoolDims::new(s, a, cfg.horizon) };
    let mut env_pool = EnvPool::new(traj, dims)?;
    let mut model_pool = SequencePool::new(dims, cfg.model_pool_rows)?;
    let mut starts = RolloutStarts::new(dims, cfg.rollout_batch);
    let mut windows = SequenceBatch::new(dims, cfg.rollout_batch);
    let mut batch = SequenceBatch::new(dims, cfg.batch_rows);
    let mut venv = if cfg.eval_episodes > 0 {
        Some(VecEnv::new(env, cfg.eval_episodes.min(10))?)
    } else {
        None
    };
    let (ref_min, ref_max) =
        maple_data::Task::from_name(task.name()).map(|t| t.d4rl_ref_scores()).unwrap_or((0.0, 1.0));

    let refresh = |agent: &ContextSac, pool: &mut EnvPool| -> Result<(), MapleError> {
        for which in [Extractor::Policy, Extractor::Value] {
            let mut enc = agent.encoder(which);
            pool.refresh_hidden(which, REFRESH_BATCH_TRAJECTORIES, &mut enc)?;
        }
        Ok(())
    };
    // The initial states, inferred with the untrained GRUs (as the reference does).
    refresh(&agent, &mut env_pool)?;

    let metrics_path = run_dir.join("metrics.csv");
    let mut csv = METRIC_COLUMNS.join(",");
    csv.push('\n');
    let mut epochs = Vec::with_capacity(cfg.epochs);
    for epoch in 0..cfg.epochs {
        let t0 = Instant::now();
        // 1. Rollouts.
        env_pool.sample_starts(&mut rng_starts, &mut starts)?;
        let stats = {
            let mut policy = ContextSacPolicy::new(&agent);
            let mut model = EnsembleModel::new(ensemble, cfg.penalty);
            rollout(&mut policy, &mut model, &starts, &rcfg, &bounds, &mut rng_roll, &mut windows)?
        };
        model_pool.push(&windows)?;
        // 2. Updates.
        let mut train = [0.0f64; 8];
        for _ in 0..cfg.updates_per_epoch {
            sample_mixed(
                &env_pool,
                &model_pool,
                cfg.batch_rows,
                cfg.real_ratio,
                &mut rng_batch,
                &mut batch,
            )?;
            let m = agent.update(&batch, &mut rng_update)?;
            for (acc, v) in train.iter_mut().zip([
                m.qf1_loss,
                m.qf2_loss,
                m.q1_mean,
                m.target_q_mean,
                m.actor_loss,
                m.alpha,
                m.alpha_loss,
                m.entropy,
            ]) {
                *acc += v as f64;
            }
        }
        train.iter_mut().for_each(|x| *x /= cfg.updates_per_epoch as f64);
        if train.iter().any(|x| !x.is_finite()) {
            return Err(MapleError::Diverged { epoch, what: "a training loss" });
        }
        // 3. Evaluation.
        let (mut ret_mean, mut ret_std, mut len_mean, mut score) =
            (f64::NAN, f64::NAN, f64::NAN, f64::NAN);
        if let Some(v) = venv.as_mut() {
            let (rets, lens) = evaluate(
                &agent,
                v,
                cfg.eval_episodes,
                cfg.eval_max_steps,
                &rng_eval.fork(epoch as u64),
            );
            let n = rets.len() as f64;
            ret_mean = rets.iter().sum::<f64>() / n;
            ret_std = (rets.iter().map(|r| (r - ret_mean).powi(2)).sum::<f64>() / n).sqrt();
            len_mean = lens.iter().sum::<usize>() as f64 / n;
            score = normalized_score(ret_mean, ref_min, ref_max);
        }
        // 4. Hidden refresh.
        let refreshed = epoch % cfg.refresh_every == 0;
        if refreshed {
            refresh(&agent, &mut env_pool)?;
        }
        // 5. Metrics.
        let m = EpochMetrics {
            epoch,
            updates: agent.updates(),
            epoch_secs: t0.elapsed().as_secs_f64(),
            rollout: stats,
            model_pool_rows: model_pool.len(),
            train,
            eval_return_mean: ret_mean,
            eval_return_std: ret_std,
            eval_length_mean: len_mean,
            eval_normalized_score: score,
            refreshed,
        };
        csv.push_str(&m.csv_row());
        csv.push('\n');
        write_atomic(&metrics_path, csv.as_bytes())?;
        observer.on_epoch(&m, cfg);
        epochs.push(m);
    }

    let ck = run_dir.join("checkpoints/agent.safetensors");
    agent.save(&ck)?;
    let last = epochs.last();
    let sidecar = serde_json::json!({
        "algo": "maple",
        "epochs": cfg.epochs,
        "updates": agent.updates(),
        "seed": cfg.seed,
        "eval/normalized_score": last.map(|m| m.eval_normalized_score).filter(|x| x.is_finite()),
        "eval/return_mean": last.map(|m| m.eval_return_mean).filter(|x| x.is_finite()),
    });
    let side = run_dir.join("checkpoints/agent.json");
    write_atomic(&side, serde_json::to_string_pretty(&sidecar).unwrap_or_default().as_bytes())?;
    Ok(MapleOutcome { agent, epochs, run_dir: run_dir.to_path_buf() })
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

    #[test]
    fn resolved_config_round_trips_through_toml() {
        let cfg = MapleConfig::official().reduced();
        let task = Task::Hopper;
        let bounds = RolloutBounds::unbounded(11, -1.0, 3.0);
        let bounds =
            RolloutBounds { state_min: vec![-100.0; 11], state_max: vec![100.0; 11], ..bounds };
        let r = ResolvedConfig {
            algo: "maple".into(),
            task,
            dataset: "x.hdf5".into(),
            rollout: cfg.rollout_config(task),
            agent: cfg.agent_config(task, &bounds),
            maple: cfg,
            bounds,
            env: MujocoConfig::new(task),
        };
        let text = toml::to_string(&r).unwrap();
        let back: ResolvedConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, r);
        // Q-target clip: [(−1 − 20·0.25)/0.01, 3/0.01].
        let (lo, hi) = r.agent.q_target_bounds.unwrap();
        assert!((lo + 600.0).abs() < 1e-2 && (hi - 300.0).abs() < 1e-2, "{lo} {hi}");
    }
}
