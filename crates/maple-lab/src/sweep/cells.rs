//! A sweep's runs as the appendix reports them: a *cell* is a task (a dataset) and a setting
//! (a value of each setting axis: the varied keys other than `seed`, `env` and `dataset`); its
//! runs are its seeds, each scored by its last evaluated epoch's D4RL-normalised score (the
//! paper's "last iteration"), summarised as mean ± standard error (the sample standard
//! deviation over √n; none for a single seed). A setting axis is categorical: its values in the
//! sweep file's order, each labelled as the file writes it (`λ=1.0`).
//!
//! [`SweepCells::of`] scores a plan's runs; [`table3`] and [`best_vs_loosest`] are the tables
//! of `maple sweep report`; [`best`], [`loosest`] and the selections below serve its figures.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use maple_train::run::read_metrics;
use toml::Value;

use super::file::{SweepFile, same};
use super::plan::{PlannedRun, SweepPlan};
use crate::report::{dataset_label, scores};

/// A sweep's scored cells.
#[derive(Clone, Debug)]
pub struct SweepCells {
    /// The setting axes, in the file's order.
    pub axes: Vec<Axis>,
    /// The cells: by task (sorted), then setting in the sweep's grid order.
    pub cells: Vec<Cell>,
    /// The others, as `run id (state)`.
    pub left_out: Vec<String>,
}

impl SweepCells {
    /// Scores every run of `plan` from its `metrics.csv`.
    pub fn of(plan: &SweepPlan) -> SweepCells {
        let axes = setting_axes(&plan.file);
        let (scored, left_out) = score_runs(&plan.runs, &axes);
        SweepCells { cells: cells(&scored), axes, left_out }
    }

    /// Runs with an evaluated epoch (each is one seed of one cell).
    pub fn scored(&self) -> usize {
        self.cells.iter().map(|c| c.scores.len()).sum()
    }

    /// Table 3 and the best-against-loosest table, and the runs left out.
    pub fn tables(&self) -> String {
        let mut md = table3(&self.cells, &self.axes);
        md.push_str(&best_vs_loosest(&self.cells, &self.axes));
        if !self.left_out.is_empty() {
            let _ = writeln!(md, "\nNot evaluated yet (left out): {}\n", self.left_out.join(", "));
        }
        md
    }
}

/// A setting axis of the sweep (a varied key other than seed, env and dataset): its values in
/// grid order, each as the sweep file writes it.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// The normalised key (`set.horizon`, `models`).
    pub key: String,
    /// Its values, in the sweep file's order.
    pub values: Vec<Value>,
    /// Each value as the file writes it.
    pub written: Vec<String>,
}

impl Axis {
    /// `H`, `m`, `λ`, or the key.
    pub fn name(&self) -> String {
        short(&self.key)
    }

    /// The grid position of `v` on this axis (numbers compare by value: `1` is `1.0`).
    pub fn position(&self, v: &Value) -> Option<usize> {
        self.values.iter().position(|x| same(x, v))
    }

    /// Value `i` as written.
    pub fn written(&self, i: usize) -> String {
        self.written.get(i).cloned().unwrap_or_else(|| "?".into())
    }

    /// `H=10`.
    pub fn label(&self, i: usize) -> String {
        format!("{}={}", self.name(), self.written(i))
    }

    /// Value `i` as a number, if it is one.
    pub fn number(&self, i: usize) -> Option<f64> {
        self.values.get(i).and_then(num)
    }
}

/// One scored run: its task, its setting (its value's position on each setting axis) and its
/// score.
#[derive(Clone, Debug)]
struct Scored {
    task: String,
    setting: Vec<usize>,
    score: f64,
}

/// One cell of Table 3: a task and a setting, with the score of each of its seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct Cell {
    /// The dataset's label.
    pub task: String,
    /// Its value's position on each setting axis.
    pub setting: Vec<usize>,
    /// The score of each seed.
    pub scores: Vec<f64>,
}

impl Cell {
    /// The mean over the seeds.
    pub fn mean(&self) -> f64 {
        self.scores.iter().sum::<f64>() / self.scores.len().max(1) as f64
    }

    /// The standard error of the mean over the seeds: sample standard deviation / √n; `None`
    /// for a single seed.
    pub fn standard_error(&self) -> Option<f64> {
        maple_core::stats::standard_error(&self.scores)
    }

    /// `12.3 ± 0.4`; `12.3 ± –` for a single seed.
    pub fn mean_se(&self) -> String {
        match self.standard_error() {
            Some(se) => format!("{:.1} ± {se:.1}", self.mean()),
            None => format!("{:.1} ± –", self.mean()),
        }
    }

    /// `m=7 H=5 λ=1.0` over the axes `which` (all of them: `(all)` when there are none).
    pub fn label(&self, axes: &[Axis], which: &[usize]) -> String {
        let parts: Vec<String> =
            which.iter().filter_map(|&a| Some(axes.get(a)?.label(*self.setting.get(a)?))).collect();
        if parts.is_empty() { "(all)".into() } else { parts.join(" ") }
    }

