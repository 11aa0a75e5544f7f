"""Bang-zero-bang (trapezoidal) profiles along a path, set like a Stäubli VAL3 motion descriptor.

A :class:`MotionDescriptor` gives accel, vel and decel in percent of the robot's nominal joint
limits (report §6.1: the nominal generator and the baseline). Along a path the time law is
trapezoidal in λ (triangular when the cruise vanishes), scaled so that no joint exceeds its
scaled velocity and acceleration limits anywhere on the path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InvalidInput
from ..path import JointPath
from ..robot import RobotModel
from .base import Profile, TimeLaw

__all__ = [
    "MotionDescriptor",
    "TrapezoidalTimeLaw",
    "bang_zero_bang",
    "nominal_acceleration",
    "HARDWARE_MAX_PERCENT",
]

# Nominal (100 %) joint accelerations of the Rx90B, rad/s². No public source [A]: chosen so
# that 100 % accel with the 6 kg part stays under the peak torques in the worst posture
# (docs/profiles.md).
_NOMINAL_ACCEL = np.array([8.0, 8.0, 10.0, 16.0, 16.0, 24.0])

# Upper bounds of the descriptor's percentages that the controller accepts (VAL3 takes more
# than 100 % acceleration; speed is capped at the joint limits).
HARDWARE_MAX_PERCENT = {"accel": 300.0, "vel": 100.0, "decel": 300.0}


def nominal_acceleration(robot: RobotModel) -> np.ndarray:
    """Nominal (100 %) joint accelerations, rad/s², shape (n,)."""
    if robot.n_joints != _NOMINAL_ACCEL.size:
        raise InvalidInput(f"nominal accelerations are defined for 6 joints, robot has {robot.n_joints}")
    return _NOMINAL_ACCEL.copy()


@dataclass(frozen=True)
class MotionDescriptor:
    """Accel, vel, decel in % of nominal joint limits (VAL3 ``mdesc``)."""

    accel: float = 100.0
    vel: float = 100.0
    decel: float = 100.0

    def __post_init__(self) -> None:
        for name in ("accel", "vel", "decel"):
            value = getattr(self, name)
            hi = HARDWARE_MAX_PERCENT[name]
            if not (math.isfinite(value) and 0 < value <= hi):
                raise InvalidInput(f"{name}: must be in (0, {hi:g}] % of nominal, got {value}")

    def as_array(self) -> np.ndarray:
        return np.array([self.accel, self.vel, self.decel])


class TrapezoidalTimeLaw(TimeLaw):
    """λ(t) with constant λ̈ = a, cruise λ̇ = v, constant λ̈ = −d; triangular when v is not reached."""

    def __init__(self, accel: float, vel: float, decel: float) -> None:
        if not all(math.isfinite(x) and x > 0 for x in (accel, vel, decel)):
            raise InvalidInput(f"accel, vel, decel must be > 0, got {accel}, {vel}, {decel}")
        if vel**2 * (1 / (2 * accel) + 1 / (2 * decel)) > 1.0:
            vel = math.sqrt(2.0 / (1 / accel + 1 / decel))
        self.accel, self.vel, self.decel = accel, vel, decel
        self.t1 = vel / accel
        self.t3 = vel / decel
        self.t2 = max(0.0, (1.0 - vel**2 / (2 * accel) - vel**2 / (2 * decel)) / vel)

    @property
    def duration(self) -> float:
        return self.t1 + self.t2 + self.t3

    @property
    def triangular(self) -> bool:
        return self.t2 == 0.0

    def scaled(self, k: float) -> TrapezoidalTimeLaw:
        """The same law run ``k`` times slower: λ(t / k)."""
        return TrapezoidalTimeLaw(self.accel / k**2, self.vel / k, self.decel / k**2)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        a, v, d = self.accel, self.vel, self.decel
        t1, t12 = self.t1, self.t1 + self.t2
        tf = self.duration
        acc_phase = t < t1
        dec_phase = t > t12
        lam = np.where(
            acc_phase,
            0.5 * a * t**2,
            np.where(dec_phase, 1.0 - 0.5 * d * (tf - t) ** 2, 0.5 * a * t1**2 + v * (t - t1)),
        )
        lam_dot = np.where(acc_phase, a * t, np.where(dec_phase, d * (tf - t), v))
        lam_ddot = np.where(acc_phase, a, np.where(dec_phase, -d, 0.0))
        return lam, lam_dot, lam_ddot


def bang_zero_bang(robot: RobotModel, path: JointPath, descriptor: MotionDescriptor | None = None) -> Profile:
    """The trapezoidal profile along ``path`` that respects ``descriptor``'s scaled joint limits.

    λ̇ ≤ v_j / |Q'_j| and |Q'_j| λ̈ + |Q''_j| λ̇² ≤ a_j for every joint on the whole path
    (exact for straight segments, conservative on curved ones).
    """
    desc = descriptor or MotionDescriptor()
    vmax = robot.velocity_limit * desc.vel / 100.0
    amax = nominal_acceleration(robot) * desc.accel / 100.0
    dmax = nominal_acceleration(robot) * desc.decel / 100.0
    d1, d2 = path.derivative_maxima()
    moving = d1 > 1e-12
    if not moving.any():
        raise InvalidInput("path: start and end coincide; a motion needs a displacement")
    lam_v = float(np.min(vmax[moving] / d1[moving]))

    def accel_bound(limit: np.ndarray, lam_v: float) -> float:
        room = limit - d2 * lam_v**2
        return float(np.min(room[moving] / d1[moving])) if np.all(room[moving] > 0) else 0.0

    # On curved paths the centripetal term |Q''|λ̇² uses up acceleration: cap the cruise so that at
    # least half of each joint's acceleration remains for λ̈ (a closed form, so the duration is a
    # continuous function of the descriptor — the optimisers need that).
    curved = moving & (d2 > 1e-12)
    if curved.any():
        half = np.minimum(amax, dmax)[curved] / 2
        lam_v = min(lam_v, float(np.min(np.sqrt(half / d2[curved]))))
    law = TrapezoidalTimeLaw(accel_bound(amax, lam_v), lam_v, accel_bound(dmax, lam_v))
    return Profile(law, path, robot, generator="bzb")
