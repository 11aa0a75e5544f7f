"""Nested refinement (issue 15): a solve at more knots started from the optimum at fewer.

The knots for n are a subset of those for n' > n (:mod:`.knots`), so the n-knot time law is a
spline on the n' knots too: the clamped cubic through a superset of its own knots (at the times
where it passes them) is itself. :func:`re_expressed` gives those intervals; the n'-knot SQP
starts there (:func:`spline_refined`). Its result is returned only if it is no longer than the
previous one and passes the dense verification; otherwise the previous law itself, re-expressed
on the n' knots (the same profile, checked again densely), with ``info["kept_previous"]`` and a
status that claims no optimality. Chained (:func:`spline_refinements`), t_f never increases.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ..._blas import single_threaded_blas
from ...errors import InvalidInput
from ...path import JointPath
from ...robot import RobotModel
from ...thermal import ThermalModel
from ..base import Profile
from ..spline import SplineTimeLaw, time_law_values
from .options import InfeasibleBudgetError, SolveStatus, SplineOptions, SplineResult
from .solve import _check_inputs, _optimised, _setup, spline_optimum
from .start import _FEASIBILITY_TOL, _stretched
from .verify import DENSE_LIMIT_TOL, DENSE_MONOTONE_TOL, DENSE_THERMAL_TOL, _dense_ok, dense_violation

__all__ = [
    "carried_points",
    "limit_bound",
    "re_expressed",
    "refined_if_limit_bound",
    "refined_if_quadrature_short",
    "spline_refined",
    "spline_refinements",
]

_BISECTIONS = 64  # of τ in [0, 1]: to rounding


def _crossings(law: SplineTimeLaw, piece: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """τ (k,) in (0, 1) with λ = ``lam`` (k,) at fraction τ of the pieces ``piece`` (k,) of
    ``law``, by vectorised bisection (λ runs from Λ_i to Λ_{i+1} across piece i)."""
    lo, hi = np.zeros(lam.size), np.ones(lam.size)
    for _ in range(_BISECTIONS):
        mid = (lo + hi) / 2
        below = time_law_values(law.knots, law.h, law.acc, piece, mid)[0] < lam
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return (lo + hi) / 2


def re_expressed(law: SplineTimeLaw, knots: np.ndarray) -> np.ndarray:
    """Intervals h (n' − 1,) on ``knots`` (n',), a superset of ``law.knots`` (n,), with which the
    clamped spline is ``law`` itself (to rounding): each piece split where ``law`` passes the new
    knots. Its duration is never above ``law.duration`` (an interval is shortened by the sum's
    rounding, if need be). Raises :class:`InvalidInput` if the knot sets are not nested."""
    knots = np.asarray(knots, dtype=float)
    old = law.knots
    pos = np.minimum(np.searchsorted(knots, old), knots.size - 1)
    if knots.size < old.size or not np.array_equal(knots[pos], old):
        raise InvalidInput("knots: the previous law's knots are not a subset of these (not nested)")
    new = np.ones(knots.size, dtype=bool)
    new[pos] = False
    lam = knots[new]
    piece = np.searchsorted(old, lam) - 1  # old[piece] < lam < old[piece + 1]
    times = np.empty(knots.size)
    times[pos] = law.times
    times[new] = law.times[piece] + _crossings(law, piece, lam) * law.h[piece]
    h = np.diff(times)
    if np.any(h <= 0):  # pragma: no cover - a crossing strictly inside its piece
        raise RuntimeError("re-expressed law: a new knot's time falls on an old one")
    for _ in range(8):  # the cumulative sum of the split intervals may round above t_f
        excess = float(np.cumsum(h)[-1]) - law.duration
        if excess <= 0:
            break
        h[np.argmax(h)] -= max(excess, float(np.spacing(law.duration)))
    return h


def _filled(points: np.ndarray, k: int) -> np.ndarray:
    """``points`` (m,) in (0, 1) and k − m fillers, each the middle of the widest gap, sorted (k,)."""
    out = np.sort(points)
    while out.size < k:
        edges = np.concatenate([[0.0], out, [1.0]])
        g = int(np.argmax(np.diff(edges)))
        out = np.insert(out, g, 0.5 * (edges[g] + edges[g + 1]))
    return out


def carried_points(law: SplineTimeLaw, inner_tau: np.ndarray, h: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """The limit check points ``inner_tau`` (n − 1, k) of ``law``'s pieces, as fractions of the
    pieces of the finer ``knots`` (n',) with the intervals ``h`` (n' − 1,) of :func:`re_expressed`:
    the same instants, (n' − 1, k). A split piece's two parts share its points (one on a new knot
    dropped: the knot's rows check it), each topped up with the middles of its widest gaps."""
    times = np.concatenate([[0.0], np.cumsum(h)])
    piece = np.searchsorted(law.knots, knots[:-1], side="right") - 1  # the old piece of each new one
    start = (times[:-1] - law.times[piece]) / law.h[piece]  # the new piece's span in old τ
    end = np.where(np.isin(knots[1:], law.knots), 1.0, (times[1:] - law.times[piece]) / law.h[piece])
    k = inner_tau.shape[1]
    out = np.empty((knots.size - 1, k))
    for j in range(knots.size - 1):
        tau = inner_tau[piece[j]]
        inside = tau[(tau > start[j]) & (tau < end[j])]
        out[j] = _filled((inside - start[j]) / (end[j] - start[j]), k)
    return out


def spline_refined(
    robot: RobotModel,
    path: JointPath,
    thermal: ThermalModel | None,
    resource: np.ndarray | None,
    options: SplineOptions,
    previous: SplineResult,
    carry_points: bool = False,
) -> SplineResult:
    """:func:`.spline_optimum` at ``options.knots`` started from ``previous``, a result on the same
    motion, resource and options at fewer knots (its knots a subset of these).

    The previous law re-expressed on these knots (:func:`re_expressed`) is the SQP's start. The
    returned t_f is ≤ ``previous.duration``, exactly: if the new solve ends longer or fails the
    dense verification (λ̇ < 0 between check points, or no stretch passes), the previous law on
    these knots is returned with its dense check, ``info["kept_previous"]`` True and the status
    ``solver_stopped`` (``repaired`` if the previous was stretched). ``info["refined_from"]``: the
    previous knot count (``SplineOptions.knots``).

    The new problem starts from the evenly spaced check points of an independent solve; with
    ``carry_points`` from the previous result's (``info["check_points"]``, :func:`carried_points`):
    fewer check-point rounds, but they accumulate along a chain and each one holds the limits to
    the margin, so t_f ends longer (up to 1e-4 relative at 40 knots, docs/profiles-spline.md).
    """
    if not isinstance(options, SplineOptions):
        raise InvalidInput(f"options: a SplineOptions, got {type(options).__name__}")
    if not isinstance(previous, SplineResult) or not isinstance(previous.profile.time_law, SplineTimeLaw):
        raise InvalidInput("previous: a SplineResult of spline_optimum or spline_refined")
    _check_inputs(robot, path, thermal, resource, options)
    with single_threaded_blas():
        return _refined(robot, path, thermal, resource, options, previous, carry_points)


def _refined(robot, path, thermal, resource, opt, previous: SplineResult, carry: bool) -> SplineResult:
    problem, _ = _setup(robot, path, thermal, resource, opt)
    old_law = previous.profile.time_law
    h_start = re_expressed(old_law, problem.knots)
    if not np.array_equal(np.asarray(previous.resource), np.asarray(problem.resource)):
        raise InvalidInput(
            "previous: solved for another thermal resource; refine a result of the same motion, "
            "resource and options"
        )
    n_previous = opt.knots - (problem.knots.size - old_law.knots.size)
    if n_previous >= opt.knots:
        raise InvalidInput(f"options.knots: more than the previous {n_previous}, got {opt.knots}")
    points = previous.info.get("check_points")
    if carry and points is not None and points.shape[0] == old_law.h.size:
        problem = problem.with_inner_points(carried_points(old_law, points, h_start, problem.knots))
    state0 = problem._state(h_start)
    try:
        result = _optimised(robot, path, thermal, problem, h_start, 1, state0)
    except (RuntimeError, InfeasibleBudgetError):  # no stretch passes the dense check
        result = None
    if result is not None and _acceptable(result, previous, opt):
        result.info.update(refined_from=n_previous, kept_previous=False)
        return result
    return _kept(robot, path, thermal, problem, h_start, state0, previous, n_previous, result)


def _acceptable(result: SplineResult, previous: SplineResult, opt: SplineOptions) -> bool:
    """Whether the refined solve's ``result`` is no longer than ``previous`` and passed the dense
    verification (unstretched, or after its stretch: the law does not run back either way)."""
    if result.duration > previous.duration:
        return False
    check = result.info.get("dense_check")
    if opt.verify_dt == 0 or check is None:
        return result.status is not SolveStatus.SOLVER_STOPPED
    return check.get("monotone", 0.0) <= DENSE_MONOTONE_TOL


def _kept(robot, path, thermal, problem, h, state, previous, n_previous, attempt) -> SplineResult:
    """``previous``'s law on ``problem``'s knots (intervals ``h``, ``state`` the problem's state
    there), densely checked again (``info["dense_check"]``, ``info["kept_passes_dense_check"]``),
    with what the refined solve ``attempt`` (None: it failed its verification) ended at
    (``info["attempt"]``; the other keys of ``info`` are the attempt's: its rounds, check points …)."""
    opt = problem.options
    law = SplineTimeLaw(problem.knots, h)
    check = None
    if opt.verify_dt > 0:
        split_lam = getattr(problem, "split_lam", None)
        check = dense_violation(
            robot,
            path,
            thermal,
            problem.resource,
            law,
            opt.verify_dt,
            opt.velocity_limits,
            opt.torque_limits,
            split_lam,
            problem.coefficients,
        )
    passes = check is None or (_dense_ok(check, law.duration) and check["monotone"] <= DENSE_MONOTONE_TOL)
    status = SolveStatus.REPAIRED if previous.stretch != 1.0 else SolveStatus.SOLVER_STOPPED
    if attempt is None:
        why = "its result failed the dense verification"
    else:
        why = (
            f"it ended at t_f = {attempt.duration:.12g} s ({attempt.status.value}), "
            f"above {previous.duration:.12g} s"
        )
    message = (
        f"the {n_previous}-knot law kept, re-expressed on {opt.knots} knots: the {opt.knots}-knot solve "
        f"started from it did not improve on it ({why})"
    )
    if not passes:  # a law over a limit is not an answer: previous was another problem's
        raise InvalidInput(
            f"previous: its law fails this problem's dense check ({check}); refine a result of the "
            "same motion, resource and options"
        )
    info = dict(attempt.info) if attempt is not None else {}
    info.update(
        solver_message=message,
        solver_status=status.value,
        dense_check=check,
        refined_from=n_previous,
        kept_previous=True,
        kept_passes_dense_check=passes,
        attempt=None if attempt is None else {"duration": attempt.duration, "status": attempt.status.value},
    )
    return SplineResult(
        profile=Profile(law, path, robot, generator="spline", status=status.value, stretch=previous.stretch),
        status=status,
        iterations=0 if attempt is None else attempt.iterations,
        evaluations=1 if attempt is None else attempt.evaluations,
        initial_duration=law.duration,
        heat=state.heat if state.heat is not None else np.zeros(0),
        resource=problem.resource,
        stretch_after_verify=previous.stretch_after_verify,
        stretch=previous.stretch,
        info=info,
    )


def spline_refinements(
    robot: RobotModel,
    path: JointPath,
    thermal: ThermalModel | None,
    resource: np.ndarray | None,
    counts: Sequence[int],
    options: SplineOptions | None = None,
    carry_points: bool = False,
) -> list[SplineResult]:
    """Results at the increasing knot counts ``counts`` (k,), each refined from the one before
    (:func:`spline_refined`; the first by :func:`.spline_optimum`) with ``options`` but its
    ``knots``: their durations are non-increasing, exactly."""
    counts = [int(c) for c in counts]
    if not counts or any(b <= a for a, b in zip(counts, counts[1:], strict=False)):
        raise InvalidInput(f"counts: strictly increasing knot counts, got {counts}")
    # the chain is the caller's: no limit-bound refinement of its own inside a step
    base = dataclasses.replace(options or SplineOptions(), limit_bound_knots=0)
    out = [spline_optimum(robot, path, thermal, resource, dataclasses.replace(base, knots=counts[0]))]
    for n in counts[1:]:
        opt = dataclasses.replace(base, knots=n)
        out.append(spline_refined(robot, path, thermal, resource, opt, out[-1], carry_points))
    return out


def _counting_both(first: SplineResult, later: SplineResult) -> SplineResult:
    """``later``, a re-solve started from ``first``, with the counts of both solves (iterations,
    evaluations, SLSQP fallbacks) and the first one's initial duration."""
    return dataclasses.replace(later.counting(first), initial_duration=first.initial_duration)


# The refined step's stopping tolerance on t_f: every count below the target ends at the target's
# knots, so their durations are compared at the solver's accuracy (1e-7 by default left 15 → 60
# knots 2e-8 apart on thermally bound motions, not non-increasing).
_STEP_TOL = 1e-11

# An optimum is limit-bound when every thermal row is at least this share of its budget·t_f inside.
_THERMAL_INACTIVE = 1e-4


def limit_bound(result: SplineResult, thermal: ThermalModel | None) -> bool:
    """Whether no thermal row binds at ``result`` (eq. 35's slack ≥ :data:`_THERMAL_INACTIVE` of
    budget·t_f at every point): the velocity and torque limits alone set its duration."""
    if thermal is None:
        return True
    scale = thermal.budget_rate * result.duration
    return bool(np.all(result.heat - scale - result.resource <= -_THERMAL_INACTIVE * scale))


def refined_if_limit_bound(
    robot: RobotModel,
    path: JointPath,
    thermal: ThermalModel | None,
    resource: np.ndarray | None,
    options: SplineOptions,
    result: SplineResult,
    direct: bool = True,
) -> SplineResult:
    """``result`` (at ``options.knots``) refined to ``options.limit_bound_knots`` knots — one
    nested step, :func:`spline_refined` from that optimum — when it is ``optimal`` (limit-bound,
    :func:`limit_bound`, or thermally bound); the step is taken only if it is ``optimal`` and no
    longer, so the duration never increases and the status stays ``optimal`` (a step that is not
    ``optimal`` gives way to the solve at the target count from its own start,
    :func:`_solved_directly`, on the same terms, unless ``direct`` is false: the chains from
    fewer knots that :func:`.solve._coarser_chain` tries share the caller's).
    ``info["knot_chain"]``: the knot counts solved (one entry: not refined); ``iterations``,
    ``evaluations``, ``info["slsqp_fallbacks"]`` count both solves, ``initial_duration`` is the
    first one's start. A time-optimal motion rides a limit with switches that a spline on few
    knots cannot follow: on generated via-point motions the 30-knot optimum is 0.5–1.7 % above the
    120-knot one, straight ones 0.03–0.3 % (a step through 60 knots ends at the same t_f to 1e-11,
    5–40 % slower)."""
    chain = [options.knots]
    target = options.limit_bound_knots
    # Thermally bound optima too: a budget barely met, the 30-knot optimum touched it and stayed at
    # 30 knots while the slower 15-knot one, inside it, was refined past it (t_f rose from 15 to
    # 30 knots by up to 0.17 %, review 18p). The step is kept only where it is faster. A repaired
    # result (the solver's optimum, stretched to pass the dense check) is a feasible start too: at 8
    # knots, with no coarser count to fall back to, zig-zags stayed `repaired` 6–39 % longer than at
    # 15 knots (review 20q).
    if target > options.knots and result.status in (SolveStatus.OPTIMAL, SolveStatus.REPAIRED):
        tol = min(options.tol, _STEP_TOL)
        step = dataclasses.replace(options, knots=target, limit_bound_knots=0, tol=tol)
        refined = _refined(robot, path, thermal, resource, step, result, False)
        if not refined.info.get("kept_previous") and refined.status is SolveStatus.OPTIMAL:
            refined.info.setdefault("gauss_chain", [refined.info.get("gauss_points")])  # its own rule
            result = _counting_both(result, refined)
            chain.append(target)
        elif direct:
            solved = _solved_directly(robot, path, thermal, resource, step, result, refined)
            if solved is not None:
                result = solved
                chain.append(target)
    result.info["knot_chain"] = chain
    return result


def _solved_directly(
    robot, path, thermal, resource, step: SplineOptions, result, nested
) -> SplineResult | None:
    """Where the nested step from ``result`` did not end ``optimal`` (``nested``), the optimum at
    ``step.knots`` solved from its own start, if that is ``optimal`` and no longer than ``result``;
    else None. The nested step starts on the coarse optimum's shape, which can sit where the
    finer problem's SQP stalls: an 11 kg J2 lift cooling at 10 × its budget, 8 knots with zero end
    accelerations, stopped in its line search one ulp from the 120-knot optimum (6.35627 s kept
    at 8 knots' 6.37477 s), a 4-via cooling motion hit the iteration limit without moving (35.926 s
    kept where 120 knots give 34.885 s; review 19p, F2). Iterations, evaluations and SLSQP
    fallbacks count all three solves; ``info["nested_step"]`` is what the nested one ended at."""
    try:
        direct = spline_optimum(robot, path, thermal, resource, step)
    except InfeasibleBudgetError:
        return None
    if direct.status is not SolveStatus.OPTIMAL or direct.duration > result.duration:
        return None
    direct.info.setdefault("gauss_chain", [direct.info.get("gauss_points")])
    direct.info["nested_step"] = {"duration": nested.duration, "status": nested.status.value}
    return dataclasses.replace(direct.counting(result, nested), initial_duration=result.initial_duration)


# The Gauss nodes per piece of the finer heat quadratures tried in turn (SplineOptions allows 32).
_FINER_GAUSS = (16, 32)


def quadrature_short(result: SplineResult) -> bool:
    """Whether ``result`` was stretched only because its heat fell short of the exact one: the
    solver ended ``optimal`` (no feasibility restore of its own), and the dense re-check of the
    unstretched law found the velocity, torque and λ̇ ≥ 0 rows inside but the exact heat above the
    budget. The problem's Gauss rule on each piece is then the inexact part (pieces of a long,
    slow motion through many via points: 8 nodes left the heat 1e-10 … 1e-9 of budget·t_f low)."""
    check = result.info.get("dense_check")
    if check is None or result.status is not SolveStatus.REPAIRED or result.info.get("restored"):
        return False
    if result.info.get("solver_status") != SolveStatus.OPTIMAL.value or "thermal" not in check:
        return False
    limits_inside = all(check.get(k, 0.0) <= DENSE_LIMIT_TOL for k in ("velocity", "torque"))
    return (
        limits_inside
        and check.get("monotone", 0.0) <= DENSE_MONOTONE_TOL
        and check["thermal"] * result.duration > DENSE_THERMAL_TOL
    )


def refined_if_quadrature_short(
    robot: RobotModel,
    path: JointPath,
    thermal: ThermalModel | None,
    resource: np.ndarray | None,
    options: SplineOptions,
    result: SplineResult,
) -> SplineResult:
    """``result`` re-solved with a finer heat quadrature (:data:`_FINER_GAUSS` nodes per piece, in
    turn) when :func:`quadrature_short`: the SQP starts from the stretched law (which passes the
    exact check), and its result is taken if no longer (its status says whether it passes the dense
    re-check unstretched: ``optimal``; a result still short goes on to the next count).
    ``info["gauss_chain"]``: the node counts solved (one entry: not
    refined); counts as in :func:`refined_if_limit_bound`. Only with the automatic node count
    (``options.gauss_points`` None) and the Gauss quadrature."""
    chain = [result.info.get("gauss_points")]
    if thermal is None or options.gauss_points is not None or options.quadrature != "gauss":
        result.info["gauss_chain"] = chain
        return result
    for nodes in _FINER_GAUSS:
        if not quadrature_short(result) or nodes <= (chain[-1] or 0):
            break
        step = dataclasses.replace(options, gauss_points=nodes, limit_bound_knots=0)
        problem, _ = _setup(robot, path, thermal, resource, step)
        h = np.asarray(result.profile.time_law.h, dtype=float)
        state, evals = problem._state(h), 1
        try:
            if not np.all(state.con >= -_FEASIBILITY_TOL):
                h, state, more = _stretched(problem, state)
                evals += more
            attempt = _optimised(robot, path, thermal, problem, h, evals, state)
        except (RuntimeError, InfeasibleBudgetError):  # no stretch passes: keep what passed
            break
        chain.append(nodes)
        if attempt.duration > result.duration:
            break
        result = _counting_both(result, attempt)
        if attempt.status is SolveStatus.OPTIMAL:
            break
    result.info["gauss_chain"] = chain
    return result
