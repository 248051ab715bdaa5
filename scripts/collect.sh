#!/usr/bin/env bash
# Collect random pushes in simulation into rosbag2 bags (the paper's data collection).
#
# Usage: scripts/collect.sh --pushes N --out DIR [--workers K] [--seed S] [--storage mcap|sqlite3]
#            [--compression none|zstd] [--push-length M[,M2]] [--max-push-angle RAD]
#            [--reset-every R] [--cover-evenly]
#            [--avoid XMIN,XMAX,YMIN,YMAX]... [--domain D] [--timeout SECONDS]
#            [--world baxter|planar] [--protocol start_region|even|paper] [--through-centre]
#            [--collector-param NAME:=VALUE]... [--sim-param NAME:=VALUE]...
#            [--exec-param NAME:=VALUE]...
#
# Per worker k (0..K-1), in ROS_DOMAIN_ID D+k (D: --domain, default $ROS_DOMAIN_ID), each in its
# own process group: recorder_node (bag DIR/worker_k), sim_node, executor_node and collector_node
# (seed S+k, its share of the N successful pushes). When every collector has exited 0, the
# recorders are stopped with SIGINT (so the bags are closed), then the simulation nodes. DIR must
# not exist; it receives worker_0 ... worker_<K-1> and logs/. `push_dataset info DIR` (or
# push_models.dataset.read_transitions([DIR])) reads all the bags together.
#
# Defaults: --workers 1, --seed 0, --storage mcap, --compression none, --world baxter, the
#   collector's push lengths (uniform in 0.01-0.07 m; --push-length M: every push M metres,
#   M,M2: uniform in [M, M2]), angles (up to 70 deg off the face normal) and protocol
#   (push_sim/collector_node.py).
# e.g. scripts/collect.sh --pushes 200 --out data/run1 --workers 2
#
# Exit status: 0 done; 1 a process failed (the message names it and its log); 2 bad usage.
# Everything started is stopped on exit, Ctrl-C or SIGTERM.
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/restore_sigint.sh"  # SIGINT stops us, even if inherited ignored

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# usage [STATUS]: the header (to stdout for --help, to stderr for bad usage), then exit
usage() {
  local rc="${1:-2}"
  if [ "$rc" = 0 ]; then sed -n "2,26p" "$0" | sed "s/^# \{0,1\}//"
  else sed -n "2,10p" "$0" | sed "s/^# \{0,1\}//" >&2; fi
  exit "$rc"
}
die_usage() { echo "collect.sh: $*" >&2; usage; }

pushes="" out="" workers=1 seed=0 storage=mcap compression=none push_length="" reset_every="" cover=0
max_angle=""
domain="" timeout_s="" avoid=() collector_params=() sim_params=() exec_params=() world=baxter protocol="" centre=0
while [ $# -gt 0 ]; do
  case "$1" in
    --pushes) pushes="${2:-}"; shift 2 || die_usage "--pushes needs a value" ;;
    --out) out="${2:-}"; shift 2 || die_usage "--out needs a value" ;;
    --workers) workers="${2:-}"; shift 2 || die_usage "--workers needs a value" ;;
    --seed) seed="${2:-}"; shift 2 || die_usage "--seed needs a value" ;;
    --storage) storage="${2:-}"; shift 2 || die_usage "--storage needs a value" ;;
    --compression) compression="${2:-}"; shift 2 || die_usage "--compression needs a value" ;;
    --push-length) push_length="${2:-}"; shift 2 || die_usage "--push-length needs a value" ;;
    --max-push-angle) max_angle="${2:-}"; shift 2 || die_usage "--max-push-angle needs a value" ;;
    --reset-every) reset_every="${2:-}"; shift 2 || die_usage "--reset-every needs a value" ;;
    --cover-evenly) cover=1; shift ;;
    --world) world="${2:-}"; shift 2 || die_usage "--world needs a value" ;;
    --protocol) protocol="${2:-}"; shift 2 || die_usage "--protocol needs a value" ;;
    --through-centre) centre=1; shift ;;
    --avoid) avoid+=("${2:-}"); shift 2 || die_usage "--avoid needs a value" ;;
    --domain) domain="${2:-}"; shift 2 || die_usage "--domain needs a value" ;;
    --timeout) timeout_s="${2:-}"; shift 2 || die_usage "--timeout needs a value" ;;
    --collector-param) collector_params+=("${2:-}"); shift 2 || die_usage "--collector-param needs a value" ;;
    --sim-param) sim_params+=("${2:-}"); shift 2 || die_usage "--sim-param needs a value" ;;
    --exec-param) exec_params+=("${2:-}"); shift 2 || die_usage "--exec-param needs a value" ;;
    -h|--help) usage 0 ;;
    *) die_usage "unknown option '$1'" ;;
  esac
