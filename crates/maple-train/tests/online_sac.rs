//! The online SAC loop on Hopper with a tiny budget: recording, evaluation schedule, the
//! observer's stop, and same seed ⇒ same run.

use maple_env::mujoco::{MujocoConfig, Task};
use maple_train::online_sac::{self, Control, Event, OnlineSacConfig, RolloutPolicy};

fn tiny() -> OnlineSacConfig {
    let mut cfg = OnlineSacConfig::new(300, 5);
    cfg.start_steps = 100;
    cfg.eval_every = 100;
    cfg.eval_episodes = 2;
    cfg.eval_envs = 2;
    cfg.sac.hidden = vec![16, 16];
    cfg.sac.batch_size = 32;
    cfg
}

#[test]
fn tiny_run_records_every_step_and_is_deterministic() {
    let env = MujocoConfig { max_episode_steps: 50, ..MujocoConfig::new(Task::Hopper) };
    let mut go = |_: Event<'_>| Control::Continue;
    let a = online_sac::train(&env, &tiny(), true, &mut go).unwrap();
    let b = online_sac::train(&env, &tiny(), true, &mut go).unwrap();
    assert_eq!(a.steps, 300);
    assert_eq!(a.curve.iter().map(|c| c.0).collect::<Vec<_>>(), [100, 200, 300]);
    assert_eq!(a.curve, b.curve);
    let (la, lb) = (a.log.unwrap(), b.log.unwrap());
    assert_eq!(la, lb);
    assert_eq!(la.len(), 300);
    assert_eq!(la.qpos.len(), 300 * 6);
    // Warm-up actions are uniform: log-density −3 ln 2.
    assert_eq!(la.action_log_probs[0], online_sac::uniform_log_prob(3));
    // Every episode ends in a terminal or a timeout (50-step limit, or the end of the log).
    assert!(*la.timeouts.last().unwrap() || *la.terminals.last().unwrap());
    assert_eq!(
        la.episode_returns().len(),
        la.terminals.iter().zip(&la.timeouts).filter(|(t, o)| **t || **o).count()
    );
    assert_eq!(a.agent.updates(), 200);
}

#[test]
fn observer_can_stop_at_the_first_evaluation() {
    let env = MujocoConfig::new(Task::Hopper);
    let mut stop = |e: Event<'_>| match e {
        Event::Eval { .. } => Control::Stop,
        _ => Control::Continue,
    };
    let t = online_sac::train(&env, &tiny(), false, &mut stop).unwrap();
    assert_eq!(t.steps, 100);
    assert!(t.log.is_none());
}

#[test]
fn rollouts_are_deterministic_for_a_seed() {
    let env = MujocoConfig::new(Task::Walker2d);
    let a = online_sac::rollout(&env, RolloutPolicy::Uniform, 400, &mut maple_core::Rng::new(1))
        .unwrap();
    let b = online_sac::rollout(&env, RolloutPolicy::Uniform, 400, &mut maple_core::Rng::new(1))
        .unwrap();
    assert_eq!(a, b);
    assert_eq!(a.len(), 400);
    // obs = qpos[1:] ++ clip(qvel, ±10) at every row.
    for r in 0..400 {
        for j in 0..8 {
            assert_eq!(a.observations[r * 17 + j], a.qpos[r * 9 + j + 1] as f32);
        }
    }
}
