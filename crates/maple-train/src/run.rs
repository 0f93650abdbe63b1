//! The run driver shared by every offline algorithm (`maple`, `mopo`, `mopo-loose`,
//! `sac-offline`): it owns the run directory, the epoch schedule of Algorithm 1, the metrics,
//! the checkpoints, the divergence guard and resume. An algorithm only says what differs, through
//! [`Algorithm`]: one epoch's rollouts and updates, its evaluation policy, the end-of-epoch
//! work (MAPLE's hidden refresh) and its training state.
//!
//! Per epoch, in Algorithm 1's order ([`train`]):
//! 1. [`Algorithm::rollouts`]: model rollouts into the model buffer (none for `sac-offline`);
//! 2. [`Algorithm::updates`]: `updates_per_epoch` updates, epoch means of the update metrics;
//!    the **divergence guard** checks them ([`check_updates`]);
//! 3. [`crate::eval::evaluate`] of [`Algorithm::policy`] (after every `eval_every` epochs and the last):
//!    `eval_episodes` deterministic episodes in the real task (episode
//!    `e` of epoch `k` reset from `Rng::new(seed).fork(6).fork(k).fork(e)`), the D4RL score; a
//!    non-finite return is divergence too;
//! 4. [`Algorithm::end_epoch`] (MAPLE: the env pool's hidden refresh every `refresh_every`
//!    epochs);
//! 5. one `metrics.csv` row ([`METRIC_COLUMNS`], the whole file rewritten atomically);
//! 6. a checkpoint every `checkpoint_every` epochs and after the last one, once the agent's
//!    parameters are checked finite;
//! 7. the [`Observer`] (which may ask the run to stop; a stop writes a checkpoint first).
//!
//! Run directory: `config.toml` ([`ResolvedConfig`]), `meta.json` ([`Meta`], rewritten at the
//! start, after every epoch and at the end), `metrics.csv`, `checkpoints/epoch-NNNN/` (resume
//! state: see [`CHECKPOINTS_KEPT`]) and at the end `checkpoints/agent.safetensors` +
//! `checkpoints/agent.json` (the inference checkpoint `maple eval` loads: `ContextSac::load`
//! for `maple`, `Sac::load` for the others).
//!
//! Seed split (`Rng::new(seed)`): `fork(1)` agent initialisation, `fork(2)` rollout starts,
//! `fork(3)` rollout noise, `fork(4)` batch rows, `fork(5)` update noise, `fork(6)` evaluation.

use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use maple_core::Rng;
use maple_data::{Trajectories, normalized_score};
use maple_dynamics::{DynamicsConfig, Ensemble};
use maple_env::Task;
use maple_env::mujoco::{MujocoConfig, VecEnv};
use maple_nn::Checkpoint;
use serde::{Deserialize, Serialize};

use crate::maple::{MapleConfig, MapleError};
use crate::mopo::DatasetKind;
use crate::rollout::{RolloutBounds, RolloutConfig, RolloutStats};

/// The offline algorithms the driver runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// MAPLE: context-aware SAC on penalised model rollouts.
    Maple,
    /// MOPO with its own per-task constants ([`crate::mopo::mopo_config`]).
    Mopo,
    /// MOPO with MAPLE's constraints (`H`, λ, clip, ensemble of the MAPLE config).
    MopoLoose,
    /// Plain SAC on the real data only.
    SacOffline,
}

impl Algo {
    /// All four.
    pub const ALL: [Algo; 4] = [Algo::Maple, Algo::Mopo, Algo::MopoLoose, Algo::SacOffline];

    /// The name in `config.toml` and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Maple => "maple",
            Algo::Mopo => "mopo",
            Algo::MopoLoose => "mopo-loose",
            Algo::SacOffline => "sac-offline",
        }
    }

    /// Whether the algorithm rolls out a dynamics ensemble.
    pub fn uses_model(self) -> bool {
        self != Algo::SacOffline
    }
}

/// The agent's settings as resolved for the run (the context-aware SAC for `maple`, plain SAC
/// for the others).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum AgentConfig {
    /// MAPLE's agent.
    Context(maple_agents::context_sac::ContextSacConfig),
    /// Plain SAC.
    Plain(maple_agents::sac::SacConfig),
}

/// What `config.toml` holds: everything the run was started with, resolved. `algo`, `task`,
/// `dataset` and `env` are top-level keys; `[maple]` holds the loop settings every algorithm
/// shares.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResolvedConfig {
    /// The algorithm.
    pub algo: Algo,
    /// The task.
    pub task: Task,
    /// Where the data came from (as given by the caller, e.g. a canonical path).
    pub dataset: String,
    /// The dataset kind that picked MOPO's per-task row (`mopo` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mopo_kind: Option<DatasetKind>,
    /// The loop's settings.
    pub maple: MapleConfig,
    /// The rollout settings (`None` for `sac-offline`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rollout: Option<RolloutConfig>,
    /// The agent's settings.
    pub agent: AgentConfig,
    /// The data-derived clip ranges (MOPO: unbounded states).
    pub bounds: RolloutBounds,
    /// The evaluation environment.
    pub env: MujocoConfig,
    /// The dynamics ensemble's fit settings, recorded by the caller so a resume refits or
    /// reloads the same ensemble (`None`: not recorded / no model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dynamics: Option<DynamicsConfig>,
}

impl ResolvedConfig {
    /// Reads a run directory's `config.toml`.
    pub fn read(run_dir: &Path) -> Result<ResolvedConfig, MapleError> {
        let path = run_dir.join("config.toml");
        let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
        toml::from_str(&text).map_err(|e| io_err(&path, format!("not a run config: {e}")))
    }
}

