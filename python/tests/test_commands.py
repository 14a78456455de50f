"""Policies of continuous commands (`mvp_bs`) from Python: refused where only actions can
carry them, flown by `Simulator.step_policy` exactly as `evaluate` flies them."""

import json

import pytest

import airsep


def test_optional_fields_are_bare_keywords():
    s = airsep.Simulator(dynamics="bank", density=10.0, traffic="continuous", duration_min=5.0)
    assert 'dynamics = "bank"' in s.config_toml
    with pytest.raises(ValueError, match="unknown configuration key `dynamix`"):
        airsep.Simulator(dynamix="bank")


def test_policy_actions_refuses_a_policy_of_commands():
    s = airsep.Simulator(dynamics="bank", flights=6)
    s.reset(3)
    with pytest.raises(ValueError, match=r'mvp_bs.*continuous.*step_policy\("mvp_bs"\)'):
        s.policy_actions("mvp_bs")
    v = airsep.VecEnv(2, dynamics="bank", flights=4)
    v.reset(seed=1)
    with pytest.raises(ValueError, match="mvp_bs.*continuous.*VecEnv.step_policy"):
        v.policy_actions("mvp_bs")
    # Under instant turns the policy itself refuses, naming the field.
    s = airsep.Simulator(flights=6)
    s.reset(3)
    with pytest.raises(ValueError, match="sim.dynamics"):
        s.step_policy("mvp_bs")


def test_step_policy_flies_the_episode_evaluate_flies():
    s = airsep.Simulator(dynamics="bank", flights=6)
    s.reset(3)
    while not s.is_over:
        s.step_policy("mvp_bs")
    mine = json.loads(s.metrics_json())
    theirs = airsep.evaluate("mvp_bs", 1, seed=3, dynamics="bank", flights=6)["metrics"]
    for k in ["reward", "min_separation_nm", "turns", "arrived", "exited", "extra_distance_nm"]:
        assert mine[k] == theirs[k], k
    # And it manoeuvred: `none` on the same scenario flies no turn.
    s.reset(3)
    while not s.is_over:
        s.step_policy("none")
    assert json.loads(s.metrics_json())["turns"] == 0 < mine["turns"]


def test_vecenv_step_policy_flies_the_episodes_evaluate_flies():
    v = airsep.VecEnv(2, dynamics="bank", flights=6)
    v.reset(seed=3)
    done = []
    while len(done) < 2:
        v.step_policy("mvp_bs")
        done += v.pop_finished()
    by_seed = {d["seed"]: d["metrics"] for d in done}
    assert sorted(by_seed) == [3, 4]
    # Seed by seed, each simulator flies what a lone Simulator flies.
    for seed in [3, 4]:
        s = airsep.Simulator(dynamics="bank", flights=6)
        s.reset(seed)
        while not s.is_over:
            s.step_policy("mvp_bs")
        mine = json.loads(s.metrics_json())
        for k in ["reward", "min_separation_nm", "turns", "arrived", "exited"]:
            assert by_seed[seed][k] == mine[k], (seed, k)
    assert by_seed[3]["turns"] > 0
    # A policy that cannot fly this configuration is refused before any step.
    w = airsep.VecEnv(2, flights=4)
    w.reset(seed=1)
    with pytest.raises(ValueError, match="sim.dynamics"):
        w.step_policy("mvp_bs")


# Dense continuous traffic under bank turns, where mvp_bs's resolutions run into third
# flights.
DENSE = dict(
    dynamics="bank",
    traffic="continuous",
    density=50.0,
    duration_min=20.0,
    spawn_separation_nm=10.0,
)


def test_mvp_bs_veto_flies_by_name_and_vetoes_in_a_crowd():
    cfg = DENSE
    assert "mvp_bs_veto" in airsep.POLICY_NAMES
    mine = airsep.evaluate("mvp_bs_veto", 2, seed=1, **cfg)["metrics"]
    base = airsep.evaluate("mvp_bs", 2, seed=1, **cfg)["metrics"]
    # Same scenarios (same flights), other decisions: the veto dropped some commands.
    assert mine["turns"] != base["turns"]
    s = airsep.Simulator(**cfg)
    s.reset(1)
    with pytest.raises(ValueError, match=r"mvp_bs_veto.*continuous"):
        s.policy_actions("mvp_bs_veto")


def test_mvp_bs_arc_flies_by_name_and_loses_separation_less_than_mvp_bs():
    # The arc probes' veto and search take decisions of their own, and on the same
    # scenarios they lose separation less often.
    cfg = DENSE
    assert "mvp_bs_arc" in airsep.POLICY_NAMES
    mine = airsep.evaluate("mvp_bs_arc", 4, seed=1, **cfg)["metrics"]
    base = airsep.evaluate("mvp_bs", 4, seed=1, **cfg)["metrics"]
    assert mine["turns"] != base["turns"]
    assert mine["los_events"] < base["los_events"], (mine["los_events"], base["los_events"])
