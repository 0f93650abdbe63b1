//! The online SAC loop on Hopper with a tiny budget: recording, evaluation schedule, the
//! observer's stop, and same seed ⇒ same run.

#![cfg(feature = "mujoco")]

use maple_env::mujoco::{MujocoConfig, Task};
use maple_train::online_sac::{
    self, Checkpointing, Control, Event, OnlineSacConfig, OnlineSacError, RolloutPolicy,
};

/// The curve without its wall-clock column.
fn evals(t: &online_sac::Trained) -> Vec<(usize, f64, f64, f64)> {
    t.curve.iter().map(|e| (e.step, e.mean, e.std, e.train_return)).collect()
}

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
    let a = online_sac::train(&env, &tiny(), true, None, &mut go).unwrap();
    let b = online_sac::train(&env, &tiny(), true, None, &mut go).unwrap();
    assert_eq!(a.steps, 300);
    assert_eq!(a.curve.iter().map(|c| c.step).collect::<Vec<_>>(), [100, 200, 300]);
    assert_eq!(evals(&a), evals(&b));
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
    let t = online_sac::train(&env, &tiny(), false, None, &mut stop).unwrap();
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

/// A run killed after a checkpoint and started again with the same settings continues to the
/// same bits as one that ran straight through (parameters, recorded stream, curve, snapshots);
/// checkpointing itself changes nothing; a completed run is returned at once; another run's
/// settings are refused.
#[test]
fn a_killed_run_resumes_to_the_same_bits() {
    let env = MujocoConfig { max_episode_steps: 60, ..MujocoConfig::new(Task::Hopper) };
    let mut cfg = tiny();
    cfg.total_steps = 700;
    cfg.medium_return = Some(-1e9);
    let root = std::env::temp_dir().join(format!("maple-osac-resume-{}", std::process::id()));
    std::fs::remove_dir_all(&root).ok();
    let every = |d: &str| Checkpointing { dir: root.join(d), every: 150 };
    let mut go = |_: Event<'_>| Control::Continue;
    let plain = online_sac::train(&env, &cfg, true, None, &mut go).unwrap();
    let straight = online_sac::train(&env, &cfg, true, Some(&every("a")), &mut go).unwrap();
    assert_eq!(straight.resumed_at, None);
    // "Killed" at step 520: the observer stops without a final checkpoint.
    let mut saved = Vec::new();
    let mut kill = |e: Event<'_>| match e {
        Event::Step { step: 520, .. } => Control::Stop,
        Event::Checkpoint { step } => {
            saved.push(step);
            Control::Continue
        }
        _ => Control::Continue,
    };
    let cut = online_sac::train(&env, &cfg, true, Some(&every("b")), &mut kill).unwrap();
    assert_eq!(cut.steps, 520);
    assert!(saved.len() >= 2, "checkpoints at {saved:?}");
    // At the first episode end (episodes last at most 60 steps) after each multiple of 150.
    for (k, &at) in saved.iter().enumerate() {
        assert!(at >= (k + 1) * 150 && at <= (k + 1) * 150 + 60, "{saved:?}");
    }
    // A half-written next checkpoint is discarded.
    std::fs::create_dir_all(root.join("b/state.tmp")).unwrap();
    std::fs::write(root.join("b/state.tmp/progress.safetensors"), b"partial").unwrap();
    let resumed = online_sac::train(&env, &cfg, true, Some(&every("b")), &mut go).unwrap();
    assert_eq!(resumed.resumed_at, saved.last().copied());
    assert!(!root.join("b/state.tmp").exists());
    for t in [&straight, &resumed] {
        assert_eq!(t.steps, 700);
        assert!(t.agent.checkpoint() == plain.agent.checkpoint(), "final agent differs");
        assert!(t.log == plain.log, "recorded stream differs");
        assert_eq!(evals(t), evals(&plain));
        assert!(t.medium == plain.medium, "medium snapshot differs");
        assert!(t.best == plain.best, "best snapshot differs");
    }
    assert_eq!(plain.medium.as_ref().map(|m| m.step), Some(100));
    let best = plain.best.as_ref().unwrap();
    assert_eq!(best.mean, plain.curve.iter().map(|e| e.mean).fold(f64::MIN, f64::max));
    // Complete: returned from the checkpoint without training (no step events).
    let mut steps = 0;
    let mut count = |e: Event<'_>| {
        steps += usize::from(matches!(e, Event::Step { .. }));
        Control::Continue
    };
    let again = online_sac::train(&env, &cfg, true, Some(&every("b")), &mut count).unwrap();
    assert_eq!((steps, again.resumed_at), (0, Some(700)));
    assert!(again.agent.checkpoint() == plain.agent.checkpoint(), "completed run differs");
    // Another seed in the same folder: refused, nothing changed.
    let other = OnlineSacConfig { seed: 6, ..cfg.clone() };
    let err = online_sac::train(&env, &other, true, Some(&every("b")), &mut go).err().unwrap();
    assert!(matches!(err, OnlineSacError::Mismatch { .. }), "{err}");
    assert!(err.to_string().contains("SAC training settings"), "{err}");
    let err = online_sac::train(&env, &cfg, false, Some(&every("b")), &mut go).err().unwrap();
    assert!(err.to_string().contains("recorded"), "{err}");
    std::fs::remove_dir_all(&root).ok();
}
