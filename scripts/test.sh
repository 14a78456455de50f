#!/usr/bin/env bash
# Every test: formatting, lints, then the unit, integration and multi-process tests.
# Binaries are built first because the multi-process tests start real processes.
set -euo pipefail
cd "$(dirname "$0")/.."

export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy"
cargo clippy --release --workspace --all-targets -- -D warnings
echo "== build binaries"
cargo build --release --workspace --bins
export AIRSEP_BIN_DIR="$PWD/target/release"
echo "== tests"
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run --release --workspace --no-fail-fast
else
  cargo test --release --workspace --no-fail-fast
fi

# The Python package (python/): its wheel built into a venv under target/ and its pytest
# suite, which runs the release binaries built above to compare against the CLI.
python_tests() {
  echo "== python: wheel into target/py-venv, pytest"
  local venv="$PWD/target/py-venv"
  if ! "$venv/bin/python" -c "import pip" >/dev/null 2>&1; then
    rm -rf "$venv"
    python3 -m venv "$venv"
  fi
  "$venv/bin/python" -m pip install -q "maturin>=1.7,<2" numpy pytest pettingzoo gymnasium
  # No build isolation: the venv's maturin builds, so no download per run; maturin is
  # found on PATH by its build hook.
  PATH="$venv/bin:$PATH" "$venv/bin/python" -m pip install -q --no-build-isolation \
    --force-reinstall --no-deps ./python
  # pytest's own exit code stands, 5 (no tests collected) included.
  (cd python && "$venv/bin/python" -m pytest -q -p no:cacheprovider tests)
}
python_tests
