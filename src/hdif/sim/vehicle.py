"""Vehicle model: the paper's kinematic bicycle with first-order actuator lag, plus vertical dynamics.

Planar motion (paper appendix, Alg. 1), reference point at the rear axle::

    x' = v cos(th)   y' = v sin(th)   th' = (1 - slip) v tan(delta) / L
    v' = K_v (v_des - v) - drag v - slope_gain g sin(pitch)     (clamped to +-max_accel)
    delta' = K_delta (delta_des - delta)                          (clamped to +-max_steer_rate)

with limits on v_des and delta_des; slip and drag come from the ground class under the vehicle.

Vertical motion: a linear 7-DOF full-car model (body heave z, pitch p, roll r; four unsprung wheel
masses on tyre springs), driven by the road height under each wheel and by the longitudinal and
lateral accelerations acting at the CG height (squat/dive and body roll). Road heights include the
hills, so slope pitch and heave come out of the same model. It is discretised exactly (zero-order
hold, matrix exponential) at the internal rate, so it is unconditionally stable.

Pitch follows ROS: positive pitch is nose down; positive roll lifts the left side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from hdif.geometry import wrap_angle

from .robot import RobotProfile

G = 9.80665


@dataclass
class PlanarState:
    """The planar vehicle's state: rear-axle position, heading, speed, steering angle."""

    x: float  # rear axle, world frame
    y: float
    yaw: float
    v: float
    steer: float


class Suspension:
    """Linear full-car model. State: [z, p, r, zu_fl, zu_fr, zu_rl, zu_rr] and their rates.

    Inputs: road heights under fl, fr, rl, rr; longitudinal and lateral acceleration; gravity (1).
    """

    def __init__(self, profile: RobotProfile, dt: float):
        s = profile.suspension
        k = profile.kinematics
        a = s.cg_from_rear_m
        lf, lr = k.wheelbase_m - a, a
        half = 0.5 * k.track_m
        # Corner positions relative to the CG: fl, fr, rl, rr.
        self.cx = np.array([lf, lf, -lr, -lr])
        self.cy = np.array([half, -half, half, -half])
        ms, Iy, Ix, mu = s.sprung_mass_kg, s.pitch_inertia_kgm2, s.roll_inertia_kgm2, s.unsprung_mass_kg
        ks, cs, kt = s.spring_npm, s.damper_nspm, s.tyre_npm
        h = s.cg_height_m
        # Body corner height: z_ci = z - cx_i p + cy_i r (small angles).
        Jc = np.stack([np.ones(4), -self.cx, self.cy], axis=1)  # (4, 3) corner Jacobian
        M = np.diag([ms, Iy, Ix])
        n = 7
        A = np.zeros((2 * n, 2 * n))
        B = np.zeros((2 * n, 7))
        A[:n, n:] = np.eye(n)
        Minv = np.linalg.inv(M)
        # Suspension forces F_i = ks (zu_i - zc_i) + cs (zu_i' - zc_i') act up on the body at corner i
        # and down on wheel i; generalised body force = Jc^T F.
        Kbb = -ks * Jc.T @ Jc
        Kbu = ks * Jc.T
        A[n : n + 3, 0:3] = Minv @ Kbb
        A[n : n + 3, 3:7] = Minv @ Kbu
        A[n : n + 3, n : n + 3] = Minv @ (-cs * Jc.T @ Jc)
        A[n : n + 3, n + 3 : n + 7] = Minv @ (cs * Jc.T)
        # Wheels: mu zu'' = -F_i + kt (zr_i - zu_i) - mu g
        A[n + 3 :, 0:3] = ks * Jc / mu
        A[n + 3 :, 3:7] = (-ks - kt) * np.eye(4) / mu
        A[n + 3 :, n : n + 3] = cs * Jc / mu
        A[n + 3 :, n + 3 :] = -cs * np.eye(4) / mu
        B[n + 3 :, 0:4] = kt * np.eye(4) / mu
        # Inertial loads at the CG height: accelerating pitches the nose up (negative pitch),
        # a left turn (a_y > 0) rolls the body outwards, i.e. lifts the left side (positive roll).
        B[n + 1, 4] = -ms * h / Iy
        B[n + 2, 5] = ms * h / Ix
        B[n, 6] = -G
        B[n + 3 :, 6] = -G
        self.A, self.B = A, B
        # Exact ZOH discretisation via the augmented matrix exponential.
        aug = np.zeros((2 * n + 7, 2 * n + 7))
        aug[: 2 * n, : 2 * n] = A * dt
        aug[: 2 * n, 2 * n :] = B * dt
        E = expm(aug)
        self.Ad = E[: 2 * n, : 2 * n]
        self.Bd = E[: 2 * n, 2 * n :]
        self.dt = dt
        self.x = np.zeros(2 * n)
        # Static sag on flat ground: body reference height = state z - z0.
        self.z0 = float(self.equilibrium(np.zeros(4))[0])

    def batch(self, n: int):
        """Precompute the n-step response so :meth:`run` advances n steps with one product:
        x_k = Ad^k x_0 + sum_{j<k} Ad^(k-1-j) Bd u_j, k = 1..n."""
        ns, nu = self.Ad.shape[0], self.Bd.shape[1]
        phi = np.zeros((n, ns, ns))
        gam = np.zeros((n, ns, n, nu))
        P = np.eye(ns)
        powers = [P]
        for k in range(1, n + 1):
            P = self.Ad @ P
            powers.append(P)
            phi[k - 1] = P
        for k in range(1, n + 1):
            for j in range(k):
                gam[k - 1, :, j, :] = powers[k - 1 - j] @ self.Bd
        self._n = n
        self._phi = phi.reshape(n * ns, ns)
        self._gam = gam.reshape(n * ns, n * nu)

    def run(self, U: np.ndarray):
        """Advance len(U) (= the batch size) steps with inputs U (n, 7): returns the states after
        each step (n, 14) and the body accelerations (z'', p'', r'') at them (n, 3)."""
        n = self._n
        X = (self._phi @ self.x + self._gam @ U.reshape(-1)).reshape(n, -1)
        self.x = X[-1].copy()
        acc = X @ self.A[7:10].T + U @ self.B[7:10].T
        return X, acc

    def equilibrium(self, road: np.ndarray) -> np.ndarray:
        """The resting state on the given wheel road heights."""
        u = np.concatenate([road, [0.0, 0.0, 1.0]])
        return -np.linalg.solve(self.A, self.B @ u)

    def reset(self, road: np.ndarray):
        """Put the body at rest on the given road heights."""
        self.x = self.equilibrium(np.asarray(road, dtype=np.float64))

    def step(self, road, ax, ay):
        """Advance one internal step; returns (z'' , p'', r'') of the body at the step's end."""
        u = np.array([road[0], road[1], road[2], road[3], ax, ay, 1.0])
        self.x = self.Ad @ self.x + self.Bd @ u
        acc = self.A[7:10] @ self.x + self.B[7:10] @ u
        return acc

    @property
    def heave(self) -> float:
        """Body height relative to its rest height on flat ground (m)."""
        return float(self.x[0] - self.z0)

    @property
    def pitch(self) -> float:
        """Body pitch (rad)."""
        return float(self.x[1])

    @property
    def roll(self) -> float:
        """Body roll (rad)."""
        return float(self.x[2])

    @property
    def rates(self):
        """(heave, pitch, roll) rates."""
        return float(self.x[7]), float(self.x[8]), float(self.x[9])