/// What the driver needs besides the config.
pub struct RunInputs<'a> {
    /// The segmented real trajectories.
    pub traj: &'a Trajectories,
    /// The fitted ensemble on the same data (required unless `sac-offline`).
    pub ensemble: Option<&'a Ensemble>,
    /// The evaluation task.
    pub env: &'a MujocoConfig,
    /// Labels `config.toml`'s `dataset`.
    pub dataset: &'a str,
    /// Recorded as `config.toml`'s `[dynamics]`.
    pub dynamics: Option<DynamicsConfig>,
    /// Recorded as `config.toml`'s `mopo_kind`.
    pub mopo_kind: Option<DatasetKind>,
}

/// Epoch means of the update metrics (`train/…` columns).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateMeans {
    /// `train/qf1_loss`.
    pub qf1_loss: f64,
    /// `train/qf2_loss`.
    pub qf2_loss: f64,
    /// `train/q1_mean`: mean Q1 on the batches.
    pub q1_mean: f64,
    /// `train/target_q_mean` (only the context SAC reports it; NaN in the CSV otherwise).
    pub target_q_mean: Option<f64>,
    /// `train/actor_loss`.
    pub actor_loss: f64,
    /// `train/alpha`.
    pub alpha: f64,
    /// `train/alpha_loss`.
    pub alpha_loss: f64,
    /// `train/entropy`.
    pub entropy: f64,
    /// `train/target_clipped_low`: share of Bellman targets raised to the Q lower bound
    /// (context SAC only; NaN in the CSV otherwise).
    pub target_clipped_low: Option<f64>,
    /// `train/target_clipped_high`: share lowered to the Q upper bound.
    pub target_clipped_high: Option<f64>,
}

impl From<&maple_agents::context_sac::ContextSacMetrics> for UpdateMeans {
    fn from(m: &maple_agents::context_sac::ContextSacMetrics) -> Self {
        UpdateMeans {
            qf1_loss: m.qf1_loss as f64,
            qf2_loss: m.qf2_loss as f64,
            q1_mean: m.q1_mean as f64,
            target_q_mean: Some(m.target_q_mean as f64),
            actor_loss: m.actor_loss as f64,
            alpha: m.alpha as f64,
            alpha_loss: m.alpha_loss as f64,
            entropy: m.entropy as f64,
            target_clipped_low: Some(m.target_clipped_low as f64),
            target_clipped_high: Some(m.target_clipped_high as f64),
        }
    }
}

impl From<&maple_agents::sac::SacMetrics> for UpdateMeans {
    fn from(m: &maple_agents::sac::SacMetrics) -> Self {
        UpdateMeans {
            qf1_loss: m.qf1_loss as f64,
            qf2_loss: m.qf2_loss as f64,
            q1_mean: m.q1_mean as f64,
            target_q_mean: None,
            actor_loss: m.actor_loss as f64,
            alpha: m.alpha as f64,
            alpha_loss: m.alpha_loss as f64,
            entropy: m.entropy as f64,
            target_clipped_low: None,
            target_clipped_high: None,
        }
    }
}

/// Sum of two optional means (a missing one counts as absent, not zero).
fn add_opt(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a + b),
        (None, b) => b,
        (a, None) => a,
    }
}

impl UpdateMeans {
    /// `(column, value)` of every reported metric, in [`METRIC_COLUMNS`] order.
    pub fn named(&self) -> Vec<(&'static str, f64)> {
        let mut v = vec![
            ("train/qf1_loss", self.qf1_loss),
            ("train/qf2_loss", self.qf2_loss),
            ("train/q1_mean", self.q1_mean),
        ];
        if let Some(t) = self.target_q_mean {
            v.push(("train/target_q_mean", t));
        }
        v.extend([
            ("train/actor_loss", self.actor_loss),
            ("train/alpha", self.alpha),
            ("train/alpha_loss", self.alpha_loss),
            ("train/entropy", self.entropy),
        ]);
        if let Some(x) = self.target_clipped_low {
            v.push(("train/target_clipped_low", x));
        }
        if let Some(x) = self.target_clipped_high {
            v.push(("train/target_clipped_high", x));
        }
        v
    }

    /// Adds `x` (one update's values) to these running sums.
    pub fn add(&mut self, x: &UpdateMeans) {
        self.qf1_loss += x.qf1_loss;
        self.qf2_loss += x.qf2_loss;
        self.q1_mean += x.q1_mean;
        self.target_q_mean = add_opt(self.target_q_mean, x.target_q_mean);
        self.target_clipped_low = add_opt(self.target_clipped_low, x.target_clipped_low);
        self.target_clipped_high = add_opt(self.target_clipped_high, x.target_clipped_high);
        self.actor_loss += x.actor_loss;
        self.alpha += x.alpha;
        self.alpha_loss += x.alpha_loss;
        self.entropy += x.entropy;
    }

    /// Divides every sum by `n`.
    pub fn scale(&mut self, n: usize) {
        let k = 1.0 / n.max(1) as f64;
        for x in [
            &mut self.qf1_loss,
            &mut self.qf2_loss,
            &mut self.q1_mean,
            &mut self.actor_loss,
            &mut self.alpha,
            &mut self.alpha_loss,
            &mut self.entropy,
        ] {
            *x *= k;
        }
        for t in
            [&mut self.target_q_mean, &mut self.target_clipped_low, &mut self.target_clipped_high]
                .into_iter()
                .flatten()
        {
            *t *= k;
        }
    }
}

