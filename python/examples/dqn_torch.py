"""CleanRL-style single-file PyTorch DQN on ``airsep.VecEnv``.

The peer of ``airsep-learner train --inline``: the same network, loss, optimiser,
replay, target update, exploration schedule and replay ratio as airsep's default
configuration (the ``[dqn]`` and ``[train]`` sections of a run's ``config.toml``), every
value in :class:`Args` below. Each flight is an agent sharing one Q-network (parameter
sharing); each flight that acted in a step gives one transition.

    pip install -r python/examples/requirements-torch.txt ./python
    python python/examples/dqn_torch.py --minutes 5 --out dqn_torch.bin
    airsep-learner eval --policy dqn --checkpoint dqn_torch.bin --episodes 1000 --seed 1

It runs on one thread (``torch.set_num_threads(1)``) so that a comparison with the Rust
trainer, itself single-threaded by default, compares implementations and not cores.
At the end it prints one JSON line of throughput figures (``--stats-json`` also writes
it to a file) and saves the network with ``airsep.save_model``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections import deque
from dataclasses import dataclass
from typing import List, Tuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

import airsep


@dataclass
class Args:
    """Every hyperparameter, its default and meaning.

    Fields named as in airsep's configuration (``dqn.*``, ``train.*``) take airsep's
    defaults; ``python/tests/test_examples.py`` checks that they still do.
    """

    # ---- [dqn]: the learning algorithm ----
    hidden_sizes: Tuple[int, ...] = (64, 64, 64)
    """Hidden layers between the observation and the 10 Q-values, each with a ReLU."""
    lr: float = 1e-4
    """Adam learning rate."""
    adam_beta1: float = 0.9
    """Adam first-moment decay rate."""
    adam_beta2: float = 0.999
    """Adam second-moment decay rate."""
    adam_eps: float = 1e-8
    """Adam denominator epsilon."""
    huber_beta: float = 1.0
    """Huber (smooth L1) threshold between the quadratic and linear parts, in TD error."""
    gamma: float = 0.98
    """Discount factor of the TD target."""
    batch_size: int = 64
    """Transitions per learn step."""
    replay_capacity: int = 10_000
    """Replay buffer capacity in transitions; the oldest is overwritten when full."""
    target_update_every: int = 10
    """Learn steps between target-network updates."""
    tau: float = 1.0
    """Target update: target = tau * online + (1 - tau) * target; 1 is a hard copy."""
    eps_min: float = 0.1
    """Exploration floor."""
    eps_max: float = 1.0
    """Exploration at the first environment step."""
    eps_decay: float = 1e-4
    """eps(n) = eps_min + (eps_max - eps_min) * exp(-eps_decay * n), n = env steps so far."""
    learning_starts: int = 1_000
    """Transitions in replay before the first learn step."""

    # ---- [train]: the schedule ----
    replay_ratio: float = 6.4
    """Transitions sampled per transition inserted: each inserted transition (once
    learning has started) earns replay_ratio / batch_size learn steps."""
    minutes: float = 10.0
    """Wall-clock budget in minutes (0: none)."""
    env_steps: int = 0
    """Environment-step budget (0: none). An env step is one step of one simulator."""

    # ---- this script only ----
    seed: int = 0
    """Seeds torch, the exploration draws and the training scenarios."""
    num_envs: int = 1
    """Simulators stepped per VecEnv call (the Rust inline trainer flies one)."""
    torch_threads: int = 1
    """torch.set_num_threads: one, as the Rust learner's default learner_threads = 1."""
    out: str = "dqn_torch.bin"
    """Where the trained network is saved (airsep model file)."""
    stats_json: str = ""
    """If set, the final throughput figures are also written to this file."""
    log_every_s: float = 30.0
    """Seconds between progress lines on stderr."""


