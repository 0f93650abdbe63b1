use super::*;
use toml::Value;

fn spec() -> TrainSpec {
    TrainSpec::new(Algo::Maple, Task::Hopper, "data/hopper-medium-v2.hdf5")
}

#[test]
fn every_key_sets_its_field_hyphens_and_underscores_alike() {
    let cfg = std::env::temp_dir().join(format!("maple-keys-{}.toml", std::process::id()));
    std::fs::write(&cfg, "horizon = 7\n").unwrap();
    let mut s = spec();
    let set = |s: &mut TrainSpec, k: &str, v: Value| s.set(k, &v).unwrap();
    set(&mut s, "algo", "mopo".into());
    set(&mut s, "env", "walker2d".into());
    set(&mut s, "dataset", "d/walker2d-random.hdf5".into());
    set(&mut s, "preset", "official".into());
    set(&mut s, "maple_200", true.into());
    set(&mut s, "kind", "medium-replay".into());
    set(&mut s, "reduced", true.into());
    for (i, k) in
        ["epochs", "updates", "rollout-batch", "eval_episodes", "eval-every", "checkpoint_every"]
            .iter()
            .enumerate()
    {
        set(&mut s, k, Value::Integer(i as i64 + 1));
    }
    set(&mut s, "models", Value::Integer(9));
    set(&mut s, "dynamics-max-epochs", Value::Integer(4));
    set(&mut s, "seed", Value::Integer(5));
    set(&mut s, "dynamics_seed", Value::Integer(6));
    set(&mut s, "config", cfg.to_string_lossy().as_ref().into());
    set(&mut s, "set.lambda", Value::Float(0.5));
    set(&mut s, "set", Value::Array(vec!["eval_max_steps=20".into(), "horizon=3".into()]));
    std::fs::remove_file(&cfg).unwrap();
    assert_eq!((s.algo, s.task), (Algo::Mopo, Task::Walker2d));
    assert_eq!(s.dataset, PathBuf::from("d/walker2d-random.hdf5"));
    assert_eq!(
        (s.preset, s.scale, s.kind),
        (Preset::Official, Scale::Maple200, Some(DatasetKind::MediumReplay))
    );
    assert!(s.reduced);
    let f = &s.flags;
    let flags =
        [f.epochs, f.updates, f.rollout_batch, f.eval_episodes, f.eval_every, f.checkpoint_every];
    assert_eq!(flags, [1, 2, 3, 4, 5, 6].map(Some));
    assert_eq!(
        (s.models, s.dynamics_max_epochs, s.seed, s.dynamics_seed),
        (Some(9), Some(4), 5, Some(6))
    );
    assert_eq!(s.file, vec![("horizon".to_string(), Value::Integer(7))]);
    let o: Vec<(&str, String)> =
        s.overrides.iter().map(|(k, v)| (k.as_str(), v.to_string())).collect();
    assert_eq!(
        o,
        [("lambda", "0.5".into()), ("eval_max_steps", "20".into()), ("horizon", "3".into())]
    );
    // Every listed key is one `set` takes; `set.KEY` too; others are not.
    assert!(
        TrainSpec::KEYS
            .iter()
            .all(|k| TrainSpec::is_key(k) && TrainSpec::is_key(&k.replace('-', "_")))
    );
    assert!(TrainSpec::is_key("set.horizon") && !TrainSpec::is_key("rnn_hidden"));
    // A table of settings for `set`, nested tables as dotted keys.
    let mut t = spec();
    let table: Value =
        toml::from_str::<toml::Table>("penalty = { members = \"all\" }").unwrap().into();
    t.set("set", &table).unwrap();
    assert_eq!(t.overrides, vec![("penalty.members".to_string(), Value::from("all"))]);
}

#[test]
fn a_bad_key_or_value_is_an_error_naming_it() {
    let cases: [(&str, Value, &str); 11] = [
        ("algo", "ppo".into(), "unknown algo \"ppo\""),
        ("env", "ant".into(), "unknown env"),
        ("preset", "fast".into(), "unknown preset"),
        ("kind", "expert".into(), "unknown kind"),
        ("epochs", Value::Integer(-1), "epochs must be a non-negative int, got -1"),
        ("epochs", "2".into(), "epochs must be a non-negative int, got \"2\""),
        ("reduced", Value::Integer(1), "reduced must be a bool"),
        ("seed", Value::Float(1.5), "seed must be a non-negative int"),
        ("set", Value::Array(vec!["nokey".into()]), "KEY=VALUE"),
        ("set", Value::Array(vec![Value::Integer(3)]), "`set` holds `KEY=VALUE` strings"),
        ("threads", Value::Integer(2), "unknown key `threads`"),
    ];
    for (k, v, want) in cases {
        let e = spec().set(k, &v).unwrap_err().to_string();
        assert!(e.contains(want), "{k} = {v}: {e}");
    }
    let e = spec().set("config", &"/no/such.toml".into()).unwrap_err().to_string();
    assert!(e.contains("config: reading /no/such.toml"), "{e}");
}
