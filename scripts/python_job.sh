# shellcheck shell=bash
# Sourced by the launchers that run one Python job (demo.sh, experiments.sh): option checking,
# then set-up, the workspace environment, a ROS domain id of the job's own and one torch thread.

# check_options NAME "ALLOWED OPTIONS" ARG...: exit 0 after --help, 2 on an unknown option.
# --verbose is every job's: pybullet's own output reaches the terminal (PUSH_VERBOSE=1).
check_options() {
  local name="$1" allowed=" $2 --verbose " arg
  shift 2
  for arg in "$@"; do
    case "$arg" in
      -h|--help) usage; exit 0 ;;
      -*) if [[ "$allowed" != *" $arg "* ]]; then
            echo "$name: unknown option '$arg'" >&2; usage >&2; exit 2
          fi ;;
    esac
  done
}

# exec_python_job DOMAIN MODULE ARG...: set up, then exec ``python -m MODULE ARG...`` with
# ROS_DOMAIN_ID=$PUSH_DEMO_DOMAIN_ID (default DOMAIN).
exec_python_job() {
  local domain="$1" module="$2"
  shift 2
  bash "$ROOT/scripts/setup.sh"
  # shellcheck disable=SC1091
  . "$ROOT/scripts/env.sh"
  export ROS_DOMAIN_ID="${PUSH_DEMO_DOMAIN_ID:-$domain}"
  export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
  local args=() arg
  for arg in "$@"; do
    if [ "$arg" = --verbose ]; then export PUSH_VERBOSE=1; else args+=("$arg"); fi
  done
  exec python -m "$module" "${args[@]}"
}
