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
                        [--resume] [--runs-dir DIR] [--envs-per-actor K]
                        [--failure-window-s S] [--pin | --no-pin] [-- LEARNER ARGS]

  --run NAME            run name (default: run-YYYYmmdd-HHMMSS); files in runs/NAME/
  --actors N            actor processes (default: one per core beside the learner's, >= 1)
  --actors-per-core K   K actors per core instead (N = K x cores)
  --config FILE         TOML configuration ([sim], [dqn], [train]); see README
  --preset NAME         named configuration: thesis, realistic-10/25/50 [+noise][+delay]
  --resume              continue the run from its newest valid checkpoint
  --runs-dir DIR        where runs live (default: runs)
  --envs-per-actor K    simulators per actor process (default: train.envs_per_actor)
  --failure-window-s S  give up when the learner has crashed 6 times within S seconds
                        (default 600); crashes further apart are resumed however many
  --pin                 pin the learner to the first T of this shell's CPUs (T =
                        train.learner_threads as given by --set or --config's [train],
                        else 1) and the actors round-robin to the others, one CPU each
                        (taskset); nothing is pinned when no CPU is left for the actors.
                        Off by default: two pinned runs on one machine would share the
                        same CPUs while others idle
  --no-pin              leave placement to the scheduler (the default)
  -- LEARNER ARGS       passed to `airsep-learner train`, e.g. -- --minutes 5 --set dqn.lr=3e-4

Stop with Ctrl-C, SIGTERM, or scripts/stop.sh --run NAME (each writes a final checkpoint).
One supervisor owns a run: a second train.sh for a run in use (or one whose learner or
actors outlived a killed train.sh) is refused with exit 75 and changes nothing.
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
FAILURE_WINDOW_S=600
PIN=0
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
    --failure-window-s) FAILURE_WINDOW_S="${2:?--failure-window-s needs a number of seconds}"; shift 2 ;;
    --pin) PIN=1; shift ;;
    --no-pin) PIN=0; shift ;;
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
if ! [[ "$FAILURE_WINDOW_S" =~ ^[0-9]+$ ]]; then
  echo "train.sh: --failure-window-s expects a whole number of seconds, got '$FAILURE_WINDOW_S'" >&2; exit 2
fi
if [ -n "$CONFIG" ] && [ ! -f "$CONFIG" ]; then
  echo "train.sh: --config $CONFIG: no such file" >&2; exit 2
fi
# The learner checks the name too, but the directory (and its lock) is made before it runs.
if ! [[ "$RUN" =~ ^[A-Za-z0-9_-]+$ ]]; then
  echo "train.sh: --run expects letters, digits, '_' and '-', got '$RUN'" >&2; exit 2
fi

source scripts/lib/run_owner.sh
mkdir -p "$RUNS_DIR/$RUN" || { echo "train.sh: cannot create $RUNS_DIR/$RUN" >&2; exit 1; }
DIR=$(cd "$RUNS_DIR/$RUN" && pwd -P)
STOP_HINT="scripts/stop.sh --run $RUN --runs-dir $(dirname "$DIR")"

# Refuses to start beside the live processes PIDS (one a line) of this run, touching
# nothing of it.
refuse_in_use() {
  local pids=$1 pid supervisor=0
  echo "train.sh: run '$RUN' in $(dirname "$DIR") is in use; nothing was started or changed:" >&2
  for pid in $pids; do
    echo "train.sh:   $(describe_pid "$pid")" >&2
    [ "$(pid_role "$pid")" = supervisor ] && supervisor=1
  done
  if [ -z "$pids" ]; then
    echo "train.sh:   (by a process that ended just now; try again)" >&2
  elif [ "$supervisor" = 0 ]; then
    echo "train.sh: no train.sh supervises them: they outlived a supervisor that was killed, or were started by hand" >&2
  fi
  echo "train.sh: stop it with $STOP_HINT, or wait for it to end" >&2
  exit 75
}
# The lock lives on descriptor 9, which the learner and actors inherit on purpose (see
# scripts/lib/run_owner.sh); commands that are not part of the run get `9>&-`.
exec 9>>"$(run_lock_file "$DIR")" || { echo "train.sh: cannot open $(run_lock_file "$DIR")" >&2; exit 1; }
if ! flock -n 9; then
  exec 9>&-
  refuse_in_use "$(run_pids "$DIR" $$)"
