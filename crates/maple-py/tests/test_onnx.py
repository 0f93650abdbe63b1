"""`maple export --onnx`: the exported policy run by onnxruntime acts as the Rust policy does.

For MAPLE the model is one stateful step (observation, prev_action, hidden -> action,
next_hidden, context); the test keeps the recurrent state outside, as a deployment would, and
compares every action with `maple_rs.load_policy` (the Rust acting code) on the same
observations: 1,000 steps of Gymnasium's Hopper-v4 driven by the ONNX actions, with the state
reset at every episode start, and a batch of 8 environments at once (the batch dimension is
symbolic). The tolerance is 1e-5 as asked: the two sides differ only in the runtime's tanh,
sigmoid and summation order (the engine's fast tanh/sigmoid are within a few ulps).
"""

import subprocess
from pathlib import Path

import gymnasium as gym
import numpy as np
import onnx
import onnxruntime as ort

import maple_rs

MAPLE_BIN = Path(__file__).resolve().parents[3] / "target" / "release" / "maple"
TOL = 1e-5


def export(run, tmp_path):
    path = tmp_path / f"{Path(run).name}.onnx"
    out = subprocess.run(
        [str(MAPLE_BIN), "export", str(run), "--onnx", str(path)],
        capture_output=True, text=True, check=True,
    ).stdout
    assert "wrote" in out
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    return path, model


def test_exported_maple_policy_matches_the_rust_policy_over_1000_steps(maple_run, tmp_path):
    path, model = export(maple_run, tmp_path)
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["task"] == "hopper" and meta["algo"] == "maple"
    assert (meta["obs_dim"], meta["act_dim"]) == ("11", "3")
    assert model.opset_import[0].version == int(meta["opset"])
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["observation", "prev_action", "hidden"]
    assert [o.name for o in sess.get_outputs()] == ["action", "next_hidden", "context"]
    hd = int(meta["hidden_dim"])
    policy = maple_rs.load_policy(str(maple_run))
    env = gym.make("Hopper-v4")
    obs, _ = env.reset(seed=0)
    prev = np.zeros((1, 3), np.float32)
    h = np.zeros((1, hd), np.float32)
    worst, episodes = 0.0, 1
    for step in range(1000):
        o = np.asarray(obs, np.float32)[None]
        a_onnx, h, z = sess.run(None, {"observation": o, "prev_action": prev, "hidden": h})
        a_rust = policy.act(o)
        worst = max(worst, float(np.abs(a_onnx - a_rust).max()))
        assert np.abs(h - policy.hidden_state).max() <= TOL, f"step {step}"
        assert np.abs(z - policy.context).max() <= TOL, f"step {step}"
        prev = a_onnx
        obs, _, term, trunc, _ = env.step(a_onnx[0].astype(np.float64))
        if term or trunc:
            obs, _ = env.reset()
            prev = np.zeros_like(prev)
            h = np.zeros_like(h)
            policy.reset()
            episodes += 1
    env.close()
    print(f"MAPLE policy, 1000 steps in {episodes} episodes: max |a_onnx - a_rust| = {worst:.2e}")
    assert worst <= TOL, worst
    assert episodes > 1  # the state resets were exercised


def test_exported_policy_takes_any_batch(maple_run, sac_run, tmp_path):
    rng = np.random.default_rng(0)
    for run in (maple_run, sac_run):
        path, model = export(run, tmp_path)
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        policy = maple_rs.load_policy(str(run), n=8)
        stateful = len(sess.get_inputs()) == 3
        hd = policy.hidden_dim
        prev = np.zeros((8, 3), np.float32)
        h = np.zeros((8, hd), np.float32)
        for step in range(200):
            o = rng.normal(0.0, 1.0, (8, 11)).astype(np.float32)
            if stateful:
                a_onnx, h, _ = sess.run(None, {"observation": o, "prev_action": prev, "hidden": h})
                prev = a_onnx
            else:
                (a_onnx,) = sess.run(None, {"observation": o})
            a_rust = policy.act(o)
            assert np.abs(a_onnx - a_rust).max() <= TOL, (run, step)


def test_exported_sac_policy_matches_over_1000_steps(sac_run, tmp_path):
    path, model = export(sac_run, tmp_path)
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["algo"] == "sac-offline" and meta["hidden_dim"] == "0"
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    policy = maple_rs.load_policy(str(sac_run))
    env = gym.make("Hopper-v4")
    obs, _ = env.reset(seed=1)
    for step in range(1000):
        o = np.asarray(obs, np.float32)[None]
        (a_onnx,) = sess.run(None, {"observation": o})
        assert np.abs(a_onnx - policy.act(o)).max() <= TOL, step
        obs, _, term, trunc, _ = env.step(a_onnx[0].astype(np.float64))
        if term or trunc:
            obs, _ = env.reset()
    env.close()


def test_exported_comparison_suite_policies_match_the_rust_policies(suite_run, tmp_path):
    """TD3+BC (observation normalisation inside the graph), IQL (Gaussian mean), CQL, COMBO and
    MOBILE (tanh-Gaussian SAC actors): the ONNX model acts as `maple_rs.load_policy` does on
    batches of 8 raw observations."""
    path, model = export(suite_run, tmp_path)
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["algo"] == suite_run.name and meta["hidden_dim"] == "0"
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["observation"]
    policy = maple_rs.load_policy(str(suite_run), n=8)
    rng = np.random.default_rng(2)
    for step in range(100):
        o = rng.normal(0.0, 2.0, (8, 11)).astype(np.float32)
        (a_onnx,) = sess.run(None, {"observation": o})
        a_rust = policy.act(o)
        assert a_onnx.shape == (8, 3)
        assert np.abs(a_onnx - a_rust).max() <= TOL, (suite_run.name, step)
