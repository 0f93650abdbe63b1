use super::*;
use crate::plot::svg_tick_labels;
use std::collections::BTreeMap;

use maple_lab::fixtures::{axis, cell, table3_axes};
use maple_lab::report::{Collected, RunCurve, SCORE_COLUMN};
use maple_lab::sweep::PlannedRun;
use maple_lab::sweep::cells::{setting_axes, task_of};

/// Fig. 8's panel by H: a group per H value run, a bar per (m, λ); the best bar and the
/// loosest (H = 40, λ = 0.05) of each m marked.
#[test]
fn fig8_groups_bars_by_one_axis_and_marks_the_best_and_the_loosest() {
    let axes = table3_axes();
    let mut cells = Vec::new();
    for m in 0..2 {
        for h in [0, 2] {
            for l in [0, 2] {
                let s = 10.0 * m as f64 + h as f64 + l as f64 * 0.1;
                cells.push(cell("w", &[m, h, l], &[s, s + 1.0]));
            }
        }
    }
    let here: Vec<&Cell> = cells.iter().collect();
    let p = grouped_by(&axes, &here, 1, &varied(&here, 3));
    assert_eq!(p.categories, ["5", "40"]);
    let names: Vec<&str> = p.members.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, ["m=7 λ=1.0", "m=7 λ=0.05", "m=20 λ=1.0", "m=20 λ=0.05"]);
    let bar = p.members[3].bars[1].as_ref().unwrap();
    let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
    assert!(close(bar.points[0], 12.2) && close(bar.points[1], 13.2), "{bar:?}");
    assert!(close(bar.height, 12.7) && close(bar.whisker.unwrap(), 0.5), "{bar:?}");
    assert_eq!(p.marks[0].name, BEST);
    assert_eq!(p.marks[0].at, [(3, 1)]);
    assert_eq!(p.marks[1].at, [(1, 1), (3, 1)]);
}

/// F.3 zips λ with the task: an axis with one value in a task gets no panel of its own and
/// is named in the titles instead.
#[test]
fn an_axis_fixed_per_task_is_named_not_plotted() {
    let axes = vec![
        axis("models", &["7", "50"]),
        axis("set.horizon", &["10", "40"]),
        axis("set.lambda", &["0.25", "1.0"]),
    ];
    let mut cells = Vec::new();
    for (task, l) in [("hopper", 1), ("walker", 0)] {
        for m in 0..2 {
            for h in 0..2 {
                cells.push(cell(task, &[m, h, l], &[m as f64 + h as f64]));
            }
        }
    }
    let titles = |f: Figure| -> Vec<String> {
        f.panels
            .iter()
            .map(|p| match p {
                Panel::Bars(b) => b.title.clone(),
                Panel::Heatmap(h) => h.title.clone(),
                _ => String::new(),
            })
            .collect()
    };
    assert_eq!(
        titles(effects(&cells, &axes)),
        [
            "hopper · by m (λ=1.0)",
            "hopper · by H (λ=1.0)",
            "walker · by m (λ=0.25)",
            "walker · by H (λ=0.25)"
        ]
    );
    assert_eq!(
        titles(grid(&cells, &axes).unwrap()),
        ["hopper (λ=1.0) · mean ± s.e.", "walker (λ=0.25) · mean ± s.e."]
    );
}

/// A sweep file's runs with synthetic results: `metrics.csv` with two evaluated epochs in
/// each planned run directory under `dir`, the last one scoring `score(axes, run)`.
fn synthetic_sweep(
    file: &str,
    dir: &Path,
    score: impl Fn(&[Axis], &PlannedRun) -> f64,
) -> SweepFile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sweeps").join(file);
    let mut sweep = SweepFile::read(&path).unwrap();
    sweep.dir = dir.to_path_buf();
    let axes = setting_axes(&sweep);
    for r in plan::plan(&sweep).unwrap().runs {
        let s = score(&axes, &r);
        std::fs::create_dir_all(&r.dir).unwrap();
        let csv = format!("epoch,{}\n1,{}\n2,{s}\n", SCORE_COLUMN, s - 1.0);
        std::fs::write(r.dir.join("metrics.csv"), csv).unwrap();
    }
    sweep
}

/// The position of `r`'s value on each axis and its seed.
fn grid_point(axes: &[Axis], r: &PlannedRun) -> (Vec<usize>, f64) {
    let setting = axes.iter().map(|a| a.position(&r.point.values[&a.key]).unwrap()).collect();
    (setting, r.point.values["seed"].as_integer().unwrap() as f64)
}

