"""The PettingZoo ``ParallelEnv`` of airsep: one agent per flight."""

from __future__ import annotations

import functools
from typing import Any, Dict, Optional

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from . import NUM_ACTIONS, Simulator


class AirsepParallelEnv(ParallelEnv):
    """Agents ``flight_0 .. flight_{N-1}``; each observes its own row of the simulator's
    observation (``obs_layout``, float32) and picks one of the 10 actions. An agent leaves
    (``terminations``) when its flight arrives or exits the sector; the ones still flying
    when the step limit ends the episode are truncated. Rewards are the simulator's
    per-flight rewards (docs/model.md, Reward).

    ``reset(seed=S)`` flies scenario S (the scenario seed of ``airsep-learner simulate
    --seed S``); ``reset()`` without a seed flies the next seed after the previous one,
    starting from the configuration's ``seed``.
    """

    metadata = {"render_modes": ["rgb_array"], "name": "airsep_v0", "is_parallelizable": True}

    def __init__(self, config: Any = None, render_mode: Optional[str] = None, **overrides: Any):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(
                f"render_mode: expected None or 'rgb_array', got {render_mode!r}"
            )
        self.render_mode = render_mode
        self._sim = Simulator(config, record_frames=render_mode == "rgb_array", **overrides)
        n = self._sim.max_flights
        self.possible_agents = [f"flight_{i}" for i in range(n)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list = []
        self._next_seed = self._sim.config_seed
        self._actions = np.zeros(n, dtype=np.int64)
        dim = self._sim.obs_dim
        self._obs_space = {
            a: spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
            for a in self.possible_agents
        }
        self._act_space = {a: spaces.Discrete(NUM_ACTIONS) for a in self.possible_agents}
        self.render_policy_name = "python"

    @property
    def simulator(self) -> Simulator:
        """The underlying :class:`airsep.Simulator` (full state, built-in policies)."""
        return self._sim

    def observation_space(self, agent):
        return self._obs_space[agent]

    def action_space(self, agent):
        return self._act_space[agent]

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None:
            if not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
            self._next_seed = int(seed)
        scenario = self._next_seed
        self._next_seed = (self._next_seed + 1) % (1 << 64)
        self._sim.reset(scenario)
        active = self._sim.active()
        self.agents = [a for a, on in zip(self.possible_agents, active) if on]
        obs = self._sim.observations()
        observations = {a: obs[self._index[a]] for a in self.agents}
        infos = {a: {"seed": scenario} for a in self.agents}
        return observations, infos

    def step(self, actions: Dict[str, Any]):
        if not self.agents:
            raise ValueError("step with no agents left: call reset()")
        self._actions.fill(0)
        for agent, a in actions.items():
            i = self._index.get(agent)
            if i is None:
                raise ValueError(f"actions: unknown agent {agent!r}")
            if isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.integer)):
                arr = np.asarray(a)
                if arr.shape != () or arr.dtype.kind not in "iu":
                    raise ValueError(
                        f"actions[{agent!r}]: expected an integer action 0..{NUM_ACTIONS - 1}, got {a!r}"
                    )
                a = int(arr)
            if not 0 <= int(a) < NUM_ACTIONS:
                raise ValueError(
                    f"actions[{agent!r}]: action {int(a)} out of range 0..{NUM_ACTIONS - 1}"
                )
            self._actions[i] = int(a)
        self._sim.step(self._actions[: self._sim.num_flights])
        obs = self._sim.observations()
        rew = self._sim.rewards()
        term = self._sim.terminal()
        over = self._sim.is_over
        still = self._sim.active()
        statuses = self._sim.statuses()
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for agent in self.agents:
            i = self._index[agent]
            observations[agent] = obs[i]
            rewards[agent] = float(rew[i])
            terminations[agent] = bool(term[i])
            truncations[agent] = bool(over and still[i])
            infos[agent] = {"status": statuses[i]}
        self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() without render_mode: pass render_mode='rgb_array'")
            return None
        # The render command's header shows the episode's final step count; while the
        # episode runs that is not known yet, so the header shows the step limit.
        last = self._sim.step_count if self._sim.is_over else None
        return self._sim.render_rgb(policy=self.render_policy_name, last_step=last)

    def state(self) -> np.ndarray:
        """Every flight's observation, ``[flights, obs_dim]``."""
        return self._sim.observations()

    def close(self):
        pass
