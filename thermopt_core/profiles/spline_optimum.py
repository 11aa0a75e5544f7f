"""The numerical optimum of report §4.2: cubic-spline time law, SQP, analytic gradients.

    min_h  t_f = Σ h_i
    s.t.   ∫(AΓ² + Bq̇²) dt − (T_max − γ − T_amb)·t_f ≤ p          (eq. 35; eq. 6 with p)
           |q̇_j| ≤ v_j,  |Γ_j| ≤ Γ_j^peak  at knots and between them, λ̇ ≥ 0,
           optionally λ̈(0) = λ̈(t_f) = 0,

with Γ from the path dynamics (eq. 37). The integral uses Gauss–Legendre points on each
spline piece (default) or the report's trapezoid rule on the knots (eq. 36). Gradients are
analytic (eqs. 38–39 extended to the moving quadrature points); the path coefficients come
from one batched RNEA pass and are interpolated in λ — per spline piece by a polynomial on a
straight path, by C² cubic splines on a fine grid otherwise — so their λ-derivatives are
exact for the interpolant. The first iterate is the bang-zero-bang shape stretched by
dichotomy until every constraint holds (§4.2.2); the dichotomy runs on the closed form of the
constraints under a uniform time scaling, from a single evaluation.

Speed (a 30-knot 6-DOF motion solves in ~13–17 ms): the default solver is the SQP of
:mod:`._sqp` (DAQP sub-problems; the Hessian is the Gauss–Newton part of the thermal rows'
Hessian, Σ w_p (AΓ² + Bq̇²) being a sum of squares whose Jacobians the constraint Jacobian
already forms, plus a damped BFGS correction), which needs 8–11 iterations where SLSQP, its
BFGS starting from the identity, needs 19–35. Only the constraints near activity enter the
SQP (a working set, grown inside the SQP when an iterate violates others), the Jacobian is
computed only at accepted iterates, and BLAS runs on one thread during a solve. SciPy's and
NLopt's SLSQP stay selectable (``SplineOptions.solver``).
"""

from __future__ import annotations

import collections
import contextlib
import copy
import dataclasses
import enum
import functools
import math
import threading
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.linalg import lapack
from scipy.optimize import minimize, minimize_scalar

from ..errors import InvalidInput, ThermoptError
from ..path import JointPath, LinearPath, ViaPointPath, path_coefficients
from ..robot import RobotModel
from ..thermal import ThermalModel
from . import _sqp as own_sqp
from .bang_zero_bang import MotionDescriptor, bang_zero_bang
from .base import Profile
from .spline import SplineTimeLaw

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


class InfeasibleBudgetError(ThermoptError, ValueError):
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
    solver: Literal["sqp", "scipy", "nlopt"] = "sqp"
    gradient: Literal["analytic", "finite-difference"] = "analytic"
    # "sqp": the QP-predicted decrease and the complementarity, relative to t_f; SLSQP: its
    # ftol on t_f relative to the start of each run (t_f to ~2e-7)
    tol: float = 1e-7
    max_iter: int = 300
    coefficient_grid: int = 401  # λ grid of the cubic interpolant of m, c, g (paths other than straight)
    verify_dt: float = 1e-3  # dense re-check of the result (s); 0 disables

    def __post_init__(self) -> None:
        if not 3 <= self.knots <= 400:
            raise InvalidInput(f"knots: between 3 and 400, got {self.knots}")
        if self.quadrature not in ("gauss", "trapezoid"):
            raise InvalidInput(f"quadrature: 'gauss' or 'trapezoid', got {self.quadrature!r}")
        if self.solver not in ("sqp", "scipy", "nlopt"):
            raise InvalidInput(f"solver: 'sqp', 'scipy' or 'nlopt', got {self.solver!r}")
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
    stretch_after_verify: float = 1.0
    info: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return self.profile.duration


@dataclass(frozen=True)
class _Points:
    piece: np.ndarray
    tau: np.ndarray


