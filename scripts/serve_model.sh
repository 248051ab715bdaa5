#!/usr/bin/env bash
# Serve a forward model on /forward_model/predict (model_server) until Ctrl-C or SIGTERM.
#
# Usage: scripts/serve_model.sh MODEL [NAME:=VALUE]...
#   MODEL         a model file written by push_train, or box2d / physics (built-in baselines)
#   NAME:=VALUE   more model_server parameters (max_rows, stats_period, device:=cuda; graph.md)
#   -h, --help    this text
#   e.g. scripts/serve_model.sh results/models/emdn.pt max_rows:=5000
# Exits with model_server's exit code (0 after a clean shutdown); 2 for bad usage.
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/restore_sigint.sh"  # SIGINT stops us, even if inherited ignored
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'; }
case "${1:-}" in
  -h|--help) usage; exit 0 ;;
  "") echo "serve_model.sh: MODEL is missing" >&2; usage >&2; exit 2 ;;
  -*) echo "serve_model.sh: unknown option '$1'" >&2; usage >&2; exit 2 ;;
esac
for p in "${@:2}"; do
  case "$p" in
    *:=*) ;;
    *) echo "serve_model.sh: '$p' is not NAME:=VALUE" >&2; usage >&2; exit 2 ;;
  esac
done
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
model="$1"; shift
params=(-p "model_path:=$model")
for p in "$@"; do params+=(-p "$p"); done
"$ROOT/install/push_planner/lib/push_planner/model_server" --ros-args "${params[@]}" &
pid=$!
stop() { kill -INT "$pid" 2>/dev/null || true; }
trap stop INT TERM
echo "serve_model.sh: model_server pid $pid serving $model"
set +e
wait "$pid"; rc=$?
# wait returns early when a trapped signal arrives: wait again for the node to finish.
while kill -0 "$pid" 2>/dev/null; do wait "$pid"; rc=$?; done
exit "$rc"