def clamp_command(speed, steer, profile: RobotProfile):
    """Clamp a command to the vehicle's limits. Returns (speed, steer, problems) where problems is a
    list of strings (empty when the command was valid); NaN speed means stop, NaN steer holds 0."""
    k = profile.kinematics
    problems = []
    if speed is None or not math.isfinite(speed):
        problems.append(f"speed {speed!r} is not finite: stopping")
        speed = 0.0
    elif speed > k.max_speed_mps or speed < -k.max_reverse_mps:
        problems.append(f"speed {speed:.3f} m/s outside [{-k.max_reverse_mps}, {k.max_speed_mps}]: clamped")
        speed = min(max(speed, -k.max_reverse_mps), k.max_speed_mps)
    if steer is None or not math.isfinite(steer):
        problems.append(f"steering {steer!r} is not finite: centred")
        steer = 0.0
    elif abs(steer) > k.max_steer_rad:
        problems.append(f"steering {steer:.3f} rad outside +-{k.max_steer_rad}: clamped")
        steer = min(max(steer, -k.max_steer_rad), k.max_steer_rad)
    return float(speed), float(steer), problems


def twist_to_steer(speed: float, yaw_rate: float, wheelbase: float) -> float:
    """Ackermann steering angle for a (speed, yaw rate) Twist: tan(delta) = L w / v."""
    if not (math.isfinite(speed) and math.isfinite(yaw_rate)):
        return float("nan")
    if abs(speed) < 1e-3:
        return 0.0
    return math.atan(wheelbase * yaw_rate / speed)


class Planar:
    """Kinematic bicycle with first-order lag; one call integrates one internal step (Euler)."""

    def __init__(self, profile: RobotProfile):
        k = profile.kinematics
        # Plain floats: this runs at the internal rate, attribute lookups on the profile add up.
        self.k_v, self.k_steer = k.k_v, k.k_steer
        self.max_acc, self.max_rate, self.max_steer = k.max_accel_mps2, k.max_steer_rate_radps, k.max_steer_rad
        self.slope_g = k.slope_gain * G
        self.L = k.wheelbase_m

    def step(self, s: PlanarState, v_des, steer_des, dt, drag, slip, pitch):
        """Advance the state one sub-step toward (v_des, steer_des); returns (longitudinal acceleration, yaw rate)."""
        v = s.v
        acc = self.k_v * (v_des - v) - drag * v + self.slope_g * math.sin(pitch)
        acc = min(max(acc, -2.0 * self.max_acc), self.max_acc)  # braking is stronger
        sd = self.k_steer * (steer_des - s.steer)
        sd = min(max(sd, -self.max_rate), self.max_rate)
        yaw_rate = (1.0 - slip) * v * math.tan(s.steer) / self.L
        s.x += v * math.cos(s.yaw) * dt
        s.y += v * math.sin(s.yaw) * dt
        yaw = s.yaw + yaw_rate * dt
        s.yaw = wrap_angle(yaw)
        v_new = v + acc * dt
        if v > 0 > v_new and v_des >= 0 or v < 0 < v_new and v_des <= 0:
            v_new = 0.0  # drag and braking stop the vehicle; they do not reverse it
        if v_des == 0.0 and abs(v_new) < 0.05:
            v_new = 0.0  # the brakes hold a stopped vehicle, on slopes too
        s.v = v_new
        s.steer = min(max(s.steer + sd * dt, -self.max_steer), self.max_steer)
        return acc, yaw_rate
