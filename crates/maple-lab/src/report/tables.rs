//! The markdown of a report: the score table, the diagnostics, the perturbed evaluations,
//! and the whole body of `report.md` around them.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::{Collected, RunCurve, SCORE_COLUMN, dataset_label, mean_std, paper, reading};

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
         | data | published |\n|---|---|---|---:|---:|---:|---:|---:|---:|---:|\n",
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
        let theirs = paper::published(task, &label, algo).unwrap_or("–");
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

/// Whether a run of `algo` whose last row is `row` measures the diagnostic `col`: a rollout
/// column needs rollouts (`rollout/rows` > 0; the model-free algorithms write zeros), α a
/// temperature (TD3+BC and IQL write 0).
fn measured(col: &str, algo: &str, row: &std::collections::BTreeMap<String, f64>) -> bool {
    if col.starts_with("rollout/") {
        return row.get("rollout/rows").is_none_or(|&n| n > 0.0);
    }
    !(col == "train/alpha" && matches!(algo, "td3bc" | "iql"))
}

/// Mean over the group's runs of each diagnostic at the last epoch, and the ensemble's holdout
/// MSE (`–` where no run has the value, it is not finite or the run does not measure it).
pub fn diagnostics_table(c: &Collected) -> String {
    let headers: Vec<&str> =
        DIAGNOSTICS.iter().map(|(_, h)| *h).chain(["model holdout MSE"]).collect();
    let mut t = group_header(&headers);
    for ((task, data, algo), runs) in &c.groups {
        let _ = write!(t, "| {task} | {} | {algo} |", dataset_label(data));
        for (col, _) in DIAGNOSTICS {
            let v: Vec<f64> = runs
                .iter()
                .filter(|r| measured(col, algo, &r.last_row))
                .filter_map(|r| r.last_row.get(col).copied())
                .collect();
            let _ = write!(t, " {} |", short_mean(&v));
        }
        let holdout: Vec<f64> = runs.iter().filter_map(|r| r.holdout_mse).collect();
        let _ = writeln!(t, " {} |", short_mean(&holdout));
    }
    t
}

/// A group table's header: `task | dataset | algo` and one right-aligned column per header.
fn group_header(headers: &[&str]) -> String {
    let mut t = String::from("| task | dataset | algo |");
    for h in headers {
        let _ = write!(t, " {h} |");
    }
    t.push_str("\n|---|---|---|");
    t.push_str(&"---:|".repeat(headers.len()));
    t.push('\n');
    t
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
         dataset, also the dashed line of the curves); `published` is the MAPLE appendix's \
         Table 2 (OSI-MAPLE, VariBAD-MAPLE, VariBAD, MOPO or SAC) for the same task and dataset \
         kind (\"mixed\" = medium-replay), and for TD3+BC, IQL, CQL, COMBO and MOBILE the \
         D4RL-v2 score of each method's paper (docs/ALGORITHM.md, \"Comparison suite\").\n\n![learning curves]({})\n\nLearning curves (mean ± std over seeds; \
         the behaviour data dashed{}): `{}` and its SVG.\n",
        figure.display(),
        anchor.map_or(String::new(), |a| format!("; the reference curve \"{a}\" dashed grey")),
        figure.display()
    );
    md.push_str("\n## Reading\n\n");
    md.push_str(&reading::reading(c));
    md.push('\n');
    md.push_str(&diagnostics_part(c));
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

/// The diagnostics part of the report: the common table, then the comparison suite's terms
/// where a group has them.
pub fn diagnostics_part(c: &Collected) -> String {
    let mut md = String::from(
        "## Diagnostics (last epoch)\n\nFrom each run's last `metrics.csv` row, mean over the \
         group's runs: mean rollout length (of H), mean clipped penalty, share of rollouts ended \
         by the ±100 state bound, mean Q1 on the batches, shares of Bellman targets clipped up to \
         the lower and down to the upper Q bound (context agents only), α, the VariBAD pair's \
         reconstruction error of Δs and KL to N(0, I) (mean of both extractors); and the mean \
         final holdout MSE of the ensemble's elites.\n\n",
    );
    md.push_str(&diagnostics_table(c));
    md.push('\n');
    if let Some(t) = suite_terms_table(c) {
        md.push_str(
            "The comparison suite's own terms, the same way: CQL's and COMBO's gap (pushed-down \
             `logsumexp Q` over the pushed-up `Q(s, a)`; the Lagrange form holds it near its \
             target) and α′ (Lagrange form only); TD3+BC's λ = α / mean|Q| and its \
             behaviour-cloning term (over the actor steps); IQL's expectile loss, mean V and mean \
             advantage weight (1 = the data's actions kept as they are, the clip is 100); \
             MOBILE's mean Bellman-inconsistency penalty u on the model rows.\n\n",
        );
        md.push_str(&t);
        md.push('\n');
    }
    md
}

/// The comparison suite's term columns: `(metrics.csv column, header)`.
const SUITE_TERMS: [(&str, &str); 8] = [
    ("train/cql_gap", "CQL gap"),
    ("train/cql_alpha_prime", "α′"),
    ("train/bc_lambda", "TD3+BC λ"),
    ("train/bc_loss", "BC term"),
    ("train/value_loss", "IQL V loss"),
    ("train/v_mean", "IQL V"),
    ("train/adv_weight_mean", "IQL weight"),
    ("train/bellman_penalty", "MOBILE u"),
];

/// The table of the suite's terms at the last epoch, one line per group that has any (`None`
/// when no group has one, as in a report of MAPLE runs alone or of files from before them).
pub fn suite_terms_table(c: &Collected) -> Option<String> {
    // Only finite cells, so that a group whose terms are all NaN is left out.
    let value = |runs: &[RunCurve], col: &str| -> Vec<f64> {
        runs.iter().filter_map(|r| r.last_row.get(col).copied()).filter(|x| x.is_finite()).collect()
    };
    let mut rows = String::new();
    for ((task, data, algo), runs) in &c.groups {
        let cells: Vec<Vec<f64>> = SUITE_TERMS.iter().map(|(col, _)| value(runs, col)).collect();
        if cells.iter().all(Vec::is_empty) {
            continue;
        }
        let _ = write!(rows, "| {task} | {} | {algo} |", dataset_label(data));
        for v in cells {
            let _ = write!(rows, " {} |", short_mean(&v));
        }
        rows.push('\n');
    }
    if rows.is_empty() {
        return None;
    }
    let headers: Vec<&str> = SUITE_TERMS.iter().map(|(_, h)| *h).collect();
    Some(group_header(&headers) + &rows)
}

/// The mean of `v`'s finite values to 3 decimals (scientific below 0.01), `–` when there are
/// none.
fn short_mean(v: &[f64]) -> String {
    let v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return "–".into();
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    if m != 0.0 && m.abs() < 0.01 { format!("{m:.2e}") } else { format!("{m:.3}") }
}

/// The ensembles' part of the report (empty when there are none).
pub fn ensembles_part(c: &Collected, given: &[PathBuf]) -> String {
    reading::ensembles(c, given).map_or(String::new(), |t| {
        format!(
            "## Ensembles\n\nThe dynamics ensembles beside the runs (`ensembles/m<K>/`): a \
             finished fit's `fit_report.json`, or an unfinished fit's newest state.\n\n{t}\n"
        )
    })
}
