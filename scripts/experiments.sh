#!/usr/bin/env bash
# The paper's four experiments in simulation, and the study of what aversion buys, one command
# each (exp1, exp3, exp4 and the study in the planar world, exp2 with the Baxter).
#
# Usage: scripts/experiments.sh exp1|exp2|exp3|exp4|study|all [--out DIR] [--data DIR]
#            [--pushes N] [--workers K] [--epochs E] [--budget B] [--study-budget B] [--pairs P]
#            [--planners gamma0 averse alg2 alg2_averse averse_h2 alg2_smooth] [--seed S]
#            [--seeds S...] [--study-world W] [--ray ADDRESS] [--exp2-pushes N]
#            [--exp2-budget B] [--resolution R] [--actions A] [--prior-scale P] [--verbose]
# Results (JSON, Markdown, PNG) go to results/experiments/<exp>/ unless --out says otherwise.
# Defaults: --data data (bags reused), --pushes 800, --workers 2 (collectors, and the study's
#   episodes at once, each graph in its own ROS domain), --epochs 3000, --budget 200,
#   --study-budget 60, --pairs 20 per seed, the study's planners gamma0 averse alg2 alg2_averse,
#   --seed 0, --seeds 0 1 2 (exp2 and the study), --study-world planar, --exp2-pushes 160,
#   --exp2-budget 30, --resolution 30, --actions 32.
# e.g. scripts/experiments.sh exp3
#      scripts/experiments.sh study --pairs 5 --planners gamma0 averse --workers 2
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,17p' "$0" | sed 's/^# \{0,1\}//'; }
[ $# -ge 1 ] || { usage >&2; exit 2; }
case "$1" in
  exp1|exp2|exp3|exp4|study|all) ;;
  -h|--help) usage; exit 0 ;;
  *) echo "experiments.sh: unknown experiment '$1'" >&2; usage >&2; exit 2 ;;
esac
# shellcheck source=scripts/python_job.sh
. "$ROOT/scripts/python_job.sh"
check_options experiments.sh "--out --data --pushes --workers --epochs --budget --study-budget \
  --pairs --planners --seed --seeds --exp2-pushes --exp2-budget --resolution --actions \
  --prior-scale --study-world --ray" "${@:2}"
exec_python_job 78 push_planner.runs.experiments "$@"
