//! The training loops' error types: [`RunError`] for the offline runs (every algorithm on the
//! run driver), [`TrainError`] for online SAC and the Treasure Explorer.

use std::path::PathBuf;

use maple_env::Task;

/// What can go wrong in an offline run: its settings, its inputs, its run directory, or the
/// training itself.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A configuration field is out of range.
    #[error("invalid run config: {field} = {value}: {why}")]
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
    /// The data (or the ensemble) have other dimensions than the task.
    #[error(
        "{task} needs S = {}, A = {}; the data have ({}, {}){}",
        need.0,
        need.1,
        data.0,
        data.1,
        ensemble.map(|(s, a)| format!(", the ensemble ({s}, {a})")).unwrap_or_default()
    )]
    Dims {
        /// The task.
        task: Task,
        /// Its `(S, A)`.
        need: (usize, usize),
        /// The data's `(S, A)`.
        data: (usize, usize),
        /// The ensemble's `(S, A)`, when there is one.
        ensemble: Option<(usize, usize)>,
    },
    /// An algorithm that rolls out a model got no ensemble.
    #[error("{algo} needs a fitted dynamics ensemble")]
    NoEnsemble {
        /// The algorithm's name.
        algo: &'static str,
    },
    /// A resumed run's `config.toml` differs from this invocation's resolved settings.
    #[error("resuming {path}: it differs from the settings of this invocation")]
    ResumeMismatch {
        /// The `config.toml`.
        path: PathBuf,
    },
    /// A checkpoint holds an agent of other settings than the run's.
    #[error("{dir}: the saved agent's config differs from the run's")]
    CheckpointMismatch {
        /// The checkpoint folder.
        dir: PathBuf,
    },
    /// The run directory holds another run ([`crate::run::identity::inspect`]).
    #[error(
        "{dir} already holds a different run ({} differ{}); choose another --out or remove it",
        keys.join(", "),
        if keys.len() == 1 { "s" } else { "" }
    )]
    DifferentRun {
        /// The run directory.
        dir: PathBuf,
        /// The settings that differ (`algo`, `settings.horizon`, …).
        keys: Vec<String>,
    },
    /// The run directory holds this run, and it diverged.
    #[error(
        "{dir} holds this run, which diverged after {epochs_done} epochs (see its meta.json); \
         resuming would repeat it — change a setting or choose another --out"
    )]
    DivergedBefore {
        /// The run directory.
        dir: PathBuf,
        /// Epochs done before the divergence.
        epochs_done: usize,
    },
    /// A pool refused a setting or a batch.
    #[error(transparent)]
    Pool(#[from] maple_data::pools::PoolError),
    /// The context-aware agent refused its config or a batch.
    #[error(transparent)]
    Agent(#[from] maple_agents::ContextSacError),
    /// The plain SAC agent refused its config.
    #[error(transparent)]
    Sac(#[from] maple_agents::sac::SacError),
    /// The TD3+BC agent refused its config or a file.
    #[error(transparent)]
    Td3Bc(#[from] maple_agents::td3bc::Td3BcError),
    /// The IQL agent refused its config or a file.
    #[error(transparent)]
    Iql(#[from] maple_agents::iql::IqlError),
    /// A rollout failed.
    #[error(transparent)]
    Rollout(#[from] crate::rollout::RolloutError),
    /// The evaluation environment could not be built.
    #[error(transparent)]
    EnvBuild(#[from] crate::env::EnvBuildError),
    /// The evaluation environment is not of the task.
    #[error(
        "the evaluation environment {env} (S = {}, A = {}) is not {}'s (S = {}, A = {})",
        dims.0, dims.1, task.name(), task.obs_dim(), task.act_dim()
    )]
    EnvMismatch {
        /// The run's task.
        task: Task,
        /// The environment's label.
        env: String,
        /// Its `(S, A)`.
        dims: (usize, usize),
    },
    /// An evaluation failed.
    #[error("evaluation: {0}")]
    Eval(#[from] crate::eval::EvalError),
    /// Another process is training this run directory ([`crate::run::RunLock`]).
    #[error("{dir} is being trained by {holder}; wait for it, or stop it first")]
    Locked {
        /// The run directory.
        dir: PathBuf,
        /// Who holds its lock (pid, host, since when).
        holder: String,
    },
    /// A run-directory file could not be read or written.
    #[error("{path}: {reason}")]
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

/// Why an online training run (online SAC, Treasure Explorer PPO) could not start or continue.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// An agent configuration or buffer was rejected.
    #[error(transparent)]
    Agent(#[from] maple_agents::AgentError),
    /// The environment rejected an action.
    #[error(transparent)]
    Env(#[from] maple_env::EnvError),
    /// A run configuration field is out of range.
    #[error("invalid config: {field} = {value}: {why}")]
    Config {
        /// The field, e.g. `treasure.iterations`.
        field: &'static str,
        /// Its value.
        value: String,
        /// What a valid value is.
        why: &'static str,
    },
}
