//! Reports over run directories written by `maple train`: the data of `maple report`.
//!
//! Each given path is a run directory (it holds `config.toml`) or a folder searched for run
//! directories three levels deep ([`discover`]). Runs are grouped by `(task, dataset, algo)` and
//! their resolved settings — the seeds of one configuration: runs whose `[settings]` or
//! `[dynamics]` settings differ in anything but the seed (and the checkpoint cadence) are
//! separate groups, labelled by the differing values (`maple [horizon=5 lambda=1]`), never
//! averaged ([`collect`]). From each `metrics.csv` the column [`SCORE_COLUMN`] against `epoch`
//! is read (non-finite values skipped). Per group:
//! - the learning curve ([`curve`]): at every epoch the mean ± std (population) over the runs
//!   that reached it, so runs of different lengths are all drawn (a shorter run just stops
//!   contributing);
//! - the final score per run: the last evaluated epoch's score, and the mean over the last
//!   10 % of the evaluated epochs (at least one); then mean ± std over the group's runs; plus
//!   the mean ± std of `eval.json` (`maple eval`) where runs have one;
//! - where runs have `maple eval --perturb` files (`eval-<scales>.json`), a table of those
//!   scores beside the nominal one, one column per perturbation;
//! - beside the scores: the behaviour data's own score (the dataset's mean episode return,
//!   normalised; `maple inspect`) and the paper's Table 2 number for the same task, dataset
//!   kind and algorithm where it has one ([`paper::table_2`]);
//! - a diagnostics table from each run's last `metrics.csv` row (mean rollout length, penalty,
//!   share of rollouts cut by the state bound, Q1, share of Bellman targets clipped to the Q
//!   bounds, α) and its ensemble's holdout MSE (`dynamics/fit_report.json`, mean over elites);
//! - a plain reading per task and dataset: where each algorithm stands against the behaviour
//!   data and the other algorithms, and how far its runs got ([`reading::reading`]);
//! - the fitted (or still fitting) ensembles found beside the runs (`ensembles/m<K>/`).
//!
//! A run directory needs only its small files — `config.toml`, `metrics.csv`, and optionally
//! `eval*.json`, `dynamics/fit_report.json` — so committed copies of runs report as the live
//! runs do. Where the recorded dataset file is not readable here, its score comes from a
//! `dataset.json` (`maple inspect --json`) in the run's folder or the one above.
//!
//! The markdown is [`tables`]; a reference learning curve to draw beside the runs is an
//! [`Anchor`]; [`reading::write_section`] puts a report into a results document between
//! markers.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use maple_dynamics::FitReport;
use maple_train::run::dir::CONFIG_FILE;
use maple_train::run::{Metrics, RunRecord};

use crate::LabError;

pub mod paper;
pub mod reading;
pub mod tables;

pub use maple_core::stats::mean_std;
pub use tables::{body, diagnostics_table, markdown, robustness_table, suite_terms_table, table};

/// The metrics column the report reads.
pub const SCORE_COLUMN: &str = "eval/normalized_score";

/// A reference learning curve (`--anchor`).
#[derive(Clone, Debug, PartialEq)]
pub struct Anchor {
    /// Legend entry.
    pub label: String,
    /// `(epoch, score)`.
    pub points: Vec<(f64, f64)>,
}

impl Anchor {
    /// Reads a CSV with `epoch` and `mean` columns (other columns ignored, non-numbers refused).
    pub fn read(path: &Path, label: Option<&str>) -> Result<Anchor, LabError> {
        let refuse = |reason: String| LabError::Anchor { path: path.to_path_buf(), reason };
        let text = std::fs::read_to_string(path)
            .map_err(|e| refuse(format!("cannot read the anchor curve: {e}")))?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header: Vec<&str> = lines.next().unwrap_or("").split(',').map(str::trim).collect();
        let col = |name: &str| header.iter().position(|h| *h == name);
        let (Some(e), Some(m)) = (col("epoch"), col("mean")) else {
            return Err(refuse("an anchor curve needs `epoch` and `mean` columns".into()));
        };
        let mut points = Vec::new();
        for (i, line) in lines.enumerate() {
            let f: Vec<&str> = line.split(',').map(str::trim).collect();
            let num = |j: usize| f.get(j).and_then(|v| v.parse::<f64>().ok());
            let (Some(x), Some(y)) = (num(e), num(m)) else {
                return Err(refuse(format!("row {}: not a number in `epoch` or `mean`", i + 1)));
            };
            points.push((x, y));
        }
        if points.is_empty() {
            return Err(refuse("the anchor curve has no rows".into()));
        }
        let label = label.map_or_else(
            || path.file_stem().map_or("anchor".into(), |s| s.to_string_lossy().into_owned()),
            str::to_string,
        );
        Ok(Anchor { label, points })
    }
}

