"""demo.launch's parameters as roslaunch resolves them (`roslaunch --dump-params`, no master): the
lock-step waits, and the experiments' costmap_node overrides loaded after config/costmap.yaml."""

import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.skipif(shutil.which("roslaunch") is None, reason="needs ROS (source tools/env.sh)")


def dump(*args):
    r = subprocess.run(
        ["roslaunch", "--dump-params", "hdif", "demo.launch", *args], capture_output=True, text=True, check=False
    )
    if r.returncode != 0:
        pytest.skip(f"roslaunch cannot resolve hdif/demo.launch here: {r.stderr.strip()[:200]}")
    return yaml.safe_load(r.stdout)


def test_lockstep_sets_the_waits_and_wall_clock_keeps_the_config(tmp_path):
    root = subprocess.run(["rospack", "find", "hdif"], capture_output=True, text=True, check=True).stdout.strip()
    config = yaml.safe_load((Path(root) / "config" / "costmap.yaml").read_text())
    lock = dump()
    assert lock["/mppi_controller/lockstep_odom_wait"] == 1.0
    assert lock["/costmap_node/odom_wait"] == 2.0 and lock["/costmap_node/tf_timeout"] == 2.0
    wall = dump("lockstep:=false")
    assert wall["/mppi_controller/lockstep_odom_wait"] == 0
    assert wall["/costmap_node/odom_wait"] == config["odom_wait"]
    assert wall["/costmap_node/tf_timeout"] == config["tf_timeout"]


def test_lockstep_never_shrinks_the_samples_for_a_slow_solve():
    # The solve deadline measures wall time: under load it would shrink K and make a lock-step
    # trial's plans depend on the machine. Off in lock-step; the config's value without it.
    root = subprocess.run(["rospack", "find", "hdif"], capture_output=True, text=True, check=True).stdout.strip()
    config = yaml.safe_load((Path(root) / "config" / "hdif.yaml").read_text())["mppi_controller"]
    assert dump()["/mppi_controller/solve_deadline"] == 0
    assert dump("lockstep:=false")["/mppi_controller/solve_deadline"] == config["solve_deadline"] > 0


def test_costmap_overrides_are_loaded_last_into_costmap_node(tmp_path):
    f = tmp_path / "costmap.yaml"
    f.write_text(yaml.safe_dump({"max_points": 1234, "odom_wait": 0.5, "map": {"resolution": 0.1}}))
    p = dump(f"costmap_overrides:={f}")
    assert p["/costmap_node/max_points"] == 1234
    assert p["/costmap_node/odom_wait"] == 0.5  # over the lock-step default too
    # What costmap.launch sets with <param> wins over any rosparam file (roslaunch applies a node's
    # <param>s last): those are launch args, and `hdif experiment tune` refuses them as overrides.
    assert p["/costmap_node/map/resolution"] == 0.05
    assert "/max_points" not in p


def dump_hdif(*args):
    r = subprocess.run(
        ["roslaunch", "--dump-params", "hdif", "hdif.launch", *args], capture_output=True, text=True, check=False
    )
    if r.returncode != 0:
        pytest.skip(f"roslaunch cannot resolve hdif/hdif.launch here: {r.stderr.strip()[:200]}")
    return yaml.safe_load(r.stdout)


def test_hdif_launch_leaves_the_map_resolution_to_the_model_unless_given():
    # The launch default must not look like the user's choice: unset, costmap_node follows the checkpoint.
    assert "/costmap_node/map/resolution" not in dump_hdif()
    assert dump_hdif("resolution:=0.1")["/costmap_node/map/resolution"] == 0.1
    assert dump_hdif()["/costmap_node/model"] == ""  # the node picks the shipped model itself


def test_hdif_launch_leaves_the_inference_path_to_the_model_unless_given():
    assert "/costmap_node/method" not in dump_hdif()  # dense model: dense path, patch model: patch path
    assert dump_hdif("method:=patch")["/costmap_node/method"] == "patch"


def test_raw_sensors_colouriser_keeps_flat_footprints_unless_asked():
    assert dump("raw_sensors:=true")["/colorize/occlusion_splat"] == "flat"
    assert dump("raw_sensors:=true", "occlusion_splat:=sloped")["/colorize/occlusion_splat"] == "sloped"


def test_colouriser_motion_compensation_is_off_unless_asked():
    # The paper's instantaneous scan is the default; the option and its odometry topic come from colorize.launch.
    assert dump("raw_sensors:=true")["/colorize/motion_compensation"] is False
    r = subprocess.run(
        [
            "roslaunch",
            "--dump-params",
            "hdif",
            "colorize.launch",
            "motion_compensation:=true",
            "odom_topic:=/base/odom",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    if r.returncode != 0:
        pytest.skip(f"roslaunch cannot resolve hdif/colorize.launch here: {r.stderr.strip()[:200]}")
    p = yaml.safe_load(r.stdout)
    assert p["/colorize/motion_compensation"] is True and p["/colorize/odom_topic"] == "/base/odom"
