"""Shared fixtures: the workspace's airsep-learner binary, which the equality tests run."""

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def learner():
    """A function running `airsep-learner ARGS...` (the release build the workspace's
    scripts/test.sh makes, or $AIRSEP_BIN_DIR's) and returning its stdout."""
    bin_dir = pathlib.Path(os.environ.get("AIRSEP_BIN_DIR", ROOT / "target" / "release"))
    exe = bin_dir / "airsep-learner"
    if not exe.is_file():
        pytest.fail(f"{exe} not found: build it with `cargo build --release --workspace --bins`")

    def run(*args):
        out = subprocess.run(
            [str(exe), *map(str, args)], capture_output=True, text=True, cwd=ROOT
        )
        assert out.returncode == 0, out.stderr
        return out.stdout

    return run
