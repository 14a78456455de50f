import json

import numpy as np
import pytest

import airsep


def _cpu_has_avx2_fma():
    try:
        flags = open("/proc/cpuinfo").read().split()
    except OSError:
        return False
    return "avx2" in flags and "fma" in flags


def test_mvp_equals_the_cli_json(tmp_path, learner):
    out = tmp_path / "mvp.json"
    learner("eval", "--policy", "mvp", "--episodes", 200, "--seed", 1, "--json", out)
    assert airsep.evaluate("mvp", 200, seed=1) == json.loads(out.read_text())


def test_shielded_dqn_and_flights_equal_the_cli(tmp_path, learner):
    out = tmp_path / "r.json"
    learner("eval", "--policy", "dqn+shield", "--episodes", 30, "--seed", 7, "--flights", 20,
            "--json", out)
    assert airsep.evaluate("dqn+shield", 30, seed=7, flights=20) == json.loads(out.read_text())


def test_model_file_path_equals_cli_checkpoint(tmp_path, learner):
    root = airsep_root()
    model = root / "models" / "airsep-dqn-boundary40.bin"
    out = tmp_path / "b40.json"
    learner("eval", "--policy", "dqn", "--checkpoint", model, "--episodes", 25, "--seed", 3,
            "--json", out)
    # The model reads boundary40: the layout follows it, as in the CLI.
    assert airsep.evaluate(str(model), 25, seed=3) == json.loads(out.read_text())
    assert airsep.evaluate("dqn", 25, seed=3, checkpoint=model) == json.loads(out.read_text())


def airsep_root():
    import pathlib

    return pathlib.Path(__file__).resolve().parents[2]


@pytest.mark.skipif(not _cpu_has_avx2_fma(), reason="the library's AVX2/FMA kernel sets the rounding")
def test_numpy_forward_of_the_shipped_model_equals_dqn():
    # The kernel's own order (bias, then each input's fused multiply-add in turn) in
    # numpy gives bit-identical Q-values, hence the same greedy actions and episodes.
    model = airsep.load_model(airsep.SHIPPED_MODEL)
    act = airsep.model_policy(model, exact=True)
    ours = airsep.evaluate(act, 10, seed=1, name="dqn")
    assert ours == airsep.evaluate("dqn", 10, seed=1)


def test_fast_numpy_forward_agrees_to_rounding():
    model = airsep.load_model(airsep.SHIPPED_MODEL)
    env = airsep.VecEnv(8)
    obs, active = env.reset(seed=2)
    x = obs[active]
    fast = airsep.forward(model, x)
    exact = airsep.forward(model, x, exact=True)
    assert fast.shape == (x.shape[0], 10) and fast.dtype == np.float32
    np.testing.assert_allclose(fast, exact, rtol=1e-4, atol=1e-4)
    # And the greedy actions are the dqn policy's.
    assert (np.argmax(exact, axis=1) == airsep.policies.dqn(env)[active]).all()


def test_callable_sees_active_flights_only():
    seen = []

    def policy(obs):
        seen.append(obs.shape)
        assert obs.dtype == np.float32
        return np.ones(obs.shape[0], dtype=np.int64)  # direct

    r = airsep.evaluate(policy, 2, seed=1)
    assert r["policy"] == "policy" and r["episodes"] == 2
    assert seen[0] == (10, 35) and min(s[0] for s in seen) >= 1
    assert r["actions_pct"][1] == 100.0
