"""The raw sensors as ROS messages (hdif.ros.bag_writer.SimMessages with a raw lidar and a camera)."""

import numpy as np
import pytest

pytest.importorskip("hdif.msg", reason="generated messages need the catkin devel space")

from hdif.ros import colorize_truth  # noqa: E402
from hdif.ros.bag_writer import SimMessages  # noqa: E402
from hdif.ros.conversions import pointcloud2_to_xyzrgb, rgb_valid_mask  # noqa: E402
from hdif.sim import RobotProfile, Simulator, World  # noqa: E402
from hdif.sim.camera import Camera  # noqa: E402
from hdif.sim.course import load_course  # noqa: E402

ATV = RobotProfile.load("atv")


def _messages(sim, steps):
    out = []
    msgs = SimMessages(lambda key, msg, t: out.append((key, msg)), sim)
    for _ in range(steps):
        msgs.on_events(sim.step(2.0, 0.0))
    return msgs, out


def test_raw_scan_image_and_truth():
    c = load_course("grass_patch")
    sim = Simulator(World(c, 1), ATV, seed=1, raw_lidar=True, camera=Camera(ATV, 64, 48, seed=1))
    msgs, out = _messages(sim, 5)
    keys = [k for k, _ in out]
    assert "points" not in keys
    for k in ("points_raw", "truth_points", "image", "camera_info"):
        assert keys.count(k) == 1, k
    by = dict(out)
    raw, truth, img, info = by["points_raw"], by["truth_points"], by["image"], by["camera_info"]
    assert [f.name for f in raw.fields] == ["x", "y", "z", "intensity"]
    assert raw.header.stamp == truth.header.stamp == img.header.stamp == info.header.stamp
    assert img.header.frame_id == info.header.frame_id == "camera_optical"
    assert (img.width, img.height, img.encoding, img.step) == (64, 48, "rgb8", 192)
    assert len(img.data) == 64 * 48 * 3
    assert info.distortion_model == "plumb_bob" and list(info.D) == [0.0] * 5
    assert info.K[0] == pytest.approx(32.0) and info.K[2] == 32.0 and info.K[5] == 24.0
    # Truth: same points as the raw scan, colour where the image shows them, NaN elsewhere.
    xyz_raw, _ = pointcloud2_to_xyzrgb(raw, require_rgb=False)
    xyz_t, _ = pointcloud2_to_xyzrgb(truth)
    assert np.array_equal(xyz_raw, xyz_t)
    shown = rgb_valid_mask(truth)
    assert 0 < shown.sum() < len(shown)
    # And the flag for points hidden whatever the canopy's draw: never a shown one.
    hidden = colorize_truth.hidden_field(truth)
    assert hidden is not None and hidden.shape == shown.shape and not np.any(hidden & shown)
    # The static transforms gain the optical frame under the camera.
    tfs = {(t.header.frame_id, t.child_frame_id) for t in msgs.static_transforms().transforms}
    assert ("camera", "camera_optical") in tfs and ("base_link", "camera") in tfs


def test_defaults_publish_the_coloured_cloud_only():
    sim = Simulator(World.uniform("concrete", seed=0), ATV, seed=0)
    msgs, out = _messages(sim, 5)
    keys = {k for k, _ in out}
    assert "points" in keys and not keys & {"points_raw", "truth_points", "image", "camera_info"}
    assert all(t.child_frame_id != "camera_optical" for t in msgs.static_transforms().transforms)