    /// The written value of the axis `key` in this cell, `–` where the sweep does not vary it.
    pub fn value_of(&self, axes: &[Axis], key: &str) -> String {
        axes.iter()
            .position(|a| a.key == key)
            .and_then(|a| Some(axes[a].written(*self.setting.get(a)?)))
            .unwrap_or_else(|| "–".into())
    }
}

fn short(key: &str) -> String {
    match key.strip_prefix("set.").unwrap_or(key) {
        "horizon" => "H".into(),
        "lambda" => "λ".into(),
        "models" => "m".into(),
        k => k.to_string(),
    }
}

/// A value's own text (a string without quotes): the label where the file's spelling is not
/// known.
fn show(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn num(v: &Value) -> Option<f64> {
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64)).or_else(|| v.as_bool().map(f64::from))
}

/// The task of a run: its dataset's label.
pub fn task_of(r: &PlannedRun) -> String {
    let data = r.point.values.get("dataset").and_then(Value::as_str).unwrap_or("");
    dataset_label(data)
}

/// The setting axes of the sweep (varied, not seed / env / dataset), in the file's order, each
/// value labelled as the file writes it.
pub fn setting_axes(file: &SweepFile) -> Vec<Axis> {
    file.axes
        .iter()
        .chain(file.zips.iter().flatten())
        .filter(|(k, _)| !["seed", "env", "dataset"].contains(&k.as_str()))
        .map(|(k, values)| Axis {
            key: k.clone(),
            values: values.clone(),
            written: file
                .written
                .get(k)
                .filter(|w| w.len() == values.len())
                .cloned()
                .unwrap_or_else(|| values.iter().map(show).collect()),
        })
        .collect()
}

/// The runs with an evaluated epoch, scored; the others as `id (state)`.
fn score_runs(runs: &[PlannedRun], axes: &[Axis]) -> (Vec<Scored>, Vec<String>) {
    let mut scored = Vec::new();
    let mut left_out = Vec::new();
    for r in runs {
        let scores = read_metrics(&r.dir)
            .ok()
            .and_then(|m| scores(&m).ok())
            .map(|x| x.1)
            .unwrap_or_default();
        let setting: Option<Vec<usize>> =
            axes.iter().map(|a| a.position(r.point.values.get(&a.key)?)).collect();
        match (scores.last(), setting) {
            (Some(&(_, score)), Some(setting)) => {
                scored.push(Scored { task: task_of(r), setting, score })
            }
            _ => left_out.push(format!("{} ({})", r.id, r.state.describe(r.epochs))),
        }
    }
    (scored, left_out)
}

/// The cells of the scored runs: by task (sorted), then setting in the sweep's grid order.
fn cells(scored: &[Scored]) -> Vec<Cell> {
    let mut by: BTreeMap<(String, Vec<usize>), Vec<f64>> = BTreeMap::new();
    for s in scored {
        by.entry((s.task.clone(), s.setting.clone())).or_default().push(s.score);
    }
    by.into_iter().map(|((task, setting), scores)| Cell { task, setting, scores }).collect()
}

/// The tasks of `cells`, in order.
pub fn tasks(cells: &[Cell]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for c in cells {
        if out.last() != Some(&c.task) {
            out.push(c.task.clone());
        }
    }
    out
}

/// The cells of `task`.
pub fn of_task<'a>(cells: &'a [Cell], task: &str) -> Vec<&'a Cell> {
    cells.iter().filter(|c| c.task == task).collect()
}

/// The positions axis `a` takes among `cells`, in grid order.
pub fn values_run(cells: &[&Cell], a: usize) -> Vec<usize> {
    let set: BTreeSet<usize> = cells.iter().filter_map(|c| c.setting.get(a).copied()).collect();
    set.into_iter().collect()
}

/// The settings of the axes `which` that `cells` take, in grid order.
pub fn settings_run(cells: &[&Cell], which: &[usize]) -> Vec<Vec<usize>> {
    let set: BTreeSet<Vec<usize>> = cells
        .iter()
        .map(|c| which.iter().filter_map(|&a| c.setting.get(a).copied()).collect())
        .collect();
    set.into_iter().collect()
}

/// The axes that take two values or more among `cells`.
pub fn varied(cells: &[&Cell], axes: usize) -> Vec<usize> {
    (0..axes).filter(|&a| values_run(cells, a).len() >= 2).collect()
}

/// `λ=0.25` for each axis that takes one value only among `cells` (F.3's λ per task).
pub fn fixed(cells: &[&Cell], axes: &[Axis]) -> String {
    (0..axes.len())
        .filter_map(|a| match values_run(cells, a).as_slice() {
            [one] => Some(axes[a].label(*one)),
            _ => None,
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The cell of `cells` at setting `want` of the axes `which`.
pub fn find<'a>(cells: &[&'a Cell], which: &[usize], want: &[usize]) -> Option<&'a Cell> {
    cells
        .iter()
        .copied()
        .find(|c| which.iter().zip(want).all(|(&a, v)| c.setting.get(a) == Some(v)))
}

