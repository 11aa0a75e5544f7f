"""Solver adapters: the own SQP with its working set, SciPy's and NLopt's SLSQP."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from .. import _sqp as own_sqp
from .options import SolveStatus
from .problem import SplineProblem, _State
from .start import _FEASIBILITY_TOL


class _Evaluator:
    """Memoised values and (lazily) Jacobians of the rows ``rows`` of c, analytic or by differences.

    SLSQP asks for the constraint values at every trial point of its line search but for the
    Jacobian only at the accepted ones, so the Jacobian is computed only when asked for. The
    Jacobians come with their columns times ``col_scale`` (the SQP's variables are h / h_start).
    """

    def __init__(self, problem: SplineProblem, gradient: str, rows: np.ndarray) -> None:
        self.problem = problem
        self.gradient = gradient
        self.rows = rows
        self.plan = problem._plan(rows)
        self.col_scale: np.ndarray | None = None
        self.h_min: float | None = None
        self._key: bytes | None = None
        self._state: _State | None = None
        self._jac: tuple | None = None

    def state(self, h: np.ndarray) -> _State:
        key = h.tobytes()
        if key != self._key:
            self._state = self.problem._state(h)
            self._key, self._jac = key, None
        return self._state

    def con(self, h: np.ndarray) -> np.ndarray:
        if self.h_min is not None and h.min() < self.h_min:
            # Outside the box h ≥ h_min, which SLSQP does not carry as bounds (they would add a
            # row per variable to every QP sub-problem): far infeasible, so its line search
            # steps back. The optimum is far inside (h_min is 1e-4 of the start's shortest h).
            return np.full(self.plan.rows.size, -_OUTSIDE_BOX)
        return self.state(h).con.take(self.plan.rows)

    def eq(self, h: np.ndarray) -> np.ndarray:
        return self.state(h).eq

    def jacobian(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        s = self.state(h)
        if self._jac is None:
            if self.gradient == "analytic":
                self._jac = self.problem._jacobian(s, self.plan, self.col_scale)
            else:
                self._jac = self._fd_jacobian(s)
        return self._jac

    def _fd_jacobian(self, s: _State, step: float = 1e-7) -> tuple[np.ndarray, np.ndarray | None]:
        """Forward differences; the torques' and joint velocities' differences at the quadrature
        points are kept too (``s.partials``), for :meth:`gauss_newton`."""
        h, rows = s.h, self.plan.rows
        jac = np.empty((rows.size, h.size))
        jac_eq = np.empty((2, h.size)) if s.eq is not None else None
        c0 = s.con.take(rows)
        q = self.problem._quad
        tq0, vq0 = s.torque[:, q], s.qd[:, q]
        d_tq = np.empty((*tq0.shape, h.size))
        d_vq = np.empty((*vq0.shape, h.size))
        for k in range(h.size):
            e = np.zeros_like(h)
            e[k] = step * max(1.0, abs(h[k]))
            p = self.problem._state(h + e)
            jac[:, k] = (p.con.take(rows) - c0) / e[k]
            d_tq[:, :, k] = (p.torque[:, q] - tq0) / e[k]
            d_vq[:, :, k] = (p.qd[:, q] - vq0) / e[k]
            if jac_eq is not None:
                jac_eq[:, k] = (p.eq - s.eq) / e[k]
        if self.col_scale is not None:
            jac *= self.col_scale
            d_tq *= self.col_scale
            d_vq *= self.col_scale
            if jac_eq is not None:
                jac_eq *= self.col_scale
        s.partials = ("finite-difference", d_tq, d_vq)
        return jac, jac_eq

    def gauss_newton(self, h: np.ndarray, lam_thermal: np.ndarray) -> np.ndarray:
        """:meth:`SplineProblem._gauss_newton` at h (after :meth:`jacobian` there) for the
        multipliers of the plan's thermal rows, columns times ``col_scale``; by differences when
        the Jacobian was."""
        s = self.state(h)
        if not np.any(lam_thermal):  # no thermal row carries a multiplier: the term vanishes
            return np.zeros((h.size, h.size))
        plan = self.plan
        a = -(lam_thermal @ plan.heat_a)  # Σ_k λ_k A_kj / budget_k
        b = -(lam_thermal @ plan.heat_b)
        if not isinstance(s.partials[0], str):
            return self.problem._gauss_newton(s, a, b, self.col_scale)
        _, d_tq, d_vq = s.partials
        w2 = 2 * s.weights
        z = np.concatenate([d_tq, d_vq]).reshape(-1, h.size)
        coef = (np.concatenate([a, b])[:, None] * w2[None, :]).reshape(-1, 1)
        return z.T @ (z * coef)


# Only constraints near activity enter the SQP's working set: thousands of far-from-active
# limit checks cost the QP sub-problem (its time grows with the rows) more than they inform
# it. Every constraint is re-checked after each solve, and the set grows if any is violated.
# Normalised slacks: velocity rows kept at a limit-bound start; all rows kept at a thermally
# bound start; all rows kept at a limit-bound start (besides the λ̈-bounding torque rows);
# rows added after a solve that violated some.
_WORKING_SET_SLACK = 0.3
_THERMAL_START_SLACK = 0.4
_LIMIT_START_SLACK = 0.1
_THERMAL_FAR_SLACK = 1.0
_GROW_SLACK = 0.3
# What the SQP sees of every constraint at a trial point outside the box h ≥ h_min.
_OUTSIDE_BOX = 1e3


def feasibility_tolerance(t_start: float) -> float:
    """The own SQP's feasibility tolerance for a run started at a law of duration ``t_start``:
    1e-9·t_ref with t_ref = min(1 s, t_start / 2).

    A thermal row is (budget·t_f + p − T(M)) / budget, seconds of budget, so a result within 1e-9
    of it is within 1e-9 / t_f relative to budget·t_f: 1e-7 on a motion of 10 ms, which ended
    ``optimal`` with its heat that much over (review 19p, F4). Within 1e-9·t_ref it is within 1e-9
    for every result at least half as long as its start (a run shortens its start by a few per
    cent). Not a scale of the rows (divided by t_ref they grew up to 10³ × the limit rows and the
    SQP handed more short motions to SLSQP) nor a shift (1e-9 s off the budget is 1e-6 of a 1 ms
    motion's). Runs started at 2 s or more stop as before."""
    return _FEASIBILITY_TOL * min(1.0, 0.5 * t_start)


class _SplineNLP:
    """The spline problem as :func:`own_sqp.sqp` sees it: x = h / h_start, f = t_f / t_start,
    c on a working set of rows that grows when an accepted iterate violates others."""

    def __init__(self, problem: SplineProblem, gradient: str, rows: np.ndarray, h_start: np.ndarray) -> None:
        self.problem, self.gradient = problem, gradient
        self.scale = h_start.copy()
        self._grad = self.scale / float(self.scale.sum())
        self.ev = self._evaluator(rows)
        self.grew = 0

    def _evaluator(self, rows: np.ndarray) -> _Evaluator:
        ev = _Evaluator(self.problem, self.gradient, rows)
        ev.col_scale = self.scale
        return ev

    def objective(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        return float(x @ self._grad), self._grad

    def constraints(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        h = x * self.scale
        return self.ev.con(h), self.ev.eq(h)

    def jacobians(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        return self.ev.jacobian(x * self.scale)

    def thermal_multipliers(self, x: np.ndarray) -> np.ndarray:
        """A first multiplier estimate: ∇f projected on the most active thermal row's gradient.

        The thermal budget is active at every optimum of the benchmark motions but not always at
        the start (a torque limit binds there first), when the first QP gives it no multiplier.
        """
        c, _ = self.constraints(x)
        jac, _ = self.jacobians(x)
        n_th = self.ev.plan.thermal.size
        k = int(np.argmin(c[:n_th]))
        lam = np.zeros(c.size)
        gk = jac[k]
        lam[k] = max(float(self._grad @ gk) / float(gk @ gk), 0.0)
        return lam

    def curvature(self, x: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """The thermal rows' Gauss–Newton part of the Lagrangian's Hessian (in x)."""
        return self.ev.gauss_newton(x * self.scale, lam[: self.ev.plan.thermal.size])

    def grow(self, x: np.ndarray) -> np.ndarray | None:
        state = self.ev.state(x * self.scale)
        rows = self.ev.rows
        if np.all(rows | (state.con >= 0)):
            return None
        grown = rows | _grown_working_set(self.problem, state)
        ev = self._evaluator(grown)
        ev._key, ev._state = self.ev._key, self.ev._state  # the values at x, already computed
        self.ev = ev
        self.grew += 1
        return np.searchsorted(np.flatnonzero(grown), np.flatnonzero(rows))


# The SQP's first steps change each interval by at most this fraction of its start value (the
# bound doubles after every full step that reaches it and shrinks to the step taken when the
# line search cuts one that reaches it): the first QP step from the stretched bang-zero-bang
# shape overshoots otherwise, and the line search cuts it to a tenth.
_SQP_MAX_STEP = 0.3
# Without a known curvature (no thermal row in the working set: a limit-bound problem) the SQP's
# first B is σI with σ so small that the QP's unconstrained step ‖∇f‖∞ / σ would be this many
# times the step bound: the bound, not the unit metric of an identity B, limits the first steps.
# The optimum of a limit-bound problem is a vertex (as many active rows as intervals: time-optimal
# path tracking rides a limit everywhere), which steps limited by the bound reach like a
# sequential LP with a trust region, many rows joining the active set per step; with B = I
# (‖∇f‖∞ is a few hundredths) the first steps were ~0.07 long and 2–10 rows joined per step.
# Measured (32 + 32 generated motions): 12.1 → 10.8 and 11.5 → 9.8 SQP iterations per solve,
# flat for σ from 0.003 to 0.03 or this ratio at 100 (see docs/profiles-spline.md).
_UNCURVED_REACH = 100.0


@dataclass(frozen=True)
class OwnRun:
    """One run of the own SQP: its result (in x = h / scale), the variables' scale, and the
    evaluator it ended with (its rows: the final working set)."""

    result: own_sqp.SQPResult
    scale: np.ndarray
    ev: _Evaluator

    def warm_start(self, rows_to_new: np.ndarray, new_rows: np.ndarray) -> own_sqp.WarmStart:
        """:meth:`own_sqp.SQPResult.warm_start` for a re-solve on the working set ``new_rows`` (a
        mask holding every row of this run's), ``rows_to_new`` the index in the new problem's c
        of each row of this one's (see :func:`.checkpoints.row_map`)."""
        new_idx = np.flatnonzero(new_rows)
        pos = np.searchsorted(new_idx, rows_to_new[self.ev.plan.rows])
        return self.result.warm_start(pos, new_idx.size)


def _solve_own(
    problem: SplineProblem,
    rows: np.ndarray,
    h_start,
    h_min,
    opt,
    scale: np.ndarray | None = None,
    warm: own_sqp.WarmStart | None = None,
    state: _State | None = None,
):
    """The SQP of :mod:`._sqp` with the thermal Gauss–Newton curvature; the working set grows inside.

    The variables are x = h / ``scale`` (default ``h_start``); ``warm`` continues a run on a
    nearby problem (the same problem with more check points) that ended at ``h_start``;
    ``state``: the problem's state at ``h_start`` if known (not evaluated again).
    """
    scale = h_start if scale is None else scale
    nlp = _SplineNLP(problem, opt.gradient, rows, scale)
    x0 = h_start / scale
    if state is not None:
        h0 = x0 * scale
        if np.array_equal(h0, state.h):  # the point the SQP evaluates first, to the bit
            nlp.ev._key, nlp.ev._state = h0.tobytes(), state
    thermal = nlp.ev.plan.thermal.size > 0
    grad_inf = float(np.max(np.abs(nlp._grad)))
    res = own_sqp.sqp(
        nlp,
        x0,
        lower=np.full(h_start.size, h_min) / scale,
        curvature=nlp.curvature if thermal else None,
        multipliers0=nlp.thermal_multipliers(x0) if thermal and warm is None else None,
        tol=opt.tol,
        feas_tol=feasibility_tolerance(float(scale.sum())),
        max_iter=opt.max_iter,
        multiplier_passes=1,
        max_step=_SQP_MAX_STEP,
        warm=warm,
        hessian0=1.0 if thermal else grad_inf / (_UNCURVED_REACH * _SQP_MAX_STEP),
    )
    status = {
        own_sqp.SQPStatus.OPTIMAL: SolveStatus.OPTIMAL,
        own_sqp.SQPStatus.ITERATION_LIMIT: SolveStatus.ITERATION_LIMIT,
    }.get(res.status, SolveStatus.SOLVER_STOPPED)
    return res.x * scale, res.iterations, res.evaluations, status, res.message, OwnRun(res, scale, nlp.ev)


def _sqp(ev: _Evaluator, h_start, h_min, opt):
    """One SLSQP (SciPy or NLopt) run on the constraints selected by ``ev.rows``."""
    if opt.solver == "nlopt":
        return _solve_nlopt(ev, h_start, h_min, opt)
    # SLSQP works on x = h / h_start: all variables near 1, the objective near 1.
    scale = h_start.copy()
    t0 = float(scale.sum())
    ev.col_scale = scale
    ev.h_min = h_min

    def fun(x):
        return float(x @ scale) / t0

    def grad(x):
        return scale / t0

    constraints = [
        {
            "type": "ineq",
            "fun": lambda x: ev.con(x * scale),
            "jac": lambda x: ev.jacobian(x * scale)[0],
        },
    ]
    if opt.zero_end_acceleration:
        constraints.append(
            {
                "type": "eq",
                "fun": lambda x: ev.eq(x * scale),
                "jac": lambda x: ev.jacobian(x * scale)[1],
            }
        )
    res = minimize(
        fun,
        np.ones_like(h_start),
        jac=grad,
        method="SLSQP",
        constraints=constraints,
        options={"maxiter": opt.max_iter, "ftol": opt.tol},
    )
    if not (np.all(np.isfinite(res.x)) and float(res.x @ scale) <= 1e3 * t0):
        # SLSQP diverges so with more equalities than free directions (3 knots with zero end
        # accelerations): the start stands, and the status says why.
        return (
            h_start.copy(),
            int(res.nit),
            int(res.nfev),
            SolveStatus.SOLVER_STOPPED,
            f"SLSQP diverged: {res.message}",
        )
    res.x = res.x * scale
    status = (
        SolveStatus.OPTIMAL
        if res.status == 0
        else SolveStatus.ITERATION_LIMIT
        if res.status == 9
        else SolveStatus.SOLVER_STOPPED
    )
    return np.asarray(res.x), int(res.nit), int(res.nfev), status, str(res.message)


def _thermal_rows(problem: SplineProblem) -> np.ndarray:
    """Mask of the thermal rows of c, each distinct constraint once (casings duplicate points)."""
    rows = np.zeros(problem._n_con, dtype=bool)
    th = problem._blocks["thermal"]
    if th.stop > th.start:
        t = problem.thermal
        key = np.hstack([t.A, t.B, problem.resource[:, None], t.budget_rate[:, None]])
        first: dict[tuple, int] = {}  # each distinct row's first index (float equality, as np.unique)
        for i, row in enumerate(key.tolist()):
            first.setdefault(tuple(row), i)
        rows[th.start + np.fromiter(first.values(), dtype=np.intp)] = True
    return rows


def _initial_working_set(problem: SplineProblem, state: _State) -> np.ndarray:
    """Rows of c for the first SQP run, from the start ``state`` (the stretched initial shape).

    When the thermal budget binds at the start, the optimum is mostly a reshaping against it
    and few limits join: the thermal rows and the limit rows within _THERMAL_START_SLACK.
    When a limit binds, the optimum rides the limits almost everywhere — the structure of
    time-optimal path tracking (Bobrow, Dubowsky & Gibson 1985): accelerating, the torque that
    first caps λ̈ at the current λ̇; braking, the one that caps −λ̈; cruising, the velocity
    limit. So the set holds, at every check point, the row bounding λ̈ from above (where the
    start accelerates or cruises) and from below (where it brakes or cruises), at the start's
    λ̇, plus the velocity rows within _WORKING_SET_SLACK; a slack-only rule misses some rows
    that are far from active at the slower start and costs extra SQP rounds.
    """
    rows = _thermal_rows(problem)
    con, blocks = state.con, problem._blocks
    th = blocks["thermal"]
    limits = con[th.stop :]
    if th.stop > th.start and (limits.size == 0 or con[th].min() <= limits.min()):
        return rows | (con < _THERMAL_START_SLACK)
    # A thermal row whose allowance exceeds the heat by the whole budget·t_f (relative slack ≥
    # _THERMAL_FAR_SLACK) stays out like any far row (it joins if an iterate violates it): without
    # thermal rows the SQP needs no heat Jacobian and no Gauss–Newton term.
    rows[th] &= con[th] < _THERMAL_FAR_SLACK * state.t_f
    rows |= con < _LIMIT_START_SLACK
    rows[blocks["velocity"]] |= con[blocks["velocity"]] < _WORKING_SET_SLACK
    if problem.options.torque_limits:
        nl, n_j = problem._n_limit, problem.robot.n_joints
        ld = state.ld
        m = state.m[:, :nl].T
        rest = (state.c * (ld * ld) + state.visc_dq * ld + state.tau_c)[:, :nl].T
        t = problem.tlim
        # Row (p, j, side) bounds λ̈ by (±T_j − rest)/m_j: from above if side·m_j > 0.
        with np.errstate(divide="ignore", invalid="ignore"):
            b_up, b_lo = (t - rest) / m, (-t - rest) / m
        inf = np.inf
        cap_up = np.where(m > 0, b_up, inf), np.where(m < 0, b_lo, inf)  # λ̈ ≤ these
        cap_lo = np.where(m < 0, b_up, -inf), np.where(m > 0, b_lo, -inf)  # λ̈ ≥ these
        ldd = state.ldd[:nl]
        band = 0.2 * np.max(np.abs(ldd))
        p = np.arange(nl)
        for (cu, cl), pts, pick in ((cap_up, ldd >= -band, np.argmin), (cap_lo, ldd <= band, np.argmax)):
            both = np.stack([cu, cl])  # (2, nl, n): upper row, lower row
            flat = pick(both.transpose(1, 0, 2).reshape(nl, 2 * n_j), axis=1)
            side, j = np.divmod(flat, n_j)
            finite = np.isfinite(both[side, p, j])
            sel = pts & finite
            start = np.where(side == 0, blocks["torque_upper"].start, blocks["torque_lower"].start)
            rows[(start + p * n_j + j)[sel]] = True
    return rows


def _grown_working_set(problem: SplineProblem, state: _State) -> np.ndarray:
    """Rows to add after a run that ended at ``state`` violating constraints outside its set."""
    return state.con < _GROW_SLACK


def _solve_nlopt(ev: _Evaluator, h_start, h_min, opt):
    """NLopt's LD_SLSQP on x = h / h_start, like the SciPy path."""
    import nlopt

    n = h_start.size
    scale = h_start.copy()
    t0 = float(scale.sum())
    ev.col_scale = scale
    o = nlopt.opt(nlopt.LD_SLSQP, n)
    o.set_lower_bounds(h_min / scale)
    counter = {"n": 0}

    def f(x, grad):
        counter["n"] += 1
        if grad.size:
            grad[:] = scale / t0
        return float(x @ scale) / t0

    def g(result, x, grad):  # NLopt wants c(x) <= 0
        h = x * scale
        result[:] = -ev.con(h)
        if grad.size:
            grad[:] = -ev.jacobian(h)[0]

    o.set_min_objective(f)
    o.add_inequality_mconstraint(g, np.full(int(ev.rows.sum()), 1e-10))
    if opt.zero_end_acceleration:

        def geq(result, x, grad):
            h = x * scale
            result[:] = ev.eq(h)
            if grad.size:
                grad[:] = ev.jacobian(h)[1]

        o.add_equality_mconstraint(geq, np.full(2, 1e-10))
    o.set_ftol_rel(opt.tol)
    o.set_maxeval(opt.max_iter * 3)
    try:
        x = o.optimize(np.ones(n))
        code = o.last_optimize_result()
    except (nlopt.RoundoffLimited, RuntimeError, ValueError):
        x, code = np.ones(n), -1
    status = (
        SolveStatus.OPTIMAL
        if code in (nlopt.FTOL_REACHED, nlopt.XTOL_REACHED, nlopt.SUCCESS)
        else SolveStatus.ITERATION_LIMIT
        if code == nlopt.MAXEVAL_REACHED
        else SolveStatus.SOLVER_STOPPED
    )
    return np.asarray(x) * scale, counter["n"], counter["n"], status, f"nlopt result code {code}"