done
is_int() { [[ "$1" =~ ^[0-9]+$ ]]; }
[ -n "$pushes" ] || die_usage "--pushes N is required"
[ -n "$out" ] || die_usage "--out DIR is required"
is_int "$pushes" && [ "$pushes" -ge 1 ] || die_usage "--pushes must be an integer >= 1, got '$pushes'"
is_int "$workers" && [ "$workers" -ge 1 ] && [ "$workers" -le 16 ] \
  || die_usage "--workers must be an integer in 1..16, got '$workers'"
is_int "$seed" || die_usage "--seed must be a non-negative integer, got '$seed'"
case "$storage" in mcap|sqlite3) ;; *) die_usage "--storage must be mcap or sqlite3, got '$storage'" ;; esac
case "$compression" in none) ;; zstd) [ "$storage" = mcap ] || die_usage "--compression zstd needs --storage mcap" ;;
  *) die_usage "--compression must be none or zstd, got '$compression'" ;; esac
[ -z "$reset_every" ] || is_int "$reset_every" || die_usage "--reset-every must be an integer, got '$reset_every'"
[ -z "$timeout_s" ] || is_int "$timeout_s" || die_usage "--timeout must be whole seconds, got '$timeout_s'"
for a in "${avoid[@]}"; do
  [[ "$a" =~ ^[-+0-9.eE]+,[-+0-9.eE]+,[-+0-9.eE]+,[-+0-9.eE]+$ ]] \
    || die_usage "--avoid takes XMIN,XMAX,YMIN,YMAX, got '$a'"
done
case "$world" in baxter|planar) ;; *) die_usage "--world must be baxter or planar, got '$world'" ;; esac
case "$protocol" in ""|start_region|even|paper) ;; *)
  die_usage "--protocol must be start_region, even or paper, got '$protocol'" ;; esac
[ ! -e "$out" ] || { echo "collect.sh: $out exists already; choose a new --out" >&2; exit 2; }

# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
LIB="$ROOT/install/push_planner/lib/push_planner"
for exe in sim_node executor_node collector_node recorder_node push_dataset; do
  [ -x "$LIB/$exe" ] || { echo "collect.sh: $LIB/$exe is not installed: run scripts/setup.sh" >&2; exit 1; }
done
domain="${domain:-$ROS_DOMAIN_ID}"
is_int "$domain" || die_usage "--domain must be an integer, got '$domain'"
[ $((domain + workers - 1)) -le 101 ] \
  || die_usage "domains $domain..$((domain + workers - 1)) exceed 101 (the largest safe ROS_DOMAIN_ID)"

mkdir -p "$out/logs"
out="$(cd "$out" && pwd)"
logs="$out/logs"

# --- processes: pid, name and log of everything started, stopped by process group ----------
pids=() names=() logfiles=()
start() {  # start NAME DOMAIN LOG CMD...: its own session and process group (pgid = pid)
  local name="$1" dom="$2" log="$3"; shift 3
  ROS_DOMAIN_ID="$dom" setsid "$@" >"$log" 2>&1 < /dev/null &
  pids+=("$!"); names+=("$name"); logfiles+=("$log")
}
alive() { kill -0 "$1" 2>/dev/null; }
stop_group() {  # stop_group PID GRACE_S: SIGINT the group, SIGKILL after GRACE_S; returns rc
  local pid="$1" grace="$2" i
  if alive "$pid"; then
    kill -INT -- "-$pid" 2>/dev/null || true
    for ((i = 0; i < grace * 10; i++)); do alive "$pid" || break; sleep 0.1; done
    if alive "$pid"; then
      kill -KILL -- "-$pid" 2>/dev/null || true
    fi
  fi
  local rc=0
  wait "$pid" 2>/dev/null || rc=$?
  kill -KILL -- "-$pid" 2>/dev/null || true   # anything the node left in its group
  return "$rc"
}
cleaning=0
progress_pid=""
cleanup() {
  [ "$cleaning" = 1 ] && return
  cleaning=1
  local i
  [ -z "$progress_pid" ] || kill "$progress_pid" 2>/dev/null || true
  for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
    if alive "${pids[$i]}"; then stop_group "${pids[$i]}" 5 || true; fi
  done
}
trap cleanup EXIT
trap 'echo "collect.sh: interrupted; stopping everything" >&2; exit 130' INT
trap 'echo "collect.sh: terminated; stopping everything" >&2; exit 143' TERM

fail() {  # fail INDEX TEXT
  echo "collect.sh: ${names[$1]} $2 (log: ${logfiles[$1]})" >&2
  tail -n 15 "${logfiles[$1]}" 2>/dev/null | sed 's/^/    /' >&2 || true
  exit 1
}

