use super::*;

#[test]
fn defaults_are_the_official_constants_and_valid() {
    let c = DynamicsConfig::default();
    c.validate().unwrap();
    assert_eq!((c.members, c.elites, c.hidden_units, c.hidden_layers), (20, 14, 200, 4));
    assert_eq!(c.hidden_decay, vec![2.5e-5, 5e-5, 7.5e-5, 7.5e-5]);
    assert_eq!((c.mean_decay, c.logvar_decay), (1e-4, 1e-4));
    assert_eq!((c.max_logvar_init, c.min_logvar_init, c.logvar_bound_reg), (0.5, -10.0, 0.01));
    assert_eq!(c.optimizer, AdamConfig::torch_adam(1e-3));
    assert_eq!(c.holdout_size(2_000_000), 1000);
    assert_eq!(c.holdout_size(3000), 600);
    assert_eq!((default_elites(200), default_elites(50)), (142, 35));
    assert_eq!(DynamicsConfig::mopo().improvement_threshold, 0.01);
    // The config round-trips through JSON (it is stored in checkpoints).
    let j = serde_json::to_string(&c).unwrap();
    assert_eq!(serde_json::from_str::<DynamicsConfig>(&j).unwrap(), c);
}

#[test]
fn validate_names_the_field() {
    let cases: Vec<(DynamicsConfig, &str)> = vec![
        (DynamicsConfig { elites: 21, ..Default::default() }, "elites"),
        (DynamicsConfig { members: 0, ..Default::default() }, "members"),
        (DynamicsConfig { hidden_decay: vec![1e-4], ..Default::default() }, "hidden_decay"),
        (DynamicsConfig { batch_size: 0, ..Default::default() }, "batch_size"),
        (DynamicsConfig { holdout_rows: Some(0), ..Default::default() }, "holdout_rows"),
        (DynamicsConfig { max_logvar_init: -20.0, ..Default::default() }, "max_logvar_init"),
        (DynamicsConfig { max_epochs: Some(0), ..Default::default() }, "max_epochs"),
        (DynamicsConfig { mean_decay: f32::NAN, ..Default::default() }, "mean_decay"),
        (
            DynamicsConfig { optimizer: AdamConfig::torch_adam(-1.0), ..Default::default() },
            "optimizer.lr",
        ),
    ];
    for (c, field) in cases {
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains(&format!("`{field}`")), "{field}: {e}");
    }
}
