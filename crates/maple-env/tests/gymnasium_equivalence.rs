//! Bitwise equivalence with Gymnasium 1.4.0 on MuJoCo 3.17.0: the fixtures under `fixtures/`
//! were recorded by `scripts/record_gymnasium.py` (same start state, fixed action sequence of
//! 200 steps); replaying them here must give identical qpos, qvel, observations (as f32),
//! rewards and termination flags at every step, for all three tasks in v4 and v5.
#![cfg(feature = "mujoco")]

use std::path::Path;

use maple_env::mujoco::{MujocoConfig, MujocoEnv, Task, Version};

struct Fixture {
    steps: usize,
    nq: usize,
    nv: usize,
    obs_dim: usize,
    act_dim: usize,
    data: Vec<f64>,
}

fn load(name: &str) -> Fixture {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let header: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join(format!("{name}.json"))).unwrap()).unwrap();
    let get = |k: &str| header[k].as_u64().unwrap() as usize;
    let bytes = std::fs::read(dir.join(format!("{name}.bin"))).unwrap();
    let data = bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect();
    Fixture {
        steps: get("steps"),
        nq: get("nq"),
        nv: get("nv"),
        obs_dim: get("obs_dim"),
        act_dim: get("act_dim"),
        data,
    }
}

fn replay(task: Task, version: Version) {
    let name = format!("{}-{}", task.name(), if version == Version::V4 { "v4" } else { "v5" });
    let f = load(&name);
    assert_eq!((f.nq, f.obs_dim, f.act_dim), (task.nq(), task.obs_dim(), task.act_dim()));
    let mut cfg = MujocoConfig::new(task);
    cfg.version = version;
    let mut env = MujocoEnv::new(cfg).unwrap();
    let (nq, nv, s, a) = (f.nq, f.nv, f.obs_dim, f.act_dim);
    let mut at = 0;
    let mut take = |n: usize| {
        let out = &f.data[at..at + n];
        at += n;
        out
    };
    let (qpos0, qvel0) = (take(nq).to_vec(), take(nv).to_vec());
    env.set_state(&qpos0, &qvel0).unwrap();
    let actions: Vec<f32> = take(f.steps * a).iter().map(|&x| x as f32).collect();
    for t in 0..f.steps {
        let (qpos, qvel, obs) = (take(nq), take(nv), take(s));
        let reward = take(1)[0];
        let terminated = take(1)[0] != 0.0;
        let r = env.step_raw(&actions[t * a..(t + 1) * a]);
        assert_eq!(env.qpos(), qpos, "{name}: qpos differs at step {t}");
        assert_eq!(env.qvel(), qvel, "{name}: qvel differs at step {t}");
        let want_obs: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
        assert_eq!(r.obs, want_obs, "{name}: obs differs at step {t}");
        assert_eq!(r.reward.to_bits(), reward.to_bits(), "{name}: reward differs at step {t}");
        assert_eq!(r.terminated, terminated, "{name}: terminated differs at step {t}");
    }
}

#[test]
fn hopper_v4_bitwise() {
    replay(Task::Hopper, Version::V4);
}

#[test]
fn hopper_v5_bitwise() {
    replay(Task::Hopper, Version::V5);
}

#[test]
fn halfcheetah_v4_bitwise() {
    replay(Task::HalfCheetah, Version::V4);
}

#[test]
fn halfcheetah_v5_bitwise() {
    replay(Task::HalfCheetah, Version::V5);
}

#[test]
fn walker2d_v4_bitwise() {
    replay(Task::Walker2d, Version::V4);
}

#[test]
fn walker2d_v5_bitwise() {
    replay(Task::Walker2d, Version::V5);
}
