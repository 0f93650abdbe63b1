use super::*;
use crate::eval::tests::{hopper, sac_agent};
use crate::eval::{EvalSettings, Policy, evaluate_task};

/// [`RunInfo::termination`] on `base` (a config without any rule) with tables appended:
/// none, the settings' rule (and the older `[maple.model]`), the rollout's rule ahead of
/// the settings', and a name that is no rule.
fn termination_is_read_from_the_config(dir: &Path, base: &toml::Table) {
    let cfg = dir.join("config.toml");
    let base = toml::to_string(base).unwrap();
    let read = |extra: &str| {
        std::fs::write(&cfg, format!("{base}\n{extra}")).unwrap();
        RunInfo::read(dir).unwrap().termination()
    };
    let e = read("").unwrap_err().to_string();
    assert!(e.contains("records no termination rule"), "{e}");
    let settings = "[settings.model]\ntermination = \"polixir\"\n";
    assert_eq!(read(settings).unwrap(), Variant::Polixir);
    assert_eq!(read("[maple.model]\ntermination = \"mopo\"\n").unwrap(), Variant::Mopo);
    let rollout = "[rollout]\ntermination = \"paper\"\n";
    assert_eq!(read(&format!("{settings}{rollout}")).unwrap(), Variant::Paper);
    let e = read("[rollout]\ntermination = \"mujoco\"\n").unwrap_err().to_string();
    assert!(e.contains("\"mujoco\" is none of") && e.contains("\"maple-official\""), "{e}");
    std::fs::write(&cfg, base).unwrap();
}

