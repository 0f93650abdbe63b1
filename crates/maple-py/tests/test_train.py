"""`maple_rs.train`: the same run as `maple train`, progress callbacks, resuming, and Ctrl-C
stopping cleanly with a checkpoint."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

import maple_rs
from conftest import TINY
from test_errors import maple_binary


def meta(run):
    with open(os.path.join(run, "meta.json")) as f:
        return json.load(f)


def no_time(csv_text):
    """metrics.csv without its wall-time columns."""
    rows = [line.split(",") for line in csv_text.strip().splitlines()]
    keep = [i for i, c in enumerate(rows[0]) if not c.startswith("time/")]
    return [[r[i] for i in keep] for r in rows]


def read(path):
    with open(path) as f:
        return f.read()


def test_the_maple_run_finished_with_its_files(maple_run):
    m = meta(maple_run)
    assert (m["status"], m["epochs_done"]) == ("finished", 2)
    cfg = read(os.path.join(maple_run, "config.toml"))
    assert 'algo = "maple"' in cfg and "rnn_hidden = 8" in cfg and "eval_max_steps = 20" in cfg
    assert os.path.isfile(os.path.join(maple_run, "checkpoints", "agent.safetensors"))
    assert len(read(os.path.join(maple_run, "metrics.csv")).strip().splitlines()) == 3


def test_progress_is_called_after_every_epoch_and_a_finished_run_is_left_alone(
        tmp_path, hopper_data):
    seen = []
    out = str(tmp_path / "sac")
    got = maple_rs.train("sac-offline", hopper_data, "hopper", out, epochs=3, seed=2,
                         progress=lambda e, m: seen.append((e, m)), **TINY)
    assert got == out
    assert [e for e, _ in seen] == [0, 1, 2]
    header = read(os.path.join(out, "metrics.csv")).splitlines()[0].split(",")
    assert list(seen[0][1]) == header
    assert seen[2][1]["updates"] == 15.0 and seen[2][1]["epoch"] == 2.0
    assert all(isinstance(v, float) for v in seen[0][1].values())
    # The same call again trains nothing.
    before = read(os.path.join(out, "meta.json"))
    seen.clear()
    maple_rs.train("sac-offline", hopper_data, "hopper", out, epochs=3, seed=2,
                   progress=lambda e, m: seen.append(e), **TINY)
    assert seen == [] and read(os.path.join(out, "meta.json")) == before


def test_progress_lines_are_printed_by_default_and_false_is_silent(tmp_path, hopper_data, capfd):
    """A newcomer sees the fit and every epoch go by on stderr without asking."""
    out = str(tmp_path / "shown")
    maple_rs.train("maple", hopper_data, "hopper", out, epochs=2, seed=5, **TINY)
    err = capfd.readouterr().err
    assert "maple_rs: dynamics: fitting or loading 3 members" in err, err
    assert "maple_rs: dynamics: fit epoch 1: holdout MSE" in err, err
    assert "maple_rs: epoch 1/2:" in err and "maple_rs: epoch 2/2:" in err, err
    quiet = str(tmp_path / "quiet")
    maple_rs.train("maple", hopper_data, "hopper", quiet, epochs=2, seed=5, progress=False, **TINY)
    assert capfd.readouterr().err == ""
    with pytest.raises(ValueError, match="progress"):
        maple_rs.train("maple", hopper_data, "hopper", quiet, progress="yes", **TINY)


def test_an_exception_in_progress_stops_with_a_checkpoint_and_the_run_resumes(
        tmp_path, hopper_data):
    straight = str(tmp_path / "straight")
    maple_rs.train("sac-offline", str(hopper_data), "hopper", straight, epochs=3, seed=3,
                   checkpoint_every=1, **TINY)

    def interrupt(epoch, metrics):
        if epoch == 0:
            raise KeyboardInterrupt

    out = str(tmp_path / "interrupted")
    with pytest.raises(KeyboardInterrupt):
        maple_rs.train("sac-offline", str(hopper_data), "hopper", out, epochs=3, seed=3,
                       checkpoint_every=1, progress=interrupt, **TINY)
    m = meta(out)
    assert (m["status"], m["epochs_done"]) == ("stopped", 1)
    assert os.path.isdir(os.path.join(out, "checkpoints", "epoch-0001"))
    # The same call resumes it to the uninterrupted run's end.
    maple_rs.train("sac-offline", str(hopper_data), "hopper", out, epochs=3, seed=3,
                   checkpoint_every=1, **TINY)
    m = meta(out)
    assert (m["status"], m["epochs_done"], m["resumes"]) == ("finished", 3, 1)
    assert no_time(read(os.path.join(out, "metrics.csv"))) == \
        no_time(read(os.path.join(straight, "metrics.csv")))
    # until_epoch stops a run after that many epochs, resumably.
    staged = str(tmp_path / "staged")
    maple_rs.train("sac-offline", str(hopper_data), "hopper", staged, epochs=3, seed=3,
                   checkpoint_every=1, until_epoch=2, **TINY)
    assert (meta(staged)["status"], meta(staged)["epochs_done"]) == ("stopped", 2)


def _sigint_default():
    """In the child between fork and exec: SIGINT's default action."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


