//! The library entry point of an offline run, in the order of Algorithm 1's setup: read the
//! dataset → the Q-learning transitions → MAPLE's trajectory segmentation → the dynamics
//! ensemble (fitted, or reused from `<out>/dynamics/` when data and settings match) → the
//! algorithm resolved, built and run ([`crate::algos::train`]). Every front end (`maple train`,
//! `maple quickstart`, `maple_rs.train`) builds a [`RunRequest`] ([`spec`] turns its flags or
//! keywords into one) and calls [`train_into`]: the run directory inspected (fresh, the same
//! run to resume, the same run finished, or another run: refused), then [`train_offline`],
//! which holds the directory's [`RunLock`] throughout, up to an optional epoch.

mod keys;
pub mod spec;

use std::path::{Path, PathBuf};

use maple_data::{
    DataError, NextObsView, ReadOptions, SegmentOptions, Trajectories, read_dataset, segment,
};
use maple_dynamics::{
    DynamicsConfig, DynamicsError, EpochLog, FitObserver, FitOutcome, fingerprint, fit_or_load,
};
use maple_env::Task;

use crate::algos::{self, RunInputs};
use crate::config::{Algo, DatasetKind, RunConfig};
use crate::env::EnvConfig;
use crate::error::RunError;
use crate::run::identity::{Existing, RunRequest, inspect};
use crate::run::{self, Control, EpochMetrics, Observer, RunLock, RunOptions, RunOutcome};
use crate::store::{EnsembleStore, StoreError, StoreObserver};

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
    /// Where fitted ensembles are shared between runs ([`EnsembleStore`]); `None`: the run
    /// fits its own in `<out>/dynamics/`.
    pub ensemble_store: Option<EnsembleStore>,
}

impl OfflineRequest {
    /// The request that trains `request` into `out` (resuming its newest checkpoint when
    /// `resume`), evaluated in the task's MuJoCo simulation, fitting its own ensemble.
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
            ensemble_store: None,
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
    /// The shared ensemble could not be provided.
    #[error(transparent)]
    Store(#[from] StoreError),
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
    /// Before the ensemble is fitted or loaded into `dir` (the store's entry, when the run
    /// has an [`EnsembleStore`]).
    fn on_dynamics_start(&mut self, _cfg: &DynamicsConfig, _dir: &Path) {}
    /// After every epoch of the ensemble's fit (not called when it is loaded).
    fn on_dynamics_epoch(&mut self, _log: &EpochLog) {}
    /// After it was fitted or loaded.
    fn on_dynamics_done(&mut self, _outcome: &FitOutcome) {}
    /// The run's ensemble comes from the store's `entry`, which another process (`holder`) is
    /// fitting: the run waits for it.
    fn on_store_wait(&mut self, _entry: &Path, _holder: &str) {}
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

impl<O: OfflineObserver + ?Sized> StoreObserver for FitEpochs<'_, O> {
    fn on_wait(&mut self, entry: &Path, holder: &str) {
        self.0.on_store_wait(entry, holder);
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
            // The store only for a run that has no ensemble (nor fit) of its own yet.
            let store = req.ensemble_store.as_ref().filter(|s| s.serves(&dir));
            let fits_in = store
                .map_or(dir.clone(), |s| s.entry(&fingerprint(&traj.transitions, &label), dcfg));
            observer.on_dynamics_start(dcfg, &fits_in);
            let mut fit_observer = FitEpochs(&mut *observer);
            if let Some(store) = store {
                store.provide(&dir, &traj.transitions, &label, dcfg, &mut fit_observer)?;
            }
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

/// How [`train_into`] runs, beside the request: nothing here changes a result.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TrainOptions {
    /// Stop once this many epochs are done in all (a directory already that far trains
    /// nothing); `None`: train all the request's epochs.
    pub until_epoch: Option<usize>,
    /// Share fitted ensembles with other runs through this store; `None`: fit into
    /// `<out>/dynamics/`.
    pub ensemble_store: Option<EnsembleStore>,
}

/// Trains `request` into the run directory `out`, for every front end: `out` is inspected
/// first ([`inspect`]: a fresh directory starts, the same unfinished run resumes from its
/// newest checkpoint, the same finished run trains nothing, another run or a diverged one is
/// an error), then [`train_offline`] runs, stopping after [`TrainOptions::until_epoch`] epochs
/// in all when given.
pub fn train_into(
    request: &RunRequest,
    out: &Path,
    opts: &TrainOptions,
    observer: &mut dyn OfflineObserver,
) -> Result<Outcome, OfflineError> {
    let until_epoch = opts.until_epoch;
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
    let req = OfflineRequest {
        ensemble_store: opts.ensemble_store.clone(),
        ..OfflineRequest::of(request, out, resume)
    };
    let outcome = train_offline(&req, &mut until)?;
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

    fn on_store_wait(&mut self, entry: &Path, holder: &str) {
        self.inner.on_store_wait(entry, holder);
    }
}