/// `metrics.csv`'s header, one entry per column; the order never changes (new columns are only
/// ever appended to a group). `time/*` are wall seconds (they differ between identical runs).
pub const METRIC_COLUMNS: [&str; 32] = [
    "epoch",
    "updates",
    "time/epoch_secs",
    "time/rollout_secs",
    "time/update_secs",
    "time/eval_secs",
    "rollout/rows",
    "rollout/valid_steps",
    "rollout/terminated_frac",
    "rollout/mean_length",
    "rollout/penalty_mean",
    "rollout/penalty_max",
    "rollout/reward_raw_mean",
    "rollout/reward_mean",
    "rollout/state_clipped",
    "rollout/bound_cut_frac",
    "model_pool/rows",
    "train/qf1_loss",
    "train/qf2_loss",
    "train/q1_mean",
    "train/target_q_mean",
    "train/actor_loss",
    "train/alpha",
    "train/alpha_loss",
    "train/entropy",
    "train/target_clipped_low",
    "train/target_clipped_high",
    "eval/return_mean",
    "eval/return_std",
    "eval/length_mean",
    "eval/normalized_score",
    "refreshed",
];

/// One epoch's record (a `metrics.csv` row).
#[derive(Clone, Debug, PartialEq)]
pub struct EpochMetrics {
    /// 0-based epoch.
    pub epoch: usize,
    /// Agent updates so far.
    pub updates: u64,
    /// Wall seconds of the whole epoch.
    pub epoch_secs: f64,
    /// Wall seconds of the rollouts.
    pub rollout_secs: f64,
    /// Wall seconds of the updates.
    pub update_secs: f64,
    /// Wall seconds of the evaluation.
    pub eval_secs: f64,
    /// What the rollouts produced (all zero without a model).
    pub rollout: RolloutStats,
    /// Rows in the model buffer after the push (windows for MAPLE, transitions for SAC).
    pub model_pool_rows: usize,
    /// Epoch means of the update metrics.
    pub train: UpdateMeans,
    /// Mean evaluation return (NaN without evaluation).
    pub eval_return_mean: f64,
    /// Its population std.
    pub eval_return_std: f64,
    /// Mean evaluation episode length.
    pub eval_length_mean: f64,
    /// D4RL-normalised score of the mean return (×100).
    pub eval_normalized_score: f64,
    /// Whether the end-of-epoch work refreshed the env pool's hidden states.
    pub refreshed: bool,
}

impl EpochMetrics {
    /// The row in [`METRIC_COLUMNS`] order.
    pub fn csv_row(&self) -> String {
        let r = &self.rollout;
        let rows = r.rows.max(1) as f64;
        let t = &self.train;
        let v: Vec<String> = vec![
            self.epoch.to_string(),
            self.updates.to_string(),
            format!("{:.3}", self.epoch_secs),
            format!("{:.3}", self.rollout_secs),
            format!("{:.3}", self.update_secs),
            format!("{:.3}", self.eval_secs),
            r.rows.to_string(),
            r.valid_steps.to_string(),
            (r.terminated as f64 / rows).to_string(),
            (r.valid_steps as f64 / rows).to_string(),
            r.penalty_mean.to_string(),
            r.penalty_max.to_string(),
            r.reward_raw_mean.to_string(),
            r.reward_mean.to_string(),
            r.state_clipped.to_string(),
            (r.bound_cut as f64 / rows).to_string(),
            self.model_pool_rows.to_string(),
            t.qf1_loss.to_string(),
            t.qf2_loss.to_string(),
            t.q1_mean.to_string(),
            t.target_q_mean.unwrap_or(f64::NAN).to_string(),
            t.actor_loss.to_string(),
            t.alpha.to_string(),
            t.alpha_loss.to_string(),
            t.entropy.to_string(),
            t.target_clipped_low.unwrap_or(f64::NAN).to_string(),
            t.target_clipped_high.unwrap_or(f64::NAN).to_string(),
            self.eval_return_mean.to_string(),
            self.eval_return_std.to_string(),
            self.eval_length_mean.to_string(),
            self.eval_normalized_score.to_string(),
            u8::from(self.refreshed).to_string(),
        ];
        debug_assert_eq!(v.len(), METRIC_COLUMNS.len());
        v.join(",")
    }
}

/// The random streams an epoch consumes (saved in every checkpoint).
#[derive(Clone, Debug)]
pub struct RunRngs {
    /// `fork(2)`: rollout start draws.
    pub starts: Rng,
    /// `fork(3)`: rollout noise (actions, members, model samples).
    pub rollout: Rng,
    /// `fork(4)`: batch row draws.
    pub batch: Rng,
    /// `fork(5)`: update noise.
    pub update: Rng,
}

impl RunRngs {
    /// The streams of `seed` (see the module docs).
    pub fn new(seed: u64) -> Self {
        let root = Rng::new(seed);
        RunRngs {
            starts: root.fork(2),
            rollout: root.fork(3),
            batch: root.fork(4),
            update: root.fork(5),
        }
    }

    fn states(&self) -> [[u64; 4]; 4] {
        [self.starts.state(), self.rollout.state(), self.batch.state(), self.update.state()]
    }

    fn from_states(s: [[u64; 4]; 4]) -> Self {
        RunRngs {
            starts: Rng::from_state(s[0]),
            rollout: Rng::from_state(s[1]),
            batch: Rng::from_state(s[2]),
            update: Rng::from_state(s[3]),
        }
    }
}

