"""The cubic-spline time law of report §4.2.1 (eqs. 33–34) and its sensitivities to h.

Knots Λ (n,) in [0, 1] are fixed; the time intervals h (n−1,) in seconds are the variables.
The knot accelerations Λ̈ (n,) solve the tridiagonal system C(h) Λ̈ = d(h) of eq. (34),
with the end velocities v_1, v_n fixed (zero for a point-to-point motion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from ..errors import InvalidInput
from .base import TimeLaw

__all__ = [
    "SplineTimeLaw",
    "knot_accelerations",
    "knot_acceleration_sensitivity",
    "lambda_dot_minima",
    "local_time_law",
    "time_law_values",
]


def _solve_c(h: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve C(h) x = rhs for the tridiagonal C of eq. (34) (LAPACK gtsv); rhs (n,) or (n, k)."""
    diag = np.empty(h.size + 1)
    diag[0] = 2 * h[0]
    diag[-1] = 2 * h[-1]
    diag[1:-1] = 2 * (h[:-1] + h[1:])
    b = rhs.reshape(rhs.shape[0], -1)
    *_, x, info = lapack.dgtsv(h, diag, h, b)
    if info != 0:  # pragma: no cover - C is strictly diagonally dominant for h > 0
        raise np.linalg.LinAlgError(f"tridiagonal solve failed (info={info})")
    return x.reshape(rhs.shape)


def _rhs_d(knots: np.ndarray, h: np.ndarray, v0: float, v1: float) -> np.ndarray:
    """d(h) of eq. (34), (n,)."""
    s = np.diff(knots) / h
    d = np.empty(knots.size)
    d[0] = 6 * (s[0] - v0)
    d[1:-1] = 6 * (s[1:] - s[:-1])
    d[-1] = 6 * (v1 - s[-1])
    return d


def knot_accelerations(knots: np.ndarray, h: np.ndarray, v0: float = 0.0, v1: float = 0.0) -> np.ndarray:
    """Λ̈ (n,) solving C(h) Λ̈ = d(h) (eq. 34) with a banded solver."""
    return _solve_c(h, _rhs_d(knots, h, v0, v1))


