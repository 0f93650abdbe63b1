//! The report's prose and its results-document section: a plain reading of the scores (each
//! algorithm against the behaviour data and the others, with how far its runs got), the table
//! of the ensembles beside the runs, and the writer of a marked section in a markdown file.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};

use super::{Collected, RunCurve, dataset_label, mean_std};
use crate::LabError;

/// The updates of the paper's full budget (1000 epochs × 1000 updates), against which a run's
/// budget is stated.
const PAPER_UPDATES: f64 = 1_000_000.0;

/// The algorithms a comparison of MAPLE is expected to show, and how the reading names them.
const EXPECTED: [(&str, &str); 4] = [
    ("maple", "MAPLE"),
    ("mopo", "MOPO"),
    ("mopo-loose", "MOPO-loose"),
    ("sac-offline", "offline SAC"),
];

/// One group's standing: `(label, mean of last-10 % scores, std, seeds, epochs lo, hi, updates)`.
struct Standing<'a> {
    label: &'a str,
    mean: f64,
    std: f64,
    seeds: usize,
    epochs: (usize, usize),
    updates: Option<f64>,
}

impl Standing<'_> {
    fn of<'a>(label: &'a str, runs: &[RunCurve]) -> Standing<'a> {
        let v: Vec<f64> = runs.iter().map(RunCurve::last_tenth).collect();
        let (mean, std) = mean_std(&v);
        let lo = runs.iter().map(|r| r.epochs).min().unwrap_or(0);
        let hi = runs.iter().map(|r| r.epochs).max().unwrap_or(0);
        let updates =
            runs.iter().filter_map(|r| r.last_row.get("updates").copied()).reduce(f64::max);
        Standing { label, mean, std, seeds: runs.len(), epochs: (lo, hi), updates }
    }

    fn epochs_text(&self) -> String {
        match self.epochs {
            (lo, hi) if lo == hi => format!("{lo} epochs"),
            (lo, hi) => format!("{lo}–{hi} epochs"),
        }
    }

    /// `maple 12.3 ± 1.0 (3 seeds, 20 epochs)`.
    fn text(&self) -> String {
        let seeds = if self.seeds == 1 { "1 seed".into() } else { format!("{} seeds", self.seeds) };
        format!(
            "**{}** {:.1} ± {:.1} ({seeds}, {})",
            self.label,
            self.mean,
            self.std,
            self.epochs_text()
        )
    }
}

/// One paragraph per `(task, dataset)`: each algorithm's mean over seeds of its last-10 % score
/// against the behaviour data's score and every other algorithm's (saying when they stand at
/// different epochs), the budget of any algorithm below the data, and which of MAPLE's usual
/// comparisons are not there yet.
pub fn reading(c: &Collected) -> String {
    /// `(algo label, its runs)` per `(task, dataset)`.
    type Panels<'a> = BTreeMap<(&'a str, &'a str), Vec<(&'a str, &'a [RunCurve])>>;
    let mut panels: Panels = BTreeMap::new();
    for ((task, data, algo), runs) in &c.groups {
        panels.entry((task, data)).or_default().push((algo, runs));
    }
    let mut out = String::new();
    for ((task, data), groups) in panels {
        let data_score = c.data_scores.get(data).copied().flatten();
        let standings: Vec<Standing> = groups.iter().map(|(a, r)| Standing::of(a, r)).collect();
        let _ = write!(out, "- **{task} · {}**", dataset_label(data));
        match data_score {
            Some(d) => {
                let _ = writeln!(out, " (behaviour data {d:.1}):");
            }
            None => out.push_str(" (behaviour data's score not known here):\n"),
        }
        for s in &standings {
            standing_line(&mut out, s, &standings, data_score);
        }
        if let Some(line) = not_reported(&groups) {
            out.push_str(&line);
        }
    }
    out.push_str(
        "\nScores are each run's mean over its last 10 % of evaluated epochs, then mean ± std \
         over seeds; \"above\"/\"below\" compare those means only (no test of significance).\n",
    );
    out
}

