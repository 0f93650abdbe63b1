//! `maple sweep report S.toml [--out DIR]`: the sweep's runs summarised as the appendix does.
//!
//! A run's score is its last evaluated epoch's D4RL-normalised score (the paper's "last
//! iteration"). The varied keys of the sweep split three ways: `seed` (replicates), `env` /
//! `dataset` (the columns: one per dataset), and the rest (the settings: `H=5 m=7 λ=1`). Then:
//! - **Table 3 layout** (`table.md`): a row per setting, a column per dataset, mean ± std
//!   (population) over the seeds with their count;
//! - **effects** (`effects.png/svg`, Figs 8 and 17): per dataset, the score against each
//!   setting axis pooled over the other axes, and, with two or more setting axes, the score
//!   against the second axis with one line per value of the first (Fig. 17's m × H); mean ±
//!   standard error (the paper's error bars) over the runs pooled;
//! - **best against loosest** (Figs 9–10): per dataset and value of the first axis, the best
//!   setting of the others and, where the sweep varies `horizon` and `lambda`, the loosest one
//!   (largest H, smallest λ), with λ* and H* of the best;
//! - the learning curves of every setting (`maple report`'s, which groups runs by settings),
//!   for Fig. 18's MAPLE-200 / MAPLE / MOPO comparison.
//!
//! Runs not finished count with the epochs they have (the count per cell says how many); runs
//! without any evaluation are listed and left out.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use toml::Value;

use super::file::SweepFile;
use super::plan::{self, PlannedRun};
use crate::cmd_report;
use crate::plot::{Figure, LegendPos, LinePlot, PALETTE, Panel, Series};

/// Arguments of `maple sweep report`.
#[derive(clap::Args, Clone, Debug)]
pub struct ReportArgs {
    /// The sweep file.
    pub file: PathBuf,
    /// Where the report goes (default `<dir>/report`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// One scored run: its setting values (axis → value), its column and its score.
#[derive(Clone, Debug)]
struct Scored {
    setting: Vec<(String, Value)>,
    column: String,
    score: f64,
}

fn short(key: &str) -> String {
    match key.strip_prefix("set.").unwrap_or(key) {
        "horizon" => "H".into(),
        "lambda" => "λ".into(),
        "models" => "m".into(),
        k => k.to_string(),
    }
}

fn show(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Float(f) => format!("{f}"),
        other => other.to_string(),
    }
}

fn num(v: &Value) -> Option<f64> {
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64)).or_else(|| v.as_bool().map(f64::from))
}

fn label(setting: &[(String, Value)]) -> String {
    if setting.is_empty() {
        return "(all)".into();
    }
    setting.iter().map(|(k, v)| format!("{}={}", short(k), show(v))).collect::<Vec<_>>().join(" ")
}

/// Mean, population std and standard error.
fn stats(v: &[f64]) -> (f64, f64, f64) {
    let (m, s) = cmd_report::mean_std(v);
    (m, s, s / (v.len() as f64).sqrt())
}

fn column_of(r: &PlannedRun) -> String {
    let data = r.point.values.get("dataset").and_then(Value::as_str).unwrap_or("");
    cmd_report::dataset_label(data)
}

/// The setting axes of the sweep (varied, not seed / env / dataset), in the file's order.
fn setting_axes(file: &SweepFile) -> Vec<String> {
    let mut keys: Vec<String> = file.axes.iter().map(|(k, _)| k.clone()).collect();
    keys.extend(file.zips.iter().flatten().map(|(k, _)| k.clone()));
    keys.retain(|k| !["seed", "env", "dataset"].contains(&k.as_str()));
    keys
}

