use super::*;

fn one_hot_object(obs: &[f32]) -> usize {
    (0..5).find(|&i| obs[3 + i] == 1.0).unwrap()
}

/// Every (dynamics, action): the reward, the observed object, the room, the time feature.
#[test]
fn transitions_and_rewards_for_every_dynamics_and_action() {
    let cfg = TreasureConfig::default();
    let expect = |d: Dynamics, m: Move| -> (usize, f64) {
        match (d, m) {
            (_, Move::Right) => (1, 1.0),
            (Dynamics::Ghost, Move::Up) => (2, -1.0),
            (Dynamics::Nothing, Move::Up) => (3, 0.0),
            (Dynamics::Treasure, Move::Up) => (4, 10.0),
        }
    };
    let mut rng = Rng::new(1);
    for d in Dynamics::ALL {
        for m in Move::ALL {
            let mut env = TreasureExplorer::new(cfg, d.into());
            let o0 = env.reset(&mut rng);
            assert_eq!(o0, vec![1., 0., 0., 1., 0., 0., 0., 0., 0.]);
            for t in 1..=5 {
                let s = env.step(Action::Discrete(m.index())).unwrap();
                let (obj, r) = expect(d, m);
                assert_eq!(s.reward, r, "{d:?} {m:?}");
                assert_eq!(one_hot_object(&s.obs), obj);
                assert_eq!(&s.obs[..3], &[1.0, 0.0, 0.0], "back in the lower-left room");
                assert_eq!(s.obs[8], t as f32 / 5.0);
                assert_eq!(s.terminated, t == 5);
                assert!(!s.truncated);
            }
            assert_eq!(env.step(Action::Discrete(0)), Err(EnvError::NeedsReset));
        }
    }
}

#[test]
fn ghost_reward_and_penalty_are_parameters() {
    let cfg = TreasureConfig { ghost_reward: -10.0, up_penalty: 20.0, ..Default::default() };
    assert_eq!(cfg.transition(Dynamics::Ghost, Move::Up), (Object::Ghost, -30.0));
    assert_eq!(cfg.transition(Dynamics::Treasure, Move::Up), (Object::Treasure, -10.0));
    assert_eq!(cfg.transition(Dynamics::Treasure, Move::Right), (Object::Apple, 1.0));
}

#[test]
fn invalid_actions_are_errors() {
    let mut env = TreasureExplorer::new(TreasureConfig::default(), DynamicsDraw::Uniform);
    env.reset(&mut Rng::new(0));
    assert!(matches!(env.step(Action::Discrete(2)), Err(EnvError::InvalidAction { .. })));
    assert!(matches!(env.step(Action::Continuous(&[0.0])), Err(EnvError::InvalidAction { .. })));
}

#[test]
fn uniform_draw_visits_all_dynamics_deterministically() {
    let mut env = TreasureExplorer::new(TreasureConfig::default(), DynamicsDraw::Uniform);
    let draw = |seed| {
        let mut rng = Rng::new(seed);
        let mut env = env.clone();
        (0..300)
            .map(|_| {
                env.reset(&mut rng);
                env.dynamics()
            })
            .collect::<Vec<_>>()
    };
    let a = draw(3);
    assert_eq!(a, draw(3));
    for d in Dynamics::ALL {
        let n = a.iter().filter(|&&x| x == d).count();
        assert!((70..130).contains(&n), "{d:?}: {n}");
    }
    env.reset(&mut Rng::new(0));
}

#[test]
fn the_treasure_favoured_draw_has_its_frequencies() {
    let draw = DynamicsDraw::TreasureFavoured { percent: 60 };
    let mut env = TreasureExplorer::new(TreasureConfig::default(), draw);
    let mut rng = Rng::new(3);
    let mut counts = [0usize; 3];
    for _ in 0..30_000 {
        env.reset(&mut rng);
        counts[Dynamics::ALL.iter().position(|&d| d == env.dynamics()).unwrap()] += 1;
    }
    // Expected 6000 / 6000 / 18000; 4 standard deviations of a binomial are < 350.
    let [ghost, nothing, treasure] = counts;
    assert!((treasure as i64 - 18_000).abs() < 350, "{counts:?}");
    assert!(
        (ghost as i64 - 6_000).abs() < 350 && (nothing as i64 - 6_000).abs() < 350,
        "{counts:?}"
    );
    let mut none = TreasureExplorer::new(
        TreasureConfig::default(),
        DynamicsDraw::TreasureFavoured { percent: 0 },
    );
    for _ in 0..100 {
        none.reset(&mut rng);
        assert_ne!(none.dynamics(), Dynamics::Treasure);
    }
}
