"""hdif.ros.bags: topic checks, motion records, clouds, bad bags (tiny bags written at test time)."""

import numpy as np
import pytest

pytest.importorskip("rosbag", reason="needs the ROS 1 Python package rosbag")

import bagfixtures as bf  # noqa: E402

from hdif.ros.bags import BagError, TopicConfig, iter_clouds, read_motion, summarize  # noqa: E402

SHORT = dict(duration_s=3.0, points_per_cloud=400)


def _have_conversions() -> bool:
    try:  # hdif.ros.conversions needs the generated messages (catkin devel space)
        import hdif.ros.conversions  # noqa: F401
    except ImportError:
        return False
    return True


needs_conversions = pytest.mark.skipif(
    not _have_conversions(), reason="hdif.ros.conversions needs the catkin devel space (hdif.msg)"
)


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bags") / "good.bag"
    drive = bf.write_drive_bag(path, bf.Drive(**SHORT))
    return path, drive


def test_summary_counts_and_identity(good_bag):
    path, d = good_bag
    s = summarize(path, TopicConfig())
    assert s.counts["imu"] == round(d.duration_s * d.imu_hz)
    assert s.counts["odom"] == round(d.duration_s * d.odom_hz)
    assert s.counts["points"] == round(d.duration_s * d.cloud_hz)
    assert s.counts["tf_static"] == 1
    assert s.duration == pytest.approx(d.duration_s - 1.0 / d.odom_hz, abs=0.02)
    assert s.identity()["size_bytes"] == path.stat().st_size


def test_missing_topic_names_topic_and_bag(tmp_path):
    path = tmp_path / "noimu.bag"
    bf.write_drive_bag(path, bf.Drive(**SHORT), skip_topics=("/imu",))
    with pytest.raises(BagError) as e:
        summarize(path, TopicConfig())
    msg = str(e.value)
    assert "'/imu'" in msg and "noimu.bag" in msg and "sensor_msgs/Imu" in msg


def test_optional_tf_topic_may_be_missing(tmp_path):
    path = tmp_path / "notf.bag"
    bf.write_drive_bag(path, bf.Drive(**SHORT), skip_topics=("/tf",))
    assert summarize(path, TopicConfig()).counts["tf"] == 0


def test_wrong_type_is_named(good_bag):
    path, _ = good_bag
    with pytest.raises(BagError, match=r"'/odom' \(imu\) has type nav_msgs/Odometry, expected sensor_msgs/Imu"):
        summarize(path, TopicConfig(imu="/odom"))


def test_remapped_topics(tmp_path):
    path = tmp_path / "robot.bag"
    names = {"points": "/velodyne_colored", "imu": "/vn/imu", "odom": "/ekf/odom"}
    bf.write_drive_bag(path, bf.Drive(**SHORT), topic_names=names)
    with pytest.raises(BagError, match="missing topic '/points'"):
        summarize(path, TopicConfig())
    topics = TopicConfig.from_dict(names)
    assert summarize(path, topics).counts["points"] == 30
    assert read_motion(path, topics).odom_stamps.size == 150


def test_not_a_bag_and_missing_file(tmp_path):
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"this is not a rosbag\n" * 10)
    with pytest.raises(BagError, match="junk.bag.*cannot be read"):
        summarize(junk, TopicConfig())
    with pytest.raises(BagError, match="no such file"):
        summarize(tmp_path / "absent.bag", TopicConfig())


def test_read_motion_values(good_bag):
    path, d = good_bag
    m = read_motion(path, TopicConfig())
    assert (m.odom_frame, m.base_frame, m.imu_frame, m.cloud_frame) == ("odom", "base_link", "imu", "lidar")
    t = m.odom_stamps - d.t0
    x, y, z, yaw = d.state(t)
    np.testing.assert_allclose(m.odom_position, np.stack([x, y, z], 1), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(m.odom_linear_velocity, axis=1), d.speed)
    assert m.imu_stamps.size == round(d.duration_s * d.imu_hz)
    # The IMU is yawed 90 degrees and tilts nothing: gravity + vibration stay on its z axis.
    ti = m.imu_stamps - d.t0
    np.testing.assert_allclose(m.imu_linear_acceleration[:, 2], bf.G + d.vibration(ti), atol=1e-9)
    children = {tf.child for tf in m.static_transforms}
    assert children == {"imu", "lidar"}
    lidar = next(tf for tf in m.static_transforms if tf.child == "lidar")
    np.testing.assert_allclose(lidar.translation, d.lidar_t)
    assert m.n_clouds == 30
    assert any(tf.child == "base_link" for tf in m.tf_transforms)  # first odom -> base_link on /tf


@needs_conversions
def test_clouds_come_back_as_written(good_bag):
    path, d = good_bag
    clouds = list(iter_clouds(path, TopicConfig()))
    assert len(clouds) == 30
    c = clouds[5]
    assert c.frame_id == "lidar" and c.xyz.dtype == np.float32 and c.rgb.dtype == np.uint8
    assert c.xyz.shape == (d.points_per_cloud, 3) and c.rgb.shape == c.xyz.shape
    assert c.stamp == pytest.approx(d.t0 + 0.5)
    # Points back in the world lie on the terrain and carry its colour.
    x, y, z, yaw = (float(v) for v in d.state(c.stamp - d.t0))
    base = c.xyz.astype(np.float64) @ d.lidar_R.T + np.array(d.lidar_t)
    cy, sy = np.cos(yaw), np.sin(yaw)
    R = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    world = base @ R.T + np.array([x, y, z])
    np.testing.assert_allclose(world[:, 2], bf.world_height(world[:, 0], world[:, 1]), atol=1e-5)
    np.testing.assert_array_equal(c.rgb, bf.world_rgb(world[:, 0], world[:, 1]))


@needs_conversions
def test_empty_and_nan_clouds_are_read(tmp_path):
    path = tmp_path / "faulty.bag"
    bf.write_drive_bag(path, bf.Drive(**SHORT), empty_every=3, nan_fraction=0.1)
    clouds = list(iter_clouds(path, TopicConfig()))
    sizes = [len(c.xyz) for c in clouds]
    assert sizes.count(0) == 10
    nonempty = [c for c in clouds if len(c.xyz)]
    bad = sum(int((~np.isfinite(c.xyz).all(1)).sum()) for c in nonempty)
    assert 0 < bad < sum(len(c.xyz) for c in nonempty)


def test_topic_config_validation():
    with pytest.raises(ValueError, match="unknown keys"):
        TopicConfig.from_dict({"pointz": "/p"})
    with pytest.raises(ValueError, match="imu is required"):
        TopicConfig.from_dict({"imu": None})
    assert TopicConfig.from_dict({"tf": None}).role_topics().keys() == {"points", "imu", "odom", "tf_static"}
