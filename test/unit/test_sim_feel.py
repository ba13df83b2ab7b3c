"""Statistical checks of how terrain feels (IMU) and looks (lidar), over many seeded worlds.

Each seed builds a fresh world (new waves, patches, IMU noise and bias) per ground class; the ATV
drives straight across it at set speeds (no lidar: the feel does not depend on it). Paired
one-sided Wilcoxon signed-rank tests over >= 20 seeds check that

- per class, the 1-30 Hz bandpower of z-acceleration rises with speed;
- at equal speed the classes order as designed (the order commented at terrain.GROUND_CLASSES):
  concrete < smooth_dirt < fine_gravel < short_grass, tall_vegetation < cobbles (the two grasses
  are not ordered), and smooth_dirt, fine_gravel < mud;
- tall vegetation rides smoother than cobbles although its lidar returns look rougher (a higher
  height std within map cells), the case a geometry-only costmap gets wrong;
- mud, whose relief is all shorter than the lidar heightfield shows, rides rougher than dirt and
  fine gravel at every speed and at low speed about as hard as cobbles, while its lidar returns
  look as flat as dirt's.

Mud is left out of the rise with speed: its waves are 7-17 cm long, so from about 3.5 m/s on
they shake the body above the 1-30 Hz cost band and beyond the wheel hop, and what it feels
in the band falls with speed (the band's choice, not the surface: its relief is fixed).
"""

import numpy as np
import pytest
from scipy.stats import wilcoxon

from hdif.cost import bandpower
from hdif.sim import RobotProfile, Simulator, World
from hdif.sim.robot import Section
from hdif.sim.sensors import ImuSample

SEEDS = range(20)
SPEEDS = (2.0, 5.0, 8.0)
ORDER = ("concrete", "smooth_dirt", "fine_gravel", "short_grass", "tall_vegetation", "cobbles", "mud")
# Classes whose relief reaches wavelengths the 1-30 Hz band holds at every tested speed.
RISING = tuple(c for c in ORDER if c != "mud")
# The designed partial order of feel at equal speed: (smoother, rougher).
PAIRS = (
    ("concrete", "smooth_dirt"),
    ("smooth_dirt", "fine_gravel"),
    ("fine_gravel", "short_grass"),
    ("fine_gravel", "tall_vegetation"),
    ("short_grass", "cobbles"),
    ("tall_vegetation", "cobbles"),
    ("smooth_dirt", "mud"),
    ("fine_gravel", "mud"),
)
SETTLE_S = 0.3
MEASURE_S = 2.0
ALPHA = 0.01


def _ride(world, robot, seed, speed, lane):
    """Mean 1-30 Hz bandpower over 1 s windows of a straight drive at ``speed`` on lane y=lane."""
    sim = Simulator(world, robot, seed=seed, lidar=False, start=(0.0, lane, 0.0))
    sim.reset(0.0, lane, 0.0, speed=speed)
    fs = robot.imu.rate_hz
    az = []
    steps = int(round((SETTLE_S + MEASURE_S) / sim.dt_ctrl))
    for _ in range(steps):
        for e in sim.step(speed, 0.0):
            if isinstance(e, ImuSample):
                az.append(e.linear_acceleration[2])
    n = int(fs)
    az = np.asarray(az[int(SETTLE_S * fs) :])
    w = len(az) // n
    return float(bandpower(az[: w * n].reshape(w, n), fs, 1.0, 30.0).mean())


@pytest.fixture(scope="module")
def rides():
    robot = RobotProfile.load("atv")
    out = {}
    for c in ORDER:
        for s in SEEDS:
            world = World.uniform(c, seed=s, tile_size_m=12.8, max_tiles=8)
            for i, v in enumerate(SPEEDS):
                out[c, s, v] = _ride(world, robot, s, v, lane=4.0 * i)
    return out


def _greater(a, b):
    """p-value of the paired one-sided test a > b."""
    return wilcoxon(np.asarray(a) - np.asarray(b), alternative="greater").pvalue


@pytest.mark.parametrize("cls", RISING)
def test_bandpower_rises_with_speed(rides, cls):
    for lo, hi in zip(SPEEDS, SPEEDS[1:]):
        a = [rides[cls, s, hi] for s in SEEDS]
        b = [rides[cls, s, lo] for s in SEEDS]
        p = _greater(a, b)
        assert p < ALPHA, f"{cls}: bandpower at {hi} m/s not above {lo} m/s (p={p:.3g})"


