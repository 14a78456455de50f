import threading

import numpy as np
import pytest

import airsep


def test_shapes_and_buffers():
    env = airsep.VecEnv(4, flights=6)
    obs, active = env.reset(seed=3)
    assert obs.shape == (4, 6, 35) and obs.dtype == np.float32
    assert active.shape == (4, 6) and active.dtype == np.bool_ and active.all()
    assert list(env.episode_seeds) == [3, 4, 5, 6]
    out = env.step(np.zeros((4, 6), dtype=np.int64))
    assert out[0] is env.obs and out[2] is env.rewards, "the same preallocated buffers"
    assert env.rewards.shape == (4, 6) and env.rewards.dtype == np.float32
    assert env.terminations.dtype == np.bool_ and env.truncations.dtype == np.bool_
    assert np.isfinite(env.obs).all()


def test_layout_by_keyword():
    env = airsep.VecEnv(2, obs_layout="boundary40")
    obs, _ = env.reset()
    assert obs.shape == (2, 10, 40) and env.obs_layout == "boundary40"


def test_same_seed_same_trajectory():
    a, b = airsep.VecEnv(3), airsep.VecEnv(3)
    a.reset(seed=11)
    b.reset(seed=11)
    rng = np.random.default_rng(0)
    for _ in range(60):
        acts = rng.integers(0, 10, size=(3, 10))
        ra = [x.copy() for x in a.step(acts)]
        rb = [x.copy() for x in b.step(acts)]
        for x, y in zip(ra, rb):
            np.testing.assert_array_equal(x, y)


def test_different_seeds_differ():
    a, b = airsep.VecEnv(1), airsep.VecEnv(1)
    assert not np.array_equal(a.reset(seed=1)[0], b.reset(seed=2)[0])


def _fly(env, policy, until):
    """Steps `env` with `policy` until `until` episodes finished; returns them by seed."""
    done = {}
    while len(done) < until:
        env.step(policy(env))
        for ep in env.pop_finished():
            done[ep["seed"]] = ep["metrics"]
    return done


def test_auto_reset_flies_the_evaluation_scenarios():
    # With auto-reset over K envs, the episodes of seeds 1..12 flown by mvp are the
    # episodes `evaluate` (and so `airsep-learner eval`) flies on those seeds.
    env = airsep.VecEnv(4)
    env.reset(seed=1)
    done = _fly(env, airsep.policies.mvp, 12)
    single = airsep.VecEnv(1)
    single.reset(seed=1)
    one_by_one = _fly(single, airsep.policies.mvp, 12)
    for s in range(1, 13):
        assert done[s] == one_by_one[s]
    mean_turns = np.mean([one_by_one[s]["turns"] for s in range(1, 13)])
    report = airsep.evaluate("mvp", 12, seed=1)
    assert report["metrics"]["turns"] == pytest.approx(mean_turns, rel=1e-12)


def test_episode_end_signals():
    env = airsep.VecEnv(2, max_steps=5)
    env.reset(seed=1)
    for step in range(5):
        obs, active, rew, term, trunc = env.step(np.zeros((2, 10), dtype=np.int32))
        if step < 4:
            assert not env.episode_done.any() and not trunc.any()
    # The step limit ended both episodes: still-flying flights are truncated, the
    # environments restarted on the next seeds, and final_obs holds the last observation.
    assert env.episode_done.all()
    assert trunc.all()
    assert list(env.episode_seeds) == [3, 4]
    assert active.all()
    assert np.abs(env.final_obs).sum() > 0
    assert not np.array_equal(env.final_obs, env.obs)


def test_policies_return_actions_for_every_env():
    env = airsep.VecEnv(3)
    env.reset(seed=5)
    for name in ("none", "roa", "mvp", "dqn"):
        acts = getattr(airsep.policies, name)(env)
        assert acts.shape == (3, 10) and acts.dtype == np.int64
        assert ((acts >= 0) & (acts < 10)).all()
    assert (airsep.policies.none(env) == 0).all()
    assert airsep.policies.mvp(env, shield=True).shape == (3, 10)


def test_step_releases_the_gil():
    # A Python thread counts while the main thread is inside one long step(): with the
    # GIL held throughout it could not advance between the two reads around the call.
    env = airsep.VecEnv(1024, flights=40)
    env.reset(seed=1)
    zeros = np.zeros((1024, 40), dtype=np.int64)
    counter = [0]
    stop = threading.Event()

    def count():
        while not stop.is_set():
            counter[0] += 1

    t = threading.Thread(target=count)
    t.start()
    try:
        gains = []
        for _ in range(3):
            c0 = counter[0]
            env.step(zeros)
            gains.append(counter[0] - c0)
    finally:
        stop.set()
        t.join()
    assert min(gains) > 1000, gains
