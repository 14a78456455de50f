#!/usr/bin/env bash
# Prints the benchmark figures, one `name: value unit` per line: simulator, learn step,
# IPC, and the end-to-end system with 1 and 2 actors. Medians where repeated. Nothing
# here asserts a time: compare the figures with SPEC section 11.
set -uo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never

for b in sim learn ipc; do
  cargo bench --quiet -p airsep --bench "$b" 2>/dev/null | grep -E '^[a-z0-9_]+: '
done

cargo build --release --quiet --bins || exit 1
RUNS=$(mktemp -d)
trap 'rm -rf "$RUNS"' EXIT

# Mean of a learner.csv column over the rows after the first (warm-up) one.
col_mean() {
  awk -F, -v c="$2" 'NR > 2 { s += $c; n++ } END { if (n) printf "%.0f", s / n; else print "nan" }' "$1"
}

for n in 1 2; do
  AIRSEP_NO_BUILD=1 scripts/train.sh --run "e2e$n" --actors "$n" --runs-dir "$RUNS" -- --minutes 0.4 >/dev/null 2>&1
  f="$RUNS/e2e$n/learner.csv"
  echo "e2e_transitions_per_s_${n}_actors: $(col_mean "$f" 9) transitions/s"
  echo "e2e_learn_steps_per_s_${n}_actors: $(col_mean "$f" 10) steps/s"
  echo "e2e_samples_learned_per_s_${n}_actors: $(( $(col_mean "$f" 10) * 64 )) samples/s"
done

# The actor's share of time in IPC when the learner does not throttle it (a replay
# ratio so low that the learner mostly reads).
AIRSEP_NO_BUILD=1 scripts/train.sh --run ipcshare --actors 1 --runs-dir "$RUNS" \
  -- --minutes 0.25 --set train.replay_ratio=0.01 >/dev/null 2>&1
pct=$(grep -o '[0-9.]*% of time in IPC' "$RUNS/ipcshare/actor-0.log" | tail -n 1 | cut -d% -f1)
echo "actor_ipc_time_pct: ${pct:-nan} %"