/// One algorithm's line of a panel: its standing against the data and every other algorithm,
/// and, below the data, how far its budget is from the paper's.
fn standing_line(out: &mut String, s: &Standing, standings: &[Standing], data_score: Option<f64>) {
    let _ = write!(out, "  - {}", s.text());
    let mut parts = Vec::new();
    if let Some(d) = data_score {
        parts.push(format!("{} the data", if s.mean > d { "above" } else { "below" }));
    }
    for o in standings.iter().filter(|o| o.label != s.label) {
        let side = if s.mean > o.mean { "above" } else { "below" };
        let at = if o.epochs.1 != s.epochs.1 {
            format!(" (at {})", o.epochs_text())
        } else {
            String::new()
        };
        parts.push(format!("{side} {}{at}", o.label));
    }
    if !parts.is_empty() {
        let _ = write!(out, ": {}", parts.join(", "));
    }
    let short = s.updates.filter(|&u| u < PAPER_UPDATES);
    if let (true, Some(u)) = (data_score.is_some_and(|d| s.mean <= d), short) {
        let _ = write!(
            out,
            " — after {u:.0} updates, {:.2} % of the paper's 1000 epochs × 1000: a budget \
             this short shows the pipeline working, not the method's score",
            100.0 * u / PAPER_UPDATES
        );
    }
    out.push_str(".\n");
}

/// Which of MAPLE's usual comparisons a panel with MAPLE lacks, as a line.
fn not_reported(groups: &[(&str, &[RunCurve])]) -> Option<String> {
    let present: BTreeSet<&str> = groups.iter().map(|(a, _)| *a).collect();
    if !present.contains("maple") {
        return None;
    }
    let missing: Vec<&str> = EXPECTED
        .iter()
        .filter(|(a, _)| !present.iter().any(|p| p == a || p.starts_with(&format!("{a} ["))))
        .map(|(_, name)| *name)
        .collect();
    (!missing.is_empty()).then(|| format!("  - not reported yet: {}.\n", missing.join(", ")))
}

/// The ensembles beside the report's runs (`ensembles/m<K>/` in a run's folder, the one above it,
/// or one of the folders `given` on the command line): per ensemble its state — finished (`fit_report.json`: epochs, stop reason, wall time,
/// mean final holdout MSE over the elites) or unfinished (`fit_state.json`: the epoch reached,
/// wall time so far). `None` when there are none.
pub fn ensembles(c: &Collected, given: &[PathBuf]) -> Option<String> {
    let mut roots = BTreeSet::new();
    let dirs = c.groups.values().flatten().map(|r| r.dir.as_path());
    for d in dirs.chain(given.iter().map(PathBuf::as_path)) {
        for p in [Some(d), d.parent()].into_iter().flatten() {
            if p.join("ensembles").is_dir() {
                roots.insert(p.join("ensembles"));
            }
        }
    }
    let mut t = String::from(
        "| ensemble | state | epochs | wall (h) | holdout MSE (elites) |\n|---|---|---:|---:|---:|\n",
    );
    let mut any = false;
    for root in roots {
        let Ok(rd) = std::fs::read_dir(&root) else { continue };
        let mut dirs: Vec<PathBuf> =
            rd.flatten().map(|e| e.path()).filter(|p| p.is_dir()).collect();
        dirs.sort();
        for d in dirs {
            let Some(row) = ensemble_row(&root, &d) else { continue };
            any = true;
            t.push_str(&row);
            t.push('\n');
        }
    }
    any.then_some(t)
}

