use super::*;
use maple_agents::context_sac::ContextSacConfig;
use maple_agents::sac::SacConfig;

fn context_agent(seed: u64) -> ContextSac {
    let mut c = ContextSacConfig::new(11, 3);
    c.rnn_hidden = 16;
    c.actor_hidden = vec![32, 32];
    c.critic_hidden = vec![32, 32];
    c.batch_rows = 8;
    c.horizon = 4;
    ContextSac::new(c, &mut Rng::new(seed)).unwrap()
}

pub(crate) fn sac_agent(seed: u64) -> Sac {
    let mut c = SacConfig::new(11, 3);
    c.hidden = vec![32, 32];
    c.batch_size = 8;
    Sac::new(c, &mut Rng::new(seed)).unwrap()
}

/// MuJoCo's Hopper where the build has it, else the Hopper-shaped drift probe: the tests
/// that do not need physics run on both.
pub(crate) fn hopper() -> EnvConfig {
    if cfg!(feature = "mujoco") {
        EnvConfig::mujoco(Task::Hopper)
    } else {
        EnvConfig::drift_like(Task::Hopper)
    }
}

fn run(p: Policy<'_>, envs: usize, episodes: usize, seed: u64) -> Episodes {
    let mut venv = hopper().build(envs).unwrap();
    evaluate(p, venv.as_mut(), episodes, 300, &Rng::new(seed)).unwrap()
}

#[test]
fn eval_is_deterministic_for_a_seed_and_both_agent_kinds() {
    let (c, s) = (context_agent(1), sac_agent(2));
    for p in [Policy::from(&c), Policy::from(&s)] {
        let a = run(p, 3, 5, 7);
        let b = run(p, 3, 5, 7);
        assert_eq!(a, b);
        assert_eq!(a.returns.len(), 5);
        assert!(a.returns.iter().all(|r| r.is_finite()) && a.lengths.iter().all(|&l| l > 0));
        // Another seed resets to other initial states, so other returns.
        let other = run(p, 3, 5, 8);
        assert_ne!(a.returns, other.returns);
    }
}

#[test]
fn eval_resets_the_recurrent_state_at_every_episode() {
    // Agent seed 9: its four episodes last 48, 47, 46 and 46 steps.
    let c = context_agent(9);
    // The hidden state does change the action (otherwise this test would prove nothing).
    let obs = vec![0.1f32; 11];
    let last = vec![0.0f32; 3];
    let mut noise = Rng::new(0);
    let (a0, h1) = c.act(&obs, &last, &[0.0], &c.initial_hidden(1), 1, true, &mut noise);
    let (a1, _) = c.act(&obs, &last, &[0.0], &h1, 1, true, &mut noise);
    assert_ne!(a0, a1);
    // Four episodes one after another in one environment (each must restart from zero
    // state) equal the same four side by side, and episode 0 alone equals its batch copy.
    let p = Policy::from(&c);
    let serial = run(p, 1, 4, 11);
    let batch = run(p, 4, 4, 11);
    assert_eq!(serial, batch);
    // (The drift probe's episodes all truncate at 300 steps; MuJoCo's Hopper falls at
    // different steps, which tests the compaction of finished rows too.)
    let uneven = batch.lengths.iter().any(|&l| l != batch.lengths[0]);
    if cfg!(feature = "mujoco") {
        assert!(uneven, "equal lengths do not test compaction: {:?}", batch.lengths);
    }
    let alone = run(p, 1, 1, 11);
    assert_eq!(alone.returns[0], batch.returns[0]);
    assert_eq!(alone.lengths[0], batch.lengths[0]);
    // Two environments for four episodes: the second pair reuses them.
    assert_eq!(run(p, 2, 4, 11), batch);
}

/// An agent whose extractors read the previous reward (`varibad`) is evaluated on the
/// rewards the environment returned: the evaluation equals a hand loop feeding them, and
/// differs from one feeding zeros.
#[test]
fn eval_feeds_the_environments_rewards_to_a_reward_reading_agent() {
    let mut cfg = context_agent(3).config().clone();
    cfg.reward_input = true;
    let c = ContextSac::new(cfg, &mut Rng::new(3)).unwrap();
    let by_hand = |feed_rewards: bool| {
        let mut venv = hopper().build(1).unwrap();
        let mut obs = venv.reset(0, &mut Rng::new(11).fork(0));
        let (mut last, mut last_r, mut h) = (vec![0.0f32; 3], [0.0f32], c.initial_hidden(1));
        let (mut ret, mut noise) = (0.0f64, Rng::new(0));
        for _ in 0..300 {
            let (a, h1) = c.act(&obs, &last, &last_r, &h, 1, true, &mut noise);
            let r = venv.step_some(&[0], &a).unwrap().remove(0);
            ret += r.reward;
            (last, h) = (a, h1);
            last_r[0] = if feed_rewards { r.reward as f32 } else { 0.0 };
            obs = r.obs.clone();
            if r.done() {
                break;
            }
        }
        ret
    };
    let eval = run(Policy::from(&c), 1, 1, 11);
    assert_eq!(eval.returns[0], by_hand(true));
    assert_ne!(eval.returns[0], by_hand(false), "the reward input changes nothing here");
}