/// One run's curve and identity.
#[derive(Clone, Debug)]
pub struct RunCurve {
    /// The run directory.
    pub dir: PathBuf,
    /// Its seed, if recorded.
    pub seed: Option<u64>,
    /// Rows of `metrics.csv`.
    pub epochs: usize,
    /// `(epoch, score)` for every evaluated epoch, in order.
    pub scores: Vec<(f64, f64)>,
    /// The `maple eval` score (`eval.json`), if present.
    pub eval_score: Option<f64>,
    /// `maple eval --perturb` scores: `eval-<label>.json` files by label (e.g. `mass1.2`).
    pub perturbed: BTreeMap<String, f64>,
    /// The last `metrics.csv` row, by column (the diagnostics).
    pub last_row: BTreeMap<String, f64>,
    /// Mean final holdout MSE of the ensemble's elites (`dynamics/fit_report.json`).
    pub holdout_mse: Option<f64>,
}

impl RunCurve {
    /// The last evaluated epoch's score.
    pub fn last(&self) -> f64 {
        self.scores.last().map_or(f64::NAN, |p| p.1)
    }

    /// The mean score over the last 10 % of the evaluated epochs (at least one).
    pub fn last_tenth(&self) -> f64 {
        let n = self.scores.len();
        let k = n.div_ceil(10).max(1).min(n);
        if k == 0 {
            return f64::NAN;
        }
        self.scores[n - k..].iter().map(|p| p.1).sum::<f64>() / k as f64
    }
}

/// `(task, dataset label, algo)`.
pub type GroupKey = (String, String, String);

/// The evaluated epochs of a run's metrics: `(rows, [(epoch, score)])` with the finite scores
/// of [`SCORE_COLUMN`], or why it has none.
pub fn scores(m: &Metrics) -> Result<(usize, Vec<(f64, f64)>), String> {
    if m.position("epoch").is_none() {
        return Err("metrics.csv has no `epoch` column".into());
    }
    let Some(out) = m.series("epoch", SCORE_COLUMN) else {
        return Err(format!("metrics.csv has no `{SCORE_COLUMN}` column (no evaluation columns)"));
    };
    if out.is_empty() {
        return Err(format!(
            "metrics.csv has {} rows but no finite `{SCORE_COLUMN}` (trained with \
             --eval-episodes 0?)",
            m.rows.len()
        ));
    }
    Ok((m.rows.len(), out))
}

/// Finds run directories under `p` (itself, or up to three levels down).
pub fn discover(p: &Path, out_dir: &Path, found: &mut Vec<PathBuf>) -> Result<(), LabError> {
    fn walk(p: &Path, depth: usize, out_dir: &Path, found: &mut Vec<PathBuf>) {
        if p.join(CONFIG_FILE).is_file() {
            found.push(p.to_path_buf());
            return;
        }
        if depth == 0 || p == out_dir {
            return;
        }
        let Ok(rd) = std::fs::read_dir(p) else { return };
        let mut subs: Vec<PathBuf> =
            rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|q| q.is_dir()).collect();
        subs.sort();
        for q in subs {
            walk(&q, depth - 1, out_dir, found);
        }
    }
    if !p.is_dir() {
        return Err(LabError::NoRuns { path: p.to_path_buf(), reason: "no such directory" });
    }
    let before = found.len();
    walk(p, 3, out_dir, found);
    if found.len() == before {
        return Err(LabError::NoRuns {
            path: p.to_path_buf(),
            reason: "no run directory (a folder with config.toml) in it or three levels below",
        });
    }
    Ok(())
}

/// The report's data: groups of runs and the runs left out with their reasons.
#[derive(Debug, Default)]
pub struct Collected {
    /// Runs per group.
    pub groups: BTreeMap<GroupKey, Vec<RunCurve>>,
    /// `(run, why)` for every run left out.
    pub skipped: Vec<(PathBuf, String)>,
    /// The behaviour data's normalised score per recorded dataset path (`None`: the file is
    /// not readable here, or its task has no reference scores).
    pub data_scores: BTreeMap<String, Option<f64>>,
}

/// The short dataset label: the file (or folder) stem of the recorded path.
pub fn dataset_label(d: &str) -> String {
    let p = Path::new(d);
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| d.to_string())
}

/// One run read: its group key, its resolved settings but the seed, its curve.
type ReadRun = (GroupKey, BTreeMap<String, String>, RunCurve);