@pytest.mark.parametrize("speed", SPEEDS)
def test_classes_order_at_equal_speed(rides, speed):
    for smoother, rougher in PAIRS:
        a = [rides[rougher, s, speed] for s in SEEDS]
        b = [rides[smoother, s, speed] for s in SEEDS]
        p = _greater(a, b)
        assert p < ALPHA, f"at {speed} m/s {rougher} does not ride rougher than {smoother} (p={p:.3g})"


def _lidar_height_spread(cls, seed, robot, cell=0.5):
    """How rough the lidar returns look, as a mapping layer sees them: the median over 0.5 m cells
    (4-12 m ahead, at least 3 returns) of the std of the return heights in the cell (one scan)."""
    world = World.uniform(cls, seed=seed, tile_size_m=12.8, max_tiles=16)
    # Only returns up to 12 m ahead are judged: a 14 m lidar range spares generating far tiles.
    lid = dict(robot.lidar.values, max_range_m=14.0)
    secs = {k: getattr(robot, k) for k in ("kinematics", "suspension", "camera", "imu", "odometry", "safety")}
    robot = type(robot)(robot.name, robot.description, lidar=Section(lid), **secs)
    sim = Simulator(world, robot, seed=seed, lidar=True)
    xyz, R, _ = sim.base_pose
    scan = sim.lidar.scan(world, 0.0, xyz, R, sim.rng)
    mount, Rm = robot.mount("lidar")
    pts = (scan.xyz.astype(np.float64) @ (R @ Rm).T) + (xyz + R @ mount)
    ahead = (pts[:, 0] > 4.0) & (pts[:, 0] < 12.0) & (np.abs(pts[:, 1]) < 4.0)
    p = pts[ahead]
    key = np.floor(p[:, 0] / cell).astype(np.int64) * 100003 + np.floor(p[:, 1] / cell).astype(np.int64)
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    n = np.bincount(inv)
    mean = np.bincount(inv, p[:, 2]) / n
    var = np.bincount(inv, (p[:, 2] - mean[inv]) ** 2) / n
    ok = counts >= 3
    return float(np.median(np.sqrt(var[ok]))), int(ok.sum())


def test_tall_vegetation_rides_smoother_but_looks_rougher_than_cobbles(rides):
    robot = RobotProfile.load("atv")
    for v in SPEEDS:
        p = _greater([rides["cobbles", s, v] for s in SEEDS], [rides["tall_vegetation", s, v] for s in SEEDS])
        assert p < ALPHA, f"at {v} m/s tall vegetation does not ride smoother than cobbles (p={p:.3g})"
    veg, cob = [], []
    for s in SEEDS:
        sv, nv = _lidar_height_spread("tall_vegetation", s, robot)
        sc, nc = _lidar_height_spread("cobbles", s, robot)
        assert nv > 20 and nc > 20, "too few lidar cells ahead to judge"
        veg.append(sv)
        cob.append(sc)
    p = _greater(veg, cob)
    assert p < ALPHA, f"tall vegetation's lidar returns do not look rougher than cobbles' (p={p:.3g})"
    assert np.median(veg) > 3 * np.median(cob)


def test_mud_rides_like_cobbles_but_looks_as_flat_as_dirt(rides):
    """The class a model trained on geometry and texture gets wrong: flat to the lidar (all its
    relief is shorter than the heightfield shows), as rough as cobbles under the wheels at the
    closed loop's 3.5 m/s, and far rougher than dirt at every speed."""
    robot = RobotProfile.load("atv")
    ratio = []
    for s in SEEDS:
        felt = {}
        for cls in ("mud", "cobbles"):
            world = World.uniform(cls, seed=s, tile_size_m=12.8, max_tiles=8)
            felt[cls] = _ride(world, robot, s, 3.5, lane=0.0)
        ratio.append(felt["mud"] / felt["cobbles"])
    assert 0.5 < np.median(ratio) < 2.0, f"mud at 3.5 m/s is not about as rough as cobbles ({np.median(ratio):.2f}x)"
    for v in SPEEDS:
        rough = np.median([rides["mud", s, v] / rides["smooth_dirt", s, v] for s in SEEDS])
        assert rough > 4.0, f"at {v} m/s mud rides only {rough:.1f}x dirt"
    mud, dirt, cob = [], [], []
    for s in SEEDS:
        for cls, out in (("mud", mud), ("smooth_dirt", dirt), ("cobbles", cob)):
            spread, n = _lidar_height_spread(cls, s, robot)
            assert n > 20, "too few lidar cells ahead to judge"
            out.append(spread)
    p = _greater(cob, mud)
    assert p < ALPHA, f"mud's lidar returns do not look flatter than cobbles' (p={p:.3g})"
    assert np.median(mud) < 1.2 * np.median(dirt), "mud looks rougher to the lidar than dirt"
