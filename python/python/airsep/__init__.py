"""airsep: a fast 2D aircraft conflict-avoidance simulator, its geometric baselines,
the paired evaluation of ``airsep-learner eval`` and the trained DQN models, from Python.

Everything here wraps the Rust library ``airsep`` (no re-implementation):

- :class:`VecEnv` steps K simulators per call into preallocated numpy buffers.
- :func:`parallel_env` is a PettingZoo ``ParallelEnv`` (one agent per flight).
- :mod:`airsep.policies` holds the baselines ``none``, ``roa``, ``mvp`` and ``dqn``.
- :func:`evaluate` flies the same scenarios as ``airsep-learner eval`` and returns the
  same report as its ``--json``.
- :func:`load_model` / :func:`save_model` read and write model files as numpy arrays.

Configuration: every function that builds a simulator takes ``config`` (None for the
defaults, a path to a TOML file as ``airsep-learner --config`` reads, or a dict shaped
like it) and keyword overrides of any TOML value: a bare field name (``flights=20``,
``obs_layout="boundary40"``, ``k_track=0.2``), a sub-dict (``reward={"k_exit": 5}``,
``dqn={...}``) or, through ``**{"train.exit_shield": True}``, a dotted key. A bad key or
value raises ``ValueError`` naming the field.
"""

from __future__ import annotations

import json
import os
import tempfile
from typing import Any, Callable, Dict, List, Optional, Union

import numpy as np

from . import _airsep
from ._airsep import ACTION_NAMES, NUM_ACTIONS, POLICY_NAMES
from . import policies

__all__ = [
    "VecEnv",
    "Simulator",
    "parallel_env",
    "policies",
    "evaluate",
    "load_model",
    "save_model",
    "forward",
    "model_policy",
    "resolve_config",
    "NUM_ACTIONS",
    "ACTION_NAMES",
    "POLICY_NAMES",
    "SHIPPED_MODEL",
]

PathLike = Union[str, "os.PathLike[str]"]


class VecEnv(_airsep.VecEnv):
    """K simulators of one configuration, stepped together with the GIL released.

    ``VecEnv(num_envs, config=None, seed=0, **overrides)``. Buffers (the same numpy arrays
    on every call; copy what you keep):

    - ``obs``: float32 ``[K, max_flights, obs_dim]``, zeros for flights not flying;
    - ``active``: bool ``[K, max_flights]``, the flights that act on the next step;
    - ``rewards``, ``terminations`` (arrived or exited), ``truncations`` (still flying when
      the step limit ended the episode): ``[K, max_flights]`` for the last step;
    - ``episode_done``: bool ``[K]``, the simulators whose episode ended in the last step
      (they were reset: ``obs`` is the new episode's, ``final_obs`` the ended one's);
    - ``episode_seeds``: uint64 ``[K]``, each simulator's scenario seed.

    ``reset(seed=None)`` starts env k on scenario ``seed + k``; an ended episode is
    replaced by the next unused seed. ``step(actions)`` takes integers ``[K, max_flights]``
    (entries of flights not active are ignored) and returns
    ``(obs, active, rewards, terminations, truncations)``. ``step_policy(name)`` steps
    every simulator with a built-in policy instead (``"mvp_bs"`` too, with its continuous
    commands) and returns the same.
    """

    def pop_finished(self) -> List[Dict[str, Any]]:
        """The episodes finished since the last call: ``[{"seed": S, "metrics": {...}}]``."""
        return json.loads(self.pop_finished_json())


class Simulator(_airsep.Simulator):
    """One simulator, one episode at a time (what :func:`parallel_env` steps).

    ``Simulator(config=None, record_frames=False, **overrides)``; ``reset(seed)``,
    ``step(actions)``, then ``observations()``, ``active()``, ``rewards()``,
    ``terminal()``, ``statuses()``, ``metrics()``; ``render_rgb()`` with
    ``record_frames=True``.
    """

    def metrics(self) -> Dict[str, Any]:
        """The episode's metrics so far (final once ``is_over``)."""
        return json.loads(self.metrics_json())


def resolve_config(config: Any = None, **overrides: Any) -> str:
    """The resolved configuration as TOML text (as ``runs/NAME/config.toml`` holds it)."""
    return _airsep.resolve_config(config, **overrides)


def parallel_env(config: Any = None, render_mode: Optional[str] = None, **overrides: Any):
    """A PettingZoo ``ParallelEnv``: one agent ``flight_i`` per flight; agents leave when
    they arrive or exit. Needs ``pettingzoo`` and ``gymnasium`` (``pip install
    airsep[pettingzoo]``). ``render_mode="rgb_array"`` makes ``render()`` return the
    picture ``airsep-learner render`` draws."""
    from .pettingzoo_env import AirsepParallelEnv

    return AirsepParallelEnv(config=config, render_mode=render_mode, **overrides)


