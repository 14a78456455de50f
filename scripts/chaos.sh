#!/usr/bin/env bash
# Fault injection: trains a scratch run under train.sh and SIGKILLs its learner and
# actors at seeded random moments (some right after a checkpoint appears, some while
# one is being written), then checks that the run came through: every learner resumed
# from the newest checkpoint there was, env steps never went back by more than one
# checkpoint interval nor counted more than was flown, only one learner at a time, no
# torn CSV row, no checkpoint temporary file and no shared memory of the run left.
# Prints one `name: value` line per count and exits 0 only when every check holds.
set -uo pipefail
CALLER_PWD=$PWD
cd "$(dirname "$0")/.."
source scripts/lib/run_owner.sh
abspath() { case "$1" in /*) echo "$1" ;; *) echo "$CALLER_PWD/$1" ;; esac; }

usage() {
  cat <<'USAGE'
usage: scripts/chaos.sh [--kills-learner N] [--kills-actor N] [--seconds S] [--seed K]
                        [--actors N] [--runs-dir DIR] [--keep]

  --kills-learner N   learner SIGKILLs (default 20)
  --kills-actor N     actor SIGKILLs (default 20)
  --seconds S         time for the kills (default 600); the run stops when they are done
                      or the time is up (then the result is FAIL: incomplete)
  --seed K            seeds the kill schedule (default 1)
  --actors N          actors under train.sh (default 2)
  --runs-dir DIR      where the scratch run goes (default: a new temporary directory,
                      removed afterwards unless --keep or a check failed)
USAGE
}

KILLS_LEARNER=20
KILLS_ACTOR=20
BUDGET_S=600
SEED=1
ACTORS=2
RUNS_DIR=""
KEEP=0
while [ $# -gt 0 ]; do
  case "$1" in
    --kills-learner) KILLS_LEARNER="${2:?--kills-learner needs a number}"; shift 2 ;;
    --kills-actor) KILLS_ACTOR="${2:?--kills-actor needs a number}"; shift 2 ;;
    --seconds) BUDGET_S="${2:?--seconds needs a number}"; shift 2 ;;
    --seed) SEED="${2:?--seed needs a number}"; shift 2 ;;
    --actors) ACTORS="${2:?--actors needs a number}"; shift 2 ;;
    --runs-dir) RUNS_DIR="$(abspath "${2:?--runs-dir needs a DIR}")"; shift 2 ;;
    --keep) KEEP=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "chaos.sh: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
for pair in "--kills-learner:$KILLS_LEARNER:0" "--kills-actor:$KILLS_ACTOR:0" "--seconds:$BUDGET_S:1" \
            "--seed:$SEED:0" "--actors:$ACTORS:1"; do
  IFS=: read -r flag value least <<<"$pair"
  if ! [[ "$value" =~ ^[0-9]+$ ]] || [ "$value" -lt "$least" ]; then
    echo "chaos.sh: $flag expects a whole number >= $least, got '$value'" >&2; exit 2
  fi
done

BIN="target/release"
[ -n "${AIRSEP_BIN_DIR:-}" ] && BIN="$(abspath "$AIRSEP_BIN_DIR")"
if [ -z "${AIRSEP_NO_BUILD:-}" ]; then
  cargo build --release --quiet --bins || { echo "chaos.sh: build failed" >&2; exit 1; }
fi
OWN_RUNS_DIR=0
if [ -z "$RUNS_DIR" ]; then
  RUNS_DIR=$(mktemp -d "${TMPDIR:-/tmp}/airsep-chaos.XXXXXX") || exit 1
  OWN_RUNS_DIR=1
fi
mkdir -p "$RUNS_DIR" && RUNS_DIR=$(cd "$RUNS_DIR" && pwd -P)
RUN="chaos-$SEED-$$"
DIR="$RUNS_DIR/$RUN"
CKPTS="$DIR/checkpoints"
IOX_ROOT=/tmp/iceoryx2
# bash's generator, seeded: the schedule is a function of --seed (the moments it lands
# on depend on the machine's speed).
RANDOM=$SEED
say() { echo "chaos.sh: $*" >&2; }
rand_between() { echo $(($1 + RANDOM % ($2 - $1 + 1))); }
sleep_ms() { sleep "$(printf '%d.%03d' $(($1 / 1000)) $(($1 % 1000)))"; }

# --- observing the run -------------------------------------------------------------
newest_ckpt_steps() {
  local f best=-1 n
  for f in "$CKPTS"/ckpt-*.bin; do
    [ -e "$f" ] || continue
    n=${f##*/ckpt-}; n=$((10#${n%.bin}))
    [ "$n" -gt "$best" ] && best=$n
  done
  echo "$best"
}
# Whether learner PID is writing a checkpoint (its temporary file, named for it, exists).
ckpt_tmp_present() { compgen -G "$CKPTS/*.tmp$1" >/dev/null; }
resumes() { grep -cE '^resuming |starting it afresh' "$DIR/learner.log" 2>/dev/null || true; }
last_resume_steps() {
  local line
  line=$(grep -E '^resuming |starting it afresh' "$DIR/learner.log" | tail -n 1)
  if [[ "$line" =~ \(env\ steps\ ([0-9]+), ]]; then echo "${BASH_REMATCH[1]}"; else echo 0; fi
}
# Env steps of the newest complete row of metrics.csv.
last_row_steps() {
  tail -n 4 "$DIR/metrics.csv" 2>/dev/null | awk -F, 'NF == 16 && $4 ~ /^[0-9]+$/ { s = $4 } END { print s + 0 }'
}
pids_with_role() {
  local pid
  for pid in $(run_pids "$DIR" $$); do [ "$(pid_role "$pid")" = "$1" ] && echo "$pid"; done
}
actor_pid() {
  local pid
  for pid in $(pids_with_role actor); do
    [[ " $(pid_cmdline "$pid") " == *" --id $1 "* ]] && { echo "$pid"; return; }
  done
}
learner_pid() {
  local pid
  pid=$(tr -d '[:space:]' 2>/dev/null <"$DIR/learner.pid")
  pid_alive "$pid" && [ "$(pid_role "$pid")" = learner ] && pid_of_run "$DIR" "$pid" && echo "$pid"
}
LEARNERS_MAX=0
note_learners() {
  local n
  n=$(pids_with_role learner | wc -l)
  [ "$n" -le "$LEARNERS_MAX" ] || LEARNERS_MAX=$n
}
# iceoryx2 keeps a service's static description under $IOX_ROOT/services (naming it)
# and its segments in /dev/shm (named by the service's hash); a node's under
# $IOX_ROOT/nodes/ID. Remember every one of this run's as it appears.
declare -A SERVICE_HASHES=() NODE_IDS=()
note_iceoryx() {
  local f h d
  for f in $(grep -l "service_name = \"airsep/$RUN/" "$IOX_ROOT"/services/*.service 2>/dev/null); do
    h=${f##*/iox2_}; SERVICE_HASHES[${h%.service}]=1
  done
  for f in $(grep -l "name = \"airsep/$RUN/" "$IOX_ROOT"/nodes/*/iox2_node.details 2>/dev/null); do
    d=${f%/iox2_node.details}; NODE_IDS[${d##*/}]=1
  done
}
iceoryx_left() {
  local h id n=0
  for h in "${!SERVICE_HASHES[@]}"; do
    n=$((n + $(compgen -G "/dev/shm/*$h*" | wc -l) + $(compgen -G "$IOX_ROOT/services/*$h*" | wc -l)))
  done
  for id in "${!NODE_IDS[@]}"; do
    n=$((n + $(compgen -G "$IOX_ROOT/nodes/*$id*" | wc -l)))
  done
  echo "$n"
}
# Waits up to $1 seconds for the command $2... to succeed.
wait_until() {
  local end=$((SECONDS + $1)); shift
  while [ "$SECONDS" -le "$end" ]; do "$@" && return 0; sleep "${POLL_S:-0.05}"; done
  return 1
}
has_learner_and_ckpt() { [ -n "$(learner_pid)" ] && [ "$(newest_ckpt_steps)" -ge 0 ]; }

# --- the run -------------------------------------------------------------------------
MINUTES=$((BUDGET_S / 60 + 10))
say "run $RUN in $RUNS_DIR: $KILLS_LEARNER learner and $KILLS_ACTOR actor SIGKILLs within $BUDGET_S s, seed $SEED"
# The supervisor's crash window is 1 s: here the learner is killed on purpose, far more
# often than train.sh's default (6 crashes in 600 s) would take.
AIRSEP_NO_BUILD=1 AIRSEP_BIN_DIR="$BIN" bash scripts/train.sh --run "$RUN" --runs-dir "$RUNS_DIR" \
  --actors "$ACTORS" --failure-window-s 1 -- --minutes "$MINUTES" \
  --set train.checkpoint_every_s=1 --set dqn.replay_capacity=20000 \
  >"$RUNS_DIR/$RUN-train.out" 2>&1 &
TPID=$!
# Interrupted, it stops the run it started rather than leave it training.
trap 'say "interrupted; stopping the run"; bash scripts/stop.sh --run "$RUN" --runs-dir "$RUNS_DIR" >&2; exit 130' INT TERM
# Every checkpoint that ever appears (pruning keeps only the newest few), for the
# interval between two in env steps.
SEEN="$RUNS_DIR/$RUN-checkpoints-seen.txt"
( while kill -0 "$TPID" 2>/dev/null; do ls "$CKPTS" 2>/dev/null; sleep 0.2; done >"$SEEN" ) &
OBSERVER=$!
FAILURES=()
fail() { FAILURES+=("$*"); say "FAIL: $*"; }

K_LEARNER=0 K_AFTER_CKPT=0 K_MID_WRITE=0 K_RANDOM=0 K_ACTOR=0
RESUMED_VALID=0 ACTOR_RESTARTS=0 STEPS_BACK_MAX=0
DEADLINE=$((SECONDS + BUDGET_S))
MEAN_DELAY_MS=$(( BUDGET_S * 1000 / 2 / (KILLS_LEARNER + KILLS_ACTOR + 1) ))
[ "$MEAN_DELAY_MS" -gt 3000 ] && MEAN_DELAY_MS=3000
[ "$MEAN_DELAY_MS" -lt 300 ] && MEAN_DELAY_MS=300

kill_learner() {
  local mode=$((RANDOM % 3)) pid before_ckpt before_rows before_resumes resumed back mid=0
  pid=$(learner_pid)
  [ -n "$pid" ] || { fail "no learner to kill (kill $((K_LEARNER + 1)))"; return 1; }
  before_resumes=$(resumes)
  note_learners
  # Everything is looked up beforehand so that the kill follows the awaited moment
  # within a few milliseconds.
  case $mode in
    0) sleep_ms "$(rand_between 100 $((2 * MEAN_DELAY_MS)))" ;;
    1) POLL_S=0.005 wait_until 15 test_newer_ckpt "$(newest_ckpt_steps)" ;;
    2) POLL_S=0.002 wait_until 15 ckpt_tmp_present "$pid" ;;
  esac
  ckpt_tmp_present "$pid" && mid=1
  kill -KILL "$pid"
  # A dead learner renames nothing: what is there now is what there was at the kill.
  before_ckpt=$(newest_ckpt_steps)
  before_rows=$(last_row_steps)
  K_LEARNER=$((K_LEARNER + 1))
  if [ "$mid" = 1 ]; then K_MID_WRITE=$((K_MID_WRITE + 1))
  elif [ "$mode" = 1 ]; then K_AFTER_CKPT=$((K_AFTER_CKPT + 1))
  else K_RANDOM=$((K_RANDOM + 1)); fi
  if ! wait_until 90 resumed_since "$before_resumes"; then
    fail "the learner did not resume after kill $K_LEARNER"; return 1
  fi
  note_iceoryx
  note_learners
  # Resuming from the newest checkpoint there was loses only the steps since it was
  # written: env steps go back by less than one checkpoint interval.
  resumed=$(last_resume_steps)
  if [ "$resumed" -ge "$before_ckpt" ]; then
    RESUMED_VALID=$((RESUMED_VALID + 1))
  else
    fail "kill $K_LEARNER: resumed at $resumed env steps, but checkpoint $before_ckpt existed"
  fi
  back=$((before_rows - resumed))
  [ "$back" -gt "$STEPS_BACK_MAX" ] && STEPS_BACK_MAX=$back
  return 0
}
test_newer_ckpt() { [ "$(newest_ckpt_steps)" -gt "$1" ]; }
resumed_since() { [ "$(resumes)" -gt "$1" ] && [ -n "$(learner_pid)" ]; }

