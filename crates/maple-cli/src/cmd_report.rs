//! `maple report runs/A runs/B … [--out DIR]`: learning curves and a table of final scores over
//! run directories written by `maple train`.
//!
//! Each argument is a run directory (it holds `config.toml`) or a folder searched for run
//! directories (three levels deep). Runs are grouped by `(task, dataset, algo)` and their
//! resolved settings — the seeds of one configuration: runs whose `[settings]` or `[dynamics]`
//! settings differ in anything but the seed (and the checkpoint cadence) are separate groups,
//! labelled by the differing values (`maple [horizon=5 lambda=1]`), never averaged. From each `metrics.csv` the column `eval/normalized_score` against
//! `epoch` is read (non-finite values skipped). Per group:
//! - the learning curve: at every epoch the mean ± std (population) over the runs that reached
//!   it, so runs of different lengths are all drawn (a shorter run just stops contributing);
//! - the final score per run: the last evaluated epoch's score, and the mean over the last 10 %
//!   of the evaluated epochs (at least one); then mean ± std over the group's runs; plus the
//!   mean ± std of `eval.json` (`maple eval`) where runs have one;
//! - where runs have `maple eval --perturb` files (`eval-<scales>.json`), a table of those
//!   scores beside the nominal one, one column per perturbation.
//!
//! - beside the scores: the behaviour data's own score (the dataset's mean episode return,
//!   normalised; `maple inspect`), also drawn as a dashed line, and the paper's Table 2 number
//!   for the same task, dataset kind and algorithm where it has one ([`paper::table_2`]);
//! - a diagnostics table from each run's last `metrics.csv` row (mean rollout length, penalty,
//!   share of rollouts cut by the state bound, Q1, share of Bellman targets clipped to the Q
//!   bounds, α) and its ensemble's holdout MSE (`dynamics/fit_report.json`, mean over elites).
//!
//! - a plain reading per task and dataset: where each algorithm stands against the behaviour
//!   data and the other algorithms, and how far its runs got ([`reading::reading`]);
//! - the fitted (or still fitting) ensembles found beside the runs (`ensembles/m<K>/`).
//!
//! A run directory needs only its small files — `config.toml`, `metrics.csv`, and optionally
//! `eval*.json`, `dynamics/fit_report.json` — so the committed copies of `docs/campaign/` report
//! as the live runs do. Where the recorded dataset file is not readable here, its score comes from
//! a `dataset.json` (`maple inspect --json`) in the run's folder or the one above.
//!
//! `--anchor FILE` draws a reference learning curve (a CSV with `epoch` and `mean` columns, e.g.
//! the official MAPLE repository's logged runs) in every panel, clipped to the epochs the
//! panel's runs reached; `--anchor-label` names it. `--section FILE` also writes the report into
//! `FILE` between the lines `<!-- BEGIN maple report NAME -->` and `<!-- END maple report NAME -->`
//! (NAME: the last component of `--out`; appended if the markers are missing), with the figure
//! linked relative to `FILE`, so a results document regenerates from one command.
//!
//! Writes `DIR/curves.png`, `DIR/curves.svg` (one panel per task and dataset, one curve per
//! algorithm) and `DIR/report.md` (also printed). Runs without evaluation columns or values, and
//! unreadable run directories, are listed with the reason and left out.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use maple_dynamics::FitReport;
use maple_train::run::{Metrics, RunRecord};

use crate::plot::{Figure, LegendPos, LinePlot, PALETTE, Panel, RefLine, Series};

mod paper;
mod reading;

/// The metrics column the report reads.
pub const SCORE_COLUMN: &str = "eval/normalized_score";

