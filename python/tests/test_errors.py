"""Bad input from Python is a ValueError naming what was wrong, never a panic."""

import numpy as np
import pytest

import airsep


@pytest.fixture
def env():
    e = airsep.VecEnv(2, flights=4)
    e.reset(seed=1)
    return e


def test_wrong_shape(env):
    with pytest.raises(ValueError, match=r"actions: expected shape \[2, 4\], got \[2, 5\]"):
        env.step(np.zeros((2, 5), dtype=np.int64))
    with pytest.raises(ValueError, match="actions: expected shape"):
        env.step(np.zeros(8, dtype=np.int64))


def test_wrong_dtype(env):
    with pytest.raises(ValueError, match="actions: expected an integer array.*float64"):
        env.step(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="actions: expected an integer array.*bool"):
        env.step(np.zeros((2, 4), dtype=bool))
    with pytest.raises(ValueError, match="actions: expected an integer array"):
        env.step("keep")


def test_nan_actions(env):
    a = np.zeros((2, 4))
    a[0, 1] = np.nan
    with pytest.raises(ValueError, match="integer array"):
        env.step(a)


def test_out_of_range_actions(env):
    a = np.zeros((2, 4), dtype=np.int64)
    a[1, 2] = 10
    with pytest.raises(ValueError, match=r"actions\[1, 2\]: action 10 out of range"):
        env.step(a)
    a[1, 2] = -1
    with pytest.raises(ValueError, match=r"actions\[1, 2\]: action -1 out of range"):
        env.step(a)
    # The failed calls changed nothing: the episode still steps.
    env.step(np.zeros((2, 4), dtype=np.uint8))


def test_actions_of_done_flights_are_ignored():
    env = airsep.VecEnv(1, flights=3)
    env.reset(seed=1)
    while env.active.all():
        env.step(np.ones((1, 3), dtype=np.int64))
    a = np.full((1, 3), 99, dtype=np.int64)
    a[env.active] = 1
    env.step(a)  # 99 only where flights are done: accepted


def test_step_before_reset():
    with pytest.raises(ValueError, match="reset"):
        airsep.VecEnv(1).step(np.zeros((1, 10), dtype=np.int64))


def test_bad_config_values_name_the_field():
    with pytest.raises(ValueError, match="sim.flights"):
        airsep.VecEnv(1, flights=0)
    with pytest.raises(ValueError, match="sim.dt_s"):
        airsep.VecEnv(1, dt_s=float("nan"))
    with pytest.raises(ValueError, match="sim.flights"):
        airsep.VecEnv(1, flights="many")
    with pytest.raises(ValueError, match="sim.obs_layout"):
        airsep.VecEnv(1, obs_layout="thesis36")
    with pytest.raises(ValueError, match="unknown configuration key `flightz`"):
        airsep.VecEnv(1, flightz=3)
    with pytest.raises(ValueError, match="k_trak"):
        airsep.VecEnv(1, reward={"k_trak": 1})
    with pytest.raises(ValueError, match="num_envs"):
        airsep.VecEnv(0)
    with pytest.raises(ValueError, match="num_envs x flights"):
        airsep.VecEnv(65536, flights=10000)
    with pytest.raises(ValueError, match="config: expected None, a TOML file path or a dict"):
        airsep.VecEnv(1, config=3.5)
    with pytest.raises(ValueError, match="nonexistent.toml"):
        airsep.VecEnv(1, config="/nonexistent.toml")


