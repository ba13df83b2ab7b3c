"""hdif record-sim: the bag's topics, types, rates, latching and ground truth (no ROS master)."""

import numpy as np
import pytest

rosbag = pytest.importorskip("rosbag")
pytest.importorskip("hdif.msg", reason="generated messages need the catkin devel space")

from hdif.ros.bag_writer import TOPICS, main, record  # noqa: E402
from hdif.ros.conversions import gridmap_to_arrays, pointcloud2_to_xyzrgb  # noqa: E402


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("bags") / "drive.bag"
    counts, sim_s, _ = record(str(out), course="grass_patch", controller="pure_pursuit", duration_s=4.0, progress=False)
    return out, counts, sim_s


def test_types_and_rates(bag):
    path, counts, sim_s = bag
    assert sim_s == pytest.approx(4.0, abs=0.05)
    assert not path.with_name(path.name + ".tmp").exists()  # written atomically
    with rosbag.Bag(str(path)) as b:
        info = b.get_type_and_topic_info()
        types = {t: v.msg_type for t, v in info.topics.items()}
        assert types[TOPICS["points"]] == "sensor_msgs/PointCloud2"
        assert types[TOPICS["imu"]] == "sensor_msgs/Imu"
        assert types[TOPICS["odom"]] == "nav_msgs/Odometry"
        assert types[TOPICS["tf"]] == "tf2_msgs/TFMessage"
        assert types[TOPICS["tf_static"]] == "tf2_msgs/TFMessage"
        assert types[TOPICS["terrain"]] == "hdif/GridMap"
        n = {t: v.message_count for t, v in info.topics.items()}
        imu_hz = n[TOPICS["imu"]] / sim_s
        assert 95 <= imu_hz <= 205
        assert n[TOPICS["odom"]] / sim_s == pytest.approx(50, rel=0.05)
        assert n[TOPICS["points"]] / sim_s == pytest.approx(10, rel=0.1)
        # tf_static is latched, as rosbag play needs to republish it latched.
        conns = [c for c in b._connections.values() if c.topic == TOPICS["tf_static"]]
        assert conns and conns[0].header.get("latching") in ("1", b"1")
        static = next(m for _, m, _ in b.read_messages([TOPICS["tf_static"]]))
        assert {t.child_frame_id for t in static.transforms} >= {"lidar", "imu_link"}
        # Stamps equal bag time and increase.
        last = -1.0
        for _, m, t in b.read_messages([TOPICS["imu"]]):
            assert m.header.stamp == t
            assert m.header.stamp.to_sec() > last
            last = m.header.stamp.to_sec()
        cloud = next(m for _, m, _ in b.read_messages([TOPICS["points"]]))
        xyz, rgb = pointcloud2_to_xyzrgb(cloud)
        assert cloud.header.frame_id == "lidar" and len(xyz) > 100 and rgb.shape == xyz.shape
        terrain = gridmap_to_arrays(next(m for _, m, _ in b.read_messages([TOPICS["terrain"]])))
        cls = terrain["class"]
        assert np.all(np.isfinite(cls)) and cls.min() >= 0


def test_cli_rejects_an_unknown_course(tmp_path, capsys):
    assert main(["--out", str(tmp_path / "x.bag"), "--course", "no_such_course", "--duration", "1"]) == 2
    assert "no_such_course" in capsys.readouterr().err
    assert not (tmp_path / "x.bag").exists()
