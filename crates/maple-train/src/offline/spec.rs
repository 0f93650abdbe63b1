//! A caller's choices for an offline run ([`TrainSpec`]: what `maple train`'s flags, or the
//! keyword arguments of the Python package's `maple_rs.train`, say) turned into the run's
//! identity, a [`RunRequest`]: the loop settings resolved by [`resolve_loop`], the dynamics
//! fit settings, the dataset kind that picked MOPO's row, and the dataset's canonical path.
//! Every front end builds its request here, so the same choices give the same run (and the
//! same run id) whoever asks.

use std::path::{Path, PathBuf};

use maple_dynamics::{DynamicsConfig, default_elites};
use maple_env::Task;

use crate::config::{
    Algo, DatasetKind, Layers, LoopFlags, MOPO_MEMBERS, Preset, REDUCED_FIT_EPOCHS,
    REDUCED_MEMBERS, RunConfig, Scale, resolve_loop,
};
use crate::error::RunError;
use crate::run::identity::RunRequest;

/// The seed of a run when the caller names none (`maple train --seed`'s default).
pub const DEFAULT_SEED: u64 = 88;

/// What a caller chose for an offline run, before resolution (`maple train`'s flags as data).
#[derive(Clone, Debug, PartialEq)]
pub struct TrainSpec {
    /// The algorithm.
    pub algo: Algo,
    /// The task.
    pub task: Task,
    /// The dataset as given (recorded canonicalised, see [`run_request`]).
    pub dataset: PathBuf,
    /// The preset.
    pub preset: Preset,
    /// MAPLE (20 members) or MAPLE-200.
    pub scale: Scale,
    /// The dataset kind picking the per-task rows; `None`: read from the dataset's file name
    /// ([`DatasetKind::from_file_name`]), which `mopo` then requires to succeed.
    pub kind: Option<DatasetKind>,
    /// Start from the reduced budget ([`RunConfig::reduced`]; with a model, also
    /// [`REDUCED_MEMBERS`] members fitted for at most [`REDUCED_FIT_EPOCHS`] epochs unless
    /// [`TrainSpec::models`] / [`TrainSpec::dynamics_max_epochs`] name others).
    pub reduced: bool,
    /// Loop settings from a file (`(dotted key, value)`, as
    /// [`crate::config::settings_from_toml`] reads them), applied before the flags.
    pub file: Vec<(String, toml::Value)>,
    /// The explicit loop flags (epochs, updates, …).
    pub flags: LoopFlags,
    /// Ensemble members `K`; `None`: MOPO's 7 for `mopo`, the scale's otherwise.
    pub models: Option<usize>,
    /// Cap on the dynamics fit's epochs (`None`: until early stopping).
    pub dynamics_max_epochs: Option<usize>,
    /// The run's seed.
    pub seed: u64,
    /// The dynamics fit's seed (`None`: the run's).
    pub dynamics_seed: Option<u64>,
    /// One-off loop settings applied last (`--set key=value`).
    pub overrides: Vec<(String, toml::Value)>,
}

impl TrainSpec {
    /// `algo` on `task` with `dataset` and every other choice at `maple train`'s default
    /// (paper preset, MAPLE-20, the kind from the file name, full budget, seed 88).
    pub fn new(algo: Algo, task: Task, dataset: impl Into<PathBuf>) -> Self {
        TrainSpec {
            algo,
            task,
            dataset: dataset.into(),
            preset: Preset::Paper,
            scale: Scale::Maple20,
            kind: None,
            reduced: false,
            file: Vec::new(),
            flags: LoopFlags::default(),
            models: None,
            dynamics_max_epochs: None,
            seed: DEFAULT_SEED,
            dynamics_seed: None,
            overrides: Vec::new(),
        }
    }

    /// The dataset kind: the explicit one, else the file name's.
    pub fn dataset_kind(&self) -> Option<DatasetKind> {
        self.kind.or_else(|| DatasetKind::from_file_name(&self.dataset))
    }

