//! The run driver shared by every offline algorithm: it owns the run directory, the epoch
//! loop of Algorithm 1, the metrics, the checkpoints, the divergence guard and resume, and
//! names no algorithm. An algorithm says what differs through [`Algorithm`] — one epoch's
//! rollouts and updates, its evaluation policy, the end-of-epoch work (MAPLE's hidden refresh)
//! and its training state — and is built by [`crate::algos::build`].
//!
//! | module | what |
//! |---|---|
//! | [`epoch`] | the epoch loop, on one screen in the paper's order |
//! | [`metrics`] | [`UpdateMeans`], [`EpochMetrics`] and the `metrics.csv` columns ([`METRIC_COLUMNS`]) |
//! | [`guard`] | the divergence guard ([`check_updates`], [`non_finite_tensor`]) |
//! | [`dir`] | the only writer of a run directory: its file names, [`Meta`] (`meta.json`), the resume checkpoints, the inference checkpoint |
//! | [`resolved`] | [`ResolvedConfig`] (`config.toml`) |
//! | [`record`] | the only reader of a run directory: [`RunRecord`], [`RunInfo`] (older layouts read here), [`Metrics`] by column name, [`RunEvaluation`] |
//! | [`evaluate`] | [`evaluate_run`]: `maple eval` of a run directory |
//! | [`identity`] | the run id and what an existing run directory holds |
//! | [`tensorboard`] | the TensorBoard events file, derived from `metrics.csv` after every epoch |
//! | [`lock`] | [`RunLock`]: one process trains a run directory at a time (stale locks of killed processes are free) |
//!
//! Run directory: `config.toml` ([`ResolvedConfig`]), `meta.json` ([`Meta`], rewritten at the
//! start, after every epoch and at the end), `metrics.csv` (and the same scalars as TensorBoard
//! events in [`tensorboard::EVENTS_FILE`]), `checkpoints/epoch-NNNN/` (resume
//! state: see [`CHECKPOINTS_KEPT`]) and at the end `checkpoints/agent.safetensors` +
//! `checkpoints/agent.json` (the inference checkpoint `maple eval` loads: `ContextSac::load`
//! for `maple`, `Sac::load` for the others).
//!
//! Seed split (`Rng::new(seed)`): `fork(1)` agent initialisation, `fork(2)` rollout starts,
//! `fork(3)` rollout noise, `fork(4)` batch rows, `fork(5)` update noise, `fork(6)` evaluation.

use std::path::{Path, PathBuf};

use dir::{RunDir, io_err, write_atomic};

use maple_core::Rng;
use maple_nn::Checkpoint;

use crate::error::RunError;
use crate::rollout::RolloutStats;

pub mod dir;
pub mod epoch;
pub mod evaluate;
pub mod guard;
pub mod identity;
pub mod lock;
pub mod metrics;
pub mod record;
pub mod resolved;
pub mod tensorboard;

pub use dir::{CHECKPOINTS_KEPT, Meta, Status, checkpoint_name, eval_file_name};
pub use evaluate::evaluate_run;
pub use guard::{check_updates, non_finite_tensor};
pub use lock::RunLock;
pub use metrics::{EpochMetrics, METRIC_COLUMNS, UpdateMeans};
pub use record::{Metrics, RunEvaluation, RunInfo, RunRecord, read_meta, read_metrics};
pub use resolved::{AgentConfig, ResolvedConfig};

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

    pub(crate) fn states(&self) -> [[u64; 4]; 4] {
        [self.starts.state(), self.rollout.state(), self.batch.state(), self.update.state()]
    }

    pub(crate) fn from_states(s: [[u64; 4]; 4]) -> Self {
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
    fn rollouts(&mut self, rngs: &mut RunRngs) -> Result<RolloutStats, RunError>;
    /// Phase 2: `n` updates; the epoch means.
    fn updates(&mut self, n: usize, rngs: &mut RunRngs) -> Result<UpdateMeans, RunError>;
    /// Phase 3: the policy the driver evaluates deterministically ([`crate::eval::evaluate`]).
    fn policy(&self) -> crate::eval::Policy<'_>;
    /// Phase 4: work after the evaluation of `epoch`; returns whether the env pool's hidden
    /// states were refreshed.
    fn end_epoch(&mut self, epoch: usize) -> Result<bool, RunError>;
    /// Rows in the model buffer.
    fn model_rows(&self) -> usize;
    /// Agent updates so far.
    fn updates_done(&self) -> u64;
    /// The agent's parameters (checked finite before anything is saved).
    fn agent_checkpoint(&self) -> Checkpoint;
    /// Writes the inference checkpoint (`ContextSac::save` / `Sac::save`) to `path`.
    fn save_agent(&self, path: &Path) -> Result<(), RunError>;
    /// Writes everything a resumed run needs besides the driver's streams into folder `dir`.
    fn save_state(&self, dir: &Path) -> Result<(), RunError>;
    /// Restores what [`Algorithm::save_state`] wrote.
    fn load_state(&mut self, dir: &Path) -> Result<(), RunError>;
}

/// What the observer tells the driver after an epoch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    /// Go on.
    Continue,
    /// Write a checkpoint and stop (the run can be resumed).
    Stop,
}

/// Progress hooks of [`drive`].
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

/// How [`drive`] starts, and test hooks.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Continue from the newest checkpoint in the run directory (its `config.toml` must equal
    /// the resolved config).
    pub resume: bool,
    /// Test hook: turns the update means of this epoch into NaN, to exercise the guard.
    pub inject_nan_at_epoch: Option<usize>,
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

