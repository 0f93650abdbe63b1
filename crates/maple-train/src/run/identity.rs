//! Run identity: what makes two invocations "the same run", the run id derived from it, what
//! an existing run directory holds, and the provenance recorded in `meta.json`.
//!
//! A run is identified by its [`RunRequest`] — the algorithm, the task, the dataset, the loop
//! settings (seed included), the dataset kind that picked MOPO's row and the dynamics fit
//! settings: everything the caller chooses. The data-derived parts of `config.toml` (clip
//! bounds, the agent's resolved sizes) follow from these. [`run_id`] hashes the request's TOML
//! text, so re-running an identical command finds the same directory, and [`inspect`] tells
//! whether that directory can be resumed, is finished, or holds a different run (which must
//! not be overwritten).

use std::path::Path;

use maple_core::tensor_file::Digest;
use maple_dynamics::DynamicsConfig;
use maple_env::Task;
use serde::{Deserialize, Serialize};

use crate::config::{Algo, DatasetKind, RunConfig};
use crate::error::RunError;
use crate::run::dir::CONFIG_FILE;
use crate::run::record::read_meta;
use crate::run::{ResolvedConfig, Status};

/// The commit the binary was built from (`git rev-parse --short=12 HEAD` at build time;
/// "unknown" outside a git checkout). Uncommitted changes are not recorded.
pub const GIT_REVISION: &str = env!("MAPLE_GIT_REVISION");

/// What the caller chose: the identity of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRequest {
    /// The algorithm.
    pub algo: Algo,
    /// The task.
    pub task: Task,
    /// The dataset (as recorded in `config.toml`, e.g. a canonical path).
    pub dataset: String,
    /// The dataset kind that picked MOPO's per-task row (`mopo` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mopo_kind: Option<DatasetKind>,
    /// The dynamics fit settings (`None` without a model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dynamics: Option<DynamicsConfig>,
    /// The run's settings, seed included (`maple` in run directories written before the
    /// config was split into parts).
    #[serde(alias = "maple")]
    pub settings: RunConfig,
}

impl ResolvedConfig {
    /// The request this resolved config was made from.
    pub fn request(&self) -> RunRequest {
        RunRequest {
            algo: self.algo,
            task: self.task,
            dataset: self.dataset.clone(),
            mopo_kind: self.mopo_kind,
            dynamics: self.dynamics.clone(),
            settings: self.settings.clone(),
        }
    }
}

impl RunRequest {
    /// The request as TOML (the text [`run_id`] hashes).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a run request always serialises")
    }

    /// The top-level keys (and `settings.<key>`s) whose values differ from `other`'s.
    pub fn differences(&self, other: &RunRequest) -> Vec<String> {
        let (a, b) = (toml::Value::try_from(self), toml::Value::try_from(other));
        let (Ok(toml::Value::Table(a)), Ok(toml::Value::Table(b))) = (a, b) else {
            return vec!["(unreadable)".into()];
        };
        let mut out = Vec::new();
        let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
        for k in keys {
            match (a.get(k), b.get(k)) {
                (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) if k == "settings" => {
                    let inner: std::collections::BTreeSet<&String> =
                        x.keys().chain(y.keys()).collect();
                    out.extend(
                        inner
                            .into_iter()
                            .filter(|i| x.get(*i) != y.get(*i))
                            .map(|i| format!("settings.{i}")),
                    );
                }
                (x, y) if x != y => out.push(k.clone()),
                _ => {}
            }
        }
        out
    }
}

/// `<algo>-<dataset file stem>-s<seed>-<8 hex digits of the request's hash>`, e.g.
/// `maple-hopper-medium-v2-s88-1f3a09c2`: readable, and the same for the same request.
pub fn run_id(r: &RunRequest) -> String {
    let mut d = Digest::new();
    d.update(r.to_toml().as_bytes());
    let stem = Path::new(&r.dataset)
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "data".into());
    let stem: String =
        stem.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect();
    format!("{}-{stem}-s{}-{:08x}", r.algo.name(), r.settings.schedule.seed, d.finish() as u32)
}

/// What a run directory holds, for an invocation that did not say `--resume`.
#[derive(Clone, Debug, PartialEq)]
pub enum Existing {
    /// No `config.toml`: start a fresh run (a `dynamics/` folder already there is reused).
    Fresh,
    /// The same request, not finished (killed, stopped or failed): resume it.
    Resume {
        /// Epochs done so far (from `meta.json`; 0 if unreadable).
        epochs_done: usize,
    },
    /// The same request, all epochs done: nothing to train.
    Finished {
        /// Epochs done.
        epochs_done: usize,
    },
}

/// Looks at `run_dir` before any compute. Errors: a `config.toml` that is not a run config,
/// a different request there (naming the differing keys), or a run that diverged (resuming
/// would repeat the divergence from its last good checkpoint).
pub fn inspect(run_dir: &Path, request: &RunRequest) -> Result<Existing, RunError> {
    if !run_dir.join(CONFIG_FILE).exists() {
        return Ok(Existing::Fresh);
    }
    let there = ResolvedConfig::read(run_dir)?.request();
    let diff = there.differences(request);
    if !diff.is_empty() {
        return Err(RunError::DifferentRun { dir: run_dir.to_path_buf(), keys: diff });
    }
    let meta = read_meta(run_dir);
    let epochs_done = meta.as_ref().map_or(0, |m| m.epochs_done);
    match meta.map(|m| m.status) {
        Some(Status::Finished) => Ok(Existing::Finished { epochs_done }),
        Some(Status::Diverged) => {
            Err(RunError::DivergedBefore { dir: run_dir.to_path_buf(), epochs_done })
        }
        _ => Ok(Existing::Resume { epochs_done }),
    }
}

/// Epochs a run directory's `meta.json` records as done (0 when it has none or cannot be
/// read).
pub fn epochs_done(run_dir: &Path) -> usize {
    read_meta(run_dir).map_or(0, |m| m.epochs_done)
}

/// The machine, in words: CPU model, hardware threads, OS and architecture.
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    format!(
        "{cpu}, {threads} hardware threads, {} {}",
        std::env::consts::OS,
        std::env::consts::ARCH
    )
}

#[cfg(test)]
mod tests;
