//! The run directory: `meta.json` ([`Meta`]), the resume checkpoints
//! (`checkpoints/epoch-NNNN/`, written to a temporary folder and renamed into place) and the
//! final inference checkpoint.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use maple_env::{Perturbation, Task};
use serde::{Deserialize, Serialize};

use crate::config::Algo;
use crate::error::RunError;
use crate::eval::changed_scales;
use crate::run::guard::non_finite_tensor;
use crate::run::metrics::EpochMetrics;
use crate::run::resolved::ResolvedConfig;
use crate::run::{Algorithm, RunRngs};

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
    /// Engine worker threads of this invocation (`maple --threads`; the results do not depend
    /// on it, the times do).
    pub threads: usize,
    /// Unix seconds when this invocation started.
    pub started_at: u64,
    /// Unix seconds of the last update of this file.
    pub updated_at: u64,
    /// Times the run was resumed.
    pub resumes: usize,
    /// The commit the binary was built from ([`crate::run::identity::GIT_REVISION`]).
    #[serde(default)]
    pub git_revision: String,
    /// The machine ([`crate::run::identity::machine`]).
    #[serde(default)]
    pub machine: String,
    /// Unix seconds when the last epoch finished (all epochs done).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finished_at: Option<u64>,
}

/// The resolved config ([`ResolvedConfig`]), written first.
pub const CONFIG_FILE: &str = "config.toml";
/// [`Meta`].
pub const META_FILE: &str = "meta.json";
/// One row per epoch ([`crate::run::METRIC_COLUMNS`]).
pub const METRICS_FILE: &str = "metrics.csv";
/// The resume checkpoints and the inference checkpoint.
pub const CHECKPOINTS_DIR: &str = "checkpoints";
/// A resume checkpoint's progress (epochs, updates, RNG states).
pub const PROGRESS_FILE: &str = "progress.json";
/// The agent's weights in a checkpoint folder.
pub const AGENT_FILE: &str = "agent.safetensors";
/// The inference checkpoint, relative to the run directory.
pub const AGENT_CHECKPOINT: &str = "checkpoints/agent.safetensors";
/// The fitted (or copied-in) ensemble of a model-based run.
pub const DYNAMICS_DIR: &str = "dynamics";
/// The unperturbed `maple eval` result ([`eval_file_name`] of no perturbation).
pub const EVAL_FILE: &str = "eval.json";
/// The behaviour data's summary (`maple inspect --json`) kept beside a run whose dataset file
/// is not there (committed copies of runs): in the run's folder or the one above.
pub const DATASET_SUMMARY_FILE: &str = "dataset.json";

/// The result file of an evaluation in a run directory: `eval.json` for the unperturbed task,
/// `eval-gravity1.5-friction0.8.json` (the scales that differ from 1) for a perturbed one, so a
/// robustness check never overwrites the nominal result.
pub fn eval_file_name(p: &Perturbation) -> String {
    let mut name = String::from("eval");
    for (k, v) in changed_scales(p) {
        name.push_str(&format!("-{k}{v}"));
    }
    name.push_str(".json");
    name
}

/// A resume checkpoint's progress and the `metrics.csv` rows it was written with (read back
/// by resume: the checkpoint format is this module's).
pub(crate) fn read_checkpoint_progress(path: &Path) -> Result<(Progress, String), RunError> {
    let p: Progress = std::fs::read_to_string(path.join(PROGRESS_FILE))
        .map_err(|e| io_err(path, e))
        .and_then(|t| serde_json::from_str(&t).map_err(|e| io_err(path, e)))?;
    let csv = std::fs::read_to_string(path.join(METRICS_FILE)).map_err(|e| io_err(path, e))?;
    Ok((p, csv))
}

/// Resume checkpoints kept (the newest; older ones are deleted after a new one is complete).
pub const CHECKPOINTS_KEPT: usize = 2;

/// A checkpoint folder's name: `epoch-NNNN` after `epochs_done` epochs.
pub fn checkpoint_name(epochs_done: usize) -> String {
    format!("epoch-{epochs_done:04}")
}

pub(crate) fn now() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0)
}

