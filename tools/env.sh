# Sourced by the tools: the catkin devel space plus the venv on PATH (so `python3` and rostest's
# nodes use the venv interpreter). Users can `source tools/env.sh` too.
# shellcheck disable=SC1091
source "$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)/paths.sh"
if [ -f "$WS/devel/setup.bash" ]; then
  # catkin's setup scripts read unset variables: source them with nounset off.
  case $- in *u*) _hdif_nounset=1; set +u ;; *) _hdif_nounset=0 ;; esac
  # shellcheck disable=SC1091
  source "$WS/devel/setup.bash"
  [ "$_hdif_nounset" = 1 ] && set -u
  unset _hdif_nounset
fi
export PATH="$VENV/bin:$PATH"
export ROS_PYTHON_VERSION=3
export MPLBACKEND="${MPLBACKEND:-Agg}"
export ROS_HOME="${ROS_HOME:-$WS/ros_home}"
# `hdif ...` in this shell: the offline tools (the same as `python3 -m hdif.cli` / `rosrun hdif hdif`).
hdif() { python3 -m hdif.cli "$@"; }
