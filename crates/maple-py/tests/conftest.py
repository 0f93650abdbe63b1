"""Shared fixtures of the maple_rs tests: a small random Hopper-v4 dataset in D4RL's layout
(recorded with Gymnasium, written with h5py) and tiny runs trained from Python.

The run settings are the "TINY" ones of crates/maple-cli/tests/slurm.rs (the reduced preset,
5 updates per epoch, 3 dynamics members fitted for one epoch, 8 GRU units, one 16-unit hidden
layer): each run trains in seconds on 2 cores.
"""

import gymnasium as gym
import h5py
import numpy as np
import pytest

import maple_rs

# crates/maple-cli/tests/slurm.rs's TINY settings, as maple_rs.train keywords.
TINY = dict(
    kind="random",
    reduced=True,
    updates=5,
    rollout_batch=50,
    eval_episodes=1,
    models=3,
    dynamics_max_epochs=1,
    eval_max_steps=20,
    model_pool_rows=500,
    rnn_hidden=8,
    mlp_hidden=[16],
    batch_rows=16,
)


def write_d4rl(path, data):
    """Writes `data` (name -> array) as a D4RL-layout HDF5 file: one dataset per key."""
    with h5py.File(path, "w") as f:
        for k, v in data.items():
            f.create_dataset(k, data=v)


def random_hopper(steps, seed):
    """`steps` transitions of uniform random actions in Gymnasium's Hopper-v4 (D4RL's random
    protocol: reset after a termination or the time limit), as D4RL arrays."""
    env = gym.make("Hopper-v4")
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    cols = {k: [] for k in ("observations", "actions", "rewards", "terminals", "timeouts",
                            "next_observations")}
    for _ in range(steps):
        a = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
        nxt, r, term, trunc, _ = env.step(a)
        for k, v in zip(cols, (obs, a, r, term, trunc, nxt)):
            cols[k].append(v)
        obs = nxt
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    return {
        "observations": np.asarray(cols["observations"], np.float32),
        "actions": np.asarray(cols["actions"], np.float32),
        "rewards": np.asarray(cols["rewards"], np.float32),
        "terminals": np.asarray(cols["terminals"], bool),
        "timeouts": np.asarray(cols["timeouts"], bool),
        "next_observations": np.asarray(cols["next_observations"], np.float32),
    }


@pytest.fixture(scope="session")
def hopper_data(tmp_path_factory):
    """A 2,000-step random Hopper-v4 dataset (`hopper-random.hdf5`, so its kind is read from
    the name)."""
    path = tmp_path_factory.mktemp("data") / "hopper-random.hdf5"
    write_d4rl(path, random_hopper(2000, seed=0))
    return path


@pytest.fixture(scope="session")
def maple_run(tmp_path_factory, hopper_data):
    """A MAPLE run of 2 tiny epochs, trained from Python."""
    out = tmp_path_factory.mktemp("runs") / "maple"
    got = maple_rs.train("maple", str(hopper_data), "hopper", str(out), epochs=2, seed=1, **TINY)
    assert got == str(out)
    return out


@pytest.fixture(scope="session")
def sac_run(tmp_path_factory, hopper_data):
    """An offline SAC run of 2 tiny epochs (a stateless policy; no dynamics model)."""
    out = tmp_path_factory.mktemp("runs") / "sac"
    maple_rs.train("sac-offline", str(hopper_data), "hopper", str(out), epochs=2, seed=1, **TINY)
    return out


@pytest.fixture(scope="session", params=["td3bc", "iql", "cql", "combo", "mobile"])
def suite_run(request, tmp_path_factory, hopper_data):
    """A run of 2 tiny epochs of each comparison algorithm (memoryless policies; COMBO and
    MOBILE fit the tiny ensemble)."""
    out = tmp_path_factory.mktemp("runs") / request.param
    got = maple_rs.train(request.param, str(hopper_data), "hopper", str(out), epochs=2, seed=1,
                         **TINY)
    assert got == str(out)
    return out
