import json

import numpy as np
import pytest

import airsep


def test_load_model_layout():
    m = airsep.load_model(airsep.SHIPPED_MODEL)
    assert m["layout"] == "thesis35" and m["obs_dim"] == 35 and m["kind"] == "model"
    assert m["sizes"][0] == 35 and m["sizes"][-1] == 10
    for (w, b), (i, o) in zip(zip(m["weights"], m["biases"]), zip(m["sizes"], m["sizes"][1:])):
        assert w.shape == (o, i) and b.shape == (o,) and w.dtype == np.float32


def test_save_then_the_cli_flies_it(tmp_path, learner):
    m = airsep.load_model(airsep.SHIPPED_MODEL)
    # Swap the Q-values of actions 0 and 1 in the output layer: a different policy.
    w, b = [x.copy() for x in m["weights"]], [x.copy() for x in m["biases"]]
    w[-1][[0, 1]] = w[-1][[1, 0]]
    b[-1][[0, 1]] = b[-1][[1, 0]]
    path = tmp_path / "swapped.bin"
    airsep.save_model(path, w, b, layout="thesis35", provenance="test: swapped 0 and 1")
    back = airsep.load_model(path)
    assert back["provenance"] == "test: swapped 0 and 1"
    for x, y in zip(back["weights"] + back["biases"], w + b):
        np.testing.assert_array_equal(x, y)
    out = tmp_path / "r.json"
    learner("eval", "--policy", "dqn", "--checkpoint", path, "--episodes", 5, "--seed", 1,
            "--json", out)
    cli = json.loads(out.read_text())
    assert airsep.evaluate(str(path), 5, seed=1) == cli
    # The swapped network keeps where the shipped one goes direct (its favourite).
    shipped = airsep.evaluate("dqn", 5, seed=1)
    assert shipped["actions_pct"][1] > 40 and cli["actions_pct"][0] > 40


def test_round_trip_is_byte_identical(tmp_path):
    m = airsep.load_model(airsep.SHIPPED_MODEL)
    path = tmp_path / "copy.bin"
    airsep.save_model(path, m)
    # The shipped file is format 2; a save writes the current format, whose payload is
    # format 2's (layout, network, provenance) followed by the levers. The header (25
    # bytes) carries the version and checksum.
    shipped = open(airsep.SHIPPED_MODEL, "rb").read()[25:]
    assert path.read_bytes()[25:].startswith(shipped)
    again = tmp_path / "again.bin"
    airsep.save_model(again, airsep.load_model(path))
    assert again.read_bytes() == path.read_bytes()
    assert airsep.evaluate(str(path), 3, seed=1) == airsep.evaluate("dqn", 3, seed=1)


def test_training_checkpoint_loads(tmp_path, learner):
    learner("train", "--run", "t", "--inline", "--seed", 0, "--env-steps", 300,
            "--runs-dir", tmp_path, "--set", "dqn.learning_starts=100")
    ckpts = sorted((tmp_path / "t" / "checkpoints").glob("ckpt-*.bin"))
    m = airsep.load_model(ckpts[-1])
    assert m["kind"] == "checkpoint" and m["provenance"] is None and m["sizes"][-1] == 10
