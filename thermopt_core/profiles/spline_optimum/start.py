"""The first iterate (§4.2.2): bang-zero-bang shape stretched until feasible; the stretch repair."""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize_scalar

from ...path import JointPath
from ...robot import RobotModel
from .knots import knot_placement
from .options import InfeasibleBudgetError
from .problem import SplineProblem, _State
from .scaling import _feasible_scales, _limit_speedups


def _initial_shape(robot: RobotModel, path: JointPath, n_knots: int) -> tuple[np.ndarray, np.ndarray]:
    """Knots Λ (:func:`.knots.knot_placement`) and the nominal bang-zero-bang intervals between them."""
    return knot_placement(robot, path, n_knots)


# The dichotomy on the time scale runs on the closed form c(k) of .scaling (one
# evaluation of the problem for the whole search), down to this relative width.
_STRETCH_REL_TOL = 1e-3


def _dichotomy(ok, rel_tol: float) -> tuple[float | None, float | None]:
    """(lo, hi) around the smallest feasible time scale: ``ok(hi)`` and not ``ok(lo)`` (§4.2.2)."""
    lo, hi = None, None
    k = 1.0
    if ok(k):
        hi = k
        for _ in range(60):
            k /= 2
            if not ok(k):
                lo = k
                break
            hi = k
    else:
        lo = k
        for _ in range(45):
            k *= 2
            if ok(k):
                hi = k
                break
            lo = k
    if hi is None or lo is None:
        return lo, hi
    while hi / lo > 1 + rel_tol:
        mid = math.sqrt(lo * hi)
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return lo, hi


def _scale_search(ok, rel_tol: float) -> tuple[float | None, float | None]:
    """(lo, hi) around the smallest feasible time scale, like :func:`_dichotomy`, on batches.

    ``ok`` takes an array of scales (a bool per scale): the powers of two that :func:`_dichotomy` would try
    in turn are evaluated at once (eight at a time), and its bisection is replaced by geometric
    grids of 32 points in the bracket until it is narrower than ``rel_tol``.
    """
    lo = hi = None
    if ok(1.0):
        hi = 1.0
        for start in range(1, 61, 8):
            ks = 2.0 ** -np.arange(start, min(start + 8, 61))
            bad = np.flatnonzero(~ok(ks))
            if bad.size:
                lo = float(ks[bad[0]])
                hi = 2 * lo
                break
            hi = float(ks[-1])
    else:
        lo = 1.0
        for start in range(1, 46, 8):
            ks = 2.0 ** np.arange(start, min(start + 8, 46))
            good = np.flatnonzero(ok(ks))
            if good.size:
                hi = float(ks[good[0]])
                lo = hi / 2
                break
            lo = float(ks[-1])
    if hi is None or lo is None:
        return lo, hi
    while hi / lo > 1 + rel_tol:
        ks = lo * (hi / lo) ** (np.arange(1, 32) / 32)
        good = np.flatnonzero(ok(ks))
        if good.size:
            hi = float(ks[good[0]])
            if good[0] > 0:
                lo = float(ks[good[0] - 1])
        else:
            lo = float(ks[-1])
    return lo, hi


def _stretch_until_feasible(problem: SplineProblem, h0: np.ndarray) -> tuple[np.ndarray, int]:
    """Dichotomy of §4.2.2 on the time scale k: the shortest k·h0 that satisfies every constraint."""
    h, _, evals = _stretched(problem, problem._state(h0))
    return h, evals + 1


