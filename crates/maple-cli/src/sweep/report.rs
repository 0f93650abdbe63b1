//! `maple sweep report S.toml [--out DIR]`: the sweep's runs summarised as the appendix does.
//!
//! A run's score is its last evaluated epoch's D4RL-normalised score (the paper's "last
//! iteration"). The varied keys of the sweep split three ways: `seed` (replicates), `env` /
//! `dataset` (the task: one per dataset), and the rest (the setting axes: H, m, λ …). A *cell*
//! is a task and a setting; its runs are its seeds, summarised as mean ± standard error (the
//! sample standard deviation over √n; none for a single seed). A setting axis is categorical:
//! its values in the sweep file's order, each labelled as the file writes it (`λ=1.0`), and no
//! figure puts a tick at a value that was not run. Then:
//! - **Table 3** (`report.md`): a row per (task, setting), mean ± s.e. and n, the best cell of
//!   each task in bold;
//! - **best against loosest** (Figs 9–10, `report.md`): per task and value of the first axis,
//!   the best setting of the others and, where the sweep varies H, the loosest one (largest H,
//!   then smallest λ), with H* and λ* of the best;
//! - `effects.png/svg` (Fig. 8): per task and setting axis it varies, a group of bars per value
//!   of that axis and a bar per setting of the other axes (mean over seeds, a ± s.e. whisker, a
//!   point per seed), the task's best setting marked ▲ and its loosest ✕;
//! - `grid.png/svg` (Table 3's grid: the interactions of Figs 14–16): per task varying two axes
//!   or more, a heatmap with a column per value of the last varied axis and a row per setting
//!   of the others, each cell its mean ± s.e., the best outlined, the loosest named;
//! - `best-loosest.png/svg` (Figs 9–10): per task, the best and the loosest setting at each
//!   value of the first axis;
//! - `curves.png/svg`: the learning curves of every setting (`maple report`'s, which groups
//!   runs by settings, on a continuous epoch axis), for Fig. 18's MAPLE-200 / MAPLE / MOPO
//!   comparison.
//!
//! Runs not finished count with the epochs they have (n says how many runs a cell has); runs
//! without any evaluation are listed and left out.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use maple_train::run::read_metrics;
use toml::Value;

use super::file::{self, SweepFile};
use super::plan::{self, PlannedRun};
use crate::cmd_report;
use crate::plot::{
    Bar, BarLegend, BarMark, BarMember, BarPlot, Figure, HeatCell, Heatmap, MarkShape, Panel, TAB10,
};

/// Arguments of `maple sweep report`.
#[derive(clap::Args, Clone, Debug)]
pub struct ReportArgs {
    /// The sweep file.
    pub file: PathBuf,
    /// Where the report goes (default `<dir>/report`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// A setting axis of the sweep (a varied key other than seed, env and dataset): its values in
/// grid order, each as the sweep file writes it.
#[derive(Clone, Debug, PartialEq)]
struct Axis {
    key: String,
    values: Vec<Value>,
    written: Vec<String>,
}

impl Axis {
    /// `H`, `m`, `λ`, or the key.
    fn name(&self) -> String {
        short(&self.key)
    }

    /// The grid position of `v` on this axis (numbers compare by value: `1` is `1.0`).
    fn position(&self, v: &Value) -> Option<usize> {
        self.values.iter().position(|x| file::same(x, v))
    }

    /// Value `i` as written.
    fn written(&self, i: usize) -> String {
        self.written.get(i).cloned().unwrap_or_else(|| "?".into())
    }

    /// `H=10`.
    fn label(&self, i: usize) -> String {
        format!("{}={}", self.name(), self.written(i))
    }

