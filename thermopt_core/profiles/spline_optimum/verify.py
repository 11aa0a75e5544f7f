"""Dense re-check of a solved time law by direct RNEA, and the minimal stretch that passes it."""

from __future__ import annotations

import numpy as np

from ...path import JointPath
from ...robot import RobotModel
from ...thermal import ThermalModel
from ..spline import SplineTimeLaw

# Tolerances of the dense re-check. The limits are sampled values, exact up to rounding. The
# thermal integral of the check is a trapezoid sum on its own grid: at 1 ms it is ~1e-5 off
# (curvature of Γ², and sign(q̇) = 0 at the two rest samples), far less accurate than the
# optimiser's Gauss–Legendre rule, so it only guards against gross errors.
DENSE_LIMIT_TOL = 1e-9
DENSE_THERMAL_TOL = 1e-4


def dense_violation(
    robot: RobotModel,
    path: JointPath,
    thermal: ThermalModel | None,
    resource: np.ndarray,
    law: SplineTimeLaw,
    dt: float,
    velocity_limits: bool = True,
    torque_limits: bool = True,
) -> dict[str, float]:
    """Largest relative violation per constraint family on a ``dt`` grid, by direct RNEA (≤ 0: none)."""
    t = law.grid(dt)
    lam, ld, ldd = law.evaluate(t)
    s = path.sample(np.clip(lam, 0, 1))
    qd = s.dq * ld[:, None]
    # Γ = RNEA(q, q̇, q̈) + F_v q̇ + F_s sign(q̇): one RNEA pass, the torque of eq. (37) directly.
    qdd = s.ddq * (ld * ld)[:, None] + s.dq * ldd[:, None]
    tau = robot.rnea(s.q, qd, qdd) + robot.viscous * qd + robot.coulomb * np.sign(qd)
    out = {}
    if velocity_limits:
        out["velocity"] = float(np.max(np.abs(qd) / robot.velocity_limit - 1))
    if torque_limits:
        out["torque"] = float(np.max(np.abs(tau) / robot.peak_torque - 1))
    if thermal is not None:
        heat = thermal.heat(t, tau, qd)
        scale = thermal.budget_rate * law.duration
        out["thermal"] = float(np.max((heat - thermal.budget_rate * law.duration - resource) / scale))
    return out


def _dense_ok(violation: dict[str, float]) -> bool:
    return all(v <= (DENSE_THERMAL_TOL if k == "thermal" else DENSE_LIMIT_TOL) for k, v in violation.items())


def _rest_ends_flipped(knots: np.ndarray, h: np.ndarray) -> bool:
    """Whether λ̇ at t = 0 or t = t_f, zero by the spline's end conditions, comes out ≤ 0."""
    return bool(np.any(SplineTimeLaw(knots, h).end_rates() <= 0))


def _unflipped(knots: np.ndarray, h: np.ndarray, stretch: float) -> float:
    """``stretch``, nudged by at most ~1e-8 until the rest samples come out with λ̇ > 0."""
    for j in range(12):
        if not _rest_ends_flipped(knots, h * stretch):
            break
        stretch *= 1.0 + 1e-10 * (j + 1)
    return stretch


def _verify_and_stretch(robot, path, thermal, resource, knots, h, opt):
    """Re-check the result on a dense grid by direct RNEA; stretch time minimally if needed.

    The stretches tried are 1, 1 + 1e-5, 1 + 2e-5, 1 + 4e-5, …, less those too short to bring
    an excess joint velocity (∝ 1/stretch) under its limit. At the two rest samples λ̇ is zero
    only up to rounding, and a rounding error below zero turns sign(q̇), hence the Coulomb
    torque (≈ 10 % of the peak torque on the Rx90), against the motion the optimiser modelled
    there: such a check fails by chance. So each stretch is first nudged (by ≤ 1e-8) to one
    whose rest samples have λ̇ > 0, and a check that failed with flipped rest samples is
    repeated so nudged before a longer stretch is tried.
    """
    step = 1e-5
    # Nudged before the first check too: a check with flipped rest samples would fail by chance.
    stretch = _unflipped(knots, h, 1.0)
    for _ in range(30):
        law = SplineTimeLaw(knots, h * stretch)
        violation = dense_violation(
            robot, path, thermal, resource, law, opt.verify_dt, opt.velocity_limits, opt.torque_limits
        )
        if _dense_ok(violation):
            return h * stretch, stretch
        if _rest_ends_flipped(knots, h * stretch):
            nudged = _unflipped(knots, h, stretch)
            if nudged != stretch:
                stretch = nudged
                continue
        need = stretch * (1.0 + max(violation.get("velocity", 0.0), 0.0))
        while 1.0 + step < need and step < 2**29 * 1e-5:
            step *= 2
        stretch = _unflipped(knots, h, 1.0 + step)
        step *= 2
    raise RuntimeError(f"the optimised profile violates its constraints on the dense check grid: {violation}")
