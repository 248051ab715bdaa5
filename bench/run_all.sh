#!/usr/bin/env bash
# Every benchmark of the project in one run, and bench/RESULTS.md from their numbers.
#
# Usage: bench/run_all.sh [--out DIR] [--quick] [--only NAME...] [--results FILE]
#   --out DIR       where the JSON files and logs go (default: a new folder under /tmp)
#   --quick         fewer pushes, epochs and rounds (a smoke run; the figures are rougher)
#   --only NAME...  these benchmarks alone (names as in RESULTS.md: data_efficiency, epistemic,
#                   ...), their sections alone in the report
#   --results FILE  the report's file (default bench/RESULTS.md)
# Runs, one after the other so that they do not share the 2 cores: sim (bench_sim), data
# collection (bench_collect, both worlds, 1 and 2 workers), the zone spread (bench_zones),
# models (bench_models: E-MDN training at the paper's setting, GP, predict latency, physics), the
# Box2D baseline (bench_box2d), the models in the world with zones (bench_world_models), the
# PredictPush service (bench_service), the control step through the graph (bench_graph_planning),
# MPPI against pytorch_mppi and on a GPU (bench_mppi; --device cuda is "not measured" without
# one), the MPPI step with the hybrid model (bench_mppi --hybrid), the models on the MIT Push
# trials (bench_real_pushes), data efficiency (bench_data_efficiency), and the calibration of
# sigma-hat and epistemic sigma-hat away from the data (bench_epistemic). A benchmark that
# fails is named with its log; the others still run, RESULTS.md says which failed, and the exit
# status is 1.
# e.g. bench/run_all.sh --quick     (a smoke run)
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//'; }
OUT="" QUICK=0 ONLY=() RESULTS=""
while [ $# -gt 0 ]; do
  case "$1" in
    --out) [ $# -ge 2 ] || { usage >&2; exit 2; }; OUT="$2"; shift 2 ;;
    --results) [ $# -ge 2 ] || { usage >&2; exit 2; }; RESULTS="$2"; shift 2 ;;
    --quick) QUICK=1; shift ;;
    --only) shift
      while [ $# -gt 0 ] && [ "${1#--}" = "$1" ]; do ONLY+=("$1"); shift; done
      [ ${#ONLY[@]} -gt 0 ] || { usage >&2; exit 2; } ;;
    -h|--help) usage; exit 0 ;;
    *) echo "run_all.sh: unknown option '$1'" >&2; usage >&2; exit 2 ;;
  esac
done
NAMES=(sim collect zones models box2d world_models service graph_planning mppi mppi_device
       mppi_hybrid real_pushes data_efficiency calibration epistemic)
for name in "${ONLY[@]}"; do
  case " ${NAMES[*]} " in
    *" $name "*) ;;
    *) echo "run_all.sh: unknown benchmark '$name' (one of: ${NAMES[*]})" >&2; exit 2 ;;
  esac
done
bash "$ROOT/scripts/setup.sh" || exit 1
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${PUSH_BENCH_DOMAIN_ID:-88}"
export PUSH_BENCH_DOMAIN_ID="$ROS_DOMAIN_ID"
OUT="${OUT:-$(mktemp -d /tmp/push_bench.XXXXXX)}"
mkdir -p "$OUT"
cd "$ROOT"
if [ "$QUICK" = 1 ]; then
  SIM=(--pushes 3) COLLECT=(--pushes 10 --workers 1 2) MODELS=(--epochs 100)
  SERVICE=(--requests 100 --steps 3) MPPI=(--rounds 3) ZONES=(--repeats 4) GRAPH=(--pushes 3)
  WORLD_MODELS=(--pushes 200 100 --epochs 100 --through-centre) REAL=(--epochs 100)
  EFFICIENCY=(--epochs 100 --sizes 25 50 100)
  CALIBRATION=(--pushes 200 --epochs 100) EPISTEMIC=(--pushes 200 --epochs 100 --seed 0)
