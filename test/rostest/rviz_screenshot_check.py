#!/usr/bin/env python3
"""rostest node for rviz_screenshot.test: rviz under Xvfb during a closed loop, then a screenshot.

The shipped config (config/rviz/hdif.rviz) looks straight down on the robot (TopDownOrtho, target
frame base_link, ``Scale`` pixels per metre, the view's centre ``X``, ``Y`` metres from the robot).
In a screenshot the test finds the 3D view by the background colour and asks:

- the costmap (Map display, ``costmap`` scheme, alpha 1): the box of the scheme's colours has the
  size of the last OccupancyGrid (width x resolution, +-5 %) and holds the robot, and >= 90 % of
  the cells the scheme draws (all but value 0) show, at their centre pixel, their value's colour;
- the planned path (Path display, its configured colour): >= 90 % of the last plan's poses,
  placed by the costmap's box (both are in the odom frame), have a pixel of the path's colour
  within 3 px; the first 2.5 m are left out (the vehicle's odometry arrows and tf axes lie above).

The loop stops at the launch's max_time (lock-step: the whole stack with it), so the screenshot,
the last costmap and the last plan are of one moment.

The run uses the shipped config with one change: the local map's RGB cloud is off, because from
above its boxes cover the very cells the costmap colours. Without an Xvfb that starts the test
is skipped with the reason; everything else missing (rviz itself) is a failure.
"""

import os
import pathlib
import select
import shutil
import subprocess
import tempfile
import threading
import time
import unittest

import numpy as np
import rospy
import rostest
import yaml
from nav_msgs.msg import OccupancyGrid, Odometry, Path

from hdif.screenshot import read_xwd, rviz_costmap_and_plan

SCREEN = (1280, 800)
COVERED_DISPLAY = "Local map (RGB)"
STILL_S = 3.0  # wall seconds without odometry: the simulator has stopped
SHOTS = 5  # screenshots of the still scene, one a second, until one passes


def start_xvfb(fbdir: str):
    """(process, display) of an Xvfb on a free display number, or (None, reason)."""
    exe = shutil.which("Xvfb")
    if exe is None:
        return None, "Xvfb is not installed (Debian package xvfb, tools/apt-packages.txt)"
    r, w = os.pipe()
    size = f"{SCREEN[0]}x{SCREEN[1]}x24"
    cmd = [exe, "-displayfd", str(w), "-screen", "0", size, "-fbdir", fbdir, "-nolisten", "tcp", "-nocursor"]
    err_log = open(os.path.join(fbdir, "xvfb.log"), "w")  # noqa: SIM115 (closed with the process)
    proc = subprocess.Popen(cmd, pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=err_log)
    os.close(w)
    # Xvfb writes the number, then a newline, when it is ready: read up to the newline (closing the
    # pipe before that would make its second write fail, a fatal error for Xvfb).
    got, end = b"", time.monotonic() + 20.0
    while not got.endswith(b"\n") and time.monotonic() < end:
        ready, _, _ = select.select([r], [], [], max(0.0, end - time.monotonic()))
        chunk = os.read(r, 64) if ready else b""
        if not chunk:
            break
        got += chunk
    os.close(r)
    number = got.decode().strip() if got.endswith(b"\n") else ""
    if not number:
        proc.kill()
        proc.wait(5)
        err = pathlib.Path(fbdir, "xvfb.log").read_text(errors="replace").strip().splitlines()
        return None, f"Xvfb did not start: {err[-1] if err else 'no display number within 20 s'}"
    return proc, f":{number}"


def shipped_config_without_cover(src: str, dst: str) -> dict:
    """The shipped config minus the display that covers the costmap from above; returns it."""
    cfg = yaml.safe_load(pathlib.Path(src).read_text())
    for d in cfg["Visualization Manager"]["Displays"]:
        if d.get("Name") == COVERED_DISPLAY:
            d["Enabled"] = False
    pathlib.Path(dst).write_text(yaml.safe_dump(cfg, sort_keys=False))
    return cfg


class Scene:
    """The newest costmap grid, plan and odometry (with the wall time it came), as rviz shows them."""

    def __init__(self):
        self.lock = threading.Lock()
        self.seen = {"grid": None, "plan": None, "odom": None}
        rospy.Subscriber("hdif/costmap_grid", OccupancyGrid, self.on_grid, queue_size=1)
        rospy.Subscriber("hdif/plan", Path, self.on_plan, queue_size=1)
        rospy.Subscriber("odom", Odometry, self.on_odom, queue_size=1)

    def on_grid(self, m):
        with self.lock:
            self.seen["grid"] = m

    def on_plan(self, m):
        with self.lock:
            if len(m.poses) > 1:
                self.seen["plan"] = np.array([(p.pose.position.x, p.pose.position.y) for p in m.poses])

    def on_odom(self, m):
        with self.lock:
            self.seen["odom"] = m.pose.pose.position
            self.seen["odom_wall"] = time.monotonic()

    def still(self):
        """(grid, plan) once both came and the odometry has stopped for STILL_S, else None."""
        with self.lock:
            grid, plans, last_odom = self.seen["grid"], self.seen["plan"], self.seen.get("odom_wall")
        if grid is None or plans is None or last_odom is None or time.monotonic() - last_odom < STILL_S:
            return None
        return grid, plans

    def robot_at(self):
        with self.lock:
            odom = self.seen["odom"]
        return None if odom is None else (round(odom.x, 1), round(odom.y, 1))


