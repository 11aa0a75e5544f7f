"""Time laws and profiles: what every profile generator returns (report §4.2.1).

A :class:`TimeLaw` is λ: [0, t_f] → [0, 1], vectorised over t (N,) in seconds. A
:class:`Profile` is a time law along a path for a robot: it gives λ, λ̇, λ̈ and, through the
path dynamics (eqs. 30–32, 37), q, q̇, q̈ (N, n) in rad, rad/s, rad/s² and Γ (N, n) in N·m.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, fields

import numpy as np

from ..path import JointPath, path_coefficients
from ..robot import RobotModel
from ..thermal import ThermalModel

# −λ̇·t_f below this is no motion back along the path but rest (the dense check of the spline
# optimum accepts a law to this tolerance, spline_optimum.verify); a sample there is read as rest
MONOTONE_TOL = 1e-6

__all__ = ["TimeLaw", "Profile", "ProfileSample"]


class TimeLaw(ABC):
    """λ(t) on [0, duration], λ(0) = 0, λ(duration) = 1; non-decreasing for a motion."""

    @property
    @abstractmethod
    def duration(self) -> float:
        """t_f (s)."""

    @abstractmethod
    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """λ, λ̇, λ̈ at times ``t`` (N,), clipped to [0, duration]; each (N,)."""

    def least_interior_rate(self) -> float:
        """The least λ̇ (1/s) inside the law's pieces, where samples on a grid could miss it; +inf
        for a law without interior minima (λ̇ monotone between its own nodes)."""
        return float("inf")

    def grid(self, dt: float) -> np.ndarray:
        """Uniform times from 0 to t_f inclusive with a step of at most ``dt`` (N,)."""
        n = max(1, int(np.ceil(self.duration / dt - 1e-9)))
        return np.linspace(0.0, self.duration, n + 1)


@dataclass(frozen=True)
class ProfileSample:
    """A profile sampled at times ``t`` (N,): λ, λ̇, λ̈ (N,) and q, q̇, q̈, Γ (N, n)."""

    t: np.ndarray
    lam: np.ndarray
    lam_dot: np.ndarray
    lam_ddot: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    torque: np.ndarray

    def head(self, n: int) -> ProfileSample:
        """The first ``n`` samples."""
        return ProfileSample(*(getattr(self, f.name)[:n] for f in fields(self)))


class Profile:
    """A time law along ``path`` for ``robot``; ``generator`` names what produced it.

    ``status`` is the solver's outcome for an optimised profile (``"optimal"``, ``"repaired"``,
    …; None for a closed-form one) and ``stretch`` the uniform time stretch applied after the
    solver (1: none), so that whoever executes or shows the profile can say how it was made.
    """

    def __init__(
        self,
        time_law: TimeLaw,
        path: JointPath,
        robot: RobotModel,
        generator: str,
        status: str | None = None,
        stretch: float = 1.0,
    ) -> None:
        self.time_law = time_law
        self.path = path
        self.robot = robot
        self.generator = generator
        self.status = status
        self.stretch = float(stretch)

    @property
    def duration(self) -> float:
        """t_f (s)."""
        return self.time_law.duration

    def sample(self, t: np.ndarray) -> ProfileSample:
        """Everything at times ``t`` (N,) — torques by the planner's robot model (eq. 37)."""
        t = np.asarray(t, dtype=float)
        lam, ld, ldd = self.time_law.evaluate(t)
        # At a rest end λ̇ is 0 up to rounding, of either sign (±1e-16), and a law the spline's
        # dense check accepts may dip below 0 by MONOTONE_TOL / t_f there. Friction at rest is
        # anywhere within ±F_s; the value continuous with the motion is F_s·sign(Q') (the spline's
        # own model, eq. 39). A λ̇ of +1e-12 gives it that sign through every consumer's sign(q̇)
        # (the cell's true dynamics among them), while a rounding sign or an exact 0 made a sample
        # at t = 0 or t_f jump by F_s or 2·F_s: a false "peak |Γ| above its limit", and heat.
        rest = MONOTONE_TOL / max(self.duration, 1e-9)
        ld = np.where((ld <= 1e-12) & (ld > -rest), 1e-12, ld)
        coef = path_coefficients(self.robot, self.path, np.clip(lam, 0.0, 1.0))
        return ProfileSample(
            t,
            lam,
            ld,
            ldd,
            coef.q,
            coef.joint_velocity(ld),
            coef.joint_acceleration(ld, ldd),
            coef.torque(ld, ldd),
        )

    def sample_grid(self, dt: float = 1e-3) -> ProfileSample:
        """Sampled every ``dt`` seconds from 0 to t_f inclusive."""
        return self.sample(self.time_law.grid(dt))

    def heat(self, thermal: ThermalModel, dt: float = 1e-3) -> np.ndarray:
        """T(M) = ∫(AΓ² + Bq̇²) dt (K·s) per point, on a ``dt`` grid (eq. 4), (m,)."""
        s = self.sample_grid(dt)
        return thermal.heat(s.t, s.torque, s.qd)

    def predicted_temperature(self, thermal: ThermalModel, dt: float = 1e-3) -> np.ndarray:
        """Stabilised temperature (°C) if this motion alone were repeated forever, (m,)."""
        s = self.sample_grid(dt)
        return thermal.predict_cycle(s.t, s.torque, s.qd)
