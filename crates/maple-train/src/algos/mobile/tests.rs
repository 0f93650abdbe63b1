use maple_agents::sac::{Batch, Sac, SacConfig};
use maple_core::Rng;

use super::BellmanPenalty;
use crate::rollout::tests::tiny_ensemble;

fn agent() -> Sac {
    let mut c = SacConfig::new(2, 1);
    (c.hidden, c.batch_size) = (vec![8], 6);
    Sac::new(c, &mut Rng::new(3)).unwrap()
}

#[test]
fn the_spread_is_the_bessel_std_over_elites_of_the_per_elite_means() {
    let agent = agent();
    let mut p = BellmanPenalty::new(&agent, 1.0, 2, 3, 1);
    // One row, three elites, two samples each: means 2, 2, 5 → mean 3,
    // variance ((2−3)² + (2−3)² + (5−3)²) / (3 − 1) = 3, std √3.
    p.q.copy_from_slice(&[1.0, 3.0, 2.0, 2.0, 6.0, 4.0]);
    assert!((p.spread(3, 1, 0) - 3f32.sqrt()).abs() < 1e-6);
    // A single elite has no spread.
    assert_eq!(p.spread(1, 1, 0), 0.0);
}

#[test]
fn the_penalty_lowers_model_rewards_only_and_is_reproducible() {
    let (t, ens) = tiny_ensemble();
    let agent = agent();
    let mut batch = Batch::new(6, 2, 1);
    batch.obs.copy_from_slice(&t.observations[..12]);
    batch.act.copy_from_slice(&t.actions[..6]);
    batch.rew.copy_from_slice(&t.rewards[..6]);
    let run = |beta: f32, seed: u64| {
        let mut b = batch.clone();
        let mut p = BellmanPenalty::new(&agent, beta, 4, ens.elites().len(), 6);
        let u = p.apply(&agent, &ens, &mut b, 2, &mut Rng::new(seed)).unwrap();
        (b.rew, u)
    };
    let (rew, u) = run(0.5, 7);
    // Real rows (the first two) keep their rewards; model rows lose β·u_r, u_r > 0 (two
    // elites that differ), and the mean u is what they lost over β.
    assert_eq!(&rew[..2], &batch.rew[..2]);
    let lost: Vec<f32> = (2..6).map(|r| (batch.rew[r] - rew[r]) / 0.5).collect();
    assert!(lost.iter().all(|&x| x > 0.0 && x.is_finite()), "{lost:?}");
    let mean = lost.iter().sum::<f32>() / 4.0;
    assert!((mean - u).abs() < 1e-4 * u.max(1.0), "{mean} vs {u}");
    // The same seed gives the same bits; another seed other samples; β = 0 changes nothing.
    assert_eq!(run(0.5, 7).0, rew);
    assert_ne!(run(0.5, 8).0, rew);
    assert_eq!(run(0.0, 7).0, batch.rew);
    // A batch of real rows only is left alone.
    let mut b = batch.clone();
    let mut p = BellmanPenalty::new(&agent, 0.5, 4, ens.elites().len(), 6);
    assert_eq!(p.apply(&agent, &ens, &mut b, 6, &mut Rng::new(7)).unwrap(), 0.0);
    assert_eq!(b.rew, batch.rew);
}
