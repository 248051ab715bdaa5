#!/usr/bin/env bash
# Start the simulated robot: sim_node (Baxter, table, box in pybullet) and executor_node
# (/push_command -> arm trajectory -> /push_result), each in its own process group.
#
# Usage: scripts/launch_sim.sh [--sim-param NAME:=VALUE]... [--exec-param NAME:=VALUE]...
#   e.g. scripts/launch_sim.sh --sim-param seed:=3 --sim-param noise:=false
#        scripts/launch_sim.sh --sim-param real_time_factor:=1.0 --sim-param gui:=true
#        scripts/launch_sim.sh --sim-param world:=planar --exec-param world:=planar
# Parameters: msg_docs/graph.md and the nodes' descriptors (push_sim/sim_node.py, executor_node.py).
# The executor always gets use_sim_time:=true.
# Ctrl-C or SIGTERM stops both (SIGINT to each process group, then SIGKILL after 10 s).
# Exit status: 0 after a clean stop; 1 if a node died or did not stop cleanly; 2 for bad usage.
set -uo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/restore_sigint.sh"  # SIGINT stops us, even if inherited ignored
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"

usage() { sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; }
sim_args=()
exec_args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --sim-param|--exec-param)
      [ $# -ge 2 ] || { echo "launch_sim.sh: $1 needs NAME:=VALUE" >&2; exit 2; }
      case "$2" in *:=*) ;; *) echo "launch_sim.sh: '$2' is not NAME:=VALUE" >&2; exit 2 ;; esac
      if [ "$1" = --sim-param ]; then sim_args+=(-p "$2"); else exec_args+=(-p "$2"); fi
      shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "launch_sim.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
  esac
done

BIN="$ROOT/install/push_planner/lib/push_planner"
for exe in sim_node executor_node; do
  [ -x "$BIN/$exe" ] || {
    echo "launch_sim.sh: $BIN/$exe missing: run scripts/setup.sh" >&2; exit 1; }
done

# Job control: every background job gets its own process group (pgid = its pid), so SIGINT can
# be sent to a node and all its children, and a terminal's Ctrl-C reaches only this script.
set -m
"$BIN/sim_node" --ros-args "${sim_args[@]}" &
SIM_PID=$!
"$BIN/executor_node" --ros-args -p use_sim_time:=true "${exec_args[@]}" &
EXEC_PID=$!
echo "launch_sim.sh: sim_node pid $SIM_PID, executor_node pid $EXEC_PID" \
  "(ROS_DOMAIN_ID=$ROS_DOMAIN_ID)"

stopping=0
status=0
stop_group() {  # SIGINT the group, wait up to 10 s, then SIGKILL; prints nothing on success
  local pid=$1 name=$2 i
  kill -INT -- "-$pid" 2>/dev/null || return 0
  for i in $(seq 100); do
    kill -0 "$pid" 2>/dev/null || return 0
    sleep 0.1
  done
  echo "launch_sim.sh: $name (pid $pid) ignored SIGINT for 10 s: SIGKILL" >&2
  kill -KILL -- "-$pid" 2>/dev/null
  status=1
}
on_signal() { stopping=1; }
trap on_signal INT TERM

while :; do
  wait -n "$SIM_PID" "$EXEC_PID"
  rc=$?
  if [ "$stopping" = 1 ]; then break; fi
  # A node ended by itself: that is a failure; stop the other one.
  for pair in "$SIM_PID:sim_node" "$EXEC_PID:executor_node"; do
    pid=${pair%%:*}
    if ! kill -0 "$pid" 2>/dev/null; then
      echo "launch_sim.sh: ${pair#*:} (pid $pid) exited (status $rc); stopping the other node" >&2
    fi
  done
  status=1
  break
done
trap - INT TERM
stop_group "$EXEC_PID" executor_node
stop_group "$SIM_PID" sim_node
for pair in "$SIM_PID:sim_node" "$EXEC_PID:executor_node"; do
  pid=${pair%%:*}
  wait "$pid"
  rc=$?
  # 130 = ended by our SIGINT before rclpy took it over (stopped while still starting up).
  if [ "$rc" != 0 ] && ! { [ "$stopping" = 1 ] && [ "$rc" = 130 ]; }; then
    echo "launch_sim.sh: ${pair#*:} exited with status $rc" >&2
    status=1
  fi
done
echo "launch_sim.sh: stopped (status $status)"
exit "$status"
