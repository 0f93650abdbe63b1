"""Bad input is a Python exception with a clear message, never a crash: `MapleError` for what
the library refuses (files, run directories), `ValueError` for bad arguments."""

import os
import shutil
import subprocess

import h5py
import numpy as np
import pytest

import maple_rs
from conftest import TINY, write_d4rl

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))


def maple_binary():
    """The `maple` command line if built (release, else debug), for message comparisons."""
    for profile in ("release", "debug"):
        path = os.path.join(REPO, "target", profile, "maple")
        if os.path.isfile(path):
            return path
    return shutil.which("maple")


def test_maple_error_is_an_exception_class():
    assert issubclass(maple_rs.MapleError, Exception)
    assert not issubclass(maple_rs.MapleError, OSError)
    assert maple_rs.MapleError.__module__ == "maple_rs"


def test_a_missing_dataset_is_a_maple_error_with_the_inspect_message(tmp_path):
    path = tmp_path / "nothing.hdf5"
    with pytest.raises(maple_rs.MapleError) as e:
        maple_rs.read_dataset(str(path))
    msg = str(e.value)
    assert str(path) in msg
    assert msg.count("No such file or directory") == 1, msg  # each fact once
    maple = maple_binary()
    if maple is None:
        pytest.skip("no `maple` binary built to compare the message with")
    out = subprocess.run([maple, "inspect", str(path)], capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.strip() == f"error: {msg}"


def test_malformed_datasets_are_maple_errors(tmp_path):
    text = tmp_path / "notes.hdf5"
    text.write_text("not an HDF5 file")
    with pytest.raises(maple_rs.MapleError):
        maple_rs.read_dataset(str(text))
    # Rows that do not match: 10 observations, 9 actions.
    short = tmp_path / "short.hdf5"
    write_d4rl(short, {
        "observations": np.zeros((10, 11), np.float32),
        "actions": np.zeros((9, 3), np.float32),
        "rewards": np.zeros(10, np.float32),
        "terminals": np.zeros(10, bool),
    })
    with pytest.raises(maple_rs.MapleError, match="actions"):
        maple_rs.read_dataset(str(short))
    # No `rewards` at all.
    missing = tmp_path / "missing.hdf5"
    with h5py.File(missing, "w") as f:
        f["observations"] = np.zeros((4, 11), np.float32)
        f["actions"] = np.zeros((4, 3), np.float32)
    with pytest.raises(maple_rs.MapleError, match="rewards"):
        maple_rs.read_dataset(str(missing))
    # NaN observations are refused (as `maple train` refuses them).
    nan = tmp_path / "nan.hdf5"
    write_d4rl(nan, {
        "observations": np.full((4, 11), np.nan, np.float32),
        "actions": np.zeros((4, 3), np.float32),
        "rewards": np.zeros(4, np.float32),
        "terminals": np.zeros(4, bool),
    })
    with pytest.raises(maple_rs.MapleError):
        maple_rs.read_dataset(str(nan))


def test_bad_observations_to_act_are_value_errors(maple_run):
    p = maple_rs.load_policy(str(maple_run))
    bad = [
        (np.zeros((1, 10), np.float32), "shape"),
        (np.zeros(11, np.float32), "shape"),
        (np.zeros((1, 11, 1), np.float32), "shape"),
        (np.zeros((1, 11), np.int64), "float32 or float64"),
        ([[0.0] * 11], "numpy array"),
        (np.zeros((2, 11), np.float32), "reset\\(2\\)"),  # state kept for 1 environment
        (np.zeros((0, 11), np.float32), "positive"),
    ]
    for obs, match in bad:
        with pytest.raises(ValueError, match=match):
            p.act(obs)
    # The policy still works afterwards, and its state was not advanced by the refusals.
    fresh = maple_rs.load_policy(str(maple_run))
    x = np.ones((1, 11), np.float32)
    assert np.array_equal(p.act(x), fresh.act(x))
    with pytest.raises(ValueError, match="out of range"):
        p.reset_at([1])
    with pytest.raises(ValueError, match="non-negative"):
        p.reset_at([-1])
    with pytest.raises(ValueError, match="positive"):
        p.reset(0)


def test_bad_run_directories_are_maple_errors(tmp_path, maple_run):
    with pytest.raises(maple_rs.MapleError, match="not a run directory"):
        maple_rs.load_policy(str(tmp_path / "nowhere"))
    with pytest.raises(maple_rs.MapleError, match="config.toml"):
        maple_rs.load_policy(str(tmp_path))
    with pytest.raises(maple_rs.MapleError, match="checkpoint"):
        maple_rs.load_policy(str(maple_run), checkpoint="checkpoints/none.safetensors")
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"garbage")
    with pytest.raises(maple_rs.MapleError, match="garbage.safetensors"):
        maple_rs.load_policy(str(maple_run), checkpoint=str(garbage))
    with pytest.raises(maple_rs.MapleError):
        maple_rs.evaluate(str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match="episodes"):
        maple_rs.evaluate(str(maple_run), episodes=0)


def test_bad_train_arguments_are_value_errors(tmp_path, hopper_data):
    out = str(tmp_path / "run")
    data = str(hopper_data)
    cases = [
        (dict(algo="ppo"), "unknown algo"),
        (dict(env="ant"), "unknown env"),
        (dict(preset="fast"), "unknown preset"),
        (dict(kind="expert"), "unknown kind"),
        (dict(epochs=-1), "epochs must be a non-negative int"),
        (dict(epochs="2"), "epochs must be a non-negative int"),
        (dict(reduced=1), "reduced must be a bool"),
        (dict(no_such_setting=3), "no_such_setting"),
        (dict(rnn_hidden="wide"), "rnn_hidden"),
        (dict(eval_max_steps=object()), "eval_max_steps"),
        (dict(progress=3), "progress must be True, False or a callable"),
        (dict(set=["nokey"]), "KEY=VALUE"),
    ]
    for kw, match in cases:
        args = dict(algo="maple", dataset=data, env="hopper", out=out)
        args.update({k: kw.pop(k) for k in list(kw) if k in args})
        with pytest.raises(ValueError, match=match):
            maple_rs.train(args["algo"], args["dataset"], args["env"], args["out"], **kw)
    assert not os.path.exists(out), "a refused call must not create the run directory"


def test_library_refusals_in_train_are_maple_errors(tmp_path, hopper_data, sac_run):
    with pytest.raises(maple_rs.MapleError, match="missing.hdf5"):
        maple_rs.train("sac-offline", str(tmp_path / "missing.hdf5"), "hopper",
                       str(tmp_path / "r"), epochs=1, **TINY)
    # The SAC run's directory holds another run (other epochs): refused, never overwritten.
    with pytest.raises(maple_rs.MapleError, match="different run"):
        maple_rs.train("sac-offline", str(hopper_data), "hopper", str(sac_run), epochs=3,
                       seed=1, **TINY)
    # Walker2d with Hopper's data: the dimensions do not match.
    with pytest.raises(maple_rs.MapleError, match="walker2d"):
        maple_rs.train("sac-offline", str(hopper_data), "walker2d", str(tmp_path / "w"),
                       epochs=1, **TINY)
