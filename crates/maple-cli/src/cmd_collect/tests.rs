use super::*;

fn args(kind: Kind, out: PathBuf) -> CollectArgs {
    CollectArgs {
        env: "hopper".into(),
        kind: Some(kind),
        policy: None,
        expert_policy: None,
        steps: 1500,
        out,
        seed: 3,
        train_steps: 400,
        medium_return: Some(-1e9),
        eval_every: 200,
        start_steps: 200,
        gym_version: "v4".into(),
        gzip: None,
        hidden: vec![256, 256],
        batch_size: 256,
        update_every: 1,
        checkpoint_every: 0,
    }
}

fn read(p: &Path) -> Dataset {
    maple_data::read_d4rl(p, &maple_data::ReadOptions::default()).unwrap()
}

#[test]
fn collect_random_is_deterministic_and_d4rl_shaped() {
    let dir = std::env::temp_dir().join(format!("maple-collect-{}", std::process::id()));
    let (a, b) = (dir.join("a/hopper-random.hdf5"), dir.join("b/hopper-random.hdf5"));
    run(&args(Kind::Random, a.clone())).unwrap();
    run(&args(Kind::Random, b.clone())).unwrap();
    let (da, db) = (read(&a), read(&b));
    assert_eq!(da.len(), 1500);
    assert_eq!(da.observations(), db.observations());
    assert_eq!(da.actions(), db.actions());
    assert_eq!(da.rewards(), db.rewards());
    let keys: Vec<&str> = da.infos().iter().map(|i| i.key.as_str()).collect();
    assert_eq!(keys, ["qpos", "qvel", "action_log_probs"]);
    assert!(da.metadata().iter().any(|m| m.key == "policy/fc0/weight"));
    assert!(*da.timeouts().last().unwrap() || *da.terminals().last().unwrap());
    // The recorded qpos reproduces the observation: obs = qpos[1:] ++ clip(qvel).
    let q = match &da.infos()[0].data {
        Column::F64(v) => v.clone(),
        other => panic!("{other:?}"),
    };
    for r in [0, 700, 1499] {
        for j in 0..5 {
            assert_eq!(da.observations()[r * 11 + j], q[r * 6 + j + 1] as f32);
        }
    }
    assert!(a.with_file_name("hopper-random.policies/random.safetensors").exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// The quickstart recipe (`quickstart_args`: full replay of a small SAC run) at a tiny
/// budget: two runs with one seed write identical files, another seed does not.
#[test]
fn quickstart_recipe_is_deterministic_for_a_seed() {
    let dir = std::env::temp_dir().join(format!("maple-collect-qs-{}", std::process::id()));
    let tiny = |out: PathBuf, seed: u64| {
        let mut a = quickstart_args(out);
        a.train_steps = 600;
        a.start_steps = 200;
        a.eval_every = 300;
        a.seed = seed;
        a
    };
    let (a, b, c) = (dir.join("a/q.hdf5"), dir.join("b/q.hdf5"), dir.join("c/q.hdf5"));
    run(&tiny(a.clone(), 0)).unwrap();
    run(&tiny(b.clone(), 0)).unwrap();
    run(&tiny(c.clone(), 1)).unwrap();
    let (da, db, dc) = (read(&a), read(&b), read(&c));
    assert_eq!(da.len(), 600);
    assert_eq!(da.observations(), db.observations());
    assert_eq!(da.actions(), db.actions());
    assert_eq!(da.rewards(), db.rewards());
    assert_eq!(da.terminals(), db.terminals());
    assert_ne!(da.actions(), dc.actions());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn collect_medium_replay_and_medium_expert_from_one_short_training() {
    let dir = std::env::temp_dir().join(format!("maple-collect-me-{}", std::process::id()));
    let out = dir.join("hopper-me.hdf5");
    run(&args(Kind::MediumExpert, out.clone())).unwrap();
    let me = read(&out);
    assert_eq!(me.len(), 3000);
    let pol = policy_dir(&out);
    for f in [
        "medium.safetensors",
        "best.safetensors",
        "final.safetensors",
        "curve.csv",
        "medium-replay.hdf5",
    ] {
        assert!(pol.join(f).exists(), "{f}");
    }
    // The medium level (−1e9) is reached at the first evaluation, step 200.
    assert_eq!(read(&pol.join("medium-replay.hdf5")).len(), 200);
    // Rolling the saved medium policy out again gives the first half of the file.
    let mut a = args(Kind::Medium, dir.join("again.hdf5"));
    a.policy = Some(pol.join("medium.safetensors").to_string_lossy().into_owned());
    run(&a).unwrap();
    let again = read(&dir.join("again.hdf5"));
    assert_eq!(again.observations(), &me.observations()[..1500 * 11]);
    std::fs::remove_dir_all(&dir).ok();
}

/// A collection stopped after its checkpoints (here: medium-replay stops at the medium
/// policy, after the checkpoints of steps 200 and 400 and without a final one) continues
/// from the newest checkpoint when run again, and writes the same bytes as a run without
/// checkpoints; a different seed in the same folder is refused.
#[test]
fn collect_resumes_from_its_checkpoint_to_the_same_file() {
    let dir = std::env::temp_dir().join(format!("maple-collect-rs-{}", std::process::id()));
    let tiny = |out: PathBuf, every: usize| {
        let mut a = args(Kind::MediumReplay, out);
        a.train_steps = 900;
        a.eval_every = 300;
        a.start_steps = 100;
        a.hidden = vec![32, 32];
        a.batch_size = 32;
        a.checkpoint_every = every;
        a.medium_return = Some(f64::MIN);
        a.eval_every = 500;
        a
    };
    let (a, b) = (dir.join("a/h.hdf5"), dir.join("b/h.hdf5"));
    run(&tiny(a.clone(), 0)).unwrap();
    run(&tiny(b.clone(), 200)).unwrap();
    let state = policy_dir(&b).join("train/state");
    assert!(state.join("progress.safetensors").exists());
    run(&tiny(b.clone(), 200)).unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_eq!(read(&a).len(), 500);
    let mut other = tiny(b.clone(), 200);
    other.seed = 4;
    let err = run(&other).unwrap_err();
    assert!(format!("{err:#}").contains("different training run"), "{err:#}");
    std::fs::remove_dir_all(&dir).ok();
}