    /// Value `i` as a number, if it is one.
    fn number(&self, i: usize) -> Option<f64> {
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
struct Cell {
    task: String,
    setting: Vec<usize>,
    scores: Vec<f64>,
}

impl Cell {
    fn mean(&self) -> f64 {
        self.scores.iter().sum::<f64>() / self.scores.len().max(1) as f64
    }

    /// The standard error of the mean over the seeds: sample standard deviation / √n; `None`
    /// for a single seed.
    fn standard_error(&self) -> Option<f64> {
        maple_core::stats::standard_error(&self.scores)
    }

    /// `12.3 ± 0.4`; `12.3 ± –` for a single seed.
    fn mean_se(&self) -> String {
        match self.standard_error() {
            Some(se) => format!("{:.1} ± {se:.1}", self.mean()),
            None => format!("{:.1} ± –", self.mean()),
        }
    }

    /// Its bar: the mean, a ± s.e. whisker, a point per seed.
    fn bar(&self) -> Bar {
        Bar { height: self.mean(), whisker: self.standard_error(), points: self.scores.clone() }
    }

    /// `m=7 H=5 λ=1.0` over the axes `which` (all of them: `(all)` when there are none).
    fn label(&self, axes: &[Axis], which: &[usize]) -> String {
        let parts: Vec<String> =
            which.iter().filter_map(|&a| Some(axes.get(a)?.label(*self.setting.get(a)?))).collect();
        if parts.is_empty() { "(all)".into() } else { parts.join(" ") }
    }

    /// The written value of the axis `key` in this cell, `–` where the sweep does not vary it.
    fn value_of(&self, axes: &[Axis], key: &str) -> String {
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

fn task_of(r: &PlannedRun) -> String {
    let data = r.point.values.get("dataset").and_then(Value::as_str).unwrap_or("");
    cmd_report::dataset_label(data)
}

/// The setting axes of the sweep (varied, not seed / env / dataset), in the file's order, each
/// value labelled as the file writes it.
fn setting_axes(file: &SweepFile) -> Vec<Axis> {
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
            .and_then(|m| cmd_report::scores(&m).ok())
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
fn tasks(cells: &[Cell]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for c in cells {
        if out.last() != Some(&c.task) {
            out.push(c.task.clone());
        }
    }
    out
}

fn of_task<'a>(cells: &'a [Cell], task: &str) -> Vec<&'a Cell> {
    cells.iter().filter(|c| c.task == task).collect()
}

/// The positions axis `a` takes among `cells`, in grid order.
fn values_run(cells: &[&Cell], a: usize) -> Vec<usize> {
    let set: BTreeSet<usize> = cells.iter().filter_map(|c| c.setting.get(a).copied()).collect();
    set.into_iter().collect()
}

/// The settings of the axes `which` that `cells` take, in grid order.
fn settings_run(cells: &[&Cell], which: &[usize]) -> Vec<Vec<usize>> {
    let set: BTreeSet<Vec<usize>> = cells
        .iter()
        .map(|c| which.iter().filter_map(|&a| c.setting.get(a).copied()).collect())
        .collect();
    set.into_iter().collect()
}

/// The axes that take two values or more among `cells`.
fn varied(cells: &[&Cell], axes: usize) -> Vec<usize> {
    (0..axes).filter(|&a| values_run(cells, a).len() >= 2).collect()
}

/// `λ=0.25` for each axis that takes one value only among `cells` (F.3's λ per task).
fn fixed(cells: &[&Cell], axes: &[Axis]) -> String {
    (0..axes.len())
        .filter_map(|a| match values_run(cells, a).as_slice() {
            [one] => Some(axes[a].label(*one)),
            _ => None,
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The cell of `cells` at setting `want` of the axes `which`.
fn find<'a>(cells: &[&'a Cell], which: &[usize], want: &[usize]) -> Option<&'a Cell> {
    cells
        .iter()
        .copied()
        .find(|c| which.iter().zip(want).all(|(&a, v)| c.setting.get(a) == Some(v)))
}

/// The best setting: the cell of highest mean (the first such in grid order).
fn best<'a>(cells: &[&'a Cell]) -> Option<&'a Cell> {
    cells.iter().copied().fold(None, |top, c| match top {
        Some(t) if t.mean() >= c.mean() => Some(t),
        _ => Some(c),
    })
}

/// How loose a setting's constraint is: `(H, −λ)`, compared in that order (λ counts 0 where
/// the sweep does not vary it); `None` where the sweep does not vary H.
fn looseness(axes: &[Axis], setting: &[usize]) -> Option<(f64, f64)> {
    let at = |key: &str| axes.iter().position(|a| a.key == key);
    let value = |a: usize| axes.get(a)?.number(*setting.get(a)?);
    let h = value(at("set.horizon")?)?;
    let lambda = at("set.lambda").and_then(value).unwrap_or(0.0);
    Some((h, -lambda))
}

/// The loosest settings (Figs 9–10: largest H, then smallest λ) among `cells`: one per setting
/// of the other axes; none where the sweep does not vary H.
fn loosest<'a>(axes: &[Axis], cells: &[&'a Cell]) -> Vec<&'a Cell> {
    let keyed: Vec<(&Cell, (f64, f64))> =
        cells.iter().filter_map(|c| Some((*c, looseness(axes, &c.setting)?))).collect();
    let top = keyed
        .iter()
        .map(|k| k.1)
        .reduce(|a, b| if b.0.total_cmp(&a.0).then(b.1.total_cmp(&a.1)).is_gt() { b } else { a });
    keyed.into_iter().filter(|k| Some(k.1) == top).map(|k| k.0).collect()
}

