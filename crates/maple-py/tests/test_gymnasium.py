"""A policy trained from Python, loaded with `load_policy` and driven step by step in
Gymnasium's Hopper-v4, acts exactly as the Rust evaluation (`maple_rs.evaluate`, i.e.
`maple_train::eval::evaluate`) acts from the same start state.

Why the comparison can be (and is) exact: maple-env's Hopper equals Gymnasium 1.4.0's Hopper-v4
on MuJoCo 3.17.0 bit for bit (crates/maple-env/tests/gymnasium_equivalence.rs), so the same
start state (qpos, qvel) and the same float32 actions give the same float64 observations, which
round to the same float32 inputs; the Python policy runs the same Rust acting code
(`ContextSac::act_into`, one row, the recurrent state and previous action carried as the
evaluation carries them). The tolerance on actions is 1e-6 as asked, but the measured
difference is 0, and observations, rewards and the termination step are compared exactly. (The
action goes to `env.step` as float64, the way Rust widens it: Hopper-v4 computes its control
cost in the action's dtype, and in float32 the reward would differ by about 1e-11.)
"""

import gymnasium as gym
import mujoco
import numpy as np

import maple_rs

EPISODES = 20  # the tiny policy falls after ~13 steps: 20 whole episodes give 100+ steps


def start_from(env, qpos, qvel):
    """Resets `env` (a Gymnasium Hopper-v4) into the exact state (qpos, qvel), with the call
    order of maple-env's `MujocoEnv::set_state`: mj_resetData, set qpos/qvel, mj_forward."""
    env.reset(seed=0)  # the wrappers' episode bookkeeping (TimeLimit, order enforcing)
    u = env.unwrapped
    mujoco.mj_resetData(u.model, u.data)
    u.set_state(qpos, qvel)  # sets qpos, qvel, then mj_forward
    return u._get_obs()


def test_tracing_does_not_change_the_rust_evaluation(maple_run):
    plain = maple_rs.evaluate(str(maple_run), episodes=EPISODES, seed=0, envs=1)
    traced = maple_rs.evaluate(str(maple_run), episodes=EPISODES, seed=0, envs=1, trace=True)
    # `maple eval`'s default of 10 parallel environments gives the same returns as one. (From
    # 11 rows acted on together, the engine's matrix kernels round differently, ~1e-7 in the
    # actions, so more environments are not asserted bitwise here; docs/PYTHON.md.)
    parallel = maple_rs.evaluate(str(maple_run), episodes=EPISODES, seed=0, envs=10)
    assert np.array_equal(plain["returns"], traced["returns"])
    assert np.array_equal(plain["returns"], parallel["returns"])
    assert np.array_equal(plain["lengths"], traced["lengths"])
    assert plain["task"] == "hopper"
    for ep, length, ret in zip(traced["episodes"], traced["lengths"], traced["returns"]):
        assert ep["actions"].shape == (length, 3) and ep["actions"].dtype == np.float32
        assert ep["observations"].shape == (length + 1, 11)
        assert ep["qpos0"].shape == (6,) and ep["qvel0"].shape == (6,)
        assert sum(ep["rewards"].tolist()) == ret  # summed in step order, as the Rust loop


def test_python_policy_in_gymnasium_matches_the_rust_evaluation(maple_run):
    rust = maple_rs.evaluate(str(maple_run), episodes=EPISODES, seed=0, envs=1, trace=True)
    policy = maple_rs.load_policy(str(maple_run))
    assert (policy.algo, policy.task, policy.obs_dim, policy.act_dim) == ("maple", "hopper", 11, 3)
    env = gym.make("Hopper-v4")
    steps, worst = 0, 0.0
    for e, ep in enumerate(rust["episodes"]):
        obs = start_from(env, ep["qpos0"], ep["qvel0"])
        policy.reset(1)
        length = len(ep["rewards"])
        for t in range(length):
            assert np.array_equal(obs.astype(np.float32), ep["observations"][t]), (e, t)
            action = policy.act(obs[None, :])[0]
            worst = max(worst, float(np.max(np.abs(action - ep["actions"][t]))))
            np.testing.assert_allclose(action, ep["actions"][t], rtol=0, atol=1e-6)
            # float64, as Rust widens the action: Hopper-v4 computes its control cost in the
            # action's dtype, and float32 arithmetic would change the reward by ~1e-11.
            obs, reward, terminated, truncated, _ = env.step(action.astype(np.float64))
            assert reward == ep["rewards"][t], (e, t)
            done = terminated or truncated
            assert done == (t == length - 1), (e, t)
        assert (terminated, truncated) == (ep["terminated"], ep["truncated"]), e
        steps += length
    env.close()
    print(f"compared {steps} steps of {EPISODES} episodes; largest action difference {worst}")
    assert steps >= 100, f"only {steps} steps compared"
    assert worst == 0.0
