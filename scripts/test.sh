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
