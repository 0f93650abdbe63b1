//! The reader of a run directory — what [`crate::run::dir`] writes there, read back: the
//! resolved config ([`ResolvedConfig::read`], strict), the run's identity ([`RunInfo`],
//! lenient: older layouts are read here and nowhere else), `meta.json` ([`Meta`]), `metrics.csv`
//! by column name ([`Metrics`]), the `maple eval` results ([`RunEvaluation`]) and the ensemble's
//! fit report. [`RunRecord::open`] refuses a folder without `config.toml`; the other files are
//! optional, each reader says what it found.
//!
//! [`RunInfo::read`] reads `config.toml` leniently, as a [`toml::Value`]: only `algo`, the task,
//! `dataset`, `env` and a seed are looked up, anything else is ignored; [`RunInfo::termination`]
//! looks up the model rollouts' termination rule on demand, and [`RunInfo::load_agent`] loads
//! the inference checkpoint as the agent kind its `algo` trains.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use maple_dynamics::FitReport;
use maple_env::Task;
use maple_env::termination::Variant;
use serde::{Deserialize, Serialize};

use crate::config::Algo;
use crate::env::EnvConfig;
use crate::error::RunError;
use crate::eval::{Agent, EvalError, EvalSummary};
use crate::run::dir::{
    AGENT_CHECKPOINT, CONFIG_FILE, DATASET_SUMMARY_FILE, DYNAMICS_DIR, EVAL_FILE, META_FILE,
    METRICS_FILE, Meta, eval_file_name, io_err,
};
use crate::run::resolved::ResolvedConfig;

/// A run directory, opened for reading.
#[derive(Clone, Debug)]
pub struct RunRecord {
    dir: PathBuf,
}

impl RunRecord {
    /// Opens `dir`: a directory holding `config.toml` (what `maple train --out DIR` writes
    /// first); an error naming what is missing otherwise.
    pub fn open(dir: &Path) -> Result<RunRecord, EvalError> {
        let not = |why: String| EvalError::NotARun { path: dir.to_path_buf(), why };
        if !dir.is_dir() {
            return Err(not("no such directory".into()));
        }
        let record = RunRecord { dir: dir.to_path_buf() };
        if let Err(e) = std::fs::metadata(record.config_path()) {
            return Err(not(format!(
                "cannot read {CONFIG_FILE} ({e}); `maple train --out DIR` writes it"
            )));
        }
        Ok(record)
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `config.toml`'s path.
    pub fn config_path(&self) -> PathBuf {
        self.dir.join(CONFIG_FILE)
    }

    /// `config.toml` as a [`toml::Value`] (any version's layout).
    pub fn config_value(&self) -> Result<toml::Value, EvalError> {
        let path = self.config_path();
        let text = std::fs::read_to_string(&path).map_err(|e| EvalError::NotARun {
            path: self.dir.clone(),
            why: format!("cannot read {CONFIG_FILE} ({e}); `maple train --out DIR` writes it"),
        })?;
        toml::from_str(&text)
            .map_err(|e| EvalError::Config { path, why: format!("not valid TOML: {e}") })
    }

    /// The run's identity ([`RunInfo::from_config`]).
    pub fn info(&self) -> Result<RunInfo, EvalError> {
        RunInfo::from_config(&self.dir, self.config_value()?, &self.config_path())
    }

    /// `meta.json` (`None` when absent or unreadable: a run killed before its first write).
    pub fn meta(&self) -> Option<Meta> {
        read_meta(&self.dir)
    }

    /// `metrics.csv` ([`read_metrics`]).
    pub fn metrics(&self) -> Result<Metrics, EvalError> {
        read_metrics(&self.dir)
    }

    /// The unperturbed `maple eval` result (`eval.json`), if there is a readable one.
    pub fn evaluation(&self) -> Option<RunEvaluation> {
        read_json(&self.dir.join(EVAL_FILE))
    }

    /// The `maple eval --perturb` results (`eval-<scales>.json`) by their scales' label
    /// (`gravity1.5-friction0.8`), sorted; unreadable files are left out.
    pub fn perturbed_evaluations(&self) -> Vec<(String, RunEvaluation)> {
        let mut out: Vec<(String, RunEvaluation)> = std::fs::read_dir(&self.dir)
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                let nominal = eval_file_name(&Default::default());
                let stem = nominal.strip_suffix(".json")?;
                let label = name.strip_prefix(stem)?.strip_prefix('-')?.strip_suffix(".json")?;
                Some((label.to_string(), read_json(&e.path())?))
            })
            .collect();
        out.sort_by(|a, b| a.0.cmp(&b.0));
        out
    }

    /// The run's ensemble folder (`dynamics/`: fitted there, or copied in).
    pub fn dynamics_dir(&self) -> PathBuf {
        self.dir.join(DYNAMICS_DIR)
    }

    /// The ensemble's fit report, if there is a readable one.
    pub fn fit_report(&self) -> Option<FitReport> {
        read_json(&self.dynamics_dir().join(maple_dynamics::REPORT_FILE))
    }

    /// The inference checkpoint's path.
    pub fn agent_checkpoint(&self) -> PathBuf {
        self.dir.join(AGENT_CHECKPOINT)
    }

    /// The behaviour data's mean normalised episode score from a [`DATASET_SUMMARY_FILE`]
    /// (`maple inspect --json`) in the run's folder or the one above, if there is a readable
    /// one (for runs whose dataset file is not readable here).
    pub fn dataset_summary_score(&self) -> Option<f64> {
        let here = self.dir.join(DATASET_SUMMARY_FILE);
        let above = self.dir.parent().map(|p| p.join(DATASET_SUMMARY_FILE));
        [Some(here), above].into_iter().flatten().find_map(|p| {
            let v: serde_json::Value = read_json(&p)?;
            v.pointer("/normalized_score/score/mean")?.as_f64()
        })
    }
}

