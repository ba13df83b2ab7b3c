"""Raw clouds and the colourless mark: xyzi_to_pointcloud2 and rgb_valid_mask (hdif.ros.conversions)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("hdif.msg", reason="generated messages need the catkin devel space")

from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402

from hdif.ros.conversions import (  # noqa: E402
    MessageFormatError,
    pointcloud2_to_xyzrgb,
    rgb_valid_mask,
    xyzi_to_pointcloud2,
    xyzrgb_to_pointcloud2,
)


def _with_nan_rgb(xyz, rgb, uncoloured):
    """A cloud as hdif/ColorizeCloud writes it with ~out_of_view: nan."""
    msg = xyzrgb_to_pointcloud2(xyz, rgb)
    pts = np.frombuffer(msg.data, dtype=np.uint8).copy().reshape(-1, 16)
    pts[uncoloured, 12:16] = np.full(int(uncoloured.sum()), np.nan, "<f4").view(np.uint8).reshape(-1, 4)
    msg.data = pts.tobytes()
    return msg


@settings(max_examples=50, deadline=None)
@given(n=st.integers(0, 60), seed=st.integers(0, 2**31 - 1))
def test_nan_rgb_is_found_and_real_colours_never_are(n, seed):
    rng = np.random.default_rng(seed)
    xyz = rng.normal(size=(n, 3)).astype(np.float32)
    # Every byte pattern a 0x00RRGGBB colour can have, black and white included.
    rgb = rng.integers(0, 256, size=(n, 3), dtype=np.uint8)
    if n:
        rgb[0] = 0
    if n > 1:
        rgb[1] = 255
    uncoloured = rng.random(n) < 0.4
    mask = rgb_valid_mask(_with_nan_rgb(xyz, rgb, uncoloured))
    assert mask.dtype == bool and np.array_equal(mask, ~uncoloured)


def test_mask_follows_padded_rows_and_reordered_fields():
    # rgb first, then x, y, z, 4 bytes of padding per point and 8 per row.
    fields = [
        PointField("rgb", 0, PointField.FLOAT32, 1),
        PointField("x", 4, PointField.FLOAT32, 1),
        PointField("y", 8, PointField.FLOAT32, 1),
        PointField("z", 12, PointField.FLOAT32, 1),
    ]
    rows = []
    for r in range(2):
        row = b""
        for c in range(3):
            colour = np.float32(np.nan) if (r + c) % 2 else np.array([0x00102030], "<u4").view("<f4")[0]
            row += np.array([colour, c, r, 0.0, 0.0], "<f4").tobytes()
        rows.append(row + b"\0" * 8)
    msg = PointCloud2(
        height=2,
        width=3,
        fields=fields,
        is_bigendian=False,
        point_step=20,
        row_step=68,
        data=b"".join(rows),
        is_dense=True,
    )
    assert rgb_valid_mask(msg).tolist() == [True, False, True, False, True, False]


def test_no_float_rgb_field_means_no_mask():
    assert rgb_valid_mask(xyzi_to_pointcloud2(np.zeros((3, 3)), np.zeros(3))) is None


def test_xyzi_cloud_reads_back():
    xyz = np.arange(12, dtype=np.float32).reshape(4, 3)
    msg = xyzi_to_pointcloud2(xyz, [0.1, 0.2, 0.3, 0.4], "lidar")
    assert [f.name for f in msg.fields] == ["x", "y", "z", "intensity"] and msg.point_step == 16
    back, rgb = pointcloud2_to_xyzrgb(msg, require_rgb=False)
    assert rgb is None and np.array_equal(back, xyz)
    with pytest.raises(MessageFormatError, match="rgb"):
        pointcloud2_to_xyzrgb(msg)  # costmap_node refuses a raw cloud, naming what is missing
    with pytest.raises(MessageFormatError, match="intensity"):
        xyzi_to_pointcloud2(xyz, [1.0, 2.0])