def parse_args(argv: List[str]) -> Args:
    """Args from the command line: one ``--name`` flag per field (``--hidden-sizes 64,64``)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for field in dataclasses.fields(Args):
        flag = "--" + field.name.replace("_", "-")
        if field.name == "hidden_sizes":
            parser.add_argument(flag, default=",".join(map(str, field.default)))
        else:
            parser.add_argument(flag, type=type(field.default), default=field.default)
    ns = parser.parse_args(argv)
    values = vars(ns)
    try:
        values["hidden_sizes"] = tuple(int(s) for s in values["hidden_sizes"].split(","))
    except ValueError:
        parser.error(f"--hidden-sizes: expected comma-separated integers, got {ns.hidden_sizes!r}")
    args = Args(**values)
    if args.minutes <= 0 and args.env_steps <= 0:
        parser.error("--minutes and --env-steps are both 0: give at least one budget")
    return args


class QNetwork(nn.Module):
    """obs_dim -> hidden... -> n_actions, ReLU between layers (nn.Linear, as airsep's layout)."""

    def __init__(self, obs_dim: int, hidden_sizes: Tuple[int, ...], n_actions: int):
        super().__init__()
        sizes = [obs_dim, *hidden_sizes, n_actions]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers[:-1]:
            x = F.relu(layer(x))
        return self.layers[-1](x)


class Replay:
    """Uniform ring buffer of (obs, action, reward, next_obs, done)."""

    def __init__(self, capacity: int, obs_dim: int):
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros(capacity, np.int64)
        self.rewards = np.zeros(capacity, np.float32)
        self.dones = np.zeros(capacity, np.float32)
        self.capacity, self.pos, self.size = capacity, 0, 0

    def add(self, obs, actions, rewards, next_obs, dones) -> None:
        """Appends a batch of transitions (wrapping around when full)."""
        n = len(actions)
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx], self.next_obs[idx] = obs, next_obs
        self.actions[idx], self.rewards[idx], self.dones[idx] = actions, rewards, dones
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, rng: np.random.Generator, batch: int):
        """batch transitions drawn uniformly with replacement, as torch tensors."""
        idx = rng.integers(0, self.size, batch)
        return (
            torch.from_numpy(self.obs[idx]),
            torch.from_numpy(self.actions[idx]),
            torch.from_numpy(self.rewards[idx]),
            torch.from_numpy(self.next_obs[idx]),
            torch.from_numpy(self.dones[idx]),
        )


def epsilon(args: Args, env_steps: int) -> float:
    """Exploration rate after env_steps environment steps (thesis eq. 1.13)."""
    return args.eps_min + (args.eps_max - args.eps_min) * math.exp(-args.eps_decay * env_steps)


def save(args: Args, q: QNetwork, obs_layout: str, provenance: str) -> None:
    """Writes the network in the file format ``airsep-learner eval --checkpoint`` reads."""
    weights = [layer.weight.detach().numpy().astype(np.float32) for layer in q.layers]
    biases = [layer.bias.detach().numpy().astype(np.float32) for layer in q.layers]
    airsep.save_model(args.out, weights, biases, layout=obs_layout, provenance=provenance)


