//! The library entry point of an offline run, in the order of Algorithm 1's setup: read the
//! dataset → the Q-learning transitions → MAPLE's trajectory segmentation → the dynamics
//! ensemble (fitted, or reused from `<out>/dynamics/` when data and settings match) → the
//! algorithm resolved, built and run ([`crate::algos::train`]). `maple train` and `maple quickstart`
//! go through [`train_offline`], which holds the run directory's [`RunLock`] throughout; a Rust caller resolves its settings with
//! [`crate::config::resolve_loop`] and calls the same function. [`spec`] turns a front end's
//! choices (`maple train`'s flags, `maple_rs.train`'s keywords) into the run's identity.

pub mod spec;

use std::path::{Path, PathBuf};

use maple_data::{
    DataError, NextObsView, ReadOptions, SegmentOptions, Trajectories, read_dataset, segment,
};
use maple_dynamics::{
    DynamicsConfig, DynamicsError, EpochLog, FitObserver, FitOutcome, fit_or_load,
};
use maple_env::Task;

use crate::algos::{self, RunInputs};
use crate::config::{Algo, DatasetKind, RunConfig};
use crate::env::EnvConfig;
use crate::error::RunError;
use crate::run::{self, Observer, RunLock, RunOptions, RunOutcome};

/// One offline run: what to train, on which data, into which directory.
#[derive(Clone, Debug, PartialEq)]
pub struct OfflineRequest {
    /// The algorithm.
    pub algo: Algo,
    /// The task (the dataset's dimensions must be its).
    pub task: Task,
    /// A D4RL HDF5 file, a Minari dataset folder or an NPZ archive; recorded in `config.toml`
    /// as given (callers pass a canonical path).
    pub dataset: PathBuf,
    /// The resolved loop settings ([`crate::config::resolve_loop`]).
    pub cfg: RunConfig,
    /// The ensemble's fit settings (`None` for `sac-offline`, which uses no model).
    pub dynamics: Option<DynamicsConfig>,
    /// The dataset kind that picked MOPO's row (`mopo` only; recorded in `config.toml`).
    pub mopo_kind: Option<DatasetKind>,
    /// The evaluation environment; `None`: the task's MuJoCo simulation
    /// ([`EnvConfig::mujoco`]).
    pub env: Option<EnvConfig>,
    /// The run directory.
    pub out: PathBuf,
    /// Continue from the newest checkpoint in `out`.
    pub resume: bool,
}

/// Why an offline run could not start or finish.
#[derive(Debug, thiserror::Error)]
pub enum OfflineError {
    /// The dataset could not be read or interpreted.
    #[error("reading {path}: {source}")]
    Data {
        /// The dataset.
        path: PathBuf,
        /// The cause.
        source: Box<DataError>,
    },
    /// The dataset belongs to another task.
    #[error(
        "{path} has observations of {obs} and actions of {act} dims; {task} needs {need_obs} \
         and {need_act}"
    )]
    Dims {
        /// The dataset.
        path: PathBuf,
        /// Its observation width.
        obs: usize,
        /// Its action width.
        act: usize,
        /// The task.
        task: Task,
        /// The task's observation width.
        need_obs: usize,
        /// The task's action width.
        need_act: usize,
    },
    /// The ensemble could not be fitted or loaded.
    #[error("fitting the dynamics ensemble into {dir}: {source}")]
    Dynamics {
        /// `<out>/dynamics`.
        dir: PathBuf,
        /// The cause.
        source: Box<DynamicsError>,
    },
    /// The run itself failed (settings, divergence, files).
    #[error("training {algo} into {out}: {source}")]
    Run {
        /// The algorithm's name.
        algo: &'static str,
        /// The run directory.
        out: PathBuf,
        /// The cause.
        source: Box<RunError>,
    },
}

