"""ROS-free simulated off-road proving ground (see docs/simulator.md).

from hdif.sim import World, RobotProfile, Simulator, SafetyDriver, PurePursuit, drive
world = World.from_course("blue", seed=0)
sim = Simulator(world, RobotProfile.load("atv"), seed=0)
for ev in drive(sim, PurePursuit(world.course.waypoints, sim.robot), duration_s=60, safety=SafetyDriver(sim)):
    ...
"""

from hdif.geometry import matrix_to_quaternion, rpy_to_matrix, rpy_to_quaternion

from .control import DataCollectionPolicy, PurePursuit
from .course import Course, CourseError, available_courses, load_course, parse_course
from .offline import CourseRun, drive, make_controller, run_course
from .robot import RobotError, RobotProfile
from .safety import Intervention, SafetyDriver
from .scorer import Score, Scorer, scores_csv, scores_table
from .sensors import ImuSample, LidarScan, Odometry
from .simulator import Collision, Simulator, TruthState
from .terrain import CLASS_NAMES, GROUND_CLASSES
from .world import World

__all__ = [
    "World",
    "Course",
    "CourseError",
    "load_course",
    "parse_course",
    "available_courses",
    "RobotProfile",
    "RobotError",
    "Simulator",
    "TruthState",
    "Collision",
    "ImuSample",
    "LidarScan",
    "Odometry",
    "SafetyDriver",
    "Intervention",
    "PurePursuit",
    "DataCollectionPolicy",
    "drive",
    "run_course",
    "CourseRun",
    "make_controller",
    "Scorer",
    "Score",
    "scores_csv",
    "scores_table",
    "CLASS_NAMES",
    "GROUND_CLASSES",
    "rpy_to_matrix",
    "rpy_to_quaternion",
    "matrix_to_quaternion",
]