def train(args: Args) -> dict:
    """Trains until a budget is spent; returns the throughput figures."""
    torch.set_num_threads(args.torch_threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)

    # Training scenarios start at a seed far from the evaluation's 1..1000.
    env = airsep.VecEnv(args.num_envs, seed=1_000_000_000 + args.seed * 1_000_000)
    obs_dim, n_actions = env.obs_dim, env.num_actions
    q = QNetwork(obs_dim, args.hidden_sizes, n_actions)
    target = QNetwork(obs_dim, args.hidden_sizes, n_actions)
    target.load_state_dict(q.state_dict())
    optimizer = torch.optim.Adam(
        q.parameters(), lr=args.lr, betas=(args.adam_beta1, args.adam_beta2), eps=args.adam_eps
    )
    replay = Replay(args.replay_capacity, obs_dim)

    obs, active = env.reset()
    env_steps = learn_steps = transitions = episodes = 0
    learn_credit = 0.0
    successes: deque = deque(maxlen=100)
    start = last_log = time.monotonic()
    deadline = start + args.minutes * 60.0 if args.minutes > 0 else math.inf
    loss_value = torch.tensor(float("nan"))

    while True:
        if time.monotonic() >= deadline or (args.env_steps and env_steps >= args.env_steps):
            break
        # Act: epsilon-greedy per flight, on the flights that act this step.
        prev_obs, prev_active = obs[active], active.copy()
        eps = epsilon(args, env_steps)
        with torch.no_grad():
            greedy = q(torch.from_numpy(prev_obs)).argmax(1).numpy()
        explore = rng.random(len(greedy)) < eps
        chosen = np.where(explore, rng.integers(0, n_actions, len(greedy)), greedy)
        actions = np.zeros(active.shape, np.int64)
        actions[prev_active] = chosen

        obs, active, rewards, terminated, _truncated = env.step(actions)
        env_steps += args.num_envs

        # Store: an ended episode's next observation is in final_obs (obs was reset);
        # arrivals and exits end the return, the step limit bootstraps.
        done_envs = env.episode_done
        next_obs = np.where(done_envs[:, None, None], env.final_obs, obs)
        n_new = int(prev_active.sum())
        replay.add(
            prev_obs,
            chosen,
            rewards[prev_active],
            next_obs[prev_active],
            terminated[prev_active].astype(np.float32),
        )
        transitions += n_new
        if replay.size >= args.learning_starts:
            learn_credit += n_new * args.replay_ratio / args.batch_size
        if done_envs.any():
            for ep in env.pop_finished():
                successes.append(ep["metrics"]["simultaneous_conflicts"] == 0)
                episodes += 1

        # Learn: the steps this step's transitions earned.
        while learn_credit >= 1.0 and replay.size >= max(args.learning_starts, 1):
            b_obs, b_act, b_rew, b_next, b_done = replay.sample(rng, args.batch_size)
            with torch.no_grad():
                target_max = target(b_next).max(1).values
                td_target = b_rew + args.gamma * target_max * (1.0 - b_done)
            q_taken = q(b_obs).gather(1, b_act[:, None]).squeeze(1)
            loss = F.smooth_l1_loss(q_taken, td_target, beta=args.huber_beta)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            learn_steps += 1
            learn_credit -= 1.0
            if learn_steps % args.target_update_every == 0:
                with torch.no_grad():
                    for t_param, q_param in zip(target.parameters(), q.parameters()):
                        t_param.lerp_(q_param, args.tau)
            loss_value = loss.detach()

        now = time.monotonic()
        if now - last_log >= args.log_every_s:
            last_log = now
            rate = sum(successes) / max(len(successes), 1) * 100
            print(
                f"{now - start:7.1f}s env_steps {env_steps} learn_steps {learn_steps} "
                f"episodes {episodes} eps {eps:.3f} loss {float(loss_value):.4f} "
                f"success(last 100) {rate:.1f}%",
                file=sys.stderr,
                flush=True,
            )

    wall_s = time.monotonic() - start
    save(
        args,
        q,
        env.obs_layout,
        f"examples/dqn_torch.py seed {args.seed}, {env_steps} env steps, "
        f"{learn_steps} learn steps, torch {torch.__version__}",
    )
    return {
        "env_steps": env_steps,
        "learn_steps": learn_steps,
        "transitions": transitions,
        "episodes": episodes,
        "wall_s": wall_s,
        "env_steps_per_s": env_steps / wall_s,
        "learn_steps_per_s": learn_steps / wall_s,
        "model": args.out,
    }


def main(argv: List[str]) -> None:
    args = parse_args(argv)
    stats = train(args)
    line = json.dumps(stats)
    print(line)
    if args.stats_json:
        with open(args.stats_json, "w") as f:
            f.write(line + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