def start_rviz(tmp: str, cfg_path: str, disp: str):
    """rviz with the config on the display, its output in tmp/rviz.log."""
    env = dict(os.environ, DISPLAY=disp, LIBGL_ALWAYS_SOFTWARE="1")
    rviz_log = open(os.path.join(tmp, "rviz.log"), "w")  # noqa: SIM115 (closed with the process)
    return subprocess.Popen(
        ["rviz", "-d", cfg_path, "__name:=rviz_under_xvfb"],
        env=env,
        stdout=rviz_log,
        stderr=subprocess.STDOUT,
    )


def stop(procs):
    for p in procs:
        if p is not None and p.poll() is None:
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


def save_png(rgb, png: str):
    from PIL import Image

    pathlib.Path(png).parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(rgb).save(png, optimize=True)
    rospy.loginfo("rviz_screenshot_check: screenshot in %s", png)


class RvizScreenshot(unittest.TestCase):
    def test_costmap_and_path_render(self):
        scene = Scene()
        png = rospy.get_param("~png", "") or os.path.join(os.environ.get("ROS_HOME", "/tmp"), "rviz_screenshot.png")
        tmp = tempfile.mkdtemp(prefix="hdif_rviz_")
        xvfb, disp = start_xvfb(tmp)
        if xvfb is None:
            self.skipTest(f"no display server could be started: {disp}")
        rviz = None
        try:
            cfg_path = os.path.join(tmp, "hdif.rviz")
            cfg = shipped_config_without_cover(rospy.get_param("~config"), cfg_path)
            self.assertIsNotNone(shutil.which("rviz"), "rviz is not installed (Debian package rviz)")
            rviz = start_rviz(tmp, cfg_path, disp)
            ok, figures, shots, rgb = self._shoot_until_rendered(scene, cfg, tmp, rviz, xvfb, disp)
            figures["robot at"] = scene.robot_at()
            figures["screenshots"] = shots
            if rgb is not None:
                save_png(rgb, png)
            rospy.loginfo("rviz_screenshot_check: %s: %s", "rendered" if ok else "NOT rendered", figures)
            self.assertIsNotNone(rgb, "no costmap_grid and plan, or the loop never stopped, within the time limit")
            self.assertTrue(ok, f"the costmap and the path did not render where they should: {figures}")
        finally:
            stop((rviz, xvfb))
            shutil.rmtree(tmp, ignore_errors=True)

    def _shoot_until_rendered(self, scene, cfg, tmp, rviz, xvfb, disp):
        """Screenshots of the still scene, one a second, until one passes, SHOTS are taken or the
        timeout passes; (passed, figures, screenshots taken, the last screenshot or None)."""
        screen = os.path.join(tmp, "Xvfb_screen0")
        deadline = time.monotonic() + float(rospy.get_param("~timeout", 200.0))
        ok, figures, shots, rgb = False, {}, 0, None
        # The closed loop stops at the launch's max_time and the lock-step stack with it: the
        # scene then stands still (costmap, plan and robot of one moment) for the screenshots.
        while time.monotonic() < deadline and not rospy.is_shutdown() and shots < SHOTS:
            time.sleep(1.0)
            if rviz.poll() is not None:
                tail = pathlib.Path(tmp, "rviz.log").read_text(errors="replace").strip().splitlines()[-5:]
                xvfb_tail = pathlib.Path(tmp, "xvfb.log").read_text(errors="replace").strip().splitlines()[-3:]
                self.fail(
                    f"rviz exited with {rviz.returncode}: "
                    + " | ".join(tail)
                    + f"; Xvfb {disp} ({'running' if xvfb.poll() is None else 'exited'}): "
                    + " | ".join(xvfb_tail)
                )
            still = scene.still()
            if still is None:
                continue
            grid, plans = still
            rgb = read_xwd(pathlib.Path(screen).read_bytes())
            shots += 1
            ok, figures = rviz_costmap_and_plan(rgb, cfg, grid, plans)
            if ok:
                break
            rospy.loginfo("rviz_screenshot_check: screenshot %d: not yet: %s", shots, figures)
        return ok, figures, shots, rgb


if __name__ == "__main__":
    rospy.init_node("rviz_screenshot_check")
    rostest.rosrun("hdif", "rviz_screenshot_check", RvizScreenshot)
