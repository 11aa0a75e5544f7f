"""Dynamics along a fixed path (report eq. 37), computed with Pinocchio's RNEA.

For q = Q(λ), q̇ = Q'λ̇, q̈ = Q''λ̇² + Q'λ̈ (eqs. 30–32) the rigid-body torques are exactly

    Γ = m(λ) λ̈ + c(λ) λ̇² + g(λ) + H(Q'(λ) λ̇),

with m = M(Q) Q', c = M(Q) Q'' + N(Q, Q') Q', g = G(Q) and H the joint friction
(F_v q̇ + F_s sign q̇). The three coefficient arrays come from three batched RNEA calls:
m + g = RNEA(Q, 0, Q'), c + g = RNEA(Q, Q', Q''), g = RNEA(Q, 0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..robot.model import RobotModel
from .geometry import JointPath, PathSample

__all__ = ["PathCoefficients", "path_coefficients"]


@dataclass(frozen=True)
class PathCoefficients:
    """m, c, g of eq. (37) and the path's Q, Q', Q'' on a λ grid; every array is (N, n).

    ``viscous`` and ``coulomb`` (n,) are the friction of the robot they were computed for.
    """

    lam: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    m: np.ndarray
    c: np.ndarray
    g: np.ndarray
    viscous: np.ndarray
    coulomb: np.ndarray

    def joint_velocity(self, lam_dot: np.ndarray) -> np.ndarray:
        """q̇ = Q'(λ) λ̇ (eq. 31) for λ̇ of shape (N,), returns (N, n)."""
        return self.dq * np.asarray(lam_dot, dtype=float)[:, None]

    def joint_acceleration(self, lam_dot: np.ndarray, lam_ddot: np.ndarray) -> np.ndarray:
        """q̈ = Q'' λ̇² + Q' λ̈ (eq. 32), returns (N, n)."""
        ld = np.asarray(lam_dot, dtype=float)[:, None]
        ldd = np.asarray(lam_ddot, dtype=float)[:, None]
        return self.ddq * ld**2 + self.dq * ldd

    def torque(self, lam_dot: np.ndarray, lam_ddot: np.ndarray) -> np.ndarray:
        """Γ = m λ̈ + c λ̇² + g + H(Q' λ̇) (eq. 37) for a time law sampled on this grid, (N, n)."""
        ld = np.asarray(lam_dot, dtype=float)[:, None]
        ldd = np.asarray(lam_ddot, dtype=float)[:, None]
        qd = self.dq * ld
        return self.m * ldd + self.c * ld**2 + self.g + self.viscous * qd + self.coulomb * np.sign(qd)


def path_coefficients(
    robot: RobotModel, path: JointPath | PathSample, lam: np.ndarray | None = None
) -> PathCoefficients:
    """Coefficients of eq. (37) for ``robot`` along ``path`` at the λ of ``lam`` (N,)."""
    s = path if isinstance(path, PathSample) else path.sample(np.asarray(lam, dtype=float))
    zeros = np.zeros_like(s.q)
    g = robot.rnea(s.q, zeros, zeros)
    m = robot.rnea(s.q, zeros, s.dq) - g
    c = robot.rnea(s.q, s.dq, s.ddq) - g
    return PathCoefficients(s.lam, s.q, s.dq, s.ddq, m, c, g, robot.viscous, robot.coulomb)
