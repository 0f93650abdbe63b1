//! Behaviour of the MuJoCo environments beyond the Gymnasium fixtures: the `Env` contract,
//! reset noise, truncation, perturbations, parallel evaluation, and no MuJoCo log file.
#![cfg(feature = "mujoco")]

use maple_core::Rng;
use maple_env::mujoco::{MujocoConfig, MujocoEnv, Perturbation, Task, VecEnv};
use maple_env::{Action, Env, EnvError};

#[test]
fn reset_is_seeded_and_noisy_within_bounds() {
    for task in Task::ALL {
        let mut env = MujocoEnv::new(MujocoConfig::new(task)).unwrap();
        let a = env.reset(&mut Rng::new(3));
        let b = env.reset(&mut Rng::new(3));
        let c = env.reset(&mut Rng::new(4));
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!(a.len(), task.obs_dim());
        let bound = if task == Task::HalfCheetah { 0.1 } else { 0.005 };
        let init = MujocoEnv::new(MujocoConfig::new(task)).unwrap();
        let q0 = init.qpos().to_vec();
        env.reset(&mut Rng::new(5));
        for (q, q0) in env.qpos().iter().zip(&q0) {
            assert!((q - q0).abs() <= bound, "{task}");
        }
    }
}

#[test]
fn hopper_falls_and_terminates_then_needs_reset() {
    let mut env = MujocoEnv::new(MujocoConfig::new(Task::Hopper)).unwrap();
    env.reset(&mut Rng::new(0));
    let mut t = 0;
    loop {
        let s = env.step(Action::Continuous(&[1.0, -1.0, 1.0])).unwrap();
        t += 1;
        if s.done() {
            assert!(s.terminated && !s.truncated);
            break;
        }
        assert!(t < 1000);
    }
    assert_eq!(env.step(Action::Continuous(&[0.0; 3])), Err(EnvError::NeedsReset));
    assert!(matches!(env.step(Action::Continuous(&[0.0; 2])), Err(EnvError::NeedsReset)));
    env.reset(&mut Rng::new(0));
    assert!(matches!(env.step(Action::Continuous(&[0.0; 2])), Err(EnvError::InvalidAction { .. })));
}

#[test]
fn halfcheetah_truncates_at_max_steps() {
    let mut cfg = MujocoConfig::new(Task::HalfCheetah);
    cfg.max_episode_steps = 50;
    let mut env = MujocoEnv::new(cfg).unwrap();
    env.reset(&mut Rng::new(0));
    for t in 1..=50 {
        let s = env.step(Action::Continuous(&[0.5; 6])).unwrap();
        assert!(!s.terminated);
        assert_eq!(s.truncated, t == 50);
    }
}

#[test]
fn perturbations_change_the_dynamics_and_are_validated() {
    let run = |p: Perturbation| {
        let mut cfg = MujocoConfig::new(Task::Walker2d);
        cfg.perturbation = p;
        let mut env = MujocoEnv::new(cfg).unwrap();
        env.reset(&mut Rng::new(1));
        for _ in 0..20 {
            env.step_raw(&[0.3; 6]);
        }
        env.qpos().to_vec()
    };
    let base = run(Perturbation::default());
    assert_eq!(base, run(Perturbation::default()));
    for p in [
        Perturbation { gravity: 0.5, ..Default::default() },
        Perturbation { friction: 0.5, ..Default::default() },
        Perturbation { mass: 1.5, ..Default::default() },
    ] {
        assert_ne!(base, run(p), "{p:?}");
    }
    let mut cfg = MujocoConfig::new(Task::Hopper);
    cfg.perturbation.mass = 0.0;
    assert!(MujocoEnv::new(cfg).is_err());
}

#[test]
fn parallel_evaluation_is_independent_of_env_count() {
    let cfg = MujocoConfig { max_episode_steps: 100, ..MujocoConfig::new(Task::Hopper) };
    let policy = |obs: &[f32], n: usize| -> Vec<f32> {
        (0..n).flat_map(|i| vec![obs[i * 11 + 1].tanh(), 0.2, -0.1]).collect()
    };
    let rng = Rng::new(9);
    let a = VecEnv::new(&cfg, 1).unwrap().evaluate(5, &rng, policy);
    let b = VecEnv::new(&cfg, 4).unwrap().evaluate(5, &rng, policy);
    assert_eq!(a, b);
    assert_eq!(a.returns.len(), 5);
    assert!(a.lengths.iter().all(|&l| (1..=100).contains(&l)));
}

#[test]
fn no_mujoco_log_file_is_written() {
    // half_cheetah.xml makes MuJoCo warn (`settotalmass`); the hook must route it to `log`.
    let _env = MujocoEnv::new(MujocoConfig::new(Task::HalfCheetah)).unwrap();
    assert!(!std::path::Path::new("MUJOCO_LOG.TXT").exists());
}
