//! `maple report runs/A runs/B … [--out DIR]`: learning curves and a table of final scores over
//! run directories written by `maple train` — the reading, grouping and tables are
//! [`maple_lab::report`]'s (its docs say what each number is); this command draws the figure
//! and writes the files.
//!
//! `--anchor FILE` draws a reference learning curve (a CSV with `epoch` and `mean` columns, e.g.
//! the official MAPLE repository's logged runs) in every panel, clipped to the epochs the
//! panel's runs reached; `--anchor-label` names it. `--section FILE` also writes the report into
//! `FILE` between the lines `<!-- BEGIN maple report NAME -->` and `<!-- END maple report NAME -->`
//! (NAME: the last component of `--out`; appended if the markers are missing), with the figure
//! linked relative to `FILE`, so a results document regenerates from one command.
//!
//! Writes `DIR/curves.png`, `DIR/curves.svg` (one panel per task and dataset, one curve per
//! algorithm, the behaviour data's score dashed) and `DIR/report.md` (also printed). Runs
//! without evaluation columns or values, and unreadable run directories, are listed with the
//! reason and left out.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use maple_lab::report::tables::ensembles_part;
use maple_lab::report::{
    Anchor, Collected, body, collect, curve, dataset_label, discover, reading,
};

use crate::plot::{CURVES, Figure, LegendPos, LinePlot, Panel, RefLine, Series};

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

/// The learning-curve figure: one panel per `(task, dataset)`, one curve per algorithm, and the
/// anchor curve (if any) up to the last epoch the panel's runs reached.
pub fn figure(c: &Collected, anchor: Option<&Anchor>) -> Figure {
    let mut panels = algorithm_curves(c);
    if let Some(a) = anchor {
        for series in panels.values_mut() {
            series.push(anchor_curve(a, series));
        }
    }
    let data_line = |data: &String| -> Vec<RefLine> {
        c.data_scores
            .get(data)
            .copied()
            .flatten()
            .map(|y| RefLine { name: "behaviour data".into(), y, color: crate::plot::GREY })
            .into_iter()
            .collect()
    };
    let n = panels.len();
    Figure {
        title: "normalised score vs epoch (mean ± std over seeds)".into(),
        cols: n.clamp(1, 2),
        // A lone panel gets room for a long legend beside its curves.
        panel_size: if n == 1 { (960, 480) } else { (640, 420) },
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

/// Per `(task, dataset)`, one curve per algorithm (mean ± std band over its seeds), coloured by
/// the algorithm's place among all the report's algorithms.
fn algorithm_curves(c: &Collected) -> BTreeMap<(String, String), Vec<Series>> {
    let algos: Vec<&String> = {
        let mut v: Vec<&String> = c.groups.keys().map(|k| &k.2).collect();
        v.sort();
        v.dedup();
        v
    };
    let mut panels: BTreeMap<(String, String), Vec<Series>> = BTreeMap::new();
    for ((task, data, algo), runs) in &c.groups {
        let pts = curve(runs);
        // Nine distinct colours, none the grey of the data line and the anchor curve (the first
        // six are the few-curve palette's): a colour repeats only past nine algorithms.
        let color = CURVES[algos.iter().position(|a| *a == algo).unwrap_or(0) % CURVES.len()];
        let mut s = Series::line(
            format!("{algo} ({} seed{})", runs.len(), if runs.len() == 1 { "" } else { "s" }),
            pts.iter().map(|p| (p.0, p.1)).collect(),
            color,
        );
        s.band = Some(pts.iter().map(|p| (p.1 - p.2, p.1 + p.2)).collect());
        s.markers = pts.len() < 30;
        panels.entry((task.clone(), data.clone())).or_default().push(s);
    }
    panels
}

/// The anchor's dashed curve for a panel of `series`, up to the last epoch they reach (at
/// least epoch 1).
fn anchor_curve(a: &Anchor, series: &[Series]) -> Series {
    let last = series.iter().flat_map(|s| s.points.iter().map(|p| p.0)).fold(0.0, f64::max);
    let points: Vec<(f64, f64)> =
        a.points.iter().copied().filter(|p| p.0 <= last.max(1.0)).collect();
    let mut s = Series::line(a.label.clone(), points, crate::plot::TAB10[7]);
    s.style = crate::plot::Style::Dashed;
    s
}

/// The name of the results section a report into `out` writes: `out`'s last component.
fn section_name(out: &Path) -> String {
    out.file_name().map_or("report".into(), |s| s.to_string_lossy().into_owned())
}

/// Runs `maple report`.
pub fn run(a: &ReportArgs) -> Result<()> {
    let mut dirs = Vec::new();
    for p in &a.runs {
        if let Err(e) = discover(p, &a.out, &mut dirs) {
            // A results section still says what there is (the ensembles, no run yet).
            if a.section.is_none() || !p.is_dir() {
                return Err(e.into());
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
