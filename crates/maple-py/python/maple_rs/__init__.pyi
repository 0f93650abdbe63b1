"""Type stubs of maple_rs (the compiled maple_rs._native, re-exported)."""

from os import PathLike
from typing import Any, Callable, Dict, List, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike[str]]

__version__: str

class MapleError(Exception):
    """A maple-rs library error, with the message the ``maple`` command line prints."""

class Policy:
    """A trained policy loaded from a run directory, acting like ``maple eval`` does.

    MAPLE's policy keeps a GRU state and the previous action per environment (zero after
    ``reset``); the SAC baselines are stateless. Observations are raw (nothing is normalised).
    """

    def __init__(
        self,
        run_dir: _Path,
        checkpoint: Optional[_Path] = None,
        n: int = 1,
        seed: int = 0,
    ) -> None: ...
    def reset(self, n: Optional[int] = None, seed: Optional[int] = None) -> None:
        """``n`` fresh environments (default: as many as now); ``seed`` restarts sampling."""
    def reset_at(self, indices: List[int]) -> None:
        """Fresh state for the environments at ``indices`` only."""
    def act(
        self,
        obs: npt.NDArray[Union[np.float32, np.float64]],
        deterministic: bool = True,
        seed: Optional[int] = None,
        reward: Optional[Sequence[float]] = None,
    ) -> npt.NDArray[np.float32]:
        """Actions ``[n, A]`` float32 for observations ``[n, S]`` (float32 or float64);
        ``reward``: each environment's last reward, needed after an episode's first step when
        ``reads_reward`` (``varibad``)."""
    @property
    def obs_dim(self) -> int: ...
    @property
    def act_dim(self) -> int: ...
    @property
    def hidden_dim(self) -> int: ...
    @property
    def context_dim(self) -> int: ...
    @property
    def reads_reward(self) -> bool:
        """Whether the context extractors read the previous reward (``varibad``)."""
    @property
    def n_envs(self) -> int: ...
    @property
    def algo(self) -> str:
        """``maple``, ``mopo``, ``mopo-loose``, ``sac-offline``, ``varibad-maple`` or ``varibad``."""
    @property
    def task(self) -> str:
        """``hopper``, ``halfcheetah`` or ``walker2d``."""
    @property
    def run_dir(self) -> str: ...
    @property
    def checkpoint(self) -> str: ...
    @property
    def updates(self) -> int: ...
    @property
    def hidden_state(self) -> npt.NDArray[np.float32]:
        """A copy of the recurrent state ``[n, hidden_dim]`` the next ``act`` starts from."""
    @property
    def context(self) -> npt.NDArray[np.float32]:
        """A copy of the context ``z`` ``[n, context_dim]`` the last ``act`` used."""
    @property
    def last_action(self) -> npt.NDArray[np.float32]:
        """A copy of the previous actions ``[n, act_dim]`` (``[n, 0]`` for plain SAC)."""

def load_policy(
    run_dir: _Path,
    checkpoint: Optional[_Path] = None,
    n: int = 1,
    seed: int = 0,
) -> Policy:
    """Loads the agent of a finished run (``maple train --out run_dir``)."""

def read_dataset(path: _Path) -> Dict[str, np.ndarray]:
    """``observations``, ``actions``, ``rewards`` (float32), ``terminals``, ``timeouts`` (bool),
    and ``next_observations`` when present, from a D4RL HDF5 file, a Minari folder or an
    ``.npz`` archive. Raises ``MapleError``."""

def train(
    algo: str,
    dataset: _Path,
    env: str,
    out: _Path,
    *,
    progress: Union[bool, Callable[[int, Dict[str, float]], Any], None] = True,
    until_epoch: Optional[int] = None,
    epochs: Optional[int] = None,
    updates: Optional[int] = None,
    rollout_batch: Optional[int] = None,
    eval_episodes: Optional[int] = None,
    eval_every: Optional[int] = None,
    checkpoint_every: Optional[int] = None,
    models: Optional[int] = None,
    maple_200: Optional[bool] = None,
    kind: Optional[str] = None,
    dynamics_max_epochs: Optional[int] = None,
    seed: Optional[int] = None,
    dynamics_seed: Optional[int] = None,
    preset: Optional[str] = None,
    reduced: Optional[bool] = None,
    config: Optional[_Path] = None,
    set: Optional[Union[Dict[str, Any], List[str]]] = None,
    **settings: Any,
) -> str:
    """Trains like ``maple train`` and returns the run directory ``out``.

    ``progress=True`` (the default) writes a line per ensemble-fit epoch and per training
    epoch to ``sys.stderr``; ``False`` is silent; a callable ``progress(epoch, metrics)`` is
    called after every training epoch instead (nothing printed). ``reduced=True`` is one small
    budget: 2 epochs x 50 updates, small networks, and a 5-member ensemble fitted for at most 8
    epochs unless ``models`` / ``dynamics_max_epochs`` say otherwise."""

def evaluate(
    run_dir: _Path,
    episodes: int = 10,
    seed: int = 0,
    max_steps: int = 1000,
    envs: int = 10,
    checkpoint: Optional[_Path] = None,
    trace: bool = False,
) -> Dict[str, Any]:
    """The Rust evaluation of a run (as ``maple eval``), with every step when ``trace``."""

def report(runs: Sequence[_Path]) -> Dict[str, Any]:
    """The runs under ``runs`` grouped as ``maple report`` groups them: ``groups`` (``task``,
    ``dataset``, ``label``, ``runs``, ``curve``), ``skipped``, ``data_scores``, ``markdown``."""

def sweep_plan(file: _Path) -> Dict[str, Any]:
    """Every run of a sweep file and where it stands (as ``maple sweep plan``): ``dir``,
    ``runs`` (``id``, ``dir``, ``algo``, ``state``, ``epochs``, ``epochs_done``, ``label``,
    ``values``), ``duplicates``, ``missing_data``, ``ensembles``."""

def sweep_cells(file: _Path) -> Dict[str, Any]:
    """A sweep's Table 3 cells (as ``maple sweep report``): ``axes``, ``cells`` (``task``,
    ``setting``, ``scores``, ``mean``, ``standard_error``), ``left_out``, ``markdown``."""
