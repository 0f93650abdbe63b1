//! `maple quickstart [--out runs/quickstart]`: MAPLE against MOPO end to end in minutes.
//!
//! 1. The built-in dataset `OUT/hopper-quickstart.hdf5` (`cmd_collect::quickstart_args`:
//!    deterministic, about two minutes), reused when present.
//! 2. `maple train --algo maple` into `OUT/maple` with a reduced budget ([`Budget`]); its
//!    first step fits the small dynamics ensemble into the ensemble store `OUT/ensembles`
//!    ([`maple_train::store`]), linked into `OUT/maple/dynamics` (a second quickstart reuses
//!    it).
//! 3. `maple train --algo mopo` with the same budget into `OUT/mopo`: the same data, members
//!    and dynamics seed, so the store links the same ensemble into `OUT/mopo/dynamics`.
//! 4. `maple eval` of both (10 episodes, deterministic), `maple report` of both into
//!    `OUT/report` (curves PNG/SVG, `report.md`), and a short table.
//!
//! The training runs are resolved by the library ([`plan`]: `maple_train::config::resolve_loop`
//! with the budget as flags) and trained by `maple train`'s own code ([`cmd_train::execute`] →
//! `maple_train::offline::train_into`). The `maple train` command line printed before
//! each run resolves to the same settings (a test checks it), so it reproduces the run.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use maple_env::Task;
use maple_train::config::{Algo, DatasetKind, Layers, LoopFlags, resolve_loop};
use maple_train::eval::EvalSettings;
use maple_train::offline::TrainOptions;
use maple_train::run::{RunEvaluation, evaluate_run};
use maple_train::store::EnsembleStore;

use crate::cmd_train::{self, Plan};
use crate::{cmd_collect, cmd_report};

/// Arguments of `maple quickstart`.
#[derive(clap::Args, Clone, Debug)]
pub struct QuickstartArgs {
    /// Output folder: the dataset, the two runs and the report.
    #[arg(long, default_value = "runs/quickstart")]
    pub out: PathBuf,
}

/// The reduced budget of both training runs (the rest is `maple train --reduced`: 64-wide
/// networks, a 10,000-window model pool, evaluation episodes of at most 200 steps).
#[derive(Clone, Debug, PartialEq)]
pub struct Budget {
    /// Ensemble members.
    pub models: usize,
    /// Cap on the ensemble's fitting epochs.
    pub dynamics_max_epochs: usize,
    /// Training epochs.
    pub epochs: usize,
    /// SAC updates per epoch.
    pub updates: usize,
    /// Model rollouts per epoch.
    pub rollout_batch: usize,
    /// Evaluation episodes per training epoch.
    pub eval_episodes: usize,
    /// Episodes of the final `maple eval`.
    pub final_episodes: usize,
}

impl Default for Budget {
    fn default() -> Self {
        Budget {
            models: maple_train::config::REDUCED_MEMBERS,
            dynamics_max_epochs: maple_train::config::REDUCED_FIT_EPOCHS,
            epochs: 10,
            updates: 150,
            rollout_batch: 2000,
            eval_episodes: 5,
            final_episodes: 10,
        }
    }
}

/// The file name of the built-in dataset inside `OUT`.
pub const DATASET: &str = "hopper-quickstart.hdf5";

/// One quickstart run of `algo` on `data` into `out`, resolved by the library: the paper
/// preset, the reduced budget with `b`'s epochs, updates, rollouts and evaluation episodes,
/// seed 0, `b.models` members fitted for at most `b.dynamics_max_epochs` epochs with seed 0;
/// MOPO's row for a medium-replay-like stream.
pub fn plan(algo: Algo, data: &Path, out: &Path, b: &Budget) -> Result<Plan> {
    let kind = (algo == Algo::Mopo).then_some(DatasetKind::MediumReplay);
    let layers = Layers {
        kind,
        reduced: true,
        flags: LoopFlags {
            epochs: Some(b.epochs),
            updates: Some(b.updates),
            rollout_batch: Some(b.rollout_batch),
            eval_episodes: Some(b.eval_episodes),
            ..LoopFlags::default()
        },
        seed: 0,
        ..Layers::default()
    };
    let cfg = resolve_loop(algo, Task::Hopper, &layers)?;
    let dynamics = cmd_train::dynamics_config(b.models, Some(b.dynamics_max_epochs), 0);
    let r = cmd_train::request(algo, Task::Hopper, data, cfg, Some(dynamics), kind);
    Ok(Plan::new(r, out.into()))
}

/// The `maple train` arguments that reproduce one quickstart run (printed before it).
pub fn train_argv(algo: Algo, data: &Path, out: &Path, store: &Path, b: &Budget) -> Vec<String> {
    let mut v: Vec<String> = vec!["--algo".into(), algo.name().into()];
    let s = |x: &dyn std::fmt::Display| x.to_string();
    for (k, val) in [
        ("--dataset", s(&data.display())),
        ("--env", "hopper".into()),
        ("--epochs", s(&b.epochs)),
        ("--updates", s(&b.updates)),
        ("--rollout-batch", s(&b.rollout_batch)),
        ("--eval-episodes", s(&b.eval_episodes)),
        ("--models", s(&b.models)),
        ("--dynamics-max-epochs", s(&b.dynamics_max_epochs)),
        ("--seed", "0".into()),
        ("--dynamics-seed", "0".into()),
        ("--out", s(&out.display())),
        ("--ensemble-store", s(&store.display())),
    ] {
        v.push(k.into());
        v.push(val);
    }
    v.push("--reduced".into());
    if algo == Algo::Mopo {
        // MOPO's per-task (H, λ) row: the quickstart data is a medium-replay-like stream.
        v.extend(["--kind".into(), "medium-replay".into()]);
    }
    v
}

