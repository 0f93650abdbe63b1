/// The progress line says when the policy is below the behaviour data, and points to the
/// budget; above it, the data's level is shown for comparison.
#[test]
fn the_progress_line_compares_the_score_with_the_data() {
    let m = |score: f64| EpochMetrics {
        epoch: 0,
        updates: 50,
        epoch_secs: 1.0,
        rollout_secs: 0.5,
        update_secs: 0.5,
        eval_secs: 0.0,
        rollout: Default::default(),
        model_pool_rows: 0,
        train: Default::default(),
        eval_return_mean: 1.0,
        eval_return_std: 0.0,
        eval_length_mean: 1.0,
        eval_normalized_score: score,
        refreshed: false,
    };
    let line = Progress::new(true, Path::new("runs/r"), Some(9.9)).line(&m(4.9), 10);
    assert!(line.contains("score 4.9 (below the data's 9.9: more epochs or updates"), "{line}");
    let line = Progress::new(true, Path::new("runs/r"), Some(9.9)).line(&m(12.0), 10);
    assert!(line.contains("score 12.0 (data 9.9);"), "{line}");
    let line = Progress::new(true, Path::new("runs/r"), None).line(&m(12.0), 10);
    assert!(line.contains("score 12.0;"), "{line}");
}

use super::*;

#[test]
fn per_task_rows_for_maple_and_mopo_loose() {
    let mut a = TrainArgs::resume(PathBuf::from("x"), true);
    a.resume = None;
    a.dataset = Some(PathBuf::from("data/halfcheetah-medium-expert-v2.hdf5"));
    a.preset = PresetArg::Official;
    let c = config(&a, Task::HalfCheetah).unwrap();
    assert_eq!((c.model.lambda, c.schedule.epochs, c.model.penalty_clip), (5.0, 2000, 20.0));
    a.algo = Algo::MopoLoose;
    a.preset = PresetArg::Paper;
    assert_eq!(config(&a, Task::HalfCheetah).unwrap().model.lambda, 4.0);
    a.algo = Algo::Maple;
    a.maple_200 = true;
    a.dataset = Some(PathBuf::from("hopper-medium-v2.hdf5"));
    let c = config(&a, Task::Hopper).unwrap();
    assert_eq!((c.model.horizon, c.model.lambda), (20, 1.0));
    assert_eq!(spec(&a, Task::Hopper).unwrap().members(), 200);
    // Halfcheetah without a kind in the name needs --kind.
    a.dataset = Some(PathBuf::from("cheetah.hdf5"));
    let e = format!("{:#}", config(&a, Task::HalfCheetah).unwrap_err());
    assert!(e.contains("--kind"), "{e}");
    a.kind = Some("medium-replay".into());
    assert_eq!(config(&a, Task::HalfCheetah).unwrap().model.horizon, 20);
}

/// A sweep point is the request of `maple train` with the same flags: the sweep file's keys go
/// through `TrainSpec::set`, the flags through clap, and both resolve to one run.
#[test]
fn a_sweep_point_is_the_request_of_the_same_flags() {
    let text = "[base]\nalgo = \"maple\"\nenv = \"hopper\"\ndataset = \"d.hdf5\"\nreduced = true\n\
                rollout_batch = 100\nset = [\"eval_max_steps=50\"]\n[axes]\n\"set.horizon\" = [10]\n\
                \"set.lambda\" = [1.0]\nseed = [0]\n";
    let f = maple_lab::sweep::SweepFile::parse(text, Path::new("sweeps/x.toml")).unwrap();
    let spec = f.points()[0].spec().unwrap();
    let argv: Vec<String> = "--algo maple --dataset d.hdf5 --env hopper --reduced \
         --rollout-batch 100 --seed 0 --set eval_max_steps=50 --set horizon=10 \
         --set lambda=1.0"
        .split_whitespace()
        .map(str::to_string)
        .collect();
    let a = parse_train_args(&argv).unwrap();
    assert_eq!(spec.request().unwrap(), request_of(&a).unwrap());
}

