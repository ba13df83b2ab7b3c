"""Safety driver, scorer, offline driving, pictures and the run command on short courses."""

import csv
import io
import math

import numpy as np
import pytest

from hdif.sim import (
    DataCollectionPolicy,
    PurePursuit,
    RobotProfile,
    SafetyDriver,
    Simulator,
    World,
    drive,
    run_course,
    scores_csv,
    scores_table,
    terrain,
)
from hdif.sim.course import parse_course
from hdif.sim.plot import course_picture
from hdif.sim.robot import Section
from hdif.sim.run import main as run_main
from hdif.sim.safety import Intervention
from hdif.sim.sensors import ImuSample, LidarScan, Odometry
from hdif.sim.simulator import TruthState

ATV = RobotProfile.load("atv")


class Steady:
    """A controller that ignores the course: fixed speed and steering."""

    def __init__(self, speed, steer=0.0):
        self.speed, self.steer, self.done = speed, steer, False

    def command(self, odom):
        return self.speed, self.steer

    def relocalise(self):
        pass


def _world(text, **kw):
    return World(parse_course(text), tile_size_m=12.8, **kw)


STRAIGHT = """
name: s
background: concrete
features:
  - {type: circle, name: tree_spot, class: concrete, center: [60, 0], radius_m: 1}
route: {points: [[0, 0], [150, 0]]}
"""


def test_missed_waypoint_is_an_intervention_and_the_vehicle_is_put_back():
    w = _world(STRAIGHT)
    sim = Simulator(w, ATV, seed=0, lidar=False)
    safety = SafetyDriver(sim)
    # Drive 25 deg off the route: the 50 m waypoint is passed about 23 m away.
    sim.reset(0.0, 0.0, math.radians(25.0))
    ivs = [e for e in drive(sim, Steady(5.0), duration_s=20.0, safety=safety) if isinstance(e, Intervention)]
    assert ivs and ivs[0].reason == "waypoint_missed" and ivs[0].waypoint >= 1
    assert ivs[0].reset_x == pytest.approx(50.0) and ivs[0].reset_y == pytest.approx(0.0)
    assert safety.counts()["waypoint_missed"] == len(ivs)


def test_imminent_collision_stops_short_of_the_obstacle_and_the_run_goes_on():
    text = STRAIGHT + "scatter:\n  - {kind: rock, density_per_100m2: 40.0, within_features: [tree_spot]}\n"
    w = _world(text)
    assert np.any(
        np.isin(
            w.class_raster(__import__("hdif.grid", fromlist=["GridGeometry"]).GridGeometry(0.1, 40, 40, 60.0, 0.0)),
            [terrain.OBSTACLE_ID],
        )
    )
    sim = Simulator(w, ATV, seed=0, lidar=False)
    safety = SafetyDriver(sim)
    ctrl = PurePursuit(w.course.route, ATV, target_speed=4.0)
    events = list(drive(sim, ctrl, duration_s=80.0, safety=safety))
    ivs = [e for e in events if isinstance(e, Intervention)]
    assert any(iv.reason == "collision" for iv in ivs)
    assert {iv.what for iv in ivs if iv.reason == "collision"} == {"rock"}  # the driver names what it was
    # Caught before contact: the simulator never recorded a collision.
    assert sim.stats["collisions"] == 0
    assert safety.done or ctrl.done
    last = [e for e in events if isinstance(e, TruthState)][-1]
    assert last.x > 140.0


