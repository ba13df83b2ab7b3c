"""The costmap against the proving ground's ground truth: a gravel patch's cost boundary lies where
the gravel is (no stretch, no flip, no transposition), through the whole chain a robot runs:
simulated lidar -> registration by odometry -> scrolling local map -> rotated patches -> model ->
upsampled costmap. First with the sigma_z + RGB + v linear baseline fitted to the ground-truth
class of patches from the same drive (isolates geometry from learning), then with the shipped dense
model (models/dense_sim_atv): its boundary, and its ranking of five terrain classes against the IMU."""

from pathlib import Path

import numpy as np
import pytest
import torch

from hdif.experiments.costmap_eval import (
    DriveRecord,
    Snapshot,
    boundary_offset,
    class_cost_table,
    drive_and_predict,
    imu_cost_by_class,
    predicted_cost_by_class,
    predicted_cost_near_robot,
)
from hdif.features import normalize_patches
from hdif.grid import GridGeometry
from hdif.infer import CostmapPredictor
from hdif.learning.checkpoint import load_checkpoint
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
    rec = drive_and_predict(
        parse_course(COURSE), predictor=None, seed=3, duration_s=22.0, speed=3.5, predict_every_s=0.5
    )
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
    # -0.1 m is already in the local map's colour layers (the simulated lidar's ray march); still
    # open (docs/costmap.md).


SHIPPED = Path(__file__).resolve().parents[2] / "models" / "dense_sim_atv"


@pytest.fixture(scope="module")
def shipped():
    model, meta, _ = load_checkpoint(str(SHIPPED))
    return model


def test_shipped_model_boundary_lies_on_the_ground_truth(drive, shipped):
    # The learned model's cost is convex in the share of cobbles in its window (a half-cobble window
    # costs about a quarter of the step), so the half-way crossing sits ~0.2 m inside the cobbles
    # while the transition itself is centred: the geometric check uses the transition's middle.
    predictor = CostmapPredictor(shipped, speeds=(3.5,), method="dense")
    for x in (40.0, 50.0):
        s = snapshot_near(drive, x)
        out = predictor.predict(s.layers, s.geometry, s.pose[:3], s.pose[3]).layers
        s.cost, s.unknown = out["cost"], out["unknown"] > 0.5
        band = (s.pose[0], s.pose[0] + 6.0)
        offset, contrast = boundary_offset(s, "y", DIRT, GRAVEL, 1.5, band=band, criterion="transition")
        assert contrast > 0.15, f"the shipped model does not find the cobbles costlier (contrast {contrast:.3f})"
        assert abs(offset) <= 0.2, f"cost boundary {offset:+.2f} m from the cobbles' edge at x = {x}"
    # The edge across the drive (x = 70, seen ahead) measures -0.2 to -0.33 m by the same criterion
    # and is not asserted (docs/costmap.md: the transition ends short on the far, dirt side).


CLASSES_COURSE = """
name: costmap_classes_test
seed: 5
background: short_grass
features:
  - {type: area, name: concrete, class: concrete, points: [[10, -12], [40, -12], [40, 12], [10, 12]]}
  - {type: area, name: dirt, class: smooth_dirt, points: [[40, -12], [70, -12], [70, 12], [40, 12]]}
  - {type: area, name: gravel, class: fine_gravel, points: [[70, -12], [100, -12], [100, 12], [70, 12]]}
  - {type: area, name: cobbles, class: cobbles, points: [[100, -12], [130, -12], [130, 12], [100, 12]]}
route: {points: [[0, 0], [170, 0]]}
waypoint_spacing_m: 50
"""


def test_shipped_model_ranks_terrain_classes_as_the_imu_does(shipped):
    # Five 30 m pads on a straight drive (grass before and after): ~15 one-second IMU windows per
    # class, a costmap every second (about 10 s of CPU).
    predictor = CostmapPredictor(shipped, speeds=(3.0, 5.0, 7.0, 10.0), method="dense")
    rec = drive_and_predict(
        parse_course(CLASSES_COURSE), predictor, seed=0, duration_s=48.0, speed=3.5, predict_every_s=1.0
    )
    rows, rho = class_cost_table(rec)
    names = {r[0] for r in rows}
    assert names == {"concrete", "smooth_dirt", "fine_gravel", "cobbles", "short_grass"}, names
    assert rho >= 0.8, f"Spearman {rho:.2f}: " + ", ".join(f"{n} {p:.3f}/{i:.3f}" for n, p, i in rows)


def _two_class_drive(seed: int, offset: float) -> DriveRecord:
    """20 s of IMU at 200 Hz over class 0 (az offset by ``offset``) then, from t = 10 s, class 1
    (a 12 Hz vibration of 3 m/s^2), at 3 m/s; no costmaps."""
    t = np.arange(0, 20, 0.005)
    rng = np.random.default_rng(seed)
    az = 9.81 + rng.normal(0, 0.05, len(t)) + np.where(t >= 10, 3.0 * np.sin(2 * np.pi * 12 * t), offset)
    tr_t = np.arange(0, 20, 0.01)
    return DriveRecord([], t, az, tr_t, (tr_t >= 10).astype(int), np.full(len(tr_t), 3.0))


