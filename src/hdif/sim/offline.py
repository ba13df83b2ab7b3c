"""Offline driving, no ROS: step a simulator under a controller and yield its event streams.

    for ev in drive(sim, controller, duration_s=60.0, safety=SafetyDriver(sim)):
        ...  # ImuSample, Odometry, LidarScan, TruthState, Collision, Intervention, in time order

This is what a bag writer consumes: it runs as fast as the CPU allows (no sleeping, no clock).
"""

from __future__ import annotations

from dataclasses import dataclass

from .control import DataCollectionPolicy, PurePursuit
from .robot import RobotProfile
from .safety import SafetyDriver
from .scorer import Score, Scorer
from .sensors import Odometry
from .simulator import Simulator
from .world import World

CONTROLLERS = ("pure_pursuit", "data_collection")


def drive(
    sim: Simulator,
    controller,
    duration_s: float | None = None,
    safety: SafetyDriver | None = None,
    stop_when_done: bool = True,
):
    """Yield events until ``duration_s`` simulated seconds pass or the controller/safety is done."""
    if duration_s is not None and not duration_s > 0:
        raise ValueError(f"drive: duration_s must be > 0, got {duration_s}")
    t_end = None if duration_s is None else sim.t + duration_s
    odom = sim.odometry_now()
    while t_end is None or sim.t < t_end - 1e-9:
        speed, steer = controller.command(odom)
        events = sim.step(speed, steer)
        for e in events:
            if isinstance(e, Odometry):
                odom = e
        if safety is not None:
            iv = safety.update(events)
            if iv is not None:
                events.append(iv)
                controller.relocalise()
                odom = sim.odometry_now()
        yield from events
        if stop_when_done and (getattr(controller, "done", False) or (safety is not None and safety.done)):
            return


def make_controller(name: str, sim: Simulator, target_speed: float = 3.5, seed: int = 0, path: str = "waypoints"):
    course = sim.world.course
    pts = {"waypoints": course.waypoints, "route": course.route}.get(path)
    if pts is None:
        raise ValueError(f"unknown path {path!r}; use 'waypoints' or 'route'")
    if name == "pure_pursuit":
        return PurePursuit(pts, sim.robot, target_speed=target_speed)
    if name == "data_collection":
        return DataCollectionPolicy(course.route, sim.robot, seed=seed)
    raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")


@dataclass
class CourseRun:
    score: Score
    trajectory: list  # [(x, y)]
    interventions: list
    sim: Simulator


def run_course(
    course,
    robot="atv",
    controller="pure_pursuit",
    seed: int | None = None,
    lidar: bool = True,
    target_speed: float = 3.5,
    max_time_s: float | None = None,
    path: str = "waypoints",
    on_events=None,
) -> CourseRun:
    """Drive a course to its end under a controller with the safety driver, and score it.
    ``seed=None`` uses the course's seed (for the world, the sensors and the data policy alike)."""
    world = course if isinstance(course, World) else World.from_course(course, seed=seed)
    seed = world.seed if seed is None else seed
    prof = robot if isinstance(robot, RobotProfile) else RobotProfile.load(robot)
    sim = Simulator(world, prof, seed=seed, lidar=lidar)
    ctrl = make_controller(controller, sim, target_speed=target_speed, seed=seed, path=path)
    safety = SafetyDriver(sim)
    scorer = Scorer(world.course, prof, controller=controller, seed=seed)
    if max_time_s is None:
        max_time_s = 4.0 * world.course.length / max(min(target_speed, 10.0), 0.5) + 120.0
    buf = []
    for ev in drive(sim, ctrl, duration_s=max_time_s, safety=safety):
        buf.append(ev)
        if len(buf) >= 64:
            scorer.observe(buf)
            if on_events is not None:
                on_events(buf)
            buf = []
    scorer.observe(buf)
    if on_events is not None and buf:
        on_events(buf)
    score = scorer.result(completed=safety.done or ctrl.done)
    return CourseRun(score, scorer.positions, safety.interventions, sim)
