"""What a spline solve takes and returns: options, status, result, the budget error."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from ...errors import InvalidInput, ThermoptError
from ..base import Profile


class SolveStatus(enum.Enum):
    """Outcome of a spline optimisation; ``.message`` reads well in a log."""

    OPTIMAL = "optimal"
    REPAIRED = "repaired"
    ITERATION_LIMIT = "iteration_limit"
    SOLVER_STOPPED = "solver_stopped"

    @property
    def message(self) -> str:
        return {
            "optimal": "converged: first-order optimality within tolerance, every constraint met unrepaired",
            "repaired": "the solver's result missed a constraint; time was stretched until it holds "
            "(SplineResult.stretch), so the profile is feasible but not optimal",
            "iteration_limit": "stopped at the iteration limit; the profile is feasible, maybe not optimal",
            "solver_stopped": "the SQP solver stopped early; the best feasible profile found is returned",
        }[self.value]


class InfeasibleBudgetError(ThermoptError, ValueError):
    """No duration of the motion meets the thermal budget; ``smallest_budget`` says what would."""

    def __init__(self, message: str, smallest_budget: np.ndarray | None = None) -> None:
        super().__init__(message)
        self.smallest_budget = smallest_budget


@dataclass(frozen=True)
class SplineOptions:
    """Settings of :func:`spline_optimum`."""

    knots: int = 30
    # A limit-bound optimum (no thermal row binding: time-optimal path tracking) rides a limit with
    # switches that 30 knots cannot follow (0.5–1.6 % above the 120-knot optimum on via paths): an
    # optimum is refined to this many knots, one nested step started from it, kept only if it is
    # optimal and faster (:mod:`.refine`; t_f never increases). Thermally bound optima too, so t_f
    # does not rise from 15 to 30 knots where a budget is barely met. 0 (or ≤ knots): off.
    limit_bound_knots: int = 120
    quadrature: Literal["gauss", "trapezoid"] = "gauss"
    # Gauss–Legendre nodes per piece; None: 6 on a straight path (heat to ~1e-15 relative at 30
    # knots, ~2e-10 at 8), 8 on a via path (its m, c, g vary more: ~1e-13 at 30 knots, ~2e-9 at 8)
    gauss_points: int | None = None
    limit_points_per_piece: int = 2  # evenly spaced limit checks between knots, besides the knots
    # limit checks per piece added, between solves, where the limits bind (each piece's worst
    # points on a fine scan) until no limit is exceeded between check points
    adaptive_points: int = 2
    # re-solves with added check points before a stretch repairs the rest (a law that runs back at
    # a rest end can need 5–8: each round confines its dip closer to the end)
    adapt_rounds: int = 8
    zero_end_acceleration: bool = False
    velocity_limits: bool = True
    torque_limits: bool = True
    limit_margin: float = 1e-3  # fraction of each velocity/torque limit kept free between check points
    solver: Literal["sqp", "scipy", "nlopt"] = "sqp"
    gradient: Literal["analytic", "finite-difference"] = "analytic"
    # "sqp": the QP-predicted decrease and the complementarity, relative to t_f; SLSQP: its
    # ftol on t_f relative to the start of each run (t_f to ~2e-7)
    tol: float = 1e-7
    max_iter: int = 300
    coefficient_grid: int = 401  # λ grid of the cubic interpolant of m, c, g (paths other than straight)
    verify_dt: float = 1e-3  # dense re-check of the result (s); 0 disables

    def __post_init__(self) -> None:
        counts = (
            "knots",
            "limit_bound_knots",
            "max_iter",
            "adaptive_points",
            "adapt_rounds",
            "limit_points_per_piece",
            "coefficient_grid",
        )
        for name in counts + (("gauss_points",) if self.gauss_points is not None else ()):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise InvalidInput(f"{name}: a whole number, got {value!r}")
        for name in ("limit_margin", "tol", "verify_dt"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise InvalidInput(f"{name}: a number, got {value!r}")
        if not 3 <= self.knots <= 400:
            raise InvalidInput(f"knots: between 3 and 400, got {self.knots}")
        if not (self.limit_bound_knots == 0 or 3 <= self.limit_bound_knots <= 400):
            raise InvalidInput(
                f"limit_bound_knots: 0 (off) or between 3 and 400, got {self.limit_bound_knots}"
            )
        if self.max_iter < 1 or self.adapt_rounds < 0:
            raise InvalidInput(
                f"max_iter: at least 1, adapt_rounds: at least 0, got {self.max_iter}, {self.adapt_rounds}"
            )
        # (a negative margin would let the planner's model pass each limit by that share)
        if not 0.0 <= self.limit_margin < 1.0:
            raise InvalidInput(f"limit_margin: in [0, 1), got {self.limit_margin}")
        for name in ("tol", "verify_dt"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise InvalidInput(
                    f"{name}: finite and at least 0 (verify_dt 0 disables the check), got {value}"
                )
        if self.coefficient_grid < 4:
            raise InvalidInput(f"coefficient_grid: at least 4 λ values, got {self.coefficient_grid}")
        if self.quadrature not in ("gauss", "trapezoid"):
            raise InvalidInput(f"quadrature: 'gauss' or 'trapezoid', got {self.quadrature!r}")
        if self.solver not in ("sqp", "scipy", "nlopt"):
            raise InvalidInput(f"solver: 'sqp', 'scipy' or 'nlopt', got {self.solver!r}")
        if self.gauss_points is not None and not 1 <= self.gauss_points <= 32:
            raise InvalidInput(f"gauss_points: between 1 and 32 (or None), got {self.gauss_points}")
        if self.limit_points_per_piece < 0 or self.adaptive_points < 0:
            raise InvalidInput("limit_points_per_piece, adaptive_points: at least 0")
        if self.limit_points_per_piece + self.adaptive_points < 1:
            raise InvalidInput("limit_points_per_piece + adaptive_points: at least 1 check point per piece")
        if self.gradient not in ("analytic", "finite-difference"):
            raise InvalidInput(f"gradient: 'analytic' or 'finite-difference', got {self.gradient!r}")


@dataclass
class SplineResult:
    """A solved motion: the profile and how the solver got there."""

    profile: Profile
    status: SolveStatus
    iterations: int
    evaluations: int
    initial_duration: float
    heat: np.ndarray  # K·s per point, T(M) of eq. (4), by the optimiser's quadrature
    resource: np.ndarray  # p of eq. (6), K·s per point
    stretch_after_verify: float = 1.0  # the dense re-check's stretch (part of ``stretch``)
    info: dict = field(default_factory=dict)
    stretch: float = 1.0  # total uniform time stretch applied after the solver (1: none)

    @property
    def duration(self) -> float:
        return self.profile.duration

    @property
    def repaired(self) -> bool:
        """Whether time was stretched after the solver to make the profile feasible."""
        return self.stretch != 1.0

    def counting(self, *others: SplineResult) -> SplineResult:
        """This result with the iterations, evaluations and SLSQP fallbacks of the solves ``others``
        added (a chain of solves reports all the work it did)."""
        self.info["slsqp_fallbacks"] = self.info.get("slsqp_fallbacks", 0) + sum(
            o.info.get("slsqp_fallbacks", 0) for o in others
        )
        return replace(
            self,
            iterations=self.iterations + sum(o.iterations for o in others),
            evaluations=self.evaluations + sum(o.evaluations for o in others),
        )
