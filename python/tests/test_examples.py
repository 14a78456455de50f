"""The PyTorch example (examples/dqn_torch.py) claims airsep's default hyperparameters.

torch is not installed for the test run (it is several GB), so the example's `Args`
dataclass is read with `ast`, not imported, and compared with the defaults the library
resolves (`airsep.resolve_config()`, what `runs/NAME/config.toml` holds).
"""

import ast
import pathlib

import pytest

import airsep

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    tomllib = pytest.importorskip("tomli", reason="reading TOML needs tomllib (3.11+) or tomli")

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "dqn_torch.py"

# What the example implements; each must be in its Args under airsep's name.
LEARNING_FIELDS = {
    "dqn": [
        "hidden_sizes", "lr", "adam_beta1", "adam_beta2", "adam_eps", "huber_beta",
        "gamma", "batch_size", "replay_capacity", "target_update_every", "tau",
        "eps_min", "eps_max", "eps_decay", "learning_starts",
    ],
    "train": ["replay_ratio", "minutes", "env_steps"],
}

# What the example does not implement: it is airsep's default only while these are off.
ABSENT_LEVERS = {
    "dqn": {"double_dqn": False, "dueling": False, "n_step": 1, "prioritized": False},
    "train": {"drlt_episodes": 0, "exit_shield": False, "learner_threads": 1, "envs_per_actor": 1},
    "sim": {"exit_shield": False},
}


def example_defaults():
    """{field: default} of the example's `Args` dataclass, evaluated as literals."""
    tree = ast.parse(EXAMPLE.read_text(), filename=str(EXAMPLE))
    (args,) = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Args"]
    return {
        node.target.id: ast.literal_eval(node.value)
        for node in args.body
        if isinstance(node, ast.AnnAssign) and node.value is not None
    }


def rust_defaults():
    return tomllib.loads(airsep.resolve_config())


def test_example_hyperparameters_are_the_default_configuration():
    mine, rust = example_defaults(), rust_defaults()
    for section, names in LEARNING_FIELDS.items():
        for name in names:
            assert name in mine, f"examples/dqn_torch.py Args lacks {name} ({section}.{name})"
            want = rust[section][name]
            got = list(mine[name]) if isinstance(want, list) else mine[name]
            assert got == want, f"Args.{name} = {got!r}, airsep's {section}.{name} = {want!r}"


def test_levers_the_example_lacks_are_off_by_default():
    rust = rust_defaults()
    for section, levers in ABSENT_LEVERS.items():
        for name, off in levers.items():
            assert rust[section][name] == off, (
                f"airsep's default {section}.{name} is now {rust[section][name]!r}: "
                "examples/dqn_torch.py does not implement it, so it no longer trains "
                "with the default configuration"
            )
