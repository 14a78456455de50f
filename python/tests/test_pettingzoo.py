import numpy as np
import pytest

pettingzoo = pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

import airsep  # noqa: E402


def test_parallel_api():
    parallel_api_test(airsep.parallel_env(), num_cycles=1000)


def test_parallel_api_with_overrides():
    parallel_api_test(airsep.parallel_env(flights=5, obs_layout="boundary40"), num_cycles=400)


def test_seed():
    parallel_seed_test(lambda: airsep.parallel_env(flights=6), num_cycles=300)


def test_agents_leave_when_they_arrive_or_exit():
    env = airsep.parallel_env(flights=8)
    obs, infos = env.reset(seed=4)
    assert env.agents == [f"flight_{i}" for i in range(8)]
    assert obs["flight_0"].shape == (35,) and obs["flight_0"].dtype == np.float32
    left = set()
    while env.agents:
        before = list(env.agents)
        # Every flight flies direct to its target: all arrive.
        obs, rew, term, trunc, infos = env.step({a: 1 for a in env.agents})
        assert set(obs) == set(before)
        for a in before:
            if term[a]:
                assert infos[a]["status"] in ("arrived", "exited")
                left.add(a)
                assert a not in env.agents
            else:
                assert a in env.agents or trunc[a]
    assert left == set(env.possible_agents)
    assert env.simulator.metrics()["arrived"] == 8


def test_keyword_overrides_reach_the_simulator():
    env = airsep.parallel_env(flights=20, reward={"k_track": 0.5}, max_steps=7)
    env.reset(seed=1)
    assert len(env.agents) == 20
    toml = env.simulator.config_toml
    assert "k_track = 0.5" in toml and "max_steps = 7" in toml
    for _ in range(7):
        _, _, _, trunc, _ = env.step({a: 0 for a in env.agents})
    assert all(trunc.values()) and env.agents == []


def test_render_is_the_render_commands_picture(tmp_path, learner):
    # The episode of seed 3 flown by mvp, drawn by render_mode="rgb_array" at its last
    # step, against the last frame of `airsep-learner render` (a GIF: its palette maps
    # anti-aliased edge pixels to the nearest of 255 colours, flat colours exactly).
    env = airsep.parallel_env(render_mode="rgb_array", flights=6)
    env.render_policy_name = "mvp"
    env.reset(seed=3)
    first = env.render()
    while env.agents:
        acts = env.simulator.policy_actions("mvp")
        env.step({a: int(acts[int(a.split("_")[1])]) for a in env.agents})
    ours = env.render()
    gif = tmp_path / "ep.gif"
    learner("render", "--seed", 3, "--policy", "mvp", "--flights", 6, "--out", gif)
    theirs = airsep._airsep.decode_gif_frames(str(gif))[-1]
    assert ours.shape == theirs.shape and ours.dtype == np.uint8
    same = np.all(ours == theirs, axis=2).mean()
    assert same > 0.97, same
    assert np.abs(ours.astype(int) - theirs.astype(int)).mean() < 2.0
    # And the picture is of this step: the first frame differs from the last.
    assert first.shape == ours.shape
    assert np.all(first == ours, axis=2).mean() < same


def test_render_without_mode_returns_none():
    env = airsep.parallel_env()
    env.reset(seed=1)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