def test_config_file_and_dict(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[sim]\nflights = 7\n[sim.reward]\nk_exit = 3.0\n")
    env = airsep.VecEnv(1, config=str(f), max_steps=9)
    assert env.max_flights == 7
    assert "k_exit = 3.0" in env.config_toml and "max_steps = 9" in env.config_toml
    env = airsep.VecEnv(1, config={"sim": {"flights": 5}, "seed": 3}, **{"train.exit_shield": True})
    assert env.max_flights == 5
    toml = airsep.resolve_config({"sim": {"flights": 5}}, exit_shield=True)
    assert "[sim]\nflights = 5" in toml
    bad = tmp_path / "bad.toml"
    bad.write_text("[train]\nkeep_checkpoints = 0\n")
    with pytest.raises(ValueError, match="train.keep_checkpoints"):
        airsep.VecEnv(1, config=str(bad))


def test_presets_lie_under_the_file_and_the_keywords(tmp_path):
    import tomllib

    c = tomllib.loads(airsep.resolve_config(preset="realistic-25+noise"))
    assert c["sim"]["density"] == 25.0 and c["sim"]["obs_layout"] == "knn8"
    assert c["sim"]["noise_pos_nm"] > 0 and c["train"]["residual"] == "mvp_bs_arc"
    f = tmp_path / "c.toml"
    f.write_text("[sim]\ndensity = 30.0\n")
    c = tomllib.loads(airsep.resolve_config(str(f), preset="realistic-25"))
    assert c["sim"]["density"] == 30.0 and c["sim"]["dynamics"] == "bank"
    c = tomllib.loads(airsep.resolve_config(str(f), preset="realistic-25", density=40.0))
    assert c["sim"]["density"] == 40.0
    sim = airsep.Simulator(preset="realistic-25", duration_min=5.0)
    assert sim.obs_dim == 99
    with pytest.raises(ValueError, match="preset `realistic-30`"):
        airsep.Simulator(preset="realistic-30")
    with pytest.raises(ValueError, match="preset: expected a preset name"):
        airsep.VecEnv(1, preset=25)
    # Under continuous traffic the slots hold any episode (initial flights and every
    # entry) without being told; a larger `flights` is kept.
    env = airsep.VecEnv(2, preset="realistic-25", duration_min=5)
    obs, active = env.reset(seed=1)
    slots = env.max_flights
    assert slots > 40 and obs.shape == (2, slots, 99) and active.sum() > 20
    for _ in range(70):
        env.step(np.zeros((2, slots), np.int64))
    assert len(env.pop_finished()) == 2
    assert airsep.VecEnv(1, preset="realistic-25", duration_min=5, flights=400).max_flights == 400


def test_policy_errors():
    with pytest.raises(ValueError, match="policy `mvq`"):
        airsep.evaluate("mvq", 1)
    with pytest.raises(ValueError, match="episodes"):
        airsep.evaluate("mvp", 0)
    env = airsep.VecEnv(1, obs_layout="boundary40")
    env.reset()
    with pytest.raises(ValueError, match="obs_layout=\"thesis35\""):
        airsep.policies.dqn(env)


def test_callable_returning_bad_actions():
    with pytest.raises(ValueError, match=r"policy\(obs\) result: expected shape"):
        airsep.evaluate(lambda obs: np.zeros(3, dtype=np.int64), 1)
    with pytest.raises(ValueError, match="integer array.*float"):
        airsep.evaluate(lambda obs: np.full(obs.shape[0], np.nan), 1)
    with pytest.raises(ValueError, match="out of range"):
        airsep.evaluate(lambda obs: np.full(obs.shape[0], 12), 1)

    def raises(obs):
        raise RuntimeError("policy bug")

    with pytest.raises(RuntimeError, match="policy bug"):
        airsep.evaluate(raises, 1)


def test_model_errors(tmp_path):
    m = airsep.load_model(airsep.SHIPPED_MODEL)
    w, b = m["weights"], m["biases"]
    p = tmp_path / "m.bin"
    with pytest.raises(ValueError, match=r"weights\[0\]: expected shape \(out, 40\)"):
        airsep.save_model(p, w, b, layout="boundary40")
    with pytest.raises(ValueError, match="layout: expected one of thesis35, boundary40"):
        airsep.save_model(p, w, b, layout="thesis99")
    bad = [x.copy() for x in w]
    bad[1][0, 0] = np.nan
    with pytest.raises(ValueError, match=r"weights\[1\]: every value must be finite"):
        airsep.save_model(p, bad, b)
    with pytest.raises(ValueError, match=r"biases\[2\]: expected shape"):
        airsep.save_model(p, w, b[:2] + [b[2][:-1]] + b[3:])
    with pytest.raises(ValueError, match=r"weights\[0\]: expected a float array"):
        airsep.save_model(p, [x.astype(np.int32) for x in w], b)
    with pytest.raises(ValueError, match="last layer must have 10 outputs"):
        airsep.save_model(p, w[:-1], b[:-1])
    with pytest.raises(ValueError, match="one of each per layer"):
        airsep.save_model(p, w, b[:-1])
    assert not p.exists()
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not an airsep checkpoint"):
        airsep.load_model(junk)
    with pytest.raises(ValueError, match="not an airsep checkpoint"):
        airsep.evaluate(str(junk), 1)
    with pytest.raises(ValueError, match="No such file"):
        airsep.load_model(tmp_path / "missing.bin")


def test_pettingzoo_bad_actions():
    pytest.importorskip("pettingzoo")
    env = airsep.parallel_env(flights=3)
    env.reset(seed=1)
    with pytest.raises(ValueError, match="unknown agent 'plane_0'"):
        env.step({"plane_0": 1})
    with pytest.raises(ValueError, match=r"actions\['flight_0'\]: action 10 out of range"):
        env.step({"flight_0": 10})
    with pytest.raises(ValueError, match=r"actions\['flight_1'\]: expected an integer"):
        env.step({"flight_1": 1.5})
    with pytest.raises(ValueError, match="render_mode"):
        airsep.parallel_env(render_mode="human")
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