def test_sustained_rough_ride_is_a_damage_intervention():
    w = World.uniform("cobbles", seed=0, tile_size_m=12.8)
    vals = dict(ATV.safety.values, damage_cost=0.3, damage_seconds=2.0)
    d = {k: getattr(ATV, k) for k in ("kinematics", "suspension", "lidar", "camera", "imu", "odometry")}
    rob = type(ATV)(ATV.name, ATV.description, safety=Section(vals), **d)
    sim = Simulator(w, rob, seed=0, lidar=False)
    safety = SafetyDriver(sim, enable=("damage",))
    sim.reset(0.0, 0.0, 0.0, speed=9.0)
    ivs = [e for e in drive(sim, Steady(9.0), duration_s=8.0, safety=safety) if isinstance(e, Intervention)]
    assert ivs and ivs[0].reason == "damage" and ivs[0].t >= 2.0
    # The same drive on concrete is smooth: no intervention.
    sim2 = Simulator(World.uniform("concrete", seed=0, tile_size_m=12.8), rob, seed=0, lidar=False)
    sim2.reset(0.0, 0.0, 0.0, speed=9.0)
    s2 = SafetyDriver(sim2, enable=("damage",))
    assert not [e for e in drive(sim2, Steady(9.0), duration_s=8.0, safety=s2) if isinstance(e, Intervention)]


def test_stuck_vehicle_is_an_intervention():
    w = _world(STRAIGHT)
    sim = Simulator(w, ATV, seed=0, lidar=False)
    safety = SafetyDriver(sim, enable=("stuck",))
    ivs = [e for e in drive(sim, Steady(0.0), duration_s=20.0, safety=safety) if isinstance(e, Intervention)]
    assert ivs and ivs[0].reason == "stuck" and ivs[0].t == pytest.approx(ATV.safety.stuck_seconds, abs=0.1)


def test_short_course_runs_to_the_end_and_is_scored():
    run = run_course("grass_patch", robot="atv", controller="pure_pursuit", seed=1, lidar=False)
    s = run.score
    assert s.completed and s.interventions == 0
    assert 100.0 < s.distance_m < 115.0 and s.time_s > 25.0
    assert s.cte_straight_mean_m < 0.5  # pure pursuit on the straight route goes through the grass
    assert 0.0 <= s.roughness_cost_per_m <= 1.0 and s.mean_bandpower > 0
    rows = list(csv.DictReader(io.StringIO(scores_csv([s]))))
    assert len(rows) == 1 and rows[0]["course"] == "grass_patch" and int(rows[0]["interventions"]) == 0
    table = scores_table([s])
    assert "grass_patch" in table and "interventions" in table
    assert "roughness_cost_per_m" in s.table()


def test_offline_drive_yields_all_streams_in_time_order():
    w = World.from_course("speed_sweep")
    sim = Simulator(w, ATV, seed=0)
    ctrl = PurePursuit(w.course.route, ATV, target_speed=5.0)
    ev = list(drive(sim, ctrl, duration_s=3.0))
    kinds = {type(e) for e in ev}
    assert {ImuSample, Odometry, LidarScan, TruthState} <= kinds
    assert sum(isinstance(e, LidarScan) for e in ev) == 30
    with pytest.raises(ValueError, match="duration_s"):
        next(drive(sim, ctrl, duration_s=0.0))


def test_data_collection_policy_spans_speeds_and_terrains():
    w = World.from_course("proving_ground")
    sim = Simulator(w, ATV, seed=0, lidar=False)
    pol = DataCollectionPolicy(w.course.route, ATV, seed=3)
    speeds, classes = [], set()
    for e in drive(sim, pol, duration_s=70.0, safety=SafetyDriver(sim)):
        if isinstance(e, TruthState):
            speeds.append(e.speed)
            classes.add(e.class_name)
    speeds = np.asarray(speeds)
    assert speeds.max() > 6.0 and np.percentile(speeds, 10) < 4.0
    assert {"concrete", "smooth_dirt", "fine_gravel", "cobbles"} <= classes
    with pytest.raises(ValueError, match="v_min"):
        DataCollectionPolicy(w.course.route, ATV, v_min=5.0, v_max=1.0)


