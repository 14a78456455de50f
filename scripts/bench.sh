#!/usr/bin/env bash
# Prints the benchmark figures, one `name: value unit` per line: simulator (ns per
# aircraft-step at thesis-10/50/200 and realistic-10/25/50, with ratios to thesis-10),
# learn step, IPC, and the end-to-end system with 1 and 2 actors. Medians where
# repeated. Nothing here asserts a time: absolute rates vary 3x between machines and
# days, so compare ratios against a peer measured in the same run.
#
#   scripts/bench.sh                 the project's figures
#   scripts/bench.sh --peers         + the same DQN update in JAX + optax (jit, lax.scan
#                                    over 100 updates, one thread) and PyTorch (one
#                                    thread), installed into target/peer-venv, with
#                                    ratio_* lines
#   scripts/bench.sh --peers-heavy   + bluesky-gym's SectorCREnv-v0 per aircraft-step
#                                    against the simulator (pulls torch with its CUDA
#                                    libraries from PyPI: several GB)
#   scripts/bench.sh --only scale    transitions/s and learn steps/s of the actor/learner
#                                    system at realistic-50, by actors (1, 2) x envs per
#                                    actor (1, 4) (not in the default run: ~2 minutes)
#   scripts/bench.sh --only learn    only the given section (sim, learn, ipc, e2e, scale,
#                                    peers)
set -uo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never

PEERS=0
HEAVY=0
ONLY=""
while [ $# -gt 0 ]; do
  case "$1" in
    --peers) PEERS=1 ;;
    --peers-heavy) PEERS=1; HEAVY=1 ;;
    --only) ONLY="${2:?--only needs a section: sim, learn, ipc, e2e, scale or peers}"; shift ;;
    -h|--help) sed -n '2,20p' "$0"; exit 0 ;;
    *) echo "bench.sh: unknown argument \`$1\` (expected --peers, --peers-heavy, --only SECTION)" >&2; exit 2 ;;
  esac
  shift
done
[ "$ONLY" = peers ] && PEERS=1
want() { [ -z "$ONLY" ] || [ "$ONLY" = "$1" ]; }

OUT=$(mktemp)
RUNS=$(mktemp -d)
trap 'rm -rf "$RUNS" "$OUT"' EXIT
# Prints and keeps each figure line so the ratios below can read it back.
keep() { grep --line-buffered -E '^[a-z0-9_]+: ' | tee -a "$OUT"; }
fig() { awk -v k="$1:" '$1 == k { print $2; exit }' "$OUT"; }
ratio() { # name numerator denominator
  if [ -n "$2" ] && [ -n "$3" ]; then
    awk -v n="$1" -v a="$2" -v b="$3" 'BEGIN { if (b > 0) printf "%s: %.2f x\n", n, a / b }'
  fi
}

for b in sim learn ipc; do
  if want "$b" || { [ "$b" != ipc ] && [ "$ONLY" = peers ]; }; then
    cargo bench --quiet -p airsep --bench "$b" 2>/dev/null | keep
  fi
done

if want e2e; then
  cargo build --release --quiet --bins || exit 1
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
fi

# ---- scale: the actor/learner system where the dense regime needs it ---------------
if [ "$ONLY" = scale ]; then
  cargo build --release --quiet --bins || exit 1
  col_mean() {
    awk -F, -v c="$2" 'NR > 2 { s += $c; n++ } END { if (n) printf "%.0f", s / n; else print "nan" }' "$1"
  }
  for n in 1 2; do
    for k in 1 4; do
      r="scale${n}x${k}"
      AIRSEP_NO_BUILD=1 scripts/train.sh --run "$r" --actors "$n" --envs-per-actor "$k" \
        --preset realistic-50 --runs-dir "$RUNS" -- --minutes 0.4 >/dev/null 2>&1
      f="$RUNS/$r/learner.csv"
      echo "scale_transitions_per_s_realistic50_${n}_actors_${k}_envs: $(col_mean "$f" 9) transitions/s"
      echo "scale_learn_steps_per_s_realistic50_${n}_actors_${k}_envs: $(col_mean "$f" 10) steps/s"
    done
  done
fi

[ "$PEERS" = 1 ] || exit 0

