"""Colourised clouds against the simulator's ground truth (``hdif/ground_truth/points``).

The simulator publishes its raw scan's points with the world's colour, rgb NaN where its rendered
camera does not show them (outside the view, or hidden behind something nearer), and a uint8 field
``hidden``: 1 where the point is hidden whatever the canopy's draw. The camera draws its own canopy
(the lidar draws another), so a lidar return inside tall grass is unseen in the image about half the
time only because of the camera's draw; ``hidden`` leaves those out (hdif.sim.camera). Two
colourisers with ``~out_of_view nan`` (points kept in the input's order) on the same scan, one with
the occlusion check and one without, then say per point:

- shown: the truth has a colour; correct: shown, painted by the checked colouriser, and within
  ``tolerance`` per channel of the truth (texture varies inside a pixel's footprint);
- hidden: the unchecked colouriser painted it (it is in the image), the truth does not show it, and
  it is hidden whatever the draw (``hidden`` field; a truth cloud without the field: every such
  point); hidden_painted: the checked colouriser painted it all the same;
- hidden_by_draw / hidden_by_draw_painted: likewise for the points only the image's own draw of the
  canopy hides (0 without the field);
- wrong: painted by the checked colouriser but not shown by the truth (hidden or off the image);
- plain_hidden_wrong: hidden points the unchecked colouriser painted more than ``tolerance`` from
  the truth's rgb bytes. The truth has no colour for a hidden point (its bytes are the NaN mark's,
  read as (192, 0, 0)), so this says only that it got some other colour, not which is right.

Used by test/rostest/colorize_check.py and raw_sensors_loop_check.py.
"""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

from hdif.ros.conversions import pointcloud2_to_xyzrgb, rgb_valid_mask

COUNTS = (
    "shown",
    "correct",
    "painted",
    "wrong",
    "hidden",
    "hidden_painted",
    "hidden_by_draw",
    "hidden_by_draw_painted",
    "plain_hidden_wrong",
)
HIDDEN_FIELD = "hidden"


def with_hidden_field(cloud: PointCloud2, hidden: np.ndarray) -> PointCloud2:
    """``cloud`` (unorganised, little-endian) with a uint8 field ``hidden`` appended to each point
    (padded to a 4-byte step). ValueError when ``hidden`` does not hold one flag per point."""
    n = cloud.width * cloud.height
    hidden = np.asarray(hidden, dtype=bool).reshape(-1)
    if hidden.shape != (n,) or cloud.height != 1:
        raise ValueError(f"with_hidden_field: {hidden.shape[0]} flags for a {cloud.height} x {cloud.width} cloud")
    step = cloud.point_step
    pts = np.frombuffer(cloud.data, dtype=np.uint8)[: n * step].reshape(n, step)
    out = np.zeros((n, step + 4), dtype=np.uint8)
    out[:, :step] = pts
    out[:, step] = hidden
    msg = PointCloud2()
    msg.header = cloud.header
    msg.height, msg.width = 1, n
    msg.fields = list(cloud.fields) + [PointField(name=HIDDEN_FIELD, offset=step, datatype=PointField.UINT8, count=1)]
    msg.is_bigendian = False
    msg.point_step, msg.row_step = step + 4, (step + 4) * n
    msg.data = out.tobytes()
    msg.is_dense = cloud.is_dense
    return msg


def hidden_field(cloud: PointCloud2) -> np.ndarray | None:
    """Per point (row by row), the truth's ``hidden`` flag; None when the cloud has no such field."""
    f = next((f for f in cloud.fields if f.name == HIDDEN_FIELD and f.datatype == PointField.UINT8), None)
    if f is None:
        return None
    rows = np.frombuffer(cloud.data, dtype=np.uint8).reshape(cloud.height, cloud.row_step)
    pts = rows[:, : cloud.width * cloud.point_step].reshape(-1, cloud.point_step)
    return pts[:, f.offset] != 0


def usable(occl: PointCloud2, plain: PointCloud2) -> bool:
    """False when a colouriser had no image for the scan (stale: every rgb NaN): not comparable."""
    return bool(rgb_valid_mask(occl).any() and rgb_valid_mask(plain).any())


def compare_with_truth(truth: PointCloud2, occl: PointCloud2, plain: PointCloud2, tolerance: int = 40) -> dict:
    """Counts (``COUNTS``) for one scan: the truth, the checked and the unchecked colouriser's
    clouds of it. ValueError when the three do not hold the same points in the same order."""
    xyz_t, rgb_t = pointcloud2_to_xyzrgb(truth)
    xyz_o, rgb_o = pointcloud2_to_xyzrgb(occl)
    xyz_p, rgb_p = pointcloud2_to_xyzrgb(plain)
    if not (np.array_equal(xyz_t, xyz_o) and np.array_equal(xyz_t, xyz_p)):
        raise ValueError("the clouds do not hold the same points in the same order (is ~out_of_view nan?)")
    shown, painted, plain_painted = rgb_valid_mask(truth), rgb_valid_mask(occl), rgb_valid_mask(plain)
    err = np.abs(rgb_o.astype(int) - rgb_t.astype(int)).max(axis=1)
    err_p = np.abs(rgb_p.astype(int) - rgb_t.astype(int)).max(axis=1)
    unseen = plain_painted & ~shown
    scene = hidden_field(truth)
    hidden = unseen if scene is None else unseen & scene
    by_draw = np.zeros_like(unseen) if scene is None else unseen & ~scene
    return {
        "shown": int(shown.sum()),
        "correct": int((shown & painted & (err <= tolerance)).sum()),
        "painted": int(painted.sum()),
        "wrong": int((painted & ~shown).sum()),
        "hidden": int(hidden.sum()),
        "hidden_painted": int((hidden & painted).sum()),
        "hidden_by_draw": int(by_draw.sum()),
        "hidden_by_draw_painted": int((by_draw & painted).sum()),
        "plain_hidden_wrong": int((hidden & (err_p > tolerance)).sum()),
    }


def add(totals: dict, counts: dict) -> dict:
    """``totals`` plus ``counts``, key by key (a new dict)."""
    return {k: totals.get(k, 0) + counts[k] for k in COUNTS}
