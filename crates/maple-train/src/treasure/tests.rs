use super::*;

/// A short run: the adaptable policy learns to probe (greedy = probe-reduce in all three
/// dynamics) and the conservative policy learns to always go right.
#[test]
fn short_training_run_learns_to_probe() {
    let cfg = TreasureRunConfig { iterations: 150, ..Default::default() };
    let t0 = std::time::Instant::now();
    let res = run(&cfg, &[0], &|| {}).unwrap();
    let s = &res.per_seed[0];
    eprintln!(
        "adaptable {:?} exp {:.2}; conservative {:?}; {:.1?}",
        s.adaptable.greedy.iter().map(|g| g.actions.clone()).collect::<Vec<_>>(),
        s.adaptable.expected_mean_return,
        s.conservative.greedy.iter().map(|g| g.actions.clone()).collect::<Vec<_>>(),
        t0.elapsed()
    );
    assert!(s.adaptable.matches_probe_reduce);
    assert!(s.conservative.always_right);
    assert!(res.summary.theorem1_holds_all_seeds.iter().all(|&h| h));
}

#[test]
fn same_seed_same_result() {
    let cfg = TreasureRunConfig { iterations: 3, episodes_per_iter: 8, ..Default::default() };
    let a = train_policy(&cfg, PolicyKind::Adaptable, &Rng::new(5), &|| {}).unwrap();
    let b = train_policy(&cfg, PolicyKind::Adaptable, &Rng::new(5), &|| {}).unwrap();
    assert_eq!(a.ac.arena.data, b.ac.arena.data);
}

/// The exact expected return of a policy matches a Monte-Carlo estimate from the
/// environment itself (checks the enumeration, the observations and the probabilities).
#[test]
fn exact_expected_return_matches_sampling() {
    let cfg = TreasureRunConfig::default();
    let mut rng = Rng::new(3);
    let ac = ActorCritic::new(
        ActorCriticConfig { actor_head_scale: 3.0, ..cfg.adaptable.clone() },
        &mut rng,
    )
    .unwrap();
    for d in Dynamics::ALL {
        let exact = expected_return(&ac, &cfg.env, d);
        let env_cfg = cfg.env;
        let mut total = 0.0;
        let n = 4000;
        let mut sampler = Rng::new(11);
        for _ in 0..n {
            let mut env = TreasureExplorer::new(env_cfg, d.into());
            let mut obs = env.reset(&mut sampler);
            let mut st = ac.initial_state(1);
            let mut sc = ac.act_scratch(1);
            loop {
                ac.act(&obs, 1, &mut st, &mut sc);
                let a = sc.head.sample(0, &mut sampler);
                let s = env.step(Action::Discrete(a)).unwrap();
                total += s.reward;
                obs = s.obs.clone();
                if s.done() {
                    break;
                }
            }
        }
        let mc = total / n as f64;
        // Returns lie in [−5, 50]: a 4000-episode mean has standard error below 0.4.
        assert!((mc - exact).abs() < 1.5, "{d:?}: exact {exact} vs MC {mc}");
    }
}