# A shell starts a background job (`scripts/test.sh &`, nohup) with SIGINT ignored, children
# inherit that, and a Python started with SIGINT ignored never installs its KeyboardInterrupt
# handler (it does so only over the default action): the child would then ignore the signal
# these tests send. Started with the default action, it behaves as under a terminal.
CHILD_SIGINT = ({"preexec_fn": _sigint_default}
                if signal.getsignal(signal.SIGINT) == signal.SIG_IGN else {})


def ctrl_c_once(out, hopper_data, delay=None):
    """Trains a long tiny run in a child Python process and sends it SIGINT: after its second
    epoch (`delay` None), or `delay` seconds after it started (any phase: start-up, import,
    data loading, training). The child must exit within 60 s with KeyboardInterrupt and, if it
    had started training, leave a stopped run with that epoch's checkpoint — or, signalled
    before the interpreter had its handler, end by the signal having written nothing (then
    None is returned, else the seconds from the signal to the exit). Its stderr is read
    all along, so a full pipe never blocks it."""
    script = textwrap.dedent(f"""
        import maple_rs
        tiny = {TINY!r}
        tiny["eval_episodes"] = 0
        maple_rs.train("sac-offline", {str(hopper_data)!r}, "hopper", {out!r},
                       epochs=100000, seed=4, checkpoint_every=0, **tiny)
    """)
    child = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE, text=True,
                             **CHILD_SIGINT)
    err_lines = []
    reader = threading.Thread(target=lambda: err_lines.extend(child.stderr), daemon=True)
    reader.start()
    metrics = os.path.join(out, "metrics.csv")
    start = time.time()
    while time.time() - start < 120:
        if child.poll() is not None:
            break
        if delay is not None and time.time() - start >= delay:
            break
        if delay is None and os.path.exists(metrics) and len(read(metrics).splitlines()) >= 3:
            break
        time.sleep(0.01)
    assert child.poll() is None, "".join(err_lines)
    child.send_signal(signal.SIGINT)
    sent = time.time()
    try:
        child.wait(timeout=60)
    except subprocess.TimeoutExpired:
        child.kill()
        raise AssertionError(f"no exit within 60 s of SIGINT (sent {sent - start:.2f} s after "
                             f"the start):\n{''.join(err_lines)}")
    reader.join(timeout=10)
    err = "".join(err_lines)
    assert child.returncode != 0
    if err == "" and child.returncode == -signal.SIGINT:
        # Before the interpreter installs its SIGINT handler (the first milliseconds of its
        # start-up) the signal's default action ends the process silently: nothing of ours has
        # run yet, so there is no run directory and nothing to lose. (After it, an uncaught
        # KeyboardInterrupt also ends the process by SIGINT, but with its traceback.)
        assert not os.path.exists(out), os.listdir(out)
        return None
    assert "KeyboardInterrupt" in err, err
    if os.path.exists(os.path.join(out, "meta.json")):
        m = meta(out)
        if m["epochs_done"] > 0:
            assert m["status"] == "stopped" and m["epochs_done"] < 100000, m
            ck = os.path.join(out, "checkpoints", "epoch-%04d" % m["epochs_done"])
            assert os.path.isdir(ck), os.listdir(os.path.join(out, "checkpoints"))
    return time.time() - sent


def test_ctrl_c_stops_training_with_a_checkpoint(tmp_path, hopper_data):
    """A real SIGINT to a Python process training (the GIL released, no callback): it stops
    after the epoch with a checkpoint and raises KeyboardInterrupt."""
    out = str(tmp_path / "long")
    ctrl_c_once(out, hopper_data)
    m = meta(out)
    assert m["status"] == "stopped" and m["epochs_done"] >= 2, m


@pytest.mark.skipif(not os.environ.get("MAPLE_SIGNAL_STRESS"),
                    reason="the stress loop runs under scripts/stress_signals.sh")
def test_ctrl_c_stress(tmp_path, hopper_data):
    """MAPLE_SIGNAL_STRESS=N rounds: SIGINT after the second epoch, then at a random moment of
    the child's life (seeded), alternately; every round must exit cleanly."""
    rounds = int(os.environ["MAPLE_SIGNAL_STRESS"])
    rng = np.random.default_rng(0)
    worst, before_python = 0.0, 0
    for i in range(rounds):
        delay = None if i % 2 == 0 else float(rng.uniform(0.0, 3.0))
        took = ctrl_c_once(str(tmp_path / f"r{i}"), hopper_data, delay)
        if took is None:
            before_python += 1
        else:
            worst = max(worst, took)
    print(f"\n{rounds} SIGINT rounds passed ({before_python} ended by the signal's default "
          f"action before Python's handler existed); slowest exit {worst:.2f} s after the signal")


