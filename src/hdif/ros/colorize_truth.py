"""Colourised clouds against the simulator's ground truth (``hdif/ground_truth/points``).

The simulator publishes its raw scan's points with the world's colour, rgb NaN where its rendered
camera does not show them (outside the view, or hidden behind something nearer). Two colourisers
with ``~out_of_view nan`` (points kept in the input's order) on the same scan, one with the
occlusion check and one without, then say per point:

- shown: the truth has a colour; correct: shown, painted by the checked colouriser, and within
  ``tolerance`` per channel of the truth (texture varies inside a pixel's footprint);
- hidden: the unchecked colouriser painted it (it is in the image) but the truth does not show it:
  something nearer covers it; hidden_painted: the checked colouriser painted it all the same;
- wrong: painted by the checked colouriser but not shown by the truth (hidden or off the image);
- plain_hidden_wrong: hidden points the unchecked colouriser painted more than ``tolerance`` from
  the truth's rgb bytes. The truth has no colour for a hidden point (its bytes are the NaN mark's,
  read as (192, 0, 0)), so this says only that it got some other colour, not which is right.

Used by test/rostest/colorize_check.py and raw_sensors_loop_check.py.
"""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import PointCloud2

from hdif.ros.conversions import pointcloud2_to_xyzrgb, rgb_valid_mask

COUNTS = ("shown", "correct", "painted", "wrong", "hidden", "hidden_painted", "plain_hidden_wrong")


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
    hidden = plain_painted & ~shown
    return {
        "shown": int(shown.sum()),
        "correct": int((shown & painted & (err <= tolerance)).sum()),
        "painted": int(painted.sum()),
        "wrong": int((painted & ~shown).sum()),
        "hidden": int(hidden.sum()),
        "hidden_painted": int((hidden & painted).sum()),
        "plain_hidden_wrong": int((hidden & (err_p > tolerance)).sum()),
    }


def add(totals: dict, counts: dict) -> dict:
    """``totals`` plus ``counts``, key by key (a new dict)."""
    return {k: totals.get(k, 0) + counts[k] for k in COUNTS}
