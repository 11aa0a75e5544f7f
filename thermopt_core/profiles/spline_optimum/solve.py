"""spline_optimum: set-up cache, start, SQP rounds, verification."""

from __future__ import annotations

import collections
import dataclasses
import threading

import numpy as np

from ..._blas import single_threaded_blas
from ...errors import InvalidInput
from ...path import JointPath, check_path_limits
from ...robot import RobotModel
from ...thermal import ThermalModel
from ..base import Profile
from ..spline import SplineTimeLaw
from .checkpoints import END_SHARE, END_SHARE_ZERO_END, adapted_points, probe, row_map, scan_limits
from .options import InfeasibleBudgetError, SolveStatus, SplineOptions, SplineResult
from .problem import SplineProblem
from .rows import MONOTONE_FLOOR
from .solvers import _Evaluator, _grown_working_set, _initial_working_set, _solve_own, _sqp
from .start import _FEASIBILITY_TOL, _first_iterate, _initial_shape, _restore_feasibility, _stretched
from .verify import DENSE_MONOTONE_TOL, _verify_and_stretch, split_lambdas


def spline_optimum(
    robot: RobotModel,
    path: JointPath,
    thermal: ThermalModel | None,
    resource: np.ndarray | None = None,
    options: SplineOptions | None = None,
) -> SplineResult:
    """The shortest spline time law along ``path`` under the thermal budget and the limits.

    ``resource`` is p of eq. (6) in K·s per thermal point; ``None`` means 0 — the motion on
    its own respects T_max. Raises :class:`InfeasibleBudgetError` when no duration can,
    :class:`InvalidInput` (or :class:`JointLimitError`) naming what is wrong with an input.
    """
    if options is not None and not isinstance(options, SplineOptions):
        raise InvalidInput(f"options: a SplineOptions, got {type(options).__name__}")
    opt = options or SplineOptions()
    _check_inputs(robot, path, thermal, resource, opt)
    with single_threaded_blas():
        return _chained(robot, path, thermal, resource, opt, direct=True)


def _chained(robot, path, thermal, resource, opt: SplineOptions, direct: bool) -> SplineResult:
    """The solve at ``opt.knots``, refined to ``limit_bound_knots`` when optimal (with the direct
    solve there if the nested step fails and ``direct``), else the chain from fewer knots when it
    does better (:func:`_coarser_chain`)."""
    # (the nested refinement builds on this module's solve: imported here, not at the top)
    from .refine import refined_if_limit_bound, refined_if_quadrature_short

    result = _spline_optimum(robot, path, thermal, resource, opt)
    result = refined_if_quadrature_short(robot, path, thermal, resource, opt, result)
    result = refined_if_limit_bound(robot, path, thermal, resource, opt, result, direct=direct)
    if not _short_of_target(result, opt):
        return result
    coarse = _coarser_chain(robot, path, thermal, resource, opt, result)
    return result if coarse is None else coarse


def _tried(result: SplineResult, coarse: SplineResult) -> SplineResult:
    """``result`` with the counts of a coarser chain tried and not kept (``info["coarser_tried"]``:
    its knot chain, duration and status), so that the work a solve reports is all it did."""
    result.info["coarser_tried"] = {
        "knot_chain": coarse.info.get("knot_chain"),
        "duration": coarse.duration,
        "status": coarse.status.value,
    }
    return result.counting(coarse)


def _short_of_target(result: SplineResult, opt: SplineOptions) -> bool:
    """Whether a result of the refining defaults (``limit_bound_knots`` > 0) is not ``optimal`` or
    did not reach max(``limit_bound_knots``, ``knots``) knots."""
    if opt.limit_bound_knots == 0:
        return False
    target = max(opt.limit_bound_knots, opt.knots)
    return result.status is not SolveStatus.OPTIMAL or result.info["knot_chain"][-1] < target


