"""Is the online costmap right? Checks against the proving ground's ground truth (ROS-free).

Drives a course in the simulator (pure pursuit), registers every lidar scan into the scrolling
local map exactly as costmap_node does (lidar -> base_link by the mount, base_link -> odom by the
odometry), predicts the costmap every ``predict_every_s`` with :class:`hdif.infer.CostmapPredictor`,
and compares it with the world's ground-truth class raster on the same cells:

- :func:`class_cost_table`: mean predicted cost per terrain class next to the mean IMU cost felt on
  that class (1 s windows, labelled by the class under the vehicle), and their Spearman rank
  correlation: the costmap must rank the classes as the IMU does;
- :func:`boundary_offset`: where the predicted cost crosses half-way between the two sides of a
  straight class boundary, against where the boundary really is (a stretched, flipped or
  transposed costmap moves this crossing).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hdif.cost import fit_stats, imu_window_costs, load_profile
from hdif.geometry import rpy_to_matrix
from hdif.grid import GridGeometry
from hdif.mapping import LocalMap, LocalMapConfig
from hdif.sparse_fill import FillConfig, apply_fill


@dataclass
class Snapshot:
    t: float
    pose: tuple  # x, y, yaw, speed
    geometry: GridGeometry
    cost: np.ndarray  # (rows, cols) cost at the current speed
    unknown: np.ndarray  # (rows, cols) bool
    classes: np.ndarray  # (rows, cols) ground-truth class ids
    layers: dict = field(default_factory=dict)  # the local map (kept when asked)
    confidence: np.ndarray | None = None  # the cost's confidence (CostmapPredictor.cost_confidence)


@dataclass
class DriveRecord:
    snapshots: list
    imu_t: np.ndarray
    imu_az: np.ndarray
    truth_t: np.ndarray
    truth_class: np.ndarray
    truth_speed: np.ndarray


def _snapshot(t: float, lm: LocalMap, odom, predictor, fill: FillConfig | None, world, keep: bool) -> Snapshot:
    """The costmap predicted from the local map now (or the map's own unknown layer without a
    predictor), with the ground-truth classes of the same cells."""
    layers = lm.layers()
    geom = lm.geometry
    x, y, yaw = float(odom.position[0]), float(odom.position[1]), float(odom.rpy[2])
    if fill is not None and fill.enabled:
        layers = apply_fill(layers, lm.counts(), fill, geom, (x, y, yaw), getattr(predictor, "view_size", None))
    v = odom.speed
    if predictor is not None:
        out = predictor.predict(layers, geom, (x, y, yaw), v).layers
        cost, unknown, conf = out["cost"], out["unknown"] > 0.5, out["confidence"]
    else:
        cost, unknown = np.full(geom.shape, np.nan, np.float32), layers["unknown"] > 0.5
        conf = layers.get("confidence", (~unknown).astype(np.float32))
    return Snapshot(t, (x, y, yaw, v), geom, cost, unknown, world.class_raster(geom), layers if keep else {}, conf)


def drive_and_predict(
    course,
    predictor=None,
    robot: str = "atv",
    seed: int = 0,
    duration_s: float = 30.0,
    speed: float = 3.5,
    resolution: float = 0.05,
    predict_every_s: float = 1.0,
    keep_layers: bool = False,
    map_config: LocalMapConfig | None = None,
    fill: FillConfig | None = None,
) -> DriveRecord:
    """Drive ``course`` (name, path or :class:`hdif.sim.course.Course`) and record costmap
    snapshots (``predictor`` None: the local map only, in ``layers``) with ground truth; ``fill``
    (enabled): sparse cells filled from their neighbours before the model, as costmap_node does."""
    from hdif.sim.course import Course, load_course
    from hdif.sim.offline import drive, make_controller
    from hdif.sim.robot import RobotProfile
    from hdif.sim.safety import SafetyDriver
    from hdif.sim.sensors import ImuSample, LidarScan, Odometry
    from hdif.sim.simulator import Simulator, TruthState
    from hdif.sim.world import World

    crs = course if isinstance(course, Course) else load_course(course)
    world = World(crs, seed)
    prof = RobotProfile.load(robot)
    sim = Simulator(world, prof, seed=seed, lidar=True)
    ctrl = make_controller("pure_pursuit", sim, target_speed=speed, seed=seed)
    mount_t, mount_R = prof.mount("lidar")
    lm = LocalMap(map_config or LocalMapConfig(resolution=resolution))
    odom = None
    snaps, imu_t, imu_az, tr_t, tr_c, tr_v = [], [], [], [], [], []
    next_predict = predict_every_s
    keep = keep_layers or predictor is None
    for ev in drive(sim, ctrl, duration_s=duration_s, safety=SafetyDriver(sim)):
        if isinstance(ev, Odometry):
            odom = ev
        elif isinstance(ev, ImuSample):
            imu_t.append(ev.t)
            imu_az.append(float(ev.linear_acceleration[2]))
        elif isinstance(ev, TruthState):
            tr_t.append(ev.t)
            tr_c.append(ev.ground_class)
            tr_v.append(ev.speed)
        elif isinstance(ev, LidarScan) and odom is not None and len(ev.xyz):
            R = rpy_to_matrix(*odom.rpy)
            base = ev.xyz.astype(np.float64) @ mount_R.T + mount_t
            pts = base @ R.T + odom.position
            lm.insert(pts, ev.rgb, pose=(odom.position[0], odom.position[1], odom.rpy[2], odom.position[2]))
            if ev.t >= next_predict:
                next_predict = ev.t + predict_every_s
                snaps.append(_snapshot(ev.t, lm, odom, predictor, fill, world, keep))
    return DriveRecord(
        snaps, np.asarray(imu_t), np.asarray(imu_az), np.asarray(tr_t), np.asarray(tr_c), np.asarray(tr_v)
    )


def imu_cost_by_class(
    rec: DriveRecord,
    profile: str = "sim_atv",
    hop_s: float = 0.5,
    min_speed: float = 0.5,
    pure: bool = True,
    stats=None,
):
    """Mean IMU cost (1 s windows every ``hop_s``, normalised on this drive, or with ``stats``, a
    :class:`hdif.cost.CostStats`: the model's, the scale its labels were on) per class under the
    vehicle at the window's end; windows slower than ``min_speed`` are skipped, and with ``pure``
    so are windows during which the class under the vehicle changed (a window half on the
    previous class would credit that class's vibration to this one)."""
    prof = load_profile(profile)
    ends = np.arange(rec.imu_t[0] + prof.window_s, rec.imu_t[-1], hop_s)
    res = imu_window_costs(rec.imu_t, rec.imu_az, ends, prof, None)
    k = np.clip(np.searchsorted(rec.truth_t, ends), 0, len(rec.truth_t) - 1)
    cls, v = rec.truth_class[k], rec.truth_speed[k]
    ok = res.valid & (v >= min_speed)
    if pure:
        k0 = np.clip(np.searchsorted(rec.truth_t, ends - prof.window_s), 0, len(rec.truth_t) - 1)
        # Any change within [start, end]: the count of class changes up to each truth sample.
        changes = np.concatenate([[0], np.cumsum(rec.truth_class[1:] != rec.truth_class[:-1])])
        ok &= changes[k] == changes[k0]
    if stats is None:
        stats = fit_stats(res.bandpower[ok], "percentile")
    cost = stats.normalise(res.bandpower)
    out = {}
    for c in np.unique(cls[ok]):
        sel = ok & (cls == c)
        out[int(c)] = (float(np.mean(cost[sel])), int(sel.sum()))
    return out


def predicted_cost_by_class(rec: DriveRecord):
    """Mean predicted cost per ground-truth class over the known cells of every snapshot."""
    sums, counts = {}, {}
    for s in rec.snapshots:
        known = ~s.unknown & np.isfinite(s.cost)
        for c in np.unique(s.classes[known]):
            sel = known & (s.classes == c)
            sums[int(c)] = sums.get(int(c), 0.0) + float(s.cost[sel].sum())
            counts[int(c)] = counts.get(int(c), 0) + int(sel.sum())
    return {c: (sums[c] / counts[c], counts[c]) for c in sums}


def predicted_cost_near_robot(rec: DriveRecord, ahead_m: float = 0.0, radius_m: float = 0.5):
    """Mean predicted cost of the known cells within ``radius_m`` of the point ``ahead_m`` in front of
    the robot, per ground-truth class at that point: {class: (mean, snapshots)}. Beside
    predicted_cost_by_class (every cell in view) it tells what the model says where the terrain is
    well observed (a few metres ahead) from what it says across the whole view (far cells have few
    returns: vegetation seen from a trail, say)."""
    sums, counts = {}, {}
    for s in rec.snapshots:
        g = s.geometry
        x = s.pose[0] + ahead_m * np.cos(s.pose[2])
        y = s.pose[1] + ahead_m * np.sin(s.pose[2])
        r0, c0, inside = g.index(x, y)
        if not inside:
            continue
        k = int(np.ceil(radius_m / g.resolution))
        rows = slice(max(int(r0) - k, 0), int(r0) + k + 1)
        cols = slice(max(int(c0) - k, 0), int(c0) + k + 1)
        px, py = g.position(np.arange(g.rows)[rows, None], np.arange(g.cols)[None, cols])
        near = ((px - x) ** 2 + (py - y) ** 2 <= radius_m**2) & ~s.unknown[rows, cols] & np.isfinite(s.cost[rows, cols])
        if not near.any():
            continue
        c = int(s.classes[int(r0), int(c0)])
        sums[c] = sums.get(c, 0.0) + float(s.cost[rows, cols][near].mean())
        counts[c] = counts.get(c, 0) + 1
    return {c: (sums[c] / counts[c], counts[c]) for c in sums}


def class_cost_table(
    rec: DriveRecord, profile: str = "sim_atv", min_windows: int = 5, min_cells: int = 2000, stats=None
):
    """[(class name, predicted mean, IMU mean)] for classes seen by both, and their Spearman rho
    (``stats``: normalise the IMU with these, as :func:`imu_cost_by_class`)."""
    from scipy.stats import spearmanr

    from hdif.sim.terrain import CLASS_NAMES

    imu = imu_cost_by_class(rec, profile, stats=stats)
    pred = predicted_cost_by_class(rec)
    rows = [
        (CLASS_NAMES[c], pred[c][0], imu[c][0])
        for c in sorted(set(imu) & set(pred))
        if imu[c][1] >= min_windows and pred[c][1] >= min_cells
    ]
    rho = float(spearmanr([r[1] for r in rows], [r[2] for r in rows]).statistic) if len(rows) >= 3 else float("nan")
    return rows, rho


def _ahead_lateral(s: Snapshot):
    """Each cell's distance ahead of the robot along its heading and to the side of it (m)."""
    g = s.geometry
    rr, cc = np.meshgrid(np.arange(g.rows), np.arange(g.cols), indexing="ij")
    x, y = g.position(rr, cc)
    c, sn = np.cos(s.pose[2]), np.sin(s.pose[2])
    dx, dy = x - s.pose[0], y - s.pose[1]
    return c * dx + sn * dy, -sn * dx + c * dy


def known_by_distance(rec: DriveRecord, edges=tuple(range(0, 21)), half_width: float = 3.0):
    """Known fraction of the cost per band of distance ahead: [(lo, hi, known, mean confidence)].

    A band is the corridor ``|lateral| <= half_width`` between ``lo`` and ``hi`` metres ahead; its
    area beyond the map counts as unknown (confidence 0), so a shorter map reads as blind there.
    Averaged over every snapshot by area."""
    edges = np.asarray(edges, dtype=np.float64)
    n = len(edges) - 1
    known_area, conf_area, area = np.zeros(n), np.zeros(n), np.zeros(n)
    for s in rec.snapshots:
        ahead, lat = _ahead_lateral(s)
        inside = np.abs(lat) <= half_width
        band = np.digitize(ahead, edges) - 1
        ok = inside & (band >= 0) & (band < n)
        known = ok & ~s.unknown
        known_area += np.bincount(band[known], minlength=n)[:n]
        conf = (~s.unknown).astype(np.float32) if s.confidence is None else s.confidence
        conf_area += np.bincount(band[ok], weights=conf[ok], minlength=n)[:n]
        res2 = s.geometry.resolution**2
        # The band's full area (cells), in the map or not.
        area += (edges[1:] - edges[:-1]) * 2 * half_width / res2
    return [
        (float(edges[i]), float(edges[i + 1]), float(known_area[i] / area[i]), float(conf_area[i] / area[i]))
        for i in range(n)
    ]


def cost_by_class_and_band(rec: DriveRecord, bands=((0.0, 6.0), (10.0, 18.0)), half_width: float = 3.0):
    """{class: [(mean cost, known cells) per band]}: the learned cost of each ground-truth class
    near (first band) and far ahead (the others), over the known cells of the corridor."""
    sums, counts = {}, {}
    for s in rec.snapshots:
        ahead, lat = _ahead_lateral(s)
        known = (np.abs(lat) <= half_width) & ~s.unknown & np.isfinite(s.cost)
        for b, (lo, hi) in enumerate(bands):
            sel = known & (ahead >= lo) & (ahead < hi)
            cls = s.classes[sel]
            cost = s.cost[sel]
            for c in np.unique(cls):
                m = cls == c
                key = (int(c), b)
                sums[key] = sums.get(key, 0.0) + float(cost[m].sum())
                counts[key] = counts.get(key, 0) + int(m.sum())
    out = {}
    for c in sorted({k[0] for k in sums}):
        out[c] = [
            (sums[(c, b)] / counts[(c, b)], counts[(c, b)]) if (c, b) in sums else (float("nan"), 0)
            for b in range(len(bands))
        ]
    return out


BOUNDARY_CRITERIA = ("half", "transition")


def boundary_offset(
    snapshot: Snapshot,
    axis: str,
    near_class: int,
    far_class: int,
    true_position: float,
    band: tuple,
    side_width: float = 1.5,
    criterion: str = "half",
):
    """Offset (m) of the predicted cost boundary from ``true_position``, and the contrast.

    The boundary is a straight line of constant ``axis`` (``"x"`` or ``"y"``) between ``near_class``
    (below ``true_position``) and ``far_class`` (above). Cells within ``band`` = (lo, hi) of the
    other coordinate are averaged into a profile along ``axis``; the two sides' plateaus are taken
    ``side_width`` metres beyond the 2 m patch's reach. The predicted boundary is, by ``criterion``:

    ``"half"``        where the profile crosses half-way between the plateaus: exact for a model
                      whose cost is linear in how much of the window each class covers;
    ``"transition"``  the middle of the transition, half-way between where the profile has
                      covered 10 % and 90 % of the step: a learned model's cost need not be linear
                      in that share (the proving-ground model's is convex: a window half on cobbles
                      costs about a quarter of the step, docs/costmap.md), which moves the
                      half-way crossing into the costlier side while the transition stays centred.
    """
    if criterion not in BOUNDARY_CRITERIA:
        raise ValueError(f"boundary_offset: criterion must be one of {BOUNDARY_CRITERIA}, got {criterion!r}")
    g = snapshot.geometry
    rr, cc = np.meshgrid(np.arange(g.rows), np.arange(g.cols), indexing="ij")
    x, y = g.position(rr, cc)
    along, other = (x, y) if axis == "x" else (y, x)
    sel = (other >= band[0]) & (other <= band[1]) & ~snapshot.unknown
    step = g.resolution
    bins = np.round(along[sel] / step).astype(int)
    vals = snapshot.cost[sel]
    keys = np.unique(bins)
    prof = np.array([vals[bins == k].mean() for k in keys])
    pos = keys * step
    reach = 1.0 + 2 * step  # half the patch: beyond it a patch sees one class only
    lo_side = (pos < true_position - reach) & (pos > true_position - reach - side_width)
    hi_side = (pos > true_position + reach) & (pos < true_position + reach + side_width)
    if lo_side.sum() < 3 or hi_side.sum() < 3:
        raise ValueError("boundary_offset: the known map does not cover both sides of the boundary")
    lo, hi = prof[lo_side].mean(), prof[hi_side].mean()
    win = (pos > true_position - reach - side_width) & (pos < true_position + reach + side_width)
    p = pos[win]

    def crossing(level):
        v = prof[win] - level
        flips = np.nonzero(np.diff(np.sign(v)))[0]
        if len(flips) == 0:
            raise ValueError("boundary_offset: the predicted cost does not cross between the two sides")
        k = flips[np.argmin(np.abs(p[flips] - true_position))]
        return p[k] + (0 - v[k]) * (p[k + 1] - p[k]) / (v[k + 1] - v[k])

    if criterion == "half":
        found = crossing(0.5 * (lo + hi))
    else:
        found = 0.5 * (crossing(lo + 0.1 * (hi - lo)) + crossing(lo + 0.9 * (hi - lo)))
    return float(found - true_position), float(hi - lo)


def speed_sweep(
    predictor,
    speeds=(3.0, 5.0, 7.0, 10.0),
    course: str = "speed_sweep",
    seed: int = 0,
    distance_m: float = 120.0,
    profile: str = "sim_atv",
    cost_statistics: dict | None = None,
):
    """The paper's speed table: drive the uniform trail at each speed and report, per speed, the
    predicted cost under the vehicle (the costmap at the robot's cell, at the current speed), the
    IMU cost felt (1 s windows, normalised with the stats stored in the model when there are any,
    else on the pooled sweep) and the costmap energy (mean cost over the known cells)."""
    from hdif.cost import CostStats

    rows, bandpowers = [], []
    for v in speeds:
        rec = drive_and_predict(
            course, predictor, seed=seed, duration_s=distance_m / v + 2.0, speed=v, predict_every_s=0.5
        )
        settled = [s for s in rec.snapshots if s.pose[3] > 0.9 * v]
        under, energy = [], []
        for s in settled:
            r, c, inside = s.geometry.index(s.pose[0], s.pose[1])
            if inside and not s.unknown[r, c]:
                under.append(float(s.cost[r, c]))
            known = ~s.unknown
            if known.any():
                energy.append(float(s.cost[known].mean()))
        prof = load_profile(profile)
        t_settle = settled[0].t if settled else rec.imu_t[-1]
        ends = np.arange(t_settle + prof.window_s, rec.imu_t[-1], 0.5)
        res = imu_window_costs(rec.imu_t, rec.imu_az, ends, prof, None)
        bandpowers.append(res.bandpower[res.valid])
        rows.append(
            {
                "speed": float(v),
                "pred_cost": float(np.mean(under)) if under else float("nan"),
                "energy": float(np.mean(energy)) if energy else float("nan"),
                "snapshots": len(settled),
            }
        )
    stats = (
        CostStats.from_dict(cost_statistics) if cost_statistics else fit_stats(np.concatenate(bandpowers), "percentile")
    )
    for row, bp in zip(rows, bandpowers):
        row["imu_cost"] = float(np.mean(stats.normalise(bp)))
        row["imu_bandpower"] = float(np.mean(bp))
    return rows


def compare_views(
    model,
    course: str = "proving_ground",
    robot: str = "atv",
    seed: int = 0,
    duration_s: float = 120.0,
    speed: float = 3.5,
    resolution: float = 0.05,
    far_view_speed: float = 3.5,
    far_view_horizon: float = 5.0,
    fill: FillConfig | None = None,
    edges=tuple(range(0, 21)),
    bands=((0.0, 6.0), (6.0, 10.0), (10.0, 18.0)),
) -> dict:
    """The same drive twice, with the paper's map (12 m, 4 m look-ahead, no fill) and with the far
    view (:func:`hdif.mapping.far_view_config` + ``fill``), through ``model`` (a
    :class:`hdif.infer.CostmapPredictor` factory: view_size -> predictor): known fraction and mean
    confidence per metre ahead, and mean cost per ground-truth class in ``bands`` of distance ahead."""
    from hdif.mapping import far_view_config
    from hdif.sim.terrain import CLASS_NAMES

    paper = LocalMapConfig(resolution=resolution)
    far, view = far_view_config(paper, far_view_speed, far_view_horizon)
    views = {"paper": (paper, None, None), "far": (far, fill, view)}
    out = {"bands": [list(b) for b in bands], "views": {}}
    for name, (mc, fl, vs) in views.items():
        predictor = model(vs)
        rec = drive_and_predict(
            course, predictor, robot=robot, seed=seed, duration_s=duration_s, speed=speed, map_config=mc, fill=fl
        )
        out["views"][name] = {
            "map": {"length_x": mc.length_x, "length_y": mc.length_y, "lookahead": mc.lookahead, "view": vs},
            "fill": None if fl is None else {"radius": fl.radius, "min_confidence": fl.min_confidence},
            "known_by_distance": known_by_distance(rec, edges),
            "cost_by_class": {CLASS_NAMES[c]: v for c, v in cost_by_class_and_band(rec, bands).items()},
            "snapshots": len(rec.snapshots),
        }
    return out


def print_view_comparison(result: dict) -> None:
    views = result["views"]
    print("known fraction of the cost (mean confidence) per metre ahead, corridor |lateral| <= 3 m")
    print(f"{'ahead (m)':>10} " + " ".join(f"{n:>14}" for n in views))
    for i, (lo, hi, _, _) in enumerate(next(iter(views.values()))["known_by_distance"]):
        cells = " ".join(
            f"{v['known_by_distance'][i][2]:6.2f} ({v['known_by_distance'][i][3]:4.2f})" for v in views.values()
        )
        print(f"{lo:4.0f}-{hi:<5.0f} {cells}")
    bands = result["bands"]
    print("mean cost per class and band of distance ahead (known cells; cells in thousands)")
    head = " ".join(f"{n} {lo:.0f}-{hi:.0f} m".rjust(17) for n in views for lo, hi in bands)
    print(f"{'class':<16} {head}")
    classes = sorted({c for v in views.values() for c in v["cost_by_class"]})
    for c in classes:
        vals = []
        for v in views.values():
            for b in range(len(bands)):
                m, n = v["cost_by_class"].get(c, [(float("nan"), 0)] * len(bands))[b]
                vals.append(f"{m:8.3f} ({n / 1e3:5.0f}k)" if n else f"{'-':>17}")
        print(f"{c:<16} {' '.join(vals)}")


def build_parser():
    import argparse

    ap = argparse.ArgumentParser(prog="hdif costmap-check", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "what",
        choices=("classes", "speed-sweep", "view"),
        help="classes: per-class predicted vs IMU cost and Spearman rho; speed-sweep: the paper's speed "
        "table; view: known fraction vs distance ahead and near/far cost per class, the paper's map "
        "against the far view",
    )
    ap.add_argument("--model", required=True, help="checkpoint (x, x.json or x.safetensors)")
    ap.add_argument("--method", default=None, choices=("dense", "patch"), help="default: dense for dense models")
    ap.add_argument("--course", default=None, help="classes: proving_ground; speed-sweep: speed_sweep")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--robot", default="atv", help="robot profile to drive (config/robots/NAME.yaml)")
    ap.add_argument("--profile", default=None, help="IMU cost profile (default sim_<robot>)")
    ap.add_argument("--duration", type=float, default=120.0, help="classes: simulated seconds to drive")
    ap.add_argument("--resolution", type=float, default=0.05, help="local map cell (the model's training data's)")
    ap.add_argument("--speed", type=float, default=3.5, help="classes, view: target speed of the drive (m/s)")
    ap.add_argument("--far-view-speed", type=float, default=3.5, help="view: the far map reaches this speed x horizon")
    ap.add_argument("--far-view-horizon", type=float, default=5.0, help="view: planning horizon (s)")
    ap.add_argument("--fill-radius", type=float, default=0.3, help="view: far view's sparse-cell fill radius (m)")
    ap.add_argument("--fill-min-confidence", type=float, default=0.01, help="view: least observed share to fill")
    ap.add_argument(
        "--fill-from",
        type=float,
        default=6.0,
        help="view: fill only cells at least this far ahead (m; -inf: everywhere)",
    )
    ap.add_argument(
        "--imu-stats",
        choices=("drive", "model"),
        default="drive",
        help="classes: normalise the IMU cost on this drive (drive), or with the model's cost statistics, "
        "the scale of its labels and so of its predictions (model)",
    )
    ap.add_argument("--json", default=None, help="write the result here too")
    return ap


def _check_classes(a, predictor, meta: dict) -> dict:
    """classes: per-class predicted cost (in view, under the robot, 4 m ahead) against the IMU's."""
    from hdif.cost import CostStats
    from hdif.sim.terrain import CLASS_NAMES

    stats = None
    if a.imu_stats == "model":
        if not meta.get("cost_statistics"):
            raise ValueError("--imu-stats model: the checkpoint carries no cost statistics")
        stats = CostStats.from_dict(meta["cost_statistics"])

    rec = drive_and_predict(
        a.course or "proving_ground",
        predictor,
        robot=a.robot,
        seed=a.seed,
        duration_s=a.duration,
        resolution=a.resolution,
        speed=a.speed,
    )
    rows, rho = class_cost_table(rec, profile=a.profile or f"sim_{a.robot}", stats=stats)
    near = {
        key: {CLASS_NAMES[c]: v[0] for c, v in predicted_cost_near_robot(rec, ahead_m=d).items()}
        for key, d in (("under_robot", 0.0), ("ahead_4m", 4.0))
    }
    print(f"{'class':<18} {'predicted':>9} {'under robot':>11} {'4 m ahead':>9} {'IMU':>7}")
    for name, p, i in rows:
        u, h = (near[k].get(name, float("nan")) for k in ("under_robot", "ahead_4m"))
        print(f"{name:<18} {p:9.3f} {u:11.3f} {h:9.3f} {i:7.3f}")
    print(
        "predicted: every known cell of the class in view; under robot / 4 m ahead: within 0.5 m "
        "of that point, classed by what is there"
    )
    print(f"Spearman rho (predicted vs IMU ranking): {rho:.2f}")
    return {"rows": rows, "spearman": rho, "imu_stats": a.imu_stats, **near}


def _check_view(a, model, method: str, trained) -> dict:
    """view: the paper's map against the far view (known fraction ahead, near/far cost per class)."""
    from hdif.infer import CostmapPredictor

    def factory(view_size):
        return CostmapPredictor(
            model, speeds=(3.0, 5.0, 7.0, 10.0), method=method, map_resolution=trained, view_size=view_size
        )

    result = compare_views(
        factory,
        a.course or "proving_ground",
        robot=a.robot,
        seed=a.seed,
        duration_s=a.duration,
        speed=a.speed,
        resolution=a.resolution,
        far_view_speed=a.far_view_speed,
        far_view_horizon=a.far_view_horizon,
        fill=FillConfig(a.fill_radius, a.fill_min_confidence, a.fill_from),
    )
    print_view_comparison(result)
    return result


def _check_speed_sweep(a, predictor, meta: dict) -> dict:
    """speed-sweep: the paper's speed table on one seed."""
    rows = speed_sweep(
        predictor, course=a.course or "speed_sweep", seed=a.seed, cost_statistics=meta.get("cost_statistics")
    )
    print(f"{'speed':>6} {'pred. cost':>10} {'IMU cost':>9} {'energy':>7}")
    for r in rows:
        print(f"{r['speed']:6.1f} {r['pred_cost']:10.3f} {r['imu_cost']:9.3f} {r['energy']:7.3f}")
    return {"rows": rows}


def main(argv=None) -> int:
    """``hdif costmap-check``: the online costmap against the proving ground's ground truth."""
    import json

    from hdif.infer import CostmapPredictor, check_map_resolution
    from hdif.learning.checkpoint import load_checkpoint, map_resolution

    ap = build_parser()
    a = ap.parse_args(argv)
    model, meta, _ = load_checkpoint(a.model)
    trained = map_resolution(meta, a.model)
    try:
        check_map_resolution(a.resolution, trained)
    except ValueError as e:
        ap.error(str(e))
    method = a.method or ("dense" if model.config["type"].startswith("dense") else "patch")
    predictor = CostmapPredictor(model, speeds=(3.0, 5.0, 7.0, 10.0), method=method, map_resolution=trained)
    if a.what == "classes":
        try:
            result = _check_classes(a, predictor, meta)
        except ValueError as e:
            ap.error(str(e))
    elif a.what == "view":
        result = _check_view(a, model, method, trained)
    else:
        result = _check_speed_sweep(a, predictor, meta)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0
