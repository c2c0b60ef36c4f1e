# Source me: . scripts/env.sh  (from bash anywhere; from other shells, in the repo root)
# Activates .venv and overlays the colcon workspace in install/ (built by scripts/setup.sh).
# shellcheck shell=bash disable=SC1091
if [ -n "${BASH_SOURCE:-}" ]; then
    _ws_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
else
    _ws_root=$PWD
fi
if [ ! -f "$_ws_root/.venv/bin/activate" ] || [ ! -f "$_ws_root/install/local_setup.sh" ]; then
    echo "env.sh: no .venv or install/ under $_ws_root: run scripts/setup.sh first" >&2
    unset _ws_root
    return 1
fi

# The sourced scripts read unset variables: allow that even when the caller runs with set -u.
case $- in *u*) _ws_nounset=1; set +u ;; *) _ws_nounset= ;; esac
. "$_ws_root/.venv/bin/activate"
# The wheels' ament index is the venv prefix itself (share/ament_index); the workspace goes in front.
case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
# local_setup.sh (not setup.sh): this workspace only, no underlay chain; a plain sh script
# cannot find its own path, so tell it where the prefix is.
export COLCON_CURRENT_PREFIX="$_ws_root/install"
. "$_ws_root/install/local_setup.sh"
unset COLCON_CURRENT_PREFIX _ws_root
if [ -n "$_ws_nounset" ]; then set -u; fi
unset _ws_nounset

export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# A per-shell DDS domain (1..101) so parallel runs on one machine do not see each other.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 101 + 1 ))}"
