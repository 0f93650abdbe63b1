use super::*;

#[test]
fn presets_and_validation() {
    let p = RunConfig::paper();
    let m = &p.model;
    assert_eq!((m.penalty_clip, m.model_choice), (40.0, ModelChoice::PerTrajectory));
    assert_eq!((p.schedule.updates_per_epoch, m.rollout_batch, m.horizon), (1000, 50_000, 10));
    assert_eq!(
        (m.lambda, m.model_pool_rows, p.sac.real_ratio, p.context.refresh_every),
        (0.25, 250_000, 0.05, 4)
    );
    assert_eq!(p.schedule.eval_episodes, 10);
    let o = RunConfig::official();
    assert_eq!((o.model.penalty_clip, o.model.model_choice), (20.0, ModelChoice::PerStep));
    assert!(p.validate().is_ok() && o.validate().is_ok());
    assert!(p.clone().reduced().validate().is_ok());
    let field = |edit: &dyn Fn(&mut RunConfig)| {
        let mut c = p.clone();
        edit(&mut c);
        match c.validate() {
            Err(RunError::Config { field, .. }) => field,
            other => panic!("expected a config error, got {other:?}"),
        }
    };
    assert_eq!(field(&|c| c.sac.real_ratio = 1.5), "real_ratio");
    assert_eq!(field(&|c| c.sac.real_ratio = -0.1), "real_ratio");
    assert_eq!(field(&|c| c.model.horizon = 0), "horizon");
    assert_eq!(field(&|c| c.schedule.epochs = 0), "epochs");
    assert_eq!(field(&|c| c.model.penalty_clip = f32::NAN), "penalty_clip");
    assert_eq!(field(&|c| c.sac.mlp_hidden = vec![]), "mlp_hidden");
    assert_eq!(field(&|c| c.model.rollout_batch = 300_000), "rollout_batch");
    let mut c = p.clone();
    c.sac.real_ratio = 2.0;
    let msg = c.validate().unwrap_err().to_string();
    assert!(msg.contains("real_ratio") && msg.contains("[0, 1]"), "{msg}");
}

/// `embed_dim` is written only away from its default (old run ids stay), and can be set.
#[test]
fn embed_dim_is_left_out_at_its_default_and_settable() {
    let c = RunConfig::paper();
    let text = toml::to_string(&c).unwrap();
    assert!(!text.contains("embed_dim"), "{text}");
    let set = crate::config::resolve::with_settings(
        c.clone(),
        &[("embed_dim".into(), toml::Value::Integer(128))],
    )
    .unwrap();
    assert_eq!(set.context.embed_dim, 128);
    let text = toml::to_string(&set).unwrap();
    assert!(text.contains("embed_dim = 128"), "{text}");
    assert_eq!(toml::from_str::<RunConfig>(&text).unwrap(), set);
    let mut zero = c;
    zero.context.embed_dim = 0;
    assert!(zero.validate().is_err());
}

/// The parts serialise as one flat table (the keys of `config.toml` and `--set`), and a
/// table written before the split (the same flat keys) reads back equal.
#[test]
fn the_parts_are_one_flat_table() {
    let c = RunConfig::official();
    let text = toml::to_string(&c).unwrap();
    let table: toml::Table = text.parse().unwrap();
    for key in ["epochs", "horizon", "penalty", "batch_rows", "rnn_hidden", "seed"] {
        assert!(table.contains_key(key), "{key} missing from\n{text}");
    }
    assert!(!table.contains_key("schedule") && !table.contains_key("model"));
    let back: RunConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, c);
}
