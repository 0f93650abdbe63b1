//! The library entry point of an offline run, in the order of Algorithm 1's setup: read the
//! dataset → the Q-learning transitions → MAPLE's trajectory segmentation → the dynamics
//! ensemble (fitted, or reused from `<out>/dynamics/` when data and settings match) → the
//! algorithm resolved, built and run ([`crate::algos::train`]). Every front end (`maple train`,
//! `maple quickstart`, `maple_rs.train`) builds a [`RunRequest`] ([`spec`] turns its flags or
//! keywords into one) and calls [`train_into`]: the run directory inspected (fresh, the same
//! run to resume, the same run finished, or another run: refused), then [`train_offline`],
//! which holds the directory's [`RunLock`] throughout, up to an optional epoch.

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
use crate::run::identity::{Existing, RunRequest, inspect};
use crate::run::{self, Control, EpochMetrics, Observer, RunLock, RunOptions, RunOutcome};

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

impl OfflineRequest {
    /// The request that trains `request` into `out` (resuming its newest checkpoint when
    /// `resume`), evaluated in the task's MuJoCo simulation.
    pub fn of(request: &RunRequest, out: &Path, resume: bool) -> Self {
        OfflineRequest {
            algo: request.algo,
            task: request.task,
            dataset: PathBuf::from(&request.dataset),
            cfg: request.settings.clone(),
            dynamics: request.dynamics.clone(),
            mopo_kind: request.mopo_kind,
            env: None,
            out: out.to_path_buf(),
            resume,
        }
    }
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
    /// [`train_into`] found the same run unfinished, `epochs_done` of `epochs` epochs done,
    /// and resumes it.
    fn on_resume(&mut self, _epochs_done: usize, _epochs: usize) {}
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
            let dir = req.out.join(crate::run::dir::DYNAMICS_DIR);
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

/// What [`train_into`] did with its run directory.
#[derive(Debug)]
pub enum Outcome {
    /// It trained (a fresh run, or the same run resumed): the driver's outcome, finished or
    /// stopped (by the observer or at the epoch asked for).
    Trained(Box<RunOutcome>),
    /// The directory already holds this run, finished: nothing trained.
    AlreadyFinished {
        /// Epochs done.
        epochs_done: usize,
    },
    /// The directory holds this run with at least the epochs asked for done: nothing trained.
    AlreadyAt {
        /// Epochs done.
        epochs_done: usize,
    },
}

/// Trains `request` into the run directory `out`, for every front end: `out` is inspected
/// first ([`inspect`]: a fresh directory starts, the same unfinished run resumes from its
/// newest checkpoint, the same finished run trains nothing, another run or a diverged one is
/// an error), then [`train_offline`] runs, stopping after `until_epoch` epochs in all when
/// given (a directory already that far trains nothing).
pub fn train_into(
    request: &RunRequest,
    out: &Path,
    until_epoch: Option<usize>,
    observer: &mut dyn OfflineObserver,
) -> Result<Outcome, OfflineError> {
    let existing = inspect(out, request).map_err(|source| OfflineError::Run {
        algo: request.algo.name(),
        out: out.to_path_buf(),
        source: Box::new(source),
    })?;
    let (resume, epochs_done) = match existing {
        Existing::Fresh => (false, 0),
        Existing::Resume { epochs_done } => (true, epochs_done),
        Existing::Finished { epochs_done } => return Ok(Outcome::AlreadyFinished { epochs_done }),
    };
    if until_epoch.is_some_and(|u| epochs_done >= u) {
        return Ok(Outcome::AlreadyAt { epochs_done });
    }
    if resume {
        observer.on_resume(epochs_done, request.settings.schedule.epochs);
    }
    let mut until = Until { inner: observer, until: until_epoch };
    let outcome = train_offline(&OfflineRequest::of(request, out, resume), &mut until)?;
    Ok(Outcome::Trained(Box::new(outcome)))
}

/// The caller's observer, with the driver asked to stop once `until` epochs are done.
struct Until<'a> {
    inner: &'a mut dyn OfflineObserver,
    until: Option<usize>,
}

impl Observer for Until<'_> {
    fn on_start(&mut self, start_epoch: usize, epochs: usize) {
        self.inner.on_start(start_epoch, epochs);
    }

    fn on_epoch(&mut self, m: &EpochMetrics, epochs: usize) -> Control {
        let control = self.inner.on_epoch(m, epochs);
        match self.until {
            Some(u) if m.epoch + 1 >= u => Control::Stop,
            _ => control,
        }
    }
}

impl OfflineObserver for Until<'_> {
    fn on_dynamics_start(&mut self, cfg: &DynamicsConfig, dir: &Path) {
        self.inner.on_dynamics_start(cfg, dir);
    }

    fn on_dynamics_epoch(&mut self, log: &EpochLog) {
        self.inner.on_dynamics_epoch(log);
    }

    fn on_dynamics_done(&mut self, outcome: &FitOutcome) {
        self.inner.on_dynamics_done(outcome);
    }

    fn on_stale_lock(&mut self, previous: &str) {
        self.inner.on_stale_lock(previous);
    }
}
