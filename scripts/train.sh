#!/usr/bin/env bash
# Starts one learner and N actors for a training run, restarts an actor that dies,
# resumes a learner that crashes from its newest checkpoint, and on Ctrl-C or SIGTERM
# stops everything gracefully after a final checkpoint.
set -uo pipefail
# Paths the user gives are relative to where they ran this; runs/ and the build are the
# project's.
CALLER_PWD=$PWD
cd "$(dirname "$0")/.."
abspath() { case "$1" in /*) echo "$1" ;; *) echo "$CALLER_PWD/$1" ;; esac; }

usage() {
  cat <<'USAGE'
usage: scripts/train.sh [--run NAME] [--actors N | --actors-per-core K] [--config FILE]
                        [--resume] [--runs-dir DIR] [--envs-per-actor K] [-- LEARNER ARGS]

  --run NAME            run name (default: run-YYYYmmdd-HHMMSS); files in runs/NAME/
  --actors N            actor processes (default: one per core beside the learner's, >= 1)
  --actors-per-core K   K actors per core instead (N = K x cores)
  --config FILE         TOML configuration ([sim], [dqn], [train]); see README
  --preset NAME         named configuration: thesis, realistic-10/25/50 [+noise][+delay]
  --resume              continue the run from its newest valid checkpoint
  --runs-dir DIR        where runs live (default: runs)
  --envs-per-actor K    simulators per actor process (default: train.envs_per_actor)
  -- LEARNER ARGS       passed to `airsep-learner train`, e.g. -- --minutes 5 --set dqn.lr=3e-4

Stop with Ctrl-C, SIGTERM, or scripts/stop.sh --run NAME (each writes a final checkpoint).
USAGE
}

RUN="run-$(date +%Y%m%d-%H%M%S)"
ACTORS=""
PER_CORE=""
CONFIG=""
PRESET=""
RESUME=0
RUNS_DIR="runs"
ENVS=""
LEARNER_ARGS=()
while [ $# -gt 0 ]; do
  case "$1" in
    --run) RUN="${2:?--run needs a NAME}"; shift 2 ;;
    --actors) ACTORS="${2:?--actors needs a number}"; shift 2 ;;
    --actors-per-core) PER_CORE="${2:?--actors-per-core needs a number}"; shift 2 ;;
    --config) CONFIG="$(abspath "${2:?--config needs a FILE}")"; shift 2 ;;
    --preset) PRESET="${2:?--preset needs a NAME}"; shift 2 ;;
    --resume) RESUME=1; shift ;;
    --runs-dir) RUNS_DIR="$(abspath "${2:?--runs-dir needs a DIR}")"; shift 2 ;;
    --envs-per-actor) ENVS="${2:?--envs-per-actor needs a number}"; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    --) shift; LEARNER_ARGS=("$@"); break ;;
    *) echo "train.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
is_count() { [[ "$1" =~ ^[0-9]+$ ]] && [ "$1" -ge 1 ]; }
if [ -n "$ACTORS" ] && [ -n "$PER_CORE" ]; then
  echo "train.sh: give --actors or --actors-per-core, not both" >&2; exit 2
fi
CORES=$(nproc 2>/dev/null || echo 1)
if [ -n "$ACTORS" ]; then
  is_count "$ACTORS" || { echo "train.sh: --actors expects a whole number >= 1, got '$ACTORS'" >&2; exit 2; }
  N=$ACTORS
elif [ -n "$PER_CORE" ]; then
  is_count "$PER_CORE" || { echo "train.sh: --actors-per-core expects a whole number >= 1, got '$PER_CORE'" >&2; exit 2; }
  N=$((PER_CORE * CORES))
else
  N=$((CORES - 1)); [ "$N" -ge 1 ] || N=1
fi
if [ -n "$ENVS" ]; then
  is_count "$ENVS" || { echo "train.sh: --envs-per-actor expects a whole number >= 1, got '$ENVS'" >&2; exit 2; }
fi
if [ -n "$CONFIG" ] && [ ! -f "$CONFIG" ]; then
  echo "train.sh: --config $CONFIG: no such file" >&2; exit 2
fi

BIN="target/release"
if [ -z "${AIRSEP_NO_BUILD:-}" ]; then
  cargo build --release --quiet --bins || { echo "train.sh: build failed" >&2; exit 1; }
fi
DIR="$RUNS_DIR/$RUN"
mkdir -p "$DIR"
echo $$ > "$DIR/train.pid"

learner_cmd=("$BIN/airsep-learner" train --run "$RUN" --runs-dir "$RUNS_DIR")
[ -n "$CONFIG" ] && learner_cmd+=(--config "$CONFIG")
[ -n "$PRESET" ] && learner_cmd+=(--preset "$PRESET")
log() { echo "train.sh: $*" | tee -a "$DIR/train.log" >&2; }

LPID=""
start_learner() {
  local extra=()
  [ "$RESUME" = 1 ] && extra+=(--resume)
  "${learner_cmd[@]}" "${extra[@]}" "${LEARNER_ARGS[@]}" &
  LPID=$!
  echo "$LPID" > "$DIR/learner.pid"
}
declare -a APID ASTART AFAILS
start_actor() {
  local k=$1 extra=()
  [ -n "$ENVS" ] && extra+=(--envs "$ENVS")
  ASTART[$k]=$SECONDS
  "$BIN/airsep-actor" --run "$RUN" --id "$k" --runs-dir "$RUNS_DIR" --num-actors "$N" "${extra[@]}" \
    >> "$DIR/actor-$k.log" 2>&1 &
  APID[$k]=$!
}

STOPPING=0
on_signal() {
  STOPPING=1
  log "stopping: asking the learner for a final checkpoint"
  [ -n "$LPID" ] && kill -TERM "$LPID" 2>/dev/null
}
trap on_signal INT TERM

log "run $RUN: 1 learner and $N actor(s) on $CORES core(s); logs in $DIR"
start_learner
for ((k = 0; k < N; k++)); do start_actor "$k"; done

RC=0
LEARNER_RESTARTS=0
while true; do
  sleep 0.5
  if ! kill -0 "$LPID" 2>/dev/null; then
    wait "$LPID"; rc=$?
    if [ "$STOPPING" = 1 ] || [ "$rc" = 0 ]; then
      RC=$rc
      break
    fi
    # 1 and 2 are the learner's own refusals (bad flag, config, run state): retrying
    # cannot help. A panic (101) or a signal (>128) is a crash worth resuming from.
    if [ "$rc" -lt 101 ]; then
      log "the learner refused to run (exit $rc): see its message above"
      RC=$rc
      STOPPING=1
      break
    fi
    LEARNER_RESTARTS=$((LEARNER_RESTARTS + 1))
    if [ "$LEARNER_RESTARTS" -gt 5 ]; then
      log "the learner failed $LEARNER_RESTARTS times (last exit $rc); giving up, see $DIR/learner.log"
      RC=1
      break
    fi
    log "the learner exited with $rc; resuming it from its newest checkpoint"
    RESUME=1
    start_learner
  fi
  if [ "$STOPPING" = 0 ]; then
    for ((k = 0; k < N; k++)); do
      if [ -n "${APID[$k]}" ] && ! kill -0 "${APID[$k]}" 2>/dev/null; then
        wait "${APID[$k]}"; rc=$?
        # An actor that keeps failing at once (refused by the learner, bad flag) is
        # given up on rather than restarted forever.
        if [ $((SECONDS - ASTART[$k])) -lt 5 ] && [ "$rc" -ne 137 ]; then
          AFAILS[$k]=$(( ${AFAILS[$k]:-0} + 1 ))
        else
          AFAILS[$k]=0
        fi
        if [ "${AFAILS[$k]}" -ge 5 ]; then
          log "actor $k failed $((AFAILS[$k])) times in a row right after starting (last exit $rc); not restarting it, see $DIR/actor-$k.log"
          APID[$k]=""
          continue
        fi
        log "actor $k exited with $rc; restarting it"
        start_actor "$k"
      fi
    done
  fi
done

# The learner told the actors to stop; give them a moment, then make sure.
actors_alive() {
  local k
  for ((k = 0; k < N; k++)); do [ -n "${APID[$k]}" ] && kill -0 "${APID[$k]}" 2>/dev/null && return 0; done
  return 1
}
for _ in $(seq 1 40); do actors_alive || break; sleep 0.25; done
for ((k = 0; k < N; k++)); do [ -n "${APID[$k]}" ] && kill -TERM "${APID[$k]}" 2>/dev/null; done
for _ in $(seq 1 20); do actors_alive || break; sleep 0.25; done
for ((k = 0; k < N; k++)); do [ -n "${APID[$k]}" ] && kill -KILL "${APID[$k]}" 2>/dev/null; done
wait 2>/dev/null
rm -f "$DIR/train.pid" "$DIR/learner.pid"
log "done (exit $RC)"
exit "$RC"
