"""The numerical optimum of report §4.2: cubic-spline time law, SQP, analytic gradients.

    min_h  t_f = Σ h_i
    s.t.   ∫(AΓ² + Bq̇²) dt − (T_max − γ − T_amb)·t_f ≤ p          (eq. 35; eq. 6 with p)
           |q̇_j| ≤ v_j,  |Γ_j| ≤ Γ_j^peak  at knots and between them, λ̇ ≥ 0,
           optionally λ̈(0) = λ̈(t_f) = 0,

with Γ from the path dynamics (eq. 37). The integral uses Gauss–Legendre points on each
spline piece (default) or the report's trapezoid rule on the knots (eq. 36). Gradients are
analytic (eqs. 38–39 extended to the moving quadrature points); the path coefficients are
interpolated by C² cubic splines in λ from one batched RNEA pass on a fine λ grid, so their
λ-derivatives are exact for the interpolant. The first iterate is the bang-zero-bang shape
stretched by dichotomy until every constraint holds (§4.2.2).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize, minimize_scalar

from ..path import JointPath, path_coefficients
from ..robot import RobotModel
from ..thermal import ThermalModel
from .bang_zero_bang import MotionDescriptor, bang_zero_bang
from .base import Profile
from .spline import SplineTimeLaw, knot_acceleration_sensitivity, knot_accelerations, local_time_law

__all__ = [
    "SplineOptions",
    "SplineResult",
    "SolveStatus",
    "SplineProblem",
    "InfeasibleBudgetError",
    "spline_optimum",
]


class SolveStatus(enum.Enum):
    """Outcome of a spline optimisation; ``.message`` reads well in a log."""

    OPTIMAL = "optimal"
    ITERATION_LIMIT = "iteration_limit"
    SOLVER_STOPPED = "solver_stopped"

    @property
    def message(self) -> str:
        return {
            "optimal": "converged: first-order optimality within tolerance",
            "iteration_limit": "stopped at the iteration limit; the profile is feasible, maybe not optimal",
            "solver_stopped": "the SQP solver stopped early; the best feasible profile found is returned",
        }[self.value]


class InfeasibleBudgetError(ValueError):
    """No duration of the motion meets the thermal budget; ``smallest_budget`` says what would."""

    def __init__(self, message: str, smallest_budget: np.ndarray | None = None) -> None:
        super().__init__(message)
        self.smallest_budget = smallest_budget


@dataclass(frozen=True)
class SplineOptions:
    """Settings of :func:`spline_optimum`."""

    knots: int = 30
    quadrature: Literal["gauss", "trapezoid"] = "gauss"
    gauss_points: int = 5
    limit_points_per_piece: int = 2  # limit checks between knots, besides the knots themselves
    zero_end_acceleration: bool = False
    velocity_limits: bool = True
    torque_limits: bool = True
    limit_margin: float = 1e-3  # fraction of each velocity/torque limit kept free between check points
    solver: Literal["scipy", "nlopt"] = "scipy"
    gradient: Literal["analytic", "finite-difference"] = "analytic"
    tol: float = 1e-9  # SLSQP ftol on t_f relative to the start of each SQP run
    max_iter: int = 300
    coefficient_grid: int = 401
    verify_dt: float = 1e-3  # dense re-check of the result (s); 0 disables

    def __post_init__(self) -> None:
        if not 3 <= self.knots <= 400:
            raise ValueError(f"knots: between 3 and 400, got {self.knots}")
        if self.quadrature not in ("gauss", "trapezoid"):
            raise ValueError(f"quadrature: 'gauss' or 'trapezoid', got {self.quadrature!r}")
        if self.solver not in ("scipy", "nlopt"):
            raise ValueError(f"solver: 'scipy' or 'nlopt', got {self.solver!r}")
        if self.gradient not in ("analytic", "finite-difference"):
            raise ValueError(f"gradient: 'analytic' or 'finite-difference', got {self.gradient!r}")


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
    stretch_after_verify: float = 1.0
    info: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return self.profile.duration


@dataclass(frozen=True)
class _Points:
    piece: np.ndarray
    tau: np.ndarray


def _gauss_nodes(k: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(k)
    return (x + 1) / 2, w / 2


class SplineProblem:
    """The NLP of one motion on fixed knots; :meth:`evaluate` gives values and Jacobians in h."""

    def __init__(
        self,
        robot: RobotModel,
        path: JointPath,
        thermal: ThermalModel | None,
        knots: np.ndarray,
        resource: np.ndarray | None = None,
        options: SplineOptions | None = None,
    ) -> None:
        self.robot = robot
        self.path = path
        self.thermal = thermal
        self.options = opt = options or SplineOptions()
        self.knots = np.asarray(knots, dtype=float)
        n = self.knots.size
        m = thermal.n_points if thermal is not None else 0
        self.resource = np.zeros(m) if resource is None else np.asarray(resource, dtype=float)
        if self.resource.shape != (m,):
            raise ValueError(
                f"resource: expected {m} values (one per thermal point), got {self.resource.shape}"
            )

        grid = np.linspace(0.0, 1.0, opt.coefficient_grid)
        coef = path_coefficients(robot, path, grid)
        self._coef_spline = CubicSpline(grid, np.hstack([coef.m, coef.c, coef.g]), axis=0)
        self._coef_dspline = self._coef_spline.derivative()
        self.viscous = robot.viscous
        self.coulomb = robot.coulomb
        self.vlim = robot.velocity_limit * (1 - opt.limit_margin)
        self.tlim = robot.peak_torque * (1 - opt.limit_margin)

        # Points: the knots (τ = 0 of each piece, τ = 1 of the last) and evenly spaced points
        # inside each piece carry the limit checks; the Gauss nodes carry the heat integral.
        gx, gw = _gauss_nodes(opt.gauss_points)
        pieces = np.arange(n - 1)
        inside = np.arange(1, opt.limit_points_per_piece + 1) / (opt.limit_points_per_piece + 1)
        self.points = _Points(
            np.concatenate([pieces, [n - 2], np.repeat(pieces, inside.size), np.repeat(pieces, gx.size)]),
            np.concatenate([np.zeros(n - 1), [1.0], np.tile(inside, n - 1), np.tile(gx, n - 1)]),
        )
        self._n_knot_pts = n
        self._n_limit = n + (n - 1) * inside.size
        self._inner = np.ones(self._n_limit, dtype=bool)
        self._inner[[0, n - 1]] = False
        self._gauss_w = np.tile(gw, n - 1)
        self.n_var = n - 1

    # ----- the model along the path at the check points -----------------------------------
    def _along_path(self, lam: np.ndarray) -> dict[str, np.ndarray]:
        lam = np.clip(lam, 0.0, 1.0)
        s = self.path.sample(lam)
        n = self.robot.n_joints
        v = self._coef_spline(lam)
        dv = self._coef_dspline(lam)
        return {
            "dq": s.dq,
            "ddq": s.ddq,
            "m": v[:, :n],
            "c": v[:, n : 2 * n],
            "g": v[:, 2 * n :],
            "dm": dv[:, :n],
            "dc": dv[:, n : 2 * n],
            "dg": dv[:, 2 * n :],
        }

    def constraint_blocks(self) -> dict[str, slice]:
        """Where each family of constraints sits in the vector returned by :meth:`evaluate`."""
        n_pts, n_j = self._n_limit, self.robot.n_joints
        sizes = [("thermal", self.thermal.n_points if self.thermal is not None else 0)]
        sizes.append(("velocity", n_pts if self.options.velocity_limits else 0))
        sizes.append(("torque_upper", n_pts * n_j if self.options.torque_limits else 0))
        sizes.append(("torque_lower", n_pts * n_j if self.options.torque_limits else 0))
        sizes.append(("monotone", int(self._inner.sum())))
        out, start = {}, 0
        for name, size in sizes:
            out[name] = slice(start, start + size)
            start += size
        return out

    def evaluate(self, h: np.ndarray, with_jacobian: bool = True, rows: np.ndarray | None = None):
        """Objective t_f, constraints c(h) ≥ 0 (normalised), equalities, and Jacobians in h.

        Returns ``(t_f, c, eq, jac, jac_eq)``, or ``(t_f, c, eq, extra)`` without Jacobians.
        ``rows`` (bool mask over c) restricts the Jacobian to those constraints.
        """
        h = np.asarray(h, dtype=float)
        knots, pts = self.knots, self.points
        acc = knot_accelerations(knots, h)
        loc = local_time_law(knots, h, acc, pts.piece, pts.tau)
        along = self._along_path(loc.lam)
        ld, ldd = loc.lam_dot[:, None], loc.lam_ddot[:, None]
        dq, ddq = along["dq"], along["ddq"]
        qd = dq * ld
        torque = (
            along["m"] * ldd
            + along["c"] * ld**2
            + along["g"]
            + self.viscous * qd
            # λ̇ ≥ 0 is a constraint, so q̇_j has the sign of Q'_j (eq. 39): Coulomb friction is
            # smooth in h, including at the end points where the motion starts from rest.
            + self.coulomb * np.sign(dq)
        )
        t_f = float(h.sum())
        t_scale = max(t_f, 1e-3)
        blocks = self.constraint_blocks()
        c = np.empty(blocks["monotone"].stop)
        heat = None
        if self.thermal is not None:
            heat, weights = self._heat(h, torque, qd)
            budget = self.thermal.budget_rate
            c[blocks["thermal"]] = (budget * t_f + self.resource - heat) / budget
        nl = self._n_limit
        kappa_j = np.abs(dq[:nl]) / self.vlim
        jstar = np.argmax(kappa_j, axis=1)
        lim = np.arange(nl)
        kappa = kappa_j[lim, jstar]
        if self.options.velocity_limits:
            c[blocks["velocity"]] = 1.0 - loc.lam_dot[:nl] * kappa
        if self.options.torque_limits:
            ratio = (torque[:nl] / self.tlim).ravel()
            c[blocks["torque_upper"]] = 1.0 - ratio
            c[blocks["torque_lower"]] = 1.0 + ratio
        # Monotone time law; the two end points are at rest by construction (λ̇ ≡ 0 there).
        inner = self._inner
        c[blocks["monotone"]] = loc.lam_dot[:nl][inner] * t_scale
        eq = np.array([acc[0], acc[-1]]) * t_scale**2 if self.options.zero_end_acceleration else None
        if not with_jacobian:
            return t_f, c, eq, {"heat": heat, "torque": torque}

        # d(λ, λ̇, λ̈)/dh at every point: direct through h_i plus through Λ̈_i, Λ̈_{i+1}.
        dacc = knot_acceleration_sensitivity(knots, h, acc)
        n_var = self.n_var
        a0, a1 = dacc[pts.piece], dacc[pts.piece + 1]
        every = np.arange(pts.piece.size)

        def total(partials):
            ph, pa0, pa1 = partials
            out = pa0[:, None] * a0 + pa1[:, None] * a1
            out[every, pts.piece] += ph
            return out

        d_lam, d_ld, d_ldd = total(loc.dlam), total(loc.dlam_dot), total(loc.dlam_ddot)
        # ∂Γ = g_lam ∂λ + g_ld ∂λ̇ + g_ldd ∂λ̈ (eq. 38 with the quadrature points moving in λ).
        g_lam = along["dm"] * ldd + along["dc"] * ld**2 + along["dg"] + self.viscous * ddq * ld
        g_ld = 2 * along["c"] * ld + self.viscous * dq
        g_ldd = along["m"]
        rows = np.ones(c.size, dtype=bool) if rows is None else rows
        jac = np.zeros((int(rows.sum()), n_var))
        at = 0

        def put(block: str, values_fn) -> None:
            nonlocal at
            mask = rows[blocks[block]]
            k = int(mask.sum())
            if k:
                jac[at : at + k] = values_fn(mask)
            at += k

        if self.thermal is not None:
            d_heat = self._heat_jacobian(
                torque, qd, weights, d_lam, d_ld, d_ldd, g_lam, g_ld, g_ldd, ddq, dq, ld
            )
            put("thermal", lambda mk: ((budget[:, None] - d_heat) / budget[:, None])[mk])
        if self.options.velocity_limits:
            dkappa = np.sign(dq[lim, jstar]) * ddq[lim, jstar] / self.vlim[jstar]
            put(
                "velocity",
                lambda mk: (
                    -(
                        kappa[mk, None] * d_ld[:nl][mk]
                        + (loc.lam_dot[:nl] * dkappa)[mk, None] * d_lam[:nl][mk]
                    )
                ),
            )
        if self.options.torque_limits:
            n_j = self.robot.n_joints

            def d_ratio(mk: np.ndarray) -> np.ndarray:
                p, j = np.divmod(np.flatnonzero(mk), n_j)
                return (
                    g_lam[p, j, None] * d_lam[p] + g_ld[p, j, None] * d_ld[p] + g_ldd[p, j, None] * d_ldd[p]
                ) / self.tlim[j, None]

            put("torque_upper", lambda mk: -d_ratio(mk))
            put("torque_lower", d_ratio)
        put(
            "monotone",
            lambda mk: (
                d_ld[:nl][inner] * t_scale + loc.lam_dot[:nl][inner, None] * (1.0 if t_f > 1e-3 else 0.0)
            )[mk],
        )
        jac_eq = None
        if eq is not None:
            jac_eq = np.vstack([dacc[0], dacc[-1]]) * t_scale**2 + 2 * eq[:, None] / t_scale
        return t_f, c, eq, jac, jac_eq

    def _heat(self, h, torque, qd):
        f = torque**2 @ self.thermal.A.T + qd**2 @ self.thermal.B.T  # (P, m)
        nk, nl = self._n_knot_pts, self._n_limit
        if self.options.quadrature == "gauss":
            w = h[self.points.piece[nl:]] * self._gauss_w
            return w @ f[nl:], w
        w = np.zeros(nk)
        w[:-1] += h / 2
        w[1:] += h / 2
        return w @ f[:nk], w

    def _heat_jacobian(self, torque, qd, weights, d_lam, d_ld, d_ldd, g_lam, g_ld, g_ldd, ddq, dq, ld):
        """∂T(M)/∂h (m, n−1): Σ_p w_p ∂(AΓ² + Bq̇²)_p/∂h plus the ∂w_p/∂h term."""
        a, b = self.thermal.A, self.thermal.B
        nk, nl = self._n_knot_pts, self._n_limit
        sl = slice(nl, None) if self.options.quadrature == "gauss" else slice(0, nk)
        tq, vq = torque[sl], qd[sl]
        # Contract over the points first: (n, P) @ (P, K) products, never a (P, n, K) array.
        wt = 2 * weights[:, None] * tq
        x_t = (wt * g_lam[sl]).T @ d_lam[sl] + (wt * g_ld[sl]).T @ d_ld[sl] + (wt * g_ldd[sl]).T @ d_ldd[sl]
        wv = 2 * weights[:, None] * vq
        x_v = (wv * ddq[sl] * ld[sl]).T @ d_lam[sl] + (wv * dq[sl]).T @ d_ld[sl]
        f = tq**2 @ a.T + vq**2 @ b.T  # (P, m)
        if self.options.quadrature == "gauss":
            # ∂(h_i w_g)/∂h_k = w_g δ_ik: sum f·w_g over the nodes of each piece.
            dwf = np.zeros((self.n_var, f.shape[1]))
            np.add.at(dwf, self.points.piece[nl:], self._gauss_w[:, None] * f)
        else:
            dwf = 0.5 * (f[:-1] + f[1:])
        return a @ x_t + b @ x_v + dwf.T

    # ----- helpers for the solver -----------------------------------------------------------
    def feasible(self, h: np.ndarray, tol: float = 0.0) -> bool:
        _, c, _, _ = self.evaluate(h, with_jacobian=False)
        return bool(np.all(c >= -tol))

    def thermal_residual(self, h: np.ndarray) -> np.ndarray:
        """T(M) − budget·d(M) (K·s) per point for the spline with intervals h."""
        _, _, _, extra = self.evaluate(h, with_jacobian=False)
        return extra["heat"] - self.thermal.budget_rate * float(np.sum(h))


def _initial_shape(robot: RobotModel, path: JointPath, n_knots: int) -> tuple[np.ndarray, np.ndarray]:
    """Knots Λ at equal times of the nominal bang-zero-bang profile, and those equal intervals."""
    bzb = bang_zero_bang(robot, path, MotionDescriptor())
    law = bzb.time_law
    t = np.linspace(0.0, law.duration, n_knots)
    lam, _, _ = law.evaluate(t)
    lam[0], lam[-1] = 0.0, 1.0
    lam = np.maximum.accumulate(lam)
    if np.any(np.diff(lam) <= 0):  # pragma: no cover - a trapezoid is strictly increasing
        raise RuntimeError("bang-zero-bang time law is not strictly increasing")
    return lam, np.full(n_knots - 1, law.duration / (n_knots - 1))


def _stretch_until_feasible(problem: SplineProblem, h0: np.ndarray) -> tuple[np.ndarray, int]:
    """Dichotomy of §4.2.2 on the time scale k: the shortest k·h0 that satisfies every constraint."""
    evals = 0

    def ok(k: float) -> bool:
        nonlocal evals
        evals += 1
        return problem.feasible(k * h0)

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
    if hi is None:
        if problem.thermal is None:
            raise InfeasibleBudgetError(
                "no duration satisfies the velocity and torque limits along this path"
            )
        _raise_infeasible(problem, h0)
    if lo is None:  # pragma: no cover - feasible at any speed is impossible with T_max < ∞
        return hi * h0, evals
    while hi / lo > 1 + 1e-3:
        mid = math.sqrt(lo * hi)
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return hi * h0, evals


def _raise_infeasible(problem: SplineProblem, h0: np.ndarray) -> None:
    """Explain why no stretch of the initial shape is feasible, with the smallest budget."""
    limits_only = SplineProblem(problem.robot, problem.path, None, problem.knots, None, problem.options)
    try:
        h_fast, _ = _stretch_until_feasible(limits_only, h0)
    except InfeasibleBudgetError:
        raise InfeasibleBudgetError(
            "no duration satisfies the velocity and torque limits along this path (e.g. a gravity torque "
            "above a joint's peak torque)"
        ) from None
    if problem.thermal is None:  # pragma: no cover - then the limits-only stretch would have succeeded
        raise InfeasibleBudgetError("no duration satisfies the limits")
    k_fast = float(h_fast.sum() / h0.sum())

    def excess(logk: float) -> float:
        return float(np.max(problem.thermal_residual(math.exp(logk) * h0) - problem.resource))

    best = minimize_scalar(
        excess, bounds=(math.log(k_fast), math.log(k_fast) + math.log(1e6)), method="bounded"
    )
    k_best = math.exp(best.x)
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


def _fd_jacobian(fun, x, f0, step=1e-7):
    jac = np.empty((f0.size, x.size))
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = step * max(1.0, abs(x[k]))
        jac[:, k] = (fun(x + e) - f0) / e[k]
    return jac


def _evaluator(problem: SplineProblem, gradient: str, rows: np.ndarray):
    """Memoised ``h -> (t_f, c, eq, jac[rows], jac_eq)``, analytic or by finite differences."""
    cache: dict[bytes, tuple] = {}

    def ev(h: np.ndarray) -> tuple:
        key = h.tobytes()
        if key not in cache:
            cache.clear()
            if gradient == "analytic":
                cache[key] = problem.evaluate(h, rows=rows)
            else:
                t_f, c, eq, _ = problem.evaluate(h, with_jacobian=False)
                jac = _fd_jacobian(lambda x: problem.evaluate(x, with_jacobian=False)[1][rows], h, c[rows])
                jac_eq = (
                    _fd_jacobian(lambda x: problem.evaluate(x, with_jacobian=False)[2], h, eq)
                    if eq is not None
                    else None
                )
                cache[key] = (t_f, c, eq, jac, jac_eq)
        return cache[key]

    return ev


# Constraints whose normalised slack exceeds this at the current point are left out of the
# SQP's working set: thousands of far-from-active limit checks cost the QP sub-problem more
# than they inform it. Every constraint is re-checked after each solve.
_WORKING_SET_SLACK = 0.7


def _sqp(ev, h_start, h_min, opt, working):
    """One SLSQP (SciPy or NLopt) run on the constraints selected by ``working``."""
    if opt.solver == "nlopt":
        return _solve_nlopt(ev, h_start, h_min, opt, working)
    # SLSQP works on x = h / h_start: all variables near 1, the objective near 1.
    scale = h_start.copy()
    t0 = float(scale.sum())

    def fun(x):
        return float(x @ scale) / t0

    def grad(x):
        return scale / t0

    constraints = [
        {
            "type": "ineq",
            "fun": lambda x: ev(x * scale)[1][working],
            "jac": lambda x: ev(x * scale)[3] * scale,
        },
    ]
    if opt.zero_end_acceleration:
        constraints.append(
            {"type": "eq", "fun": lambda x: ev(x * scale)[2], "jac": lambda x: ev(x * scale)[4] * scale}
        )
    res = minimize(
        fun,
        np.ones_like(h_start),
        jac=grad,
        method="SLSQP",
        bounds=[(h_min / hs, None) for hs in scale],
        constraints=constraints,
        options={"maxiter": opt.max_iter, "ftol": opt.tol},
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


def spline_optimum(
    robot: RobotModel,
    path: JointPath,
    thermal: ThermalModel | None,
    resource: np.ndarray | None = None,
    options: SplineOptions | None = None,
) -> SplineResult:
    """The shortest spline time law along ``path`` under the thermal budget and the limits.

    ``resource`` is p of eq. (6) in K·s per thermal point; ``None`` means 0 — the motion on
    its own respects T_max. Raises :class:`InfeasibleBudgetError` when no duration can.
    """
    opt = options or SplineOptions()
    knots, h0 = _initial_shape(robot, path, opt.knots)
    problem = SplineProblem(robot, path, thermal, knots, resource, opt)
    h_init, n_evals = _stretch_until_feasible(problem, h0)
    h_min = 1e-4 * h_init.min()
    n_thermal = thermal.n_points if thermal is not None else 0

    h, iterations, status, message = h_init, 0, SolveStatus.SOLVER_STOPPED, ""
    best = h_init
    c = problem.evaluate(h_init, with_jacobian=False)[1]
    working = np.zeros(c.size, dtype=bool)
    rounds: list[tuple[int, int, int, float]] = []
    for _ in range(8):
        working = working | (c < _WORKING_SET_SLACK)
        working[:n_thermal] = True
        ev = _evaluator(problem, opt.gradient, working)
        h, nit, nfev, status, message = _sqp(ev, h, h_min, opt, working)
        rounds.append((int(working.sum()), nit, nfev, float(h.sum())))
        iterations += nit
        n_evals += nfev
        c = problem.evaluate(h, with_jacobian=False)[1]
        if np.all(c >= -1e-9):
            best = h
            if np.all(working | (c >= _WORKING_SET_SLACK)):
                break  # nothing outside the working set came near its limit
        elif np.all(working | (c >= 0)):
            break  # the solver itself ended infeasible on its own constraints
    ev = _evaluator(problem, opt.gradient, working)
    ends_ok = not opt.zero_end_acceleration or np.max(np.abs(ev(best)[2])) <= 1e-6
    if best is h_init or not ends_ok:
        status = SolveStatus.SOLVER_STOPPED if status is SolveStatus.OPTIMAL else status
    stretch = 1.0
    if opt.verify_dt > 0:
        best, stretch = _verify_and_stretch(robot, path, thermal, problem.resource, knots, best, opt)
    law = SplineTimeLaw(knots, best)
    heat = problem.evaluate(best, with_jacobian=False)[3]["heat"]
    return SplineResult(
        profile=Profile(law, path, robot, generator="spline"),
        status=status,
        iterations=iterations,
        evaluations=n_evals,
        initial_duration=float(h_init.sum()),
        heat=heat if heat is not None else np.zeros(0),
        resource=problem.resource,
        stretch_after_verify=stretch,
        info={"solver_message": message, "rounds": rounds, "constraints": int(working.size)},
    )


def _solve_nlopt(ev, h_start, h_min, opt, working):
    """NLopt's LD_SLSQP on x = h / h_start, like the SciPy path."""
    import nlopt

    n = h_start.size
    scale = h_start.copy()
    t0 = float(scale.sum())
    o = nlopt.opt(nlopt.LD_SLSQP, n)
    o.set_lower_bounds(h_min / scale)
    counter = {"n": 0}

    def f(x, grad):
        counter["n"] += 1
        if grad.size:
            grad[:] = scale / t0
        return float(x @ scale) / t0

    def g(result, x, grad):  # NLopt wants c(x) <= 0
        _, c, _, jac, _ = ev(x * scale)
        result[:] = -c[working]
        if grad.size:
            grad[:] = -jac * scale

    o.set_min_objective(f)
    o.add_inequality_mconstraint(g, np.full(int(working.sum()), 1e-10))
    if opt.zero_end_acceleration:

        def geq(result, x, grad):
            _, _, eq, _, jeq = ev(x * scale)
            result[:] = eq
            if grad.size:
                grad[:] = jeq * scale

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