/// The best setting: the cell of highest mean (the first such in grid order).
pub fn best<'a>(cells: &[&'a Cell]) -> Option<&'a Cell> {
    cells.iter().copied().fold(None, |top, c| match top {
        Some(t) if t.mean() >= c.mean() => Some(t),
        _ => Some(c),
    })
}

/// How loose a setting's constraint is: `(H, −λ)`, compared in that order (λ counts 0 where
/// the sweep does not vary it); `None` where the sweep does not vary H.
pub fn looseness(axes: &[Axis], setting: &[usize]) -> Option<(f64, f64)> {
    let at = |key: &str| axes.iter().position(|a| a.key == key);
    let value = |a: usize| axes.get(a)?.number(*setting.get(a)?);
    let h = value(at("set.horizon")?)?;
    let lambda = at("set.lambda").and_then(value).unwrap_or(0.0);
    Some((h, -lambda))
}

/// The loosest settings (Figs 9–10: largest H, then smallest λ) among `cells`: one per setting
/// of the other axes; none where the sweep does not vary H.
pub fn loosest<'a>(axes: &[Axis], cells: &[&'a Cell]) -> Vec<&'a Cell> {
    let keyed: Vec<(&Cell, (f64, f64))> =
        cells.iter().filter_map(|c| Some((*c, looseness(axes, &c.setting)?))).collect();
    let top = keyed
        .iter()
        .map(|k| k.1)
        .reduce(|a, b| if b.0.total_cmp(&a.0).then(b.1.total_cmp(&a.1)).is_gt() { b } else { a });
    keyed.into_iter().filter(|k| Some(k.1) == top).map(|k| k.0).collect()
}

/// Whether `c` is one of `set` (same task and setting).
pub fn is_in(c: &Cell, set: &[&Cell]) -> bool {
    set.iter().any(|x| x.task == c.task && x.setting == c.setting)
}

/// Table 3: a row per task and setting (the grid's order), mean ± s.e. over the seeds and their
/// count, the best cell of each task in bold.
pub fn table3(cells: &[Cell], axes: &[Axis]) -> String {
    let mut md = String::from("## Scores per task and setting (Table 3)\n\n| task |");
    for a in axes {
        let _ = write!(md, " {} |", a.name());
    }
    md.push_str(" score | n |\n|---|");
    md.push_str(&"---:|".repeat(axes.len() + 2));
    md.push('\n');
    for task in tasks(cells) {
        let here = of_task(cells, &task);
        let top = best(&here);
        for c in &here {
            let _ = write!(md, "| {task} |");
            for (a, &i) in axes.iter().zip(&c.setting) {
                let _ = write!(md, " {} |", a.written(i));
            }
            let score = c.mean_se();
            let is_best = top.is_some_and(|t| t.setting == c.setting);
            let score = if is_best { format!("**{score}**") } else { score };
            let _ = writeln!(md, " {score} | {} |", c.scores.len());
        }
    }
    md
}

/// Figs 9–10 as a table: per task and value of the first axis, the best setting of the others
/// and, wherever H is varied, the loosest (largest H, then smallest λ) — with λ an axis too
/// (Table 3, Fig. 9) or fixed per task (F.3's Fig. 10: best against H = 40 per m).
pub fn best_vs_loosest(cells: &[Cell], axes: &[Axis]) -> String {
    let Some(first) = axes.first() else { return String::new() };
    if axes.len() < 2 {
        return String::new();
    }
    let loose = axes.iter().any(|a| a.key == "set.horizon");
    let mut md = format!(
        "\n## Best setting per {} (Figs 9–10)\n\n| task | {} | best | its score | H* | λ* |{}\n\
         |---|---:|---|---:|---:|---:|{}\n",
        first.name(),
        first.name(),
        if loose { " loosest (max H, then min λ) | its score |" } else { "" },
        if loose { "---|---:|" } else { "" },
    );
    let all: Vec<usize> = (0..axes.len()).collect();
    for task in tasks(cells) {
        let here = of_task(cells, &task);
        for v in values_run(&here, 0) {
            let at_v: Vec<&Cell> =
                here.iter().copied().filter(|c| c.setting.first() == Some(&v)).collect();
            let Some(b) = best(&at_v) else { continue };
            let _ = write!(
                md,
                "| {task} | {} | {} | {} | {} | {} |",
                first.written(v),
                b.label(axes, &all),
                b.mean_se(),
                b.value_of(axes, "set.horizon"),
                b.value_of(axes, "set.lambda")
            );
            if loose {
                match loosest(axes, &at_v).first() {
                    Some(l) => {
                        let _ = write!(md, " {} | {} |", l.label(axes, &all), l.mean_se());
                    }
                    None => md.push_str(" – | – |"),
                }
            }
            md.push('\n');
        }
    }
    md
}

#[cfg(test)]
mod tests;
