#!/usr/bin/env bash
# The test command: sets up the workspace if needed (scripts/setup.sh is quick when nothing
# changed), runs ruff and the import-layer contract, then the whole pytest suite with DDS on
# loopback and a domain id of its own. The long load runs are marked slow: --slow adds them.
# Extra arguments go to pytest, e.g. scripts/test.sh -k mppi -x
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh
# shellcheck disable=SC1091
. scripts/env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# Its own domain id per test session (conftest.py picks one from the pid unless this is set).
unset PUSH_TEST_DOMAIN_ID
# Two cores: keep torch from oversubscribing them while nodes run beside the tests.
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
# Lint and the one-way layers (pyproject.toml) first: a back-up import fails the run here.
ruff check --quiet push_common push_models push_sim push_planner test bench scripts
lint-imports --no-cache --no-logo
set +e
python -m pytest "$@"
rc=$?
set -e
if [ "$rc" = 5 ]; then
  echo "test.sh: pytest collected no tests" >&2
  exit 1
fi
exit "$rc"
