"""The DQN update of airsep's default configuration in JAX + optax, written as its
best users write it: one jitted function that runs 100 updates in a `lax.scan`, the
replay buffer on the device, sampling inside the scan, one CPU thread.

Network 35-64-64-64-10 (ReLU, linear output), batch 64 drawn uniformly with
replacement from a 10,000-transition replay, Huber loss (delta 1, mean) on the taken
action's Q, Adam(lr 1e-4, 0.9, 0.999, 1e-8), gamma 0.98, target network copied every
10 updates (DqnConfig::thesis()). Prints `name: value unit` lines.
"""

import os
import sys
import time

os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "")
    + " --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
)
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import optax  # noqa: E402

OBS, ACTIONS, HIDDEN = 35, 10, (64, 64, 64)
BATCH, CAPACITY, GAMMA, TARGET_EVERY, LR = 64, 10_000, 0.98, 10, 1e-4
SCAN = 100


def init(key):
    sizes = (OBS, *HIDDEN, ACTIONS)
    params = []
    for i, o in zip(sizes[:-1], sizes[1:]):
        key, kw, kb = jax.random.split(key, 3)
        bound = 1.0 / i**0.5
        params.append(
            (
                jax.random.uniform(kw, (i, o), minval=-bound, maxval=bound),
                jax.random.uniform(kb, (o,), minval=-bound, maxval=bound),
            )
        )
    return params


def q_values(params, x):
    for w, b in params[:-1]:
        x = jax.nn.relu(x @ w + b)
    w, b = params[-1]
    return x @ w + b


opt = optax.adam(LR, b1=0.9, b2=0.999, eps=1e-8)


def loss_fn(params, target, obs, act, rew, nobs, done):
    q_next = q_values(target, nobs).max(axis=1)
    y = jax.lax.stop_gradient(rew + GAMMA * (1.0 - done) * q_next)
    q = jnp.take_along_axis(q_values(params, obs), act[:, None], axis=1)[:, 0]
    return optax.huber_loss(q, y, delta=1.0).mean()


def update(carry, _):
    params, target, opt_state, step, key, replay = carry
    key, k = jax.random.split(key)
    idx = jax.random.randint(k, (BATCH,), 0, CAPACITY)
    obs, act, rew, nobs, done = (a[idx] for a in replay)
    loss, grads = jax.value_and_grad(loss_fn)(params, target, obs, act, rew, nobs, done)
    updates, opt_state = opt.update(grads, opt_state, params)
    params = optax.apply_updates(params, updates)
    step = step + 1
    target = jax.tree.map(
        lambda t, p: jnp.where(step % TARGET_EVERY == 0, p, t), target, params
    )
    return (params, target, opt_state, step, key, replay), loss


@jax.jit
def run(carry):
    return jax.lax.scan(update, carry, None, length=SCAN)


def main():
    key = jax.random.PRNGKey(0)
    k1, k2, k3, k4, k5, key = jax.random.split(key, 6)
    replay = (
        jax.random.uniform(k1, (CAPACITY, OBS), minval=-1, maxval=1),
        jax.random.randint(k2, (CAPACITY,), 0, ACTIONS),
        jax.random.uniform(k3, (CAPACITY,), minval=-1, maxval=1),
        jax.random.uniform(k4, (CAPACITY, OBS), minval=-1, maxval=1),
        (jax.random.uniform(k5, (CAPACITY,)) < 0.05).astype(jnp.float32),
    )
    params = init(key)
    carry = (params, params, opt.init(params), jnp.int32(0), key, replay)
    for _ in range(5):
        carry, loss = run(carry)
    jax.block_until_ready(loss)
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 3.0
    rates, cpu0, calls = [], time.process_time(), 0
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end:
        t0 = time.perf_counter()
        carry, loss = run(carry)
        jax.block_until_ready(loss)
        rates.append(SCAN / (time.perf_counter() - t0))
        calls += 1
    cpu = time.process_time() - cpu0
    rates.sort()
    print(f"jax_sample_and_learn_steps_per_s: {rates[len(rates) // 2]:.0f} steps/s")
    print(f"jax_sample_and_learn_steps_per_s_best: {rates[-1]:.0f} steps/s")
    print(f"jax_sample_and_learn_steps_per_cpu_second: {calls * SCAN / cpu:.0f} steps/s")


if __name__ == "__main__":
    main()
