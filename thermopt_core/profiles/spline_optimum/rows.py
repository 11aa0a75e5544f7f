"""What the spline problem evaluates where: its points, the state at one h, and the index plans
that assemble the Jacobian rows of a working set (used by :mod:`.problem`)."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .problem import SplineProblem


# The λ̇ ≥ 0 rows ask λ̇·t_f ≥ this: above the solver's feasibility tolerance (1e-9), so a row
# the SQP meets keeps λ̇ > 0 at its point, and a crawl's check point at the exact minimum of its
# piece's λ̇ (:mod:`.checkpoints`) keeps the whole piece moving forward. A crawl at 1e-8 / t_f
# instead of at rest changes nothing measurable.
MONOTONE_FLOOR = 1e-8


@dataclass(frozen=True)
class _Points:
    """Each point's spline piece and its fraction τ ∈ [0, 1] of the piece, both (P,)."""

    piece: np.ndarray
    tau: np.ndarray


def _uniform_inner(n_knots: int, k: int) -> np.ndarray:
    """k evenly spaced fractions inside each of the n − 1 pieces, (n − 1, k)."""
    return np.tile(np.arange(1, k + 1) / (k + 1), (n_knots - 1, 1))


@functools.cache
def _gauss_nodes(k: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(k)
    return (x + 1) / 2, w / 2


# Row and column of each entry of a flattened 3 × 3 block.
_BLOCK_ROWS, _BLOCK_COLS = np.divmod(np.arange(9), 3)


class _State:
    """Everything :class:`SplineProblem` computed at one h, kept for the Jacobian."""

    __slots__ = (
        "h", "t_f", "t_scale", "acc", "diag", "hi", "s_lam", "s_ld", "lam", "ld", "ldd", "coef_aux", "m",
        "c", "tau_c", "dq", "ddq", "visc_dq", "qd", "torque", "kappa", "dkappa", "weights", "heat", "con",
        "eq", "partials", "hull",
    )  # fmt: skip


class _RowPlan:
    """Index arrays that assemble the Jacobian rows selected by a mask over c.

    The Jacobian is W @ Q with Q = [∂Λ̈/∂h; I; 1ᵀ] (2n × (n−1)): a limit row at a point of piece
    i has x_a0, x_a1 in columns i, i + 1 (through the knot accelerations), x_h in column n + i
    (h_i directly) and, for λ̇ ≥ 0, λ̇ in the last column (through t_f); the limit rows are
    assembled from those entries directly (:meth:`SplineProblem._jacobian`), the thermal rows
    (dense in W) by the product.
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
        # into the (n, 3, P) array of ∂Γ/∂(h_i, a0, a1), raveled: one row per direction; without
        # thermal rows the partials are taken at the limit points only, P = P_limit
        p_all = problem.points.piece.size if rows[blocks["thermal"]].any() else problem._n_limit
        self.n_points = p_all
        self.tq_flat = tq_j * 3 * p_all + tq_p + p_all * np.arange(3)[:, None]
        tlim = problem.tlim[tq_j]
        self.tq_fac = np.concatenate([-1 / tlim[: up.size], 1 / tlim[up.size :]])
        self.mono = problem._inner_idx[np.flatnonzero(rows[blocks["monotone"]])]
        self.hull = np.flatnonzero(rows[blocks["monotone_hull"]])  # rows of that block
        self.hull_pieces = problem._hull_pieces[self.hull]
        points = np.concatenate([self.vel, tq_p, self.mono]).astype(np.intp)
        n_th, n_lim = self.thermal.size, points.size + self.hull.size
        self.n_limit_rows = n_lim
        self.n_rows = n_th + n_lim
        # the piece of each limit row's point (a hull row's own piece): its (h_i, a0, a1) are
        # h_i, Λ̈_i, Λ̈_{i+1}
        pc = np.concatenate([problem.points.piece[points], self.hull_pieces]).astype(np.intp)
        self.limit_piece = pc
        self.limit_h_flat = np.arange(n_lim) * (n - 1) + pc  # entry (row, h_i) of the limit block
        if n_th:
            th = problem.thermal
            scale = -1.0 / problem._budget[self.thermal]
            self.heat_a = th.A[self.thermal] * scale[:, None]  # −A / budget, rows of the plan
            self.heat_b = th.B[self.thermal] * scale[:, None]