def knot_acceleration_sensitivity(knots: np.ndarray, h: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """∂Λ̈/∂h (n, n−1): C ∂Λ̈/∂h_k = ∂d/∂h_k − (∂C/∂h_k) Λ̈, one banded solve for all k."""
    n = knots.size
    s = np.diff(knots) / h
    rhs = np.zeros((n, n - 1))
    k = np.arange(n - 1)
    # h_k appears in rows k and k+1 of C (2, 1 / 1, 2) and in d through the slope s_k.
    rhs[k, k] = -6 * s / h - (2 * acc[:-1] + acc[1:])
    rhs[k + 1, k] = 6 * s / h - (acc[:-1] + 2 * acc[1:])
    return _solve_c(h, rhs)


def _values(hi, a0, a1, l0, l1, u, w) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """λ, λ̇, λ̈ of eq. (33) on pieces of length hi with knot accelerations a0, a1 at τ = w = 1 − u."""
    lam = hi**2 * (u**3 * a0 + w**3 * a1) / 6 + (l1 - hi**2 * a1 / 6) * w + (l0 - hi**2 * a0 / 6) * u
    lam_dot = hi * (w**2 * a1 - u**2 * a0) / 2 + (l1 - l0) / hi - hi * (a1 - a0) / 6
    lam_ddot = u * a0 + w * a1
    return lam, lam_dot, lam_ddot


def time_law_values(
    knots: np.ndarray, h: np.ndarray, acc: np.ndarray, piece: np.ndarray, tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """λ, λ̇, λ̈ (eq. 33) at fractions ``tau`` of pieces ``piece``, without the partials of
    :func:`local_time_law` (the same arithmetic, so the same values to the last bit)."""
    return _values(h[piece], acc[piece], acc[piece + 1], knots[piece], knots[piece + 1], 1.0 - tau, tau)


@dataclass(frozen=True)
class LocalTimeLaw:
    """λ, λ̇, λ̈ at points inside pieces and their partial derivatives (eq. 33).

    For a point at fraction τ of piece i, the values depend on h_i and the two knot
    accelerations a0 = Λ̈_i, a1 = Λ̈_{i+1}; ``d_*`` are the partials with respect to
    (h_i, a0, a1), each (P,).
    """

    lam: np.ndarray
    lam_dot: np.ndarray
    lam_ddot: np.ndarray
    dlam: tuple[np.ndarray, np.ndarray, np.ndarray]
    dlam_dot: tuple[np.ndarray, np.ndarray, np.ndarray]
    dlam_ddot: tuple[np.ndarray, np.ndarray, np.ndarray]


def local_time_law(
    knots: np.ndarray, h: np.ndarray, acc: np.ndarray, piece: np.ndarray, tau: np.ndarray
) -> LocalTimeLaw:
    """Eq. (33) at fractions ``tau`` (P,) of pieces ``piece`` (P,) with partials in (h_i, a0, a1)."""
    hi = h[piece]
    a0, a1 = acc[piece], acc[piece + 1]
    l0, l1 = knots[piece], knots[piece + 1]
    w = tau
    u = 1.0 - tau
    dl = l1 - l0
    lam, lam_dot, lam_ddot = _values(hi, a0, a1, l0, l1, u, w)
    dlam = (hi * (a0 * (u**3 - u) + a1 * (w**3 - w)) / 3, hi**2 * (u**3 - u) / 6, hi**2 * (w**3 - w) / 6)
    dlam_dot = (
        (w**2 * a1 - u**2 * a0) / 2 - dl / hi**2 - (a1 - a0) / 6,
        hi * (1 / 6 - u**2 / 2),
        hi * (w**2 / 2 - 1 / 6),
    )
    zero = np.zeros_like(tau)
    return LocalTimeLaw(lam, lam_dot, lam_ddot, dlam, dlam_dot, (zero, u, w))


class SplineTimeLaw(TimeLaw):
    """λ(t) as the clamped cubic spline through (t_i, Λ_i) with t_{i+1} − t_i = h_i (eqs. 33–34)."""

    def __init__(self, knots: np.ndarray, h: np.ndarray, v0: float = 0.0, v1: float = 0.0) -> None:
        knots = np.asarray(knots, dtype=float)
        h = np.asarray(h, dtype=float)
        if knots.ndim != 1 or knots.size < 2 or h.shape != (knots.size - 1,):
            raise InvalidInput(f"knots (n,) and h (n-1,) expected, got {knots.shape} and {h.shape}")
        if np.any(h <= 0) or not np.all(np.isfinite(h)):
            raise InvalidInput("h: every time interval must be finite and > 0")
        if np.any(np.diff(knots) <= 0):
            raise InvalidInput("knots: must be strictly increasing")
        self.knots = knots
        self.h = h
        self.v0, self.v1 = float(v0), float(v1)
        self.acc = knot_accelerations(knots, h, v0, v1)
        self.times = np.concatenate([[0.0], np.cumsum(h)])

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        piece = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.h.size - 1)
        tau = (t - self.times[piece]) / self.h[piece]
        return time_law_values(self.knots, self.h, self.acc, piece, tau)

    def least_interior_rate(self) -> float:
        """The least of each piece's exact interior λ̇ minimum (:func:`lambda_dot_minima`; λ̈ is
        linear on a piece), +inf when no piece has one."""
        return float(np.min(lambda_dot_minima(self.knots, self.h)[1]))

    def end_rates(self) -> np.ndarray:
        """λ̇ at t = 0 and t = t_f exactly as :meth:`evaluate` computes it there (2,): zero by the
        end conditions, up to rounding."""
        last = self.h.size - 1
        piece = np.array([0, last])
        tau = np.array([0.0, (self.duration - self.times[last]) / self.h[last]])
        return time_law_values(self.knots, self.h, self.acc, piece, tau)[1]


def lambda_dot_minima(knots: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each piece's interior minimum of λ̇ (eq. 33), exactly: τ (n − 1,) and λ̇ there (+inf on a
    piece without one). λ̈ is linear on a piece, so λ̇ is least inside it only where λ̈ crosses
    zero upwards, at τ* = a0 / (a0 − a1); a law leaving or reaching rest with the wrong end
    acceleration (λ̈(0) < 0, λ̈(t_f) > 0) runs back along the path there."""
    acc = knot_accelerations(knots, h, 0.0, 0.0)
    a0, a1 = acc[:-1], acc[1:]
    dips = (a0 < 0) & (a1 > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(dips, a0 / (a0 - a1), 0.5)
    pieces = np.arange(h.size)
    ld = time_law_values(knots, h, acc, pieces, tau)[1]
    return tau, np.where(dips, ld, np.inf)