# Tolerances of the dense re-check. The limits are sampled values, exact up to rounding. The
# thermal integral of the check is a trapezoid sum on its own grid: at 1 ms it is ~1e-5 off
# (curvature of Γ², and sign(q̇) = 0 at the two rest samples), far less accurate than the
# optimiser's Gauss–Legendre rule, so it only guards against gross errors.
DENSE_LIMIT_TOL = 1e-9
DENSE_THERMAL_TOL = 1e-4


def dense_violation(
    robot: RobotModel,
    path: JointPath,
    thermal: ThermalModel | None,
    resource: np.ndarray,
    law: SplineTimeLaw,
    dt: float,
    velocity_limits: bool = True,
    torque_limits: bool = True,
) -> dict[str, float]:
    """Largest relative violation per constraint family on a ``dt`` grid, by direct RNEA (≤ 0: none)."""
    t = law.grid(dt)
    lam, ld, ldd = law.evaluate(t)
    coef = path_coefficients(robot, path, np.clip(lam, 0, 1))
    qd = coef.joint_velocity(ld)
    tau = coef.torque(ld, ldd)
    out = {}
    if velocity_limits:
        out["velocity"] = float(np.max(np.abs(qd) / robot.velocity_limit - 1))
    if torque_limits:
        out["torque"] = float(np.max(np.abs(tau) / robot.peak_torque - 1))
    if thermal is not None:
        heat = thermal.heat(t, tau, qd)
        scale = thermal.budget_rate * law.duration
        out["thermal"] = float(np.max((heat - thermal.budget_rate * law.duration - resource) / scale))
    return out


def _dense_ok(violation: dict[str, float]) -> bool:
    return all(v <= (DENSE_THERMAL_TOL if k == "thermal" else DENSE_LIMIT_TOL) for k, v in violation.items())


def _verify_and_stretch(robot, path, thermal, resource, knots, h, opt):
    """Re-check the result on a dense grid by direct RNEA; stretch time minimally if needed."""
    step = 1e-5
    stretch = 1.0
    for _ in range(30):
        law = SplineTimeLaw(knots, h * stretch)
        violation = dense_violation(
            robot, path, thermal, resource, law, opt.verify_dt, opt.velocity_limits, opt.torque_limits
        )
        if _dense_ok(violation):
            return h * stretch, stretch
        stretch = 1.0 + step
        step *= 2
    raise RuntimeError(f"the optimised profile violates its constraints on the dense check grid: {violation}")


__all__ += ["dense_violation"]
