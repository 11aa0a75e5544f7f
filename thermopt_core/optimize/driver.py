"""The derivative-free penalty method of report §5 on a black box ``evaluate(x) -> (f, c)``.

The inner minimiser is NLopt's NEWUOA by default, or its bounded variant NEWUOA_BOUND, or
BOBYQA, on the merit Φ of a :class:`ConstraintStrategy`; NLopt's COBYLA and SciPy's COBYQA take
the constraints themselves. NLopt's NEWUOA_BOUND stops early on simple problems (a 1e-5 error
where plain NEWUOA reaches 1e-8, docs/optimize.md), so ``newuoa`` runs plain NEWUOA with the box
enforced in the evaluation wrapper: the candidate is projected into the box and the merit
continued outside it by a quadratic term. Variables are scaled to the unit box so one
trust-region radius fits them all. Every evaluation is one cycle of the cell, so the driver
counts them, tracks the best feasible point itself (some solvers return their last point) and
never asks for a point outside the bounds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import nlopt
import numpy as np

from ..errors import InvalidInput
from .penalties import ConstraintStrategy

__all__ = ["InnerSolverSettings", "PenaltyMethodResult", "Evaluation", "StopOptimisation", "penalty_method"]

SolverName = Literal["newuoa", "newuoa-bound", "bobyqa", "cobyla", "cobyqa"]


class StopOptimisation(Exception):
    """Raised by ``evaluate`` (or the budget) to end the run; the best point so far is kept."""


@dataclass(frozen=True)
class InnerSolverSettings:
    """Inner minimiser: trust-region radii in the unit box, evaluations per inner minimisation."""

    solver: SolverName = "newuoa"
    rho_begin: float = 0.1
    rho_end: float = 1e-4
    max_inner_evals: int = 400
    # Each new inner minimisation starts with a smaller trust region: the point is already good.
    rho_shrink: float = 0.5


@dataclass(frozen=True)
class Evaluation:
    """One evaluation: the point, its cost and constraints, and the merit the solver saw."""

    x: np.ndarray
    f: float
    c: np.ndarray
    merit: float
    outer: int


@dataclass
class PenaltyMethodResult:
    x_best: np.ndarray | None  # best feasible point (None if none was feasible)
    f_best: float
    x_final: np.ndarray | None = None  # where the last inner minimisation ended
    evaluations: list[Evaluation] = field(default_factory=list)
    outer_iterations: int = 0
    stop_reason: str = ""


def _runnable_solver(name: str, n: int) -> str:
    """The solver run for ``n`` parameters: NLopt's NEWUOA needs at least two (one motion's
    two-level budget is one), so a single parameter goes to BOBYQA, its bounded sibling."""
    return "bobyqa" if n < 2 and name in ("newuoa", "newuoa-bound") else name


def _nlopt_algorithm(name: str) -> int:
    return {
        "newuoa": nlopt.LN_NEWUOA,
        "newuoa-bound": nlopt.LN_NEWUOA_BOUND,
        "bobyqa": nlopt.LN_BOBYQA,
        "cobyla": nlopt.LN_COBYLA,
    }[name]


# Outside the unit box the merit is continued by the value at the projection plus this
# multiple of the squared distance: smooth enough for NEWUOA's quadratic models, and no
# candidate outside the bounds ever reaches the cell.
_BOX_PENALTY = 1e3


def penalty_method(
    evaluate: Callable[[np.ndarray], tuple[float, np.ndarray]],
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    strategy: ConstraintStrategy,
    inner: InnerSolverSettings | None = None,
    max_evaluations: int = 1000,
    max_outer: int = 30,
    on_outer: Callable[[int, ConstraintStrategy], None] | None = None,
) -> PenaltyMethodResult:
    """Minimise f(x) subject to c(x) ≤ 0 within [lower, upper] by Tables 3/4 around an inner DFO solver."""
    inner = inner or InnerSolverSettings()
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    if np.any(upper <= lower):
        raise InvalidInput("bounds: every upper bound must exceed its lower bound")
    span = upper - lower
    result = PenaltyMethodResult(None, math.inf)
    cache: dict[bytes, tuple[float, np.ndarray]] = {}
    outer = 0

    def to_x(u: np.ndarray) -> np.ndarray:
        return lower + np.clip(u, 0.0, 1.0) * span

    def measure(u: np.ndarray) -> tuple[float, np.ndarray]:
        x = to_x(np.asarray(u, dtype=float))
        key = x.tobytes()
        if key not in cache:
            if len(result.evaluations) >= max_evaluations:
                raise StopOptimisation("evaluation budget used")
            f, c = evaluate(x)
            c = np.atleast_1d(np.asarray(c, dtype=float))
            cache.clear()  # a cell is noisy: only the solver's repeated queries of one point reuse it
            cache[key] = (float(f), c)
            result.evaluations.append(Evaluation(x, float(f), c, strategy.merit(f, c), outer))
            if np.all(c <= 0) and f < result.f_best:
                result.x_best, result.f_best = x.copy(), float(f)
        return cache[key]

    u = np.clip((np.asarray(x0, dtype=float) - lower) / span, 0.0, 1.0)
    rho = inner.rho_begin
    try:
        if inner.solver in ("cobyla", "cobyqa"):
            result.stop_reason = _native_constraints(measure, u, inner, max_evaluations)
            result.outer_iterations = 1
            return result
        restarting = False
        phi_before = math.inf
        while outer < max_outer:
            u = _inner_minimise(lambda v: strategy.merit(*measure(v)), u, inner, rho)
            f, c = measure(u)
            phi = strategy.merit(f, c)
            result.x_final = to_x(u)
            outer += 1
            result.outer_iterations = outer
            if on_outer is not None:
                on_outer(outer, strategy)
            if restarting and phi >= phi_before - 1e-12 * max(1.0, abs(phi_before)):
                result.stop_reason = (
                    "converged: the penalty parameters settled and a restart found nothing better"
                )
                break
            # Once the strategy's parameters settle, restart the inner solver from its end point
            # with a fresh quadratic model: on a narrow or kinked merit it can stop short.
            restarting = not strategy.update(c)
            phi_before = strategy.merit(f, c)
            rho = 0.1 * inner.rho_begin if restarting else max(10 * inner.rho_end, rho * inner.rho_shrink)
        else:
            result.stop_reason = "outer-iteration limit"
    except StopOptimisation as stop:
        result.stop_reason = str(stop)
    return result


def _inner_minimise(
    merit: Callable[[np.ndarray], float], u0: np.ndarray, inner: InnerSolverSettings, rho: float
):
    """One inner minimisation in the unit box; returns the best point it evaluated."""
    n = u0.size
    best = {"u": u0.copy(), "phi": math.inf}

    def fun(u: np.ndarray, grad: np.ndarray) -> float:
        inside = np.clip(u, 0.0, 1.0)
        phi = merit(inside)
        if phi < best["phi"]:
            best["u"], best["phi"] = inside.copy(), phi
        return phi + _BOX_PENALTY * float(np.sum((u - inside) ** 2))

    solver = _runnable_solver(inner.solver, n)
    opt = nlopt.opt(_nlopt_algorithm(solver), n)
    if solver != "newuoa":  # NLopt's plain NEWUOA takes no bounds: the box is in `fun`
        opt.set_lower_bounds(np.zeros(n))
        opt.set_upper_bounds(np.ones(n))
    opt.set_min_objective(fun)
    if solver == "newuoa":
        # NEWUOA's first model interpolates u0 ± rho·e_i. Where u0 lies within rho of a bound
        # (a limit-bound start: speeds at 100 %) a step shrunk to fit makes that coordinate's
        # two points all but equal to u0, so on a noisy cell the model learns nothing there and
        # the run crawls: the start moves rho inside instead, its outer points on the bound
        # (as BOBYQA places its own design).
        r = min(rho, 0.5)
        u0 = np.clip(u0, r, 1.0 - r)
        step = np.full(n, rho)
    else:
        # The bounded solvers take the box themselves; their initial step must fit inside it.
        room = np.minimum(u0, 1.0 - u0)
        step = np.where(room > 1e-9, np.minimum(rho, np.maximum(room, 1e-6)), rho)
    opt.set_initial_step(step)
    opt.set_xtol_abs(inner.rho_end)
    opt.set_maxeval(inner.max_inner_evals)
    try:
        opt.optimize(u0.copy())
    except (nlopt.RoundoffLimited, ValueError):
        pass  # the best point so far stands
    except RuntimeError as exc:
        # NLopt re-raises exceptions from the objective as RuntimeError on some builds.
        if "budget" in str(exc):
            raise StopOptimisation("evaluation budget used") from None
        raise
    return best["u"]


def _native_constraints(measure, u0: np.ndarray, inner: InnerSolverSettings, max_evaluations: int) -> str:
    """COBYLA (NLopt) or COBYQA (SciPy): the solver sees the constraints itself."""
    n = u0.size
    if inner.solver == "cobyla":
        opt = nlopt.opt(nlopt.LN_COBYLA, n)
        opt.set_lower_bounds(np.zeros(n))
        opt.set_upper_bounds(np.ones(n))
        opt.set_min_objective(lambda u, g: measure(u)[0])
        m = measure(u0)[1].size

        def cons(result: np.ndarray, u: np.ndarray, grad: np.ndarray) -> None:
            result[:] = measure(u)[1]

        opt.add_inequality_mconstraint(cons, np.zeros(m))
        opt.set_initial_step(np.full(n, inner.rho_begin))
        opt.set_xtol_abs(inner.rho_end)
        opt.set_maxeval(max_evaluations)
        try:
            opt.optimize(u0.copy())
        except (nlopt.RoundoffLimited, ValueError):
            return "COBYLA: round-off limited"
        return f"COBYLA: nlopt result {opt.last_optimize_result()}"
    from scipy.optimize import Bounds, NonlinearConstraint, minimize

    res = minimize(
        lambda u: measure(u)[0],
        u0,
        method="COBYQA",
        bounds=Bounds(np.zeros(n), np.ones(n)),
        constraints=[NonlinearConstraint(lambda u: measure(u)[1], -np.inf, 0.0)],
        options={
            "initial_tr_radius": inner.rho_begin,
            "final_tr_radius": inner.rho_end,
            "maxfev": max_evaluations,
        },
    )
    return f"COBYQA: {res.message}"
