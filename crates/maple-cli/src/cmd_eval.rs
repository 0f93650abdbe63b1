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
pub(crate) mod tests {
    use super::*;
    use crate::cmd_train::parse_train_args;
    use crate::{cmd_collect, cmd_report, cmd_train};
    use std::path::Path;

    /// A tiny random hopper dataset (1200 steps), as `cmd_train`'s smoke test makes.
    pub(crate) fn tiny_dataset(path: &Path) {
        let mut c = cmd_collect::quickstart_args(path.to_path_buf());
        c.kind = Some(cmd_collect::Kind::Random);
        c.steps = 1200;
        c.policy = None;
        c.expert_policy = None;
        c.seed = 5;
        c.train_steps = 400;
        cmd_collect::run(&c).unwrap();
    }

    /// `maple train` with a tiny budget (3 members, 2 fitting epochs, 20 updates, 200 rollouts),
    /// its ensemble from the store `ensembles/` beside `out` (fitted by the first run).
    fn tiny_train(data: &Path, out: &Path, algo: &str, seed: u64, epochs: usize, evals: usize) {
        let store = out.parent().unwrap().join("ensembles");
        let argv: Vec<String> = format!(
            "--algo {algo} --dataset {} --env hopper --reduced --epochs {epochs} --updates 20 \
             --rollout-batch 200 --eval-episodes {evals} --models 3 --dynamics-max-epochs 2 \
             --seed {seed} --dynamics-seed 0 --out {} --ensemble-store {} --quiet",
            data.display(),
            out.display(),
            store.display()
        )
        .split_whitespace()
        .map(String::from)
        .collect();
        cmd_train::run(&parse_train_args(&argv).unwrap()).unwrap();
    }

