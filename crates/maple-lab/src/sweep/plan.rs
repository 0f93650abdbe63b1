//! The runs of a sweep and where each stands, read from the run directories.
//!
//! Run `i` of a sweep is `maple train <point i's flags> --out <dir>/<run id>`, the run id being
//! `maple train`'s own (algorithm, dataset, seed and a hash of the resolved settings), so the
//! same request always lands in the same directory — whoever trains it. Its state:
//! new (no directory), partial at epoch k, finished, diverged (the divergence guard stopped it;
//! rerunning would diverge the same way, so it is reported, not retried), failed (the last
//! attempt ended with an error: `<dir>/.sweep/failed/<run id>.txt` holds it; retried), or
//! running (another process holds its lock).

use std::path::{Path, PathBuf};

use maple_train::RunError;
use maple_train::run::identity::{self as run_id, Existing, RunRequest};
use maple_train::run::{RunLock, read_metrics};

use super::file::{Point, SweepFile};
use crate::LabError;

/// Where a run of a sweep stands.
#[derive(Clone, Debug, PartialEq)]
pub enum State {
    /// Not started.
    New,
    /// Some epochs done, not finished.
    Partial {
        /// Epochs done.
        epochs_done: usize,
    },
    /// All epochs done.
    Finished,
    /// Stopped by the divergence guard.
    Diverged {
        /// Epochs done before it.
        epochs_done: usize,
    },
    /// The last attempt failed (retried by the next `sweep run`).
    Failed {
        /// Epochs done.
        epochs_done: usize,
        /// The error, first line.
        why: String,
    },
    /// Another process is training it now.
    Running {
        /// The lock's holder.
        holder: String,
    },
}

impl State {
    /// A short word for listings (`partial 3/10`).
    pub fn describe(&self, epochs: usize) -> String {
        match self {
            State::New => "new".into(),
            State::Partial { epochs_done } => format!("partial {epochs_done}/{epochs}"),
            State::Finished => "finished".into(),
            State::Diverged { epochs_done } => format!("diverged at {epochs_done}"),
            State::Failed { epochs_done, .. } => format!("failed at {epochs_done}/{epochs}"),
            State::Running { .. } => "running".into(),
        }
    }

    /// Whether `sweep run` / `sweep submit` trains it.
    pub fn wants_training(&self) -> bool {
        matches!(self, State::New | State::Partial { .. } | State::Failed { .. })
    }
}

/// One run of a sweep.
#[derive(Clone, Debug)]
pub struct PlannedRun {
    /// The run's point.
    pub point: Point,
    /// Its identity (the point's [`TrainSpec`](maple_train::offline::spec::TrainSpec),
    /// resolved).
    pub request: RunRequest,
    /// Its run id (the directory's name).
    pub id: String,
    /// Its run directory.
    pub dir: PathBuf,
    /// The algorithm's name.
    pub algo: &'static str,
    /// Epochs of its schedule.
    pub epochs: usize,
    /// Epochs done.
    pub epochs_done: usize,
    /// Where it stands.
    pub state: State,
    /// Mean wall seconds of its recorded epochs (`time/epoch_secs`), if it has any.
    pub epoch_secs: Option<f64>,
}

