"""The ROS-free core really is ROS-free: every module outside hdif.ros imports with ROS blocked.

A subprocess installs an import hook that refuses rospy, rosbag and the other ROS 1 Python
packages, then imports every module of the core, the learning pipeline, the experiment harness
and the simulator. A module that pulls ROS in at import time fails here with the chain that did it.
"""

from __future__ import annotations

import pkgutil
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src"
BLOCKED = ("rospy", "rosbag", "roslib", "roslaunch", "rosgraph", "tf2_ros", "genpy")


def core_modules() -> list[str]:
    """Every hdif module except the ROS glue in hdif.ros (and the scripts that start nodes)."""
    names = []
    for info in pkgutil.walk_packages([str(SRC / "hdif")], prefix="hdif."):
        if info.name == "hdif.ros" or info.name.startswith("hdif.ros."):
            continue
        names.append(info.name)
    return sorted(names)


def test_core_module_list_covers_the_packages():
    names = core_modules()
    for expected in (
        "hdif.cost",
        "hdif.learning.dataset",
        "hdif.learning.train",
        "hdif.experiments.trials",
        "hdif.sim.simulator",
        "hdif.cli",
    ):
        assert expected in names
    assert not [n for n in names if n.startswith("hdif.ros")]


def test_core_imports_with_ros_blocked():
    script = f"""
import importlib, importlib.abc, sys
BLOCKED = {BLOCKED!r}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED:
            raise ImportError('blocked ROS module ' + name)
        return None
for m in list(sys.modules):
    if m.split('.')[0] in BLOCKED:
        del sys.modules[m]
sys.meta_path.insert(0, Block())
sys.path.insert(0, {str(SRC)!r})
failed = []
for name in {core_modules()!r}:
    try:
        importlib.import_module(name)
    except ImportError as err:
        failed.append(name + ': ' + str(err))
print('\\n'.join(failed))
sys.exit(1 if failed else 0)
"""
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, f"core modules that import ROS:\n{run.stdout}{run.stderr}"