/// What differs between the algorithms; the driver does the rest (see the module docs).
pub trait Algorithm {
    /// Phase 1: this epoch's model rollouts into the model buffer (zero stats without a model).
    fn rollouts(&mut self, rngs: &mut RunRngs) -> Result<RolloutStats, MapleError>;
    /// Phase 2: `n` updates; the epoch means.
    fn updates(&mut self, n: usize, rngs: &mut RunRngs) -> Result<UpdateMeans, MapleError>;
    /// Phase 3: the policy the driver evaluates deterministically ([`crate::eval::evaluate`]).
    fn policy(&self) -> crate::eval::Policy<'_>;
    /// Phase 4: work after the evaluation of `epoch`; returns whether the env pool's hidden
    /// states were refreshed.
    fn end_epoch(&mut self, epoch: usize) -> Result<bool, MapleError>;
    /// Rows in the model buffer.
    fn model_rows(&self) -> usize;
    /// Agent updates so far.
    fn updates_done(&self) -> u64;
    /// The agent's parameters (checked finite before anything is saved).
    fn agent_checkpoint(&self) -> Checkpoint;
    /// Writes the inference checkpoint (`ContextSac::save` / `Sac::save`) to `path`.
    fn save_agent(&self, path: &Path) -> Result<(), MapleError>;
    /// Writes everything a resumed run needs besides the driver's streams into folder `dir`.
    fn save_state(&self, dir: &Path) -> Result<(), MapleError>;
    /// Restores what [`Algorithm::save_state`] wrote.
    fn load_state(&mut self, dir: &Path) -> Result<(), MapleError>;
}

/// What the observer tells the driver after an epoch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    /// Go on.
    Continue,
    /// Write a checkpoint and stop (the run can be resumed).
    Stop,
}

/// Progress hooks of [`train`].
pub trait Observer {
    /// Once, before the first epoch of this invocation: the epoch it starts at (non-zero after
    /// a resume) and the total.
    fn on_start(&mut self, _start_epoch: usize, _epochs: usize) {}
    /// After every epoch's metrics row (and checkpoint).
    fn on_epoch(&mut self, _m: &EpochMetrics, _epochs: usize) -> Control {
        Control::Continue
    }
}

/// An observer that does nothing.
pub struct Quiet;
impl Observer for Quiet {}

/// How [`train`] starts and test hooks.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Continue from the newest checkpoint in the run directory (its `config.toml` must equal
    /// the resolved config).
    pub resume: bool,
    /// Test hook: turns the update means of this epoch into NaN, to exercise the guard.
    pub inject_nan_at_epoch: Option<usize>,
}

/// `meta.json`'s `status`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// In progress (or killed).
    Running,
    /// Stopped on request after a checkpoint (resumable).
    Stopped,
    /// All epochs done.
    Finished,
    /// The divergence guard stopped it.
    Diverged,
    /// Another error stopped it.
    Failed,
}

/// `meta.json`: what the run is and how far it got.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    /// `maple-train`'s version.
    pub version: String,
    /// The algorithm.
    pub algo: Algo,
    /// The task.
    pub task: Task,
    /// The dataset label.
    pub dataset: String,
    /// The seed.
    pub seed: u64,
    /// Epochs planned.
    pub epochs: usize,
    /// Epochs done.
    pub epochs_done: usize,
    /// Agent updates done.
    pub updates: u64,
    /// Where the run stands.
    pub status: Status,
    /// Why it diverged or failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The newest checkpoint folder (relative to the run directory).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_checkpoint: Option<String>,
    /// Worker threads available.
    pub threads: usize,
    /// Unix seconds when this invocation started.
    pub started_at: u64,
    /// Unix seconds of the last update of this file.
    pub updated_at: u64,
    /// Times the run was resumed.
    pub resumes: usize,
    /// The commit the binary was built from ([`crate::run_id::GIT_REVISION`]).
    #[serde(default)]
    pub git_revision: String,
    /// The machine ([`crate::run_id::machine`]).
    #[serde(default)]
    pub machine: String,
    /// Unix seconds when the last epoch finished (all epochs done).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finished_at: Option<u64>,
}

/// Resume checkpoints kept (the newest; older ones are deleted after a new one is complete).
pub const CHECKPOINTS_KEPT: usize = 2;

/// A checkpoint folder's name: `epoch-NNNN` after `epochs_done` epochs.
pub fn checkpoint_name(epochs_done: usize) -> String {
    format!("epoch-{epochs_done:04}")
}

fn now() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0)
}

pub(crate) fn io_err(path: &Path, e: impl std::fmt::Display) -> MapleError {
    MapleError::Io { path: path.to_path_buf(), reason: e.to_string() }
}

pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), MapleError> {
    maple_core::atomic_write(path, bytes).map_err(|e| io_err(path, e))
}

/// The divergence guard on one epoch's update means: every reported metric finite, and
/// `|train/q1_mean|` and `|train/target_q_mean|` at most `q_abs_limit`.
pub fn check_updates(epoch: usize, m: &UpdateMeans, q_abs_limit: f64) -> Result<(), MapleError> {
    for (name, v) in m.named() {
        if !v.is_finite() {
            return Err(MapleError::Diverged {
                epoch,
                metric: name.into(),
                value: v,
                why: "not finite".into(),
            });
        }
        let is_q = name == "train/q1_mean" || name == "train/target_q_mean";
        if is_q && v.abs() > q_abs_limit {
            return Err(MapleError::Diverged {
                epoch,
                metric: name.into(),
                value: v,
                why: format!("|Q| beyond q_abs_limit = {q_abs_limit:e}"),
            });
        }
    }
    Ok(())
}

