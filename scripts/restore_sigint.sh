# Sourced first by the scripts that trap SIGINT: . "$(dirname "${BASH_SOURCE[0]}")/restore_sigint.sh"
# (sourced without arguments, it sees the script's own "$@").
# Started with SIGINT ignored (in the background of a non-interactive shell, as CI runners do),
# bash could not trap it: run the script again with SIGINT at its default, so that SIGINT stops
# what it starts.
if trap -p INT | grep -q "''"; then exec env --default-signal=INT bash "$0" "$@"; fi