fi
# Holding the lock, the run may still have a learner or actors started by hand or by a
# supervisor from before the lock existed.
OTHERS=$({ pids_holding "$DIR/learner.lock"; run_processes_by_cmdline "$(dirname "$DIR")" "$RUN"; } |
  sort -un | while read -r pid; do pid_alive "$pid" && echo "$pid"; done)
if [ -n "$OTHERS" ]; then
  exec 9>&-
  refuse_in_use "$OTHERS"
fi

BIN="target/release"
[ -n "${AIRSEP_BIN_DIR:-}" ] && BIN="$(abspath "$AIRSEP_BIN_DIR")"
if [ -z "${AIRSEP_NO_BUILD:-}" ]; then
  cargo build --release --quiet --bins 9>&- || { echo "train.sh: build failed" >&2; exit 1; }
fi
echo $$ > "$DIR/train.pid"
rm -f "$DIR/learner.pid"

# CPU placement (--pin): the CPUs this shell may use, one a line, from its affinity list
# (`0-3,6` style; a container may allow fewer than the machine has).
allowed_cpus() {
  local list part
  list=$(taskset -pc $$ 2>/dev/null | sed 's/.*: //') || return 0
  IFS=, read -ra parts <<<"$list"
  for part in "${parts[@]}"; do
    if [[ "$part" == *-* ]]; then seq "${part%-*}" "${part#*-}"; else echo "$part"; fi
  done
}
# train.learner_threads as this invocation gives it (--config's [train], then --set,
# the last one winning); 1 when not given.
learner_threads() {
  local t="" a
  if [ -n "$CONFIG" ]; then
    t=$(awk -F= '/^[[:space:]]*\[/ { s = $0; gsub(/[[:space:]]/, "", s) }
                 s == "[train]" && $1 ~ /^[[:space:]]*learner_threads[[:space:]]*$/ { v = $2; gsub(/[[:space:]]|#.*/, "", v); print v }' "$CONFIG" | tail -n 1)
  fi
  for a in "${LEARNER_ARGS[@]}"; do
    case "$a" in
      train.learner_threads=*) t=${a#train.learner_threads=} ;;
      --set=train.learner_threads=*) t=${a#--set=train.learner_threads=} ;;
    esac
  done
  [[ "$t" =~ ^[0-9]+$ ]] && [ "$t" -ge 1 ] || t=1
  echo "$t"
}
LEARNER_PIN=()
declare -a ACTOR_CPU=()
pin_placement() {
  local cpus t rest k
  if ! command -v taskset >/dev/null; then
    log "not pinning: taskset (util-linux) is not installed"
    return
  fi
  mapfile -t cpus < <(allowed_cpus)
  t=$(learner_threads)
  if [ "${#cpus[@]}" -le "$t" ]; then
    log "not pinning: the learner's $t thread(s) leave none of the ${#cpus[@]} CPU(s) for the actors"
    return
  fi
  LEARNER_PIN=(taskset -c "$(IFS=,; echo "${cpus[*]:0:t}")")
  rest=("${cpus[@]:t}")
  for ((k = 0; k < N; k++)); do ACTOR_CPU[k]=${rest[k % ${#rest[@]}]}; done
  log "pinned: the learner ($t thread(s)) on CPU(s) ${LEARNER_PIN[2]}, the actors round-robin on ${rest[*]}"
}

learner_cmd=("$BIN/airsep-learner" train --run "$RUN" --runs-dir "$(dirname "$DIR")")
[ -n "$CONFIG" ] && learner_cmd+=(--config "$CONFIG")
[ -n "$PRESET" ] && learner_cmd+=(--preset "$PRESET")
log() { echo "train.sh: $*" | tee -a "$DIR/train.log" >&2; }

# The learner's stderr (its errors and panics, which its own learner.log misses) goes to
# the terminal as before and into learner-stderr.log, one marked section per start.
LSTDERR="$DIR/learner-stderr.log"
LPID=""
start_learner() {
  local extra=()
  [ "$RESUME" = 1 ] && extra+=(--resume)
  echo "== train.sh: learner started $(date -u +%Y-%m-%dT%H:%M:%SZ)" >> "$LSTDERR"
  "${LEARNER_PIN[@]}" "${learner_cmd[@]}" "${extra[@]}" "${LEARNER_ARGS[@]}" 2> >(tee -a "$LSTDERR" >&2 9>&-) &
  LPID=$!
  echo "$LPID" > "$DIR/learner.pid"
}
# The learner's stderr since its latest start, backtraces left out (the message that
# matters comes before or after one).
latest_learner_stderr() {
  awk '/^== train.sh: learner started/ { n = 0; skip = 0; delete buf; next }
       /^stack backtrace:/ { skip = 1; next }
       skip && /^note: .*RUST_BACKTRACE/ { skip = 0; next }
       !skip { buf[n++] = $0 }
       END { for (i = 0; i < n; i++) print buf[i] }' "$LSTDERR" 2>/dev/null
}
# Shows the learner's last words of its latest start: its stderr, else learner.log.
show_learner_tail() {
  local lines
  lines=$(latest_learner_stderr | tail -n 8)
  if [ -z "$lines" ]; then
    lines=$(tail -n 5 "$DIR/learner.log" 2>/dev/null)
    [ -n "$lines" ] && log "its stderr is empty; the end of $DIR/learner.log:"
  else
    log "its last words ($LSTDERR):"
  fi
  while IFS= read -r l; do log "  | $l"; done <<<"$lines"
}
exit_meaning() {
  if [ "$1" -gt 128 ]; then echo "exit $1, killed by SIG$(kill -l $(($1 - 128)) 2>/dev/null)"; else echo "exit $1"; fi
}
# What the learner's exit codes below 101 say (learner/src/exit_code.rs): none is worth
# retrying. One that aborts because the memory its configuration needs cannot be had
# (before the learner checked it itself) would fail the same way again. A panic (101) or
# any other signal is a crash worth resuming from.
retry_cannot_help() {
  [ "$1" -lt 101 ] && return 0
  [ "$1" = 134 ] && latest_learner_stderr | grep -q "memory allocation of .* failed"
}
refusal_meaning() {
  case "$1" in
    1) echo "stopped on an error while running (exit 1)" ;;
    2) echo "refused its command line (exit 2)" ;;
    3) echo "refused its configuration or the run's state (exit 3)" ;;
    4) echo "found the run locked by another learner (exit 4)" ;;
    134) echo "could not allocate the memory its configuration needs ($(exit_meaning 134))" ;;
    *) echo "stopped ($(exit_meaning "$1"))" ;;
  esac
}
declare -a APID ASTART AFAILS
start_actor() {
  local k=$1 extra=() pin=()
  [ -n "$ENVS" ] && extra+=(--envs "$ENVS")
  [ -n "${ACTOR_CPU[$k]:-}" ] && pin=(taskset -c "${ACTOR_CPU[$k]}")
  ASTART[$k]=$SECONDS
  "${pin[@]}" "$BIN/airsep-actor" --run "$RUN" --id "$k" --runs-dir "$(dirname "$DIR")" --num-actors "$N" "${extra[@]}" \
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
if [ "$PIN" = 1 ]; then pin_placement; fi
start_learner
for ((k = 0; k < N; k++)); do start_actor "$k"; done

RC=0
# When the learner crashed, in seconds since start; only those within the window count.
declare -a CRASHES=()
MAX_CRASHES=6
while true; do
  sleep 0.5 9>&-
  if ! kill -0 "$LPID" 2>/dev/null; then
    wait "$LPID"; rc=$?
    if [ "$STOPPING" = 1 ] || [ "$rc" = 0 ]; then
      RC=$rc
      break
    fi
    if retry_cannot_help "$rc"; then
      log "the learner $(refusal_meaning "$rc"), which retrying cannot fix; not restarting it"
      show_learner_tail
      RC=$rc
      STOPPING=1
      break
    fi
    recent=()
    for t in "${CRASHES[@]}"; do [ $((SECONDS - t)) -lt "$FAILURE_WINDOW_S" ] && recent+=("$t"); done
    CRASHES=("${recent[@]}" "$SECONDS")
    [ "$FAILURE_WINDOW_S" = 0 ] && CRASHES=()
    [ "$rc" != 137 ] && show_learner_tail
    if [ "${#CRASHES[@]}" -ge "$MAX_CRASHES" ]; then
      log "the learner crashed ${#CRASHES[@]} times within ${FAILURE_WINDOW_S} s (last $(exit_meaning "$rc")); giving up, see $DIR/learner.log and $LSTDERR"
      RC=1
      break
    fi
    log "the learner crashed ($(exit_meaning "$rc"); ${#CRASHES[@]} of $MAX_CRASHES allowed within ${FAILURE_WINDOW_S} s); resuming it from its newest checkpoint"
    RESUME=1
    start_learner
  fi
  if [ "$STOPPING" = 0 ]; then
    for ((k = 0; k < N; k++)); do
      if [ -n "${APID[$k]}" ] && ! kill -0 "${APID[$k]}" 2>/dev/null; then
        wait "${APID[$k]}"; rc=$?
        # Exit 0 is an actor told to stop (by the learner, or a signal of its own): not
        # a death.
        if [ "$rc" = 0 ]; then
          log "actor $k stopped (exit 0); not restarting it"
          APID[$k]=""
          continue
        fi
        # An actor that keeps failing at once (refused by the learner, bad flag) is
        # given up on rather than restarted forever.
        if [ $((SECONDS - ASTART[$k])) -lt 5 ] && [ "$rc" -ne 137 ]; then
          AFAILS[$k]=$(( ${AFAILS[$k]:-0} + 1 ))
        else
          AFAILS[$k]=0
        fi
        if [ "${AFAILS[$k]}" -ge 5 ]; then
          log "actor $k failed $((AFAILS[$k])) times in a row right after starting (last $(exit_meaning "$rc")); not restarting it, see $DIR/actor-$k.log"
          APID[$k]=""
          continue
        fi
        log "actor $k exited ($(exit_meaning "$rc")); restarting it"
        start_actor "$k"
      fi
    done
  fi
done

# A learner that stopped cleanly told the actors to stop; give them a moment, then make
# sure. One that failed told them nothing.
actors_alive() {
  local k
  for ((k = 0; k < N; k++)); do [ -n "${APID[$k]}" ] && kill -0 "${APID[$k]}" 2>/dev/null && return 0; done
  return 1
}
if [ "$RC" = 0 ]; then
  for _ in $(seq 1 40); do actors_alive || break; sleep 0.25 9>&-; done
fi
for ((k = 0; k < N; k++)); do [ -n "${APID[$k]}" ] && kill -TERM "${APID[$k]}" 2>/dev/null; done
for _ in $(seq 1 20); do actors_alive || break; sleep 0.25 9>&-; done
for ((k = 0; k < N; k++)); do [ -n "${APID[$k]}" ] && kill -KILL "${APID[$k]}" 2>/dev/null; done
wait 2>/dev/null
rm -f "$DIR/train.pid" "$DIR/learner.pid"
log "done (exit $RC)"
exit "$RC"