/// The first non-finite parameter tensor of `ck`, if any.
pub fn non_finite_tensor(ck: &Checkpoint) -> Option<&str> {
    ck.tensors.iter().find(|(_, (_, v))| v.iter().any(|x| !x.is_finite())).map(|(k, _)| k.as_str())
}

/// What a run returns.
#[derive(Debug)]
pub struct RunOutcome {
    /// Every epoch's metrics of this invocation (a resumed run: only the new epochs).
    pub epochs: Vec<EpochMetrics>,
    /// Epochs done in all.
    pub epochs_done: usize,
    /// Where the run stands (finished or stopped).
    pub status: Status,
    /// The run directory.
    pub run_dir: PathBuf,
    /// The agent's parameters at the end of this invocation.
    pub final_params: Checkpoint,
}

/// The config every algorithm resolves to, validated (data and ensemble dims included).
pub fn resolve(
    algo: Algo,
    cfg: &MapleConfig,
    inputs: &RunInputs,
) -> Result<ResolvedConfig, MapleError> {
    cfg.validate()?;
    let task = inputs.env.task;
    match (algo.uses_model(), inputs.ensemble) {
        (true, Some(e)) => {
            crate::maple::check_dims(task, inputs.traj, e)?;
        }
        (true, None) => {
            return Err(MapleError::Mismatch(format!(
                "{} needs a fitted dynamics ensemble",
                algo.name()
            )));
        }
        (false, _) => {
            crate::maple::check_data_dims(task, inputs.traj)?;
        }
    }
    let mut bounds = RolloutBounds::from_transitions(&inputs.traj.transitions);
    if !cfg.state_clip {
        bounds = RolloutBounds::unbounded(task.obs_dim(), bounds.reward_min, bounds.reward_max);
    }
    let agent = match algo {
        Algo::Maple => AgentConfig::Context(cfg.agent_config(task, &bounds)),
        _ => AgentConfig::Plain(crate::mopo::sac_config(cfg, task)),
    };
    Ok(ResolvedConfig {
        algo,
        task,
        dataset: inputs.dataset.into(),
        mopo_kind: inputs.mopo_kind,
        maple: cfg.clone(),
        rollout: algo.uses_model().then(|| cfg.rollout_config(task)),
        agent,
        bounds,
        env: inputs.env.clone(),
        dynamics: inputs.dynamics.clone(),
    })
}

struct RunDir {
    root: PathBuf,
}

impl RunDir {
    fn checkpoints(&self) -> PathBuf {
        self.root.join("checkpoints")
    }

    /// Removes checkpoint folders a killed invocation left half-written (`.epoch-NNNN.tmp`);
    /// complete checkpoints are only ever renamed into place, so these hold nothing needed.
    fn remove_partial_checkpoints(&self) -> Result<(), MapleError> {
        let ck = self.checkpoints();
        for e in std::fs::read_dir(&ck).map_err(|e| io_err(&ck, e))?.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with('.') && name.ends_with(".tmp") {
                std::fs::remove_dir_all(e.path()).map_err(|err| io_err(&e.path(), err))?;
            }
        }
        Ok(())
    }

    fn write_meta(&self, meta: &mut Meta) -> Result<(), MapleError> {
        meta.updated_at = now();
        let text = serde_json::to_string_pretty(meta).map_err(|e| io_err(&self.root, e))?;
        write_atomic(&self.root.join("meta.json"), text.as_bytes())
    }

    /// The newest complete checkpoint folder and its epoch count.
    fn latest_checkpoint(&self) -> Option<(usize, PathBuf)> {
        let mut all = self.list_checkpoints();
        all.pop()
    }

    fn list_checkpoints(&self) -> Vec<(usize, PathBuf)> {
        let mut v: Vec<(usize, PathBuf)> = std::fs::read_dir(self.checkpoints())
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().to_string();
                let n = name.strip_prefix("epoch-")?.parse().ok()?;
                e.path().join("progress.json").is_file().then(|| (n, e.path()))
            })
            .collect();
        v.sort();
        v
    }
}

/// What a checkpoint records besides the algorithm's state.
#[derive(Serialize, Deserialize)]
struct Progress {
    epochs_done: usize,
    updates: u64,
    rngs: [[u64; 4]; 4],
}

fn save_checkpoint(
    dir: &RunDir,
    algo: &dyn Algorithm,
    epochs_done: usize,
    rngs: &RunRngs,
    csv: &str,
) -> Result<String, MapleError> {
    if let Some(t) = non_finite_tensor(&algo.agent_checkpoint()) {
        return Err(MapleError::Diverged {
            epoch: epochs_done.saturating_sub(1),
            metric: format!("parameter {t}"),
            value: f64::NAN,
            why: "not finite (nothing saved)".into(),
        });
    }
    let name = checkpoint_name(epochs_done);
    let ck = dir.checkpoints();
    let tmp = ck.join(format!(".{name}.tmp"));
    let fin = ck.join(&name);
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| io_err(&tmp, e))?;
    algo.save_state(&tmp)?;
    write_atomic(&tmp.join("metrics.csv"), csv.as_bytes())?;
    let p = Progress { epochs_done, updates: algo.updates_done(), rngs: rngs.states() };
    let text = serde_json::to_string_pretty(&p).map_err(|e| io_err(&tmp, e))?;
    write_atomic(&tmp.join("progress.json"), text.as_bytes())?;
    if fin.exists() {
        std::fs::remove_dir_all(&fin).map_err(|e| io_err(&fin, e))?;
    }
    std::fs::rename(&tmp, &fin).map_err(|e| io_err(&fin, e))?;
    if let Ok(f) = std::fs::File::open(&ck) {
        let _ = f.sync_all();
    }
    let all = dir.list_checkpoints();
    for (_, old) in all.iter().take(all.len().saturating_sub(CHECKPOINTS_KEPT)) {
        let _ = std::fs::remove_dir_all(old);
    }
    Ok(format!("checkpoints/{name}"))
}

