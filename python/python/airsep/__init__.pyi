"""Type stubs of the airsep package (the implementation is in __init__.py)."""

import os
from typing import Any, Callable, Dict, List, Optional, Union

import numpy as np
import numpy.typing as npt

from . import _airsep
from . import policies as policies

NUM_ACTIONS: int
ACTION_NAMES: List[str]
POLICY_NAMES: List[str]
SHIPPED_MODEL: str

PathLike = Union[str, os.PathLike]
Policy = Callable[[npt.NDArray[np.float32]], npt.ArrayLike]

class VecEnv(_airsep.VecEnv):
    def pop_finished(self) -> List[Dict[str, Any]]: ...

class Simulator(_airsep.Simulator):
    def metrics(self) -> Dict[str, Any]: ...

def resolve_config(config: Any = None, **overrides: Any) -> str: ...
def parallel_env(
    config: Any = None, render_mode: Optional[str] = None, **overrides: Any
) -> Any: ...
def evaluate(
    policy: Union[str, PathLike, Policy],
    episodes: int = 100,
    seed: int = 1,
    config: Any = None,
    *,
    checkpoint: Optional[PathLike] = None,
    name: Optional[str] = None,
    **overrides: Any,
) -> Dict[str, Any]: ...
def load_model(path: PathLike) -> Dict[str, Any]: ...
def save_model(
    path: PathLike,
    weights: Any,
    biases: Any = None,
    layout: str = "thesis35",
    provenance: str = "",
) -> None: ...
def forward(
    model: Dict[str, Any], obs: npt.ArrayLike, exact: bool = False
) -> npt.NDArray[np.float32]: ...
def model_policy(model: Dict[str, Any], exact: bool = False) -> Policy: ...
