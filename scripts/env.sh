# Source this file (". scripts/env.sh"): the project's virtual environment, the colcon workspace
# and the ROS settings that keep DDS traffic on this machine. Every other script sources it.
_push_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export PUSH_PLANNER_ROOT="$_push_root"

if [ -f "$_push_root/.venv/bin/activate" ]; then
  # shellcheck disable=SC1091
  . "$_push_root/.venv/bin/activate"
fi
if [ -f "$_push_root/install/setup.bash" ]; then
  # colcon's setup scripts read unset variables; keep callers' `set -u` from tripping on them.
  _push_nounset=$(set +o | grep nounset); set +u
  # shellcheck disable=SC1091
  . "$_push_root/install/setup.bash"
  eval "$_push_nounset"; unset _push_nounset
fi
# The venv is an ament prefix too (the ROS wheels install their share/ and lib/ there), but
# install/setup.bash knows only the workspace: put the venv prefix back on AMENT_PREFIX_PATH.
if [ -n "${VIRTUAL_ENV:-}" ]; then
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV" ;;
  esac
fi
# The package's executables (nodes and CLIs such as push_train) live where `ros2 run` looks;
# put that folder on PATH too, since ros2cli is not on PyPI.
case ":$PATH:" in
  *":$_push_root/install/push_planner/lib/push_planner:"*) ;;
  *) export PATH="$_push_root/install/push_planner/lib/push_planner:$PATH" ;;
esac
# DDS discovery stays on loopback unless the caller chose otherwise (SUBNET for several machines).
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Fast DDS: a service answers a client whose response reader is still being discovered instead
# of dropping the answer after 100 ms (config/dds/fastdds_profiles.xml says why).
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_push_root/config/dds/fastdds_profiles.xml}"
export PYTHONUNBUFFERED=1
unset _push_root