fn build<'a>(
    resolved: &ResolvedConfig,
    inputs: &RunInputs<'a>,
) -> Result<Box<dyn Algorithm + 'a>, MapleError> {
    let mut rng_init = Rng::new(resolved.maple.seed).fork(1);
    Ok(match (&resolved.agent, resolved.algo) {
        (AgentConfig::Context(a), Algo::Maple) => Box::new(crate::maple::MapleAlgorithm::new(
            &resolved.maple,
            a.clone(),
            resolved.rollout.unwrap_or_else(|| resolved.maple.rollout_config(resolved.task)),
            resolved.bounds.clone(),
            inputs.traj,
            inputs
                .ensemble
                .ok_or_else(|| MapleError::Mismatch("maple needs an ensemble".into()))?,
            &mut rng_init,
        )?),
        (AgentConfig::Plain(a), algo) if algo != Algo::Maple => {
            let model = match (resolved.rollout, inputs.ensemble) {
                (Some(r), Some(e)) => Some((e, r)),
                _ => None,
            };
            Box::new(crate::mopo::SacAlgorithm::new(
                &resolved.maple,
                a.clone(),
                model,
                resolved.bounds.clone(),
                inputs.traj,
                &mut rng_init,
            )?)
        }
        _ => {
            return Err(MapleError::Mismatch("the agent config does not fit the algorithm".into()));
        }
    })
}

/// Runs `algo` with `cfg` on `inputs` into `run_dir` (see the module docs): fresh, or with
/// `opts.resume` from the newest checkpoint there. A diverged run returns
/// [`MapleError::Diverged`] (naming the epoch and the metric) with `meta.json` saying
/// `diverged`; the checkpoints on disk are the last good ones.
pub fn train(
    algo: Algo,
    cfg: &MapleConfig,
    inputs: &RunInputs,
    run_dir: &Path,
    observer: &mut dyn Observer,
    opts: &RunOptions,
) -> Result<RunOutcome, MapleError> {
    let resolved = resolve(algo, cfg, inputs)?;
    let dir = RunDir { root: run_dir.to_path_buf() };
    std::fs::create_dir_all(dir.checkpoints()).map_err(|e| io_err(run_dir, e))?;
    dir.remove_partial_checkpoints()?;
    let cfg_path = run_dir.join("config.toml");
    let text = toml::to_string(&resolved).map_err(|e| io_err(&cfg_path, e))?;
    let mut resumes = 0;
    if opts.resume {
        if ResolvedConfig::read(run_dir)? != resolved {
            return Err(MapleError::Mismatch(format!(
                "--resume: {} differs from the settings of this invocation",
                cfg_path.display()
            )));
        }
        if let Ok(t) = std::fs::read_to_string(run_dir.join("meta.json"))
            && let Ok(m) = serde_json::from_str::<Meta>(&t)
        {
            resumes = m.resumes + 1;
        }
    } else {
        write_atomic(&cfg_path, text.as_bytes())?;
    }

    let mut algorithm = build(&resolved, inputs)?;
    let mut rngs = RunRngs::new(cfg.seed);
    let mut csv = METRIC_COLUMNS.join(",");
    csv.push('\n');
    let mut start = 0;
    let mut last_checkpoint = None;
    if opts.resume
        && let Some((n, path)) = dir.latest_checkpoint()
    {
        algorithm.load_state(&path)?;
        let p: Progress = std::fs::read_to_string(path.join("progress.json"))
            .map_err(|e| io_err(&path, e))
            .and_then(|t| serde_json::from_str(&t).map_err(|e| io_err(&path, e)))?;
        rngs = RunRngs::from_states(p.rngs);
        csv = std::fs::read_to_string(path.join("metrics.csv")).map_err(|e| io_err(&path, e))?;
        write_atomic(&run_dir.join("metrics.csv"), csv.as_bytes())?;
        start = n;
        last_checkpoint = Some(format!("checkpoints/{}", checkpoint_name(n)));
    }
    let mut meta = Meta {
        version: env!("CARGO_PKG_VERSION").into(),
        algo,
        task: resolved.task,
        dataset: resolved.dataset.clone(),
        seed: cfg.seed,
        epochs: cfg.epochs,
        epochs_done: start,
        updates: algorithm.updates_done(),
        status: Status::Running,
        error: None,
        last_checkpoint,
        threads: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        started_at: now(),
        updated_at: 0,
        resumes,
        git_revision: crate::run_id::GIT_REVISION.into(),
        machine: crate::run_id::machine(),
        finished_at: None,
    };
    dir.write_meta(&mut meta)?;
    observer.on_start(start, cfg.epochs);
    let result = epochs(
        &resolved,
        algorithm.as_mut(),
        &dir,
        &mut rngs,
        &mut csv,
        start,
        &mut meta,
        observer,
        opts,
    );
    match &result {
        Ok(o) => {
            meta.status = o.status;
            if o.status == Status::Finished {
                meta.finished_at = Some(now());
            }
        }
        Err(e @ MapleError::Diverged { .. }) => {
            meta.status = Status::Diverged;
            meta.error = Some(e.to_string());
        }
        Err(e) => {
            meta.status = Status::Failed;
            meta.error = Some(e.to_string());
        }
    }
    dir.write_meta(&mut meta)?;
    result
}

