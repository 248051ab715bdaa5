#!/usr/bin/env bash
# Serve a forward model on /forward_model/predict (model_server) until Ctrl-C or SIGTERM.
#   scripts/serve_model.sh MODEL_FILE|box2d|physics [extra ROS parameters, e.g. max_rows:=5000]
# Exits with model_server's exit code (0 after a clean shutdown).
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/restore_sigint.sh"  # SIGINT stops us, even if inherited ignored
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ $# -lt 1 ] || [ "$1" = "-h" ] || [ "$1" = "--help" ]; then
  sed -n '2,4p' "$0"; [ $# -ge 1 ] && exit 0 || exit 2
fi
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