else
  SIM=(--pushes 8) COLLECT=(--pushes 40 --workers 1 2) MODELS=()
  SERVICE=(--requests 500 --steps 10) MPPI=(--clock cpu --stat min --rounds 12) GRAPH=(--pushes 8)
  ZONES=(--repeats 20) WORLD_MODELS=(--pushes 800 800 --epochs 3000 --through-centre)
  REAL=() EFFICIENCY=()
  CALIBRATION=(--pushes 800 --epochs 3000 --variants none prior)
  EPISTEMIC=(--pushes 400 --epochs 3000 --variants none prior prior=2 relu --seed 0 1)
fi
python -c 'import json, os, sys; json.dump({"before": os.getloadavg()}, open(sys.argv[1], "w"))' \
  "$OUT/loadavg.json"
t0=$(date +%s)
failed=()
run() {  # name, command...
  local name="$1"; shift
  if [ ${#ONLY[@]} -gt 0 ] && [[ " ${ONLY[*]} " != *" $name "* ]]; then
    return 0
  fi
  echo "[run_all $(date +%H:%M:%S)] $name: $*"
  if ! "$@" > "$OUT/$name.log" 2>&1; then
    echo "[run_all] $name FAILED; log: $OUT/$name.log" >&2
    tail -5 "$OUT/$name.log" >&2
    failed+=("$name")
  fi
}
run sim python bench/bench_sim.py "${SIM[@]}" --json "$OUT/sim.json"
run collect python bench/bench_collect.py "${COLLECT[@]}" --worlds baxter planar \
  --json "$OUT/collect.json"
run zones python -m bench.bench_zones "${ZONES[@]}" --json "$OUT/zones.json"
run models python bench/bench_models.py "${MODELS[@]}" --json "$OUT/models.json"
run box2d python bench/bench_box2d.py --vs-physics --json "$OUT/box2d.json"
run world_models python -m bench.bench_world_models "${WORLD_MODELS[@]}" \
  --json "$OUT/world_models.json"
run service python bench/bench_service.py "${SERVICE[@]}" --json "$OUT/service.json"
run graph_planning python bench/bench_graph_planning.py "${GRAPH[@]}" \
  --json "$OUT/graph_planning.json"
# bench_mppi exits 1 when a target is missed: the JSON says which, so that is no failure here
run mppi bash -c 'python -m bench.bench_mppi "$@"; rc=$?; [ $rc -le 1 ]' _ "${MPPI[@]}" \
  --json "$OUT/mppi.json"
run mppi_device bash -c 'python -m bench.bench_mppi "$@"; rc=$?; [ $rc -le 1 ]' _ \
  --device cuda --json "$OUT/mppi_device.json"
run mppi_hybrid python -m bench.bench_mppi --hybrid "${MPPI[@]}" --json "$OUT/mppi_hybrid.json"
run real_pushes python bench/bench_real_pushes.py "${REAL[@]}" --json "$OUT/real_pushes.json"
run data_efficiency python bench/bench_data_efficiency.py "${EFFICIENCY[@]}" \
  --json "$OUT/data_efficiency.json"
run calibration python -m bench.bench_epistemic --part calibration --worlds planar baxter \
  "${CALIBRATION[@]}" --json "$OUT/calibration.json"
run epistemic python -m bench.bench_epistemic "${EPISTEMIC[@]}" --json "$OUT/epistemic.json"
python - "$OUT/loadavg.json" <<'PY'
import json, os, sys
d = json.load(open(sys.argv[1])); d["after"] = os.getloadavg(); json.dump(d, open(sys.argv[1], "w"))
PY
REPORT=(--seconds "$(( $(date +%s) - t0 ))")
[ -z "$RESULTS" ] || REPORT+=(--results "$RESULTS")
[ ${#ONLY[@]} -eq 0 ] || REPORT+=(--only "${ONLY[@]}")
python -m bench.report "$OUT" "${REPORT[@]}"
rc=$?
echo "[run_all] logs and JSON in $OUT"
[ ${#failed[@]} -eq 0 ] && [ $rc -eq 0 ] || exit 1