/// Writes the report (see the module docs) and returns its markdown.
pub fn report(a: &ReportArgs) -> Result<String> {
    let sweep = SweepFile::read(&a.file)?;
    let p = plan::plan(&sweep)?;
    let out = a.out.clone().unwrap_or_else(|| sweep.dir.join("report"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let axes = setting_axes(&sweep);
    let mut scored = Vec::new();
    let mut left_out = Vec::new();
    for r in &p.runs {
        let scores =
            cmd_report::read_scores(&r.dir.join("metrics.csv")).map(|x| x.1).unwrap_or_default();
        match scores.last() {
            Some(&(_, s)) => scored.push(Scored {
                setting: axes
                    .iter()
                    .filter_map(|k| r.point.values.get(k).map(|v| (k.clone(), v.clone())))
                    .collect(),
                column: column_of(r),
                score: s,
            }),
            None => left_out.push(format!("{} ({})", r.id, r.state.describe(r.epochs))),
        }
    }
    let mut columns: Vec<String> = p.runs.iter().map(column_of).collect();
    columns.dedup();
    columns.sort();
    columns.dedup();
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Sweep report: {}\n\n{} run(s) in {}, {} with an evaluated epoch. Score: the last \
         evaluated epoch's D4RL-normalised score; mean ± std (population) over seeds, n = runs.\n",
        sweep.path.display(),
        p.runs.len(),
        sweep.dir.display(),
        scored.len()
    );
    md.push_str(&table3(&scored, &columns));
    md.push_str(&best_vs_loosest(&scored, &columns, &axes));
    if !left_out.is_empty() {
        let _ = writeln!(md, "\nNot evaluated yet (left out): {}\n", left_out.join(", "));
    }
    let fig = effects(&scored, &columns, &axes);
    if !fig.panels.is_empty() {
        fig.save(&out.join("effects"))?;
        md.push_str("\n![effects](effects.png)\n\n`effects.png`: score against each setting axis, pooled over the others, mean ± s.e.\n");
    }
    // The learning curves of every setting (maple report's grouping by settings).
    let dirs: Vec<PathBuf> = p.runs.iter().map(|r| r.dir.clone()).filter(|d| d.is_dir()).collect();
    let c = cmd_report::collect(&dirs);
    if !c.groups.is_empty() {
        cmd_report::figure(&c, None).save(&out.join("curves"))?;
        md.push_str("\n![curves](curves.png)\n\n`curves.png`: learning curves per setting (mean ± std over seeds).\n");
    }
    let path = out.join("report.md");
    maple_core::atomic_write(&path, md.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(md)
}

/// Rows: settings in first-seen order; columns: datasets.
fn table3(scored: &[Scored], columns: &[String]) -> String {
    let mut rows: Vec<String> = Vec::new();
    let mut cells: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
    for s in scored {
        let l = label(&s.setting);
        if !rows.contains(&l) {
            rows.push(l.clone());
        }
        cells.entry((l, s.column.clone())).or_default().push(s.score);
    }
    let mut md = String::from("## Scores by setting (Table 3 layout)\n\n| setting |");
    for c in columns {
        let _ = write!(md, " {c} |");
    }
    md.push_str("\n|---|");
    md.push_str(&"---:|".repeat(columns.len()));
    md.push('\n');
    for r in &rows {
        let _ = write!(md, "| {r} |");
        for c in columns {
            match cells.get(&(r.clone(), c.clone())) {
                Some(v) => {
                    let (m, s, _) = stats(v);
                    let _ = write!(md, " {m:.1} ± {s:.1} (n={}) |", v.len());
                }
                None => md.push_str(" – |"),
            }
        }
        md.push('\n');
    }
    md
}

/// A setting's values and the scores of its runs.
type SettingScores = (Vec<(String, Value)>, Vec<f64>);

/// Per dataset and value of the first axis: the best setting of the others, and the loosest
/// (largest H, then smallest λ) wherever H is varied — with λ an axis too (Table 3, Fig. 9) or
/// fixed per task (F.3's Fig. 10: best against H = 40 per m).
fn best_vs_loosest(scored: &[Scored], columns: &[String], axes: &[String]) -> String {
    let Some(first) = axes.first() else { return String::new() };
    if axes.len() < 2 {
        return String::new();
    }
    let has = |k: &str| axes.iter().any(|a| a == k);
    let loose = has("set.horizon");
    let mut md = format!(
        "\n## Best setting per {} (Figs 9–10)\n\n| dataset | {} | best | its score | H* | λ* |{}\n|---|---:|---|---:|---:|---:|{}\n",
        short(first),
        short(first),
        if loose { " loosest (max H, then min λ) | its score |" } else { "" },
        if loose { "---|---:|" } else { "" },
    );
    for c in columns {
        // value of the first axis → setting label → scores
        let mut by: BTreeMap<String, BTreeMap<String, SettingScores>> = BTreeMap::new();
        let mut order: Vec<String> = Vec::new();
        for s in scored.iter().filter(|s| &s.column == c) {
            let Some((_, v)) = s.setting.iter().find(|(k, _)| k == first) else { continue };
            let key = show(v);
            if !order.contains(&key) {
                order.push(key.clone());
            }
            let e = by.entry(key).or_default().entry(label(&s.setting)).or_default();
            e.0 = s.setting.clone();
            e.1.push(s.score);
        }
        for v in &order {
            let settings = &by[v];
            let mean = |x: &Vec<f64>| stats(x).0;
            let Some((best_l, (best_s, best_v))) =
                settings.iter().max_by(|a, b| mean(&a.1.1).total_cmp(&mean(&b.1.1)))
            else {
                continue;
            };
            let get = |s: &[(String, Value)], k: &str| {
                s.iter().find(|(a, _)| a == k).map_or("–".to_string(), |(_, v)| show(v))
            };
            let _ = write!(
                md,
                "| {c} | {v} | {best_l} | {:.1} | {} | {} |",
                mean(best_v),
                get(best_s, "set.horizon"),
                get(best_s, "set.lambda")
            );
            if loose {
                let key = |s: &[(String, Value)]| {
                    let h = s.iter().find(|(a, _)| a == "set.horizon").and_then(|x| num(&x.1));
                    let l = s.iter().find(|(a, _)| a == "set.lambda").and_then(|x| num(&x.1));
                    (h.unwrap_or(0.0), -l.unwrap_or(0.0))
                };
                let loosest = settings.iter().max_by(|a, b| {
                    let (ka, kb) = (key(&a.1.0), key(&b.1.0));
                    ka.0.total_cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
                });
                if let Some((l, (_, sc))) = loosest {
                    let _ = write!(md, " {l} | {:.1} |", mean(sc));
                }
            }
            md.push('\n');
        }
    }
    md
}

/// Score against each numeric setting axis, per dataset; with two axes or more, the second
/// axis with a line per value of the first.
fn effects(scored: &[Scored], columns: &[String], axes: &[String]) -> Figure {
    let mut panels = Vec::new();
    let numeric: Vec<&String> = axes
        .iter()
        .filter(|k| {
            let vals: Vec<Option<f64>> = scored
                .iter()
                .filter_map(|s| s.setting.iter().find(|(a, _)| a == *k).map(|x| num(&x.1)))
                .collect();
            !vals.is_empty() && vals.iter().all(Option::is_some)
        })
        .collect();
    let series_of = |rows: Vec<(f64, f64)>, name: String, color| {
        let mut by: BTreeMap<i64, (f64, Vec<f64>)> = BTreeMap::new();
        for (x, y) in rows {
            by.entry((x * 1e6) as i64).or_insert((x, Vec::new())).1.push(y);
        }
        let pts: Vec<(f64, f64, f64)> =
            by.values().map(|(x, v)| (*x, stats(v).0, stats(v).2)).collect();
        let mut s = Series::line(name, pts.iter().map(|p| (p.0, p.1)).collect(), color);
        s.band = Some(pts.iter().map(|p| (p.1 - p.2, p.1 + p.2)).collect());
        s.markers = true;
        s
    };
    let value =
        |s: &Scored, k: &str| s.setting.iter().find(|(a, _)| a == k).and_then(|x| num(&x.1));
    for c in columns {
        let here: Vec<&Scored> = scored.iter().filter(|s| &s.column == c).collect();
        for (i, k) in numeric.iter().enumerate() {
            let rows: Vec<(f64, f64)> =
                here.iter().filter_map(|s| Some((value(s, k)?, s.score))).collect();
            panels.push(Panel::Line(LinePlot {
                title: format!("{c} · by {}", short(k)),
                x_label: short(k),
                y_label: "normalised score".into(),
                series: vec![series_of(rows, "mean ± s.e.".into(), PALETTE[i % PALETTE.len()])],
                ref_lines: Vec::new(),
                y_range: None,
                legend: LegendPos::UpperLeft,
                integer_x: false,
            }));
        }
        if numeric.len() >= 2 {
            let (a, b) = (numeric[0], numeric[1]);
            let mut vals: Vec<f64> = here.iter().filter_map(|s| value(s, a)).collect();
            vals.sort_by(f64::total_cmp);
            vals.dedup();
            let series = vals
                .iter()
                .enumerate()
                .map(|(j, va)| {
                    let rows = here
                        .iter()
                        .filter(|s| value(s, a) == Some(*va))
                        .filter_map(|s| Some((value(s, b)?, s.score)))
                        .collect();
                    series_of(rows, format!("{}={va}", short(a)), PALETTE[j % PALETTE.len()])
                })
                .collect();
            panels.push(Panel::Line(LinePlot {
                title: format!("{c} · {} × {}", short(a), short(b)),
                x_label: short(b),
                y_label: "normalised score".into(),
                series,
                ref_lines: Vec::new(),
                y_range: None,
                legend: LegendPos::UpperLeft,
                integer_x: false,
            }));
        }
    }
    let cols = (numeric.len() + usize::from(numeric.len() >= 2)).clamp(1, 4);
    Figure {
        title: "score by setting (mean ± standard error over the pooled runs)".into(),
        panels,
        cols,
        panel_size: (480, 360),
    }
}

/// Runs `maple sweep report`.
pub fn run(a: &ReportArgs) -> Result<()> {
    let md = report(a)?;
    print!("{md}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(m: i64, h: i64, l: f64, column: &str, score: f64) -> Scored {
        Scored {
            setting: vec![
                ("models".into(), Value::Integer(m)),
                ("set.horizon".into(), Value::Integer(h)),
                ("set.lambda".into(), Value::Float(l)),
            ],
            column: column.into(),
            score,
        }
    }

    #[test]
    fn table3_averages_seeds_per_setting_and_dataset_only() {
        let s = vec![
            run(7, 5, 1.0, "walker", 10.0),
            run(7, 5, 1.0, "walker", 20.0),
            run(7, 5, 1.0, "hopper", 3.0),
            run(7, 40, 0.05, "walker", 50.0),
        ];
        let t = table3(&s, &["hopper".into(), "walker".into()]);
        assert!(t.contains("| m=7 H=5 λ=1 | 3.0 ± 0.0 (n=1) | 15.0 ± 5.0 (n=2) |"), "{t}");
        assert!(t.contains("| m=7 H=40 λ=0.05 | – | 50.0 ± 0.0 (n=1) |"), "{t}");
    }

    #[test]
    fn best_and_loosest_per_first_axis() {
        let s = vec![
            run(7, 5, 1.0, "w", 30.0),
            run(7, 40, 0.05, "w", 10.0),
            run(7, 10, 0.25, "w", 20.0),
            run(20, 40, 0.05, "w", 60.0),
            run(20, 5, 1.0, "w", 40.0),
        ];
        let axes: Vec<String> = ["models", "set.horizon", "set.lambda"].map(String::from).into();
        let t = best_vs_loosest(&s, &["w".into()], &axes);
        assert!(
            t.contains("| w | 7 | m=7 H=5 λ=1 | 30.0 | 5 | 1 | m=7 H=40 λ=0.05 | 10.0 |"),
            "{t}"
        );
        assert!(
            t.contains(
                "| w | 20 | m=20 H=40 λ=0.05 | 60.0 | 40 | 0.05 | m=20 H=40 λ=0.05 | 60.0 |"
            ),
            "{t}"
        );
        // One panel per numeric axis plus the first two axes' interaction.
        assert_eq!(effects(&s, &["w".into()], &axes).panels.len(), 4);
    }

    /// F.3's grid varies m and H at a fixed λ per task: the loosest column (H = 40) is there.
    #[test]
    fn the_loosest_column_is_shown_when_only_h_varies() {
        let s = vec![
            run(7, 10, 0.25, "w", 30.0),
            run(7, 40, 0.25, "w", 10.0),
            run(50, 10, 0.25, "w", 20.0),
            run(50, 40, 0.25, "w", 25.0),
        ];
        let axes: Vec<String> = ["models", "set.horizon"].map(String::from).into();
        let t = best_vs_loosest(&s, &["w".into()], &axes);
        assert!(t.contains("loosest (max H, then min λ)"), "{t}");
        assert!(t.contains("| w | 7 |") && t.contains("H=40") && t.contains("| 10.0 |"), "{t}");
        assert!(t.contains("| w | 50 |") && t.contains("| 25.0 |"), "{t}");
    }
}
