"""maple_rs: MAPLE (offline model-based adaptable policy learning) from Python.

The compiled extension ``maple_rs._native`` (Rust, PyO3) does the work; this package re-exports
it. See docs/PYTHON.md in the maple-rs repository.

- ``load_policy(run_dir)`` -> ``Policy``: a finished run's agent acting on NumPy observations,
  exactly as the Rust evaluation acts (MAPLE's GRU state and previous action kept per env).
- ``read_dataset(path)`` -> dict of NumPy arrays (D4RL HDF5, Minari, ``.npz``).
- ``train(algo, dataset, env, out, **settings)`` -> the run directory (as ``maple train``).
- ``evaluate(run_dir, ...)`` -> the Rust evaluation's returns, optionally every step.
- ``report(runs)``, ``sweep_plan(file)``, ``sweep_cells(file)`` -> what ``maple report`` and
  ``maple sweep plan|report`` read and tabulate, as dicts and lists.
- ``MapleError``: what the library reports (same message as the ``maple`` command line).

MuJoCo: the extension links ``libmujoco.so.3.17.0`` from the ``mujoco==3.17.0`` wheel (its
rpath is ``$ORIGIN/../mujoco``). The model XMLs are read from ``$MAPLE_MUJOCO_ASSETS``; when it
is unset and the repository's ``third_party/mujoco/assets`` (which the module was built from)
is missing, it is set here to Gymnasium's ``gymnasium/envs/mujoco/assets`` (the same files).
"""

import importlib.util as _importlib_util
import os as _os

from . import _native
from ._native import (
    MapleError,
    Policy,
    evaluate,
    load_policy,
    read_dataset,
    report,
    sweep_cells,
    sweep_plan,
    train,
)

__version__ = _native.__version__

__all__ = [
    "MapleError",
    "Policy",
    "evaluate",
    "load_policy",
    "read_dataset",
    "report",
    "sweep_cells",
    "sweep_plan",
    "train",
]


def _point_at_mujoco_assets() -> None:
    """Sets ``MAPLE_MUJOCO_ASSETS`` to Gymnasium's model XMLs when nothing else has them."""
    if "MAPLE_MUJOCO_ASSETS" in _os.environ:
        return
    if _os.path.isfile(_os.path.join(_native.default_mujoco_assets(), "hopper.xml")):
        return
    spec = _importlib_util.find_spec("gymnasium")
    if spec is None or not spec.submodule_search_locations:
        return
    for root in spec.submodule_search_locations:
        assets = _os.path.join(root, "envs", "mujoco", "assets")
        if _os.path.isfile(_os.path.join(assets, "hopper.xml")):
            _os.environ["MAPLE_MUJOCO_ASSETS"] = assets
            return


_point_at_mujoco_assets()