/// A sweep's runs.
#[derive(Clone, Debug)]
pub struct SweepPlan {
    /// The sweep file.
    pub file: SweepFile,
    /// Its runs, in the file's order, duplicates removed.
    pub runs: Vec<PlannedRun>,
    /// Points that resolved to a run already listed (same settings).
    pub duplicates: usize,
    /// Datasets the runs name that do not exist (yet).
    pub missing_data: Vec<String>,
    /// `(runs with a model, distinct ensembles among them)`: runs of one dataset and one
    /// `[dynamics]` table share one fit (`<dir>/.sweep/ensembles`, [`maple_train::store`]).
    pub ensembles: (usize, usize),
    /// `(algo, seconds per epoch)` of run directories outside the sweep
    /// ([`SweepPlan::borrow_rates`]), used where the sweep has no measured run of an algorithm.
    pub borrowed: Vec<(&'static str, f64)>,
}

/// `<sweep dir>/.sweep`: the sweep's own files (logs, failure notes, Slurm scripts).
pub fn state_dir(dir: &Path) -> PathBuf {
    dir.join(".sweep")
}

/// The failure note of run `id`.
pub fn failure_note(dir: &Path, id: &str) -> PathBuf {
    state_dir(dir).join("failed").join(format!("{id}.txt"))
}

/// Mean of a run directory's `time/epoch_secs` column.
fn mean_epoch_secs(run_dir: &Path) -> Option<f64> {
    read_metrics(run_dir).ok()?.mean("time/epoch_secs")
}

/// Where the run `id` in `dir` stands: its directory (new, partial, finished, diverged), a
/// failure note of the sweep's (for a run that still wants training), a live lock.
fn run_state(
    file: &SweepFile,
    id: &str,
    dir: &Path,
    request: &RunRequest,
) -> Result<State, RunError> {
    let mut state = match run_id::inspect(dir, request) {
        Ok(Existing::Fresh) => State::New,
        Ok(Existing::Resume { epochs_done }) => State::Partial { epochs_done },
        Ok(Existing::Finished { .. }) => State::Finished,
        Err(RunError::DivergedBefore { epochs_done, .. }) => State::Diverged { epochs_done },
        Err(cause) => return Err(cause),
    };
    let note = failure_note(&file.dir, id);
    if state.wants_training()
        && let Ok(text) = std::fs::read_to_string(&note)
    {
        let why = text.lines().next().unwrap_or("unknown error").to_string();
        state = State::Failed { epochs_done: run_id::epochs_done(dir), why };
    }
    if state != State::Finished
        && let Some(holder) = RunLock::holder(dir)
    {
        state = State::Running { holder };
    }
    Ok(state)
}

/// Resolves every point of `file` to its run and reads its state.
pub fn plan(file: &SweepFile) -> Result<SweepPlan, LabError> {
    let mut runs: Vec<PlannedRun> = Vec::new();
    let mut duplicates = 0;
    let mut missing_data = Vec::new();
    let mut models: Vec<(String, String)> = Vec::new();
    let mut model_runs = 0;
    for (i, point) in file.points().into_iter().enumerate() {
        let what = || format!("run {i} ({})", point.label());
        let request = point
            .spec()
            .and_then(|s| s.request())
            .map_err(|cause| LabError::Run { what: what(), cause })?;
        let id = run_id::run_id(&request);
        if runs.iter().any(|r| r.id == id) {
            duplicates += 1;
            continue;
        }
        if let Some(d) = &request.dynamics {
            model_runs += 1;
            let key = (request.dataset.clone(), serde_json::to_string(d).unwrap_or_default());
            if !models.contains(&key) {
                models.push(key);
            }
        }
        if !Path::new(&request.dataset).exists() && !missing_data.contains(&request.dataset) {
            missing_data.push(request.dataset.clone());
        }
        let dir = file.dir.join(&id);
        let state = run_state(file, &id, &dir, &request)
            .map_err(|cause| LabError::Run { what: what(), cause })?;
        let epochs_done = run_id::epochs_done(&dir);
        runs.push(PlannedRun {
            algo: request.algo.name(),
            epochs: request.settings.schedule.epochs,
            epoch_secs: mean_epoch_secs(&dir),
            point,
            request,
            id,
            dir,
            epochs_done,
            state,
        });
    }
    Ok(SweepPlan {
        file: file.clone(),
        runs,
        duplicates,
        missing_data,
        ensembles: (model_runs, models.len()),
        borrowed: Vec::new(),
    })
}

/// What finishing a sweep would cost at the rates measured so far.
#[derive(Clone, Debug, PartialEq)]
pub struct Cost {
    /// Epochs left over the runs to train.
    pub epochs_left: usize,
    /// Estimated seconds of one job for them (runs without a rate of their own use the mean
    /// rate of the measured runs of their algorithm, else of all); `None` when no run of the
    /// sweep has a measured epoch yet.
    pub secs: Option<f64>,
    /// Runs whose own epochs were measured.
    pub measured: usize,
}

impl SweepPlan {
    /// Takes the measured epoch times of the run directories under `dirs` (three levels deep:
    /// e.g. a campaign's runs at the same budget) as rates for the runs of an algorithm that
    /// the sweep has not measured yet. Returns how many runs it read.
    pub fn borrow_rates(&mut self, dirs: &[PathBuf]) -> Result<usize, LabError> {
        let mut found = Vec::new();
        for d in dirs {
            crate::report::discover(d, &self.file.dir, &mut found)?;
        }
        for dir in found {
            let (Ok(info), Some(secs)) =
                (maple_train::run::RunInfo::read(&dir), mean_epoch_secs(&dir))
            else {
                continue;
            };
            self.borrowed.push((info.algo.name(), secs));
        }
        Ok(self.borrowed.len())
    }