/// What a quickstart produced.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// `maple eval` of the MAPLE and the MOPO run.
    pub evals: Vec<RunEvaluation>,
    /// The report folder.
    pub report: PathBuf,
    /// Wall seconds per phase: dataset, MAPLE (with the ensemble fit), MOPO, eval + report.
    pub secs: [f64; 4],
    /// The behaviour data's own normalised score (`maple inspect`), if known.
    pub data_score: Option<f64>,
}

/// Runs the quickstart into `out` with budget `b`.
pub fn run_with(out: &Path, b: &Budget) -> Result<Outcome> {
    let t0 = Instant::now();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let data = out.join(DATASET);
    if data.is_file() {
        eprintln!("quickstart: reusing the dataset {}", data.display());
    } else {
        eprintln!(
            "quickstart: generating the built-in dataset {} (about two minutes)",
            data.display()
        );
        cmd_collect::run(&cmd_collect::quickstart_args(data.clone()))
            .context("generating the quickstart dataset")?;
    }
    let t_data = t0.elapsed().as_secs_f64();
    let mut secs = [t_data, 0.0, 0.0, 0.0];
    let dirs = [out.join("maple"), out.join("mopo")];
    // One fit for both runs: the store links it into each run's `dynamics/`.
    let store = out.join("ensembles");
    let opts =
        TrainOptions { until_epoch: None, ensemble_store: Some(EnsembleStore::new(store.clone())) };
    for (i, (algo, dir)) in [Algo::Maple, Algo::Mopo].into_iter().zip(&dirs).enumerate() {
        let t = Instant::now();
        eprintln!("quickstart: maple train {}", train_argv(algo, &data, dir, &store, b).join(" "));
        let p = plan(algo, &data, dir, b)?;
        cmd_train::execute(&p, false, &opts).with_context(|| format!("training {algo}"))?;
        secs[1 + i] = t.elapsed().as_secs_f64();
    }
    let t = Instant::now();
    let settings = EvalSettings { episodes: b.final_episodes, ..EvalSettings::default() };
    let mut evals = Vec::new();
    for dir in &dirs {
        let (ev, _) = evaluate_run(dir, &settings)
            .with_context(|| format!("evaluating {}", dir.display()))?;
        evals.push(ev);
    }
    let report = out.join("report");
    let c = maple_lab::report::collect(&dirs);
    for (d, why) in &c.skipped {
        eprintln!("quickstart: the report leaves out {}: {why}", d.display());
    }
    std::fs::create_dir_all(&report).with_context(|| format!("creating {}", report.display()))?;
    cmd_report::figure(&c, None).save(&report.join("curves"))?;
    let md = maple_lab::report::markdown(&c, Path::new("curves.png"));
    maple_core::atomic_write(&report.join("report.md"), md.as_bytes())
        .with_context(|| format!("writing {}", report.join("report.md").display()))?;
    secs[3] = t.elapsed().as_secs_f64();
    let data_score = maple_data::inspect(out.join(DATASET))
        .ok()
        .and_then(|r| Some(r.normalized_score?.score.mean));
    Ok(Outcome { evals, report, secs, data_score })
}

/// The short table `maple quickstart` prints.
pub fn summary(o: &Outcome, b: &Budget) -> String {
    let mut s = format!(
        "\nquickstart: hopper, built-in dataset, {}-member ensemble, {} epochs × {} updates, \
         {} evaluation episodes\n\n\
         | algo | return | normalised score | episode length |\n|---|---:|---:|---:|\n",
        b.models, b.epochs, b.updates, b.final_episodes
    );
    for ev in &o.evals {
        let m = &ev.summary;
        s.push_str(&format!(
            "| {} | {:.1} ± {:.1} | {:.1} ± {:.1} | {:.1} |\n",
            ev.algo,
            m.return_mean,
            m.return_std,
            m.normalized_score,
            m.normalized_score_std,
            m.length_mean
        ));
    }
    if let Some(d) = o.data_score {
        s.push_str(&format!("| behaviour data | | {d:.1} | |\n"));
        let below: Vec<String> = o
            .evals
            .iter()
            .filter(|ev| ev.summary.normalized_score <= d)
            .map(|ev| ev.algo.to_string())
            .collect();
        if !below.is_empty() {
            s.push_str(&format!(
                "\n{} below the behaviour data: at this budget ({} epochs × {} updates, {:.2} % \
                 of the paper's 1000 × 1000, reduced networks) the quickstart shows the pipeline \
                 working, not the methods' scores; `maple train` without --reduced trains at \
                 the paper's budget.\n",
                below.join(" and "),
                b.epochs,
                b.updates,
                100.0 * (b.epochs * b.updates) as f64 / 1e6
            ));
        }
    }
    let total: f64 = o.secs.iter().sum();
    s.push_str(&format!(
        "\nplots: {} and .svg; report: {}; evaluations: eval.json in each run\n\
         time: {:.0} s (dataset {:.0} s, MAPLE with the ensemble fit {:.0} s, MOPO {:.0} s, \
         evaluation and report {:.0} s)\n",
        o.report.join("curves.png").display(),
        o.report.join("report.md").display(),
        total,
        o.secs[0],
        o.secs[1],
        o.secs[2],
        o.secs[3]
    ));
    s
}

/// Runs `maple quickstart`.
pub fn run(a: &QuickstartArgs) -> Result<()> {
    let b = Budget::default();
    let o = run_with(&a.out, &b)?;
    print!("{}", summary(&o, &b));
    Ok(())
}

#[cfg(test)]
mod tests;
