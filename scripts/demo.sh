#!/usr/bin/env bash
# The main job: set up (first time: a few minutes), then in simulation collect pushes, train the
# E-MDN and the GP, and push the box with MPPI from two start poses with each forward model;
# then, in the planar world, push across its unpredictable zone with and without uncertainty
# aversion.
# Writes Table I, figures and logs under results/demo/ (see --help for the options).
#
# Usage: scripts/demo.sh [--out DIR] [--data DIR] [--pushes N] [--workers K] [--epochs E]
#                        [--budget B] [--seed S] [--treatments physics emdn gp]
#                        [--world baxter|planar] [--aversion-pushes N] [--aversion-budget B]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; }
for arg in "$@"; do
  case "$arg" in
    -h|--help) usage; exit 0 ;;
    --out|--data|--pushes|--workers|--epochs|--budget|--seed|--treatments|--world|--aversion-pushes|--aversion-budget) ;;
    -*) echo "demo.sh: unknown option '$arg'" >&2; usage >&2; exit 2 ;;
  esac
done
bash "$ROOT/scripts/setup.sh"
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
# The demo's graph gets a domain id of its own unless the caller chose one.
export ROS_DOMAIN_ID="${PUSH_DEMO_DOMAIN_ID:-77}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
exec python -m push_planner.demo "$@"