#[cfg(feature = "mujoco")]
#[test]
fn eval_perturbed_dynamics_change_the_returns() {
    let c = context_agent(4);
    let nominal = EvalSettings { episodes: 3, max_steps: 300, envs: 3, ..Default::default() };
    let base = evaluate_task(Policy::from(&c), Task::Hopper, &hopper(), &nominal).unwrap();
    let heavy = EvalSettings {
        perturbation: parse_perturbation("gravity=1.5,mass=1.2").unwrap(),
        ..nominal.clone()
    };
    let pert = evaluate_task(Policy::from(&c), Task::Hopper, &hopper(), &heavy).unwrap();
    assert_ne!(base.returns, pert.returns);
    // The score is D4RL's normalisation of the mean return.
    let (lo, hi) = Task::Hopper.d4rl_ref_scores();
    assert!((base.normalized_score - 100.0 * (base.return_mean - lo) / (hi - lo)).abs() < 1e-9);
    // The env's own perturbation is replaced by the settings'.
    let pre = hopper().perturbed(heavy.perturbation).unwrap();
    let again = evaluate_task(Policy::from(&c), Task::Hopper, &pre, &nominal).unwrap();
    assert_eq!(again.returns, base.returns);
    // Scoring one task with another's simulator is refused (HalfCheetah and Walker2d share
    // their widths, so the dims alone would not catch it).
    let cheetah = EnvConfig::mujoco(Task::HalfCheetah);
    let e = evaluate_task(Policy::from(&c), Task::Walker2d, &cheetah, &nominal).unwrap_err();
    assert!(e.to_string().contains("another task"), "{e}");
}

#[test]
fn eval_perturbation_parsing_and_file_names() {
    let p = parse_perturbation("gravity=1.5, friction=0.8,mass=1.2").unwrap();
    assert_eq!((p.gravity, p.friction, p.mass), (1.5, 0.8, 1.2));
    assert_eq!(crate::run::eval_file_name(&p), "eval-gravity1.5-friction0.8-mass1.2.json");
    let g = parse_perturbation("gravity=0.5").unwrap();
    assert_eq!((g.friction, g.mass), (1.0, 1.0));
    assert_eq!(crate::run::eval_file_name(&g), "eval-gravity0.5.json");
    assert_eq!(crate::run::eval_file_name(&Perturbation::default()), "eval.json");
    for bad in ["gravity", "gravity=x", "gravity=-1", "wind=2", "mass=inf"] {
        let e = parse_perturbation(bad).unwrap_err().to_string();
        assert!(e.contains("perturb"), "{bad}: {e}");
    }
}

#[test]
fn eval_bad_settings_are_refused() {
    let s = sac_agent(1);
    let mut venv = hopper().build(1).unwrap();
    let e = evaluate(Policy::from(&s), venv.as_mut(), 0, 10, &Rng::new(0)).unwrap_err();
    assert!(e.to_string().contains("episodes"), "{e}");
    let mut cheetah = EnvConfig::drift_like(Task::HalfCheetah).build(1).unwrap();
    let e = evaluate(Policy::from(&s), cheetah.as_mut(), 1, 10, &Rng::new(0)).unwrap_err();
    assert!(matches!(e, EvalError::Mismatch { .. }), "{e}");
    assert!(e.to_string().contains("drift(17, 6)"), "{e}");
    // A perturbation of the probe is refused, not ignored.
    let heavy = EvalSettings {
        perturbation: parse_perturbation("gravity=1.5").unwrap(),
        ..Default::default()
    };
    let probe = EnvConfig::drift_like(Task::Hopper);
    let e = evaluate_task(Policy::from(&s), Task::Hopper, &probe, &heavy).unwrap_err();
    assert!(e.to_string().contains("needs a MuJoCo environment"), "{e}");
}
