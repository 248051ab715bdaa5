#!/usr/bin/env bash
# Train a forward model from bags: a thin wrapper of push_train with the workspace sourced.
#   scripts/train.sh --bags data/run1 --model emdn --out models/emdn.pt [--epochs 3000] ...
# Every option is push_train's (scripts/train.sh --help lists them).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
exec push_train "$@"