def _stretched(problem: SplineProblem, state: _State) -> tuple[np.ndarray, _State, int]:
    """:func:`_stretch_until_feasible` of the intervals of ``state`` (evaluated there): the
    shortest feasible k·h, the problem's state there and the evaluations it took."""
    h0 = state.h
    _, hi = _scale_search(_feasible_scales(problem, state), _STRETCH_REL_TOL)
    evals = 0
    if hi is not None:
        # The closed form is exact up to rounding: confirm on the problem itself.
        for _ in range(4):
            evals += 1
            s = problem._state(hi * h0)
            if np.all(s.con >= 0):
                return s.h, s, evals
            hi *= 1 + 1e-9

        def direct(k: float) -> bool:  # pragma: no cover - rounding never disagrees this much
            nonlocal evals
            evals += 1
            return problem.feasible(k * h0)

        _, hi = _dichotomy(direct, 1e-3)  # pragma: no cover
        if hi is not None:  # pragma: no cover
            return hi * h0, problem._state(hi * h0), evals + 1
    if problem.thermal is None:
        raise InfeasibleBudgetError("no duration satisfies the velocity and torque limits along this path")
    # The closed-form scale search can miss a narrow feasible interval of scales (a budget met
    # only near the stretch of least heat): the stretch of least excess decides.
    k_best = _least_excess_scale(problem, h0)
    for k in (k_best, k_best * (1 + 1e-9), k_best * (1 - 1e-9)):
        s = problem._state(k * h0)
        evals += 1
        if np.all(s.con >= 0):
            return s.h, s, evals
    _raise_infeasible(problem, h0, k_best)
    raise AssertionError("unreachable")  # pragma: no cover - _raise_infeasible raises


# Passes of :func:`_equalised_start`, the exponent of each piece's own relative speed-up applied
# per pass, and the bound on one pass's change of an interval (factor).
_EQUALISE_PASSES = 6
_EQUALISE_DAMPING = 0.5
_EQUALISE_MAX_CHANGE = 2.0


def _equalised_start(problem: SplineProblem, state: _State) -> _State | None:
    """A limit-bound start closer to the time-optimal shape: from the uniformly stretched h, each
    piece sped up towards its own limits (a fraction :data:`_EQUALISE_DAMPING` of its log
    relative speed-up :func:`_limit_speedups` per pass), then the whole motion scaled so that
    its limit rows bind again; the shortest such h of :data:`_EQUALISE_PASSES` passes (h itself
    if none is shorter; None then). Time-optimal path tracking rides a limit almost everywhere (see
    :func:`.solvers._initial_working_set`); the uniform stretch rides one at a single point.
    The result satisfies the velocity and torque rows (to rounding) and keeps λ̇ > 0 inside;
    the caller stretches it until every constraint holds. One evaluation per pass (at the limit
    points only), from the state at h, and a full one of the best pass: its state is returned
    (at intervals that its uniform scale k turns into the result, so that the caller's stretch
    needs no evaluation of its own)."""
    h_cur, best, best_sum = state.h, None, float(state.h.sum())
    u = _limit_speedups(problem, state)
    for _ in range(_EQUALISE_PASSES):
        if not np.all(np.isfinite(u)) or u.min() <= 0:
            break
        step = np.clip(u / u.min(), 1.0 / _EQUALISE_MAX_CHANGE, _EQUALISE_MAX_CHANGE)
        trial = h_cur / step**_EQUALISE_DAMPING
        s = problem._limit_state(trial)  # the limit points suffice here
        if np.any(s.ld[problem._inner_idx] <= 0):
            break
        u = _limit_speedups(problem, s)
        if not np.all(np.isfinite(u)) or u.min() <= 0:
            break
        h_cur = trial / u.min()  # the limit rows bind again ...
        u = u / u.min()  # ... and their speed-ups scale with it
        if h_cur.sum() < best_sum:
            best, best_sum = trial, float(h_cur.sum())
    return None if best is None else problem._state(best)


def _first_iterate(problem: SplineProblem, h0: np.ndarray) -> tuple[np.ndarray, int, _State]:
    """The SQP's start: ``h0`` stretched until feasible (§4.2.2); when a velocity or torque limit
    binds there rather than the thermal budget, :func:`_equalised_start` of it stretched until
    feasible, if shorter (not with zero end accelerations: the equalised shape has none of its
    own, the stretched bang-zero-bang none at all). Returns (h, evaluations of the problem, the
    problem's state at h)."""
    h, state, evals = _stretched(problem, problem._state(h0))
    evals += 1
    if problem.options.zero_end_acceleration:
        return h, evals, state
    con, th = state.con, problem._blocks["thermal"]
    limits = con[th.stop : problem._blocks["monotone"].start]
    if limits.size == 0 or (th.stop > th.start and con[th].min() <= limits.min()):
        return h, evals, state
    shape = _equalised_start(problem, state)
    evals += _EQUALISE_PASSES  # at the limit points
    if shape is None:
        return h, evals, state
    evals += 1  # the best pass's state
    try:
        h_eq, state_eq, more = _stretched(problem, shape)
    except InfeasibleBudgetError:  # pragma: no cover - the equalised shape is limit-feasible
        return h, evals, state
    evals += more
    return (h_eq, evals, state_eq) if h_eq.sum() < h.sum() else (h, evals, state)


