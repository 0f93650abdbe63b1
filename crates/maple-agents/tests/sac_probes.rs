//! SAC against the probe environments (`maple_env::probe`), whose Q functions are known: each
//! test trains online for a few thousand steps and checks the learnt critics (and, for the
//! action probe, the policy) against the analytic answer. Also: determinism and save/load.

use maple_agents::sac::{Batch, ReplayBuffer, Sac, SacConfig};
use maple_core::Rng;
use maple_env::probe::{Probe, ProbeKind};
use maple_env::{Action, Env};

fn small_config() -> SacConfig {
    let mut cfg = SacConfig::new(1, 1);
    cfg.hidden = vec![32, 32];
    cfg.batch_size = 64;
    cfg.actor_lr = 1e-3;
    cfg.critic_lr = 1e-3;
    cfg.alpha_lr = 1e-3;
    cfg
}

/// Trains on `kind` for `steps` environment steps, one update per step after 200 random steps.
fn train(kind: ProbeKind, cfg: SacConfig, steps: usize, seed: u64) -> Sac {
    let mut rng = Rng::new(seed);
    let mut sac = Sac::new(cfg.clone(), &mut rng).unwrap();
    let mut env = Probe::new(kind);
    let mut buf = ReplayBuffer::new(steps, 1, 1);
    let mut batch = Batch::new(cfg.batch_size, 1, 1);
    let mut obs = env.reset(&mut rng);
    for t in 0..steps {
        let a = if t < 200 {
            vec![rng.uniform_range(-1.0, 1.0)]
        } else {
            sac.act(&obs, 1, false, &mut rng).0
        };
        let s = env.step(Action::Continuous(&a)).unwrap();
        buf.push(&obs, &a, s.reward as f32, &s.obs, s.terminated);
        obs = if s.done() { env.reset(&mut rng) } else { s.obs };
        if t >= 200 {
            buf.sample(cfg.batch_size, &mut rng, &mut batch);
            sac.update(&batch, &mut rng);
        }
    }
    sac
}

fn q(sac: &Sac, s: f32, a: f32) -> (f32, f32) {
    let (q1, q2) = sac.q_values(&[s], &[a], 1);
    (q1[0], q2[0])
}

fn assert_q(sac: &Sac, s: f32, a: f32, want: f32, tol: f32) {
    let (q1, q2) = q(sac, s, a);
    assert!(
        (q1 - want).abs() < tol && (q2 - want).abs() < tol,
        "Q({s}, {a}) = ({q1}, {q2}), want {want} ± {tol}"
    );
}

#[test]
fn probe_constant_reward_value_is_one() {
    let sac = train(ProbeKind::ConstantReward, small_config(), 1500, 0);
    for a in [-0.8, 0.0, 0.8] {
        assert_q(&sac, 0.0, a, 1.0, 0.1);
    }
}

#[test]
fn probe_observation_reward_value_follows_the_observation() {
    let sac = train(ProbeKind::ObservationReward, small_config(), 2000, 1);
    for a in [-0.5, 0.5] {
        assert_q(&sac, -1.0, a, -1.0, 0.15);
        assert_q(&sac, 1.0, a, 1.0, 0.15);
    }
}

#[test]
fn probe_two_step_discounting_bootstraps_gamma() {
    // A tiny fixed temperature so the soft value is the plain discounted return: Q(0) = γ.
    let mut cfg = small_config();
    cfg.gamma = 0.9;
    cfg.auto_alpha = false;
    cfg.init_alpha = 1e-3;
    let sac = train(ProbeKind::TwoStepDiscount, cfg, 3000, 2);
    for a in [-0.5, 0.5] {
        assert_q(&sac, 1.0, a, 1.0, 0.1);
        assert_q(&sac, 0.0, a, 0.9, 0.1);
    }
}

#[test]
fn probe_action_reward_learns_the_best_action() {
    let sac = train(ProbeKind::ActionReward, small_config(), 2500, 3);
    let (a, _) = sac.act(&[0.0], 1, true, &mut Rng::new(0));
    assert!(a[0] > 0.8, "deterministic action {} should approach the optimum 1", a[0]);
    for x in [0.3, 0.7, 0.95] {
        assert_q(&sac, 0.0, x, x, 0.2);
    }
    assert!(q(&sac, 0.0, 0.9).0 > q(&sac, 0.0, 0.1).0);
}

#[test]
fn same_seed_same_agent_and_save_load_round_trip() {
    let a = train(ProbeKind::ConstantReward, small_config(), 400, 7);
    let b = train(ProbeKind::ConstantReward, small_config(), 400, 7);
    assert_eq!(a.actor_params().data, b.actor_params().data);
    assert_eq!(q(&a, 0.0, 0.3), q(&b, 0.0, 0.3));
    let dir = std::env::temp_dir().join(format!("maple-sac-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("sac.safetensors");
    a.save(&path).unwrap();
    let c = Sac::load(&path).unwrap();
    assert_eq!(c.actor_params().data, a.actor_params().data);
    assert_eq!(q(&c, 0.0, 0.3), q(&a, 0.0, 0.3));
    assert_eq!(c.alpha(), a.alpha());
    assert_eq!(c.config(), a.config());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn invalid_config_is_rejected_before_building() {
    let mut cfg = small_config();
    cfg.tau = 0.0;
    assert!(Sac::new(cfg, &mut Rng::new(0)).is_err());
    let mut cfg = small_config();
    cfg.hidden = vec![];
    assert!(Sac::new(cfg, &mut Rng::new(0)).is_err());
}