def test_imu_windows_across_a_class_change_are_left_out():
    # The class changes at t = 10 s; the vibration is strong only on class 1.
    rec = _two_class_drive(seed=0, offset=0.0)
    pure = imu_cost_by_class(rec)
    mixed = imu_cost_by_class(rec, pure=False)
    # The windows ending just after the change hold mostly class-0 calm: with them class 1's mean
    # drops; the pure mean keeps only windows wholly on class 1.
    assert pure[1][1] < mixed[1][1]
    assert pure[1][0] > mixed[1][0]


def test_imu_cost_on_given_statistics_keeps_its_level():
    """Normalised on the drive, the calmer class sits at 0 whatever it felt; on fixed statistics
    (the model's) both classes keep their level, and doubling the scale halves the costs."""
    from hdif.cost import CostStats

    rec = _two_class_drive(seed=1, offset=0.3)
    own = imu_cost_by_class(rec)
    wide = imu_cost_by_class(rec, stats=CostStats(min=0.0, max=20.0))
    wider = imu_cost_by_class(rec, stats=CostStats(min=0.0, max=40.0))
    assert own[0][0] < 0.05 < wide[1][0]
    assert np.isclose(wider[1][0], 0.5 * wide[1][0]) and np.isclose(wider[0][0], 0.5 * wide[0][0])
    assert wide[1][1] == own[1][1]  # the same windows, only the scale differs


def test_cost_near_the_robot_is_told_apart_from_the_same_class_in_view():
    # A 10 x 10 m map at 0.1 m, all class 5; the robot (off-centre, at x = 2) sits where the model
    # says 0.4, everything farther than 1 m away says 0.1; one unknown cell under the robot is skipped.
    g = GridGeometry(0.1, 100, 100, 0.0, 0.0)
    px, py = g.position(np.arange(100)[:, None], np.arange(100)[None, :])
    near = (px - 2.0) ** 2 + py**2 <= 1.0
    cost = np.where(near, 0.4, 0.1).astype(np.float32)
    unknown = np.zeros((100, 100), bool)
    r, c, _ = g.index(2.0, 0.0)
    cost[r, c], unknown[r, c] = np.nan, True
    snap = Snapshot(0.0, (2.0, 0.0, 0.0, 3.0), g, cost, unknown, np.full((100, 100), 5))
    rec = DriveRecord([snap, snap], np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
    under = predicted_cost_near_robot(rec, radius_m=0.5)
    assert set(under) == {5} and under[5][1] == 2
    assert under[5][0] == pytest.approx(0.4, abs=1e-6)
    assert predicted_cost_near_robot(rec, ahead_m=3.0)[5][0] == pytest.approx(0.1, abs=1e-6)  # heading +x
    assert predicted_cost_by_class(rec)[5][0] < 0.15  # in view, the far cells dominate


def test_known_fraction_and_class_cost_by_distance_ahead():
    # A 10 x 10 m map at 0.1 m centred 3 m ahead of a robot at the origin heading +y: cells from
    # 0 to 4 m ahead known (cost 0.2, class 1), beyond unknown; class 2 (cost 0.6) from 2 to 4 m.
    from hdif.experiments.costmap_eval import cost_by_class_and_band, known_by_distance

    g = GridGeometry(0.1, 100, 100, 0.0, 3.0)
    px, py = g.position(np.arange(100)[:, None], np.arange(100)[None, :])
    ahead = np.broadcast_to(py, g.shape)  # heading +y
    unknown = ~((ahead >= 0) & (ahead < 4.0))
    classes = np.where(ahead >= 2.0, 2, 1)
    cost = np.where(classes == 2, 0.6, 0.2).astype(np.float32)
    conf = np.where(unknown, 0.0, 0.5).astype(np.float32)
    snap = Snapshot(0.0, (0.0, 0.0, np.pi / 2, 3.0), g, cost, unknown, classes, {}, conf)
    rec = DriveRecord([snap], np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
    kb = known_by_distance(rec, edges=(0, 2, 4, 6, 8, 10), half_width=3.0)
    assert [round(k, 6) for _, _, k, _ in kb] == [1.0, 1.0, 0.0, 0.0, 0.0]
    assert kb[0][3] == pytest.approx(0.5)
    # 8 to 10 m ahead: the map ends at 8 m, so that band counts as unknown too.
    cb = cost_by_class_and_band(rec, bands=((0.0, 2.0), (2.0, 4.0)))
    assert cb[1][0][0] == pytest.approx(0.2) and cb[1][1][1] == 0
    assert cb[2][1][0] == pytest.approx(0.6) and cb[2][0][1] == 0