fn is_in(c: &Cell, set: &[&Cell]) -> bool {
    set.iter().any(|x| x.task == c.task && x.setting == c.setting)
}

/// Writes the report (see the module docs) into `--out` (default `<dir>/report`) and returns
/// its markdown.
pub fn report(a: &ReportArgs) -> Result<String> {
    let sweep = SweepFile::read(&a.file)?;
    let out = a.out.clone().unwrap_or_else(|| sweep.dir.join("report"));
    write_report(&sweep, &out)
}

/// The report of `sweep`'s runs, written into `out`.
fn write_report(sweep: &SweepFile, out: &Path) -> Result<String> {
    let p = plan::plan(sweep)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let axes = setting_axes(sweep);
    let (scored, left_out) = score_runs(&p.runs, &axes);
    let cells = cells(&scored);
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Sweep report: {}\n\n{} run(s) in {}, {} with an evaluated epoch. Score: the last \
         evaluated epoch's D4RL-normalised score; mean ± standard error over seeds (sample \
         standard deviation / √n; – for one seed), n = seeds.\n",
        sweep.path.display(),
        p.runs.len(),
        sweep.dir.display(),
        scored.len()
    );
    md.push_str(&table3(&cells, &axes));
    md.push_str(&best_vs_loosest(&cells, &axes));
    if !left_out.is_empty() {
        let _ = writeln!(md, "\nNot evaluated yet (left out): {}\n", left_out.join(", "));
    }
    let figures = [
        (
            "effects",
            Some(effects(&cells, &axes)),
            "(Fig. 8): per task, a panel per setting axis it varies; a group of bars per value \
             run (in the sweep file's order and spelling), a bar per setting of the other axes: \
             the mean over seeds, a ± s.e. whisker, a point per seed; ▲ the task's best setting, \
             ✕ its loosest (largest H, then smallest λ).",
        ),
        (
            "grid",
            grid(&cells, &axes),
            "(Table 3's grid: the interactions of Figs 14–16): per task, a column per value of \
             the last axis it varies, a row per setting of the others; each cell the mean ± s.e. \
             over seeds, coloured by the mean, the best outlined, the loosest named.",
        ),
        (
            "best-loosest",
            best_and_loosest(&cells, &axes),
            "(Figs 9–10): per task and value of the first axis, the best setting and the loosest \
             one (largest H, then smallest λ): mean ± s.e., a point per seed.",
        ),
    ];
    for (stem, fig, caption) in figures {
        let Some(fig) = fig.filter(|f| !f.panels.is_empty()) else { continue };
        fig.save(&out.join(stem))?;
        let _ = writeln!(md, "\n![{stem}]({stem}.png)\n\n`{stem}.png` {caption}");
    }
    // The learning curves of every setting (maple report's grouping by settings).
    let dirs: Vec<PathBuf> = p.runs.iter().map(|r| r.dir.clone()).filter(|d| d.is_dir()).collect();
    let c = cmd_report::collect(&dirs);
    if !c.groups.is_empty() {
        cmd_report::figure(&c, None).save(&out.join("curves"))?;
        md.push_str(
            "\n![curves](curves.png)\n\n`curves.png`: learning curves per setting (mean ± std \
             over seeds) against the epoch.\n",
        );
    }
    let path = out.join("report.md");
    maple_core::atomic_write(&path, md.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(md)
}