/// The epoch loop of [`train`] from `start` (phases 1–7 of the module docs).
#[allow(clippy::too_many_arguments)]
fn epochs(
    resolved: &ResolvedConfig,
    algo: &mut dyn Algorithm,
    dir: &RunDir,
    rngs: &mut RunRngs,
    csv: &mut String,
    start: usize,
    meta: &mut Meta,
    observer: &mut dyn Observer,
    opts: &RunOptions,
) -> Result<RunOutcome, MapleError> {
    let cfg = &resolved.maple;
    let task = resolved.task;
    let rng_eval = Rng::new(cfg.seed).fork(6);
    let mut venv = if cfg.eval_episodes > 0 {
        let mut e = resolved.env.clone();
        e.max_episode_steps = e.max_episode_steps.min(cfg.eval_max_steps);
        Some(VecEnv::new(&e, cfg.eval_episodes.min(10))?)
    } else {
        None
    };
    let (ref_min, ref_max) =
        maple_data::Task::from_name(task.name()).map(|t| t.d4rl_ref_scores()).unwrap_or((0.0, 1.0));
    let mut out = Vec::new();
    let mut status = Status::Finished;
    for epoch in start..cfg.epochs {
        let t0 = Instant::now();
        // 1. Model rollouts.
        let rollout = algo.rollouts(rngs)?;
        let rollout_secs = t0.elapsed().as_secs_f64();
        // 2. Updates, then the guard.
        let t1 = Instant::now();
        let mut train = algo.updates(cfg.updates_per_epoch, rngs)?;
        if opts.inject_nan_at_epoch == Some(epoch) {
            train.qf1_loss = f64::NAN;
        }
        let update_secs = t1.elapsed().as_secs_f64();
        check_updates(epoch, &train, cfg.q_abs_limit)?;
        // 3. Evaluation.
        let t2 = Instant::now();
        let (mut ret_mean, mut ret_std, mut len_mean, mut score) =
            (f64::NAN, f64::NAN, f64::NAN, f64::NAN);
        let due = (epoch + 1).is_multiple_of(cfg.eval_every) || epoch + 1 == cfg.epochs;
        if let Some(v) = venv.as_mut().filter(|_| due) {
            let crate::eval::Episodes { returns: rets, lengths: lens } = crate::eval::evaluate(
                algo.policy(),
                v,
                cfg.eval_episodes,
                cfg.eval_max_steps,
                &rng_eval.fork(epoch as u64),
            )
            .map_err(|e| MapleError::Mismatch(format!("evaluation: {e}")))?;
            let n = rets.len() as f64;
            ret_mean = rets.iter().sum::<f64>() / n;
            ret_std = (rets.iter().map(|r| (r - ret_mean).powi(2)).sum::<f64>() / n).sqrt();
            len_mean = lens.iter().sum::<usize>() as f64 / n;
            score = normalized_score(ret_mean, ref_min, ref_max);
            if !ret_mean.is_finite() {
                return Err(MapleError::Diverged {
                    epoch,
                    metric: "eval/return_mean".into(),
                    value: ret_mean,
                    why: "not finite".into(),
                });
            }
        }
        let eval_secs = t2.elapsed().as_secs_f64();
        // 4. End of epoch (MAPLE: hidden refresh).
        let refreshed = algo.end_epoch(epoch)?;
        // 5. Metrics.
        let m = EpochMetrics {
            epoch,
            updates: algo.updates_done(),
            epoch_secs: t0.elapsed().as_secs_f64(),
            rollout_secs,
            update_secs,
            eval_secs,
            rollout,
            model_pool_rows: algo.model_rows(),
            train,
            eval_return_mean: ret_mean,
            eval_return_std: ret_std,
            eval_length_mean: len_mean,
            eval_normalized_score: score,
            refreshed,
        };
        csv.push_str(&m.csv_row());
        csv.push('\n');
        write_atomic(&dir.root.join("metrics.csv"), csv.as_bytes())?;
        meta.epochs_done = epoch + 1;
        meta.updates = m.updates;
        // 6. Checkpoint, 7. observer.
        let done = epoch + 1;
        let last = done == cfg.epochs;
        if last || (cfg.checkpoint_every > 0 && done.is_multiple_of(cfg.checkpoint_every)) {
            meta.last_checkpoint = Some(save_checkpoint(dir, algo, done, rngs, csv)?);
        }
        dir.write_meta(meta)?;
        let control = observer.on_epoch(&m, cfg.epochs);
        out.push(m);
        if control == Control::Stop && !last {
            if meta.last_checkpoint.as_deref()
                != Some(&format!("checkpoints/{}", checkpoint_name(done)))
            {
                meta.last_checkpoint = Some(save_checkpoint(dir, algo, done, rngs, csv)?);
            }
            status = Status::Stopped;
            break;
        }
    }
    // (A resume of a finished run keeps its inference checkpoint and sidecar.)
    let already = out.is_empty() && dir.checkpoints().join("agent.safetensors").is_file();
    if status == Status::Finished && !already {
        save_final(resolved, algo, dir, out.last())?;
    }
    Ok(RunOutcome {
        epochs: out,
        epochs_done: meta.epochs_done,
        status,
        run_dir: dir.root.clone(),
        final_params: algo.agent_checkpoint(),
    })
}