fn ticks(dir: &Path, stem: &str) -> (Vec<String>, Vec<String>) {
    let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).unwrap();
    assert!(dir.join(format!("{stem}.png")).exists());
    svg_tick_labels(&svg)
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// `sweeps/demo.toml` (H ∈ {5, 10} × m ∈ {3, 5} × λ ∈ {1.0, 0.25} × 2 seeds) with
/// synthetic results: Table 3's rows, and every figure's setting ticks are exactly the
/// file's values, in its order and spelling.
#[test]
fn the_demo_sweep_reports_in_the_papers_forms() {
    let dir = std::env::temp_dir().join(format!("maple-sweep-demo-{}", std::process::id()));
    let sweep = synthetic_sweep("demo.toml", &dir.join("runs"), |axes, r| {
        let (s, seed) = grid_point(axes, r);
        2.0 + s[0] as f64 + 0.5 * s[1] as f64 - 0.2 * s[2] as f64 + 0.2 * seed
    });
    let out = dir.join("report");
    let md = write_report(&sweep, &out).unwrap();
    let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| hopper-quickstart |")).collect();
    // 8 rows of Table 3, 2 of the best-per-m table.
    assert_eq!(rows.len(), 10, "{md}");
    assert_eq!(rows[0], "| hopper-quickstart | 3 | 5 | 1.0 | 2.1 ± 0.1 | 2 |");
    assert_eq!(rows[6], "| hopper-quickstart | 5 | 10 | 1.0 | **3.6 ± 0.1** | 2 |");
    assert_eq!(rows[7], "| hopper-quickstart | 5 | 10 | 0.25 | 3.4 ± 0.1 | 2 |");
    assert_eq!(md.matches("**").count(), 2, "{md}");
    // Fig. 8: panels by m, H, λ.
    let (x, _) = ticks(&out, "effects");
    assert_eq!(x, strings(&["3", "5", "5", "10", "1.0", "0.25"]));
    // The grid: λ across, (m, H) down (drawn bottom to top).
    let (x, y) = ticks(&out, "grid");
    assert_eq!(x, strings(&["1.0", "0.25"]));
    assert_eq!(y, strings(&["m=5 H=10", "m=5 H=5", "m=3 H=10", "m=3 H=5"]));
    let (x, _) = ticks(&out, "best-loosest");
    assert_eq!(x, strings(&["3", "5"]));
    assert!(md.contains("![effects](effects.png)") && md.contains("![grid](grid.png)"));
    std::fs::remove_dir_all(&dir).ok();
}

/// A Table 3-shaped fixture: `sweeps/table3.toml` (3 tasks × H ∈ {5, 10, 40} × m ∈ {7, 20,
/// 50} × λ ∈ {1.0, 0.25, 0.05} × 3 seeds = 243 runs) with synthetic results whose best cell
/// is m = 50, H = 10, λ = 0.25 on every task.
#[test]
fn a_table3_shaped_sweep_reports_in_the_papers_forms() {
    let dir = std::env::temp_dir().join(format!("maple-sweep-t3-{}", std::process::id()));
    let sweep = synthetic_sweep("table3.toml", &dir.join("runs"), |axes, r| {
        let (s, seed) = grid_point(axes, r);
        let base = if task_of(r).starts_with("walker") { 60.0 } else { 30.0 };
        let off = |i: usize| (i as f64 - 1.0) * (i as f64 - 1.0);
        base + 5.0 * s[0] as f64 - 4.0 * off(s[1]) - 3.0 * off(s[2]) + seed
    });
    let out = dir.join("report");
    let md = write_report(&sweep, &out).unwrap();
    let table: Vec<&str> = md
        .split("## Best setting")
        .next()
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| task"))
        .collect();
    assert_eq!(table.len(), 81, "{md}");
    assert_eq!(table[0], "| halfcheetah-medium-replay | 7 | 5 | 1.0 | 24.0 ± 0.6 | 3 |");
    let bold: Vec<&str> = table.iter().copied().filter(|l| l.contains("**")).collect();
    assert_eq!(
        bold,
        [
            "| halfcheetah-medium-replay | 50 | 10 | 0.25 | **41.0 ± 0.6** | 3 |",
            "| hopper-medium-expert | 50 | 10 | 0.25 | **41.0 ± 0.6** | 3 |",
            "| walker2d-medium | 50 | 10 | 0.25 | **71.0 ± 0.6** | 3 |",
        ]
    );
    let per_task = ["7", "20", "50", "5", "10", "40", "1.0", "0.25", "0.05"];
    let (x, _) = ticks(&out, "effects");
    assert_eq!(x, strings(&[per_task, per_task, per_task].concat()));
    let (x, y) = ticks(&out, "grid");
    assert_eq!(x, strings(&[&per_task[6..], &per_task[6..], &per_task[6..]].concat()));
    assert_eq!(y.len(), 27);
    assert_eq!((y[0].as_str(), y[8].as_str()), ("m=50 H=40", "m=7 H=5"));
    let grid = std::fs::read_to_string(out.join("grid.svg")).unwrap();
    // Per task one best cell and one loosest (H = 40, λ = 0.05) per m.
    assert_eq!(grid.matches(">\nbest\n<").count(), 3);
    assert_eq!(grid.matches(">\nloosest\n<").count(), 9);
    let (x, _) = ticks(&out, "best-loosest");
    assert_eq!(x, strings(&[&per_task[..3], &per_task[..3], &per_task[..3]].concat()));
    std::fs::remove_dir_all(&dir).ok();
}

/// The learning curves keep a continuous epoch axis: integer ticks in the epochs' range,
/// at every epoch for a short run and at a round step for a long one.
#[test]
fn learning_curves_keep_a_continuous_epoch_axis() {
    let dir = std::env::temp_dir().join(format!("maple-sweep-curves-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (last, want) in [(4, vec![1, 2, 3, 4]), (1000, (1..=10).map(|k| 100 * k).collect())] {
        let run = RunCurve {
            dir: dir.clone(),
            seed: Some(0),
            epochs: last,
            scores: (1..=last).map(|e| (e as f64, (e as f64).sqrt())).collect(),
            eval_score: None,
            perturbed: BTreeMap::new(),
            last_row: BTreeMap::new(),
            holdout_mse: None,
        };
        let mut c = Collected::default();
        c.groups.insert(("hopper".into(), "d.hdf5".into(), "maple [horizon=5]".into()), vec![run]);
        crate::cmd_report::figure(&c, None).save(&dir.join("curves")).unwrap();
        let (x, _) = ticks(&dir, "curves");
        let want: Vec<String> = want.iter().map(|e| e.to_string()).collect();
        assert_eq!(x, want);
    }
    std::fs::remove_dir_all(&dir).ok();
}
