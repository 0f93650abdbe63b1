//! `maple_rs.train`: an offline run through the library entry point `maple train` uses — the
//! spec's [`RunRequest`] trained by [`train_into`]
//! (the run directory inspected: fresh, resumed, finished, or another run: refused) with the
//! GIL released. After every epoch the observer takes the GIL
//! briefly: it writes a progress line to `sys.stderr` (the default; one per fit epoch too), or
//! calls the `progress(epoch, metrics)` callback, and calls `Python::check_signals`; a Ctrl-C (or an exception from the callback) asks the driver to
//! stop with a checkpoint ([`Control::Stop`], as `maple train` does on a signal), and the
//! exception is raised once the checkpoint is written. Ctrl-C during the dynamics fit is seen
//! at the first epoch's end.

use std::path::{Path, PathBuf};

use maple_dynamics::{EpochLog, FitOutcome};
use maple_train::offline::{OfflineObserver, TrainOptions, train_into};
use maple_train::run::identity::RunRequest;
use maple_train::run::{Control, EpochMetrics, METRIC_COLUMNS, Observer};
use maple_train::store::EnsembleStore;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::{maple_error, value_error};
use crate::settings::{Progress, train_call};

/// The driver's observer: the progress lines or callback, and the Ctrl-C check.
struct PyObserver {
    progress: Progress,
    /// The exception that stopped the run (KeyboardInterrupt, or the callback's), raised after
    /// the driver returns.
    error: Option<PyErr>,
}

impl PyObserver {
    /// Calls the callback (if any) and checks for signals, with the GIL held.
    fn on_epoch_py(&self, py: Python<'_>, m: &EpochMetrics, epochs: usize) -> PyResult<()> {
        match &self.progress {
            Progress::Callback(cb) => {
                cb.call1(py, (m.epoch, metrics_dict(py, m)?))?;
            }
            Progress::Print => say(py, &epoch_line(m, epochs))?,
            Progress::Off => {}
        }
        py.check_signals()
    }
}

/// Writes `line` to Python's `sys.stderr` (where a notebook shows it) and flushes it.
fn say(py: Python<'_>, line: &str) -> PyResult<()> {
    let err = py.import("sys")?.getattr("stderr")?;
    err.call_method1("write", (format!("{line}\n"),))?;
    err.call_method0("flush")?;
    Ok(())
}

/// The training epoch's line: epoch/total, rollout length and penalty, α, score, seconds.
fn epoch_line(m: &EpochMetrics, epochs: usize) -> String {
    format!(
        "maple_rs: epoch {}/{epochs}: mean rollout length {:.2}, penalty {:.3}, alpha {:.3}, \
         score {:.1}; {:.1} s",
        m.epoch + 1,
        m.rollout.valid_steps as f64 / m.rollout.rows.max(1) as f64,
        m.rollout.penalty_mean,
        m.train.alpha,
        m.eval_normalized_score,
        m.epoch_secs
    )
}

impl Observer for PyObserver {
    fn on_epoch(&mut self, m: &EpochMetrics, epochs: usize) -> Control {
        if self.error.is_none() {
            self.error = Python::attach(|py| self.on_epoch_py(py, m, epochs).err());
        }
        if self.error.is_some() { Control::Stop } else { Control::Continue }
    }
}

impl OfflineObserver for PyObserver {
    fn on_dynamics_start(&mut self, cfg: &maple_dynamics::DynamicsConfig, dir: &Path) {
        if matches!(self.progress, Progress::Print) && self.error.is_none() {
            let line = format!(
                "maple_rs: dynamics: fitting or loading {} members into {}",
                cfg.members,
                dir.display()
            );
            self.error = Python::attach(|py| say(py, &line).err());
        }
    }

    fn on_dynamics_epoch(&mut self, log: &EpochLog) {
        if matches!(self.progress, Progress::Print) && self.error.is_none() {
            let n = log.holdout_mse.len().max(1);
            let mse = log.holdout_mse.iter().map(|&x| f64::from(x)).sum::<f64>() / n as f64;
            let line = format!(
                "maple_rs: dynamics: fit epoch {}: holdout MSE {mse:.4}, {} of {n} members \
                 improved; {:.1} s",
                log.epoch + 1,
                log.improved,
                log.secs
            );
            self.error = Python::attach(|py| say(py, &line).err());
        }
    }

    fn on_dynamics_done(&mut self, _f: &FitOutcome) {
        // A Ctrl-C during the fit: stop after the first epoch.
        if self.error.is_none() {
            self.error = Python::attach(|py| py.check_signals().err());
        }
    }
}

/// The epoch's `metrics.csv` row as a dict of floats (the same column names).
fn metrics_dict<'py>(py: Python<'py>, m: &EpochMetrics) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, value) in METRIC_COLUMNS.iter().zip(m.csv_row().split(',')) {
        d.set_item(*name, value.parse::<f64>().unwrap_or(f64::NAN))?;
    }
    Ok(d)
}

/// Trains `algo` on `dataset` for the task `env` into the run directory `out` and returns
/// `out`: the same run `maple train --algo ALGO --dataset DATASET --env ENV --out OUT` with
/// the flags given as keywords trains (same `config.toml`, same run identity).
///
/// Keywords: `maple train`'s flags (`epochs`, `updates`, `rollout_batch`, `eval_episodes`,
/// `eval_every`, `checkpoint_every`, `models`, `maple_200`, `kind`, `dynamics_max_epochs`,
/// `seed`, `dynamics_seed`, `preset`, `reduced`, `config`, `set`, `until_epoch`,
/// `ensemble_store`); any other
/// keyword is a `[settings]` key of the run config (`eval_max_steps=20`, `mlp_hidden=[16]`);
/// `progress`: `True` (default) writes a line per fit epoch and per training epoch to
/// `sys.stderr`, `False` nothing, and a callback `progress(epoch, metrics)` is called after
/// every training epoch instead (`epoch` 0-based, `metrics` the `metrics.csv` row as a dict). A directory holding the same unfinished run is resumed,
/// a finished one is returned untouched, another run is refused (`MapleError`). Ctrl-C stops
/// after the current epoch with a checkpoint (the same call resumes) and raises
/// `KeyboardInterrupt`. Errors: `ValueError` (bad names, settings, values), `MapleError`
/// (dataset, run directory, training).
#[pyfunction]
#[pyo3(signature = (algo, dataset, env, out, **settings))]
pub fn train(
    py: Python<'_>,
    algo: &str,
    dataset: PathBuf,
    env: &str,
    out: PathBuf,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<String> {
    let call = train_call(algo, dataset, env, settings)?;
    let request = call.spec.request().map_err(|e| value_error(e.to_string()))?;
    let mut observer = PyObserver { progress: call.progress, error: None };
    let opts = TrainOptions {
        until_epoch: call.until_epoch,
        ensemble_store: call.ensemble_store.map(EnsembleStore::new),
    };
    let result = py.detach(|| run(&request, &out, &opts, &mut observer));
    if let Some(e) = observer.error {
        return Err(e);
    }
    result.map(|()| shown(&out))
}

/// A path as Python gets it back.
fn shown(p: &std::path::Path) -> String {
    p.to_string_lossy().into_owned()
}

/// [`train_into`] with its error as a [`crate::errors::MapleError`].
fn run(
    request: &RunRequest,
    out: &Path,
    opts: &TrainOptions,
    observer: &mut PyObserver,
) -> PyResult<()> {
    train_into(request, out, opts, observer).map(|_| ()).map_err(|e| maple_error(&e))
}
