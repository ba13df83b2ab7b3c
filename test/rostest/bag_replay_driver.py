#!/usr/bin/env python3
"""rostest helper node: records a short simulator bag and a small model at test time (nothing is
committed), starts costmap_node on them in sim time, and replays the bag in a loop with --clock.
Ends its children on shutdown. Used by costmap_bag_replay.test."""

import os
import shutil
import subprocess
import tempfile
import time

import roslib.packages
import rospy

from hdif.learning.checkpoint import save_checkpoint
from hdif.models import build_model
from hdif.ros.bag_writer import record


def main():
    rospy.init_node("bag_replay_driver")
    tmp = tempfile.mkdtemp(prefix="hdif_replay_")
    bag = os.path.join(tmp, "sim.bag")
    seconds = float(rospy.get_param("~seconds", 8.0))
    record(
        bag,
        course=rospy.get_param("~course", "grass_patch"),
        controller="pure_pursuit",
        duration_s=seconds,
        progress=False,
    )
    model = os.path.join(tmp, "dense")
    save_checkpoint(model, build_model({"type": "dense-fourier-vel"}))
    rospy.set_param(
        "/costmap_node",
        dict(
            model=model,
            rate=5.0,
            speeds=[3.0, 5.0, 7.0, 10.0],
            map=dict(resolution=0.05, length_x=8.0, length_y=8.0, lookahead=2.0),
        ),
    )
    exe = roslib.packages.find_node("hdif", "costmap_node")[0]
    children = [subprocess.Popen([exe, "__name:=costmap_node"])]
    children.append(subprocess.Popen(["rosbag", "play", "--clock", "-q", "-l", "--delay=3", bag]))
    rospy.set_param("/bag_replay_driver/ready", True)

    def stop():
        for c in children:
            c.terminate()
        for c in children:
            try:
                c.wait(5)
            except subprocess.TimeoutExpired:
                c.kill()
        shutil.rmtree(tmp, ignore_errors=True)

    rospy.on_shutdown(stop)
    while not rospy.is_shutdown():
        for c in children:
            if c.poll() is not None:
                rospy.logerr("bag_replay_driver: child %s exited with %s", c.args[:2], c.returncode)
                rospy.signal_shutdown("child exited")
        time.sleep(0.5)  # wall time: sim time does not advance until the bag plays


if __name__ == "__main__":
    main()