@functools.cache
def _gauss_nodes(k: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(k)
    return (x + 1) / 2, w / 2


class _CoefficientSplines:
    """m, c, g of eq. (37) stacked, (3n, P), as piecewise cubics in λ with their λ-derivatives.

    One batched RNEA pass (:func:`path_coefficients`) on a fine λ grid, then C² (not-a-knot)
    cubic splines through it, one per smooth segment of the path: a via-point path's Q‴ jumps
    at its knots, so c has kinks there (m and g jumps in higher derivatives), and a single
    spline across them is ~1e-4 off.
    Evaluation gathers each point's cubic from one table and runs Horner's scheme.
    """

    def __init__(self, robot: RobotModel, path: JointPath, n_grid: int) -> None:
        breaks = (
            np.asarray(path.knots, dtype=float) if isinstance(path, ViaPointPath) else np.array([0.0, 1.0])
        )
        grids = [
            np.linspace(a, b, max(4, math.ceil((n_grid - 1) * (b - a))) + 1)
            for a, b in zip(breaks[:-1], breaks[1:], strict=True)
        ]
        coef = path_coefficients(robot, path, np.concatenate(grids))
        values = np.hstack([coef.m, coef.c, coef.g])
        pieces, left, start = [], [], 0
        for grid in grids:
            pieces.append(CubicSpline(grid, values[start : start + grid.size], axis=0).c)  # (4, k, 3n)
            left.append(grid[:-1])
            start += grid.size
        c = np.concatenate(pieces, axis=1)
        self.n_cols = c.shape[2]
        # One row per grid interval: the four coefficients (highest power first) side by side.
        self._table = np.ascontiguousarray(c.transpose(1, 0, 2).reshape(c.shape[1], 4 * self.n_cols))
        self._left = np.concatenate(left)
        self._uniform = len(grids) == 1

    def __call__(self, lam: np.ndarray) -> tuple[np.ndarray, tuple]:
        """Values (3n, P) at ``lam`` in [0, 1], and what :meth:`derivative` needs."""
        k = self._left.size
        if self._uniform:
            i = np.minimum((lam * k).astype(np.intp), k - 1)
        else:
            i = np.maximum(np.searchsorted(self._left, lam, side="right") - 1, 0)
        t = (lam - self._left[i])[:, None]
        r = np.take(self._table, i, axis=0)
        nc = self.n_cols
        v = r[:, :nc] * t
        v += r[:, nc : 2 * nc]
        v *= t
        v += r[:, 2 * nc : 3 * nc]
        v *= t
        v += r[:, 3 * nc :]
        return np.ascontiguousarray(v.T), (r, t)

    def derivative(self, aux: tuple) -> np.ndarray:
        """λ-derivatives (3n, P) at the points of the call that returned ``aux``."""
        r, t = aux
        nc = self.n_cols
        dv = r[:, :nc] * (3 * t)
        dv += 2 * r[:, nc : 2 * nc]
        dv *= t
        dv += r[:, 2 * nc : 3 * nc]
        return np.ascontiguousarray(dv.T)


@functools.cache
def _chebyshev_tables(n_nodes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chebyshev nodes x_k on [−1, 1], the map from values there to the series' coefficients,
    and the map from those to monomial coefficients."""
    xk = np.cos(np.pi * (np.arange(n_nodes) + 0.5) / n_nodes)
    from_values = np.linalg.inv(np.polynomial.chebyshev.chebvander(xk, n_nodes - 1))
    to_mono = np.zeros((n_nodes, n_nodes))
    for j in range(n_nodes):  # column j: T_j in monomials
        mono = np.polynomial.chebyshev.cheb2poly(np.eye(n_nodes)[j])
        to_mono[: mono.size, j] = mono
    return xk, from_values, to_mono


class _PieceChebyshev:
    """m, c, g of eq. (37) along a straight path, per spline piece as a polynomial in λ.

    On a straight joint path m, c, g are analytic in λ, and on each piece [Λ_i, Λ_{i+1}] of the
    fixed knots an interpolant through a few Chebyshev nodes is accurate to ~1e-15 (the number
    of nodes grows until the series' last coefficients say so). The knots themselves sit at
    fixed λ (constant values); every other point stays in its piece while the time law is
    monotone, so two small products per piece evaluate them all, in the local variable
    x ∈ [−1, 1] (monomials of degree ≤ 7 there lose at most two digits to the Chebyshev form).
    A point outside its piece (a trial time law running backwards) sends the whole call to the
    global interpolant.
    """

    def __init__(self, robot: RobotModel, path: JointPath, problem: SplineProblem) -> None:
        self._robot, self._path, self._grid = robot, path, problem.options.coefficient_grid
        self._global: _CoefficientSplines | None = None
        knots, piece, nl = problem.knots, problem.points.piece, problem._n_limit
        n_pieces, n_k = knots.size - 1, knots.size
        width = np.diff(knots)
        # The other points, in their order: the inner limit points, then the Gauss nodes (each
        # piece-major), so that each group is (pieces, points per piece).
        self._n_k, self._n_in = n_k, nl - n_k
        self._groups = ((nl - n_k) // n_pieces, (piece.size - nl) // n_pieces)
        others = piece[n_k:]
        self._scale = 2.0 / width[others]
        self._shift = 2.0 * knots[others] / width[others] + 1.0
        for n_nodes in (8, 12, 16, 24, 32, 48):
            xk, from_values, to_mono = _chebyshev_tables(n_nodes)
            nodes = knots[:-1, None] + (xk[None, :] + 1) / 2 * width[:, None]
            coef = path_coefficients(robot, path, np.concatenate([nodes.ravel(), knots]))
            values = np.hstack([coef.m, coef.c, coef.g])
            cheb = from_values @ values[: nodes.size].reshape(n_pieces, n_nodes, -1)
            # The last two coefficients bound the truncation error; m, c, g each on its own scale.
            fam = values.shape[1] // 3
            scale = np.repeat(np.abs(values).reshape(-1, 3, fam).max(axis=(0, 2)), fam)
            if np.all(np.abs(cheb[:, -2:]) <= 1e-12 * scale + 1e-300):
                break
        if n_nodes > 8:  # long pieces (few knots): stay with the better-conditioned Chebyshev basis
            self._basis, c = "chebyshev", cheb
            dc = np.polynomial.chebyshev.chebder(cheb, axis=1) * (2.0 / width)[:, None, None]
        else:
            self._basis, c = "monomial", to_mono @ cheb  # (pieces, nodes, 3n)
            dc = c[:, 1:] * np.arange(1, n_nodes)[None, :, None] * (2.0 / width)[:, None, None]
        # λ-derivatives at the knots (each piece's left end, and the last knot at λ = 1).
        knot_dv = np.vstack([self._local(dc, -1.0), self._local(dc[-1:], 1.0)])
        # Stored transposed, coefficients last: (pieces, 3n, nodes); knot values (3n, knots).
        self._c = np.ascontiguousarray(c.transpose(0, 2, 1))
        self._dc = np.ascontiguousarray(dc.transpose(0, 2, 1))
        self._knot_values = np.ascontiguousarray(values[nodes.size :].T)
        self._knot_derivatives = np.ascontiguousarray(knot_dv.T)
        self.n_cols = values.shape[1]

    def _local(self, c: np.ndarray, x: float) -> np.ndarray:
        """Σ_k c[:, k] φ_k(x) at one x for every piece of c (pieces, k, 3n)."""
        k = np.arange(c.shape[1])
        phi = np.cos(k * np.arccos(x)) if self._basis == "chebyshev" else x**k
        return np.einsum("k,pkj->pj", phi, c)

    def _vander(self, x: np.ndarray, k: int) -> np.ndarray:
        """φ_j(x) for j < k, (k, len(x))."""
        vander = np.empty((k, x.size))
        vander[0] = 1.0
        if self._basis == "monomial":
            vander[1:] = x
            return np.cumprod(vander, axis=0, out=vander)
        vander[1] = x
        for j in range(2, k):
            vander[j] = 2 * x * vander[j - 1] - vander[j - 2]
        return vander

    def _assemble(self, knot_part: np.ndarray, vander: np.ndarray, c: np.ndarray) -> np.ndarray:
        """(3n, P): the knots' values, then each group's (pieces, 3n, k) @ (pieces, k, points)."""
        n_k, n_in = self._n_k, self._n_in
        (g_in, g_q), n_p, k = self._groups, c.shape[0], c.shape[2]
        out = np.empty((self.n_cols, n_k + vander.shape[1]))
        out[:, :n_k] = knot_part
        v = vander[:k, :n_in].reshape(k, n_p, g_in).transpose(1, 0, 2)
        np.matmul(c, v, out=out[:, n_k : n_k + n_in].reshape(self.n_cols, n_p, g_in).transpose(1, 0, 2))
        v = vander[:k, n_in:].reshape(k, n_p, g_q).transpose(1, 0, 2)
        np.matmul(c, v, out=out[:, n_k + n_in :].reshape(self.n_cols, n_p, g_q).transpose(1, 0, 2))
        return out

    def __call__(self, lam: np.ndarray) -> tuple[np.ndarray, tuple]:
        x = lam[self._n_k :] * self._scale
        x -= self._shift
        if x.max() > 1.1 or x.min() < -1.1:
            if self._global is None:
                self._global = _CoefficientSplines(self._robot, self._path, self._grid)
            v, aux = self._global(lam)
            return v, (None, aux)
        vander = self._vander(x, self._c.shape[2])  # (k, P − knots)
        return self._assemble(self._knot_values, vander, self._c), (vander, None)

    def derivative(self, aux: tuple) -> np.ndarray:
        """λ-derivatives (3n, P) at the points of the call that returned ``aux``."""
        vander, fallback = aux
        if vander is None:
            return self._global.derivative(fallback)
        return self._assemble(self._knot_derivatives, vander, self._dc)


# Row and column of each entry of a flattened 3 × 3 block.
_BLOCK_ROWS, _BLOCK_COLS = np.divmod(np.arange(9), 3)


class _State:
    """Everything :class:`SplineProblem` computed at one h, kept for the Jacobian."""

    __slots__ = (
        "h", "t_f", "t_scale", "acc", "diag", "hi", "s_lam", "s_ld", "lam", "ld", "ldd", "coef_aux", "m",
        "c", "tau_c", "dq", "ddq", "visc_dq", "qd", "torque", "kappa", "dkappa", "weights", "heat", "con",
        "eq", "partials",
    )  # fmt: skip


class _RowPlan:
    """Index arrays that assemble the Jacobian rows selected by a mask over c.

    The Jacobian is W @ Q with Q = [∂Λ̈/∂h; I; 1ᵀ] (2n × (n−1)): a limit row at a point of piece
    i has x_a0, x_a1 in columns i, i + 1 (through the knot accelerations), x_h in column n + i
    (h_i directly) and, for λ̇ ≥ 0, λ̇ in the last column (through t_f).
    """

    def __init__(self, problem: SplineProblem, rows: np.ndarray) -> None:
        blocks, n_j, n = problem._blocks, problem.robot.n_joints, problem.knots.size
        self.rows = np.flatnonzero(rows)
        self.thermal = np.flatnonzero(rows[blocks["thermal"]])
        self.vel = np.flatnonzero(rows[blocks["velocity"]])
        up = np.flatnonzero(rows[blocks["torque_upper"]])
        lo = np.flatnonzero(rows[blocks["torque_lower"]])
        tq = np.concatenate([up, lo])  # point-major: p·n + j
        tq_p, tq_j = np.divmod(tq, n_j)
        p_all = problem.points.piece.size
        # into the (n, 3, P) array of ∂Γ/∂(h_i, a0, a1), raveled: one row per direction
        self.tq_flat = tq_j * 3 * p_all + tq_p + p_all * np.arange(3)[:, None]
        tlim = problem.tlim[tq_j]
        self.tq_fac = np.concatenate([-1 / tlim[: up.size], 1 / tlim[up.size :]])
        self.mono = problem._inner_idx[np.flatnonzero(rows[blocks["monotone"]])]
        points = np.concatenate([self.vel, tq_p, self.mono]).astype(np.intp)
        n_th, n_lim = self.thermal.size, points.size
        self.n_limit_rows = n_lim
        self.n_rows = n_th + n_lim
        pc = problem.points.piece[points]
        start = (n_th + np.arange(n_lim)) * (2 * n)
        mono_rows = start[n_lim - self.mono.size :]
        self.w_index = np.concatenate([start + pc, start + pc + 1, start + n + pc, mono_rows + 2 * n - 1])
        if n_th:
            th = problem.thermal
            scale = -1.0 / problem._budget[self.thermal]
            self.heat_a = th.A[self.thermal] * scale[:, None]  # −A / budget, rows of the plan
            self.heat_b = th.B[self.thermal] * scale[:, None]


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
        self.options = opt = options or SplineOptions()
        self.knots = np.asarray(knots, dtype=float)
        n = self.knots.size
        self._check_resource(thermal, resource)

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
        self._n_limit = nl = n + (n - 1) * inside.size
        self._inner = np.ones(self._n_limit, dtype=bool)
        self._inner[[0, n - 1]] = False
        self._inner_idx = np.flatnonzero(self._inner)
        self._gauss_w = np.tile(gw, n - 1)
        self.n_var = n - 1

        # Eq. (34) as constant maps of h and of the slopes ΔΛ/h: d = D s, diag(C) = E h.
        self._dk = np.diff(self.knots)
        self._eye = np.eye(n - 1)
        self._d_of_s = np.zeros((n, n - 1))
        self._d_of_s[pieces, pieces] = 6.0
        self._d_of_s[pieces + 1, pieces] = -6.0
        self._diag_of_h = np.abs(self._d_of_s) / 3.0

        # h-independent parts of eq. (33) at every point (τ fixed within its piece):
        # λ = Λ_i u + Λ_{i+1} τ + h_i² (a0 α0 + a1 α1), λ̇ = ΔΛ_i / h_i + h_i (a0 β0 + a1 β1),
        # λ̈ = a0 u + a1 τ with u = 1 − τ and a0, a1 the knot accelerations of the piece; the
        # three combinations of (a0, a1) come from one product with the knot accelerations.
        piece, tau = self.points.piece, self.points.tau
        p_all = piece.size
        u = 1.0 - tau
        self._u, self._w = u, tau
        self._al0, self._al1 = (u**3 - u) / 6, (tau**3 - tau) / 6
        self._be0, self._be1 = 1 / 6 - u**2 / 2, tau**2 / 2 - 1 / 6
        self._al01, self._be01 = np.stack([self._al0, self._al1]), np.stack([self._be0, self._be1])
        combine = np.zeros((3, p_all, n))
        for row, (c0, c1) in enumerate(((self._al0, self._al1), (self._be0, self._be1), (u, tau))):
            combine[row, np.arange(p_all), piece] = c0
            combine[row, np.arange(p_all), piece + 1] += c1
        self._combine = combine.reshape(3 * p_all, n)
        l0, l1 = self.knots[piece], self.knots[piece + 1]
        self._base = l0 * u + l1 * tau
        self._dl = l1 - l0
        self._ldd_x = np.stack([np.zeros(p_all), u, tau])  # ∂λ̈/∂(h_i, a0, a1)

        # Quadrature of the heat integral: points and ∂w_p/∂h_i (constant: w is linear in h).
        if opt.quadrature == "gauss":
            self._quad = slice(nl, p_all)
            dw = np.zeros((n - 1, p_all - nl))
            dw[piece[nl:], np.arange(p_all - nl)] = self._gauss_w
        else:
            self._quad = slice(0, n)
            dw = np.zeros((n - 1, n))
            dw[pieces, pieces] += 0.5
            dw[pieces, pieces + 1] += 0.5
        self._dweights = dw
        self._dweights_t = np.ascontiguousarray(dw.T)
        qp = piece[self._quad]
        self._by_piece_t = np.zeros((qp.size, n - 1))  # sums over the points of each piece
        self._by_piece_t[np.arange(qp.size), qp] = 1.0
        self._by_piece = np.ascontiguousarray(self._by_piece_t.T)
        # Piece i's point values depend on (h_i, a0 = Λ̈_i, a1 = Λ̈_{i+1}): positions n + i, i,
        # i + 1 of u = [Λ̈; h]; the flat indices of their 3 × 3 blocks in a (2n−1)² matrix.
        lifted = np.stack([n + pieces, pieces, pieces + 1], axis=1)
        self._lifted_flat = (lifted[:, :, None] * (2 * n - 1) + lifted[:, None, :]).ravel()

        # A straight path has constant Q' and Q'' = 0: precompute what depends on them only.
        self._const_path = None
        if isinstance(path, LinearPath):
            s = path.sample(np.zeros(p_all))
            self._const_path = self._path_terms(np.ascontiguousarray(s.dq.T), None)
            self._coef = _PieceChebyshev(robot, path, self)
        else:
            self._coef = _CoefficientSplines(robot, path, opt.coefficient_grid)
        self._bind(thermal, resource)

    @staticmethod
    def _check_resource(thermal: ThermalModel | None, resource: np.ndarray | None) -> np.ndarray:
        m = thermal.n_points if thermal is not None else 0
        out = np.zeros(m) if resource is None else np.asarray(resource, dtype=float)
        if out.shape != (m,):
            raise InvalidInput(f"resource: expected {m} values (one per thermal point), got {out.shape}")
        return out

    def _bind(self, thermal: ThermalModel | None, resource: np.ndarray | None) -> None:
        """Set what depends on the thermal model and the resource (the rest depends on the
        robot, the path, the knots and the options only)."""
        self.thermal = thermal
        self.resource = self._check_resource(thermal, resource)
        if thermal is not None:
            self._ab = np.vstack([thermal.A.T, thermal.B.T])  # (2n, m)
            self._budget = thermal.budget_rate
        self._blocks = self.constraint_blocks()
        self._n_con = self._blocks["monotone"].stop
        self._plans: dict[bytes, _RowPlan] = {}
        self._q: np.ndarray | None = None
        self._q_key: bytes | None = None

    def rebound(self, thermal: ThermalModel | None, resource: np.ndarray | None = None) -> SplineProblem:
        """The same problem (robot, path, knots, options) for another thermal model or resource,
        sharing everything that does not depend on them (the path coefficients above all)."""
        other = copy.copy(self)
        other._bind(thermal, resource)
        return other

    # ----- the model along the path at the check points -----------------------------------
    def _path_terms(self, dq: np.ndarray, ddq: np.ndarray | None):
        """Q'-dependent terms, each (n, P): Q', Q'', F_v Q', F_s sign(Q'); and (P_limit,) the
        velocity-limit κ = max_j |Q'_j| / v_j and ∂κ/∂λ."""
        nl = self._n_limit
        kappa_j = np.abs(dq[:, :nl]) / self.vlim[:, None]
        jstar = np.argmax(kappa_j, axis=0)
        lim = np.arange(nl)
        kappa = kappa_j[jstar, lim]
        dkappa = None
        if ddq is not None:
            dkappa = np.sign(dq[jstar, lim]) * ddq[jstar, lim] / self.vlim[jstar]
        # λ̇ ≥ 0 is a constraint, so q̇_j has the sign of Q'_j (eq. 39): Coulomb friction is
        # smooth in h, including at the end points where the motion starts from rest.
        visc, coul = self.viscous[:, None], self.coulomb[:, None]
        return dq, ddq, visc * dq, coul * np.sign(dq), kappa, dkappa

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

    def _state(self, h: np.ndarray) -> _State:
        """Values of the objective and constraints at h, with the intermediates the Jacobian needs."""
        s = _State()
        s.h = h = np.asarray(h, dtype=float)
        # Knot accelerations, eq. (34): C(h) Λ̈ = d(h), tridiagonal (LAPACK gtsv).
        s.diag = self._diag_of_h @ h
        *_, acc, info = lapack.dgtsv(h, s.diag, h, self._d_of_s @ (self._dk / h))
        if info != 0:  # pragma: no cover - C is strictly diagonally dominant for h > 0
            raise np.linalg.LinAlgError(f"tridiagonal solve failed (info={info})")
        s.acc = acc
        s.hi = hi = h[self.points.piece]
        p_all = hi.size
        s.s_lam, s.s_ld, s.ldd = (self._combine @ acc).reshape(3, p_all)
        s.lam = self._base + hi * hi * s.s_lam
        s.ld = ld = self._dl / hi + hi * s.s_ld
        lam = np.minimum(np.maximum(s.lam, 0.0), 1.0)
        v, s.coef_aux = self._coef(lam)  # (3n, P)
        n = self.robot.n_joints
        s.m, s.c = v[:n], v[n : 2 * n]
        if self._const_path is not None:
            dq, ddq, visc_dq, coul, kappa, dkappa = self._const_path
        else:
            ps = self.path.sample(lam)
            dq, ddq, visc_dq, coul, kappa, dkappa = self._path_terms(
                np.ascontiguousarray(ps.dq.T), np.ascontiguousarray(ps.ddq.T)
            )
        s.dq, s.ddq, s.visc_dq, s.kappa, s.dkappa = dq, ddq, visc_dq, kappa, dkappa
        s.qd = dq * ld
        # Γ = m λ̈ + c λ̇² + g + F_v Q' λ̇ + F_s sign(Q') (eq. 37), each (n, P).
        s.tau_c = v[2 * n :] + coul
        torque = s.m * s.ldd
        torque += s.c * (ld * ld)
        torque += s.tau_c
        torque += visc_dq * ld
        s.torque = torque
        s.t_f = t_f = float(h.sum())
        s.t_scale = t_scale = max(t_f, 1e-3)
        blocks, nl = self._blocks, self._n_limit
        con = np.empty(self._n_con)
        s.heat = s.weights = None
        if self.thermal is not None:
            q = self._quad
            s.weights = w = self._dweights_t @ h
            tq, vq = torque[:, q], s.qd[:, q]
            s.heat = self._ab.T @ np.concatenate([(tq * tq) @ w, (vq * vq) @ w])
            budget = self._budget
            con[blocks["thermal"]] = (budget * t_f + self.resource - s.heat) / budget
        if self.options.velocity_limits:
            con[blocks["velocity"]] = 1.0 - ld[:nl] * kappa
        if self.options.torque_limits:
            ratio = (torque[:, :nl] / self.tlim[:, None]).T.ravel()  # point-major
            con[blocks["torque_upper"]] = 1.0 - ratio
            con[blocks["torque_lower"]] = 1.0 + ratio
        # Monotone time law; the two end points are at rest by construction (λ̇ ≡ 0 there).
        con[blocks["monotone"]] = ld[self._inner_idx] * t_scale
        s.con = con
        s.eq = np.array([acc[0], acc[-1]]) * t_scale**2 if self.options.zero_end_acceleration else None
        return s

    def _plan(self, rows: np.ndarray) -> _RowPlan:
        key = rows.tobytes()
        plan = self._plans.get(key)
        if plan is None:
            if len(self._plans) > 16:
                self._plans.clear()
            plan = self._plans[key] = _RowPlan(self, rows)
        return plan

    def _q_buffer(self, col_scale: np.ndarray | None) -> np.ndarray:
        """Q = [∂Λ̈/∂h; I; 1ᵀ] of :class:`_RowPlan` with its columns scaled; rows [n:] filled."""
        key = None if col_scale is None else col_scale.tobytes()
        if self._q_key != key or self._q is None:
            n = self.knots.size
            q = np.empty((2 * n, n - 1))
            q[n : 2 * n - 1] = self._eye
            q[-1] = 1.0
            if col_scale is not None:
                q[n:] *= col_scale
            self._q, self._q_key = q, key
        return self._q

    def _acc_sensitivity(self, s: _State) -> np.ndarray:
        """∂Λ̈/∂h (n, n−1): C ∂Λ̈/∂h_k = ∂d/∂h_k − (∂C/∂h_k) Λ̈, one banded solve for all k."""
        h, acc = s.h, s.acc
        n = acc.size
        s6 = 6 * self._dk / (h * h)
        a0, a1 = acc[:-1], acc[1:]
        rhs = np.zeros((n, n - 1))
        flat = rhs.reshape(-1)
        # h_k appears in rows k and k+1 of C (2, 1 / 1, 2) and in d through the slope ΔΛ_k / h_k:
        # entries (k, k) and (k + 1, k), every n-th of the flat array from 0 and from n − 1.
        flat[::n] = -(s6 + 2 * a0 + a1)
        flat[n - 1 :: n] = s6 - (a0 + 2 * a1)
        *_, x, info = lapack.dgtsv(h, s.diag, h, rhs, overwrite_b=True)
        if info != 0:  # pragma: no cover - see _state
            raise np.linalg.LinAlgError(f"tridiagonal solve failed (info={info})")
        return x

    def _jacobian(
        self, s: _State, plan: _RowPlan, col_scale: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Rows ``plan`` of ∂c/∂h and ∂eq/∂h (eqs. 38–39 with the points moving in λ), each
        column times ``col_scale`` if given."""
        dacc = self._acc_sensitivity(s)  # (n, n−1)
        # Every point depends on h through (h_i, a0, a1) of its piece: ∂x/∂h = x_h e_i +
        # x_a0 ∂a0/∂h + x_a1 ∂a1/∂h. The partials of λ and λ̇ (λ̈ = a0 u + a1 τ), each (3, P):
        hi = s.hi
        hi2 = hi * hi
        lam_x = np.empty((3, hi.size))
        np.multiply(hi2, self._al01, out=lam_x[1:])
        np.multiply(2 * hi, s.s_lam, out=lam_x[0])
        ld_x = np.empty((3, hi.size))
        np.multiply(hi, self._be01, out=ld_x[1:])
        np.subtract(s.s_ld, self._dl / hi2, out=ld_x[0])
        ld = s.ld
        # ∂Γ = g_lam ∂λ + g_ld ∂λ̇ + m ∂λ̈ (eq. 38), per (direction, point, joint).
        n = self.robot.n_joints
        dv = self._coef.derivative(s.coef_aux)  # (3n, P)
        g_lam = dv[:n] * s.ldd
        g_lam += dv[n : 2 * n] * (ld * ld)
        g_lam += dv[2 * n :]
        if s.ddq is not None:
            g_lam += self.viscous[:, None] * s.ddq * ld
        g_ld = 2 * s.c * ld
        g_ld += s.visc_dq
        tq_x = g_lam[:, None, :] * lam_x  # (n, 3, P)
        tq_x += g_ld[:, None, :] * ld_x
        tq_x[:, 1:] += s.m[:, None, :] * self._ldd_x[1:]
        s.partials = (dacc, lam_x, ld_x, tq_x)

        n = self.knots.size
        w = np.zeros((plan.n_rows, 2 * n))
        n_th = plan.thermal.size
        if n_th:
            y = self._heat_jacobian(s, plan, lam_x, ld_x, tq_x)  # (rows, 3, n−1)
            y_h, y_0, y_1 = y[:, 0], y[:, 1], y[:, 2]
            w[:n_th, : n - 1] = y_0
            w[:n_th, 1:n] += y_1
            w[:n_th, n : 2 * n - 1] = y_h
            w[:n_th, -1] = 1.0
        if plan.n_limit_rows:
            parts = []
            if plan.vel.size:
                p = plan.vel
                val = -s.kappa[p] * ld_x[:, p]
                if s.dkappa is not None:
                    val -= (ld[p] * s.dkappa[p]) * lam_x[:, p]
                parts.append(val)
            if plan.tq_flat.size:
                parts.append(tq_x.reshape(-1)[plan.tq_flat] * plan.tq_fac)
            if plan.mono.size:
                parts.append(s.t_scale * ld_x[:, plan.mono])
            x_h, x_0, x_1 = np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]
            mono = ld[plan.mono] if s.t_f > 1e-3 else np.zeros(plan.mono.size)
            w.reshape(-1)[plan.w_index] = np.concatenate([x_0, x_1, x_h, mono])
        q = self._q_buffer(col_scale)
        if col_scale is None:
            q[:n] = dacc
        else:
            np.multiply(dacc, col_scale, out=q[:n])
        jac = w @ q
        jac_eq = None
        if s.eq is not None:
            jac_eq = np.vstack([dacc[0], dacc[-1]]) * s.t_scale**2 + 2 * s.eq[:, None] / s.t_scale
            if col_scale is not None:
                jac_eq *= col_scale
        return jac, jac_eq

    def _heat_jacobian(self, s: _State, plan: _RowPlan, lam_x, ld_x, tq_x):
        """The thermal rows ``plan.thermal`` of ∂c/∂h = 1 − ∂T(M)/∂h / budget, as (rows, 3, n−1):
        the parts of −∂T(M)/∂h / budget per piece through h_i, a0 and a1, with
        ∂T(M)/∂h = Σ_p w_p ∂(AΓ² + Bq̇²)_p/∂h + Σ_p (AΓ² + Bq̇²)_p ∂w_p/∂h."""
        q = self._quad
        n = self.robot.n_joints
        tq, vq = s.torque[:, q], s.qd[:, q]
        sum_w = self._by_piece_t * s.weights[:, None]  # Σ_p w_p (·) over each piece's points
        # Σ_p w_p 2Γ ∂Γ/∂(h_i, a0, a1) per joint and piece, (n, 3, n−1); then through A.
        z = (tq_x[:, :, q] * (2 * tq)[:, None, :]).reshape(3 * n, -1) @ sum_w
        z = z.reshape(n, 3, -1)
        z[:, 0] += (tq * tq) @ self._dweights_t
        y = (plan.heat_a @ z.reshape(n, -1)).reshape(-1, 3, z.shape[2])
        if s.ddq is None:
            # Straight path: q̇ = Q' λ̇ with Q' constant, so Bq̇² = λ̇² (B Q'²) per point.
            bq = plan.heat_b @ (s.dq[:, 0] * s.dq[:, 0])
            ld = s.ld[q]
            v = (ld_x[:, q] * (2 * ld)) @ sum_w  # (3, n−1)
            v[0] += (ld * ld) @ self._dweights_t
            y += bq[:, None, None] * v
        else:
            # ∂q̇ = Q'' λ̇ ∂λ + Q' ∂λ̇
            vq_x = s.dq[:, None, q] * ld_x[:, q] + s.ddq[:, None, q] * (s.ld[q] * lam_x[:, q])
            z = (vq_x * (2 * vq)[:, None, :]).reshape(3 * n, -1) @ sum_w
            z = z.reshape(n, 3, -1)
            z[:, 0] += (vq * vq) @ self._dweights_t
            y += (plan.heat_b @ z.reshape(n, -1)).reshape(-1, 3, z.shape[2])
        return y

    def _gauss_newton(
        self, s: _State, a: np.ndarray, b: np.ndarray, col_scale: np.ndarray | None = None
    ) -> np.ndarray:
        """Σ_p w_p Σ_j (2a_j ∇Γ_jp ∇Γ_jpᵀ + 2b_j ∇q̇_jp ∇q̇_jpᵀ) over the quadrature points, in h
        (its rows and columns times ``col_scale`` if given); at a state :meth:`_jacobian` has seen.

        With a_j = Σ_k λ_k A_kj / budget_k and b_j likewise for the multipliers λ of the thermal
        rows, this is the Gauss–Newton part of the Lagrangian's Hessian: the heat integral is a
        weighted sum of squares, and the part left out (the squares' own curvature, the
        weights' dependence on h) is what the SQP's BFGS correction learns. Every point's
        gradient lies in the span of its piece's (h_i, a0, a1): the sum is assembled as 3 × 3
        blocks per piece, then mapped through Q = [∂Λ̈/∂h; I].
        """
        dacc, lam_x, ld_x, tq_x = s.partials
        q = self._quad
        n = self.knots.size
        vq_x = s.dq[:, None, q] * ld_x[None, :, q]
        if s.ddq is not None:
            vq_x = vq_x + s.ddq[:, None, q] * (s.ld[q] * lam_x[:, q])[None]
        z = np.concatenate([tq_x[:, :, q], vq_x])  # (2n_j, 3, P_q)
        coef = np.concatenate([a, b])[:, None] * (2 * s.weights)[None, :]  # (2n_j, P_q)
        # The 3 × 3 blocks per point, entries (r, c) in the order of _BLOCK_ROWS/_BLOCK_COLS.
        blocks = np.einsum("jkp,jkp->kp", (z * coef[:, None, :])[:, _BLOCK_ROWS], z[:, _BLOCK_COLS])
        per_piece = blocks @ self._by_piece_t  # (9, n − 1)
        big = np.bincount(self._lifted_flat, weights=per_piece.T.ravel(), minlength=(2 * n - 1) ** 2)
        big = big.reshape(2 * n - 1, 2 * n - 1)
        lift = np.vstack([dacc, self._eye])
        if col_scale is not None:
            lift = lift * col_scale
        return lift.T @ big @ lift

    def _scaled(self, s: _State):
        """min c(k) over every c of :meth:`evaluate` for the time-scaled intervals k·h, in closed form.

        With h → k h, λ at each point is unchanged, λ̇ → λ̇/k and λ̈ → λ̈/k², so
        Γ = Γ_dyn/k² + Γ_v/k + Γ_c, the quadrature weights scale by k and the heat is a
        polynomial in k and 1/k.
        """
        nl = self._n_limit
        ld = s.ld
        tau_dyn = s.m * s.ldd + s.c * ld * ld
        tau_v = s.visc_dq * ld
        kv = float(np.max(ld[:nl] * s.kappa)) if self.options.velocity_limits else None
        a, b, c0 = (x[:, :nl] / self.tlim[:, None] for x in (tau_dyn, tau_v, s.tau_c))
        ld_in = float(np.min(ld[self._inner_idx])) if self._inner_idx.size else np.inf
        coef_heat = None
        if self.thermal is not None:
            q = self._quad
            ta, tb, tc, vq = tau_dyn[:, q], tau_v[:, q], s.tau_c[:, q], s.qd[:, q]
            terms = np.stack([ta * ta, 2 * ta * tb, tb * tb + 2 * ta * tc, 2 * tb * tc, tc * tc, vq * vq])
            sq = terms @ s.weights  # (6, n)
            a_m, b_m = self.thermal.A, self.thermal.B
            coef_heat = (a_m @ sq[0], a_m @ sq[1], a_m @ sq[2] + b_m @ sq[5], a_m @ sq[3], a_m @ sq[4])
        torque_limits = self.options.torque_limits

        def min_con(k):
            """min c at the scale k (float), or at each scale of an array k (K,) at once."""
            kk = np.asarray(k, dtype=float)
            kc = kk.reshape(-1, 1)  # (K, 1)
            out = ld_in * np.maximum(kc[:, 0] * s.t_f, 1e-3) / kc[:, 0]  # λ̇ ≥ 0 does not depend on k
            if coef_heat is not None:
                e3, e2, e1, e0, em = coef_heat
                heat = ((e3 / kc + e2) / kc + e1) / kc + e0 + em * kc  # (K, m)
                budget = self._budget
                out = np.minimum(out, np.min((budget * kc * s.t_f + self.resource - heat) / budget, axis=1))
            if kv is not None:
                out = np.minimum(out, 1.0 - kv / kc[:, 0])
            if torque_limits:
                kt = kc[:, :, None]
                ratio = (a / kt + b) / kt
                ratio += c0
                out = np.minimum(out, 1.0 - np.abs(ratio).reshape(kk.size, -1).max(axis=1))
            return float(out[0]) if kk.ndim == 0 else out

        return min_con

    def evaluate(self, h: np.ndarray, with_jacobian: bool = True, rows: np.ndarray | None = None):
        """Objective t_f, constraints c(h) ≥ 0 (normalised), equalities, and Jacobians in h.

        Returns ``(t_f, c, eq, jac, jac_eq)``, or ``(t_f, c, eq, extra)`` without Jacobians.
        ``rows`` (bool mask over c) restricts the Jacobian to those constraints.
        """
        s = self._state(h)
        if not with_jacobian:
            return s.t_f, s.con, s.eq, {"heat": s.heat, "torque": s.torque.T}
        rows = np.ones(self._n_con, dtype=bool) if rows is None else np.asarray(rows, dtype=bool)
        jac, jac_eq = self._jacobian(s, self._plan(rows))
        return s.t_f, s.con, s.eq, jac, jac_eq

    # ----- helpers for the solver -----------------------------------------------------------
    def feasible(self, h: np.ndarray, tol: float = 0.0) -> bool:
        return bool(np.all(self._state(h).con >= -tol))

    def thermal_residual(self, h: np.ndarray) -> np.ndarray:
        """T(M) − budget·d(M) (K·s) per point for the spline with intervals h."""
        s = self._state(h)
        return s.heat - self.thermal.budget_rate * s.t_f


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


# The dichotomy on the time scale runs on the closed form c(k) of SplineProblem._scaled (one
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


def _scale_search(min_con, rel_tol: float) -> tuple[float | None, float | None]:
    """(lo, hi) around the smallest feasible time scale, like :func:`_dichotomy`, on batches.

    ``min_con`` takes an array of scales: the powers of two that :func:`_dichotomy` would try
    in turn are evaluated at once (eight at a time), and its bisection is replaced by geometric
    grids of 32 points in the bracket until it is narrower than ``rel_tol``.
    """
    lo = hi = None
    if min_con(1.0) >= 0:
        hi = 1.0
        for start in range(1, 61, 8):
            ks = 2.0 ** -np.arange(start, min(start + 8, 61))
            bad = np.flatnonzero(min_con(ks) < 0)
            if bad.size:
                lo = float(ks[bad[0]])
                hi = 2 * lo
                break
            hi = float(ks[-1])
    else:
        lo = 1.0
        for start in range(1, 46, 8):
            ks = 2.0 ** np.arange(start, min(start + 8, 46))
            good = np.flatnonzero(min_con(ks) >= 0)
            if good.size:
                hi = float(ks[good[0]])
                lo = hi / 2
                break
            lo = float(ks[-1])
    if hi is None or lo is None:
        return lo, hi
    while hi / lo > 1 + rel_tol:
        ks = lo * (hi / lo) ** (np.arange(1, 32) / 32)
        good = np.flatnonzero(min_con(ks) >= 0)
        if good.size:
            hi = float(ks[good[0]])
            if good[0] > 0:
                lo = float(ks[good[0] - 1])
        else:
            lo = float(ks[-1])
    return lo, hi


def _stretch_until_feasible(problem: SplineProblem, h0: np.ndarray) -> tuple[np.ndarray, int]:
    """Dichotomy of §4.2.2 on the time scale k: the shortest k·h0 that satisfies every constraint."""
    min_con = problem._scaled(problem._state(h0))
    _, hi = _scale_search(min_con, _STRETCH_REL_TOL)
    evals = 1
    if hi is not None:
        # The closed form is exact up to rounding: confirm on the problem itself.
        for _ in range(4):
            evals += 1
            if problem.feasible(hi * h0):
                return hi * h0, evals
            hi *= 1 + 1e-9

        def direct(k: float) -> bool:  # pragma: no cover - rounding never disagrees this much
            nonlocal evals
            evals += 1
            return problem.feasible(k * h0)

        _, hi = _dichotomy(direct, 1e-3)  # pragma: no cover
        if hi is not None:  # pragma: no cover
            return hi * h0, evals
    if problem.thermal is None:
        raise InfeasibleBudgetError("no duration satisfies the velocity and torque limits along this path")
    _raise_infeasible(problem, h0)
    raise AssertionError("unreachable")  # pragma: no cover - _raise_infeasible raises


def _raise_infeasible(problem: SplineProblem, h0: np.ndarray) -> None:
    """Explain why no stretch of the initial shape is feasible, with the smallest budget."""
    limits_only = problem.rebound(None)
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
_GROW_SLACK = 0.3
# What the SQP sees of every constraint at a trial point outside the box h ≥ h_min.
_OUTSIDE_BOX = 1e3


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
# bound doubles after every full step that reaches it): the first QP step from the stretched
# bang-zero-bang shape overshoots otherwise, and the line search cuts it to a tenth.
_SQP_MAX_STEP = 0.3


def _solve_own(problem: SplineProblem, rows: np.ndarray, h_start, h_min, opt):
    """The SQP of :mod:`._sqp` with the thermal Gauss–Newton curvature; the working set grows inside."""
    nlp = _SplineNLP(problem, opt.gradient, rows, h_start)
    x0 = np.ones_like(h_start)
    thermal = nlp.ev.plan.thermal.size > 0
    res = own_sqp.sqp(
        nlp,
        x0,
        lower=np.full(h_start.size, h_min) / h_start,
        curvature=nlp.curvature if thermal else None,
        multipliers0=nlp.thermal_multipliers(x0) if thermal else None,
        tol=opt.tol,
        feas_tol=_FEASIBILITY_TOL,  # what a result is accepted with
        max_iter=opt.max_iter,
        multiplier_passes=1,
        max_step=_SQP_MAX_STEP,
    )
    status = {
        own_sqp.SQPStatus.OPTIMAL: SolveStatus.OPTIMAL,
        own_sqp.SQPStatus.ITERATION_LIMIT: SolveStatus.ITERATION_LIMIT,
    }.get(res.status, SolveStatus.SOLVER_STOPPED)
    return res.x * h_start, res.iterations, res.evaluations, status, res.message, nlp.ev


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
        _, first = np.unique(key, axis=0, return_index=True)
        rows[th.start + first] = True
    return rows


# A result is accepted when every constraint holds to this; SLSQP ends within about its ftol.
_FEASIBILITY_TOL = 1e-9
# Largest violation (normalised c) that _restore_feasibility repairs by stretching time.
_RESTORE_MAX_VIOLATION = 1e-5


def _restore_feasibility(problem: SplineProblem, state: _State) -> np.ndarray | None:
    """k·h for the smallest k ≥ 1 (to 0.1 % of k − 1) with every c(k·h) ≥ 0, or None."""
    violation = -float(state.con.min())
    if not 0 < violation <= _RESTORE_MAX_VIOLATION:
        return None
    min_con = problem._scaled(state)

    def ok(k: float) -> bool:
        return min_con(k) >= 0

    lo, hi = 0.0, violation
    while not ok(1 + hi):
        lo, hi = hi, 4 * hi
        if hi > 100 * _RESTORE_MAX_VIOLATION:
            return None
    while hi - lo > 1e-3 * hi:  # grids of 32 stretches in the bracket (one batched call each)
        mids = lo + (hi - lo) * np.arange(1, 32) / 32
        good = np.flatnonzero(min_con(1 + mids) >= 0)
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


@functools.cache
def _openblas_thread_setters() -> tuple:
    """``openblas_set_num_threads_local`` of the OpenBLAS builds bundled with NumPy and SciPy."""
    import ctypes
    import glob
    import os

    import scipy

    setters = []
    for module in (np, scipy):
        libs = os.path.join(os.path.dirname(os.path.dirname(module.__file__)), f"{module.__name__}.libs")
        for path in sorted(glob.glob(os.path.join(libs, "libscipy_openblas*"))):
            try:
                fn = ctypes.CDLL(path).openblas_set_num_threads_local
            except (OSError, AttributeError):  # pragma: no cover - another BLAS, or an old OpenBLAS
                continue
            fn.restype, fn.argtypes = ctypes.c_int, [ctypes.c_int]
            setters.append(fn)
    return tuple(setters)


@contextlib.contextmanager
def _single_threaded_blas():
    """BLAS on one thread, for the calling thread only, while the block runs.

    Every BLAS call here is small (the SLSQP kernel's QP on ~30 variables, products of a few
    hundred rows): OpenBLAS's worker threads only add synchronisation, and on a busy machine
    they make a solve 5–10 times slower. Without a bundled OpenBLAS this does nothing.
    """
    setters = _openblas_thread_setters()
    previous = [fn(1) for fn in setters]
    try:
        yield
    finally:
        for fn, n in zip(setters, previous, strict=True):
            fn(n)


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
    with _single_threaded_blas():
        return _spline_optimum(robot, path, thermal, resource, options)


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
    return dataclasses.replace(opt, solver="scipy", gradient="analytic", tol=0.0, max_iter=1, verify_dt=0.0)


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
        knots, h0 = _initial_shape(robot, path, opt.knots)
        template = SplineProblem(robot, path, None, knots, None, opt)
        with _setup_lock:
            _setup_cache[key] = (robot, path, template, h0)
            while len(_setup_cache) > _SETUP_CACHE_SIZE:
                _setup_cache.popitem(last=False)
    problem = template.rebound(thermal, resource)
    problem.options = opt
    return problem, h0.copy()


def _spline_optimum(robot, path, thermal, resource, options) -> SplineResult:
    opt = options or SplineOptions()
    problem, h0 = _setup(robot, path, thermal, resource, opt)
    knots = problem.knots
    h_init, n_evals = _stretch_until_feasible(problem, h0)
    h_min = 1e-4 * h_init.min()

    h, iterations, status, message = h_init, 0, SolveStatus.SOLVER_STOPPED, ""
    best = h_init
    state = problem._state(h_init)
    working = _initial_working_set(problem, state)
    rounds: list[tuple[int, int, int, float]] = []
    restored = None
    fallbacks = 0
    for _ in range(8):
        if opt.solver == "sqp":
            h, nit, nfev, status, message, ev = _solve_own(problem, working, h, h_min, opt)
            working = ev.rows
            if status is SolveStatus.SOLVER_STOPPED:
                # A sub-problem DAQP could not solve (seen from ~150 knots on) or a failed line
                # search: SciPy's SLSQP takes over from where the SQP stopped, on the same rows.
                ev = _Evaluator(problem, opt.gradient, working)
                h, nit2, nfev2, status, message2 = _sqp(
                    ev, h, h_min, dataclasses.replace(opt, solver="scipy")
                )
                nit, nfev, message = nit + nit2, nfev + nfev2, f"{message}; then SLSQP: {message2}"
                fallbacks += 1
        else:
            ev = _Evaluator(problem, opt.gradient, working)
            h, nit, nfev, status, message = _sqp(ev, h, h_min, opt)
        rounds.append((int(working.sum()), nit, nfev, float(h.sum())))
        iterations += nit
        n_evals += nfev
        state = ev.state(h)
        c = state.con
        # A local optimum of the problem on the working set that satisfies every other
        # constraint as well is a local optimum of the whole problem (the others inactive).
        if np.all(c >= -_FEASIBILITY_TOL):
            best = h
            break
        if np.all(working | (c >= 0)):
            # The solver ended infeasible on its own constraints; if only by about its
            # tolerance, the smallest uniform stretch of time makes the result feasible.
            restored = _restore_feasibility(problem, state)
            if restored is not None:
                best = restored
            break
        working = working | _grown_working_set(problem, state)
    best_state = problem._state(best)
    ends_ok = not opt.zero_end_acceleration or np.max(np.abs(best_state.eq)) <= 1e-6
    if best is h_init or not ends_ok:
        status = SolveStatus.SOLVER_STOPPED if status is SolveStatus.OPTIMAL else status
    stretch = 1.0
    if opt.verify_dt > 0:
        best, stretch = _verify_and_stretch(robot, path, thermal, problem.resource, knots, best, opt)
        if stretch != 1.0:
            best_state = problem._state(best)
    law = SplineTimeLaw(knots, best)
    heat = best_state.heat
    return SplineResult(
        profile=Profile(law, path, robot, generator="spline"),
        status=status,
        iterations=iterations,
        evaluations=n_evals,
        initial_duration=float(h_init.sum()),
        heat=heat if heat is not None else np.zeros(0),
        resource=problem.resource,
        stretch_after_verify=stretch,
        info={
            "solver_message": message,
            "rounds": rounds,
            "constraints": int(working.size),
            "restored": restored is not None,  # made feasible by a tiny stretch after the SQP
            "slsqp_fallbacks": fallbacks,  # rounds the own SQP handed to SciPy's SLSQP
        },
    )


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
    s = path.sample(np.clip(lam, 0, 1))
    qd = s.dq * ld[:, None]
    # Γ = RNEA(q, q̇, q̈) + F_v q̇ + F_s sign(q̇): one RNEA pass, the torque of eq. (37) directly.
    qdd = s.ddq * (ld * ld)[:, None] + s.dq * ldd[:, None]
    tau = robot.rnea(s.q, qd, qdd) + robot.viscous * qd + robot.coulomb * np.sign(qd)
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


def _rest_ends_flipped(knots: np.ndarray, h: np.ndarray) -> bool:
    """Whether λ̇ at t = 0 or t = t_f, zero by the spline's end conditions, comes out ≤ 0."""
    return bool(np.any(SplineTimeLaw(knots, h).end_rates() <= 0))


def _unflipped(knots: np.ndarray, h: np.ndarray, stretch: float) -> float:
    """``stretch``, nudged by at most ~1e-8 until the rest samples come out with λ̇ > 0."""
    for j in range(12):
        if not _rest_ends_flipped(knots, h * stretch):
            break
        stretch *= 1.0 + 1e-10 * (j + 1)
    return stretch


def _verify_and_stretch(robot, path, thermal, resource, knots, h, opt):
    """Re-check the result on a dense grid by direct RNEA; stretch time minimally if needed.

    The stretches tried are 1, 1 + 1e-5, 1 + 2e-5, 1 + 4e-5, …, less those too short to bring
    an excess joint velocity (∝ 1/stretch) under its limit. At the two rest samples λ̇ is zero
    only up to rounding, and a rounding error below zero turns sign(q̇), hence the Coulomb
    torque (≈ 10 % of the peak torque on the Rx90), against the motion the optimiser modelled
    there: such a check fails by chance. So each stretch is first nudged (by ≤ 1e-8) to one
    whose rest samples have λ̇ > 0, and a check that failed with flipped rest samples is
    repeated so nudged before a longer stretch is tried.
    """
    step = 1e-5
    # Nudged before the first check too: a check with flipped rest samples would fail by chance.
    stretch = _unflipped(knots, h, 1.0)
    for _ in range(30):
        law = SplineTimeLaw(knots, h * stretch)
        violation = dense_violation(
            robot, path, thermal, resource, law, opt.verify_dt, opt.velocity_limits, opt.torque_limits
        )
        if _dense_ok(violation):
            return h * stretch, stretch
        if _rest_ends_flipped(knots, h * stretch):
            nudged = _unflipped(knots, h, stretch)
            if nudged != stretch:
                stretch = nudged
                continue
        need = stretch * (1.0 + max(violation.get("velocity", 0.0), 0.0))
        while 1.0 + step < need and step < 2**29 * 1e-5:
            step *= 2
        stretch = _unflipped(knots, h, 1.0 + step)
        step *= 2
    raise RuntimeError(f"the optimised profile violates its constraints on the dense check grid: {violation}")


__all__ += ["dense_violation"]
