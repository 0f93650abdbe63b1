use super::*;
use crate::config::mopo_config;

fn bounds() -> RolloutBounds {
    let b = RolloutBounds::unbounded(11, -1.0, 3.0);
    RolloutBounds { state_min: vec![-100.0; 11], state_max: vec![100.0; 11], ..b }
}

#[test]
fn resolved_configs_round_trip_through_toml() {
    let task = Task::Hopper;
    let cfg = RunConfig::official().reduced();
    let r = ResolvedConfig {
        algo: Algo::Maple,
        task,
        dataset: "x.hdf5".into(),
        mopo_kind: None,
        rollout: Some(cfg.rollout_config(task)),
        agent: AgentConfig::Context(crate::algos::maple::agent_config(&cfg, task, &bounds())),
        settings: cfg.clone(),
        bounds: bounds(),
        env: EnvConfig::mujoco(task),
        dynamics: Some(DynamicsConfig::default()),
    };
    let text = toml::to_string(&r).unwrap();
    assert!(text.starts_with("algo = \"maple\"\ntask = \"hopper\"\n"), "{text}");
    let back: ResolvedConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, r);
    // Q-target clip: [(−1 − 20·0.25)/0.01, 3/0.01].
    let AgentConfig::Context(a) = &r.agent else { unreachable!() };
    let (lo, hi) = a.q_target_bounds.unwrap();
    assert!((lo + 600.0).abs() < 1e-2 && (hi - 300.0).abs() < 1e-2, "{lo} {hi}");
    // MOPO (no clip: f32::MAX survives TOML) and offline SAC (no rollout section).
    let m = mopo_config(&cfg, task, DatasetKind::Medium);
    let r = ResolvedConfig {
        algo: Algo::Mopo,
        mopo_kind: Some(DatasetKind::Medium),
        rollout: Some(m.rollout_config(task)),
        agent: AgentConfig::Plain(crate::algos::sac::agent_config(&m, task)),
        settings: m,
        ..r
    };
    let text = toml::to_string(&r).unwrap();
    assert!(text.contains("algo = \"mopo\"") && text.contains("mopo_kind = \"medium\""));
    assert_eq!(toml::from_str::<ResolvedConfig>(&text).unwrap(), r);
    let r = ResolvedConfig { algo: Algo::SacOffline, rollout: None, mopo_kind: None, ..r };
    let text = toml::to_string(&r).unwrap();
    assert!(!text.contains("[rollout]"), "{text}");
    assert_eq!(toml::from_str::<ResolvedConfig>(&text).unwrap(), r);
    // A config.toml written before the config's split into parts (table `[maple]`) reads
    // equal.
    let old = text.replace("[settings", "[maple");
    assert!(old.contains("[maple]"), "{old}");
    assert_eq!(toml::from_str::<ResolvedConfig>(&old).unwrap(), r);
}