pub(crate) fn io_err(path: &Path, e: impl std::fmt::Display) -> RunError {
    RunError::Io { path: path.to_path_buf(), reason: e.to_string() }
}

pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), RunError> {
    maple_core::atomic_write(path, bytes).map_err(|e| io_err(path, e))
}

/// A run directory.
pub(crate) struct RunDir {
    /// Its root.
    pub(crate) root: PathBuf,
}

impl RunDir {
    pub(crate) fn checkpoints(&self) -> PathBuf {
        self.root.join(CHECKPOINTS_DIR)
    }

    /// Removes checkpoint folders a killed invocation left half-written (`.epoch-NNNN.tmp`);
    /// complete checkpoints are only ever renamed into place, so these hold nothing needed.
    pub(crate) fn remove_partial_checkpoints(&self) -> Result<(), RunError> {
        let ck = self.checkpoints();
        for e in std::fs::read_dir(&ck).map_err(|e| io_err(&ck, e))?.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with('.') && name.ends_with(".tmp") {
                std::fs::remove_dir_all(e.path()).map_err(|err| io_err(&e.path(), err))?;
            }
        }
        Ok(())
    }

    pub(crate) fn write_meta(&self, meta: &mut Meta) -> Result<(), RunError> {
        meta.updated_at = now();
        let text = serde_json::to_string_pretty(meta).map_err(|e| io_err(&self.root, e))?;
        write_atomic(&self.root.join(META_FILE), text.as_bytes())
    }

    /// The newest complete checkpoint folder and its epoch count.
    pub(crate) fn latest_checkpoint(&self) -> Option<(usize, PathBuf)> {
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
                e.path().join(PROGRESS_FILE).is_file().then(|| (n, e.path()))
            })
            .collect();
        v.sort();
        v
    }
}

/// What a checkpoint records besides the algorithm's state.
#[derive(Serialize, Deserialize)]
pub(crate) struct Progress {
    pub(crate) epochs_done: usize,
    pub(crate) updates: u64,
    pub(crate) rngs: [[u64; 4]; 4],
}

pub(crate) fn save_checkpoint(
    dir: &RunDir,
    algo: &dyn Algorithm,
    epochs_done: usize,
    rngs: &RunRngs,
    csv: &str,
) -> Result<String, RunError> {
    if let Some(t) = non_finite_tensor(&algo.agent_checkpoint()) {
        return Err(RunError::Diverged {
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
    write_atomic(&tmp.join(METRICS_FILE), csv.as_bytes())?;
    let p = Progress { epochs_done, updates: algo.updates_done(), rngs: rngs.states() };
    let text = serde_json::to_string_pretty(&p).map_err(|e| io_err(&tmp, e))?;
    write_atomic(&tmp.join(PROGRESS_FILE), text.as_bytes())?;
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
    Ok(format!("{CHECKPOINTS_DIR}/{name}"))
}

/// The inference checkpoint `checkpoints/agent.safetensors` and its sidecar `agent.json`.
pub(crate) fn save_final(
    resolved: &ResolvedConfig,
    algo: &dyn Algorithm,
    dir: &RunDir,
    last: Option<&EpochMetrics>,
) -> Result<(), RunError> {
    if let Some(t) = non_finite_tensor(&algo.agent_checkpoint()) {
        return Err(RunError::Diverged {
            epoch: resolved.settings.schedule.epochs.saturating_sub(1),
            metric: format!("parameter {t}"),
            value: f64::NAN,
            why: "not finite (nothing saved)".into(),
        });
    }
    algo.save_agent(&dir.checkpoints().join(AGENT_FILE))?;
    let sidecar = serde_json::json!({
        "algo": resolved.algo.name(),
        "epochs": resolved.settings.schedule.epochs,
        "updates": algo.updates_done(),
        "seed": resolved.settings.schedule.seed,
        "eval/normalized_score": last.map(|m| m.eval_normalized_score).filter(|x| x.is_finite()),
        "eval/return_mean": last.map(|m| m.eval_return_mean).filter(|x| x.is_finite()),
    });
    let side = dir.checkpoints().join("agent.json");
    write_atomic(&side, serde_json::to_string_pretty(&sidecar).unwrap_or_default().as_bytes())
}

#[cfg(test)]
mod tests;
