"""A lock-step trial through the real ROS stack repeats exactly, also under extra CPU load.

Drives one short HDIF trial (grass_patch, seed 1, 8 simulated seconds, the shipped model) twice
with `roslaunch hdif demo.launch`, the second time beside a busy-loop process, and compares the
trajectories and scores bit for bit. Needs the built catkin workspace (`source tools/env.sh`);
skipped without roslaunch.
"""

import shutil
import subprocess
import sys

import numpy as np
import pytest

from hdif.experiments.navigation import planner_settings
from hdif.experiments.trials import Trial, run_trial

pytestmark = pytest.mark.skipif(
    shutil.which("roslaunch") is None or shutil.which("rospack") is None, reason="needs ROS (source tools/env.sh)"
)


def _drive(out, port):
    trial = Trial("grass_patch", "hdif", 1, max_time=8.0, mppi=planner_settings("hdif"))
    return run_trial(trial, out, port, force=True, quiet=True, attempts=1)


def test_same_trial_same_trajectory_under_load(tmp_path):
    if subprocess.run(["rospack", "find", "hdif"], capture_output=True, check=False).returncode != 0:
        pytest.skip("the hdif package is not on ROS_PACKAGE_PATH (source tools/env.sh)")
    quiet = _drive(tmp_path / "quiet", 11631)
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        loaded = _drive(tmp_path / "loaded", 11632)
    finally:
        busy.kill()
        busy.wait()
    a, b = np.asarray(quiet["trajectory"]), np.asarray(loaded["trajectory"])
    assert len(a) > 300, "the trial drove fewer than 300 steps"
    assert np.linalg.norm(a[-1] - a[0]) > 5.0, "the vehicle did not move"
    for r in (quiet, loaded):  # no wait given up: such a run is not guaranteed to repeat
        assert (r["pace_timeouts"], r["command_timeouts"], r["tick_misses"]) == (0, 0, 0)
        assert set(r["wait_give_ups"]) == {"costmap_node odometry", "costmap_node tf", "mppi odometry"}
    assert a.shape == b.shape
    give_ups = (quiet["wait_give_ups"], loaded["wait_give_ups"])
    assert np.array_equal(a, b), f"trajectories differ by up to {np.abs(a - b).max():.3g} m (give-ups {give_ups})"
    assert quiet["score"] == loaded["score"]
    assert quiet["interventions"] == loaded["interventions"]
