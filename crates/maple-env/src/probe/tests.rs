use super::*;

#[test]
fn drift_steps_by_its_formula_and_truncates() {
    let cfg = DriftConfig { max_episode_steps: 3, ..DriftConfig::new(7, 2) };
    let mut env = Drift::new(cfg).unwrap();
    let s0 = env.reset(&mut Rng::new(4));
    assert_eq!(s0, Drift::new(env.config().clone()).unwrap().reset(&mut Rng::new(4)));
    let a = [0.5f32, -2.0]; // the second is clamped to −1
    let r = env.step(Action::Continuous(&a)).unwrap();
    for j in 0..7 {
        let p = if j == 0 { 1.25 } else { 0.0 };
        let want = p + 0.95 * (s0[j] - p) + 0.05 * [0.5f32, -1.0][j % 2];
        assert_eq!(r.obs[j], want, "dim {j}");
    }
    assert_eq!(r.reward, 1.0 + 0.1 * f64::from(s0[5]));
    assert!(!r.done());
    env.step(Action::Continuous(&a)).unwrap();
    let last = env.step(Action::Continuous(&a)).unwrap();
    assert!(last.truncated && !last.terminated);
    assert_eq!(env.step(Action::Continuous(&a)), Err(EnvError::NeedsReset));
}

#[test]
fn drift_refuses_bad_configs_and_actions() {
    for (s, a, t) in [(0, 3, 10), (11, 0, 10), (11, 3, 0)] {
        let cfg = DriftConfig { obs_dim: s, act_dim: a, max_episode_steps: t };
        let e = Drift::new(cfg).unwrap_err().to_string();
        assert!(e.contains("positive"), "{e}");
    }
    let mut env = Drift::new(DriftConfig::new(11, 3)).unwrap();
    env.reset(&mut Rng::new(0));
    for bad in [Action::Continuous(&[0.0, 0.0]), Action::Continuous(&[f32::NAN, 0.0, 0.0])] {
        assert!(matches!(env.step(bad), Err(EnvError::InvalidAction { .. })));
    }
    assert!(matches!(env.step(Action::Discrete(0)), Err(EnvError::InvalidAction { .. })));
}
