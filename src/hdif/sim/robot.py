"""Robot profiles (config/robots/<name>.yaml): kinematics, suspension, sensors and safety limits.

Every key of the YAML is checked against the schema below; unknown keys, missing keys and values
out of range fail fast naming the file and the key.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from hdif.config import config_dir
from hdif.geometry import matrix_to_quaternion, rpy_to_matrix
from hdif.strict_keys import reject_unknown_keys


def robot_dir() -> Path:
    """config/robots of the package (source tree or install share: hdif.config)."""
    return config_dir("robots")


# (key, (lo, hi)) per section; all values are floats unless listed in _INTS / _BOOLS.
_SCHEMA = {
    "kinematics": {
        "wheelbase_m": (0.3, 6.0),
        "track_m": (0.3, 4.0),
        "max_speed_mps": (0.5, 40.0),
        "max_reverse_mps": (0.0, 10.0),
        "max_steer_rad": (0.05, 1.2),
        "max_steer_rate_radps": (0.1, 10.0),
        "max_accel_mps2": (0.1, 20.0),
        "k_v": (0.05, 20.0),
        "k_steer": (0.1, 50.0),
        "length_m": (0.3, 8.0),
        "width_m": (0.3, 4.0),
        "rear_overhang_m": (0.0, 3.0),
        "slope_gain": (0.0, 1.0),
    },
    "suspension": {
        "sprung_mass_kg": (10.0, 10000.0),
        "pitch_inertia_kgm2": (1.0, 20000.0),
        "roll_inertia_kgm2": (1.0, 20000.0),
        "cg_from_rear_m": (0.0, 6.0),
        "cg_height_m": (0.05, 3.0),
        "spring_npm": (100.0, 1e6),
        "damper_nspm": (1.0, 1e5),
        "unsprung_mass_kg": (1.0, 500.0),
        "tyre_npm": (1000.0, 1e7),
        "tyre_contact_m": (0.0, 1.0),
    },
    "lidar": {
        "x": (-5, 5),
        "y": (-5, 5),
        "z": (0.0, 5.0),
        "roll_deg": (-30, 30),
        "pitch_deg": (-30, 30),
        "yaw_deg": (-180, 180),
        "rate_hz": (1.0, 40.0),
        "beams": (1, 256),
        "elev_min_deg": (-60, 0),
        "elev_max_deg": (-30, 60),
        "az_res_deg": (0.05, 5.0),
        "min_range_m": (0.0, 10.0),
        "max_range_m": (2.0, 200.0),
        "range_noise_m": (0.0, 1.0),
        "step0_m": (0.01, 1.0),
        "step_gain": (0.0, 0.2),
    },
    "camera": {
        "x": (-5, 5),
        "y": (-5, 5),
        "z": (0.0, 5.0),
        "roll_deg": (-30, 30),
        "pitch_deg": (-45, 45),
        "yaw_deg": (-180, 180),
        "hfov_deg": (10, 180),
        "vfov_deg": (10, 150),
    },
    "imu": {
        "x": (-5, 5),
        "y": (-5, 5),
        "z": (-2, 5),
        "rate_hz": (50.0, 400.0),
        "accel_noise_mps2": (0.0, 2.0),
        "gyro_noise_radps": (0.0, 1.0),
        "accel_bias_mps2": (0.0, 1.0),
        "gyro_bias_radps": (0.0, 0.5),
        "bias_walk_per_s": (0.0, 0.1),
    },
    "odometry": {
        "rate_hz": (1.0, 200.0),
        "drift_yaw_radps": (0.0, 0.1),
        "drift_scale": (0.0, 0.2),
    },
    "safety": {
        "waypoint_miss_m": (0.5, 50.0),
        "collision_horizon_s": (0.1, 5.0),
        "damage_cost": (0.05, 1.0),
        "damage_seconds": (0.5, 30.0),
        "cost_min": (0.0, 100.0),
        "cost_max": (0.01, 1000.0),
        "stuck_seconds": (1.0, 120.0),
    },
}
_INTS = {("lidar", "beams")}


class RobotError(ValueError):
    """A robot profile that cannot be loaded."""


@dataclass(frozen=True)
class Section:
    """One section of a robot profile; its keys read as attributes."""

    values: dict

    def __getattr__(self, k):
        try:
            return self.__dict__["values"][k]
        except KeyError:
            raise AttributeError(k) from None


@dataclass(frozen=True)
class RobotProfile:
    """A robot's kinematics, suspension, sensors and their mounts, from a validated YAML profile."""

    name: str
    description: str
    kinematics: Section
    suspension: Section
    lidar: Section
    camera: Section
    imu: Section
    odometry: Section
    safety: Section
    source: str = ""

    @staticmethod
    def load(name_or_path) -> RobotProfile:
        """A shipped profile by name, or a YAML file by path; RobotError if unknown or invalid."""
        s = str(name_or_path)
        if s.endswith((".yaml", ".yml")) or os.sep in s:
            path = Path(s)
        else:
            path = robot_dir() / f"{s}.yaml"
            if not path.is_file():
                known = sorted(p.stem for p in robot_dir().glob("*.yaml"))
                raise RobotError(f"unknown robot profile {s!r}; known: {', '.join(known)}")
        if not path.is_file():
            raise RobotError(f"robot profile not found: {path}")
        return RobotProfile.parse(path.read_text(), str(path))

    @staticmethod
    def parse(text: str, source: str = "<string>") -> RobotProfile:
        """A profile from YAML text, every key checked; RobotError naming the first problem."""
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise RobotError(f"robot profile {source}: malformed YAML: {e}") from None
        if not isinstance(doc, dict):
            raise RobotError(f"robot profile {source}: expected a mapping at the top level")
        allowed = {"name", "description"} | set(_SCHEMA)
        reject_unknown_keys(doc, allowed, f"robot profile {source}", RobotError)
        name = doc.get("name")
        if not isinstance(name, str) or not name:
            raise RobotError(f"robot profile {source}: name: expected a non-empty string")
        sections = {}
        for sec, keys in _SCHEMA.items():
            d = doc.get(sec)
            if not isinstance(d, dict):
                raise RobotError(f"robot profile {source}: missing section {sec!r}")
            reject_unknown_keys(d, keys, f"robot profile {source}: {sec}", RobotError)
            vals = {}
            for k, (lo, hi) in keys.items():
                if k not in d:
                    raise RobotError(f"robot profile {source}: {sec}.{k}: missing")
                v = d[k]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise RobotError(f"robot profile {source}: {sec}.{k}: expected a finite number, got {v!r}")
                if not lo <= v <= hi:
                    raise RobotError(f"robot profile {source}: {sec}.{k}: {v} outside [{lo}, {hi}]")
                if (sec, k) in _INTS:
                    if int(v) != v:
                        raise RobotError(f"robot profile {source}: {sec}.{k}: expected an integer, got {v!r}")
                    v = int(v)
                else:
                    v = float(v)
                vals[k] = v
            sections[sec] = Section(vals)
        if sections["lidar"].elev_max_deg <= sections["lidar"].elev_min_deg:
            raise RobotError(f"robot profile {source}: lidar.elev_max_deg must exceed elev_min_deg")
        if sections["safety"].cost_max <= sections["safety"].cost_min:
            raise RobotError(f"robot profile {source}: safety.cost_max must exceed cost_min")
        if sections["suspension"].cg_from_rear_m > sections["kinematics"].wheelbase_m:
            raise RobotError(f"robot profile {source}: suspension.cg_from_rear_m exceeds the wheelbase")
        return RobotProfile(name, str(doc.get("description", "")), source=source, **sections)

    # ---- frames ---------------------------------------------------------------------------------

    def mount(self, sensor: str):
        """(xyz, R) of a sensor frame in base_link."""
        s = getattr(self, sensor)
        rpy = [math.radians(getattr(s, k, 0.0)) for k in ("roll_deg", "pitch_deg", "yaw_deg")]
        return np.array([s.x, s.y, s.z]), rpy_to_matrix(*rpy)

    def static_transforms(self) -> list:
        """base_link -> sensor static transforms: (parent, child, xyz, quaternion xyzw)."""
        out = []
        for sensor, frame in (("lidar", "lidar"), ("camera", "camera"), ("imu", "imu_link")):
            xyz, R = self.mount(sensor)
            out.append(("base_link", frame, tuple(float(v) for v in xyz), matrix_to_quaternion(R)))
        return out
