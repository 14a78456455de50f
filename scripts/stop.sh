#!/usr/bin/env bash
# Stops a running training run gracefully: the learner writes a final checkpoint and
# tells its actors to stop. Waits until every process of the run has ended. Signals only
# a process that is this run's (it holds the run's lock, or its command line names the
# run), never whatever a stale pid file names.
set -uo pipefail
CALLER_PWD=$PWD
cd "$(dirname "$0")/.."
source scripts/lib/run_owner.sh
RUN=""
RUNS_DIR="runs"
TIMEOUT_S=60
while [ $# -gt 0 ]; do
  case "$1" in
    --run) RUN="${2:?--run needs a NAME}"; shift 2 ;;
    --runs-dir) RUNS_DIR="${2:?--runs-dir needs a DIR}"; [[ "$RUNS_DIR" = /* ]] || RUNS_DIR="$CALLER_PWD/$RUNS_DIR"; shift 2 ;;
    --timeout-s) TIMEOUT_S="${2:?--timeout-s needs a number of seconds}"; shift 2 ;;
    -h|--help) echo "usage: scripts/stop.sh --run NAME [--runs-dir DIR] [--timeout-s S (default 60)]"; exit 0 ;;
    *) echo "stop.sh: unknown option '$1' (usage: scripts/stop.sh --run NAME)" >&2; exit 2 ;;
  esac
done
[ -n "$RUN" ] || { echo "stop.sh: --run NAME is required" >&2; exit 2; }
[[ "$TIMEOUT_S" =~ ^[0-9]+$ ]] || { echo "stop.sh: --timeout-s expects a whole number of seconds, got '$TIMEOUT_S'" >&2; exit 2; }
[ -d "$RUNS_DIR/$RUN" ] || { echo "stop.sh: no run '$RUN' in $RUNS_DIR/" >&2; exit 2; }
DIR=$(cd "$RUNS_DIR/$RUN" && pwd -P)

# The pid files are hints only: a pid they name that is not this run's is left alone.
for f in train.pid learner.pid; do
  [ -f "$DIR/$f" ] || continue
  pid=$(tr -d '[:space:]' <"$DIR/$f")
  if pid_alive "$pid" && ! pid_of_run "$DIR" "$pid"; then
    echo "stop.sh: $DIR/$f names $(describe_pid "$pid"), which is not a process of run '$RUN'; leaving it alone" >&2
  fi
done

# Whom to signal: the supervisor, which forwards the stop; without one (it was killed,
# or the learner was started by hand) the learner, which stops its actors; without a
# learner, the actors themselves.
PIDS=$(run_pids "$DIR" $$)
declare -A BY_ROLE=()
for pid in $PIDS; do
  role=$(pid_role "$pid")
  BY_ROLE[$role]="${BY_ROLE[$role]:-} $pid"
done
TARGETS=${BY_ROLE[supervisor]:-${BY_ROLE[learner]:-${BY_ROLE[actor]:-}}}
if [ -z "${TARGETS// /}" ]; then
  echo "stop.sh: run '$RUN' is not running" >&2
  exit 1
fi
[ -z "${BY_ROLE[supervisor]:-}" ] &&
  echo "stop.sh: run '$RUN' has no supervisor (train.sh) alive; stopping its remaining processes" >&2
for pid in $TARGETS; do kill -TERM "$pid" 2>/dev/null; done

end=$((SECONDS + TIMEOUT_S))
while [ "$SECONDS" -le "$end" ]; do
  LEFT=$(run_pids "$DIR" $$)
  [ -z "$LEFT" ] && { echo "stop.sh: run '$RUN' stopped"; exit 0; }
  sleep 0.25
done
echo "stop.sh: run '$RUN' did not stop within $TIMEOUT_S s; still running:" >&2
for pid in $LEFT; do echo "stop.sh:   $(describe_pid "$pid")" >&2; done
exit 1
