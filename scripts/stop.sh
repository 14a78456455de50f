#!/usr/bin/env bash
# Stops a running training run gracefully: the learner writes a final checkpoint and
# tells its actors to stop. Waits until the run has ended.
set -uo pipefail
CALLER_PWD=$PWD
cd "$(dirname "$0")/.."
RUN=""
RUNS_DIR="runs"
while [ $# -gt 0 ]; do
  case "$1" in
    --run) RUN="${2:?--run needs a NAME}"; shift 2 ;;
    --runs-dir) RUNS_DIR="${2:?--runs-dir needs a DIR}"; [[ "$RUNS_DIR" = /* ]] || RUNS_DIR="$CALLER_PWD/$RUNS_DIR"; shift 2 ;;
    -h|--help) echo "usage: scripts/stop.sh --run NAME [--runs-dir DIR]"; exit 0 ;;
    *) echo "stop.sh: unknown option '$1' (usage: scripts/stop.sh --run NAME)" >&2; exit 2 ;;
  esac
done
[ -n "$RUN" ] || { echo "stop.sh: --run NAME is required" >&2; exit 2; }
DIR="$RUNS_DIR/$RUN"
# Alive and not a zombie (an exited child its parent has not reaped yet).
alive() { kill -0 "$1" 2>/dev/null && [[ "$(ps -o stat= -p "$1" 2>/dev/null)" != Z* ]]; }
[ -d "$DIR" ] || { echo "stop.sh: no run '$RUN' in $RUNS_DIR/" >&2; exit 2; }
PID=""
for f in train.pid learner.pid; do
  if [ -f "$DIR/$f" ] && alive "$(cat "$DIR/$f")"; then PID=$(cat "$DIR/$f"); break; fi
done
[ -n "$PID" ] || { echo "stop.sh: run '$RUN' is not running" >&2; exit 1; }
kill -TERM "$PID"
for _ in $(seq 1 240); do
  alive "$PID" || { echo "stop.sh: run '$RUN' stopped"; exit 0; }
  sleep 0.25
done
echo "stop.sh: run '$RUN' did not stop within 60 s (pid $PID)" >&2
exit 1