    /// The estimated cost of the runs still to train ([`Cost`]); the ensemble fits are not
    /// counted.
    pub fn cost(&self) -> Cost {
        let rates: Vec<(&str, f64)> =
            self.runs.iter().filter_map(|r| r.epoch_secs.map(|s| (r.algo, s))).collect();
        let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        let all = mean(&rates.iter().map(|x| x.1).collect::<Vec<_>>())
            .or_else(|| mean(&self.borrowed.iter().map(|x| x.1).collect::<Vec<_>>()));
        let mut secs = Some(0.0);
        let mut epochs_left = 0;
        for r in self.runs.iter().filter(|r| r.state.wants_training()) {
            let left = r.epochs.saturating_sub(r.epochs_done);
            epochs_left += left;
            let same: Vec<f64> = rates.iter().filter(|x| x.0 == r.algo).map(|x| x.1).collect();
            let borrowed: Vec<f64> =
                self.borrowed.iter().filter(|x| x.0 == r.algo).map(|x| x.1).collect();
            let rate = r.epoch_secs.or_else(|| mean(&same)).or_else(|| mean(&borrowed)).or(all);
            secs = match (secs, rate) {
                (Some(s), Some(rate)) => Some(s + rate * left as f64),
                _ => None,
            };
        }
        Cost { epochs_left, secs, measured: rates.len() }
    }

    /// Counts per state word (`new`, `partial`, …) for the summary line.
    pub fn counts(&self) -> Vec<(&'static str, usize)> {
        let word = |s: &State| match s {
            State::New => "new",
            State::Partial { .. } => "partial",
            State::Finished => "finished",
            State::Diverged { .. } => "diverged",
            State::Failed { .. } => "failed",
            State::Running { .. } => "running",
        };
        let mut out: Vec<(&'static str, usize)> = Vec::new();
        for r in &self.runs {
            let w = word(&r.state);
            match out.iter_mut().find(|x| x.0 == w) {
                Some(x) => x.1 += 1,
                None => out.push((w, 1)),
            }
        }
        out
    }

    /// The listing `maple sweep plan` prints.
    pub fn listing(&self, jobs: usize) -> String {
        let mut s = String::new();
        let counts: Vec<String> = self.counts().iter().map(|(w, n)| format!("{n} {w}")).collect();
        s.push_str(&format!(
            "sweep {} -> {}: {} run(s) ({})\n",
            self.file.path.display(),
            self.file.dir.display(),
            self.runs.len(),
            counts.join(", ")
        ));
        if self.duplicates > 0 {
            s.push_str(&format!(
                "({} point(s) resolved to a run listed already and are counted once)\n",
                self.duplicates
            ));
        }
        let w = self.runs.iter().map(|r| r.id.len()).max().unwrap_or(6).max(6);
        s.push_str(&format!("{:>5}  {:<16} {:<w$}  settings\n", "#", "state", "run id"));
        for (i, r) in self.runs.iter().enumerate() {
            s.push_str(&format!(
                "{i:>5}  {:<16} {:<w$}  {}\n",
                r.state.describe(r.epochs),
                r.id,
                r.point.label()
            ));
            if let State::Failed { why, .. } = &r.state {
                s.push_str(&format!("{:>7}last error: {why}\n", ""));
            }
        }
        for d in &self.missing_data {
            s.push_str(&format!("warning: dataset {d} does not exist (yet)\n"));
        }
        let (model_runs, distinct) = self.ensembles;
        if model_runs > 0 {
            s.push_str(&format!(
                "ensembles: {distinct} distinct for the {model_runs} run(s) with a model, each \
                 fitted once into {}\n",
                state_dir(&self.file.dir).join("ensembles").display()
            ));
        }
        let c = self.cost();
        let todo = self.runs.iter().filter(|r| r.state.wants_training()).count();
        match c.secs {
            Some(secs) => s.push_str(&format!(
                "cost: {todo} run(s), {} epoch(s) left ≈ {} of one job, {} at {jobs} job(s) \
                 (rates from {} measured run(s) of the sweep{}; ensemble fits not counted)\n",
                c.epochs_left,
                hours(secs),
                hours(secs / jobs.max(1) as f64),
                c.measured,
                if self.borrowed.is_empty() {
                    String::new()
                } else {
                    format!(" and {} of --rates-from", self.borrowed.len())
                }
            )),
            None => s.push_str(&format!(
                "cost: {todo} run(s), {} epoch(s) left; no epoch of this sweep is measured yet, \
                 so no time estimate (train one run and plan again, or pass --rates-from DIR: \
                 run directories of the same budget)\n",
                c.epochs_left
            )),
        }
        s
    }
}

/// `1.5 h` / `12 min` / `40 s`.
pub fn hours(secs: f64) -> String {
    if secs >= 5400.0 {
        format!("{:.1} h", secs / 3600.0)
    } else if secs >= 90.0 {
        format!("{:.0} min", secs / 60.0)
    } else {
        format!("{secs:.0} s")
    }
}