/// The inference checkpoint `checkpoints/agent.safetensors` and its sidecar `agent.json`.
fn save_final(
    resolved: &ResolvedConfig,
    algo: &dyn Algorithm,
    dir: &RunDir,
    last: Option<&EpochMetrics>,
) -> Result<(), MapleError> {
    if let Some(t) = non_finite_tensor(&algo.agent_checkpoint()) {
        return Err(MapleError::Diverged {
            epoch: resolved.maple.epochs.saturating_sub(1),
            metric: format!("parameter {t}"),
            value: f64::NAN,
            why: "not finite (nothing saved)".into(),
        });
    }
    algo.save_agent(&dir.checkpoints().join("agent.safetensors"))?;
    let sidecar = serde_json::json!({
        "algo": resolved.algo.name(),
        "epochs": resolved.maple.epochs,
        "updates": algo.updates_done(),
        "seed": resolved.maple.seed,
        "eval/normalized_score": last.map(|m| m.eval_normalized_score).filter(|x| x.is_finite()),
        "eval/return_mean": last.map(|m| m.eval_return_mean).filter(|x| x.is_finite()),
    });
    let side = dir.checkpoints().join("agent.json");
    write_atomic(&side, serde_json::to_string_pretty(&sidecar).unwrap_or_default().as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mopo::{mopo_config, sac_config};

    fn bounds() -> RolloutBounds {
        let b = RolloutBounds::unbounded(11, -1.0, 3.0);
        RolloutBounds { state_min: vec![-100.0; 11], state_max: vec![100.0; 11], ..b }
    }

    #[test]
    fn resolved_configs_round_trip_through_toml() {
        let task = Task::Hopper;
        let cfg = MapleConfig::official().reduced();
        let r = ResolvedConfig {
            algo: Algo::Maple,
            task,
            dataset: "x.hdf5".into(),
            mopo_kind: None,
            rollout: Some(cfg.rollout_config(task)),
            agent: AgentConfig::Context(cfg.agent_config(task, &bounds())),
            maple: cfg.clone(),
            bounds: bounds(),
            env: MujocoConfig::new(task),
            dynamics: Some(DynamicsConfig::default()),
        };
        let text = toml::to_string(&r).unwrap();
        assert!(text.starts_with("algo = \"maple\"\ntask = \"hopper\"\n"), "{text}");
        let back: ResolvedConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, r);
        // Q-target clip: [(−1 − 20·0.25)/0.01, 3/0.01].
        let AgentConfig::Context(a) = &r.agent else { unreachable!() };
        let (lo, hi) = a.q_target_bounds.unwrap();
        assert!((lo + 600.0).abs() < 1e-2 && (hi - 300.0).abs() < 1e-2, "{lo} {hi}");
        // MOPO (no clip: f32::MAX survives TOML) and offline SAC (no rollout section).
        let m = mopo_config(&cfg, task, DatasetKind::Medium);
        let r = ResolvedConfig {
            algo: Algo::Mopo,
            mopo_kind: Some(DatasetKind::Medium),
            rollout: Some(m.rollout_config(task)),
            agent: AgentConfig::Plain(sac_config(&m, task)),
            maple: m,
            ..r
        };
        let text = toml::to_string(&r).unwrap();
        assert!(text.contains("algo = \"mopo\"") && text.contains("mopo_kind = \"medium\""));
        assert_eq!(toml::from_str::<ResolvedConfig>(&text).unwrap(), r);
        let r = ResolvedConfig { algo: Algo::SacOffline, rollout: None, mopo_kind: None, ..r };
        let text = toml::to_string(&r).unwrap();
        assert!(!text.contains("[rollout]"), "{text}");
        assert_eq!(toml::from_str::<ResolvedConfig>(&text).unwrap(), r);
    }

    #[test]
    fn guard_names_the_metric_and_the_q_bound() {
        let ok = UpdateMeans { q1_mean: 10.0, target_q_mean: None, ..UpdateMeans::default() };
        assert!(check_updates(0, &ok, 1e6).is_ok());
        let e = check_updates(3, &UpdateMeans { actor_loss: f64::NAN, ..ok }, 1e6).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("epoch 3") && msg.contains("train/actor_loss"), "{msg}");
        let e = check_updates(1, &UpdateMeans { q1_mean: -2e6, ..ok }, 1e6).unwrap_err();
        assert!(e.to_string().contains("train/q1_mean") && e.to_string().contains("|Q|"), "{e}");
        let e = check_updates(1, &UpdateMeans { target_q_mean: Some(f64::INFINITY), ..ok }, 1e6);
        assert!(e.unwrap_err().to_string().contains("train/target_q_mean"));
        let mut ck = Checkpoint::new();
        ck.insert("a", &[2], &[1.0, 2.0]);
        assert_eq!(non_finite_tensor(&ck), None);
        ck.insert("b", &[1], &[f32::NAN]);
        assert_eq!(non_finite_tensor(&ck), Some("b"));
    }

    #[test]
    fn metric_columns_are_unique_and_rows_fit_them() {
        let mut c = METRIC_COLUMNS.to_vec();
        c.sort();
        c.dedup();
        assert_eq!(c.len(), METRIC_COLUMNS.len());
        let m = EpochMetrics {
            epoch: 0,
            updates: 1,
            epoch_secs: 0.0,
            rollout_secs: 0.0,
            update_secs: 0.0,
            eval_secs: 0.0,
            rollout: RolloutStats::default(),
            model_pool_rows: 0,
            train: UpdateMeans::default(),
            eval_return_mean: f64::NAN,
            eval_return_std: f64::NAN,
            eval_length_mean: f64::NAN,
            eval_normalized_score: f64::NAN,
            refreshed: true,
        };
        assert_eq!(m.csv_row().split(',').count(), METRIC_COLUMNS.len());
        assert_eq!(checkpoint_name(12), "epoch-0012");
    }
}