def _coarser_chain(
    robot, path, thermal, resource, opt: SplineOptions, result: SplineResult
) -> SplineResult | None:
    """Where ``result`` is short of its target (:func:`_short_of_target`), the chain from
    max(8, knots // 2) knots refined to that target, if it is ``optimal`` and shorter (no longer,
    when ``result`` is not optimal; whatever its duration when ``result`` runs back along the path);
    else None, or ``result`` with the chain's counts when one was solved and not kept (:func:`_tried`).
    Its counts include ``result``'s solve; ``info["not_optimal_at"]`` or ``info["not_refined_at"]``
    name the count that fell back.

    An optimum below the target is refined to it, so a count whose own solve or refinement fails
    must not end longer than a coarser one (reviews 18p F5, 19p F3 and 20p): a 1e-3 rad J1 motion
    at 60 knots ended `repaired` 1.3e-4 longer than at 30; zig-zags at 15 knots `repaired`, 3–14 %
    longer than at 8 and 30, where 15 had no coarser count (7 < 8); a cooling motion whose step
    from 15 and 30 knots to 120 never moved kept 22.776 / 22.289 s where 8 knots reach 22.235 s;
    a 240-knot solve that sat on its start for 300 iterations kept it, +49 % over 120 knots."""
    n = max(8, opt.knots // 2)
    if n >= opt.knots:
        return None
    target = max(opt.limit_bound_knots, opt.knots)
    try:
        coarse = _chained(
            robot, path, thermal, resource, dataclasses.replace(opt, knots=n, limit_bound_knots=target), False
        )
    except InfeasibleBudgetError:
        return None
    if coarse.status is not SolveStatus.OPTIMAL:
        return _tried(result, coarse)
    if result.status is SolveStatus.OPTIMAL:
        if coarse.duration >= result.duration:
            return _tried(result, coarse)
        coarse.info["not_refined_at"] = opt.knots
    else:
        # (a law that runs back along the path is no profile at all, however short: review 19p)
        runs_back = (result.info.get("dense_check") or {}).get("monotone", 0.0) > DENSE_MONOTONE_TOL
        if coarse.duration > result.duration and not runs_back:
            return _tried(result, coarse)
        coarse.info["not_optimal_at"] = opt.knots  # (its own solve there: result.status)
    return coarse.counting(result)


def _check_inputs(robot, path, thermal, resource, opt: SplineOptions) -> None:
    """What the problem needs of its inputs, as errors that name the input (a path or a thermal
    model of another robot, a resource that is not a number, a path outside the joint ranges,
    nothing to bound the duration)."""
    for name, value, kind in (("robot", robot, RobotModel), ("path", path, JointPath)):
        if not isinstance(value, kind):
            raise InvalidInput(f"{name}: a {kind.__name__}, got {type(value).__name__}")
    if thermal is not None and not isinstance(thermal, ThermalModel):
        raise InvalidInput(f"thermal: a ThermalModel or None, got {type(thermal).__name__}")
    n = robot.n_joints
    if thermal is not None and thermal.n_joints != n:
        raise InvalidInput(f"thermal: a model of {thermal.n_joints} joints, the robot has {n}")
    if resource is not None:
        try:
            resource = np.asarray(resource, dtype=float)
        except (TypeError, ValueError):
            raise InvalidInput(f"resource: numbers (K·s per thermal point), got {resource!r}") from None
    if resource is not None and not np.all(np.isfinite(resource)):
        raise InvalidInput(
            f"resource: every value must be a finite number (K·s), got {np.asarray(resource).tolist()}"
        )
    if thermal is None and not (opt.velocity_limits or opt.torque_limits):
        raise InvalidInput(
            "options: without velocity or torque limits and a thermal model nothing bounds the duration"
        )


def _check_path(robot, path) -> None:
    """The path's joints are the robot's and inside its ranges (once per set-up: it is cached)."""
    joints = np.asarray(path.sample(np.zeros(1)).q).shape[-1]
    if joints != robot.n_joints:
        raise InvalidInput(f"path: {joints} joint values per configuration, the robot has {robot.n_joints}")
    check_path_limits(robot, path)


# The set-up of a motion's problem (the knots, the path coefficients at every point, the
# index arrays) depends on the robot, the path, the knot count and the options only. A planner
# solves the same motions again and again (other resources, other thermal models): the last
# few set-ups are kept, each with strong references to its robot and path, so an entry is
# found again only for those very objects (robots and paths are not modified in place).
_SETUP_CACHE_SIZE = 32
_setup_cache: collections.OrderedDict = collections.OrderedDict()
_setup_lock = threading.Lock()


def _structure_key(opt: SplineOptions) -> SplineOptions:
    """``opt`` less the settings that do not change the problem's set-up."""
    return dataclasses.replace(
        opt, solver="scipy", gradient="analytic", tol=0.0, max_iter=1, verify_dt=0.0, limit_bound_knots=0
    )


def _setup(robot, path, thermal, resource, opt: SplineOptions) -> tuple[SplineProblem, np.ndarray]:
    """The problem of one motion and the equal intervals of its initial shape, from the cache."""
    key = (id(robot), id(path), _structure_key(opt))
    with _setup_lock:
        hit = _setup_cache.get(key)
        if hit is not None and hit[0] is robot and hit[1] is path:
            _setup_cache.move_to_end(key)
            template, h0 = hit[2], hit[3]
        else:
            hit = None
    if hit is None:
        _check_path(robot, path)
        knots, h0 = _initial_shape(robot, path, opt.knots)
        template = SplineProblem(robot, path, None, knots, None, opt)
        template.probe_problem = probe(template)  # shared by every problem rebound from it
        template.split_lam = split_lambdas(path)  # the dense check's split points besides the knots
        with _setup_lock:
            _setup_cache[key] = (robot, path, template, h0)
            while len(_setup_cache) > _SETUP_CACHE_SIZE:
                _setup_cache.popitem(last=False)
    problem = template.rebound(thermal, resource)
    problem.options = opt
    return problem, h0.copy()


def _solve_on_points(
    problem: SplineProblem,
    working: np.ndarray,
    h: np.ndarray,
    h_min: float,
    opt,
    scale=None,
    warm=None,
    state=None,
):
    """SQP rounds on fixed check points, growing the working set until no row outside it is
    violated. Returns (h, working, status, message, log) with ``h`` feasible on ``problem`` to
    _FEASIBILITY_TOL unless the status says otherwise; ``log`` counts iterations and the like,
    and holds the last own SQP run (``log["run"]``, to warm-start a re-solve; None after SLSQP) and
    the problem's state at ``h`` (``log["state"]``, None if not at hand).
    ``scale``, ``warm`` and ``state`` (the problem's state at h, if known): see :func:`._solve_own`."""
    log = {"iterations": 0, "evaluations": 0, "rounds": [], "fallbacks": 0, "restored": None, "run": None}
    log["state"] = None  # the problem's state at the result, when at hand
    status, message, best = SolveStatus.SOLVER_STOPPED, "", None
    for _ in range(8):
        if opt.solver == "sqp":
            h, nit, nfev, status, message, run = _solve_own(
                problem, working, h, h_min, opt, scale, warm, state
            )
            state = None
            ev, log["run"] = run.ev, run
            working = ev.rows
            if status is SolveStatus.SOLVER_STOPPED:
                # A sub-problem DAQP could not solve or a failed line search: SciPy's SLSQP
                # takes over from where the SQP stopped, on the same rows (counted, reported).
                ev = _Evaluator(problem, opt.gradient, working)
                h, nit2, nfev2, status, message2 = _sqp(
                    ev, h, h_min, dataclasses.replace(opt, solver="scipy")
                )
                nit, nfev, message = nit + nit2, nfev + nfev2, f"{message}; then SLSQP: {message2}"
                log["fallbacks"] += 1
                log["run"] = None
        else:
            ev = _Evaluator(problem, opt.gradient, working)
            h, nit, nfev, status, message = _sqp(ev, h, h_min, opt)
        log["rounds"].append((int(working.sum()), nit, nfev, float(h.sum())))
        log["iterations"] += nit
        log["evaluations"] += nfev
        state = ev.state(h)
        c = state.con
        # A local optimum of the problem on the working set that satisfies every other
        # constraint as well is a local optimum of the whole problem (the others inactive).
        if _accepted(problem, c):
            best = h
            log["state"] = state
            break
        if np.all(working | (c >= 0)):
            # The solver ended infeasible on its own constraints; if only by about its
            # tolerance, the smallest uniform stretch of time makes the result feasible.
            restored = _restore_feasibility(problem, state)
            if restored is not None:
                log["restored"] = float(restored.sum() / h.sum())
                best = restored
            break
        grown = working | _grown_working_set(problem, state)
        run = log["run"]
        warm = None if run is None else run.warm_start(np.arange(problem._n_con), grown)
        working = grown
    return best, working, status, message, log


def _accepted(problem: SplineProblem, c: np.ndarray) -> bool:
    """Whether the constraints ``c`` of a solver's result are met: every row to the SQP's
    tolerance, a λ̇ ≥ 0 row to its floor (λ̇·t_f ≥ 0: the law does not run back there).

    A uniform stretch leaves λ̇·t_f as it is, so the restore cannot lift such a row to its floor:
    a cooling motion that dwells at its end pose (a straight 3 kg motion at 6× its limit-bound
    time) ended its SQP with λ̇·t_f = 1.6e-9 against the floor's 1e-8 at the last piece, and the
    whole solve fell back to its 8.5 % longer start."""
    if np.all(c >= -_FEASIBILITY_TOL):
        return True
    blocks = problem._blocks
    ok = c >= -_FEASIBILITY_TOL
    mono = slice(blocks["monotone"].start, blocks["monotone_hull"].stop)
    ok[mono] |= c[mono] >= -MONOTONE_FLOOR
    return bool(np.all(ok))


# Rows joining the working set after check points were added: those this close to their limit
# (normalised) at the current iterate, the new points' violated rows among them.
_ADAPT_SLACK = 0.02


def _accept_slack(opt: SplineOptions) -> float:
    """Largest normalised overshoot of a limit row between check points that still meets the true
    limit with half the margin to spare (rows are normalised by the limit less its margin)."""
    return 0.5 * opt.limit_margin / (1 - opt.limit_margin)


def _limit_bound_start(robot, path, problem, opt: SplineOptions) -> tuple[np.ndarray, int, object] | None:
    """The limit-bound optimum (no thermal rows) as the SQP's start, when no stretch of the initial
    shape meets the thermal budget but that optimum does: a load held against gravity heats more
    the slower the motion, so the budget can be met only near the limits (a resource the
    two-level scheme derives from the fastest spline itself). None when it does not meet it."""
    try:
        fast = _spline_optimum(robot, path, None, None, opt)
    except InfeasibleBudgetError:
        return None
    h = np.asarray(fast.profile.time_law.h, dtype=float)
    if h.shape != (problem.knots.size - 1,) or not np.array_equal(fast.profile.time_law.knots, problem.knots):
        return None  # pragma: no cover - the knots depend on the path and the options only
    state = problem._state(h)
    if np.all(state.con >= -_FEASIBILITY_TOL):
        # (at the limits, and the budget met: often the only feasible scale of this shape,
        # since slower heats the held load more and faster passes a limit)
        return h, fast.evaluations + 1, state
    try:
        h_start, state, evals = _stretched(problem, state)
    except InfeasibleBudgetError:
        return None
    return h_start, fast.evaluations + evals + 1, state


def _spline_optimum(robot, path, thermal, resource, options) -> SplineResult:
    opt = options or SplineOptions()
    problem, h0 = _setup(robot, path, thermal, resource, opt)
    try:
        h_init, n_evals, state0 = _first_iterate(problem, h0)
    except InfeasibleBudgetError:
        start = _limit_bound_start(robot, path, problem, opt) if thermal is not None else None
        if start is None:
            raise
        h_init, n_evals, state0 = start
    return _optimised(robot, path, thermal, problem, h_init, n_evals, state0)


def _optimised(robot, path, thermal, problem: SplineProblem, h_init, n_evals: int, state0) -> SplineResult:
    """The SQP and check-point rounds from the start ``h_init`` (n − 1,) — ``state0`` the
    problem's state there, ``n_evals`` the evaluations it took — then the dense verification and
    the status (``info["check_points"]``: the final check points, (n − 1, k))."""
    opt, knots = problem.options, problem.knots
    h_min = 1e-4 * h_init.min()

    h, best = h_init, None
    working = _initial_working_set(problem, state0)
    probe_problem = getattr(problem, "probe_problem", None) or probe(problem.rebound(None))
    totals = {"iterations": 0, "evaluations": n_evals, "rounds": [], "fallbacks": 0, "adapted": 0}
    restored = None
    status, message = SolveStatus.SOLVER_STOPPED, ""
    warm = None  # a re-solve after check points were added goes on from the last SQP state
    state, best_state = state0, None  # the problem's state at the SQP's start; at the result
    for adapt in range(opt.adapt_rounds + 1):
        result, working, status, message, log = _solve_on_points(
            problem, working, h, h_min, opt, h_init, warm, state
        )
        for key in ("iterations", "evaluations", "fallbacks"):
            totals[key] += log[key]
        totals["rounds"] += log["rounds"]
        restored = log["restored"]
        if result is None:
            break
        h = best = result
        best_state = log["state"]
        scan = scan_limits(probe_problem, h)
        inside = scan.min_slack >= -_accept_slack(opt) and not scan.runs_back
        if inside or opt.adaptive_points == 0 or adapt == opt.adapt_rounds:
            break
        # A limit is exceeded between check points: add check points where it binds.
        end_share = END_SHARE_ZERO_END if opt.zero_end_acceleration else END_SHARE
        inner = adapted_points(scan, problem.inner_tau, opt.adaptive_points, _accept_slack(opt), end_share)
        adapted = problem.with_inner_points(inner)
        to_new = row_map(problem, adapted)
        new_working = np.zeros(adapted._n_con, dtype=bool)
        new_working[to_new[working]] = True
        # evaluated where the re-solve starts (x = h / h_init, to the bit), so it need not again
        state = adapted._state((h / h_init) * h_init)
        working = new_working | (state.con < _ADAPT_SLACK)
        warm = None if log["run"] is None else log["run"].warm_start(to_new, working)
        problem = adapted
        best_state = None
        totals["adapted"] += 1
    if best is None:
        best = h_init
    if best_state is None or best_state.h is not best and not np.array_equal(best_state.h, best):
        best_state = problem._state(best)
    ends_ok = not opt.zero_end_acceleration or np.max(np.abs(best_state.eq)) <= 1e-6
    if best is h_init or not ends_ok:
        status = SolveStatus.SOLVER_STOPPED if status is SolveStatus.OPTIMAL else status
    stretch_verify, first_check = 1.0, None
    if opt.verify_dt > 0:
        best, stretch_verify, first_check = _verify_and_stretch(
            robot,
            path,
            thermal,
            problem.resource,
            knots,
            best,
            opt,
            getattr(problem, "split_lam", None),
            problem.coefficients,
        )
        if stretch_verify != 1.0:
            best_state = problem._state(best)
    stretch = stretch_verify * (restored if restored is not None else 1.0)
    backwards = first_check is not None and first_check.get("monotone", 0.0) > DENSE_MONOTONE_TOL
    if backwards:
        # λ̇ ≥ 0 holds at the check points only, and the scan's extra points did not catch every
        # dip (a stretch cannot repair it): not a solution to report as optimal, nor as feasible.
        if status in (SolveStatus.OPTIMAL, SolveStatus.ITERATION_LIMIT):
            status = SolveStatus.SOLVER_STOPPED
        message = (
            f"not a feasible profile: the time law runs back along the path between check points "
            f"(min λ̇·t_f = {-first_check['monotone']:.2e}); the solver: {message}"
        )
    solver_status = status
    if stretch != 1.0 and status in (SolveStatus.OPTIMAL, SolveStatus.ITERATION_LIMIT):
        status = SolveStatus.REPAIRED  # info["solver_status"] keeps what the solver said
    law = SplineTimeLaw(knots, best)
    heat = best_state.heat
    return SplineResult(
        profile=Profile(law, path, robot, generator="spline", status=status.value, stretch=stretch),
        status=status,
        iterations=totals["iterations"],
        evaluations=totals["evaluations"],
        initial_duration=float(h_init.sum()),
        heat=heat if heat is not None else np.zeros(0),
        resource=problem.resource,
        stretch_after_verify=stretch_verify,
        stretch=stretch,
        info={
            "solver_message": message,
            "solver_status": solver_status.value,  # before any repair
            "rounds": totals["rounds"],
            "constraints": int(working.size),
            "restored": restored is not None,  # made feasible by a tiny stretch after the SQP
            "slsqp_fallbacks": totals["fallbacks"],  # rounds the own SQP handed to SciPy's SLSQP
            "check_point_moves": totals["adapted"],  # re-solves with check points moved to the limits
            "dense_check": first_check,  # the dense re-check of the unstretched result
            "check_points": problem.inner_tau,  # (n − 1, k) τ of the final limit points (refine.py)
            "gauss_points": problem.gauss_points,  # Gauss nodes per piece of the heat integral
        },
    )