#[test]
fn record_run_info_reading_and_eval_json() {
    let dir = std::env::temp_dir().join(format!("maple-train-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // Not a directory / no config.
    let e = RunInfo::read(&dir).unwrap_err().to_string();
    assert!(e.contains("not a run directory") && e.contains("no such directory"), "{e}");
    std::fs::create_dir_all(dir.join("checkpoints")).unwrap();
    let e = RunInfo::read(&dir).unwrap_err().to_string();
    assert!(e.contains("config.toml"), "{e}");
    // Corrupt TOML, unknown algo, unknown task.
    let cfg = dir.join("config.toml");
    for (text, want) in [
        ("algo = ", "not valid TOML"),
        ("task = \"hopper\"", "no `algo`"),
        ("algo = \"ppo\"\ntask = \"hopper\"", "unknown algo"),
        ("algo = \"mopo\"\ntask = \"ant\"", "unknown task"),
        ("algo = \"mopo\"", "no `task`"),
    ] {
        std::fs::write(&cfg, text).unwrap();
        let e = RunInfo::read(&dir).unwrap_err().to_string();
        assert!(e.contains(want), "{text:?}: {e}");
    }
    // A MOPO-like config with extra fields and the task only inside `env`.
    let mut env = toml::Table::try_from(hopper()).unwrap();
    env.insert("future_field".into(), toml::Value::Integer(3));
    let mut t = toml::Table::new();
    t.insert("algo".into(), "mopo".into());
    t.insert("dataset".into(), "/data/x.hdf5".into());
    t.insert("something_new".into(), toml::Value::Boolean(true));
    if hopper().task().is_none() {
        // The probe's `[env]` names no task: the top-level `task` does.
        t.insert("task".into(), "hopper".into());
    }
    let mut maple = toml::Table::new();
    maple.insert("seed".into(), toml::Value::Integer(5));
    t.insert("maple".into(), maple.into());
    let mut dynamics = toml::Table::new();
    dynamics.insert("seed".into(), toml::Value::Integer(99));
    t.insert("dynamics".into(), dynamics.into());
    t.insert("env".into(), env.into());
    std::fs::write(&cfg, toml::to_string(&t).unwrap()).unwrap();
    let info = RunInfo::read(&dir).unwrap();
    assert_eq!((info.algo, info.task, info.seed), (Algo::Mopo, Task::Hopper, Some(5)));
    termination_is_read_from_the_config(&dir, &t);
    assert_eq!(info.dataset, "/data/x.hdf5");
    // No checkpoint yet, then a corrupt one, then a real one.
    let e = info.load_agent().unwrap_err().to_string();
    assert!(e.contains("agent.safetensors") && e.contains("not found"), "{e}");
    std::fs::write(dir.join(AGENT_CHECKPOINT), b"garbage").unwrap();
    let e = info.load_agent().unwrap_err().to_string();
    assert!(e.contains("agent.safetensors"), "{e}");
    let s = sac_agent(9);
    s.save(&dir.join(AGENT_CHECKPOINT)).unwrap();
    let settings = EvalSettings { episodes: 2, max_steps: 50, ..Default::default() };
    let (ev, path) = crate::run::evaluate_run(&dir, &settings).unwrap();
    assert_eq!(path, dir.join("eval.json"));
    let back: RunEvaluation =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(back.summary.returns, ev.summary.returns);
    assert_eq!(back.summary.settings.episodes, 2);
    assert!(back.summary.lengths.iter().all(|&l| (1..=50).contains(&l)));
    let direct = evaluate_task(Policy::from(&s), Task::Hopper, &hopper(), &settings).unwrap();
    assert_eq!(direct.returns, ev.summary.returns);
    // A MAPLE run with a plain SAC checkpoint is refused.
    t.insert("algo".into(), "maple".into());
    std::fs::write(&cfg, toml::to_string(&t).unwrap()).unwrap();
    let e = crate::run::evaluate_run(&dir, &settings).unwrap_err().to_string();
    assert!(e.contains("agent.safetensors"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn record_metrics_are_read_by_column_name() {
    let m =
        Metrics::parse("epoch,eval/normalized_score,time/epoch_secs\n0,NaN,2.5\n1,7.25,3.5\n\n")
            .unwrap();
    assert_eq!(m.rows.len(), 2);
    assert_eq!(m.series("epoch", "eval/normalized_score").unwrap(), vec![(1.0, 7.25)]);
    assert_eq!(m.mean("time/epoch_secs"), Some(3.0));
    assert_eq!(m.mean("eval/normalized_score"), Some(7.25));
    assert_eq!(m.last_row()["time/epoch_secs"], 3.5);
    assert!(m.column("no/such").is_none() && m.mean("no/such").is_none());
    // Columns found by name, whatever their order.
    let swapped = Metrics::parse("time/epoch_secs,epoch\n2.5,0\n").unwrap();
    assert_eq!(swapped.column("epoch").unwrap(), vec![0.0]);
    for (text, want) in [
        ("", "is empty"),
        ("epoch,x\n0\n", "row 1 has 1 fields, the header 2"),
        ("epoch,x\n0,1\n1,abc\n", "row 2: x = \"abc\" is not a number"),
    ] {
        assert_eq!(Metrics::parse(text).unwrap_err(), want, "{text:?}");
    }
    assert!(Metrics::parse("epoch\n").unwrap().last_row().is_empty());
}

#[test]
fn record_reads_meta_evaluations_and_fit_report_and_tolerates_their_absence() {
    let dir = std::env::temp_dir().join(format!("maple-train-record-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("dynamics")).unwrap();
    std::fs::write(dir.join("config.toml"), "algo = \"mopo\"\ntask = \"hopper\"\n").unwrap();
    let r = RunRecord::open(&dir).unwrap();
    assert!(r.meta().is_none() && r.evaluation().is_none() && r.fit_report().is_none());
    assert!(r.perturbed_evaluations().is_empty());
    let e = r.metrics().unwrap_err().to_string();
    assert!(e.contains("metrics.csv") && e.contains("cannot read"), "{e}");
    // meta.json as the writer writes it.
    let meta = Meta {
        version: "0".into(),
        algo: Algo::Mopo,
        task: Task::Hopper,
        dataset: "d".into(),
        seed: 3,
        epochs: 5,
        epochs_done: 2,
        updates: 20,
        status: crate::run::Status::Stopped,
        error: None,
        last_checkpoint: None,
        threads: 1,
        started_at: 0,
        updated_at: 0,
        resumes: 0,
        git_revision: String::new(),
        machine: String::new(),
        finished_at: None,
    };
    std::fs::write(dir.join("meta.json"), serde_json::to_string(&meta).unwrap()).unwrap();
    assert_eq!(r.meta().unwrap(), meta);
    // Evaluations: the nominal one and two perturbed ones, by label; a corrupt one left out.
    let ev = |score: f64| {
        let episodes = crate::eval::Episodes { returns: vec![100.0], lengths: vec![10] };
        let mut summary = EvalSummary::new(Task::Hopper, EvalSettings::default(), episodes);
        summary.normalized_score = score;
        RunEvaluation {
            run: dir.clone(),
            algo: Algo::Mopo,
            dataset: "d".into(),
            updates: 1,
            secs: 0.0,
            summary,
        }
    };
    for (name, score) in
        [("eval.json", 1.0), ("eval-mass1.2.json", 2.0), ("eval-gravity0.5.json", 3.0)]
    {
        std::fs::write(dir.join(name), serde_json::to_string(&ev(score)).unwrap()).unwrap();
    }
    std::fs::write(dir.join("eval-friction2.json"), "{ not json").unwrap();
    assert_eq!(r.evaluation().unwrap().summary.normalized_score, 1.0);
    let labels: Vec<(String, f64)> = r
        .perturbed_evaluations()
        .into_iter()
        .map(|(l, e)| (l, e.summary.normalized_score))
        .collect();
    assert_eq!(labels, vec![("gravity0.5".into(), 3.0), ("mass1.2".into(), 2.0)]);
    // The fit report, as maple-dynamics writes it.
    let report = maple_dynamics::FitReport {
        members: 2,
        elites: vec![1],
        epochs: 1,
        steps: 4,
        train_loss: vec![vec![1.0, 2.0]],
        holdout_mse: vec![vec![0.5, 0.25]],
        best_epoch: vec![0, 0],
        final_holdout_mse: vec![0.5, 0.25],
        stop: maple_dynamics::StopReason::MaxEpochs,
        wall_secs: 1.5,
        epoch_secs: vec![1.5],
        train_rows: 8,
        holdout_rows: 2,
        holdout_indices: vec![3, 7],
        dropped_nonfinite: 0,
        fingerprint: None,
    };
    std::fs::write(dir.join("dynamics/fit_report.json"), serde_json::to_string(&report).unwrap())
        .unwrap();
    assert_eq!(r.fit_report().unwrap(), report);
    std::fs::remove_dir_all(&dir).unwrap();
    let e = RunRecord::open(&dir).unwrap_err().to_string();
    assert!(e.contains("not a run directory") && e.contains("no such directory"), "{e}");
}

/// Both layouts of the settings table (`[settings]`, and `[maple]` before the config was split
/// into parts) read as `settings.`; seeds and the checkpoint cadence are left out.
#[test]
fn record_result_settings_read_both_layouts_and_drop_the_seeds() {
    let read = |text: &str| {
        let v: toml::Value = toml::from_str(text).unwrap();
        RunInfo::from_config(Path::new("r"), v, Path::new("r/config.toml")).unwrap()
    };
    let head = "algo = \"mopo\"\ntask = \"hopper\"\nmopo_kind = \"random\"\n";
    let new = read(&format!(
        "{head}[settings]\nseed = 1\nhorizon = 5\ncheckpoint_every = 2\n[settings.penalty]\n\
         members = \"all\"\n[dynamics]\nseed = 3\nmembers = 7\n"
    ));
    let old = read(&format!(
        "{head}[maple]\nseed = 9\nhorizon = 5\ncheckpoint_every = 7\n[maple.penalty]\n\
         members = \"all\"\n[dynamics]\nseed = 4\nmembers = 7\n"
    ));
    let want: BTreeMap<String, String> = [
        ("dynamics.members", "7"),
        ("mopo_kind", "\"random\""),
        ("settings.horizon", "5"),
        ("settings.penalty.members", "\"all\""),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    assert_eq!(new.result_settings(), want);
    assert_eq!(old.result_settings(), want);
}

/// The behaviour data's score of a committed run comes from `dataset.json` in its folder, or
/// the folder above; a malformed or missing summary gives none.
#[test]
fn the_dataset_summary_is_read_from_the_run_or_the_folder_above() {
    let root = std::env::temp_dir().join(format!("maple-train-summary-{}", std::process::id()));
    let run = root.join("run");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join(CONFIG_FILE), "algo = \"mopo\"\ntask = \"hopper\"\n").unwrap();
    let r = RunRecord::open(&run).unwrap();
    assert_eq!(r.dataset_summary_score(), None);
    let summary = |v: f64| format!(r#"{{"normalized_score": {{"score": {{"mean": {v}}}}}}}"#);
    std::fs::write(root.join(DATASET_SUMMARY_FILE), summary(7.5)).unwrap();
    assert_eq!(r.dataset_summary_score(), Some(7.5));
    std::fs::write(run.join(DATASET_SUMMARY_FILE), summary(2.0)).unwrap();
    assert_eq!(r.dataset_summary_score(), Some(2.0), "the run's own first");
    std::fs::write(run.join(DATASET_SUMMARY_FILE), "{ not json").unwrap();
    assert_eq!(r.dataset_summary_score(), Some(7.5));
    std::fs::remove_dir_all(&root).ok();
}