/// Reads every run of `dirs` (see the module docs).
pub fn collect(dirs: &[PathBuf]) -> Collected {
    let mut c = Collected::default();
    let mut read: Vec<ReadRun> = Vec::new();
    for dir in dirs {
        match read_run(dir, &mut c.data_scores) {
            Ok(run) => read.push(run),
            Err(why) => c.skipped.push((dir.clone(), why)),
        }
    }
    c.groups = group_by_settings(read);
    c
}

/// One run directory's curve, group key and settings, or why it is left out; the behaviour
/// data's score of its dataset goes into `data_scores` the first time it is known.
fn read_run(
    dir: &Path,
    data_scores: &mut BTreeMap<String, Option<f64>>,
) -> Result<ReadRun, String> {
    let record = RunRecord::open(dir).map_err(|e| e.to_string())?;
    let info = record.info().map_err(|e| e.to_string())?;
    let metrics = record.metrics().map_err(|e| e.to_string())?;
    let (epochs, scores) = scores(&metrics)?;
    let eval_score = record.evaluation().map(|e| e.summary.normalized_score);
    let perturbed = record
        .perturbed_evaluations()
        .into_iter()
        .map(|(label, e)| (label, e.summary.normalized_score))
        .collect();
    let key = (info.task.name().to_string(), info.dataset.clone(), info.algo.name().to_string());
    if data_scores.get(&info.dataset).is_none_or(Option::is_none) {
        data_scores.insert(info.dataset.clone(), data_score(&info.dataset, &record));
    }
    let run = RunCurve {
        dir: dir.to_path_buf(),
        seed: info.seed,
        epochs,
        scores,
        eval_score,
        perturbed,
        last_row: metrics.last_row(),
        holdout_mse: record.fit_report().as_ref().and_then(elite_holdout_mse),
    };
    Ok((key, info.result_settings(), run))
}

/// Runs of one (task, dataset, algo) that differ in a setting other than the seed are never
/// averaged together: each distinct setting gets its own group, labelled by the values of the
/// keys that differ (`maple [horizon=5 lambda=1]`).
fn group_by_settings(read: Vec<ReadRun>) -> BTreeMap<GroupKey, Vec<RunCurve>> {
    let mut differing: BTreeMap<GroupKey, std::collections::BTreeSet<String>> = BTreeMap::new();
    for (key, set, _) in &read {
        let d = differing.entry(key.clone()).or_default();
        for (_, other, _) in read.iter().filter(|(k, _, _)| k == key) {
            for k in set.keys().chain(other.keys()) {
                if set.get(k) != other.get(k) {
                    d.insert(k.clone());
                }
            }
        }
    }
    let mut groups: BTreeMap<GroupKey, Vec<RunCurve>> = BTreeMap::new();
    for (key, set, run) in read {
        let keys = &differing[&key];
        let label = if keys.is_empty() {
            key.2.clone()
        } else {
            let kv: Vec<String> = keys
                .iter()
                .map(|k| {
                    let name = k.strip_prefix("settings.").unwrap_or(k);
                    format!("{name}={}", set.get(k).map_or("–", String::as_str))
                })
                .collect();
            format!("{} [{}]", key.2, kv.join(" "))
        };
        groups.entry((key.0, key.1, label)).or_default().push(run);
    }
    groups
}

/// The mean normalised episode score of the dataset at `path` (`maple inspect`'s), or, where
/// that file is not readable here, of the run's dataset summary
/// ([`RunRecord::dataset_summary_score`]).
fn data_score(path: &str, run: &RunRecord) -> Option<f64> {
    if let Ok(r) = maple_data::inspect(path) {
        return Some(r.normalized_score?.score.mean);
    }
    run.dataset_summary_score()
}

/// Mean final holdout MSE over the elites of a fit report.
pub fn elite_holdout_mse(r: &FitReport) -> Option<f64> {
    let v: Vec<f64> = r
        .elites
        .iter()
        .filter_map(|&k| r.final_holdout_mse.get(k).map(|&x| f64::from(x)))
        .collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Mean ± std over the group's runs at every epoch some run evaluated: `(epoch, mean, std, n)`.
pub fn curve(runs: &[RunCurve]) -> Vec<(f64, f64, f64, usize)> {
    let mut at: BTreeMap<i64, Vec<f64>> = BTreeMap::new();
    for r in runs {
        for &(e, s) in &r.scores {
            at.entry(e.round() as i64).or_default().push(s);
        }
    }
    at.into_iter()
        .map(|(e, v)| {
            let (m, s) = mean_std(&v);
            (e as f64, m, s, v.len())
        })
        .collect()
}

#[cfg(test)]
mod tests;
