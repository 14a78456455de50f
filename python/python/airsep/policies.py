"""The built-in policies, callable on a simulator's current state.

Each takes a :class:`airsep.VecEnv` (returns int64 actions ``[K, max_flights]``) or a
:class:`airsep.Simulator` (returns ``[flights]``), and decides from the simulator's full
state exactly as ``airsep-learner eval --policy NAME`` does; pass ``shield=True`` for the
``NAME+shield`` variant (the one-step exit shield)::

    env = airsep.VecEnv(64)
    env.reset(seed=1)
    while True:
        obs, active, rew, term, trunc = env.step(airsep.policies.mvp(env))
"""

from __future__ import annotations

import numpy as np

__all__ = ["none", "roa", "mvp", "dqn", "by_name"]


def by_name(env, name: str) -> np.ndarray:
    """The actions of the built-in policy ``name`` (``none``, ``roa``, ``mvp``, ``dqn``,
    optionally ``+shield``) for ``env``'s current state."""
    return env.policy_actions(name)


def _named(base: str):
    def policy(env, shield: bool = False) -> np.ndarray:
        return env.policy_actions(base + ("+shield" if shield else ""))

    policy.__name__ = base
    return policy


none = _named("none")
none.__doc__ = "No manoeuvre: every flight keeps its track and speed (action 0)."
roa = _named("roa")
roa.__doc__ = "The Rules of the Air: give way to the right, overtake on the right."
mvp = _named("mvp")
mvp.__doc__ = "Modified Voltage Potential (BlueSky's state-based resolution)."
dqn = _named("dqn")
dqn.__doc__ = (
    "The shipped DQN model (models/airsep-dqn.bin, or $AIRSEP_MODEL), greedy; the "
    "environment must write its observation layout (thesis35)."
)