    fn read_eval(path: &Path) -> RunEvaluation {
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    #[test]
    fn eval_and_report_smoke_on_tiny_runs() {
        let dir = std::env::temp_dir().join(format!("maple-cli-eval-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let data = dir.join("hopper-random-v2.hdf5");
        tiny_dataset(&data);
        let runs = dir.join("runs");
        let (m1, m2, mopo, quiet) = (
            runs.join("maple-s1"),
            runs.join("maple-s2"),
            runs.join("mopo-s1"),
            runs.join("noeval"),
        );
        // One ensemble for the four (same data, members and dynamics seed): the store's.
        tiny_train(&data, &m1, "maple", 1, 2, 2);
        tiny_train(&data, &m2, "maple", 2, 3, 2);
        tiny_train(&data, &mopo, "mopo", 1, 2, 2);
        tiny_train(&data, &quiet, "maple", 3, 2, 0);
        let entries: Vec<_> = std::fs::read_dir(runs.join("ensembles")).unwrap().collect();
        assert_eq!(entries.len(), 1, "one fit for the four runs: {entries:?}");
        let bytes = |d: &Path| std::fs::read(d.join("dynamics/ensemble.safetensors")).unwrap();
        assert!([&m2, &mopo, &quiet].iter().all(|d| bytes(d) == bytes(&m1)));

        // eval: both agent kinds, eval.json, determinism, perturbation in its own file.
        let args = |run: &Path| EvalArgs {
            run: run.to_path_buf(),
            episodes: 3,
            seed: 4,
            perturb: None,
            max_steps: 100,
            json: false,
        };
        for run_dir in [&m1, &mopo] {
            run(&args(run_dir)).unwrap();
            let first = read_eval(&run_dir.join("eval.json"));
            assert_eq!(first.summary.returns.len(), 3);
            assert!(first.summary.lengths.iter().all(|&l| (1..=100).contains(&l)));
            assert!(first.summary.normalized_score.is_finite());
            assert_eq!(first.updates, 40);
            run(&EvalArgs { json: true, ..args(run_dir) }).unwrap();
            assert_eq!(
                read_eval(&run_dir.join("eval.json")).summary.returns,
                first.summary.returns
            );
            let text = summary_text(&first);
            assert!(text.contains("3 episodes") && text.contains("normalised score"), "{text}");
            let heavy =
                EvalArgs { perturb: Some("gravity=1.5,friction=0.8".into()), ..args(run_dir) };
            run(&heavy).unwrap();
            let p = read_eval(&run_dir.join("eval-gravity1.5-friction0.8.json"));
            assert_eq!(p.summary.settings.perturbation.gravity, 1.5);
            assert_ne!(p.summary.returns, first.summary.returns);
            assert_eq!(
                read_eval(&run_dir.join("eval.json")).summary.returns,
                first.summary.returns
            );
        }
        assert_eq!(read_eval(&m1.join("eval.json")).algo.name(), "maple");
        assert_eq!(read_eval(&mopo.join("eval.json")).algo.name(), "mopo");
        // Clear errors: no run dir, no checkpoint, a corrupt checkpoint, a bad --perturb.
        let e = format!("{:#}", run(&args(&runs.join("missing"))).unwrap_err());
        assert!(e.contains("not a run directory"), "{e}");
        let broken = runs.join("broken");
        std::fs::create_dir_all(broken.join("checkpoints")).unwrap();
        std::fs::copy(m1.join("config.toml"), broken.join("config.toml")).unwrap();
        let e = format!("{:#}", run(&args(&broken)).unwrap_err());
        assert!(e.contains("agent.safetensors") && e.contains("not found"), "{e}");
        std::fs::write(broken.join("checkpoints/agent.safetensors"), b"\x10\0\0\0").unwrap();
        let e = format!("{:#}", run(&args(&broken)).unwrap_err());
        assert!(e.contains("agent.safetensors"), "{e}");
        std::fs::write(broken.join("config.toml"), "algo = \"maple\"\ntask = [").unwrap();
        let e = format!("{:#}", run(&args(&broken)).unwrap_err());
        assert!(e.contains("config.toml") && e.contains("not valid TOML"), "{e}");
        std::fs::remove_dir_all(&broken).unwrap();
        let e = run(&EvalArgs { perturb: Some("wind=2".into()), ..args(&m1) }).unwrap_err();
        assert!(e.to_string().contains("gravity, friction and mass"), "{e}");

        // report: two MAPLE runs of different planned lengths (so different settings: two
        // groups, labelled by the setting that differs), one MOPO run, one run without scores.
        let out = dir.join("report");
        cmd_report::run(&cmd_report::ReportArgs::new(vec![runs.clone()], out.clone())).unwrap();
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        println!("{md}");
        let row = |algo: &str| {
            md.lines().find(|l| l.contains(&format!("| {algo} |"))).unwrap_or_default().to_string()
        };
        let (two, three) = (row("maple [epochs=2]"), row("maple [epochs=3]"));
        assert!(
            two.starts_with("| hopper | hopper-random-v2 | maple [epochs=2] | 1 | 2 |"),
            "{md}"
        );
        assert!(
            three.starts_with("| hopper | hopper-random-v2 | maple [epochs=3] | 1 | 3 |"),
            "{md}"
        );
        assert!(row("mopo").starts_with("| hopper | hopper-random-v2 | mopo | 1 | 2 |"), "{md}");
        // m1 (2 epochs) has eval.json, m2 does not.
        let eval_cell = |r: &str| r.split('|').nth(8).unwrap_or_default().trim().to_string();
        assert!(eval_cell(&two) != "–" && eval_cell(&three) == "–", "{two}\n{three}");
        assert!(md.contains("## Left out") && md.contains("noeval"), "{md}");
        assert!(md.contains("--eval-episodes 0"), "{md}");
        let svg = std::fs::read_to_string(out.join("curves.svg")).unwrap();
        assert!(svg.contains("maple [epochs=2] (1 seed)") && svg.contains("mopo (1 seed)"), "svg");
        assert_eq!(&std::fs::read(out.join("curves.png")).unwrap()[1..4], b"PNG");
        // Only runs without scores: a clear error.
        let e = cmd_report::run(&cmd_report::ReportArgs::new(vec![quiet], out)).unwrap_err();
        assert!(e.to_string().contains("no evaluation scores"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
