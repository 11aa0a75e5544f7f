"""The thermal rows' derivatives in h: the heat Jacobian and the Gauss–Newton part of the
Lagrangian's Hessian (eq. 4 as a weighted sum of squares), for :class:`.problem.SplineProblem`."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .rows import _BLOCK_COLS, _BLOCK_ROWS, _RowPlan, _State

if TYPE_CHECKING:
    from .problem import SplineProblem

__all__ = ["gauss_newton", "heat_jacobian"]


def heat_jacobian(problem: SplineProblem, s: _State, plan: _RowPlan, lam_x, ld_x, tq_x) -> np.ndarray:
    """The thermal rows ``plan.thermal`` of ∂c/∂h = 1 − ∂T(M)/∂h / budget, as (rows, 3, n−1):
    the parts of −∂T(M)/∂h / budget per piece through h_i, a0 and a1, with
    ∂T(M)/∂h = Σ_p w_p ∂(AΓ² + Bq̇²)_p/∂h + Σ_p (AΓ² + Bq̇²)_p ∂w_p/∂h."""
    q = problem._quad
    n = problem.robot.n_joints
    tq, vq = s.torque[:, q], s.qd[:, q]
    if problem.options.quadrature == "gauss":
        # Gauss nodes piece-major, g per piece with w_p = h_i·gw_k: the sums over each piece's
        # nodes are products with the g rule weights (no dense points × pieces matrix).
        n_p, gw = problem.knots.size - 1, problem._gauss_w[: problem.gauss_points]
        h = s.h

        def piece_sum(x: np.ndarray, weighted: bool = True) -> np.ndarray:
            """Σ_p w_p x_p (or Σ_p ∂w_p/∂h_i x_p without ``weighted``) per piece, (…, n − 1)."""
            out = x.reshape(*x.shape[:-1], n_p, -1) @ gw
            return out * h if weighted else out
    else:
        sum_w = problem._by_piece_t * s.weights[:, None]  # Σ_p w_p (·) over each piece's points

        def piece_sum(x: np.ndarray, weighted: bool = True) -> np.ndarray:
            return x @ sum_w if weighted else x @ problem._dweights_t

    # Σ_p w_p 2Γ ∂Γ/∂(h_i, a0, a1) per joint and piece, (n, 3, n−1); then through A.
    z = piece_sum(tq_x[:, :, q] * (2 * tq)[:, None, :])
    z[:, 0] += piece_sum(tq * tq, weighted=False)
    y = (plan.heat_a @ z.reshape(n, -1)).reshape(-1, 3, z.shape[2])
    if s.ddq is None:
        # Straight path: q̇ = Q' λ̇ with Q' constant, so Bq̇² = λ̇² (B Q'²) per point.
        bq = plan.heat_b @ (s.dq[:, 0] * s.dq[:, 0])
        ld = s.ld[q]
        v = piece_sum(ld_x[:, q] * (2 * ld))  # (3, n−1)
        v[0] += piece_sum(ld * ld, weighted=False)
        y += bq[:, None, None] * v
    else:
        # ∂q̇ = Q'' λ̇ ∂λ + Q' ∂λ̇
        vq_x = s.dq[:, None, q] * ld_x[:, q] + s.ddq[:, None, q] * (s.ld[q] * lam_x[:, q])
        z = piece_sum(vq_x * (2 * vq)[:, None, :])
        z[:, 0] += piece_sum(vq * vq, weighted=False)
        y += (plan.heat_b @ z.reshape(n, -1)).reshape(-1, 3, z.shape[2])
    return y


def gauss_newton(
    problem: SplineProblem, s: _State, a: np.ndarray, b: np.ndarray, col_scale: np.ndarray | None = None
) -> np.ndarray:
    """Σ_p w_p Σ_j (2a_j ∇Γ_jp ∇Γ_jpᵀ + 2b_j ∇q̇_jp ∇q̇_jpᵀ) over the quadrature points, in h
    (its rows and columns times ``col_scale`` if given); at a state :meth:`SplineProblem._jacobian` has seen.

    With a_j = Σ_k λ_k A_kj / budget_k and b_j likewise for the multipliers λ of the thermal
    rows, this is the Gauss–Newton part of the Lagrangian's Hessian: the heat integral is a
    weighted sum of squares, and the part left out (the squares' own curvature, the
    weights' dependence on h) is what the SQP's BFGS correction learns. Every point's
    gradient lies in the span of its piece's (h_i, a0, a1): the sum is assembled as 3 × 3
    blocks per piece, then mapped through Q = [∂Λ̈/∂h; I].
    """
    dacc, lam_x, ld_x, tq_x = s.partials
    q = problem._quad
    n = problem.knots.size
    if s.ddq is None:
        # Straight path: ∇q̇_j = Q'_j ∇λ̇ with Q' constant, so the velocity part is one term,
        # Σ_j b_j Q'_j² times Σ_p 2 w_p ∇λ̇ ∇λ̇ᵀ.
        vq_x = ld_x[None, :, q]
        b = np.array([b @ (s.dq[:, 0] * s.dq[:, 0])])
    else:
        vq_x = s.dq[:, None, q] * ld_x[None, :, q]
        vq_x = vq_x + s.ddq[:, None, q] * (s.ld[q] * lam_x[:, q])[None]
    z = np.concatenate([tq_x[:, :, q], vq_x])  # (n_j + n_j or 1, 3, P_q)
    coef = np.concatenate([a, b])[:, None] * (2 * s.weights)[None, :]  # (n_z, P_q)
    zc = z * coef[:, None, :]
    if problem.options.quadrature == "gauss":
        # Gauss points piece-major, g per piece: each piece's 3 × 3 block is one small
        # product over its (joint, node) pairs, (n − 1, 3, 2n_j·g) @ (n − 1, 2n_j·g, 3).
        n_z, n_p = z.shape[0], n - 1

        def by_piece(x: np.ndarray) -> np.ndarray:
            return x.reshape(n_z, 3, n_p, -1).transpose(2, 1, 0, 3).reshape(n_p, 3, -1)

        zp = by_piece(z)
        per_piece_t = np.matmul(by_piece(zc), zp.transpose(0, 2, 1)).reshape(n_p, 9)
    else:
        # The 3 × 3 blocks per point, entries (r, c) in the order of _BLOCK_ROWS/_BLOCK_COLS.
        blocks = np.einsum("jkp,jkp->kp", zc[:, _BLOCK_ROWS], z[:, _BLOCK_COLS])
        per_piece_t = (blocks @ problem._by_piece_t).T  # (n − 1, 9)
    big = np.bincount(problem._lifted_flat, weights=per_piece_t.ravel(), minlength=(2 * n - 1) ** 2)
    big = big.reshape(2 * n - 1, 2 * n - 1)
    lift = np.vstack([dacc, problem._eye])
    if col_scale is not None:
        lift = lift * col_scale
    return lift.T @ big @ lift