    /// The kind MOPO's row needs: an error naming the dataset when it is unknown.
    fn mopo_kind(&self) -> Result<DatasetKind, RunError> {
        self.dataset_kind().ok_or_else(|| RunError::Config {
            field: "kind",
            value: self.dataset.display().to_string(),
            why: match self.algo {
                Algo::Combo | Algo::Mobile => {
                    "combo and mobile need their per-task rows, but the dataset kind is not \
                     recognised from the file name (random, medium, medium-replay/mixed, \
                     medium-expert): name it"
                }
                _ => {
                    "mopo needs MOPO's per-task row, but the dataset kind is not recognised from \
                     the file name (random, medium, medium-replay/mixed, medium-expert): name it"
                }
            },
        })
    }

    /// Ensemble members `K`: [`TrainSpec::models`], else the reduced budget's
    /// [`REDUCED_MEMBERS`], else MOPO's 7 for `mopo` and the scale's otherwise.
    pub fn members(&self) -> usize {
        self.models.unwrap_or(match self.algo {
            _ if self.reduced => REDUCED_MEMBERS,
            Algo::Mopo => MOPO_MEMBERS,
            _ => self.scale.members(),
        })
    }

    /// The cap on the fit's epochs: [`TrainSpec::dynamics_max_epochs`], else the reduced
    /// budget's [`REDUCED_FIT_EPOCHS`], else none (early stopping alone).
    pub fn fit_epochs(&self) -> Option<usize> {
        self.dynamics_max_epochs.or(self.reduced.then_some(REDUCED_FIT_EPOCHS))
    }

    /// The resolved loop settings ([`resolve_loop`]: preset → task row → reduced → file →
    /// flags → seed → overrides).
    pub fn resolve(&self) -> Result<RunConfig, RunError> {
        let kind = match self.algo {
            a if a.needs_kind() => Some(self.mopo_kind()?),
            _ => self.dataset_kind(),
        };
        let layers = Layers {
            preset: self.preset,
            scale: self.scale,
            kind,
            reduced: self.reduced,
            file: self.file.clone(),
            flags: self.flags.clone(),
            seed: self.seed,
            overrides: self.overrides.clone(),
        };
        resolve_loop(self.algo, self.task, &layers)
    }

    /// The run's identity: the resolved settings, the dynamics fit (for the algorithms with a
    /// model), MOPO's kind, the dataset's canonical path.
    pub fn request(&self) -> Result<RunRequest, RunError> {
        let cfg = self.resolve()?;
        let dynamics = self.algo.uses_model().then(|| {
            dynamics_config(
                self.members(),
                self.fit_epochs(),
                self.dynamics_seed.unwrap_or(self.seed),
            )
        });
        let mopo_kind = match self.algo {
            Algo::Mopo => Some(self.mopo_kind()?),
            _ => None,
        };
        Ok(run_request(self.algo, self.task, &self.dataset, cfg, dynamics, mopo_kind))
    }
}

/// The run identity of settings resolved by the library: `dataset` is recorded canonicalised
/// (as given when it cannot be).
pub fn run_request(
    algo: Algo,
    task: Task,
    dataset: &Path,
    cfg: RunConfig,
    dynamics: Option<DynamicsConfig>,
    mopo_kind: Option<DatasetKind>,
) -> RunRequest {
    let label = std::fs::canonicalize(dataset).unwrap_or_else(|_| dataset.to_path_buf());
    RunRequest {
        algo,
        task,
        dataset: label.to_string_lossy().to_string(),
        mopo_kind,
        dynamics,
        settings: cfg,
    }
}

/// The ensemble's fit settings of a run with `members` members (elites by the reference's
/// rule), at most `max_epochs` epochs, seed `seed`.
pub fn dynamics_config(members: usize, max_epochs: Option<usize>, seed: u64) -> DynamicsConfig {
    DynamicsConfig {
        members,
        elites: default_elites(members),
        max_epochs,
        seed,
        ..DynamicsConfig::default()
    }
}

#[cfg(test)]
mod tests;
