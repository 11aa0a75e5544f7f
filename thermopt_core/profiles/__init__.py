"""Motion profile generators along a fixed path (report §4): bang-zero-bang, the analytic
1-DOF optimum, the cubic-spline SQP optimum, and the per-motion sub-problem (eq. 6)."""

from .analytic import (
    AnalyticProfile,
    AnalyticTimeLaw,
    analytic_min_time,
    min_heat_profile,
    minimum_mean_heat_rate,
)
from .bang_zero_bang import (
    HARDWARE_MAX_PERCENT,
    MotionDescriptor,
    TrapezoidalTimeLaw,
    bang_zero_bang,
    nominal_acceleration,
)
from .base import Profile, ProfileSample, TimeLaw
from .spline import SplineTimeLaw
from .spline_optimum import (
    InfeasibleBudgetError,
    SolveStatus,
    SplineOptions,
    SplineProblem,
    SplineResult,
    dense_violation,
    exact_mean_squares,
    spline_optimum,
    spline_refined,
    spline_refinements,
)

__all__ = [
    "AnalyticProfile",
    "AnalyticTimeLaw",
    "analytic_min_time",
    "min_heat_profile",
    "minimum_mean_heat_rate",
    "HARDWARE_MAX_PERCENT",
    "InfeasibleBudgetError",
    "MotionDescriptor",
    "Profile",
    "ProfileSample",
    "SolveStatus",
    "SplineOptions",
    "SplineProblem",
    "SplineResult",
    "SplineTimeLaw",
    "TimeLaw",
    "TrapezoidalTimeLaw",
    "bang_zero_bang",
    "dense_violation",
    "exact_mean_squares",
    "nominal_acceleration",
    "spline_optimum",
    "spline_refined",
    "spline_refinements",
]