def _least_excess_scale(problem: SplineProblem, h0: np.ndarray) -> float:
    """The scale k of h0 with the least thermal excess max_k(residual_k − resource_k), above the
    least scale the limits allow; raises :class:`InfeasibleBudgetError` when no scale meets them."""
    try:
        h_fast, _ = _stretch_until_feasible(problem.rebound(None), h0)
    except InfeasibleBudgetError:
        raise InfeasibleBudgetError(
            "no duration satisfies the velocity and torque limits along this path (e.g. a gravity torque "
            "above a joint's peak torque)"
        ) from None
    k_fast = float(h_fast.sum() / h0.sum())

    def excess(logk: float) -> float:
        return float(np.max(problem.thermal_residual(math.exp(logk) * h0) - problem.resource))

    best = minimize_scalar(
        excess, bounds=(math.log(k_fast), math.log(k_fast) + math.log(1e6)), method="bounded"
    )
    return math.exp(best.x)


def _raise_infeasible(problem: SplineProblem, h0: np.ndarray, k_best: float) -> None:
    """Explain why no stretch of the initial shape is feasible, with the smallest budget (at the
    least-excess scale ``k_best``, :func:`_least_excess_scale`)."""
    smallest = problem.thermal_residual(k_best * h0)
    names = problem.thermal.point_names
    worst = int(np.argmax(smallest - problem.resource))
    raise InfeasibleBudgetError(
        f"no duration meets the thermal budget at {names[worst]}: the smallest achievable budget is "
        f"{smallest[worst]:.4g} K·s (at a duration of {k_best * h0.sum():.3g} s), above the "
        f"{problem.resource[worst]:.4g} K·s allowed; a slower motion does not help when even holding "
        "still heats too much (a load held against gravity). Smallest budget per point: "
        + ", ".join(f"{n}={v:.4g}" for n, v in zip(names, smallest, strict=True))
        + " K·s",
        smallest_budget=smallest,
    )


# A result is accepted when every constraint holds to this; SLSQP ends within about its ftol.
_FEASIBILITY_TOL = 1e-9
# Largest violation (normalised c) that _restore_feasibility repairs by stretching time.
_RESTORE_MAX_VIOLATION = 1e-5


def _restore_feasibility(problem: SplineProblem, state: _State) -> np.ndarray | None:
    """k·h for the smallest k ≥ 1 (to 0.1 % of k − 1) with every c(k·h) ≥ 0, or None."""
    violation = -float(state.con.min())
    if not 0 < violation <= _RESTORE_MAX_VIOLATION:
        return None
    ok = _feasible_scales(problem, state)

    lo, hi = 0.0, violation
    while not ok(1 + hi):
        lo, hi = hi, 4 * hi
        if hi > 100 * _RESTORE_MAX_VIOLATION:
            return None
    while hi - lo > 1e-3 * hi:  # grids of 32 stretches in the bracket (one batched call each)
        mids = lo + (hi - lo) * np.arange(1, 32) / 32
        good = np.flatnonzero(ok(1 + mids))
        if good.size:
            hi = float(mids[good[0]])
            if good[0] > 0:
                lo = float(mids[good[0] - 1])
        else:
            lo = float(mids[-1])
    for _ in range(4):  # the closed form is exact up to rounding: confirm
        h = (1 + hi) * state.h
        if problem.feasible(h):
            return h
        hi *= 2
    return None  # pragma: no cover - rounding never disagrees this much
