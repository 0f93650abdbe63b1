use super::*;

#[test]
fn quickstart_flow_at_a_tiny_budget_reuses_dataset_and_ensemble() {
    let out = std::env::temp_dir().join(format!("maple-cli-qs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    // A tiny dataset in place of the built-in one: it is reused, not regenerated.
    crate::cmd_eval::tests::tiny_dataset(&out.join(DATASET));
    let b = Budget {
        models: 3,
        dynamics_max_epochs: 2,
        epochs: 2,
        updates: 20,
        rollout_batch: 200,
        eval_episodes: 2,
        final_episodes: 3,
    };
    let o = run_with(&out, &b).unwrap();
    assert_eq!(o.evals.len(), 2);
    assert_eq!((o.evals[0].algo.name(), o.evals[1].algo.name()), ("maple", "mopo"));
    for (ev, dir) in o.evals.iter().zip(["maple", "mopo"]) {
        assert_eq!(ev.summary.returns.len(), 3);
        assert_eq!(ev.updates, 40);
        assert!(out.join(dir).join("eval.json").is_file());
        let csv = std::fs::read_to_string(out.join(dir).join("metrics.csv")).unwrap();
        assert_eq!(csv.lines().count(), 3, "{csv}");
    }
    // MOPO loaded MAPLE's ensemble instead of fitting its own.
    let ens = |d: &str| std::fs::read(out.join(d).join("dynamics/ensemble.safetensors")).unwrap();
    assert_eq!(ens("maple"), ens("mopo"));
    let mopo_cfg = std::fs::read_to_string(out.join("mopo/config.toml")).unwrap();
    assert!(mopo_cfg.contains("algo = \"mopo\""), "{mopo_cfg}");
    let md = std::fs::read_to_string(o.report.join("report.md")).unwrap();
    assert!(md.contains("| hopper | hopper-quickstart | maple | 1 | 2 |"), "{md}");
    assert!(md.contains("| hopper | hopper-quickstart | mopo | 1 | 2 |"), "{md}");
    assert!(o.report.join("curves.png").is_file() && o.report.join("curves.svg").is_file());
    let table = summary(&o, &b);
    assert!(table.contains("| maple |") && table.contains("| mopo |"), "{table}");
    assert!(table.contains("curves.png"), "{table}");
    // The data's own level is shown, and a score below it is explained by the budget.
    let d = o.data_score.expect("the tiny dataset has a normalised score");
    assert!(table.contains(&format!("| behaviour data | | {d:.1} | |")), "{table}");
    let mut low = o.clone();
    low.data_score = Some(1e9);
    let t = summary(&low, &b);
    assert!(
        t.contains("maple and mopo below the behaviour data") && t.contains("% of the paper"),
        "{t}"
    );
    low.data_score = Some(-1e9);
    assert!(!summary(&low, &b).contains("below the behaviour data"));
    // The printed command lines resolve to the plans the quickstart trained.
    for (algo, dir) in [(Algo::Maple, "maple"), (Algo::Mopo, "mopo")] {
        let argv = train_argv(algo, &out.join(DATASET), &out.join(dir), &out.join("ensembles"), &b);
        let from_argv = cmd_train::plan_of(&cmd_train::parse_train_args(&argv).unwrap()).unwrap();
        let direct = plan(algo, &out.join(DATASET), &out.join(dir), &b).unwrap();
        assert_eq!(from_argv.request(), direct.request(), "{}", algo.name());
    }
    std::fs::remove_dir_all(&out).unwrap();
}
