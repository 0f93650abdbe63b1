//! Run directories of small files and sweep cells with known contents, for the tests of this
//! crate and of its front ends (the `fixtures` feature).

use std::path::Path;

use maple_dynamics::{FitReport, StopReason};
use toml::Value;

use crate::sweep::cells::{Axis, Cell};

/// A `fit_report.json` as maple-dynamics writes it, with these elites, final holdout MSEs,
/// epochs, stop reason and wall time (the rest small and consistent).
pub fn fit_report_json(
    elites: Vec<usize>,
    final_holdout_mse: Vec<f32>,
    epochs: usize,
    stop: StopReason,
    wall_secs: f64,
) -> String {
    let k = final_holdout_mse.len();
    let r = FitReport {
        members: k,
        elites,
        epochs,
        steps: epochs,
        train_loss: vec![vec![1.0; k]; epochs],
        holdout_mse: vec![final_holdout_mse.clone(); epochs],
        best_epoch: vec![epochs - 1; k],
        final_holdout_mse,
        stop,
        wall_secs,
        epoch_secs: vec![wall_secs / epochs as f64; epochs],
        train_rows: 10,
        holdout_rows: 2,
        holdout_indices: vec![0, 1],
        dropped_nonfinite: 0,
        fingerprint: None,
    };
    serde_json::to_string(&r).unwrap()
}

/// A run directory holding `config.toml` (hopper, `/d/hopper-medium.hdf5`, `algo`, `seed`)
/// and a `metrics.csv` with one evaluated epoch per score (`NaN` allowed).
pub fn fake_run(dir: &Path, algo: &str, seed: u64, scores: &[&str]) {
    std::fs::create_dir_all(dir).unwrap();
    let cfg = format!(
        "algo = \"{algo}\"\ntask = \"hopper\"\ndataset = \"/d/hopper-medium.hdf5\"\n\
             [maple]\nseed = {seed}\n"
    );
    std::fs::write(dir.join("config.toml"), cfg).unwrap();
    let mut csv = String::from("epoch,updates,eval/return_mean,eval/normalized_score\n");
    for (e, s) in scores.iter().enumerate() {
        csv.push_str(&format!("{e},{},1.0,{s}\n", 10 * (e + 1)));
    }
    std::fs::write(dir.join("metrics.csv"), csv).unwrap();
}

/// A `maple eval` file `file` in `dir` with this normalised score.
pub fn fake_eval(dir: &Path, file: &str, score: f64) {
    use maple_train::eval::{EvalSettings, EvalSummary};
    use maple_train::run::RunEvaluation;
    let summary = EvalSummary {
        task: maple_env::Task::Hopper,
        settings: EvalSettings::default(),
        returns: vec![],
        lengths: vec![],
        return_mean: 0.0,
        return_std: 0.0,
        length_mean: 0.0,
        normalized_score: score,
        normalized_score_std: 0.0,
        ref_scores: (0.0, 1.0),
    };
    let ev = RunEvaluation {
        run: dir.into(),
        algo: maple_train::config::Algo::Maple,
        dataset: "d".into(),
        updates: 1,
        secs: 0.0,
        summary,
    };
    std::fs::write(dir.join(file), serde_json::to_string(&ev).unwrap()).unwrap();
}

/// An axis whose values are `written`, read as integers or floats.
pub fn axis(key: &str, written: &[&str]) -> Axis {
    let value = |w: &str| match w.parse::<i64>() {
        Ok(i) => Value::Integer(i),
        Err(_) => Value::Float(w.parse().unwrap()),
    };
    Axis {
        key: key.into(),
        values: written.iter().map(|w| value(w)).collect(),
        written: written.iter().map(|w| w.to_string()).collect(),
    }
}

/// Table 3's axes, in the order a sweep file's sorted keys give them.
pub fn table3_axes() -> Vec<Axis> {
    vec![
        axis("models", &["7", "20", "50"]),
        axis("set.horizon", &["5", "10", "40"]),
        axis("set.lambda", &["1.0", "0.25", "0.05"]),
    ]
}

/// A cell of `task` at `setting` with these seeds' scores.
pub fn cell(task: &str, setting: &[usize], scores: &[f64]) -> Cell {
    Cell { task: task.into(), setting: setting.to_vec(), scores: scores.to_vec() }
}
