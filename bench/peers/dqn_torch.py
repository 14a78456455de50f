"""The DQN update of airsep's default configuration in PyTorch on one CPU thread, as a
CleanRL-style loop writes it (eager mode, replay held as tensors, torch.randint sampling).

Same update as dqn_jax.py: 35-64-64-64-10, batch 64 from a 10,000 replay, smooth L1
(beta 1) on the taken action, Adam(1e-4), gamma 0.98, target copied every 10 updates.
"""

import sys
import time

import torch
from torch import nn

OBS, ACTIONS, BATCH, CAPACITY, GAMMA, TARGET_EVERY = 35, 10, 64, 10_000, 0.98, 10


def net():
    return nn.Sequential(
        nn.Linear(OBS, 64), nn.ReLU(),
        nn.Linear(64, 64), nn.ReLU(),
        nn.Linear(64, 64), nn.ReLU(),
        nn.Linear(64, ACTIONS),
    )


def main():
    torch.set_num_threads(1)
    torch.manual_seed(0)
    obs = torch.rand(CAPACITY, OBS) * 2 - 1
    nobs = torch.rand(CAPACITY, OBS) * 2 - 1
    act = torch.randint(0, ACTIONS, (CAPACITY,))
    rew = torch.rand(CAPACITY) * 2 - 1
    done = (torch.rand(CAPACITY) < 0.05).float()
    online, target = net(), net()
    target.load_state_dict(online.state_dict())
    opt = torch.optim.Adam(online.parameters(), lr=1e-4)
    steps = 0

    def update():
        nonlocal steps
        idx = torch.randint(0, CAPACITY, (BATCH,))
        with torch.no_grad():
            y = rew[idx] + GAMMA * (1 - done[idx]) * target(nobs[idx]).max(dim=1).values
        q = online(obs[idx]).gather(1, act[idx].unsqueeze(1)).squeeze(1)
        loss = nn.functional.smooth_l1_loss(q, y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        steps += 1
        if steps % TARGET_EVERY == 0:
            target.load_state_dict(online.state_dict())

    for _ in range(300):
        update()
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 3.0
    rates, n_total, cpu0 = [], 0, time.process_time()
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end:
        t0 = time.perf_counter()
        for _ in range(100):
            update()
        rates.append(100 / (time.perf_counter() - t0))
        n_total += 100
    cpu = time.process_time() - cpu0
    rates.sort()
    print(f"torch_sample_and_learn_steps_per_s: {rates[len(rates) // 2]:.0f} steps/s")
    print(f"torch_sample_and_learn_steps_per_s_best: {rates[-1]:.0f} steps/s")
    print(f"torch_sample_and_learn_steps_per_cpu_second: {n_total / cpu:.0f} steps/s")


if __name__ == "__main__":
    main()
