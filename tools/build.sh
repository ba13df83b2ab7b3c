#!/usr/bin/env bash
# Builds hdif in a catkin workspace outside the source tree ($WS, git-ignored), Release, with the
# venv's interpreter so generated scripts and rostest nodes run in it.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck disable=SC1091
source "$root/tools/paths.sh"
JOBS="${JOBS:-2}"
mkdir -p "$WS/src"
if [ "$(readlink "$WS/src/hdif" 2>/dev/null)" != "$root" ]; then
  ln -sfn "$root" "$WS/src/hdif"
fi
cd "$WS"
# pluginlib (via ament) runs FindPython3: point it at the same interpreter, not the pyenv one.
export PATH="$VENV/bin:$PATH"
args=(-DCMAKE_BUILD_TYPE=Release -DPYTHON_EXECUTABLE="$VENV/bin/python3" -DPython3_EXECUTABLE="$VENV/bin/python3" -DCATKIN_ENABLE_TESTING=ON)
echo "[hdif] building in $WS"
if ! catkin_make "${args[@]}" -j"$JOBS" > "$WS/build.log" 2>&1; then
  tail -n 60 "$WS/build.log"
  echo "[hdif] build FAILED (full log: $WS/build.log)"
  exit 1
fi
echo "[hdif] build ok"
