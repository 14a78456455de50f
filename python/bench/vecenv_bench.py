"""Throughput of the Python package against the native simulator, in one run.

    python python/bench/vecenv_bench.py [--envs 64] [--steps 400] [--flights 10]

Prints aircraft-steps per second (flights that acted) for: the native Rust loop
(`_airsep.bench_native`: the same K simulators, actions and auto-reset as VecEnv, no
Python), `VecEnv.step` with those actions, and the PettingZoo `parallel_env` (one
simulator, dict actions), each the median of a few repetitions, and the ratios.
"""

import argparse
import time

import numpy as np

import airsep
from airsep import _airsep


def vecenv_rate(actions, flights):
    steps, k, f = actions.shape
    env = airsep.VecEnv(k, flights=flights)
    env.reset(seed=0)
    acts = actions.astype(np.int64)
    n = 0
    t = time.perf_counter()
    for s in range(steps):
        n += int(env.active.sum())
        env.step(acts[s])
    return n / (time.perf_counter() - t)


def native_rate(actions, flights):
    n, secs = _airsep.bench_native(actions, seed=0, flights=flights)
    return n / secs


def pettingzoo_rate(steps, flights, rng):
    env = airsep.parallel_env(flights=flights)
    env.reset(seed=0)
    n, env_steps = 0, 0
    t = time.perf_counter()
    while env_steps < steps:
        if not env.agents:
            env.reset()
        n += len(env.agents)
        env.step({a: int(rng.integers(10)) for a in env.agents})
        env_steps += 1
    secs = time.perf_counter() - t
    return n / secs, env_steps / secs


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--flights", type=int, default=10)
    ap.add_argument("--reps", type=int, default=5)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    # Mostly "keep", some turns and speed changes: episodes last as under a real policy.
    actions = np.where(rng.random((a.steps, a.envs, a.flights)) < 0.9, 0,
                       rng.integers(0, 10, (a.steps, a.envs, a.flights))).astype(np.uint8)
    native, vec, pz, pz_env = [], [], [], []
    for _ in range(a.reps):
        native.append(native_rate(actions, a.flights))
        vec.append(vecenv_rate(actions, a.flights))
        r, e = pettingzoo_rate(max(a.steps, 2000), a.flights, rng)
        pz.append(r)
        pz_env.append(e)
    med = lambda v: float(np.median(v))  # noqa: E731
    n, v, p = med(native), med(vec), med(pz)
    print(f"K = {a.envs} simulators, {a.flights} flights, {a.steps} steps, median of {a.reps}")
    print(f"{'':32}{'aircraft-steps/s':>18}{'vs native':>11}")
    print(f"{'native Rust loop':32}{n:>18,.0f}{1.0:>11.2f}")
    print(f"{'VecEnv.step':32}{v:>18,.0f}{v / n:>11.2f}")
    print(f"{'parallel_env (1 env, dicts)':32}{p:>18,.0f}{p / n:>11.3f}"
          f"   ({med(pz_env):,.0f} env steps/s)")


if __name__ == "__main__":
    main()