/// Table 3: a row per task and setting (the grid's order), mean ± s.e. over the seeds and their
/// count, the best cell of each task in bold.
fn table3(cells: &[Cell], axes: &[Axis]) -> String {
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
fn best_vs_loosest(cells: &[Cell], axes: &[Axis]) -> String {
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

/// Legend column width for these names (about 7 px a character at 13 px).
fn legend_width<'a>(names: impl Iterator<Item = &'a str>) -> u32 {
    let longest = names.map(|n| n.chars().count()).max().unwrap_or(0) as u32;
    (34 + 7 * longest).clamp(90, 240)
}

const BEST: &str = "best setting";
const LOOSEST: &str = "loosest (max H, then min λ)";

/// Fig. 8: per task (a row of panels) and setting axis it varies (a panel), the score grouped
/// by that axis' values ([`grouped_by`]).
fn effects(cells: &[Cell], axes: &[Axis]) -> Figure {
    let mut panels = Vec::new();
    let mut cols = 1;
    for task in tasks(cells) {
        let here = of_task(cells, &task);
        let varied = varied(&here, axes.len());
        cols = cols.max(varied.len());
        for &a in &varied {
            panels.push(Panel::Bars(grouped_by(axes, &here, a, &varied)));
        }
    }
    Figure {
        title: "score by setting (bar: mean over seeds, whisker: ± s.e., point: a seed)".into(),
        panels,
        cols: cols.min(4),
        panel_size: (660, 420),
    }
}

/// One panel of Fig. 8: a group of bars per value of axis `a` that the task ran, a bar per
/// setting of its other varied axes; the best setting and the loosest marked.
fn grouped_by(axes: &[Axis], here: &[&Cell], a: usize, varied: &[usize]) -> BarPlot {
    let groups = values_run(here, a);
    let others: Vec<usize> = varied.iter().copied().filter(|&o| o != a).collect();
    let top = best(here);
    let loose = loosest(axes, here);
    let mut best_at = Vec::new();
    let mut loose_at = Vec::new();
    let mut members = Vec::new();
    for (j, m) in settings_run(here, &others).iter().enumerate() {
        let mut bars = Vec::new();
        for (i, &g) in groups.iter().enumerate() {
            let which: Vec<usize> = std::iter::once(a).chain(others.iter().copied()).collect();
            let want: Vec<usize> = std::iter::once(g).chain(m.iter().copied()).collect();
            let cell = find(here, &which, &want);
            if let Some(c) = cell {
                if top.is_some_and(|t| t.setting == c.setting) {
                    best_at.push((j, i));
                }
                if is_in(c, &loose) {
                    loose_at.push((j, i));
                }
            }
            bars.push(cell.map(Cell::bar));
        }
        let name = match others.as_slice() {
            [] => "mean over seeds".to_string(),
            _ => {
                others.iter().zip(m).map(|(&o, &v)| axes[o].label(v)).collect::<Vec<_>>().join(" ")
            }
        };
        members.push(BarMember { name, color: TAB10[j % TAB10.len()], bars });
    }
    let mut marks = vec![BarMark { name: BEST.into(), shape: MarkShape::Triangle, at: best_at }];
    if !loose_at.is_empty() {
        marks.push(BarMark { name: LOOSEST.into(), shape: MarkShape::Cross, at: loose_at });
    }
    let names =
        members.iter().map(|m| m.name.as_str()).chain(marks.iter().map(|m| m.name.as_str()));
    let legend = BarLegend::Right(legend_width(names));
    let task = here.first().map_or("", |c| c.task.as_str());
    let fixed = fixed(here, axes);
    BarPlot {
        title: format!("{task} · by {}{}", axes[a].name(), paren(&fixed)),
        x_label: axes[a].name(),
        y_label: "normalised score".into(),
        categories: groups.iter().map(|&g| axes[a].written(g)).collect(),
        members,
        marks,
        legend,
    }
}

/// ` (text)`, or nothing for empty text.
fn paren(text: &str) -> String {
    if text.is_empty() { String::new() } else { format!(" ({text})") }
}

/// Table 3's grid as heatmaps, one per task varying two axes or more: a column per value of
/// the last varied axis, a row per setting of the others (the grid's order), each cell the
/// mean ± s.e. over seeds, the best outlined and the loosest named.
fn grid(cells: &[Cell], axes: &[Axis]) -> Option<Figure> {
    let mut panels = Vec::new();
    let (mut width, mut height) = (0u32, 0u32);
    for task in tasks(cells) {
        let here = of_task(cells, &task);
        let varied = varied(&here, axes.len());
        let Some((&col, row_axes)) = varied.split_last().filter(|(_, rows)| !rows.is_empty())
        else {
            continue;
        };
        let top = best(&here);
        let loose = loosest(axes, &here);
        let cols = values_run(&here, col);
        let rows = settings_run(&here, row_axes);
        let row_label = |r: &[usize]| {
            row_axes.iter().zip(r).map(|(&a, &v)| axes[a].label(v)).collect::<Vec<_>>().join(" ")
        };
        let cell_of = |r: &[usize], v: usize| {
            let which: Vec<usize> = row_axes.iter().copied().chain([col]).collect();
            let want: Vec<usize> = r.iter().copied().chain([v]).collect();
            let c = find(&here, &which, &want)?;
            let is_best = top.is_some_and(|t| t.setting == c.setting);
            let mut lines = vec![c.mean_se()];
            match (is_best, is_in(c, &loose)) {
                (true, true) => lines.push("best · loosest".into()),
                (true, false) => lines.push("best".into()),
                (false, true) => lines.push("loosest".into()),
                (false, false) => {}
            }
            Some(HeatCell { value: c.mean(), lines, outline: is_best })
        };
        let labels: Vec<String> = rows.iter().map(|r| row_label(r)).collect();
        let longest = labels.iter().map(|l| l.chars().count()).max().unwrap_or(1) as u32;
        width = width.max(480).max(90 + 8 * longest + 120 * cols.len() as u32);
        height = height.max(130 + 44 * rows.len() as u32);
        let fixed = fixed(&here, axes);
        panels.push(Panel::Heatmap(Heatmap {
            title: format!("{task}{} · mean ± s.e.", paren(&fixed)),
            x_label: axes[col].name(),
            y_label: String::new(),
            cols: cols.iter().map(|&v| axes[col].written(v)).collect(),
            rows: labels,
            cells: rows.iter().map(|r| cols.iter().map(|&v| cell_of(r, v)).collect()).collect(),
        }));
    }
    let n = panels.len();
    (n > 0).then(|| Figure {
        title: "Table 3's grid: mean ± s.e. over seeds (colour: the mean, per task)".into(),
        panels,
        cols: n.min(3),
        panel_size: (width, height),
    })
}

/// Figs 9–10 (first row): per task, the best and the loosest setting at each value of the first
/// axis; only where the sweep varies H and another axis.
fn best_and_loosest(cells: &[Cell], axes: &[Axis]) -> Option<Figure> {
    let first = axes.first()?;
    if axes.len() < 2 || !axes.iter().any(|a| a.key == "set.horizon") {
        return None;
    }
    let mut panels = Vec::new();
    for task in tasks(cells) {
        let here = of_task(cells, &task);
        let groups = values_run(&here, 0);
        let at = |g: usize| -> Vec<&Cell> {
            here.iter().copied().filter(|c| c.setting.first() == Some(&g)).collect()
        };
        let best_bars = groups.iter().map(|&g| best(&at(g)).map(Cell::bar)).collect();
        let loose_bars =
            groups.iter().map(|&g| loosest(axes, &at(g)).first().map(|c| c.bar())).collect();
        let members = vec![
            BarMember { name: BEST.into(), color: TAB10[0], bars: best_bars },
            BarMember { name: LOOSEST.into(), color: TAB10[1], bars: loose_bars },
        ];
        let fixed = fixed(&here, axes);
        panels.push(Panel::Bars(BarPlot {
            title: format!("{task}{} · per {}", paren(&fixed), first.name()),
            x_label: first.name(),
            y_label: "normalised score".into(),
            categories: groups.iter().map(|&g| first.written(g)).collect(),
            legend: BarLegend::Right(legend_width([BEST, LOOSEST].into_iter())),
            members,
            marks: Vec::new(),
        }));
    }
    let n = panels.len();
    (n > 0).then(|| Figure {
        title: format!(
            "best and loosest setting per {} (mean ± s.e., a point per seed)",
            first.name()
        ),
        panels,
        cols: n.min(3),
        panel_size: (560, 400),
    })
}

/// Runs `maple sweep report`.
pub fn run(a: &ReportArgs) -> Result<()> {
    let md = report(a)?;
    print!("{md}");
    Ok(())
}

#[cfg(test)]
mod tests;
