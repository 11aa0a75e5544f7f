"""The motion scaled uniformly in time, h → k h, in closed form (§4.2.2): the constraints as
functions of k, and each limit row's exact bound on the speed-up u = 1/k.

With h → k h, λ at each point is unchanged, λ̇ → λ̇/k and λ̈ → λ̈/k², so Γ = Γ_dyn/k² + Γ_v/k + Γ_c,
the quadrature weights scale by k and the heat is a polynomial in k and 1/k: one evaluation of
the problem gives every scale (the start's stretch, the tiny stretch repair, the equalised
start).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .rows import MONOTONE_FLOOR, _State

if TYPE_CHECKING:
    from .problem import SplineProblem

__all__ = ["scaled_min_con"]


def scaled_min_con(problem: SplineProblem, s: _State, limits: bool = True):
    """min c(k) over every c of :meth:`SplineProblem.evaluate` for the time-scaled intervals k·h of
    the state ``s``, in closed form (with ``limits=False`` over the thermal and λ̇ ≥ 0 rows only)."""
    nl = problem._n_limit
    ld = s.ld
    tau_dyn = s.m * s.ldd + s.c * ld * ld
    tau_v = s.visc_dq * ld
    kv = float(np.max(ld[:nl] * s.kappa)) if problem.options.velocity_limits and limits else None
    torque_limits = problem.options.torque_limits and limits
    if torque_limits:
        a, b, c0 = (x[:, :nl] / problem.tlim[:, None] for x in (tau_dyn, tau_v, s.tau_c))
    ld_in = float(np.min(ld[problem._inner_idx])) if problem._inner_idx.size else np.inf
    hull = getattr(s, "hull", None)
    if hull is not None and hull.size:  # (b1 of each interior piece scales with 1/k too)
        ld_in = min(ld_in, float(np.min(hull)))
    coef_heat = None
    if problem.thermal is not None:
        q = problem._quad
        ta, tb, tc, vq = tau_dyn[:, q], tau_v[:, q], s.tau_c[:, q], s.qd[:, q]
        terms = np.stack([ta * ta, 2 * ta * tb, tb * tb + 2 * ta * tc, 2 * tb * tc, tc * tc, vq * vq])
        sq = terms @ s.weights  # (6, n)
        a_m, b_m = problem.thermal.A, problem.thermal.B
        coef_heat = (a_m @ sq[0], a_m @ sq[1], a_m @ sq[2] + b_m @ sq[5], a_m @ sq[3], a_m @ sq[4])

    def min_con(k):
        """min c at the scale k (float), or at each scale of an array k (K,) at once."""
        kk = np.asarray(k, dtype=float)
        kc = kk.reshape(-1, 1)  # (K, 1)
        # λ̇ ≥ 0 does not depend on k (t_f > 1e-3 s)
        out = ld_in * np.maximum(kc[:, 0] * s.t_f, 1e-3) / kc[:, 0] - MONOTONE_FLOOR
        if coef_heat is not None:
            e3, e2, e1, e0, em = coef_heat
            heat = ((e3 / kc + e2) / kc + e1) / kc + e0 + em * kc  # (K, m)
            budget = problem._budget
            out = np.minimum(out, np.min((budget * kc * s.t_f + problem.resource - heat) / budget, axis=1))
        if kv is not None:
            out = np.minimum(out, 1.0 - kv / kc[:, 0])
        if torque_limits:
            kt = kc[:, :, None]
            ratio = (a / kt + b) / kt
            ratio += c0
            excess = np.abs(ratio).transpose(0, 2, 1).reshape(kk.size, -1) + problem._rev_margin
            out = np.minimum(out, 1.0 - excess.max(axis=1))
        return float(out[0]) if kk.ndim == 0 else out

    return min_con


_SIDES = np.array([1.0, -1.0])[:, None, None]  # the upper and lower torque rows, as signs


def _point_speedups(problem: SplineProblem, state: _State) -> np.ndarray:
    """Per limit point, the largest uniform speed-up u = 1/k of the whole motion that its velocity
    and torque rows allow, (P_limit,).

    Under h → k h a point's torque ratio is α u² + β u + c (α: m λ̈ + c λ̇², β: F_v Q' λ̇, c: the
    Coulomb and gravity part; :func:`scaled_min_con`) and its velocity ratio grows as u:
    each row's bound is the first positive root of α u² + β u + γ with γ = c + margin − 1 < 0
    (0 where even the static torque is over the limit), −2γ / (β + √(β² − 4αγ)) when that
    denominator is positive (for any sign of α), no bound otherwise; every smaller u (larger k)
    satisfies the row. u(k h) = u(h) / k.
    """
    nl = problem._n_limit
    ld, tl = state.ld[:nl], problem.tlim[:, None]
    alpha = (state.m[:, :nl] * state.ldd[:nl] + state.c[:, :nl] * (ld * ld)) / tl
    beta = state.visc_dq[:, :nl] * ld / tl
    c = state.tau_c[:, :nl] / tl
    margin = problem._rev_margin.reshape(nl, -1).T
    u = np.full(nl, np.inf)
    if problem.options.torque_limits:
        sign = _SIDES  # Γ ≤ T and −Γ ≤ T, both at once (2, n, P)
        be, ga = sign * beta, sign * c + (margin - 1)
        disc = be * be - 4 * (sign * alpha) * ga
        with np.errstate(invalid="ignore", divide="ignore"):
            den = be + np.sqrt(disc)  # NaN where disc < 0: no root, as den ≤ 0
            row = np.where(den > 0, -2 * ga / den, np.inf)
        u = np.where(ga >= 0, 0.0, row).min(axis=(0, 1))
    if problem.options.velocity_limits:
        vk = ld * state.kappa
        u = np.minimum(u, np.where(vk > 0, 1.0 / np.where(vk > 0, vk, 1.0), np.inf))
    return u


def _limit_speedups(problem: SplineProblem, state: _State) -> np.ndarray:
    """Per piece, the largest uniform speed-up of the whole motion that the velocity and torque
    rows at its own limit points allow (:func:`_point_speedups`), (n − 1,); the knots count for
    both of their pieces."""
    u, n = _point_speedups(problem, state), problem.knots.size
    # the limit points: the n knots, then k per piece, piece-major
    out = np.minimum(u[: n - 1], u[1:n])
    if u.size > n:
        out = np.minimum(out, u[n:].reshape(n - 1, -1).min(axis=1))
    return out


def _feasible_scales(problem: SplineProblem, state: _State):
    """ok(k): whether every constraint holds at the time-scaled intervals k·h of ``state`` (a bool
    per scale of an array k): the velocity and torque rows exactly by their bound
    k ≥ 1 / min :func:`_point_speedups`, the thermal and λ̇ ≥ 0 rows by the closed form of
    :func:`scaled_min_con` — the signs of its ``min_con`` without evaluating every limit
    row at every scale."""
    u = float(_point_speedups(problem, state).min(initial=np.inf))
    k_lim = np.inf if u <= 0 else (0.0 if u == np.inf else 1.0 / u)
    rest = problem._scaled(state, limits=False)

    def ok(k):
        kk = np.asarray(k, dtype=float)
        return (kk >= k_lim) & (np.asarray(rest(kk)) >= 0)

    return ok
