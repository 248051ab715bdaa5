#!/usr/bin/env bash
# Push the box to a goal with mppi_node against a running sim and model server: the goal goes
# to mppi_node's /push_box action (push_planner.runs.send_goal), which prints its feedback.
#
# Usage: scripts/plan.sh --goal X Y THETA [--optimise] [--params FILE] [--timeout S]
#                        [--param NAME:=VALUE]...   (e.g. --param device:=cuda)
#   --optimise      also run path_optimizer_node (Algorithm 2) and follow its waypoints
#   --params FILE   a parameter file for mppi_node (e.g. config/experiment3.yaml)
# Exits 0 when the goal was reached, 1 otherwise (the final status is printed), 2 on bad usage.
# Needs a running graph (scripts/launch_sim.sh and scripts/serve_model.sh in the same
# ROS_DOMAIN_ID). Everything this script starts is stopped when it ends.
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/restore_sigint.sh"  # SIGINT stops us, even if inherited ignored
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; }
goal=() optimise=0 params_file="" timeout_s=600 extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --goal) [ $# -ge 4 ] || { echo "plan.sh: --goal needs X Y THETA" >&2; usage >&2; exit 2; }
            goal=("$2" "$3" "$4"); shift 4 ;;
    --optimise) optimise=1; shift ;;
    --params) params_file="${2:-}"; shift 2 || { usage >&2; exit 2; } ;;
    --timeout) timeout_s="${2:-}"; shift 2 || { usage >&2; exit 2; } ;;
    --param) extra+=(-p "${2:-}"); shift 2 || { usage >&2; exit 2; } ;;
    -h|--help) usage; exit 0 ;;
    *) echo "plan.sh: unknown option '$1'" >&2; usage >&2; exit 2 ;;
  esac
done
[ ${#goal[@]} -eq 3 ] || { echo "plan.sh: --goal X Y THETA is required" >&2; usage >&2; exit 2; }
[ -z "$params_file" ] || [ -f "$params_file" ] || { echo "plan.sh: no file $params_file" >&2; exit 2; }
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
LIB="$ROOT/install/push_planner/lib/push_planner"
set -m   # every background job in its own process group
pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill -INT -- "-$pid" 2>/dev/null || true; done
  for pid in "${pids[@]}"; do
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL -- "-$pid" 2>/dev/null || true
  done
}
trap cleanup EXIT
trap 'exit 130' INT TERM
args=(--ros-args)
[ -z "$params_file" ] || args+=(--params-file "$params_file")
[ "$optimise" = 0 ] || args+=(-p wait_for_waypoints:=120.0)
"$LIB/mppi_node" "${args[@]}" "${extra[@]}" &
pids+=($!)
echo "plan.sh: mppi_node pid $!"
if [ "$optimise" = 1 ]; then
  oargs=(--ros-args)
  [ -z "$params_file" ] || oargs+=(--params-file "$params_file")
  "$LIB/path_optimizer_node" "${oargs[@]}" &
  pids+=($!)
  echo "plan.sh: path_optimizer_node pid $!"
fi
set +e
plan_flag=()
[ "$optimise" = 0 ] || plan_flag=(--plan-waypoints)
python -m push_planner.runs.send_goal "${goal[@]}" "${plan_flag[@]}" --timeout "$timeout_s"
rc=$?
exit "$rc"
