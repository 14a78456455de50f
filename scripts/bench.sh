#!/usr/bin/env bash
# Prints the benchmark figures, one `name: value unit` per line: simulator (ns per
# aircraft-step at thesis-10/50/200 and realistic-10/25/50, with ratios to thesis-10),
# learn step, IPC, and the end-to-end system (learner alone, learner + 1 actor, pinned,
# train.learner_threads = 2, 2 actors; E2E_RUNS rounds of E2E_MINUTES each, default 3
# of 0.25, with the ratio e2e_vs_learner_alone). Medians where repeated. Nothing here
# asserts a time: absolute rates vary 3x between machines and days, so compare ratios
# against a peer measured in the same run.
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
  median() { sort -g | awk '{ v[NR] = $1 } END { if (NR) print (NR % 2 ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2); else print "nan" }'; }
  E2E_RUNS=${E2E_RUNS:-3}
  E2E_MINUTES=${E2E_MINUTES:-0.25}
  E2E_S=$(awk -v m="$E2E_MINUTES" 'BEGIN { printf "%d", m * 60 }')
  HZ=$(getconf CLK_TCK)
  # CPU ticks (user + system, all threads) of the processes PIDS.
  ticks() { local p t=0; for p in "$@"; do t=$((t + $(awk '{ print $14 + $15 }' "/proc/$p/stat" 2>/dev/null || echo 0))); done; echo "$t"; }
  # Runs train.sh (run name, then its arguments) and records in $RUNS/NAME.fig the
  # learn steps/s, transitions/s, and the CPUs the learner and the actors used (CPU
  # seconds per second, from /proc between 3 s in and 1 s before the end).
  e2e_run() {
    local name=$1; shift
    AIRSEP_NO_BUILD=1 scripts/train.sh --run "$name" --runs-dir "$RUNS" "$@" >/dev/null 2>&1 &
    local sup=$! lp="" ap l0 a0 w0 l1 a1 w1
    sleep 3
    lp=$(cat "$RUNS/$name/learner.pid" 2>/dev/null)
    mapfile -t ap < <(pgrep -f "airsep-actor --run $name --id [0-9]+ --runs-dir $RUNS")
    l0=$(ticks $lp); a0=$(ticks "${ap[@]}"); w0=$(date +%s.%N)
    sleep $((E2E_S > 5 ? E2E_S - 4 : 1))
    l1=$(ticks $lp); a1=$(ticks "${ap[@]}"); w1=$(date +%s.%N)
    wait "$sup"
    local f="$RUNS/$name/learner.csv"
    awk -v s="$(col_mean "$f" 10)" -v t="$(col_mean "$f" 9)" -v l=$((l1 - l0)) -v a=$((a1 - a0)) \
        -v hz="$HZ" -v w0="$w0" -v w1="$w1" \
      'BEGIN { d = (w1 - w0) * hz; printf "%s %s %.3f %.3f\n", s, t, l / d, a / d }' > "$RUNS/$name.fig"
  }
  # The kinds of run, each repeated E2E_RUNS times in turn so that a change of the
  # machine's load between them falls on every kind alike:
  #   alone  the learner alone: it fills its replay (the default 10,000) and then,
  #          at so high a replay ratio, only learns; its one actor, throttled, sleeps
  #          (it fills a slice per 200 ms send timeout)
  #   t1     learner + 1 actor as scripts/train.sh runs them
  #   t1pin  the same pinned to distinct CPUs (train.sh --pin)
  #   t2     train.learner_threads = 2 beside 1 actor
  #   a2     learner + 2 actors
  kinds=(alone t1 t1pin t2 a2)
  load_before=$(cut -d' ' -f1 /proc/loadavg)
  for ((rep = 1; rep <= E2E_RUNS; rep++)); do
    for kind in "${kinds[@]}"; do
      case $kind in
        alone) e2e_run "$kind-$rep" --actors 1 -- --minutes "$E2E_MINUTES" --set train.replay_ratio=1000000 \
          --set dqn.learning_starts=10000 ;;
        t1) e2e_run "$kind-$rep" --actors 1 -- --minutes "$E2E_MINUTES" ;;
        t1pin) e2e_run "$kind-$rep" --actors 1 --pin -- --minutes "$E2E_MINUTES" ;;
        t2) e2e_run "$kind-$rep" --actors 1 -- --minutes "$E2E_MINUTES" --set train.learner_threads=2 ;;
        a2) e2e_run "$kind-$rep" --actors 2 -- --minutes "$E2E_MINUTES" ;;
      esac
    done
  done
  # Median over the runs of a kind's field (1 learn steps/s, 2 transitions/s, 3 learner
  # CPUs, 4 actor CPUs, 5 learn steps per learner CPU second).
  med() { for ((rep = 1; rep <= E2E_RUNS; rep++)); do
      awk -v c="$2" '{ $5 = ($3 > 0 ? sprintf("%.0f", $1 / $3) : 0); print $c }' "$RUNS/$1-$rep.fig"; done | median; }
  # Median over the runs of the ratio of two kinds' learn steps/s, run by run (with a
  # third argument `cpu`: of their learn steps per learner CPU second).
  med_ratio() { for ((rep = 1; rep <= E2E_RUNS; rep++)); do
      paste -d' ' "$RUNS/$1-$rep.fig" "$RUNS/$2-$rep.fig" | awk -v cpu="${3:-}" '{
        if (cpu != "") { if ($3 > 0 && $5 > 0 && $7 > 0) printf "%.3f\n", ($1 / $3) / ($5 / $7) }
        else if ($5 > 0) printf "%.3f\n", $1 / $5 }'; done | median; }
  # Other work on the machine takes CPUs from these runs: the 1-minute load average
  # before and after them says how much.
  printf 'e2e_runs: %d runs of %s min per kind (medians below); load average %s before, %s after\n' \
    "$E2E_RUNS" "$E2E_MINUTES" "$load_before" "$(cut -d' ' -f1 /proc/loadavg)"
  echo "e2e_learner_alone_learn_steps_per_s: $(med alone 1) steps/s"
  echo "e2e_learner_alone_cpus: $(med alone 3) CPU s/s"
  echo "e2e_learner_alone_learn_steps_per_cpu_s: $(med alone 5) steps/CPU s"
  for kind in t1 t1pin t2 a2; do
    case $kind in
      t1) tag=1_actors ;; t1pin) tag=1_actors_pinned ;; t2) tag=1_actors_learner_threads_2 ;; a2) tag=2_actors ;;
    esac
    echo "e2e_transitions_per_s_$tag: $(med $kind 2) transitions/s"
    echo "e2e_learn_steps_per_s_$tag: $(med $kind 1) steps/s"
    echo "e2e_samples_learned_per_s_$tag: $(awk -v s="$(med $kind 1)" 'BEGIN { printf "%.0f", s * 64 }') samples/s"
    echo "e2e_learner_cpus_$tag: $(med $kind 3) CPU s/s"
    echo "e2e_actor_cpus_$tag: $(med $kind 4) CPU s/s"
    echo "e2e_learn_steps_per_learner_cpu_s_$tag: $(med $kind 5) steps/CPU s"
  done
  # Learn steps/s of each system over the learner alone's in the same round.
  echo "e2e_vs_learner_alone: $(med_ratio t1 alone) x"
  # The same per learner CPU second: what the learner's own IPC work (receiving and
  # inserting transitions, publishing weights) costs it, which other load on the
  # machine dilutes less than the wall-clock ratio.
  echo "e2e_vs_learner_alone_per_learner_cpu_s: $(med_ratio t1 alone cpu) x"
  echo "e2e_pinned_vs_learner_alone: $(med_ratio t1pin alone) x"
  echo "e2e_learner_threads_2_vs_1: $(med_ratio t2 t1) x"
  echo "e2e_2_actors_vs_learner_alone: $(med_ratio a2 alone) x"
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
    # thesis-10 measured again just before and just after the peer, and their mean set
    # beside it: the sim section ran minutes earlier, and the machine's speed drifts by
    # 2x in that time.
    n10() { AIRSEP_SIM_BENCH_ONLY=thesis-10 AIRSEP_SIM_BENCH_REPS=5 cargo bench --quiet -p airsep --bench sim 2>/dev/null | awk '{ print $2 }'; }
    before=$(n10)
    "$PY" bench/peers/bluesky_sector_cr.py "${HEAVY_SECONDS:-30}" 2>/dev/null | keep
    after=$(n10)
    awk -v a="$before" -v b="$after" 'BEGIN { if (a > 0 && b > 0) printf "aircraft_step_cost_n10_beside_bluesky: %.1f ns (%.1f before, %.1f after)\n", (a + b) / 2, a, b }' | keep
    ratio ratio_aircraft_step_vs_bluesky_sector_cr "$(fig bluesky_sector_cr_aircraft_step_cost)" "$(fig aircraft_step_cost_n10_beside_bluesky)"
  else
    echo "bluesky_peer: skipped (bluesky-gym could not be installed into $VENV)"
  fi
fi