/// Progress of [`train_offline`]: the run driver's hooks plus the ensemble's.
pub trait OfflineObserver: Observer {
    /// Before the ensemble is fitted or loaded into `dir`.
    fn on_dynamics_start(&mut self, _cfg: &DynamicsConfig, _dir: &Path) {}
    /// After every epoch of the ensemble's fit (not called when it is loaded).
    fn on_dynamics_epoch(&mut self, _log: &EpochLog) {}
    /// After it was fitted or loaded.
    fn on_dynamics_done(&mut self, _outcome: &FitOutcome) {}
    /// The run directory's lock file names a process that no longer holds it (`previous`: it
    /// was killed, or ended without removing the file); the run continues.
    fn on_stale_lock(&mut self, _previous: &str) {}
}

impl OfflineObserver for run::Quiet {}

/// The fit's observer inside [`train_offline`]: each fit epoch goes to the run's observer.
struct FitEpochs<'a, O: OfflineObserver + ?Sized>(&'a mut O);

impl<O: OfflineObserver + ?Sized> FitObserver for FitEpochs<'_, O> {
    fn on_epoch(&mut self, log: &EpochLog) {
        self.0.on_dynamics_epoch(log);
    }
}

/// The segmented trajectories of a dataset, checked against the task.
pub fn load_trajectories(path: &Path, task: Task) -> Result<Trajectories, OfflineError> {
    let data_err =
        |source| OfflineError::Data { path: path.to_path_buf(), source: Box::new(source) };
    let data = read_dataset(path, &ReadOptions::default()).map_err(data_err)?;
    let t = data.transitions(NextObsView::QLearning).map_err(data_err)?;
    if (t.obs_dim, t.act_dim) != (task.obs_dim(), task.act_dim()) {
        return Err(OfflineError::Dims {
            path: path.to_path_buf(),
            obs: t.obs_dim,
            act: t.act_dim,
            task,
            need_obs: task.obs_dim(),
            need_act: task.act_dim(),
        });
    }
    Ok(segment(t, SegmentOptions::reference()))
}

/// Trains `req` end to end (see the module docs) and returns the driver's outcome.
pub fn train_offline(
    req: &OfflineRequest,
    observer: &mut dyn OfflineObserver,
) -> Result<RunOutcome, OfflineError> {
    let run_err = |source| OfflineError::Run {
        algo: req.algo.name(),
        out: req.out.clone(),
        source: Box::new(source),
    };
    req.cfg.validate().map_err(run_err)?;
    // Held until the run returns: no other process trains (or fits the ensemble of) `out`.
    let lock = RunLock::acquire(&req.out).map_err(run_err)?;
    if let Some(previous) = lock.stale_holder() {
        observer.on_stale_lock(previous);
    }
    let traj = load_trajectories(&req.dataset, req.task)?;
    let label = req.dataset.to_string_lossy().to_string();
    let fitted = match &req.dynamics {
        None => None,
        Some(dcfg) => {
            let dir = req.out.join("dynamics");
            observer.on_dynamics_start(dcfg, &dir);
            let mut fit_observer = FitEpochs(&mut *observer);
            let f = fit_or_load(&dir, &traj.transitions, &label, dcfg, &mut fit_observer).map_err(
                |source| OfflineError::Dynamics { dir: dir.clone(), source: Box::new(source) },
            )?;
            observer.on_dynamics_done(&f);
            Some(f)
        }
    };
    let env = req.env.clone().unwrap_or_else(|| EnvConfig::mujoco(req.task));
    let inputs = RunInputs {
        task: req.task,
        traj: &traj,
        ensemble: fitted.as_ref().map(|f| &f.ensemble),
        env: &env,
        dataset: &label,
        dynamics: req.dynamics.clone(),
        mopo_kind: req.mopo_kind,
    };
    let opts = RunOptions { resume: req.resume, ..RunOptions::default() };
    algos::train(req.algo, &req.cfg, &inputs, &req.out, observer, &opts).map_err(run_err)
}