# ---- peers, in target/peer-venv ------------------------------------------------
VENV=target/peer-venv
PY="$VENV/bin/python"
PIP="$VENV/bin/pip"
if [ ! -x "$PY" ]; then
  python3 -m venv "$VENV" || { echo "peers: skipped (python3 -m venv failed)"; exit 0; }
  "$PIP" install --quiet --upgrade pip >/dev/null 2>&1
fi
if ! "$PY" -c 'import jax, optax' 2>/dev/null; then
  echo "peers: installing jax + optax into $VENV" >&2
  "$PIP" install --quiet jax optax numpy >&2 || echo "peers: pip install jax optax failed" >&2
fi
if [ "$HEAVY" = 1 ] && ! "$PY" -c 'import bluesky_gym' 2>/dev/null; then
  echo "peers: installing bluesky-gym (and torch with its CUDA libraries) into $VENV" >&2
  "$PIP" install --quiet bluesky-gym >&2 || echo "peers: pip install bluesky-gym failed" >&2
fi
if ! "$PY" -c 'import torch' 2>/dev/null; then
  # PyPI has no CPU-only torch; its Linux wheel (~540 MB) imports only beside the
  # CUDA libraries (several GB more), which --peers-heavy installs.
  if ! "$PIP" show torch >/dev/null 2>&1; then
    "$PIP" install --quiet --no-deps torch >&2 && \
      "$PIP" install --quiet filelock typing_extensions sympy networkx jinja2 fsspec >&2
  fi
fi

PEER_S=${PEER_SECONDS:-5}
if "$PY" -c 'import jax, optax' 2>/dev/null; then
  "$PY" bench/peers/dqn_jax.py "$PEER_S" 2>/dev/null | keep
  ratio ratio_sample_and_learn_vs_jax "$(fig sample_and_learn_steps_per_s_median)" "$(fig jax_sample_and_learn_steps_per_s)"
  ratio ratio_sample_and_learn_per_cpu_second_vs_jax "$(fig sample_and_learn_steps_per_cpu_second)" "$(fig jax_sample_and_learn_steps_per_cpu_second)"
  # The most any one-thread learner can run ahead of JAX here: the core's peak over
  # JAX's arithmetic rate (the same flops per step for both).
  jax=$(fig jax_sample_and_learn_steps_per_cpu_second) flops=$(fig learn_step_flops) peak=$(fig core_peak)
  if [ -n "$jax" ] && [ -n "$flops" ] && [ -n "$peak" ]; then
    awk -v j="$jax" -v f="$flops" -v p="$peak" 'BEGIN { if (j > 0 && f > 0) {
      printf "jax_sample_and_learn_fraction_of_peak: %.1f %%\n", 100 * j * f * 1e-9 / p
      printf "bound_sample_and_learn_vs_jax_at_core_peak: %.2f x\n", p / (j * f * 1e-9) } }' | keep
  fi
else
  echo "jax_peer: skipped (jax/optax could not be installed into $VENV)"
fi
if "$PY" -c 'import torch' 2>/dev/null; then
  "$PY" bench/peers/dqn_torch.py "$PEER_S" 2>/dev/null | keep
  ratio ratio_sample_and_learn_vs_torch "$(fig sample_and_learn_steps_per_s_median)" "$(fig torch_sample_and_learn_steps_per_s)"
  ratio ratio_sample_and_learn_per_cpu_second_vs_torch "$(fig sample_and_learn_steps_per_cpu_second)" "$(fig torch_sample_and_learn_steps_per_cpu_second)"
else
  echo "torch_peer: skipped (PyPI's torch wheel needs its CUDA libraries, several GB, to import; scripts/bench.sh --peers-heavy installs them)"
fi
if [ "$HEAVY" = 1 ]; then
  if "$PY" -c 'import bluesky_gym' 2>/dev/null; then
    "$PY" bench/peers/bluesky_sector_cr.py "${HEAVY_SECONDS:-30}" 2>/dev/null | keep
    ratio ratio_aircraft_step_vs_bluesky_sector_cr "$(fig bluesky_sector_cr_aircraft_step_cost)" "$(fig aircraft_step_cost_n10)"
  else
    echo "bluesky_peer: skipped (bluesky-gym could not be installed into $VENV)"
  fi
fi
