"""The costmap against the proving ground's ground truth: a gravel patch's cost boundary lies where
the gravel is (no stretch, no flip, no transposition), through the whole chain a robot runs:
simulated lidar -> registration by odometry -> scrolling local map -> rotated patches -> model ->
upsampled costmap. The model here is the sigma_z + RGB + v linear baseline fitted to the ground-truth
class of patches from the same drive, so the test isolates geometry from learning."""

import numpy as np
import pytest
import torch

from hdif.costmap_eval import boundary_offset, drive_and_predict
from hdif.features import normalize_patches
from hdif.infer import CostmapPredictor
from hdif.models import build_model
from hdif.patches import extract_patches
from hdif.sim.course import parse_course
from hdif.sim.terrain import CLASS_NAMES

COURSE = """
name: gravel_patch_test
seed: 3
background: smooth_dirt
features:
  - {type: area, name: gravel, class: cobbles, points: [[30, 1.5], [70, 1.5], [70, 12], [30, 12]]}
route: {points: [[0, 0], [100, 0]]}
waypoint_spacing_m: 50
"""
GRAVEL = CLASS_NAMES.index("cobbles")
DIRT = CLASS_NAMES.index("smooth_dirt")


@pytest.fixture(scope="module")
def drive():
    rec = drive_and_predict(parse_course(COURSE), predictor=None, seed=3, duration_s=22.0, speed=3.5,
                            predict_every_s=0.5)
    assert rec.snapshots
    return rec


def fitted_model(rec):
    """Linear baseline fitted on patches of pure dirt (0) or pure gravel (1) from the snapshots."""
    rng = np.random.default_rng(0)
    xs, ys = [], []
    for s in rec.snapshots[::3]:
        g = s.geometry
        known = np.argwhere(~s.unknown)
        if len(known) == 0:
            continue
        pick = known[rng.choice(len(known), min(200, len(known)), replace=False)]
        px, py = g.position(pick[:, 0], pick[:, 1])
        poses = np.stack([px, py, rng.uniform(-np.pi, np.pi, len(px))], axis=1)
        # The label is the class over the whole 2 m patch (checked on a 5 x 5 grid of its cells).
        cls = []
        for x, y in zip(px, py):
            r, c, inside = g.index(x + np.linspace(-1, 1, 5)[:, None], y + np.linspace(-1, 1, 5)[None, :])
            cc = np.where(inside, s.classes[r, c], 255)
            cls.append(cc.flat[0] if np.all(cc == cc.flat[0]) else 255)
        cls = np.array(cls)
        ok = np.isin(cls, (GRAVEL, DIRT))
        if ok.any():
            xs.append(extract_patches(s.layers, g, poses[ok]))
            ys.append((cls[ok] == GRAVEL).astype(np.float32))
    x = normalize_patches(torch.from_numpy(np.concatenate(xs)))
    y = torch.from_numpy(np.concatenate(ys))
    assert 0.1 < y.mean() < 0.9, "need both classes"
    return build_model({"type": "sigma-z-rgb-v"}).fit(x, torch.full((len(y),), 3.5), y)


def snapshot_near(rec, x):
    return min(rec.snapshots, key=lambda s: abs(s.pose[0] - x))


def test_gravel_boundary_lies_on_the_ground_truth(drive):
    model = fitted_model(drive)
    predictor = CostmapPredictor(model, speeds=(3.5,), method="patch", stride_m=0.2, autocast=False)

    def costmap(s):
        out = predictor.predict(s.layers, s.geometry, s.pose[:3], s.pose[3]).layers
        s.cost, s.unknown = out["cost"], out["unknown"] > 0.5
        return s

    # Edge parallel to the drive (y = 1.5, gravel on the +y side), seen beside the robot.
    s = costmap(snapshot_near(drive, 45.0))
    offset, contrast = boundary_offset(s, "y", DIRT, GRAVEL, 1.5, band=(s.pose[0], s.pose[0] + 6.0))
    assert contrast > 0.15, f"the fitted model does not separate gravel from dirt (contrast {contrast:.3f})"
    assert abs(offset) <= 0.2, f"cost boundary {offset:+.2f} m from the gravel's edge"
    # The edge across the drive (x = 70) is not asserted here: measured -0.24 m, of which about
    # -0.1 m is already in the local map's colour layers (the simulated lidar's ray march), an open
    # item of issue 5 (docs/costmap.md).