def test_python_and_the_command_line_train_the_same_run(tmp_path, hopper_data):
    maple = maple_binary()
    if maple is None:
        pytest.skip("no `maple` binary built to compare with")
    cli = str(tmp_path / "cli")
    py = str(tmp_path / "py")
    sets = ["eval_max_steps=20", "model_pool_rows=500", "rnn_hidden=8", "mlp_hidden=[16]",
            "batch_rows=16"]
    argv = [maple, "train", "--algo", "sac-offline", "--dataset", str(hopper_data), "--env",
            "hopper", "--out", cli, "--kind", "random", "--reduced", "--epochs", "2",
            "--updates", "5", "--rollout-batch", "50", "--eval-episodes", "1", "--models", "3",
            "--dynamics-max-epochs", "1", "--seed", "5", "--quiet"]
    for s in sets:
        argv += ["--set", s]
    subprocess.run(argv, check=True, capture_output=True)
    maple_rs.train("sac-offline", str(hopper_data), "hopper", py, epochs=2, seed=5, **TINY)
    assert read(os.path.join(cli, "config.toml")) == read(os.path.join(py, "config.toml"))
    assert no_time(read(os.path.join(cli, "metrics.csv"))) == \
        no_time(read(os.path.join(py, "metrics.csv")))


def test_varibad_maple_trains_and_acts_like_maple(tmp_path, hopper_data):
    """Table 2's VariBAD-MAPLE from Python: the auxiliary task recorded with its settings,
    its metrics reported to the progress callback, and a recurrent policy loaded back."""
    seen = []
    out = str(tmp_path / "varibad-maple")
    maple_rs.train("varibad-maple", hopper_data, "hopper", out, epochs=2, seed=1,
                   progress=lambda e, m: seen.append(m), set=["vae.kl_weight=0.5"], **TINY)
    cfg = read(os.path.join(out, "config.toml"))
    assert 'algo = "varibad-maple"' in cfg and "[settings.vae]" in cfg and "kl_weight = 0.5" in cfg
    assert all(m["train/vae_state"] >= 0 and m["train/vae_kl"] >= 0 for m in seen)
    policy = maple_rs.load_policy(out, n=2)
    assert policy.algo == "varibad-maple"
    obs = np.zeros((2, 11), np.float32)
    a1 = policy.act(obs)
    assert a1.shape == (2, 3) and np.all(np.abs(a1) <= 1)
    assert policy.hidden_state.shape == (2, 8) and np.any(policy.hidden_state != 0)


def test_varibad_policy_reads_the_previous_reward(tmp_path, hopper_data):
    """Table 2's VariBAD from Python: its extractors read r_{t-1}, so after an episode's first
    step `act` needs each environment's last reward, and the reward moves the state."""
    out = str(tmp_path / "varibad")
    # Whole 1000-step rollouts: 5 of them fill 100 of the 500 pool windows.
    maple_rs.train("varibad", hopper_data, "hopper", out, epochs=1, seed=1,
                   **{**TINY, "rollout_batch": 5})
    cfg = read(os.path.join(out, "config.toml"))
    assert "reward_input = true" in cfg and "bptt_window = 50" in cfg
    policy = maple_rs.load_policy(out, n=2)
    assert policy.reads_reward
    obs = np.full((2, 11), 0.1, np.float32)
    policy.act(obs)  # the first step of an episode needs no reward
    with pytest.raises(ValueError, match="reward="):
        policy.act(obs)
    with pytest.raises(ValueError, match="reward has 1 values"):
        policy.act(obs, reward=[1.0])
    h = policy.hidden_state
    policy.act(obs, reward=[1.0, 1.0])
    h_one = policy.hidden_state
    policy.reset(2)
    policy.act(obs)
    assert np.array_equal(policy.hidden_state, h)
    policy.act(obs, reward=[-3.0, -3.0])
    assert not np.array_equal(policy.hidden_state, h_one)
    policy.reset_at([0])
    # Environment 0 restarted: the reward given for it (its last episode's) is not read.
    policy.act(obs, reward=[9.0, 0.5])
    assert np.array_equal(policy.hidden_state[0], h[0])
    # MAPLE's policy reads no reward and ignores one.
    maple = str(tmp_path / "maple")
    maple_rs.train("maple", hopper_data, "hopper", maple, epochs=1, seed=1, **TINY)
    p = maple_rs.load_policy(maple, n=2)
    assert not p.reads_reward
    a = p.act(obs)
    p.reset(2)
    assert np.array_equal(p.act(obs, reward=[5.0, 5.0]), a)


def test_runs_share_a_fitted_ensemble_through_a_store(tmp_path, hopper_data):
    store = tmp_path / "ensembles"
    runs = [str(tmp_path / name) for name in ("a", "b")]
    # Two runs of one model seed that differ in λ: one fit, linked into both.
    for run, lam in zip(runs, (0.25, 1.0)):
        maple_rs.train("maple", str(hopper_data), "hopper", run, epochs=1, seed=2,
                       ensemble_store=str(store), progress=False, **{"lambda": lam}, **TINY)
    entries = os.listdir(store)
    assert len(entries) == 1, entries
    fitted = read_bytes(os.path.join(store, entries[0], "ensemble.safetensors"))
    for run in runs:
        assert read_bytes(os.path.join(run, "dynamics", "ensemble.safetensors")) == fitted
        assert meta(run)["status"] == "finished"


def read_bytes(path):
    with open(path, "rb") as f:
        return f.read()
