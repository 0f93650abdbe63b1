//! `maple eval runs/R [--episodes N] [--seed S] [--perturb gravity=1.5,friction=0.8,mass=1.2]
//! [--json]`: loads the run's checkpoint (MAPLE's context SAC or the baselines' SAC, by the run's
//! `algo`), evaluates it deterministically in the real task (`maple_train::eval`) and writes
//! `runs/R/eval.json` (atomically; a perturbed evaluation writes `eval-gravity1.5….json`
//! instead, so it never overwrites the nominal result).

use std::path::PathBuf;

use anyhow::{Context, Result};
use maple_train::eval::{EvalSettings, parse_perturbation, reference_perturbations};
use maple_train::run::{RunEvaluation, RunInfo, evaluate_run};

/// Arguments of `maple eval`.
#[derive(clap::Args, Clone, Debug)]
pub struct EvalArgs {
    /// The run directory (written by `maple train`).
    pub run: PathBuf,
    /// Evaluation episodes.
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Seed of the episodes' initial states.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Perturbed dynamics: scales of gravity, friction and body masses, e.g.
    /// `gravity=1.5,friction=0.8,mass=1.2` (unnamed scales stay 1), or `reference`: the
    /// official code's robustness set for the run's task (HalfCheetah gravity, Hopper friction,
    /// Walker2d mass, each ×0.5 and ×1.5), one evaluation and file each.
    #[arg(long)]
    pub perturb: Option<String>,
    /// Step cap per episode (the task's time limit is 1000).
    #[arg(long, default_value_t = 1000)]
    pub max_steps: usize,
    /// Print the result as JSON (what the file holds) instead of a summary.
    #[arg(long)]
    pub json: bool,
}

/// The settings of `a`.
pub fn settings(a: &EvalArgs) -> Result<EvalSettings> {
    let perturbation = match &a.perturb {
        Some(p) => parse_perturbation(p)?,
        None => Default::default(),
    };
    Ok(EvalSettings {
        episodes: a.episodes,
        max_steps: a.max_steps,
        seed: a.seed,
        perturbation,
        ..EvalSettings::default()
    })
}

/// The one-paragraph human summary of an evaluation.
pub fn summary_text(ev: &RunEvaluation) -> String {
    let s = &ev.summary;
    let p = s.settings.perturbation;
    let dynamics = if p.is_identity() {
        "nominal dynamics".to_string()
    } else {
        format!("gravity ×{}, friction ×{}, mass ×{}", p.gravity, p.friction, p.mass)
    };
    let lengths = s.lengths.iter().map(|l| l.to_string()).collect::<Vec<_>>().join(" ");
    format!(
        "{algo} on {task} ({dynamics}), {n} episodes, seed {seed}, agent after {u} updates:\n  \
         return {rm:.1} ± {rs:.1}, normalised score {ns:.1} ± {nss:.1}, \
         length {lm:.1} (episodes: {lengths})",
        algo = ev.algo,
        task = s.task.name(),
        n = s.returns.len(),
        seed = s.settings.seed,
        u = ev.updates,
        rm = s.return_mean,
        rs = s.return_std,
        ns = s.normalized_score,
        nss = s.normalized_score_std,
        lm = s.length_mean,
    )
}

/// Runs `maple eval`.
pub fn run(a: &EvalArgs) -> Result<()> {
    let all = if a.perturb.as_deref() == Some("reference") {
        let task = RunInfo::read(&a.run)?.task;
        let base = EvalArgs { perturb: None, ..a.clone() };
        let mut v = Vec::new();
        for p in reference_perturbations(task) {
            v.push(EvalSettings { perturbation: p, ..settings(&base)? });
        }
        v
    } else {
        vec![settings(a)?]
    };
    let mut results = Vec::with_capacity(all.len());
    for s in &all {
        let (ev, path) =
            evaluate_run(&a.run, s).with_context(|| format!("evaluating {}", a.run.display()))?;
        if !a.json {
            println!("{}", summary_text(&ev));
            println!("  -> {} ({:.1} s)", path.display(), ev.secs);
        }
        results.push(ev);
    }
    if a.json {
        match results.as_slice() {
            [one] => println!("{}", serde_json::to_string_pretty(one)?),
            many => println!("{}", serde_json::to_string_pretty(many)?),
        }
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests;