# --- start the workers -------------------------------------------------------------------
per=$((pushes / workers)) extra=$((pushes % workers))
collectors=() recorders=() sims=()
for ((k = 0; k < workers; k++)); do
  dom=$((domain + k)) n=$((per + (k < extra ? 1 : 0)))
  [ "$n" -ge 1 ] || continue
  cparams=(-p "pushes:=$n" -p "seed:=$((seed + k))" -p "wait_for_recorder:=recorder"
           -p "world:=$world")
  [ -z "$protocol" ] || cparams+=(-p "protocol:=$protocol")
  [ "$centre" = 0 ] || cparams+=(-p "through_centre:=true")
  if [ -n "$push_length" ]; then
    lo="${push_length%%,*}" hi="${push_length#*,}"
    cparams+=(-p "push_length_range:=[$(printf '%.6f' "$lo"),$(printf '%.6f' "$hi")]")
  fi
  [ -z "$max_angle" ] || cparams+=(-p "max_push_angle:=$(printf '%.6f' "$max_angle")")
  [ -z "$reset_every" ] || cparams+=(-p "reset_every:=$reset_every")
  [ "$cover" = 0 ] || cparams+=(-p "cover_evenly:=true")
  if [ ${#avoid[@]} -gt 0 ]; then
    # A ROS double array: every number written with a decimal point (YAML reads 0 as an int).
    regions=$(IFS=,; echo "${avoid[*]}" | awk -F, '{for (i = 1; i <= NF; i++)
      printf "%s%.9f", (i > 1 ? "," : ""), $i + 0}')
    cparams+=(-p "avoid_regions:=[$regions]")
  fi
  for p in "${collector_params[@]}"; do cparams+=(-p "$p"); done
  sparams=(-p "seed:=$((seed + k))" -p "world:=$world")
  for p in "${sim_params[@]}"; do sparams+=(-p "$p"); done
  eparams=(-p "world:=$world")
  for p in "${exec_params[@]}"; do eparams+=(-p "$p"); done

  start "worker $k recorder_node" "$dom" "$logs/worker_${k}_recorder.log" \
    "$LIB/recorder_node" --ros-args -r __node:=recorder -p "output:=$out/worker_$k" \
    -p "storage:=$storage" -p "compression:=$compression"
  recorders+=($((${#pids[@]} - 1)))
  start "worker $k sim_node" "$dom" "$logs/worker_${k}_sim.log" "$LIB/sim_node" --ros-args "${sparams[@]}"
  sims+=($((${#pids[@]} - 1)))
  start "worker $k executor_node" "$dom" "$logs/worker_${k}_executor.log" "$LIB/executor_node" \
    --ros-args "${eparams[@]}"
  sims+=($((${#pids[@]} - 1)))
  start "worker $k collector_node" "$dom" "$logs/worker_${k}_collector.log" \
    "$LIB/collector_node" --ros-args "${cparams[@]}"
  collectors+=($((${#pids[@]} - 1)))
  echo "collect.sh: worker $k: $n pushes in the $world world, seed $((seed + k)), ROS_DOMAIN_ID $dom, bag $out/worker_$k"
done

# --- progress on the terminal (a bar on a tty, a line every 10 s otherwise) -----------------
collector_logs=()
for i in "${collectors[@]}"; do collector_logs+=("${logfiles[$i]}"); done
python -m push_sim.progress --total "$pushes" --period 10 "${collector_logs[@]}" &
progress_pid=$!

# --- wait for the collectors; any other process ending early is a failure --------------------
limit="${timeout_s:-$((600 + 10 * (per + 1)))}"
t0=$SECONDS
declare -A finished=()
while [ "${#finished[@]}" -lt "${#collectors[@]}" ]; do
  for i in "${!pids[@]}"; do
    [ -n "${finished[$i]:-}" ] && continue
    alive "${pids[$i]}" && continue
    rc=0; wait "${pids[$i]}" 2>/dev/null || rc=$?
    if [[ " ${collectors[*]} " == *" $i "* ]]; then
      [ "$rc" = 0 ] || fail "$i" "exited with status $rc"
      finished[$i]=1
      echo "collect.sh: ${names[$i]} done ($(grep -o 'pushes [0-9]*/[0-9]* ok.*' "${logfiles[$i]}" | tail -n 1))"
    else
      fail "$i" "ended early with status $rc"
    fi
  done
  if [ $((SECONDS - t0)) -ge "$limit" ]; then
    echo "collect.sh: not done after $limit s (see $logs; raise --timeout)" >&2
    exit 1
  fi
  sleep 0.5
done
wall=$((SECONDS - t0))
kill "$progress_pid" 2>/dev/null || true
wait "$progress_pid" 2>/dev/null || true
progress_pid=""

# --- close the bags, then stop the simulation ----------------------------------------------
status=0
for i in "${recorders[@]}"; do
  rc=0; stop_group "${pids[$i]}" 20 || rc=$?
  if [ "$rc" != 0 ]; then
    echo "collect.sh: ${names[$i]} exited with status $rc while closing its bag (log: ${logfiles[$i]})" >&2
    status=1
  fi
done
for i in "${sims[@]}"; do stop_group "${pids[$i]}" 10 || true; done
[ "$status" = 0 ] || exit 1

echo "collect.sh: $pushes pushes in ${wall} s with $workers worker(s); bags:"
for ((k = 0; k < workers; k++)); do
  [ -d "$out/worker_$k" ] && echo "  $out/worker_$k ($(du -sh "$out/worker_$k" | cut -f1))"
done
"$LIB/push_dataset" info "$out"
