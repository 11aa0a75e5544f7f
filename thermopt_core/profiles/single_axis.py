"""The analytic optimum of §4.1 applied to a motion of the robot that moves one joint only.

Such a motion (the report's ``simple`` task: axis 1 in flat configuration) has the dynamics of
eq. (8) on that joint when its inertia is constant along the path and gravity and the
centrifugal terms vanish on it. Each thermal point i gives the 1-DOF constants a = A_ij,
b = B_ij and c_i = T_amb,i + γ_i + Σ_{k≠j} A_ik g_k² (the other joints hold their gravity
torque); the motion is as fast as the most restrictive point allows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ThermoptError
from ..path import JointPath, path_coefficients
from ..robot import RobotModel
from ..thermal import ThermalModel
from .analytic import AnalyticProfile, analytic_min_time
from .base import Profile

__all__ = ["SingleAxisMotion", "single_axis_optimum", "NotSingleAxisError"]


class NotSingleAxisError(ThermoptError, ValueError):
    """The motion moves several joints, or its one joint's dynamics are not those of eq. (8)."""


@dataclass(frozen=True)
class SingleAxisMotion:
    """The analytic optimum of a single-axis motion: the 1-DOF profile, its joint and binding point."""

    profile: Profile
    axis_profile: AnalyticProfile
    joint: int
    binding_point: str


def single_axis_optimum(robot: RobotModel, path: JointPath, thermal: ThermalModel) -> SingleAxisMotion:
    """t_f of eq. (10) for the joint ``path`` moves, against every thermal point; the slowest wins."""
    delta = path.end - path.start
    moving = np.flatnonzero(np.abs(delta) > 1e-12)
    if moving.size != 1:
        raise NotSingleAxisError(
            f"the analytic generator needs a motion of one joint; this one moves joints "
            f"{', '.join(str(j + 1) for j in moving)}"
        )
    j = int(moving[0])
    lam = np.linspace(0.0, 1.0, 21)
    s = path.sample(lam)
    if np.any(np.abs(s.dq[:, [k for k in range(robot.n_joints) if k != j]]) > 1e-12) or np.any(s.ddq):
        raise NotSingleAxisError("the analytic generator needs a straight joint-space motion")
    coef = path_coefficients(robot, path, lam)
    inertia = coef.m[:, j] / delta[j]
    scale = max(abs(inertia).max(), 1.0)
    if (
        np.ptp(inertia) > 1e-9 * scale
        or np.abs(coef.g[:, j]).max() > 1e-9 * scale
        or np.abs(coef.c[:, j]).max() > 1e-9 * scale
    ):
        raise NotSingleAxisError(
            f"joint_{j + 1}'s inertia, gravity or centrifugal torque varies along this motion; "
            "eq. (8) does not hold (the report's case is axis 1 in flat configuration)"
        )
    hold = coef.g[0] ** 2
    hold[j] = 0.0
    best: tuple[float, AnalyticProfile, str] | None = None
    for i, name in enumerate(thermal.point_names):
        a, b = thermal.A[i, j], thermal.B[i, j]
        if a <= 0 or b <= 0:
            continue  # this point does not feel the joint
        c = thermal.t_amb_c[i] + thermal.gamma[i] + float(thermal.A[i] @ hold)
        prof = analytic_min_time(
            float(inertia[0]),
            robot.viscous[j],
            robot.coulomb[j],
            a,
            b,
            c,
            thermal.t_max_c[i],
            float(path.start[j]),
            float(path.end[j]),
        )
        if best is None or prof.t_f > best[0]:
            best = (prof.t_f, prof, name)
    if best is None:
        raise NotSingleAxisError(f"no thermal point depends on joint_{j + 1}'s torque and velocity")
    _, axis, point = best
    return SingleAxisMotion(Profile(axis.as_time_law(), path, robot, "analytic"), axis, j, point)