def test_course_picture_writes_a_png(tmp_path):
    w = World.from_course("concrete_loop")
    iv = Intervention(1.0, "collision", 10.0, -10.0, 12.0, -12.0, 0.0, 1)
    out = course_picture(
        w, tmp_path / "c.png", trajectories=[[(0, 0), (10, -10), (38, -36)]], interventions=[iv], max_cells=200
    )
    data = open(out, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10000


def test_run_command_prints_the_table_and_rejects_unknown_courses(tmp_path, capsys):
    assert (
        run_main(["--course", "concrete_loop", "--robot", "warthog", "--no-lidar", "--csv", str(tmp_path / "s.csv")])
        == 0
    )
    out = capsys.readouterr().out
    assert "interventions" in out and "concrete_loop" in out
    assert (tmp_path / "s.csv").read_text().startswith("course,")
    assert run_main(["--course", "bleu"]) == 2
    assert "unknown course 'bleu'" in capsys.readouterr().err


def test_a_stone_below_the_lethal_height_is_still_a_collision():
    """Stones (0.25-0.45 m) pass a 0.5 m lethal-height layer but not the vehicle: rigid, named."""
    text = STRAIGHT.replace("radius_m: 1", "radius_m: 2.5") + (
        "scatter:\n  - {kind: stone, density_per_100m2: 40.0, within_features: [tree_spot]}\n"
    )
    w = _world(text)
    tx = int(60.0 // w.tile_size)
    objs = [w.tile_objects(tx, ty) for ty in (-1, 0)]  # the spot straddles two tiles
    kind = np.concatenate([o.kind for o in objs])
    height = np.concatenate([o.height for o in objs])
    stones = kind == terrain.KIND_STONE
    assert stones.any() and np.all((height[stones] >= 0.25) & (height[stones] <= 0.45))
    sim = Simulator(w, ATV, seed=0, lidar=False)
    safety = SafetyDriver(sim)
    ctrl = PurePursuit(w.course.route, ATV, target_speed=4.0)
    ivs = [e for e in drive(sim, ctrl, duration_s=80.0, safety=safety) if isinstance(e, Intervention)]
    assert [iv.what for iv in ivs if iv.reason == "collision"][:1] == ["stone"]


def test_scoring_during_a_run_matches_scoring_once_at_the_end():
    """sim_node scores every simulated second; the route distances are extended, not recomputed."""
    from hdif.sim.scorer import Scorer

    w = _world(STRAIGHT)
    sim = Simulator(w, ATV, seed=0, lidar=False)
    during, once = Scorer(w.course, ATV), Scorer(w.course, ATV)
    sim.reset(0.0, 0.0, math.radians(10.0))
    for i, e in enumerate(drive(sim, Steady(4.0), duration_s=15.0)):
        during.observe([e])
        once.observe([e])
        if i % 500 == 0:
            during.result()
    a, b = during.result(), once.result()
    assert a.cte_route_mean_m > 0.5  # it drove off the route: the distances are not trivially 0
    assert a.row() == b.row()


def test_the_scorer_keeps_positions_in_16_bytes_each_and_scores_them_as_before():
    """The trajectory record grows with the run (the result file holds it): compact, same values."""
    import sys

    from hdif.sim.scorer import Scorer

    w = _world(STRAIGHT)
    sim = Simulator(w, ATV, seed=0, lidar=False)
    sc = Scorer(w.course, ATV)
    sim.reset(0.0, 0.0, math.radians(10.0))
    truth = []
    for e in drive(sim, Steady(4.0), duration_s=10.0):
        sc.observe([e])
        if isinstance(e, TruthState):
            truth.append((e.x, e.y))
    assert len(truth) > 400 and sc.positions == truth
    assert sys.getsizeof(sc._xy) < 20 * len(truth)  # 16 bytes each plus the array's slack
    s = sc.result()
    P = np.asarray(truth)
    u = (w.course.route[-1] - w.course.route[0]) / np.linalg.norm(w.course.route[-1] - w.course.route[0])
    rel = P - w.course.route[0]
    cte = np.abs(rel[:, 0] * u[1] - rel[:, 1] * u[0])
    assert s.cte_straight_mean_m == float(np.mean(cte)) and s.cte_straight_max_m == float(np.max(cte))
