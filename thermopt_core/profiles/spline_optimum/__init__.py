"""The numerical optimum of report §4.2: cubic-spline time law, SQP, analytic gradients.

    min_h  t_f = Σ h_i
    s.t.   ∫(AΓ² + Bq̇²) dt − (T_max − γ − T_amb)·t_f ≤ p          (eq. 35; eq. 6 with p)
           |q̇_j| ≤ v_j,  |Γ_j| ≤ Γ_j^peak  at knots and between them, λ̇ ≥ 0,
           optionally λ̈(0) = λ̈(t_f) = 0,

with Γ from the path dynamics (eq. 37). Modules, one concept each:

- :mod:`.knots` — knots at every joint reversal and path breakpoint, the others nested;
- :mod:`.coefficients` — m, c, g of eq. (37) per spline piece as polynomials in λ;
- :mod:`.problem` — the NLP on fixed knots: objective, constraints, analytic Jacobians;
- :mod:`.heat_terms` — the thermal rows' Jacobian and Gauss–Newton term;
- :mod:`.rows` — its points, the state at one h, the Jacobian row plans;
- :mod:`.checkpoints` — limit check points added where the limits bind;
- :mod:`.start` — the stretched bang-zero-bang start (§4.2.2), the stretch repair;
- :mod:`.solvers` — the own SQP with its working set, SciPy's and NLopt's SLSQP;
- :mod:`.verify` — the dense re-check by direct RNEA, the heat exact across reversals;
- :mod:`.solve` — :func:`spline_optimum`, which ties them together;
- :mod:`.refine` — :func:`spline_refined`, :func:`spline_refinements`: more knots from the
  optimum at fewer (nested refinement: t_f never increases).
"""

from .options import InfeasibleBudgetError, SolveStatus, SplineOptions, SplineResult
from .problem import SplineProblem
from .refine import spline_refined, spline_refinements
from .solve import spline_optimum
from .verify import dense_violation, exact_mean_squares

__all__ = [
    "InfeasibleBudgetError",
    "SolveStatus",
    "SplineOptions",
    "SplineProblem",
    "SplineResult",
    "dense_violation",
    "exact_mean_squares",
    "spline_optimum",
    "spline_refined",
    "spline_refinements",
]