def evaluate(
    policy: Union[str, PathLike, Callable[[np.ndarray], np.ndarray]],
    episodes: int = 100,
    seed: int = 1,
    config: Any = None,
    *,
    checkpoint: Optional[PathLike] = None,
    name: Optional[str] = None,
    **overrides: Any,
) -> Dict[str, Any]:
    """Flies ``episodes`` episodes on scenario seeds ``seed, seed+1, ...`` and returns the
    report ``airsep-learner eval --policy P --episodes E --seed S --json`` writes.

    ``policy`` is a built-in name (``none``, ``roa``, ``mvp``, ``dqn`` = the shipped model
    or ``checkpoint``, each optionally ``+shield``), a model or checkpoint file path, or a
    callable ``obs[N, obs_dim] float32 -> actions[N]`` over the N flights still flying.
    A model sets the observation layout, as the CLI does.
    """
    if isinstance(policy, os.PathLike):
        policy = os.fspath(policy)
    ckpt = os.fspath(checkpoint) if checkpoint is not None else None
    text = _airsep.evaluate(policy, episodes, seed, config, ckpt, name, **overrides)
    return json.loads(text)


def load_model(path: PathLike) -> Dict[str, Any]:
    """The network of a model file or training checkpoint as numpy arrays.

    Returns a dict: ``layout`` (observation layout name), ``obs_dim``, ``sizes`` (layer
    sizes, input first), ``weights`` (float32 arrays of shape (out, in), PyTorch's
    ``nn.Linear.weight`` convention), ``biases`` (float32 (out,)), ``kind`` ("model" or
    "checkpoint") and ``provenance``. ReLU after every layer but the last.
    """
    return _airsep.load_model(os.fspath(path))


def save_model(
    path: PathLike,
    weights: Any,
    biases: Any = None,
    layout: str = "thesis35",
    provenance: str = "",
) -> None:
    """Writes a model file that ``airsep-learner eval --policy dqn --checkpoint PATH``
    (and :func:`evaluate`) reads. ``weights``/``biases`` as :func:`load_model` returns
    them; or pass that whole dict as ``weights``."""
    if isinstance(weights, dict):
        model = weights
        weights, biases = model["weights"], model["biases"]
        layout = model.get("layout", layout)
        provenance = provenance or (model.get("provenance") or "")
    if biases is None:
        raise ValueError("biases: expected a list of arrays, one per layer")
    _airsep.save_model(os.fspath(path), weights, biases, layout, provenance)


def forward(model: Dict[str, Any], obs: np.ndarray, exact: bool = False) -> np.ndarray:
    """Q-values ``[N, num_actions]`` (float32) of a :func:`load_model` network for
    ``obs[N, obs_dim]``, in numpy.

    ``exact=False`` uses numpy's matrix product (fast; equal to the library's network to
    rounding). ``exact=True`` follows the library's AVX2/FMA kernel operation by operation
    (start from the bias, then one fused multiply-add per input, in input order), which
    gives bit-identical Q-values on a CPU with AVX2 and FMA, hence exactly the greedy
    actions of the ``dqn`` policy; it is some 30x slower.
    """
    x = np.asarray(obs, dtype=np.float32)
    if x.ndim != 2 or x.shape[1] != model["sizes"][0]:
        raise ValueError(
            f"obs: expected shape (N, {model['sizes'][0]}), got {tuple(x.shape)}"
        )
    layers = list(zip(model["weights"], model["biases"]))
    for k, (w, b) in enumerate(layers):
        if exact:
            # f32 x f32 products are exact in f64; one rounding to f32 per addition is
            # then the single rounding of a fused multiply-add.
            products = x.astype(np.float64)[:, :, None] * w.T.astype(np.float64)[None]
            z = np.broadcast_to(b, (x.shape[0], b.shape[0])).astype(np.float32)
            acc = np.empty(z.shape, np.float64)
            for i in range(w.shape[1]):
                np.add(products[:, i], z, out=acc)
                z = acc.astype(np.float32)
            x = z
        else:
            x = x @ w.T + b
        if k < len(layers) - 1:
            x = np.maximum(x, np.float32(0.0))
    return x


def model_policy(model: Dict[str, Any], exact: bool = False) -> Callable[[np.ndarray], np.ndarray]:
    """A greedy policy ``obs[N, obs_dim] -> actions[N]`` from a :func:`load_model`
    network, pure numpy (for :func:`evaluate` or your own loop); ``exact`` as in
    :func:`forward`."""

    def act(obs: np.ndarray) -> np.ndarray:
        return np.argmax(forward(model, obs, exact=exact), axis=1)

    act.__name__ = "numpy-dqn"
    return act


def _shipped_model_path() -> str:
    data = _airsep.shipped_model_bytes()
    for folder in (os.path.join(os.path.dirname(__file__), "models"),
                   os.path.join(tempfile.gettempdir(), "airsep-%d" % os.getuid())):
        here = os.path.join(folder, "airsep-dqn.bin")
        try:
            if not (os.path.isfile(here) and open(here, "rb").read() == data):
                os.makedirs(folder, exist_ok=True)
                tmp = here + ".tmp%d" % os.getpid()
                with open(tmp, "wb") as f:
                    f.write(data)
                os.replace(tmp, here)
            return here
        except OSError:
            continue
    raise OSError("no writable folder for the shipped model file")


def __getattr__(name: str) -> Any:
    # SHIPPED_MODEL: a file path of the shipped model, written out on first use.
    if name == "SHIPPED_MODEL":
        return _shipped_model_path()
    raise AttributeError(f"module 'airsep' has no attribute {name!r}")