kill_actor() {
  local k=$((RANDOM % ACTORS)) pid
  sleep_ms "$(rand_between 100 $((2 * MEAN_DELAY_MS)))"
  wait_until 30 actor_running "$k"
  pid=$(actor_pid "$k")
  [ -n "$pid" ] || { fail "actor $k is not running (kill $((K_ACTOR + 1)))"; return 1; }
  kill -KILL "$pid"
  K_ACTOR=$((K_ACTOR + 1))
  if wait_until 60 actor_replaced "$k" "$pid"; then
    ACTOR_RESTARTS=$((ACTOR_RESTARTS + 1))
  else
    fail "actor $k was not restarted after kill $K_ACTOR"
  fi
  note_iceoryx
  note_learners
  return 0
}
actor_running() { [ -n "$(actor_pid "$1")" ]; }
actor_replaced() { local p; p=$(actor_pid "$1"); [ -n "$p" ] && [ "$p" != "$2" ]; }

if ! wait_until 120 has_learner_and_ckpt; then
  fail "the run did not start (no learner with a checkpoint within 120 s; see $RUNS_DIR/$RUN-train.out)"
fi
note_iceoryx
# The schedule: the kills in a seeded random order.
EVENTS=()
for ((i = 0; i < KILLS_LEARNER; i++)); do EVENTS+=(L); done
for ((i = 0; i < KILLS_ACTOR; i++)); do EVENTS+=(A); done
for ((i = ${#EVENTS[@]} - 1; i > 0; i--)); do
  j=$((RANDOM % (i + 1))); t=${EVENTS[$i]}; EVENTS[$i]=${EVENTS[$j]}; EVENTS[$j]=$t
done
if [ ${#FAILURES[@]} = 0 ]; then
  for e in "${EVENTS[@]}"; do
    if [ "$SECONDS" -ge "$DEADLINE" ]; then
      fail "incomplete: $K_LEARNER + $K_ACTOR of $KILLS_LEARNER + $KILLS_ACTOR kills within $BUDGET_S s"
      break
    fi
    if ! kill -0 "$TPID" 2>/dev/null; then fail "train.sh ended during the kills"; break; fi
    if [ "$e" = L ]; then kill_learner || break; else kill_actor || break; fi
  done
fi

# --- the end: stop, then look at what is left ----------------------------------------
sleep 1
note_iceoryx
STOP_OUT=$(bash scripts/stop.sh --run "$RUN" --runs-dir "$RUNS_DIR" 2>&1); STOP_RC=$?
if [ "$STOP_RC" != 0 ]; then
  fail "stop.sh: $STOP_OUT"
  for pid in $(run_pids "$DIR" $$); do kill -KILL "$pid" 2>/dev/null; done
fi
wait "$TPID"; TRAIN_RC=$?
[ "$TRAIN_RC" = 0 ] || fail "train.sh exited with $TRAIN_RC (see $RUNS_DIR/$RUN-train.out)"
wait "$OBSERVER" 2>/dev/null
GAP_MAX=$(sed -n 's/^ckpt-0*\([0-9][0-9]*\)\.bin$/\1/p' "$SEEN" | sort -nu |
  awk 'NR > 1 && $1 - prev > gap { gap = $1 - prev } { prev = $1 } END { print gap + 0 }')
[ "$LEARNERS_MAX" -le 1 ] || fail "$LEARNERS_MAX learners ran at once"
[ "$RESUMED_VALID" = "$K_LEARNER" ] || fail "$RESUMED_VALID of $K_LEARNER learner kills resumed from the newest checkpoint"
[ "$ACTOR_RESTARTS" = "$K_ACTOR" ] || fail "$ACTOR_RESTARTS of $K_ACTOR killed actors restarted"

# A torn row: a field count unlike the header's, a field that is not a number, or a
# last line without its newline.
torn_rows() {
  local f=$1 n
  [ -f "$f" ] || { echo 0; return; }
  n=$(awk -F, 'NR == 1 { h = NF; next }
               { bad = NF != h; for (i = 1; i <= NF && !bad; i++) if ($i !~ /^-?([0-9]+\.?[0-9]*|inf|NaN)([eE][-+]?[0-9]+)?$/) bad = 1
                 n += bad }
               END { print n + 0 }' "$f")
  [ -s "$f" ] && [ "$(tail -c 1 "$f" | od -An -c | tr -d ' ')" != '\n' ] && n=$((n + 1))
  echo "$n"
}
TORN=$(( $(torn_rows "$DIR/metrics.csv") + $(torn_rows "$DIR/learner.csv") ))
[ "$TORN" = 0 ] || fail "$TORN torn CSV rows in metrics.csv/learner.csv"
ROWS=$(( $(wc -l <"$DIR/metrics.csv" 2>/dev/null || echo 1) - 1 ))
TMP_LEFT=0
for f in "$CKPTS"/*; do
  [ -e "$f" ] || continue
  [[ "${f##*/}" =~ ^ckpt-[0-9]+\.bin$ ]] || TMP_LEFT=$((TMP_LEFT + 1))
done
[ "$TMP_LEFT" = 0 ] || fail "$TMP_LEFT checkpoint temporary files left: $(ls "$CKPTS" | grep -v '^ckpt-[0-9]*\.bin$' | head -3 | paste -sd' ')"
SHM_LEFT=$(iceoryx_left)
[ "$SHM_LEFT" = 0 ] || fail "$SHM_LEFT iceoryx2 files of the run left in /dev/shm or $IOX_ROOT"
FINAL_VALID=0
NEWEST=$(newest_ckpt_steps)
if [ "$NEWEST" -ge 0 ]; then
  F=$(printf '%s/ckpt-%012d.bin' "$CKPTS" "$NEWEST")
  "$BIN/airsep-learner" export --checkpoint "$F" --out "$RUNS_DIR/$RUN-final.bin" >/dev/null 2>&1 && FINAL_VALID=1
fi
[ "$FINAL_VALID" = 1 ] || fail "the newest checkpoint does not verify"
# Counted env steps: no more than the finished episodes and the ones in flight when a
# process was killed could have flown.
STOPPED=$(grep '^stopped:' "$DIR/learner.log" | tail -n 1)
COUNTED=0 EPISODES=0
[[ "$STOPPED" =~ ^stopped:\ ([0-9]+)\ env\ steps ]] && COUNTED=${BASH_REMATCH[1]}
[[ "$STOPPED" =~ ,\ ([0-9]+)\ episodes ]] && EPISODES=${BASH_REMATCH[1]}
MAX_STEPS=$(sed -n 's/^max_steps = \([0-9]*\)$/\1/p' "$DIR/config.toml" | head -n 1)
ENVS=$(sed -n 's/^envs_per_actor = \([0-9]*\)$/\1/p' "$DIR/config.toml" | head -n 1)
BOUND=$(( (EPISODES + (ACTORS * (1 + K_LEARNER) + K_ACTOR) * ${ENVS:-1}) * ${MAX_STEPS:-350} ))
[ "$COUNTED" -le "$BOUND" ] || fail "the learner counted $COUNTED env steps, more than the $BOUND its $EPISODES episodes could have flown"

cat <<EOF
kills_learner: $K_LEARNER
kills_learner_after_checkpoint: $K_AFTER_CKPT
kills_learner_mid_write: $K_MID_WRITE
kills_learner_random: $K_RANDOM
kills_actor: $K_ACTOR
resumed_valid: $RESUMED_VALID
actor_restarts: $ACTOR_RESTARTS
learners_at_once_max: $LEARNERS_MAX
steps_back_max: $STEPS_BACK_MAX
checkpoint_interval_steps_max: $GAP_MAX
env_steps_counted: $COUNTED
env_steps_flyable_max: $BOUND
metrics_rows: $ROWS
torn_rows: $TORN
ckpt_tmp_left: $TMP_LEFT
shm_left: $SHM_LEFT
iceoryx_services_watched: ${#SERVICE_HASHES[@]}
final_checkpoint_valid: $FINAL_VALID
seconds: $SECONDS
EOF
if [ ${#FAILURES[@]} = 0 ]; then
  echo "result: PASS"
  [ "$KEEP" = 0 ] && [ "$OWN_RUNS_DIR" = 1 ] && rm -rf "$RUNS_DIR"
  exit 0
fi
echo "result: FAIL (${#FAILURES[@]} checks; the run is kept in $DIR)"
exit 1
