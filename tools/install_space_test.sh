#!/usr/bin/env bash
# hdif from a catkin install space, with the source tree and the devel space off every path:
# `catkin_make install` into $WS/install, then in a clean environment that sources only the install
# space: the CLI (help, a course listing and a short drive that loads a course and a robot profile
# through hdif.config), sim_node (course + robot from the installed share; its latched route must
# arrive) and hdif.launch without costmap_node (the nodelet plugin, hdif.yaml and the robot profile from the share;
# the controller must report the installed profile's wheelbase). Exits non-zero on the first failure.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck disable=SC1091
source "$root/tools/paths.sh"
if ! (cd "$WS" && catkin_make install -j"${JOBS:-1}" > "$WS/install.log" 2>&1); then
  tail -n 30 "$WS/install.log"
  echo "[hdif] install-space test: catkin_make install FAILED (full log: $WS/install.log)"
  exit 1
fi
tmp="$(mktemp -d)"
pids=()
cleanup() {
  # Each background process leads its own process group (bg): end each group, children too, and
  # never wait unbounded for one that ignores SIGINT.
  local p i
  for p in "${pids[@]}"; do kill -INT -- "-$p" 2>/dev/null || true; done
  for i in $(seq 1 20); do
    alive=0
    for p in "${pids[@]}"; do kill -0 -- "-$p" 2>/dev/null && alive=1; done
    [ $alive = 0 ] && break
    sleep 0.5
  done
  for p in "${pids[@]}"; do kill -KILL -- "-$p" 2>/dev/null || true; done
  rm -rf "$tmp"
}
trap cleanup EXIT
# A master of our own on a free port: other workspaces on this machine may run theirs.
port="$("$VENV/bin/python3" -c 'import socket; s = socket.socket(); s.bind(("", 0)); print(s.getsockname()[1])')"

# local_setup.bash, not setup.bash: the latter chains the workspaces this one was configured over,
# the devel space among them. ROS itself (Debian packages) lives in /usr and needs no setup.
clean_env=(env -i HOME="$tmp" PATH="$VENV/bin:/usr/local/bin:/usr/bin:/bin" ROS_HOME="$tmp/ros"
  ROS_MASTER_URI="http://localhost:$port" ROS_PYTHON_VERSION=3 MPLBACKEND=Agg OPENBLAS_NUM_THREADS=1
  bash -c 'set +u; source "$0/local_setup.bash"; set -u; cd "$1"; shift; exec "$@"' "$WS/install" "$tmp")
run() { "${clean_env[@]}" "$@"; }  # a command in the clean install-space environment, from an empty folder
bg() {  # the same in the background, as the leader of a new process group (its pid is the group's)
  local log="$1"
  shift
  (exec setsid "${clean_env[@]}" "$@" > "$log" 2>&1) &
  pids+=($!)
}
fail() {
  echo "[hdif] install-space test FAILED: $*"
  exit 1
}

share="$WS/install/share/hdif"
paths="$(run bash -c 'echo "$PYTHONPATH:$ROS_PACKAGE_PATH:$CMAKE_PREFIX_PATH"')"
case "$paths" in *"$root"* | *"$WS/devel"* | *"$WS/src"*) fail "the source tree or devel space is on a path: $paths" ;; esac
found="$(run python3 -c 'import hdif.config as c; print(c.__file__); print(c.share_dir())')"
[ "$(echo "$found" | sed -n 2p)" = "$share" ] || fail "hdif.config resolved $found, expected $share"
case "$(echo "$found" | sed -n 1p)" in "$WS/install/"*) ;; *) fail "hdif imported from $(echo "$found" | sed -n 1p)" ;; esac
echo "[hdif] install space: hdif.config finds $share"

run rosrun hdif hdif --help | grep -q "^  sim " || fail "hdif --help"
run rosrun hdif hdif sim --help | grep -q "grass_patch" || fail "hdif sim --help lists no installed course"
run rosrun hdif hdif sim --course grass_patch --robot warthog --no-lidar --max-time 1 > "$tmp/sim.log" 2>&1 ||
  { cat "$tmp/sim.log"; fail "hdif sim from the install space"; }
echo "[hdif] install space: hdif --help, hdif sim --help and a 1 s drive ok"

bg "$tmp/roscore.log" roscore -p "$port"
for _ in $(seq 1 60); do run rosnode list > /dev/null 2>&1 && break; sleep 0.5; done
run rosnode list > /dev/null 2>&1 || { cat "$tmp/roscore.log"; fail "roscore did not start"; }
bg "$tmp/sim_node.log" rosrun hdif sim_node _course:=grass_patch _robot:=atv _lidar:=false
run timeout 60 rostopic echo -n 1 /waypoints > /dev/null 2>&1 || { cat "$tmp/sim_node.log"; fail "sim_node published no route"; }
echo "[hdif] install space: sim_node loaded the installed course and robot and published its route"

# The nodelet's stdout is block-buffered into a file and flushed when roslaunch stops it, so run
# the launch for a fixed time and read its output afterwards.
run timeout 20 roslaunch --wait hdif hdif.launch with_costmap:=false robot:=warthog > "$tmp/controller.log" 2>&1 || true
expected="$(awk '/wheelbase_m:/ {print $2; exit}' "$share/config/robots/warthog.yaml")"
line="$(grep -o "MppiController: [^,]* Hz, wheelbase [^ ]* m" "$tmp/controller.log" || true)"
[ -n "$line" ] || { cat "$tmp/controller.log"; fail "the controller nodelet did not start"; }
# ostream prints 1.33 as 1.33 and 2.0 as 2: compare as numbers.
awk -v a="$(echo "$line" | awk '{print $5}')" -v b="$expected" 'BEGIN { exit !(a + 0 == b + 0) }' ||
  fail "controller drove wheelbase ${line##*wheelbase }, the installed warthog profile says $expected"
echo "[hdif] install space: hdif.launch started the nodelet with the installed warthog profile ($line)"
echo "[hdif] install-space test ok"
