"""bluesky-gym's SectorCREnv-v0 per aircraft-step: the cost airsep's
`aircraft_step_cost_n10` line measures (one 5-second decision for every flight in
the sector, observation and reward included), here with random actions.

Prints `bluesky_sector_cr_aircraft_step_cost: N ns` (median over episodes) and the
mean traffic count.
"""

import sys
import time

import gymnasium as gym
import bluesky_gym


def main():
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 20.0
    bluesky_gym.register_envs()
    env = gym.make("SectorCREnv-v0", render_mode=None)
    env.action_space.seed(0)
    env.reset(seed=0)
    import bluesky as bs

    costs, traffic = [], []
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end:
        env.reset()
        done, aircraft_steps, t0 = False, 0, time.perf_counter()
        while not done:
            aircraft_steps += bs.traf.ntraf
            traffic.append(bs.traf.ntraf)
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            done = terminated or truncated
        if aircraft_steps:
            costs.append((time.perf_counter() - t0) / aircraft_steps * 1e9)
    costs.sort()
    print(f"bluesky_sector_cr_aircraft_step_cost: {costs[len(costs) // 2]:.0f} ns")
    print(f"bluesky_sector_cr_mean_flights: {sum(traffic) / len(traffic):.1f} flights")


if __name__ == "__main__":
    main()
