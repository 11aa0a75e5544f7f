"""Seeded random motions for tests and benchmarks: configurations inside the joint ranges,
straight and via-point paths, payloads, and resources that make the thermal constraint bind
or not (report eq. 6).

Nothing here is tuned to a built-in task: configurations are uniform in each joint's range
(shrunk by ``margin`` of the range so a via-point spline's overshoot stays inside), via points
uniform too, payloads 0 / 3 / 6 kg at a flange offset. The resource that makes the thermal
constraint *active* is the nominal bang-zero-bang motion's own heat excess: that motion meets
the limits, so the budget is achievable, while the limit-bound optimum (faster, hotter per
second) exceeds it. The *inactive* resource bounds any motion's heat: (A Γ_peak² + B v_max²)·t
over the nominal duration t, which no feasible motion shorter than the nominal can reach.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..errors import InvalidInput
from ..robot.model import RobotModel
from ..robot.parameters import Payload
from .geometry import JointPath, LinearPath, ViaPointPath, check_path_limits

__all__ = ["GeneratedMotion", "random_motion", "random_motions", "thermal_resource"]

PAYLOADS_KG = (0.0, 3.0, 6.0)


@dataclass(frozen=True)
class GeneratedMotion:
    """One generated motion: ``points`` (K, n) rad, K = 2 for a straight path."""

    label: str
    points: np.ndarray
    payload_kg: float
    thermal: Literal["active", "inactive"]

    @property
    def path(self) -> JointPath:
        if self.points.shape[0] == 2:
            return LinearPath(self.points[0], self.points[1])
        return ViaPointPath(self.points)

    @property
    def n_via(self) -> int:
        """Via points between the two ends (0 for a straight path)."""
        return self.points.shape[0] - 2

    def robot(self, base: RobotModel) -> RobotModel:
        """``base`` carrying this motion's payload (a point mass 5 cm along the flange z axis)."""
        if self.payload_kg == 0.0:
            return base
        return base.with_payload(Payload(mass=self.payload_kg, com=(0.0, 0.0, 0.05)))


def _configuration(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return rng.uniform(lo, hi)


def random_motion(
    robot: RobotModel,
    rng: np.random.Generator,
    n_via: int,
    payload_kg: float,
    thermal: Literal["active", "inactive"],
    label: str = "motion",
    margin: float = 0.1,
    min_chord: float = 0.3,
) -> GeneratedMotion:
    """A motion through ``n_via`` random via points (0: straight), every point inside the ranges.

    Consecutive points are at least ``min_chord`` rad apart (joint-space norm); a via path whose
    spline leaves the joint ranges is drawn again.
    """
    if n_via < 0:
        raise InvalidInput(f"n_via: at least 0, got {n_via}")
    span = robot.upper - robot.lower
    lo, hi = robot.lower + margin * span, robot.upper - margin * span
    for _ in range(1000):
        pts = [_configuration(rng, lo, hi)]
        while len(pts) < n_via + 2:
            q = _configuration(rng, lo, hi)
            if np.linalg.norm(q - pts[-1]) >= min_chord:
                pts.append(q)
        motion = GeneratedMotion(label, np.array(pts), float(payload_kg), thermal)
        try:
            check_path_limits(robot, motion.path)
        except ValueError:
            continue
        return motion
    raise RuntimeError("no via path inside the joint ranges after 1000 draws")  # pragma: no cover


def random_motions(
    robot: RobotModel, count: int, seed: int, via_fraction: float = 0.4, max_via: int = 4
) -> list[GeneratedMotion]:
    """``count`` motions from ``seed``: about ``via_fraction`` of them through 2…``max_via`` via
    points, payloads cycling 0 / 3 / 6 kg, the thermal constraint active on every other one."""
    rng = np.random.default_rng(seed)
    n_via_count = round(via_fraction * count)
    kinds = [True] * n_via_count + [False] * (count - n_via_count)
    rng.shuffle(kinds)
    out = []
    for i, via in enumerate(kinds):
        n_via = int(rng.integers(2, max_via + 1)) if via else 0
        payload = PAYLOADS_KG[i % len(PAYLOADS_KG)]
        thermal = "active" if (i // len(PAYLOADS_KG)) % 2 == 0 else "inactive"
        label = f"gen{seed}-{i:02d}-{'via' + str(n_via) if n_via else 'straight'}-{payload:g}kg-{thermal}"
        out.append(random_motion(robot, rng, n_via, payload, thermal, label))
    return out


def thermal_resource(robot: RobotModel, motion: GeneratedMotion, thermal_model) -> np.ndarray:
    """p of eq. (6) (K·s per thermal point) that makes the motion's thermal constraint active or not.

    Active: the nominal bang-zero-bang motion's excess T(M) − budget·t (achievable, and exceeded
    by the limit-bound optimum). Inactive: (A Γ_peak² + B v_max²)·t_nominal, more than any motion
    within the limits and no longer than the nominal can heat.
    """
    from ..profiles.bang_zero_bang import MotionDescriptor, bang_zero_bang  # profiles build on path

    bzb = bang_zero_bang(robot, motion.path, MotionDescriptor())
    t_nom = bzb.duration
    if motion.thermal == "inactive":
        return (thermal_model.A @ robot.peak_torque**2 + thermal_model.B @ robot.velocity_limit**2) * t_nom
    heat = bzb.heat(thermal_model, dt=1e-4)
    return heat - thermal_model.budget_rate * t_nom