/// `run_dir/metrics.csv` ([`Metrics::parse`]); for a folder that is planned to be a run
/// directory as well (a sweep's), so `config.toml` is not asked for.
pub fn read_metrics(run_dir: &Path) -> Result<Metrics, EvalError> {
    let path = run_dir.join(METRICS_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| EvalError::Config {
        path: path.clone(),
        why: format!("cannot read {METRICS_FILE}: {e}"),
    })?;
    Metrics::parse(&text)
        .map_err(|why| EvalError::Config { path, why: format!("{METRICS_FILE} {why}") })
}

/// `run_dir/meta.json`, if it is there and readable.
pub fn read_meta(run_dir: &Path) -> Option<Meta> {
    read_json(&run_dir.join(META_FILE))
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Option<T> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

impl ResolvedConfig {
    /// Reads a run directory's `config.toml`, strictly (today's layout only).
    pub fn read(run_dir: &Path) -> Result<ResolvedConfig, RunError> {
        let path = run_dir.join(CONFIG_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
        toml::from_str(&text).map_err(|e| io_err(&path, format!("not a run config: {e}")))
    }
}

/// `metrics.csv`, by column name: every cell a number (`NaN` where a value was not measured).
#[derive(Clone, Debug, PartialEq)]
pub struct Metrics {
    /// The header's column names.
    pub columns: Vec<String>,
    /// The rows, one per epoch, each as long as `columns`.
    pub rows: Vec<Vec<f64>>,
}

impl Metrics {
    /// Parses a `metrics.csv`; errors (without the file name) for an empty file, a row whose
    /// length differs from the header's, or a cell that is not a number.
    pub fn parse(text: &str) -> Result<Metrics, String> {
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header = lines.next().ok_or("is empty")?;
        let columns: Vec<String> = header.split(',').map(|h| h.trim().to_string()).collect();
        let mut rows = Vec::new();
        for (i, line) in lines.enumerate() {
            let cells: Vec<&str> = line.split(',').collect();
            if cells.len() != columns.len() {
                return Err(format!(
                    "row {} has {} fields, the header {}",
                    i + 1,
                    cells.len(),
                    columns.len()
                ));
            }
            let row = cells
                .iter()
                .zip(&columns)
                .map(|(c, name)| {
                    c.trim()
                        .parse::<f64>()
                        .map_err(|_| format!("row {}: {name} = {c:?} is not a number", i + 1))
                })
                .collect::<Result<Vec<f64>, String>>()?;
            rows.push(row);
        }
        Ok(Metrics { columns, rows })
    }

    /// The index of column `name`.
    pub fn position(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// Column `name`, one value per row.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let k = self.position(name)?;
        Some(self.rows.iter().map(|r| r[k]).collect())
    }

    /// `(x, y)` of the rows where `y` is finite.
    pub fn series(&self, x: &str, y: &str) -> Option<Vec<(f64, f64)>> {
        let (i, j) = (self.position(x)?, self.position(y)?);
        Some(self.rows.iter().filter(|r| r[j].is_finite()).map(|r| (r[i], r[j])).collect())
    }

    /// The mean of column `name`'s finite values (`None`: no such column or no finite value).
    pub fn mean(&self, name: &str) -> Option<f64> {
        let v: Vec<f64> = self.column(name)?.into_iter().filter(|x| x.is_finite()).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    }

    /// The last row by column name (empty when there is no row).
    pub fn last_row(&self) -> BTreeMap<String, f64> {
        let Some(last) = self.rows.last() else { return BTreeMap::new() };
        self.columns.iter().cloned().zip(last.iter().copied()).collect()
    }
}

/// What [`RunInfo::read`] finds in a run directory.
#[derive(Clone, Debug)]
pub struct RunInfo {
    /// The directory.
    pub dir: PathBuf,
    /// `algo`.
    pub algo: Algo,
    /// The task (top-level `task`, else `env.task`).
    pub task: Task,
    /// `dataset` as recorded (empty when absent).
    pub dataset: String,
    /// The evaluation environment (`env`, else the task's MuJoCo default).
    pub env: EnvConfig,
    /// The run's seed (top-level `seed`, else `settings.seed` or `maple.seed`, else another
    /// table's `seed` but not `dynamics.seed`), if recorded.
    pub seed: Option<u64>,
    /// The whole `config.toml`.
    pub config: toml::Value,
}

impl RunInfo {
    /// Reads `dir/config.toml` leniently (see the module docs): [`RunRecord::open`], then
    /// [`RunInfo::from_config`].
    pub fn read(dir: &Path) -> Result<RunInfo, EvalError> {
        let record = RunRecord::open(dir)?;
        RunInfo::from_config(dir, record.config_value()?, &record.config_path())
    }

    /// The run's identity from its `config.toml` as a [`toml::Value`] (`path` names the file in
    /// errors). Layouts of older versions read here: the seed in `[maple]` (before the config
    /// was split into parts) and the task only in `[env]`.
    pub fn from_config(dir: &Path, config: toml::Value, path: &Path) -> Result<RunInfo, EvalError> {
        let bad = |why: String| EvalError::Config { path: path.to_path_buf(), why };
        let name = config
            .get("algo")
            .and_then(|v| v.as_str())
            .ok_or_else(|| bad("no `algo` string".into()))?;
        let algo = Algo::from_name(name).ok_or_else(|| {
            let all: Vec<&str> = Algo::ALL.iter().map(|a| a.name()).collect();
            bad(format!("unknown algo {name:?}; expected one of {all:?}"))
        })?;
        let env_v = config.get("env");
        let task_name = config
            .get("task")
            .and_then(|v| v.as_str())
            .or_else(|| env_v.and_then(|e| e.get("task")).and_then(|v| v.as_str()))
            .ok_or_else(|| bad("no `task` (nor `env.task`)".into()))?;
        let task = Task::parse(task_name).ok_or_else(|| {
            bad(format!("unknown task {task_name:?}; expected hopper, halfcheetah or walker2d"))
        })?;
        let env = match env_v {
            Some(v) => {
                let e: EnvConfig = v.clone().try_into().map_err(|_| {
                    bad("bad `env` table: neither a MuJoCo task (task, version, perturbation, \
                         max_episode_steps) nor a drift probe (obs_dim, act_dim, \
                         max_episode_steps)"
                        .into())
                })?;
                match e.task() {
                    Some(t) if t != task => {
                        return Err(bad(format!(
                            "`task` is {} but `env.task` is {}",
                            task.name(),
                            t.name()
                        )));
                    }
                    _ => {}
                }
                if e.dims() != (task.obs_dim(), task.act_dim()) {
                    return Err(bad(format!(
                        "`env` {} has S = {}, A = {}; {} needs {} and {}",
                        e.label(),
                        e.dims().0,
                        e.dims().1,
                        task.name(),
                        task.obs_dim(),
                        task.act_dim()
                    )));
                }
                e
            }
            None => EnvConfig::mujoco(task),
        };
        let dataset =
            config.get("dataset").and_then(|v| v.as_str()).unwrap_or_default().to_string();
        let seed = find_seed(&config);
        Ok(RunInfo { dir: dir.to_path_buf(), algo, task, dataset, env, seed, config })
    }

    /// Loads [`AGENT_CHECKPOINT`] as the agent of `algo`, checking its dims against the task.
    pub fn load_agent(&self) -> Result<Agent, EvalError> {
        let path = self.dir.join(AGENT_CHECKPOINT);
        let agent = Agent::load(self.algo, &path)?;
        let (s, a) = agent.policy().dims();
        if (s, a) != (self.task.obs_dim(), self.task.act_dim()) {
            return Err(EvalError::Checkpoint {
                path,
                why: format!(
                    "the agent has S = {s}, A = {a}; {} needs {} and {}",
                    self.task.name(),
                    self.task.obs_dim(),
                    self.task.act_dim()
                ),
            });
        }
        Ok(agent)
    }
}

impl RunInfo {
    /// The settings of the run that decide its results, flattened to `table.key = value`: the
    /// `[settings]` (`[maple]` in run directories written before the config was split into
    /// parts; both read as `settings.`), `[dynamics]` and `mopo_kind`, without the seeds and
    /// the checkpoint cadence (which change no number). Runs whose maps are equal differ only
    /// in their seeds.
    pub fn result_settings(&self) -> BTreeMap<String, String> {
        let mut out = BTreeMap::new();
        for (table, prefix) in
            [("maple", "settings"), ("settings", "settings"), ("dynamics", "dynamics")]
        {
            if let Some(v) = self.config.get(table) {
                for (k, leaf) in crate::config::flatten_settings(v) {
                    out.insert(format!("{prefix}.{k}"), leaf.to_string());
                }
            }
        }
        if let Some(v) = self.config.get("mopo_kind") {
            out.insert("mopo_kind".into(), v.to_string());
        }
        out.retain(|k, _| !k.ends_with(".seed") && k != "settings.checkpoint_every");
        out
    }

    /// The termination rule the run's model rollouts used: `[rollout] termination`, else
    /// `[settings.model] termination` (`[maple.model]` in older files). An error when neither
    /// is recorded (a run without model rollouts) or the name is not a [`Variant`].
    pub fn termination(&self) -> Result<Variant, EvalError> {
        let at = |table: &str, sub: Option<&str>| {
            let t = self.config.get(table)?;
            let t = match sub {
                Some(s) => t.get(s)?,
                None => t,
            };
            t.get("termination").cloned()
        };
        let value = at("rollout", None)
            .or_else(|| at("settings", Some("model")))
            .or_else(|| at("maple", Some("model")));
        let path = self.dir.join(CONFIG_FILE);
        let value = value.ok_or_else(|| EvalError::Config {
            path: path.clone(),
            why: "records no termination rule ([rollout] or [settings.model] termination)".into(),
        })?;
        value.clone().try_into().map_err(|_| {
            let names: Vec<String> = Variant::ALL
                .iter()
                .filter_map(|v| toml::Value::try_from(v).ok().map(|t| t.to_string()))
                .collect();
            EvalError::Config {
                path,
                why: format!("termination {value} is none of {}", names.join(", ")),
            }
        })
    }
}

fn find_seed(v: &toml::Value) -> Option<u64> {
    let as_u64 = |x: &toml::Value| x.as_integer().and_then(|i| u64::try_from(i).ok());
    let t = v.as_table()?;
    let in_table = |name: &str| t.get(name).and_then(|x| x.get("seed")).and_then(as_u64);
    // The run's seed: top level, else the run's `[settings]` (`[maple]` before the config was
    // split into parts), else another table's — never the `[dynamics]` fit seed, which several
    // runs may share.
    let settings = || in_table("settings").or_else(|| in_table("maple"));
    t.get("seed").and_then(as_u64).or_else(settings).or_else(|| {
        t.iter()
            .filter(|(k, _)| k.as_str() != "dynamics")
            .find_map(|(_, x)| x.get("seed").and_then(as_u64))
    })
}

/// A finished evaluation of a run directory (what `eval.json` holds).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunEvaluation {
    /// The run directory.
    pub run: PathBuf,
    /// Its algorithm.
    pub algo: Algo,
    /// Its dataset label.
    pub dataset: String,
    /// Updates the evaluated agent was trained for.
    pub updates: u64,
    /// Wall seconds of the evaluation.
    pub secs: f64,
    /// The episodes and their summary.
    #[serde(flatten)]
    pub summary: EvalSummary,
}

#[cfg(test)]
mod tests;
