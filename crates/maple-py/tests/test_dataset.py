"""`maple_rs.read_dataset` gives the arrays h5py reads from a D4RL-layout file."""

import h5py
import numpy as np

import maple_rs
from conftest import write_d4rl

KEYS = ("observations", "actions", "rewards", "terminals", "timeouts", "next_observations")


def d4rl_arrays(n=1234, s=11, a=3, seed=0):
    """Random arrays in D4RL's dtypes (float32 columns, bool flags), episodes of varied length."""
    rng = np.random.default_rng(seed)
    terminals = rng.random(n) < 0.01
    timeouts = (np.arange(n) % 200 == 199) & ~terminals
    return {
        "observations": rng.normal(size=(n, s)).astype(np.float32),
        "actions": rng.uniform(-1, 1, (n, a)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminals": terminals,
        "timeouts": timeouts,
        "next_observations": rng.normal(size=(n, s)).astype(np.float32),
    }


def test_arrays_equal_h5py_on_a_d4rl_file(tmp_path):
    path = tmp_path / "hopper-medium-v2.hdf5"
    write_d4rl(path, d4rl_arrays())
    with h5py.File(path, "r") as f:
        want = {k: f[k][()] for k in KEYS}
    got = maple_rs.read_dataset(str(path))
    assert set(got) == set(KEYS)
    for k in KEYS:
        assert got[k].dtype == want[k].dtype, k
        assert got[k].shape == want[k].shape, k
        assert np.array_equal(got[k], want[k]), k
    assert got["observations"].dtype == np.float32 and got["terminals"].dtype == np.bool_


def test_float64_columns_are_narrowed_and_next_observations_are_optional(tmp_path):
    data = d4rl_arrays(n=300, s=17, a=6, seed=1)
    del data["next_observations"]
    wide = dict(data, observations=data["observations"].astype(np.float64) / 3)
    path = tmp_path / "walker2d-wide.hdf5"
    write_d4rl(path, wide)
    got = maple_rs.read_dataset(path)  # a pathlib.Path works too
    assert "next_observations" not in got
    assert got["observations"].dtype == np.float32
    with h5py.File(path, "r") as f:
        assert np.array_equal(got["observations"], f["observations"][()].astype(np.float32))
        assert np.array_equal(got["terminals"], f["terminals"][()])


def test_the_random_hopper_dataset_reads_like_h5py(hopper_data):
    got = maple_rs.read_dataset(str(hopper_data))
    with h5py.File(hopper_data, "r") as f:
        for k in KEYS:
            assert np.array_equal(got[k], f[k][()]), k
    assert got["observations"].shape == (2000, 11)
