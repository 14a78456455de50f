# Sourced by train.sh, stop.sh and chaos.sh: which processes own a run directory.
#
# One supervisor owns runs/NAME: train.sh takes an advisory lock (flock) on
# runs/NAME/train.lock for its whole life, and the learner and actors it starts inherit
# the locked descriptor, so the run stays locked while any process of it lives, even
# after its supervisor was SIGKILLed. A learner or actor started by hand holds no
# train.lock; it is recognised by its command line (`--run NAME` and a `--runs-dir`
# that resolves to this runs directory) or by holding runs/NAME/learner.lock.

# The lock file of run directory DIR.
run_lock_file() { echo "$1/train.lock"; }

# Whether PID is a live process (not a zombie an unreaped child leaves behind).
pid_alive() {
  local stat
  [[ "$1" =~ ^[0-9]+$ ]] || return 1
  read -r stat 2>/dev/null <"/proc/$1/stat" || return 1
  stat=${stat##*) }
  [[ "${stat:0:1}" != Z ]]
}

# The command line of PID, arguments separated by spaces (empty when it is gone).
pid_cmdline() {
  local args=()
  mapfile -d '' args 2>/dev/null <"/proc/$1/cmdline" || return 0
  echo "${args[*]}"
}

# "pid P: COMMAND LINE" for messages, the command cut to 160 characters.
describe_pid() {
  local cmd
  cmd=$(pid_cmdline "$1")
  [ ${#cmd} -gt 160 ] && cmd="${cmd:0:157}..."
  echo "pid $1: ${cmd:-(gone)}"
}

# PIDs of this user's processes that hold FILE open, one a line (none when FILE does
# not exist). FILE must be an absolute path without symlinks.
pids_holding() {
  [ -e "$1" ] || return 0
  # Escape fnmatch's special characters: -lname takes a pattern.
  local pattern
  pattern=$(printf '%s' "$1" | sed 's/[][*?\\]/\\&/g')
  find /proc/[0-9]*/fd -maxdepth 1 -lname "$pattern" -printf '%h\n' 2>/dev/null |
    sed -n 's|^/proc/\([0-9]*\)/fd$|\1|p' | sort -un
}

# Whether PID holds FILE open.
pid_holds() {
  [ -e "$2" ] || return 1
  local pattern
  pattern=$(printf '%s' "$2" | sed 's/[][*?\\]/\\&/g')
  [ -n "$(find "/proc/$1/fd" -maxdepth 1 -lname "$pattern" -print -quit 2>/dev/null)" ]
}

# PIDs of airsep-learner and airsep-actor processes whose command line names run RUN
# in runs directory RUNS_DIR (absolute, without symlinks), one a line.
run_processes_by_cmdline() {
  local runs_dir=$1 run=$2 proc pid comm args i name dir cwd
  for proc in /proc/[0-9]*; do
    pid=${proc#/proc/}
    read -r comm 2>/dev/null <"$proc/comm" || continue
    [ "$comm" = airsep-learner ] || [ "$comm" = airsep-actor ] || continue
    mapfile -d '' args 2>/dev/null <"$proc/cmdline" || continue
    name="" dir="runs"
    for ((i = 1; i < ${#args[@]}; i++)); do
      case "${args[$i]}" in
        --run) name=${args[$((i + 1))]:-} ;;
        --run=*) name=${args[$i]#--run=} ;;
        --runs-dir) dir=${args[$((i + 1))]:-} ;;
        --runs-dir=*) dir=${args[$i]#--runs-dir=} ;;
      esac
    done
    [ "$name" = "$run" ] || continue
    if [[ "$dir" != /* ]]; then
      cwd=$(readlink "$proc/cwd" 2>/dev/null) || continue
      dir="$cwd/$dir"
    fi
    [ "$(realpath -m "$dir" 2>/dev/null)" = "$runs_dir" ] && echo "$pid"
  done
}

# Every live process of run directory DIR (runs dir + name), one a line: holders of its
# train.lock and learner.lock and the learners and actors naming it. EXCLUDE (optional)
# is a PID left out (the caller itself).
run_pids() {
  local dir=$1 exclude=${2:-}
  {
    pids_holding "$(run_lock_file "$dir")"
    pids_holding "$dir/learner.lock"
    run_processes_by_cmdline "$(dirname "$dir")" "$(basename "$dir")"
  } | sort -un | while read -r pid; do
    [ "$pid" = "$exclude" ] && continue
    pid_alive "$pid" && echo "$pid"
  done
}

# Whether PID is one of run directory DIR's processes (see run_pids).
pid_of_run() {
  local dir=$1 pid=$2
  pid_alive "$pid" || return 1
  pid_holds "$pid" "$(run_lock_file "$dir")" && return 0
  pid_holds "$pid" "$dir/learner.lock" && return 0
  run_processes_by_cmdline "$(dirname "$dir")" "$(basename "$dir")" | grep -qx "$pid"
}

# The role of a process of a run: supervisor, learner or actor.
pid_role() {
  local comm=""
  read -r comm 2>/dev/null <"/proc/$1/comm"
  case "$comm" in
    airsep-learner) echo learner ;;
    airsep-actor) echo actor ;;
    *) if [[ "$(pid_cmdline "$1")" == *train.sh* ]]; then echo supervisor; else echo other; fi ;;
  esac
}
