#!/usr/bin/env bash
# The paper's four experiments in simulation, one command each.
#
# Usage: scripts/experiments.sh exp1|exp2|exp3|exp4|all [--out DIR] [--data DIR] [--pushes N]
#            [--workers K] [--epochs E] [--budget B] [--seed S] [--seeds S...] [--resolution R]
#            [--actions A] [--smoothness W] [--gamma-sim G] [--h-sim H]
# Results (JSON, Markdown, PNG) go to results/experiments/<exp>/ unless --out says otherwise.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,7p' "$0" | sed 's/^# \{0,1\}//'; }
[ $# -ge 1 ] || { usage >&2; exit 2; }
case "$1" in
  exp1|exp2|exp3|exp4|all) ;;
  -h|--help) usage; exit 0 ;;
  *) echo "experiments.sh: unknown experiment '$1'" >&2; usage >&2; exit 2 ;;
esac
for arg in "${@:2}"; do
  case "$arg" in
    --out|--data|--pushes|--workers|--epochs|--budget|--seed|--seeds|--resolution|--actions|--smoothness|--gamma-sim|--h-sim) ;;
    -h|--help) usage; exit 0 ;;
    -*) echo "experiments.sh: unknown option '$arg'" >&2; usage >&2; exit 2 ;;
  esac
done
bash "$ROOT/scripts/setup.sh"
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
export ROS_DOMAIN_ID="${PUSH_DEMO_DOMAIN_ID:-78}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
exec python -m push_planner.experiments "$@"
