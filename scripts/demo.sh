#!/usr/bin/env bash
# The main job: set up (first time: a few minutes), then in simulation collect pushes, train the
# E-MDN and the GP, and push the box with MPPI from two start poses with each forward model;
# then, in the planar world, push across its unpredictable zone with and without uncertainty
# aversion.
# Writes Table I, figures and logs under results/demo/ (see --help for the options).
#
# Usage: scripts/demo.sh [--out DIR] [--data DIR] [--pushes N] [--workers K] [--epochs E]
#                        [--budget B] [--seed S] [--treatments box2d emdn gp physics]
#                        [--world baxter|planar] [--aversion-pushes N] [--aversion-budget B]
#                        [--aversion-epochs E] [--aversion-only] (step 5 alone, about 2 minutes)
#                        [--verbose]  (pybullet's own output on the terminal too)
# Defaults: --out results/demo, --data data/demo (bags there are reused), --pushes 160,
#   --workers 2, --epochs 3000 (the paper's), --budget 30, --seed 0, --world baxter,
#   --treatments box2d emdn gp, --aversion-pushes 300 (0: no step 5), --aversion-budget 60,
#   --aversion-epochs 300 (the hybrid's E-MDN, as the study's; it has a place field).
# e.g. scripts/demo.sh                      (the whole main job, about 30 minutes)
#      scripts/demo.sh --pushes 40 --epochs 300 --treatments emdn --aversion-pushes 0
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'; }
# shellcheck source=scripts/python_job.sh
. "$ROOT/scripts/python_job.sh"
check_options demo.sh "--out --data --pushes --workers --epochs --budget --seed --treatments \
  --world --aversion-pushes --aversion-budget --aversion-epochs --aversion-only" "$@"
# The demo's graph gets a domain id of its own unless the caller chose one.
exec_python_job 77 push_planner.runs.demo "$@"