/// Runs `algorithm` (built from `resolved` by [`crate::algos::build`]) into `run_dir`: fresh,
/// or with `opts.resume` from the newest checkpoint there. A diverged run returns
/// [`RunError::Diverged`] (naming the epoch and the metric) with `meta.json` saying
/// `diverged`; the checkpoints on disk are the last good ones.
pub fn drive(
    resolved: &ResolvedConfig,
    mut algorithm: Box<dyn Algorithm + '_>,
    run_dir: &Path,
    observer: &mut dyn Observer,
    opts: &RunOptions,
) -> Result<RunOutcome, RunError> {
    let cfg = &resolved.settings;
    let (dir, resumes) = open_run_dir(resolved, run_dir, opts)?;
    let Start { mut rngs, mut csv, epoch: start, last_checkpoint } =
        restore(&dir, algorithm.as_mut(), cfg.schedule.seed, opts)?;
    let mut meta = first_meta(resolved, algorithm.updates_done(), start, last_checkpoint, resumes);
    dir.write_meta(&mut meta)?;
    observer.on_start(start, cfg.schedule.epochs);
    let l = epoch::Loop { resolved, dir: &dir, rngs: &mut rngs, csv: &mut csv, meta: &mut meta };
    let result = epoch::epochs(l, algorithm.as_mut(), start, observer, opts);
    record_outcome(&mut meta, &result);
    dir.write_meta(&mut meta)?;
    result
}

/// Creates the run directory (dropping half-written checkpoints) and writes `config.toml`, or
/// on resume checks that the one there equals `resolved`; returns the directory and how many
/// times the run has now been resumed.
fn open_run_dir(
    resolved: &ResolvedConfig,
    run_dir: &Path,
    opts: &RunOptions,
) -> Result<(RunDir, usize), RunError> {
    let dir = RunDir { root: run_dir.to_path_buf() };
    std::fs::create_dir_all(dir.checkpoints()).map_err(|e| io_err(run_dir, e))?;
    dir.remove_partial_checkpoints()?;
    let cfg_path = run_dir.join(dir::CONFIG_FILE);
    let text = toml::to_string(resolved).map_err(|e| io_err(&cfg_path, e))?;
    let mut resumes = 0;
    if opts.resume {
        if ResolvedConfig::read(run_dir)? != *resolved {
            return Err(RunError::ResumeMismatch { path: cfg_path });
        }
        if let Some(m) = record::read_meta(run_dir) {
            resumes = m.resumes + 1;
        }
    } else {
        write_atomic(&cfg_path, text.as_bytes())?;
    }
    Ok((dir, resumes))
}

/// Where the epoch loop starts: fresh, or the newest checkpoint's state.
struct Start {
    rngs: RunRngs,
    /// `metrics.csv` so far.
    csv: String,
    /// Epochs already done.
    epoch: usize,
    /// The checkpoint restored, relative to the run directory.
    last_checkpoint: Option<String>,
}

/// With `opts.resume` and a checkpoint in `dir`, loads the newest one into `algorithm` and
/// rewrites `metrics.csv` (in today's columns) and the TensorBoard file from it; else a fresh
/// start from `seed`.
fn restore(
    dir: &RunDir,
    algorithm: &mut dyn Algorithm,
    seed: u64,
    opts: &RunOptions,
) -> Result<Start, RunError> {
    let mut csv = METRIC_COLUMNS.join(",");
    csv.push('\n');
    let fresh = Start { rngs: RunRngs::new(seed), csv, epoch: 0, last_checkpoint: None };
    let newest = if opts.resume { dir.latest_checkpoint() } else { None };
    let Some((n, path)) = newest else {
        return Ok(fresh);
    };
    algorithm.load_state(&path)?;
    let (p, checkpoint_csv) = dir::read_checkpoint_progress(&path)?;
    // A checkpoint written before a column was added keeps its rows, in today's columns.
    let csv = metrics::with_current_columns(&checkpoint_csv);
    write_atomic(&dir.root.join(dir::METRICS_FILE), csv.as_bytes())?;
    write_atomic(&dir.root.join(tensorboard::EVENTS_FILE), &tensorboard::events_from_csv(&csv))?;
    Ok(Start {
        rngs: RunRngs::from_states(p.rngs),
        csv,
        epoch: n,
        last_checkpoint: Some(format!("{}/{}", dir::CHECKPOINTS_DIR, checkpoint_name(n))),
    })
}

/// `meta.json` of a run starting (or resuming) at epoch `start`.
fn first_meta(
    resolved: &ResolvedConfig,
    updates: u64,
    start: usize,
    last_checkpoint: Option<String>,
    resumes: usize,
) -> Meta {
    let cfg = &resolved.settings;
    Meta {
        version: env!("CARGO_PKG_VERSION").into(),
        algo: resolved.algo,
        task: resolved.task,
        dataset: resolved.dataset.clone(),
        seed: cfg.schedule.seed,
        epochs: cfg.schedule.epochs,
        epochs_done: start,
        updates,
        status: Status::Running,
        error: None,
        last_checkpoint,
        threads: maple_nn::parallel::threads(),
        started_at: dir::now(),
        updated_at: 0,
        resumes,
        git_revision: identity::GIT_REVISION.into(),
        machine: identity::machine(),
        finished_at: None,
    }
}

/// The run's end in `meta`: finished or stopped, diverged, or failed with the error.
fn record_outcome(meta: &mut Meta, result: &Result<RunOutcome, RunError>) {
    match result {
        Ok(o) => {
            meta.status = o.status;
            if o.status == Status::Finished {
                meta.finished_at = Some(dir::now());
            }
        }
        Err(e @ RunError::Diverged { .. }) => {
            meta.status = Status::Diverged;
            meta.error = Some(e.to_string());
        }
        Err(e) => {
            meta.status = Status::Failed;
            meta.error = Some(e.to_string());
        }
    }
}
