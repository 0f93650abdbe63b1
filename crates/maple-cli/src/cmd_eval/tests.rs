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
    let (m1, m2, mopo, quiet) =
        (runs.join("maple-s1"), runs.join("maple-s2"), runs.join("mopo-s1"), runs.join("noeval"));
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
        assert_eq!(read_eval(&run_dir.join("eval.json")).summary.returns, first.summary.returns);
        let text = summary_text(&first);
        assert!(text.contains("3 episodes") && text.contains("normalised score"), "{text}");
        let heavy = EvalArgs { perturb: Some("gravity=1.5,friction=0.8".into()), ..args(run_dir) };
        run(&heavy).unwrap();
        let p = read_eval(&run_dir.join("eval-gravity1.5-friction0.8.json"));
        assert_eq!(p.summary.settings.perturbation.gravity, 1.5);
        assert_ne!(p.summary.returns, first.summary.returns);
        assert_eq!(read_eval(&run_dir.join("eval.json")).summary.returns, first.summary.returns);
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
    assert!(two.starts_with("| hopper | hopper-random-v2 | maple [epochs=2] | 1 | 2 |"), "{md}");
    assert!(three.starts_with("| hopper | hopper-random-v2 | maple [epochs=3] | 1 | 3 |"), "{md}");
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
