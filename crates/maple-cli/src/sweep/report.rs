//! `maple sweep report S.toml [--out DIR]`: the sweep's runs summarised as the appendix does
//! (the cells and tables are [`maple_lab::sweep::cells`]'s; this command draws the figures).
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

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use maple_lab::sweep::cells::{
    Axis, Cell, SweepCells, best, find, fixed, is_in, loosest, of_task, settings_run, tasks,
    values_run, varied,
};
use maple_lab::sweep::{SweepFile, plan};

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

/// Writes the report (see the module docs) into `--out` (default `<dir>/report`) and returns
/// its markdown.
pub fn report(a: &ReportArgs) -> Result<String> {
    let sweep = SweepFile::read(&a.file)?;
    let out = a.out.clone().unwrap_or_else(|| sweep.dir.join("report"));
    write_report(&sweep, &out)
}

/// The report of `sweep`'s runs, written into `out`.
fn write_report(sweep: &SweepFile, out: &Path) -> Result<String> {
    let p = plan(sweep)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let scored = SweepCells::of(&p);
    let (cells, axes) = (&scored.cells, &scored.axes);
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Sweep report: {}\n\n{} run(s) in {}, {} with an evaluated epoch. Score: the last \
         evaluated epoch's D4RL-normalised score; mean ± standard error over seeds (sample \
         standard deviation / √n; – for one seed), n = seeds.\n",
        sweep.path.display(),
        p.runs.len(),
        sweep.dir.display(),
        scored.scored()
    );
    md.push_str(&scored.tables());
    let figures = [
        (
            "effects",
            Some(effects(cells, axes)),
            "(Fig. 8): per task, a panel per setting axis it varies; a group of bars per value \
             run (in the sweep file's order and spelling), a bar per setting of the other axes: \
             the mean over seeds, a ± s.e. whisker, a point per seed; ▲ the task's best setting, \
             ✕ its loosest (largest H, then smallest λ).",
        ),
        (
            "grid",
            grid(cells, axes),
            "(Table 3's grid: the interactions of Figs 14–16): per task, a column per value of \
             the last axis it varies, a row per setting of the others; each cell the mean ± s.e. \
             over seeds, coloured by the mean, the best outlined, the loosest named.",
        ),
        (
            "best-loosest",
            best_and_loosest(cells, axes),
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
    let c = maple_lab::report::collect(&dirs);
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

/// A cell's bar: the mean, a ± s.e. whisker, a point per seed.
fn bar(c: &Cell) -> Bar {
    Bar { height: c.mean(), whisker: c.standard_error(), points: c.scores.clone() }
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
            bars.push(cell.map(bar));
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
        let best_bars = groups.iter().map(|&g| best(&at(g)).map(bar)).collect();
        let loose_bars =
            groups.iter().map(|&g| loosest(axes, &at(g)).first().map(|&c| bar(c))).collect();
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