#[test]
fn config_file_and_set_override_loop_settings() {
    let dir = std::env::temp_dir().join(format!("maple-cli-set-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("c.toml");
    std::fs::write(&file, "eval_max_steps = 1000\nlambda = 0.5\n").unwrap();
    let mut a = TrainArgs::resume(dir.clone(), true);
    a.resume = None;
    a.reduced = true;
    a.updates = Some(7);
    a.config = Some(file.clone());
    a.set = vec!["penalty_clip=20".into(), "mlp_hidden = [32, 16]".into(), "lambda=1".into()];
    let c = config(&a, Task::Hopper).unwrap();
    // --reduced's 200-step cap replaced by the file, the flag after it, --set last.
    assert_eq!(
        (c.schedule.eval_max_steps, c.schedule.updates_per_epoch, c.context.rnn_hidden),
        (1000, 7, 64)
    );
    assert_eq!(
        (c.model.penalty_clip, c.model.lambda, c.sac.mlp_hidden.clone()),
        (20.0, 1.0, vec![32, 16])
    );
    let err = |set: &str| {
        let b = TrainArgs { set: vec![set.into()], config: None, ..a.clone() };
        format!("{:#}", config(&b, Task::Hopper).unwrap_err())
    };
    assert!(err("no_such_key=1").contains("unknown setting \"no_such_key\""));
    assert!(err("epochs=\"many\"").contains("invalid setting"));
    assert!(err("epochs").contains("expected KEY=VALUE"));
    std::fs::write(&file, "horizon = [\n").unwrap();
    let e = format!("{:#}", config(&a, Task::Hopper).unwrap_err());
    assert!(e.contains("parsing --config"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn train_maple_and_mopo_smoke_on_collected_hopper_data() {
    let dir = std::env::temp_dir().join(format!("maple-cli-train-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let data = dir.join("hopper-random-v2.hdf5");
    crate::cmd_eval::tests::tiny_dataset(&data);
    let out = dir.join("run");
    let args = TrainArgs {
        algo: Algo::Maple,
        dataset: Some(data),
        env: Some("hopper".into()),
        preset: PresetArg::Paper,
        reduced: true,
        epochs: Some(2),
        updates: Some(20),
        rollout_batch: Some(200),
        eval_episodes: Some(2),
        eval_every: None,
        checkpoint_every: None,
        models: Some(3),
        maple_200: false,
        kind: None,
        dynamics_max_epochs: Some(2),
        seed: 1,
        dynamics_seed: None,
        out: Some(out.clone()),
        config: None,
        set: Vec::new(),
        resume: None,
        until_epoch: None,
        ensemble_store: None,
        quiet: true,
    };
    run(&args).unwrap();
    let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    println!("{csv}");
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 3, "{csv}");
    assert!(lines[0].starts_with("epoch,updates,") && lines[0].contains("eval/normalized_score"));
    assert!(lines[0].contains("rollout/penalty_mean") && lines[0].contains("train/qf1_loss"));
    assert!(lines[2].starts_with("1,40,"), "{}", lines[2]);
    for c in ["time/rollout_secs", "time/update_secs", "time/eval_secs"] {
        assert!(lines[0].contains(c), "{c} missing: {}", lines[0]);
    }
    let meta = std::fs::read_to_string(out.join("meta.json")).unwrap();
    assert!(meta.contains("\"status\": \"finished\"") && meta.contains("\"epochs_done\": 2"));
    assert!(out.join("checkpoints/epoch-0002/progress.json").exists());
    let cfg = std::fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(cfg.contains("algo = \"maple\"") && cfg.contains("seed = 1"), "{cfg}");
    assert!(cfg.contains("penalty_clip = 40"), "{cfg}");
    let agent = out.join("checkpoints/agent.safetensors");
    let loaded = maple_agents::context_sac::ContextSac::load(&agent).unwrap();
    assert_eq!(loaded.updates(), 40);
    assert!(out.join("checkpoints/agent.json").exists());
    assert!(out.join("dynamics/ensemble.safetensors").exists());
    // The same run again (the ensemble copied in, so it is loaded) gives the same metrics
    // except the wall times.
    let reuse = |to: &std::path::Path| {
        std::fs::create_dir_all(to.join("dynamics")).unwrap();
        for f in ["ensemble.safetensors", "fit_report.json", "config.json"] {
            let _ = std::fs::copy(out.join("dynamics").join(f), to.join("dynamics").join(f));
        }
    };
    let no_time = |csv: &str| -> Vec<String> {
        let keep: Vec<bool> =
            csv.lines().next().unwrap().split(',').map(|c| !c.starts_with("time/")).collect();
        csv.lines()
            .map(|l| {
                let v: Vec<&str> = l.split(',').zip(&keep).filter(|x| *x.1).map(|x| x.0).collect();
                v.join(",")
            })
            .collect()
    };
    let again_out = dir.join("again");
    reuse(&again_out);
    run(&TrainArgs { out: Some(again_out.clone()), ..args.clone() }).unwrap();
    let again = std::fs::read_to_string(again_out.join("metrics.csv")).unwrap();
    assert_eq!(no_time(&again), no_time(&csv));
    // MOPO on the same data and ensemble.
    let mopo_out = dir.join("mopo");
    reuse(&mopo_out);
    let mopo = TrainArgs { algo: Algo::Mopo, out: Some(mopo_out.clone()), ..args.clone() };
    run(&mopo).unwrap();
    let csv = std::fs::read_to_string(mopo_out.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    let cfg = std::fs::read_to_string(mopo_out.join("config.toml")).unwrap();
    assert!(cfg.contains("algo = \"mopo\""), "{cfg}");
    assert!(cfg.contains("horizon = 5") && cfg.contains("termination = \"mopo\""), "{cfg}");
    let sac = maple_agents::sac::Sac::load(&mopo_out.join("checkpoints/agent.safetensors"));
    assert_eq!(sac.unwrap().updates(), 40);
    // MOPO-loose (MAPLE's constants) and offline SAC (no ensemble is fitted).
    for algo in [Algo::MopoLoose, Algo::SacOffline] {
        let o = dir.join(algo.name());
        if algo == Algo::MopoLoose {
            reuse(&o);
        }
        run(&TrainArgs { algo, out: Some(o.clone()), ..args.clone() }).unwrap();
        let cfg = std::fs::read_to_string(o.join("config.toml")).unwrap();
        assert!(cfg.contains(&format!("algo = \"{}\"", algo.name())), "{cfg}");
        let csv = std::fs::read_to_string(o.join("metrics.csv")).unwrap();
        assert_eq!(csv.lines().count(), 3, "{csv}");
        let sac = maple_agents::sac::Sac::load(&o.join("checkpoints/agent.safetensors"));
        assert_eq!(sac.unwrap().updates(), 40);
        assert_eq!(o.join("dynamics").exists(), algo == Algo::MopoLoose);
    }
    // MOPO needs a dataset kind it has a row for.
    let e = run(&TrainArgs { kind: Some("expert".into()), ..mopo.clone() }).unwrap_err();
    assert!(e.to_string().contains("unknown --kind"), "{e}");
    // --resume after a kill: a 3-epoch run killed after its epoch-2 checkpoint (simulated
    // by deleting what came later), resumed, ends like the uninterrupted run.
    let three = TrainArgs { epochs: Some(3), checkpoint_every: Some(1), ..args.clone() };
    let straight = dir.join("straight");
    reuse(&straight);
    run(&TrainArgs { out: Some(straight.clone()), ..three.clone() }).unwrap();
    // --resume of a finished run trains nothing.
    let finished = std::fs::read_to_string(straight.join("meta.json")).unwrap();
    run(&TrainArgs::resume(straight.clone(), true)).unwrap();
    assert_eq!(std::fs::read_to_string(straight.join("meta.json")).unwrap(), finished);
    let killed = dir.join("killed");
    reuse(&killed);
    run(&TrainArgs { out: Some(killed.clone()), ..three.clone() }).unwrap();
    let ck = killed.join("checkpoints");
    std::fs::remove_dir_all(ck.join("epoch-0003")).unwrap();
    std::fs::remove_file(ck.join("agent.safetensors")).unwrap();
    std::fs::write(killed.join("metrics.csv"), "truncated").unwrap();
    // meta.json as a kill during epoch 3 leaves it: running, 2 epochs done.
    let meta = std::fs::read_to_string(killed.join("meta.json")).unwrap();
    let meta = meta.replace("\"status\": \"finished\"", "\"status\": \"running\"");
    let meta = meta.replace("\"epochs_done\": 3", "\"epochs_done\": 2");
    assert!(meta.contains("\"running\"") && meta.contains("\"epochs_done\": 2"), "{meta}");
    std::fs::write(killed.join("meta.json"), meta).unwrap();
    // A kill during the next checkpoint's write leaves a partial folder: removed on resume.
    std::fs::create_dir_all(ck.join(".epoch-0003.tmp")).unwrap();
    run(&TrainArgs::resume(killed.clone(), true)).unwrap();
    assert!(!ck.join(".epoch-0003.tmp").exists());
    let a = std::fs::read_to_string(straight.join("metrics.csv")).unwrap();
    let b = std::fs::read_to_string(killed.join("metrics.csv")).unwrap();
    assert_eq!(no_time(&a), no_time(&b));
    let params = |d: &std::path::Path| {
        maple_agents::context_sac::ContextSac::load(&d.join("checkpoints/agent.safetensors"))
            .unwrap()
            .checkpoint()
            .tensors
    };
    assert_eq!(params(&straight), params(&killed));
    let meta = std::fs::read_to_string(killed.join("meta.json")).unwrap();
    assert!(meta.contains("\"resumes\": 1") && meta.contains("\"finished\""), "{meta}");
    let m: maple_train::run::Meta = serde_json::from_str(&meta).unwrap();
    assert_eq!(m.git_revision, maple_train::run::identity::GIT_REVISION);
    assert!(m.finished_at.is_some_and(|t| t >= m.started_at) && !m.machine.is_empty());
    // The same command again, without --resume: a killed run is resumed (to the same
    // result), a finished one is left alone, a different one is refused before any compute.
    std::fs::remove_dir_all(ck.join("epoch-0003")).unwrap();
    std::fs::remove_file(ck.join("agent.safetensors")).unwrap();
    std::fs::write(killed.join("meta.json"), meta.replace("\"finished\"", "\"running\"")).unwrap();
    run(&TrainArgs { out: Some(killed.clone()), ..three.clone() }).unwrap();
    assert_eq!(params(&straight), params(&killed));
    let meta = std::fs::read_to_string(killed.join("meta.json")).unwrap();
    assert!(meta.contains("\"resumes\": 2") && meta.contains("\"finished\""), "{meta}");
    run(&TrainArgs { out: Some(killed.clone()), ..three.clone() }).unwrap();
    assert_eq!(std::fs::read_to_string(killed.join("meta.json")).unwrap(), meta);
    let four = TrainArgs { epochs: Some(4), out: Some(killed.clone()), ..three.clone() };
    let e = format!("{:#}", run(&four).unwrap_err());
    assert!(e.contains("already holds a different run (settings.epochs differs)"), "{e}");
    assert_eq!(std::fs::read_to_string(killed.join("meta.json")).unwrap(), meta);
    // --until-epoch: budget stages of one run. It stops after 2 of 3 epochs (resumable,
    // same identity), the same stage again trains nothing, the next ends like the
    // uninterrupted run.
    let staged = dir.join("staged");
    reuse(&staged);
    let stage = |u: Option<usize>| TrainArgs {
        out: Some(staged.clone()),
        until_epoch: u,
        ensemble_store: None,
        ..three.clone()
    };
    run(&stage(Some(2))).unwrap();
    let meta = std::fs::read_to_string(staged.join("meta.json")).unwrap();
    assert!(meta.contains("\"status\": \"stopped\"") && meta.contains("\"epochs_done\": 2"));
    run(&stage(Some(2))).unwrap();
    assert_eq!(std::fs::read_to_string(staged.join("meta.json")).unwrap(), meta);
    run(&stage(Some(5))).unwrap();
    assert_eq!(params(&straight), params(&staged));
    let meta = std::fs::read_to_string(staged.join("meta.json")).unwrap();
    assert!(meta.contains("\"status\": \"finished\""), "{meta}");
    // Without --out: runs/<algo>-<dataset>-s<seed>-<hash>, one per setting.
    let p = plan_of(&TrainArgs { out: None, ..three.clone() }).unwrap();
    let id = p.out.strip_prefix("runs").unwrap().to_string_lossy().to_string();
    assert!(id.starts_with("maple-hopper-random-v2-s"), "{id}");
    let p4 = plan_of(&TrainArgs { out: None, epochs: Some(4), ..three.clone() }).unwrap();
    assert_ne!(p.out, p4.out);
    // --resume takes every setting from config.toml: other flags are refused.
    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: TrainArgs,
    }
    use clap::{CommandFactory, Parser};
    Cli::command().debug_assert();
    assert!(Cli::try_parse_from(["maple", "--resume", "runs/R"]).is_ok());
    let e = Cli::try_parse_from(["maple", "--resume", "runs/R", "--epochs", "5"]);
    assert!(e.is_err_and(|e| e.to_string().contains("cannot be used with")));
    assert!(Cli::try_parse_from(["maple", "--env", "hopper"]).is_err());
    let e = run(&TrainArgs::resume(dir.join("nothing"), true)).unwrap_err();
    assert!(format!("{e:#}").contains("config.toml"), "{e:#}");
    // Bad inputs are refused with a clear message.
    let bad = TrainArgs { env: Some("ant".into()), ..args };
    let e = run(&bad).unwrap_err().to_string();
    assert!(e.contains("unknown --env"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

mod sanity {
    use crate::cmd_collect;
    use crate::cmd_train::*;

    /// With a fitted ensemble (60 epochs on 3000 random hopper steps, ~90 s, hence ignored),
    /// imagined hopper trajectories mostly survive the 10 steps (measured: mean length 9.0,
    /// 24 % terminated, raw model reward ≈ 1 like the data's).
    #[test]
    #[ignore = "about 90 s: run with --ignored"]
    fn fitted_model_rollouts_do_not_all_terminate() {
        let dir = std::env::temp_dir().join(format!("maple-cli-train-s-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let data = dir.join("hopper-random-v2.hdf5");
        let mut c = cmd_collect::quickstart_args(data.clone());
        c.kind = Some(cmd_collect::Kind::Random);
        c.steps = 3000;
        c.seed = 5;
        c.train_steps = 400;
        cmd_collect::run(&c).unwrap();
        let out = dir.join("run");
        let args = TrainArgs {
            algo: Algo::Maple,
            dataset: Some(data),
            env: Some("hopper".into()),
            preset: PresetArg::Paper,
            reduced: true,
            epochs: Some(1),
            updates: Some(5),
            rollout_batch: Some(500),
            eval_episodes: Some(0),
            eval_every: None,
            checkpoint_every: None,
            models: Some(5),
            maple_200: false,
            kind: None,
            dynamics_max_epochs: Some(60),
            seed: 1,
            dynamics_seed: None,
            out: Some(out.clone()),
            config: None,
            set: Vec::new(),
            resume: None,
            until_epoch: None,
            ensemble_store: None,
            quiet: false,
        };
        let t0 = std::time::Instant::now();
        run(&args).unwrap();
        let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
        println!("{csv}\n{:.1} s", t0.elapsed().as_secs_f64());
        let row: Vec<f64> =
            csv.lines().nth(1).unwrap().split(',').map(|x| x.parse().unwrap()).collect();
        // Columns 8 and 9: rollout/terminated_frac, rollout/mean_length.
        assert!(row[8] < 0.6 && row[9] > 5.0, "terminated_frac {}, mean length {}", row[8], row[9]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
