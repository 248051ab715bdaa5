#!/usr/bin/env bash
# The test command: sets up the workspace if needed (scripts/setup.sh is quick when nothing
# changed), runs ruff and the import-layer contract, then the whole pytest suite with DDS on
# loopback and a domain id of its own. The long load runs are marked slow: --slow adds them.
# Extra arguments go to pytest, e.g. scripts/test.sh -k mppi -x
# Without arguments (or with --slow alone) the suite runs as two pytest sessions at once, each in
# its own ROS domain: test/graph (real executables over DDS; it mostly waits on them and keeps
# about one core busy) and test/unit (in-process, one torch thread) beside it. The graph
# session's report follows the unit session's; the exit status is the worse of the two.
# PUSH_TEST_SERIAL=1 runs one session instead.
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
split=0
if [ "${PUSH_TEST_SERIAL:-0}" != 1 ] && { [ $# -eq 0 ] || [ "$*" = "--slow" ]; }; then
  split=1
fi
set +e
if [ "$split" = 0 ]; then
  python -m pytest "$@"
  rc=$?
else
  # Two domains of the range conftest.py uses (1..101 but 42), one per session.
  domain=$(( 1 + $$ % 50 ))
  [ "$domain" != 42 ] || domain=41
  # Each session its own pytest base folder (tmp_path), the graph session's report beside them.
  tmp="$(mktemp -d /tmp/push_test.XXXXXX)"
  PUSH_TEST_DOMAIN_ID="$domain" python -m pytest test/graph --basetemp "$tmp/graph" "$@" \
    > "$tmp/graph.log" 2>&1 &
  graph_pid=$!
  # Interrupted or failed: the graph session ends too (its fixtures stop what it started).
  stop_graph() { kill -INT "$graph_pid" 2>/dev/null; wait "$graph_pid" 2>/dev/null; }
  trap stop_graph EXIT
  trap 'stop_graph; exit 130' INT TERM
  echo "test.sh: test/graph runs beside test/unit (domain $domain; its report follows)"
  PUSH_TEST_DOMAIN_ID="$(( domain + 50 ))" python -m pytest test/unit --basetemp "$tmp/unit" "$@"
  unit_rc=$?
  wait "$graph_pid"
  graph_rc=$?
  trap - EXIT INT TERM
  echo; echo "test.sh: the test/graph session:"
  cat "$tmp/graph.log"
  echo "test.sh: test/unit exit status $unit_rc, test/graph exit status $graph_rc"
  rc=$(( unit_rc > graph_rc ? unit_rc : graph_rc ))
  if [ "$rc" = 0 ]; then rm -rf "$tmp"; else echo "test.sh: the sessions' files are in $tmp"; fi
  if [ "$unit_rc" = 5 ] || [ "$graph_rc" = 5 ]; then rc=5; fi
fi
set -e
if [ "$rc" = 5 ]; then
  echo "test.sh: pytest collected no tests" >&2
  exit 1
fi
exit "$rc"
