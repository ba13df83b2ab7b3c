# Where a clone keeps its venv, catkin workspace and install stamps: outside the source tree (so
# rosrun/roslaunch never crawl a 5 GB venv or loop through a workspace that links back to the
# repository), one folder per clone path. Override with HDIF_STATE, VENV or WS.
# Sourced by the other tools; `bash tools/paths.sh NAME` prints one of STATE, VENV, WS.
_hdif_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
HDIF_STATE="${HDIF_STATE:-${XDG_CACHE_HOME:-$HOME/.cache}/hdif/$(basename "$_hdif_root")-$(printf '%s' "$_hdif_root" | md5sum | cut -c1-10)}"
VENV="${VENV:-$HDIF_STATE/venv}"
WS="${WS:-$HDIF_STATE/ws}"
export HDIF_STATE VENV WS
unset _hdif_root
if [ "${BASH_SOURCE[0]}" = "$0" ] && [ $# -gt 0 ]; then
  case "$1" in
    STATE) echo "$HDIF_STATE" ;;
    VENV) echo "$VENV" ;;
    WS) echo "$WS" ;;
    *) echo "paths.sh: unknown name $1" >&2; exit 2 ;;
  esac
fi
