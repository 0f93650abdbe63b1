#!/usr/bin/env python3
"""Records reference trajectories from Gymnasium 1.4.0 (MuJoCo 3.17.0) for maple-env's
bitwise-equivalence test (crates/maple-env/tests/gymnasium_equivalence.rs).

Only for making fixtures; nothing at build or test time runs it. It makes a temporary venv with
exactly `gymnasium==1.4.0` and `mujoco==3.17.0` from PyPI, re-runs itself inside it, and writes
one fixture per (task, version) to crates/maple-env/tests/fixtures/:

  <task>-<version>.json  header: task, version, steps, nq, nv, obs_dim, act_dim, seed
  <task>-<version>.bin   little-endian float64, in this order:
                         qpos0[nq], qvel0[nv], actions[steps, act_dim] (f32 values widened),
                         then per step: qpos[nq], qvel[nv], obs[obs_dim], reward, terminated

The start state is what `env.reset(seed=seed)` produced; the replay then restarts from it with
Gymnasium's own call order (mj_resetData, set qpos/qvel, mj_forward) and calls the unwrapped
env's `step` with float64 arrays holding float32-representable actions, ignoring termination (the
physics keeps going, which tests more of it).

Usage: python3 scripts/record_gymnasium.py [--steps 200] [--python python3]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "crates", "maple-env", "tests", "fixtures")
TASKS = [("hopper", "Hopper"), ("halfcheetah", "HalfCheetah"), ("walker2d", "Walker2d")]
VERSIONS = ["v4", "v5"]


def record(steps):
    import gymnasium as gym
    import mujoco
    import numpy as np

    assert mujoco.__version__ == "3.17.0", mujoco.__version__
    assert gym.__version__ == "1.4.0", gym.__version__
    os.makedirs(OUT, exist_ok=True)
    for t_i, (name, gym_name) in enumerate(TASKS):
        for version in VERSIONS:
            env = gym.make(f"{gym_name}-{version}").unwrapped
            seed = 1000 + t_i
            env.reset(seed=seed)
            m, d = env.model, env.data
            qpos0, qvel0 = d.qpos.copy(), d.qvel.copy()
            act_dim = env.action_space.shape[0]
            rng = np.random.default_rng(seed)
            # Half smooth (sinusoids, keeps the hopper up for a while), half uniform noise.
            t = np.arange(steps)[:, None]
            phase = rng.uniform(0, 2 * np.pi, act_dim)
            smooth = 0.8 * np.sin(0.15 * t + phase)
            noise = rng.uniform(-1, 1, (steps, act_dim))
            actions = np.where(t < steps // 2, smooth, noise).astype(np.float32)
            mujoco.mj_resetData(m, d)
            d.qpos[:] = qpos0
            d.qvel[:] = qvel0
            mujoco.mj_forward(m, d)
            rows = []
            for k in range(steps):
                a = actions[k].astype(np.float64)
                obs, reward, terminated, truncated, info = env.step(a)
                rows.append(np.concatenate([d.qpos, d.qvel, obs, [reward, float(terminated)]]))
            header = dict(task=name, version=version, steps=steps, nq=int(m.nq), nv=int(m.nv),
                          obs_dim=int(obs.shape[0]), act_dim=int(act_dim), seed=seed,
                          gymnasium=gym.__version__, mujoco=mujoco.__version__)
            blob = np.concatenate([qpos0, qvel0, actions.astype(np.float64).ravel(),
                                   np.stack(rows).ravel()]).astype("<f8")
            base = os.path.join(OUT, f"{name}-{version}")
            with open(base + ".json", "w") as f:
                json.dump(header, f, indent=1)
                f.write("\n")
            blob.tofile(base + ".bin")
            print(f"{name}-{version}: {steps} steps, {blob.nbytes} bytes, "
                  f"terminated at steps {[i for i, r in enumerate(rows) if r[-1]][:3]}...")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.inside:
        record(args.steps)
        return
    with tempfile.TemporaryDirectory() as tmp:
        venv = os.path.join(tmp, "venv")
        subprocess.check_call([args.python, "-m", "venv", venv])
        py = os.path.join(venv, "bin", "python")
        subprocess.check_call([py, "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                               "gymnasium[mujoco]==1.4.0", "mujoco==3.17.0"])
        # cwd = the temporary folder: Python MuJoCo writes MUJOCO_LOG.TXT there, not in the repo.
        subprocess.check_call([py, os.path.abspath(__file__), "--inside", "--steps", str(args.steps)],
                              cwd=tmp)


if __name__ == "__main__":
    main()
