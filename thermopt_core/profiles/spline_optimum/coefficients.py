"""Interpolants of the path coefficients m, c, g of eq. (37) in λ, with exact λ-derivatives."""

from __future__ import annotations

import copy
import functools
import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import CubicSpline

from ...path import JointPath, ViaPointPath, path_coefficients
from ...robot import RobotModel

if TYPE_CHECKING:
    from .problem import SplineProblem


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

    def derivative(self, aux: tuple, n_points: int | None = None) -> np.ndarray:
        """λ-derivatives (3n, P) at the points of the call that returned ``aux`` (its first
        ``n_points`` if given)."""
        r, t = aux
        if n_points is not None:
            r, t = r[:n_points], t[:n_points]
        nc = self.n_cols
        dv = r[:, :nc] * (3 * t)
        dv += 2 * r[:, nc : 2 * nc]
        dv *= t
        dv += r[:, 2 * nc : 3 * nc]
        return np.ascontiguousarray(dv.T)


# Largest Σ_k |a_k| / max |f| of a piece's monomial coefficients for which the monomial form is used,
# and the relative size (an ulp) below which trailing monomial terms are dropped.
_MONOMIAL_GROWTH = 8.0
_ULP = 2.0**-52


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
    x ∈ [−1, 1] and the monomial basis (as accurate there as the Chebyshev one for these entire
    functions, and its Vandermonde rows are one cumulative product).
    A point outside its piece (a trial time law running backwards) sends the whole call to the
    global interpolant.
    """

    def __init__(self, robot: RobotModel, path: JointPath, problem: SplineProblem) -> None:
        self._robot, self._path, self._grid = robot, path, problem.options.coefficient_grid
        self._global: _CoefficientSplines | None = None
        knots = problem.knots
        n_pieces = knots.size - 1
        width = np.diff(knots)
        self._bind_points(problem)
        # Node counts tried in turn (each a batched RNEA pass): 12 first, and if its series' terms
        # from degree 6 on are all negligible, its first 8 terms (what an 8-node interpolant, the
        # cheapest to evaluate, would give to ~1e-12) in the monomial basis.
        for n_nodes in (12, 16, 24, 32, 48):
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
        if n_nodes == 12 and np.all(np.abs(cheb[:, 6:]) <= 1e-12 * scale + 1e-300):
            n_nodes, cheb = 8, cheb[:, :8]
            to_mono = _chebyshev_tables(8)[2]
        mono = to_mono @ cheb  # (pieces, nodes, 3n)
        # m, c, g are entire in λ (trigonometric in q, linear in λ on a straight path), so their
        # monomial coefficients in x ∈ [−1, 1] stay bounded (Cauchy): Σ_k |a_k| ≈ max |f|, and the
        # monomial form evaluates as accurately as the Chebyshev one (cheaper: no recurrence).
        # Kept only when that holds (else Chebyshev), with the trailing terms dropped whose sum is
        # below an ulp of each column's scale.
        col_scale = scale + 1e-300
        if np.max(np.abs(mono).sum(axis=1) / col_scale) <= _MONOMIAL_GROWTH:
            tail = np.cumsum(np.abs(mono)[:, ::-1], axis=1)[:, ::-1]  # Σ_{k' ≥ k} |a_k'|
            negligible = np.all(tail <= _ULP * col_scale, axis=(0, 2))
            keep = int(np.argmax(negligible)) if negligible.any() else n_nodes
            keep = max(keep, 2)
            self._basis, c = "monomial", mono[:, :keep]
            dc = c[:, 1:] * np.arange(1, keep)[None, :, None] * (2.0 / width)[:, None, None]
        else:  # pragma: no cover - not met on the robots' paths (Σ|a_k| / max|f| ≤ 1.6 measured)
            self._basis, c = "chebyshev", cheb
            dc = np.polynomial.chebyshev.chebder(cheb, axis=1) * (2.0 / width)[:, None, None]
        # λ-derivatives at the knots (each piece's left end, and the last knot at λ = 1).
        knot_dv = np.vstack([self._local(dc, -1.0), self._local(dc[-1:], 1.0)])
        # Stored transposed, coefficients last: (pieces, 3n, nodes); knot values (3n, knots).
        self._c = np.ascontiguousarray(c.transpose(0, 2, 1))
        self._dc = np.ascontiguousarray(dc.transpose(0, 2, 1))
        self._knot_values = np.ascontiguousarray(values[nodes.size :].T)
        self._knot_derivatives = np.ascontiguousarray(knot_dv.T)
        self.n_cols = values.shape[1]
        self._knots = knots
        self._half_width = width / 2
        self._c_rows: np.ndarray | None = None  # (pieces, k, 3n), for values_at

    def _bind_points(self, problem: SplineProblem) -> None:
        """The point layout of ``problem``: the knots, then the inner limit points, then the Gauss
        nodes (each piece-major), so that each group is (pieces, points per piece)."""
        knots, piece, nl = problem.knots, problem.points.piece, problem._n_limit
        n_pieces, n_k = knots.size - 1, knots.size
        width = np.diff(knots)
        self._n_k, self._n_in = n_k, nl - n_k
        self._groups = ((nl - n_k) // n_pieces, (piece.size - nl) // n_pieces)
        others = piece[n_k:]
        self._scale = 2.0 / width[others]
        self._shift = 2.0 * knots[others] / width[others] + 1.0

    def for_points(self, problem: SplineProblem) -> _PieceChebyshev:
        """The same interpolant for the points of ``problem`` (same knots, other limit points)."""
        other = copy.copy(self)
        other._bind_points(problem)
        return other

    def _local(self, c: np.ndarray, x: float) -> np.ndarray:
        """Σ_k c[:, k] φ_k(x) at one x for every piece of c (pieces, k, 3n)."""
        k = np.arange(c.shape[1])
        phi = np.cos(k * np.arccos(x)) if self._basis == "chebyshev" else x**k
        return np.einsum("k,pkj->pj", phi, c)

    def _vander(self, x: np.ndarray, k: int) -> np.ndarray:
        """φ_j(x) for j < k, (k, len(x))."""
        vander = np.empty((k, x.size))
        vander[0] = 1.0
        vander[1] = x
        if self._basis == "monomial":  # x^(f+i) = x^(i+1)·x^(f−1): the rows by doubling blocks
            done = 2
            while done < k:
                more = min(done - 1, k - done)
                np.multiply(vander[1 : 1 + more], vander[done - 1], out=vander[done : done + more])
                done += more
            return vander
        x2, tmp = 2 * x, np.empty_like(x)
        for j in range(2, k):  # T_j = 2x T_{j−1} − T_{j−2}, in place
            np.multiply(x2, vander[j - 1], out=tmp)
            np.subtract(tmp, vander[j - 2], out=vander[j])
        return vander

    def _assemble(
        self, knot_part: np.ndarray, vander: np.ndarray, c: np.ndarray, limit_only: bool = False
    ) -> np.ndarray:
        """(3n, P): the knots' values, then each group's (pieces, 3n, k) @ (pieces, k, points);
        with ``limit_only`` the knots and the limit points only, (3n, P_limit)."""
        n_k, n_in = self._n_k, self._n_in
        (g_in, g_q), n_p, k = self._groups, c.shape[0], c.shape[2]
        out = np.empty((self.n_cols, n_k + (n_in if limit_only else vander.shape[1])))
        out[:, :n_k] = knot_part
        v = vander[:k, :n_in].reshape(k, n_p, g_in).transpose(1, 0, 2)
        np.matmul(c, v, out=out[:, n_k : n_k + n_in].reshape(self.n_cols, n_p, g_in).transpose(1, 0, 2))
        if limit_only:
            return out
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

    def values_at(self, lam: np.ndarray) -> np.ndarray:
        """Values (3n, N) at any ``lam`` (N,) in [0, 1], each from the polynomial of its own piece
        (λ on a knot: the piece it starts), for the dense re-check's samples."""
        lam = np.asarray(lam, dtype=float)
        n_pieces = self._c.shape[0]
        piece = np.clip(np.searchsorted(self._knots, lam, side="right") - 1, 0, n_pieces - 1)
        x = (lam - self._knots[piece]) / self._half_width[piece] - 1.0
        vander = np.ascontiguousarray(self._vander(x, self._c.shape[2]).T)  # (N, k)
        if self._c_rows is None:
            self._c_rows = np.ascontiguousarray(self._c.transpose(0, 2, 1))  # (pieces, k, 3n)
        out = np.empty((lam.size, self.n_cols))
        # the samples of a monotone law come piece by piece: one product per run of a piece
        starts = np.flatnonzero(np.diff(piece, prepend=-1))
        ends = np.append(starts[1:], lam.size)
        for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
            np.matmul(vander[a:b], self._c_rows[piece[a]], out=out[a:b])
        return out.T

    def limit_values(self, lam: np.ndarray) -> np.ndarray:
        """Values (3n, P_limit) at the knots and the limit points only, ``lam`` (P_limit,)."""
        x = lam[self._n_k :] * self._scale[: self._n_in]
        x -= self._shift[: self._n_in]
        if x.max() > 1.1 or x.min() < -1.1:
            if self._global is None:
                self._global = _CoefficientSplines(self._robot, self._path, self._grid)
            return self._global(lam)[0]
        return self._assemble(self._knot_values, self._vander(x, self._c.shape[2]), self._c, True)

    def derivative(self, aux: tuple, n_points: int | None = None) -> np.ndarray:
        """λ-derivatives (3n, P) at the points of the call that returned ``aux``; with
        ``n_points`` = P_limit at the knots and the limit points only (they come first)."""
        vander, fallback = aux
        if vander is None:
            return self._global.derivative(fallback, n_points)
        limit_only = n_points is not None and n_points == self._n_k + self._n_in
        if n_points is not None and not limit_only and n_points != self._n_k + vander.shape[1]:
            raise ValueError(f"n_points: P_limit or every point, got {n_points}")
        return self._assemble(self._knot_derivatives, vander, self._dc, limit_only)