/// Arguments of `maple report`.
#[derive(clap::Args, Clone, Debug)]
pub struct ReportArgs {
    /// Run directories, or folders holding run directories.
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Where the plots and `report.md` go.
    #[arg(long, default_value = "runs/report")]
    pub out: PathBuf,
    /// A reference learning curve to draw in every panel: a CSV with `epoch` and `mean` columns.
    #[arg(long)]
    pub anchor: Option<PathBuf>,
    /// The reference curve's legend entry (default: the file's stem).
    #[arg(long, requires = "anchor")]
    pub anchor_label: Option<String>,
    /// Also write the report into this markdown file, between its `maple report` markers.
    #[arg(long)]
    pub section: Option<PathBuf>,
}

impl ReportArgs {
    /// A report of `runs` into `out`, without an anchor or a section.
    #[cfg(test)]
    pub fn new(runs: Vec<PathBuf>, out: PathBuf) -> Self {
        ReportArgs { runs, out, anchor: None, anchor_label: None, section: None }
    }
}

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
    pub fn read(path: &Path, label: Option<&str>) -> Result<Anchor> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read the anchor curve", path.display()))?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header: Vec<&str> = lines.next().unwrap_or("").split(',').map(str::trim).collect();
        let col = |name: &str| header.iter().position(|h| *h == name);
        let (Some(e), Some(m)) = (col("epoch"), col("mean")) else {
            bail!("{}: an anchor curve needs `epoch` and `mean` columns", path.display());
        };
        let mut points = Vec::new();
        for (i, line) in lines.enumerate() {
            let f: Vec<&str> = line.split(',').map(str::trim).collect();
            let num = |j: usize| f.get(j).and_then(|v| v.parse::<f64>().ok());
            let (Some(x), Some(y)) = (num(e), num(m)) else {
                bail!("{}: row {}: not a number in `epoch` or `mean`", path.display(), i + 1);
            };
            points.push((x, y));
        }
        if points.is_empty() {
            bail!("{}: the anchor curve has no rows", path.display());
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

pub use maple_core::stats::mean_std;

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
pub fn discover(p: &Path, out_dir: &Path, found: &mut Vec<PathBuf>) -> Result<()> {
    fn walk(p: &Path, depth: usize, out_dir: &Path, found: &mut Vec<PathBuf>) {
        if p.join("config.toml").is_file() {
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
        bail!("{}: no such directory", p.display());
    }
    let before = found.len();
    walk(p, 3, out_dir, found);
    if found.len() == before {
        bail!(
            "{}: no run directory (a folder with config.toml) in it or three levels below",
            p.display()
        );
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

/// Reads every run of `dirs` (see the module docs).
pub fn collect(dirs: &[PathBuf]) -> Collected {
    let mut c = Collected::default();
    let mut read: Vec<(GroupKey, BTreeMap<String, String>, RunCurve)> = Vec::new();
    for dir in dirs {
        let record = match RunRecord::open(dir) {
            Ok(r) => r,
            Err(e) => {
                c.skipped.push((dir.clone(), e.to_string()));
                continue;
            }
        };
        let (info, metrics) = match (record.info(), record.metrics()) {
            (Ok(i), Ok(m)) => (i, m),
            (Err(e), _) => {
                c.skipped.push((dir.clone(), e.to_string()));
                continue;
            }
            (_, Err(e)) => {
                c.skipped.push((dir.clone(), e.to_string()));
                continue;
            }
        };
        let (epochs, scores) = match scores(&metrics) {
            Ok(x) => x,
            Err(why) => {
                c.skipped.push((dir.clone(), why));
                continue;
            }
        };
        let eval_score = record.evaluation().map(|e| e.summary.normalized_score);
        let perturbed = record
            .perturbed_evaluations()
            .into_iter()
            .map(|(label, e)| (label, e.summary.normalized_score))
            .collect();
        let key =
            (info.task.name().to_string(), info.dataset.clone(), info.algo.name().to_string());
        if c.data_scores.get(&info.dataset).is_none_or(Option::is_none) {
            c.data_scores.insert(info.dataset.clone(), data_score(&info.dataset, dir));
        }
        let run = RunCurve {
            dir: dir.clone(),
            seed: info.seed,
            epochs,
            scores,
            eval_score,
            perturbed,
            last_row: metrics.last_row(),
            holdout_mse: record.fit_report().as_ref().and_then(elite_holdout_mse),
        };
        read.push((key, info.result_settings(), run));
    }
    // Runs of one (task, dataset, algo) that differ in a setting other than the seed are never
    // averaged together: each distinct setting gets its own group, labelled by the values of
    // the keys that differ (`maple [horizon=5 lambda=1]`).
    let mut differing: BTreeMap<GroupKey, std::collections::BTreeSet<String>> = BTreeMap::new();
    for (key, set, _) in &read {
        let d = differing.entry(key.clone()).or_default();
        for (other_key, other, _) in &read {
            if other_key != key {
                continue;
            }
            for k in set.keys().chain(other.keys()) {
                if set.get(k) != other.get(k) {
                    d.insert(k.clone());
                }
            }
        }
    }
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
        c.groups.entry((key.0, key.1, label)).or_default().push(run);
    }
    c
}

/// The mean normalised episode score of the dataset at `path` (`maple inspect`'s), or, where
/// that file is not readable here, of the `dataset.json` (`maple inspect --json`) in the run
/// directory `run` or its parent.
fn data_score(path: &str, run: &Path) -> Option<f64> {
    if let Ok(r) = maple_data::inspect(path) {
        return Some(r.normalized_score?.score.mean);
    }
    [run.join("dataset.json"), run.parent()?.join("dataset.json")].iter().find_map(|p| {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()?;
        v.pointer("/normalized_score/score/mean")?.as_f64()
    })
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

fn pm(v: &[f64]) -> String {
    if v.is_empty() {
        return "–".into();
    }
    let (m, s) = mean_std(v);
    format!("{m:.1} ± {s:.1}")
}

/// The markdown table of final scores, with the behaviour data's score and the paper's.
pub fn table(c: &Collected) -> String {
    let mut t = String::from(
        "| task | dataset | algo | seeds | epochs | last epoch | last 10 % of epochs | maple eval \
         | data | paper (Table 2) |\n|---|---|---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for ((task, data, algo), runs) in &c.groups {
        let last: Vec<f64> = runs.iter().map(RunCurve::last).collect();
        let tenth: Vec<f64> = runs.iter().map(RunCurve::last_tenth).collect();
        let evals: Vec<f64> = runs.iter().filter_map(|r| r.eval_score).collect();
        let (lo, hi) =
            runs.iter().fold((usize::MAX, 0), |(a, b), r| (a.min(r.epochs), b.max(r.epochs)));
        let epochs = if lo == hi { lo.to_string() } else { format!("{lo}–{hi}") };
        let eval = pm_of(runs.len(), &evals);
        let own =
            c.data_scores.get(data).copied().flatten().map_or("–".into(), |v| format!("{v:.1}"));
        let label = dataset_label(data);
        let theirs = paper::table_2(task, &label, algo).unwrap_or("–");
        let _ = writeln!(
            t,
            "| {task} | {label} | {algo} | {} | {epochs} | {} | {} | {eval} | {own} | {theirs} |",
            runs.len(),
            pm(&last),
            pm(&tenth),
        );
    }
    t
}

/// The diagnostics columns: `(metrics.csv column, header)`.
const DIAGNOSTICS: [(&str, &str); 9] = [
    ("rollout/mean_length", "rollout length"),
    ("rollout/penalty_mean", "penalty U"),
    ("rollout/bound_cut_frac", "cut by bound"),
    ("train/q1_mean", "Q1"),
    ("train/target_clipped_low", "y clipped low"),
    ("train/target_clipped_high", "y clipped high"),
    ("train/alpha", "α"),
    ("train/vae_state", "VAE Δs error"),
    ("train/vae_kl", "VAE KL"),
];

/// Mean over the group's runs of each diagnostic at the last epoch, and the ensemble's holdout
/// MSE (`–` where no run has the value, or it is not finite).
pub fn diagnostics_table(c: &Collected) -> String {
    let mut t = String::from("| task | dataset | algo |");
    for (_, h) in DIAGNOSTICS {
        let _ = write!(t, " {h} |");
    }
    t.push_str(" model holdout MSE |\n|---|---|---|");
    t.push_str(&"---:|".repeat(DIAGNOSTICS.len() + 1));
    t.push('\n');
    let mean = |v: Vec<f64>| -> String {
        let v: Vec<f64> = v.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return "–".into();
        }
        let m = v.iter().sum::<f64>() / v.len() as f64;
        if m != 0.0 && m.abs() < 0.01 { format!("{m:.2e}") } else { format!("{m:.3}") }
    };
    for ((task, data, algo), runs) in &c.groups {
        let _ = write!(t, "| {task} | {} | {algo} |", dataset_label(data));
        for (col, _) in DIAGNOSTICS {
            let v = runs.iter().filter_map(|r| r.last_row.get(col).copied()).collect();
            let _ = write!(t, " {} |", mean(v));
        }
        let _ = writeln!(t, " {} |", mean(runs.iter().filter_map(|r| r.holdout_mse).collect()));
    }
    t
}

/// The learning-curve figure: one panel per `(task, dataset)`, one curve per algorithm, and the
/// anchor curve (if any) up to the last epoch the panel's runs reached.
pub fn figure(c: &Collected, anchor: Option<&Anchor>) -> Figure {
    let algos: Vec<&String> = {
        let mut v: Vec<&String> = c.groups.keys().map(|k| &k.2).collect();
        v.sort();
        v.dedup();
        v
    };
    let mut panels: BTreeMap<(String, String), Vec<Series>> = BTreeMap::new();
    let data_line = |data: &String| -> Vec<RefLine> {
        c.data_scores
            .get(data)
            .copied()
            .flatten()
            .map(|y| RefLine { name: "behaviour data".into(), y, color: crate::plot::GREY })
            .into_iter()
            .collect()
    };
    for ((task, data, algo), runs) in &c.groups {
        let pts = curve(runs);
        let color = PALETTE[algos.iter().position(|a| *a == algo).unwrap_or(0) % PALETTE.len()];
        let mut s = Series::line(
            format!("{algo} ({} seed{})", runs.len(), if runs.len() == 1 { "" } else { "s" }),
            pts.iter().map(|p| (p.0, p.1)).collect(),
            color,
        );
        s.band = Some(pts.iter().map(|p| (p.1 - p.2, p.1 + p.2)).collect());
        s.markers = pts.len() < 30;
        panels.entry((task.clone(), data.clone())).or_default().push(s);
    }
    if let Some(a) = anchor {
        for series in panels.values_mut() {
            let last = series.iter().flat_map(|s| s.points.iter().map(|p| p.0)).fold(0.0, f64::max);
            let points: Vec<(f64, f64)> =
                a.points.iter().copied().filter(|p| p.0 <= last.max(1.0)).collect();
            let mut s = Series::line(a.label.clone(), points, crate::plot::TAB10[7]);
            s.style = crate::plot::Style::Dashed;
            series.push(s);
        }
    }
    let n = panels.len();
    Figure {
        title: "normalised score vs epoch (mean ± std over seeds)".into(),
        cols: n.clamp(1, 2),
        panel_size: (640, 420),
        panels: panels
            .into_iter()
            .map(|((task, data), series)| {
                Panel::Line(LinePlot {
                    title: format!("{task} · {}", dataset_label(&data)),
                    x_label: "epoch".into(),
                    y_label: "D4RL normalised score".into(),
                    series,
                    ref_lines: data_line(&data),
                    y_range: None,
                    legend: LegendPos::UpperLeft,
                    integer_x: true,
                })
            })
            .collect(),
    }
}

/// `mean ± std` of the runs' values, with `(k of n)` when only some runs have one.
fn pm_of(runs: usize, v: &[f64]) -> String {
    match v.len() {
        0 => "–".into(),
        k if k == runs => pm(v),
        k => format!("{} ({k} of {runs})", pm(v)),
    }
}

/// The table of `maple eval` scores under nominal and perturbed dynamics (`None` when no run
/// has a perturbed evaluation): one column per perturbation label found.
pub fn robustness_table(c: &Collected) -> Option<String> {
    let labels: std::collections::BTreeSet<&String> =
        c.groups.values().flatten().flat_map(|r| r.perturbed.keys()).collect();
    if labels.is_empty() {
        return None;
    }
    let mut t = String::from("| task | dataset | algo | seeds | nominal |");
    for l in &labels {
        let _ = write!(t, " {l} |");
    }
    t.push_str("\n|---|---|---|---:|---:|");
    t.push_str(&"---:|".repeat(labels.len()));
    t.push('\n');
    for ((task, data, algo), runs) in &c.groups {
        let nominal: Vec<f64> = runs.iter().filter_map(|r| r.eval_score).collect();
        let _ = write!(
            t,
            "| {task} | {} | {algo} | {} | {} |",
            dataset_label(data),
            runs.len(),
            pm_of(runs.len(), &nominal)
        );
        for l in &labels {
            let v: Vec<f64> = runs.iter().filter_map(|r| r.perturbed.get(*l).copied()).collect();
            let _ = write!(t, " {} |", pm_of(runs.len(), &v));
        }
        t.push('\n');
    }
    Some(t)
}

/// The whole `report.md`; the figure is linked as `figure` (a path or URL).
pub fn markdown(c: &Collected, figure: &Path) -> String {
    let mut md = String::from("# Report\n\n");
    md.push_str(&body(c, figure, None, &[]));
    md
}

/// The report without its title: scores, reading, diagnostics, ensembles (also those in the
/// folders `given`), runs. The figure is linked as `figure`; `anchor` names the reference curve
/// drawn in it.
pub fn body(c: &Collected, figure: &Path, anchor: Option<&str>, given: &[PathBuf]) -> String {
    let runs: usize = c.groups.values().map(Vec::len).sum();
    let mut md = format!(
        "{runs} run(s) in {} group(s) (task, dataset, algo). Scores are `{SCORE_COLUMN}` \
         of `metrics.csv` (D4RL-normalised, ×100); `last 10 %` is the mean over the last tenth \
         of the evaluated epochs; `maple eval` is `eval.json`; every cell is mean ± std \
         (population) over the group's runs.\n\n",
        c.groups.len()
    );
    md.push_str(&table(c));
    let _ = writeln!(
        md,
        "\n`data` is the behaviour data's own score (mean normalised episode return of the \
         dataset, also the dashed line of the curves); `paper (Table 2)` is the appendix's \
         OSI-MAPLE, VariBAD-MAPLE, VariBAD, MOPO or SAC number for the same task and dataset kind (\"mixed\" = \
         medium-replay).\n\n![learning curves]({})\n\nLearning curves (mean ± std over seeds; \
         the behaviour data dashed{}): `{}` and its SVG.\n",
        figure.display(),
        anchor.map_or(String::new(), |a| format!("; the reference curve \"{a}\" dashed grey")),
        figure.display()
    );
    md.push_str("\n## Reading\n\n");
    md.push_str(&reading::reading(c));
    md.push('\n');
    md.push_str(
        "## Diagnostics (last epoch)\n\nFrom each run's last `metrics.csv` row, mean over the \
         group's runs: mean rollout length (of H), mean clipped penalty, share of rollouts ended \
         by the ±100 state bound, mean Q1 on the batches, shares of Bellman targets clipped up to \
         the lower and down to the upper Q bound (context agents only), α, the VariBAD pair's \
         reconstruction error of Δs and KL to N(0, I) (mean of both extractors); and the mean \
         final holdout MSE of the ensemble's elites.\n\n",
    );
    md.push_str(&diagnostics_table(c));
    md.push('\n');
    md.push_str(&ensembles_part(c, given));
    if let Some(t) = robustness_table(c) {
        md.push_str(
            "## Perturbed dynamics\n\n`maple eval --perturb` scores (`eval-<scales>.json`; the \
             label names the scales of gravity, friction and body masses that differ from 1) \
             beside the nominal `eval.json`, D4RL-normalised, mean ± std over the group's runs.\n\n",
        );
        md.push_str(&t);
        md.push('\n');
    }
    md.push_str("## Runs\n\n");
    for ((task, data, algo), rs) in &c.groups {
        for r in rs {
            let seed = r.seed.map_or("?".into(), |s| s.to_string());
            let _ = writeln!(
                md,
                "- `{}`: {task}, {}, {algo}, seed {seed}, {} epochs ({} evaluated)",
                r.dir.display(),
                dataset_label(data),
                r.epochs,
                r.scores.len()
            );
        }
    }
    if !c.skipped.is_empty() {
        md.push_str("\n## Left out\n\n");
        for (d, why) in &c.skipped {
            let _ = writeln!(md, "- `{}`: {why}", d.display());
        }
    }
    md
}

/// The name of the results section a report into `out` writes: `out`'s last component.
fn section_name(out: &Path) -> String {
    out.file_name().map_or("report".into(), |s| s.to_string_lossy().into_owned())
}

/// The ensembles' part of the report (empty when there are none).
fn ensembles_part(c: &Collected, given: &[PathBuf]) -> String {
    reading::ensembles(c, given).map_or(String::new(), |t| {
        format!(
            "## Ensembles\n\nThe dynamics ensembles beside the runs (`ensembles/m<K>/`): a \
             finished fit's `fit_report.json`, or an unfinished fit's newest state.\n\n{t}\n"
        )
    })
}

/// Runs `maple report`.
pub fn run(a: &ReportArgs) -> Result<()> {
    let mut dirs = Vec::new();
    for p in &a.runs {
        if let Err(e) = discover(p, &a.out, &mut dirs) {
            // A results section still says what there is (the ensembles, no run yet).
            if a.section.is_none() || !p.is_dir() {
                return Err(e);
            }
        }
    }
    dirs.sort();
    dirs.dedup();
    let c = collect(&dirs);
    for (d, why) in &c.skipped {
        eprintln!("report: leaving out {}: {why}", d.display());
    }
    if let (true, Some(file)) = (c.groups.is_empty(), &a.section) {
        let name = section_name(&a.out);
        let mut md = format!(
            "No run here has an evaluated epoch yet ({} run folder(s) found).\n\n",
            dirs.len()
        );
        md.push_str(&ensembles_part(&c, &a.runs));
        reading::write_section(file, &name, &reading::demote(&md))?;
        println!("-> {} (section {name}: no runs yet)", file.display());
        return Ok(());
    }
    if c.groups.is_empty() {
        bail!(
            "no evaluation scores to report in the {} run(s) found (see the reasons above)",
            dirs.len()
        );
    }
    let anchor =
        a.anchor.as_deref().map(|p| Anchor::read(p, a.anchor_label.as_deref())).transpose()?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    figure(&c, anchor.as_ref()).save(&a.out.join("curves"))?;
    let label = anchor.as_ref().map(|x| x.label.as_str());
    let md = format!("# Report\n\n{}", body(&c, Path::new("curves.png"), label, &a.runs));
    let path = a.out.join("report.md");
    maple_core::atomic_write(&path, md.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    if let Some(file) = &a.section {
        let name = section_name(&a.out);
        let fig = reading::relative_to(&a.out.join("curves.png"), file);
        reading::write_section(file, &name, &reading::demote(&body(&c, &fig, label, &a.runs)))?;
        println!("-> {} (section {name})", file.display());
    }
    print!("{md}");
    println!("-> {}", path.display());
    Ok(())
}

#[cfg(test)]
mod tests;
