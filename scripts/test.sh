#!/usr/bin/env bash
# The test command: sets up the workspace if needed (scripts/setup.sh is quick when nothing
# changed), runs ruff and the import-layer contract, then the whole pytest suite with DDS on
# loopback and a domain id of its own, on two pytest-xdist workers. The long load runs are
# marked slow: --slow adds them.
# Extra arguments go to pytest, e.g. scripts/test.sh -k mppi -x
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh
# shellcheck disable=SC1091
. scripts/env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# Its own domain id per test session (conftest.py picks one from the pid unless this is set;
# under pytest-xdist each worker its own).
unset PUSH_TEST_DOMAIN_ID PUSH_TEST_DOMAIN_BASE
# Two cores: keep torch from oversubscribing them while nodes run beside the tests.
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
# Lint and the one-way layers (pyproject.toml) first: a back-up import fails the run here.
ruff check --quiet push_common push_models push_sim push_planner test bench scripts
lint-imports --no-cache --no-logo
set +e
# Two pytest-xdist workers: the heavy graph tests one after the other on one, the light ones
# and then the unit tests on the other (their xdist groups, test/conftest.py).
# PUSH_TEST_WORKERS=0 runs it all in one process; an -n of your own after it wins.
python -m pytest -n "${PUSH_TEST_WORKERS:-2}" --dist loadgroup "$@"
rc=$?
set -e
if [ "$rc" = 5 ]; then
  echo "test.sh: pytest collected no tests" >&2
  exit 1
fi
exit "$rc"
