"""Global optimisation with the cell in the loop (report §3.3, §5, §6.3–6.4)."""

from .driver import InnerSolverSettings, PenaltyMethodResult, StopOptimisation, penalty_method
from .penalties import (
    STRATEGIES,
    AugmentedLagrangian,
    ConstraintStrategy,
    ExactL1Penalty,
    ExponentialPenalty,
    QuadraticPenalty,
    make_strategy,
)

__all__ = [
    "STRATEGIES",
    "AugmentedLagrangian",
    "ConstraintStrategy",
    "ExactL1Penalty",
    "ExponentialPenalty",
    "InnerSolverSettings",
    "PenaltyMethodResult",
    "QuadraticPenalty",
    "StopOptimisation",
    "make_strategy",
    "penalty_method",
]