/// The table row of the ensemble folder `d` under `root`: fitted (its fit report) or fitting
/// (its fit state); `None` for a folder holding neither.
fn ensemble_row(root: &Path, d: &Path) -> Option<String> {
    let json = |f: &str| -> Option<serde_json::Value> {
        serde_json::from_str(&std::fs::read_to_string(d.join(f)).ok()?).ok()
    };
    let name = d.strip_prefix(root.parent().unwrap_or(root)).unwrap_or(d).display().to_string();
    let report = std::fs::read_to_string(d.join(maple_dynamics::REPORT_FILE))
        .ok()
        .and_then(|t| serde_json::from_str::<maple_dynamics::FitReport>(&t).ok());
    if let Some(r) = report {
        let stop = serde_json::to_value(r.stop)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        let mse = super::elite_holdout_mse(&r).map_or("–".into(), |m| format!("{m:.3}"));
        Some(format!(
            "| `{name}` | fitted ({stop}) | {} | {:.2} | {mse} |",
            r.epochs,
            r.wall_secs / 3600.0
        ))
    } else if let Some(v) = json("fit_state.json") {
        let epoch = v["epoch"].as_u64().unwrap_or(0);
        let secs = v["wall_secs"].as_f64().unwrap_or(f64::NAN);
        let best: Vec<u64> = v["best_epoch"]
            .as_array()
            .map(|a| a.iter().filter_map(serde_json::Value::as_u64).collect())
            .unwrap_or_default();
        // `best_epoch` is 0-based, `epoch` counts the epochs done.
        let improved = best.iter().filter(|&&b| b + 1 == epoch).count();
        Some(format!(
            "| `{name}` | fitting (unfinished; {improved} of {} members improved in its \
             last epoch) | {epoch} | {:.2} | – |",
            best.len(),
            secs / 3600.0
        ))
    } else {
        None
    }
}

/// `target` as a path relative to the folder holding `file` (both relative to the current
/// directory or both absolute), for links inside `file`.
pub fn relative_to(target: &Path, file: &Path) -> PathBuf {
    let base: Vec<Component> = file.parent().map(|p| p.components().collect()).unwrap_or_default();
    let to: Vec<Component> = target.components().collect();
    let common = base.iter().zip(&to).take_while(|(a, b)| a == b).count();
    let mut out = PathBuf::new();
    for c in &base[common..] {
        if !matches!(c, Component::CurDir) {
            out.push("..");
        }
    }
    for c in &to[common..] {
        out.push(c.as_os_str());
    }
    out
}

/// `md` with every heading two levels deeper (`## x` → `#### x`), to sit under a document's
/// `###` heading.
pub fn demote(md: &str) -> String {
    md.lines()
        .map(|l| if l.starts_with('#') { format!("##{l}") } else { l.to_string() })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

/// The marker lines of section `name`.
fn markers(name: &str) -> (String, String) {
    (format!("<!-- BEGIN maple report {name} -->"), format!("<!-- END maple report {name} -->"))
}

/// `text` with the lines between section `name`'s markers replaced by `body` (the markers kept),
/// or with a new marked section appended when it has none.
pub fn replace_section(text: &str, name: &str, body: &str) -> String {
    let (begin, end) = markers(name);
    let block = format!("{begin}\n{}\n{end}", body.trim_end());
    match (text.find(&begin), text.find(&end)) {
        (Some(b), Some(e)) if b < e => {
            format!("{}{block}{}", &text[..b], &text[e + end.len()..])
        }
        _ => {
            let sep = if text.is_empty() || text.ends_with("\n\n") {
                ""
            } else if text.ends_with('\n') {
                "\n"
            } else {
                "\n\n"
            };
            format!("{text}{sep}{block}\n")
        }
    }
}

/// Writes `body` into `file` as section `name` ([`replace_section`]; the file is created if
/// missing), atomically.
pub fn write_section(file: &Path, name: &str, body: &str) -> Result<(), LabError> {
    let text = match std::fs::read_to_string(file) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(LabError::io(file, "reading", e)),
    };
    maple_core::atomic_write(file, replace_section(&text, name, body).as_bytes())
        .map_err(|e| LabError::io(file, "writing", e))
}

#[cfg(test)]
mod tests;
