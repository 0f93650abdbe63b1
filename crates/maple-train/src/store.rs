//! Fitted ensembles shared between runs: an [`EnsembleStore`] folder holds one entry per
//! (dataset fingerprint, [`DynamicsConfig`]) — the fingerprint of [`maple_dynamics::fingerprint`]
//! (the data's dims, sums, 4,097 sampled rows and the dataset path as given), so two runs that
//! would fit the same ensemble fit it once: runs that differ only in λ, H or another loop
//! setting share their model (the model's seed follows the run's seed unless
//! `--dynamics-seed` fixes it, so runs of different seeds fit their own — one ensemble per
//! dataset and model seed, as the paper's protocol has it).
//!
//! [`EnsembleStore::provide`] fills a run's `dynamics/` folder from its entry: the entry is
//! fitted (or resumed, or loaded) by [`fit_or_load`] under the entry's lock — a second process
//! that needs the same entry waits for the first — and its three files are then linked (or
//! copied, where the file system has no hard links) into the run, the ensemble file last, so
//! the run directory stays self-contained (`maple eval`, `maple context` and `maple report`
//! read it there) and a later deletion of the store loses nothing. A run whose `dynamics/`
//! already holds an ensemble, or its own fit in progress, is left alone: [`fit_or_load`]
//! reuses or resumes it as without a store.

use std::path::{Path, PathBuf};
use std::time::Duration;

use maple_core::tensor_file::Digest;
use maple_data::Transitions;
use maple_dynamics::{
    CONFIG_FILE, DynamicsConfig, DynamicsError, ENSEMBLE_FILE, FIT_STATE_DIR, FitObserver,
    REPORT_FILE, Silent, fingerprint, fit_or_load,
};

use crate::error::RunError;
use crate::run::RunLock;

/// Why an ensemble could not be provided from the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// A file of the store or of the run could not be read, linked or written.
    #[error("ensemble store: {path}: {reason}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
    /// The entry's fit (or load) failed.
    #[error("fitting the stored ensemble {dir}: {source}")]
    Fit {
        /// The entry.
        dir: PathBuf,
        /// The cause.
        source: Box<DynamicsError>,
    },
    /// The entry's lock could not be taken.
    #[error("ensemble store: {0}")]
    Lock(Box<RunError>),
}

/// How long a process waits between two tries of an entry another process is fitting.
const WAIT: Duration = Duration::from_secs(2);

/// A folder of fitted ensembles, one per (data, fit settings).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EnsembleStore {
    /// The folder (created on first use).
    pub root: PathBuf,
}

impl EnsembleStore {
    /// The store in `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        EnsembleStore { root: root.into() }
    }

    /// The entry of data with `fingerprint` fitted with `cfg`:
    /// `<root>/<fingerprint>-<8 hex digits of the config>`.
    pub fn entry(&self, fingerprint: &str, cfg: &DynamicsConfig) -> PathBuf {
        let mut d = Digest::new();
        d.update(serde_json::to_string(cfg).unwrap_or_default().as_bytes());
        self.root.join(format!("{fingerprint}-{:08x}", d.finish() as u32))
    }

    /// Whether [`EnsembleStore::provide`] would fill `run_dynamics`: it holds neither an
    /// ensemble nor a fit of its own in progress (those are the run's, reused or resumed).
    pub fn serves(&self, run_dynamics: &Path) -> bool {
        !(run_dynamics.join(ENSEMBLE_FILE).exists() || run_dynamics.join(FIT_STATE_DIR).exists())
    }

    /// Fills `run_dynamics` (a run's `dynamics/` folder) from the store (see the module docs);
    /// the observer sees the entry's fit epochs, and once [`StoreObserver::on_wait`] when
    /// another process holds the entry. Returns the entry used, or `None` when the run's folder
    /// was left to fit or reuse its own.
    pub fn provide(
        &self,
        run_dynamics: &Path,
        t: &Transitions,
        label: &str,
        cfg: &DynamicsConfig,
        observer: &mut dyn StoreObserver,
    ) -> Result<Option<PathBuf>, StoreError> {
        if !self.serves(run_dynamics) {
            return Ok(None);
        }
        let entry = self.entry(&fingerprint(t, label), cfg);
        let io = |path: &Path, e: std::io::Error| StoreError::Io {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        std::fs::create_dir_all(&entry).map_err(|e| io(&entry, e))?;
        let _lock = wait_for(&entry, observer)?;
        fit_or_load(&entry, t, label, cfg, observer)
            .map_err(|source| StoreError::Fit { dir: entry.clone(), source: Box::new(source) })?;
        std::fs::create_dir_all(run_dynamics).map_err(|e| io(run_dynamics, e))?;
        for name in [REPORT_FILE, CONFIG_FILE, ENSEMBLE_FILE] {
            let (from, to) = (entry.join(name), run_dynamics.join(name));
            if from.exists() {
                link_or_copy(&from, &to).map_err(|e| io(&to, e))?;
            }
        }
        Ok(Some(entry))
    }
}

/// Progress of [`EnsembleStore::provide`]: the entry's fit, and waits for another process.
pub trait StoreObserver: FitObserver {
    /// Another process (`holder`) holds `entry`: this one waits until it is done.
    fn on_wait(&mut self, _entry: &Path, _holder: &str) {}
}

impl StoreObserver for Silent {}

/// The entry's lock, waiting while another process holds it.
fn wait_for(entry: &Path, observer: &mut dyn StoreObserver) -> Result<RunLock, StoreError> {
    let mut told = false;
    loop {
        match RunLock::acquire(entry) {
            Ok(lock) => return Ok(lock),
            Err(RunError::Locked { holder, .. }) => {
                if !told {
                    observer.on_wait(entry, &holder);
                    told = true;
                }
                std::thread::sleep(WAIT);
            }
            Err(e) => return Err(StoreError::Lock(Box::new(e))),
        }
    }
}

/// `to` as a hard link to `from`, else a copy; written under a temporary name and renamed, so
/// `to` is complete whenever it exists.
fn link_or_copy(from: &Path, to: &Path) -> std::io::Result<()> {
    let name = to.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = to.with_file_name(format!(".{name}.tmp"));
    let _ = std::fs::remove_file(&tmp);
    if std::fs::hard_link(from, &tmp).is_err() {
        std::fs::copy(from, &tmp)?;
    }
    std::fs::rename(&tmp, to)
}

#[cfg(test)]
mod tests;
