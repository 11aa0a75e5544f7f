"""A small dense SQP: DAQP sub-problems, structured damped BFGS, ℓ1-merit line search.

    min f(x)  s.t.  c(x) ≥ 0,  e(x) = 0,  x ≥ x_lower

Each iteration solves the QP

    min ½ dᵀB d + ∇fᵀd  s.t.  c + J d ≥ 0,  e + J_e d = 0,  x + d ≥ x_lower

with DAQP (a dual active-set solver in C, warm-started from the previous iteration's active
set), takes the longest step 1, then safeguarded quadratic-interpolation steps, that
decreases Powell's ℓ1 merit function f + Σ ρ_i max(0, −c_i) + Σ ρ_e |e|, and updates B.

B is *structured*: B = C(x, λ) + M, with C a known positive semi-definite part of the
Lagrangian's Hessian given by the problem (a Gauss–Newton term, say) and M a correction
carried from step to step and fixed by Powell's damped BFGS formula so that B satisfies the
secant equation along the last step. Without C this is the plain damped BFGS of SLSQP. With
a good C the SQP needs few iterations: the identity B of SLSQP has to learn the curvature,
about one direction per iteration.

A problem may carry a *working set* of its constraints: after each accepted step it is asked
whether rows outside the set should join (:meth:`NLP.grow`); B, the multipliers and the
penalties are kept when it grows.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

__all__ = ["NLP", "SQPStatus", "SQPResult", "WarmStart", "solve_qp", "solve_elastic_qp", "damped_bfgs", "sqp"]

_INF = 1e30  # DAQP's "no bound"
_PRIMAL_TOL = 1e-12  # DAQP: violation accepted in a sub-problem (its default, 1e-6, stalls the SQP)
_MAX_VIOLATION = 1.0  # a trial point may violate a constraint by this (or 10× the current), no more
_MIN_BOX = 1e-6  # the step bound never shrinks below this
_ARMIJO = 0.1  # sufficient decrease of the merit function, fraction of its directional derivative
# DAQP's constraint flags (its constants.h): bit 1 ACTIVE, bit 2 LOWER (else the upper bound is the
# active one). The rows J d ≥ −c are active at their lower bound; ACTIVE alone would seed DAQP
# with the upper bound (1e30) active and cost it an iteration per row to undo.
_ACTIVE_LOWER = 1 | 2


class SQPStatus(enum.Enum):
    """How :func:`sqp` ended."""

    OPTIMAL = "optimal"
    ITERATION_LIMIT = "iteration_limit"
    LINE_SEARCH_FAILED = "line_search_failed"
    QP_FAILED = "qp_failed"


class NLP(Protocol):
    """What :func:`sqp` needs of a problem; it does not modify the ``x`` it passes."""

    def objective(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """f(x) and ∇f(x)."""

    def constraints(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """c(x) (m,) on the current working set, and e(x) (p,) or None."""

    def jacobians(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """∂c/∂x (m, n) and ∂e/∂x (p, n) or None, at a point ``constraints`` saw last."""

    def grow(self, x: np.ndarray) -> np.ndarray | None:
        """After a step accepted at x: None, or (rows grew) the old rows' positions in the new set."""


# C(x, λ): the known part of the Lagrangian's Hessian at x for the multipliers λ of c ≥ 0,
# called after ``jacobians(x)``.
Curvature = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass
class SQPResult:
    """The last iterate and how the solver got there."""

    x: np.ndarray
    status: SQPStatus
    iterations: int  # QP sub-problems solved (the last one only tests optimality)
    evaluations: int  # constraint evaluations, the start's included
    jacobians: int
    multipliers: np.ndarray  # of c ≥ 0 (≥ 0), on the final working set
    hessian: np.ndarray  # the last B
    message: str = ""
    qp_iterations: int = 0
    history: list = field(default_factory=list)  # (f, max violation, step length) per accepted step
    curvature_part: np.ndarray | None = None  # the last C(x, λ) (None without ``curvature``)
    penalties: np.ndarray | None = None  # the merit's ρ of c ≥ 0, on the final working set
    max_step: float | None = None  # the step bound reached (see :func:`sqp`)

    def warm_start(self, rows: np.ndarray | None = None, size: int | None = None) -> WarmStart:
        """What :func:`sqp` needs to go on from here, the multipliers and penalties of the final
        rows moved to positions ``rows`` of a problem with ``size`` rows (default: the same)."""
        lam, rho = self.multipliers, self.penalties
        if rows is not None:
            lam, rho = _expand(lam, rows, size), _expand(rho, rows, size)
        return WarmStart(self.hessian, self.curvature_part, lam, rho, self.max_step)


@dataclass(frozen=True)
class WarmStart:
    """The state :func:`sqp` continues from (a re-solve of a nearby problem, same variables): B,
    its known part C, the multipliers and penalties of c ≥ 0, the step bound."""

    hessian: np.ndarray
    curvature_part: np.ndarray | None
    multipliers: np.ndarray
    penalties: np.ndarray
    max_step: float | None


def solve_qp(
    hessian: np.ndarray,
    g: np.ndarray,
    jac: np.ndarray,
    c: np.ndarray,
    jac_eq: np.ndarray | None = None,
    eq: np.ndarray | None = None,
    lower: np.ndarray | None = None,
    active: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> tuple[np.ndarray | None, np.ndarray, np.ndarray, int, int]:
    """min ½ dᵀHd + gᵀd  s.t.  J d ≥ −c,  J_e d = −e,  ``lower`` ≤ d ≤ ``upper``, by DAQP.

    ``active`` (bool over the rows of J) seeds DAQP's working set. Returns d (None if DAQP
    fails), the multipliers λ ≥ 0 of J d ≥ −c and λ_e of the equalities (H d + g = Jᵀλ + J_eᵀλ_e
    plus the bounds' part), DAQP's exit flag and its iteration count.
    """
    import daqp

    n, m = g.size, c.size
    p = 0 if eq is None else eq.size
    nb = 0 if lower is None and upper is None else n
    up = np.full(nb + m + p, _INF)
    low = np.empty(nb + m + p)
    sense = np.zeros(nb + m + p, dtype=np.int32)
    if nb:
        low[:nb] = -_INF if lower is None else lower
        if upper is not None:
            up[:nb] = upper
    np.negative(c, out=low[nb : nb + m])
    if p:
        low[nb + m :] = -eq
        up[nb + m :] = -eq
        sense[nb + m :] = 5  # equality
    if active is not None:
        sense[nb : nb + m][active] = _ACTIVE_LOWER  # active at the start (at its lower bound −c)
    a = np.vstack([jac, jac_eq]) if p else jac
    d, _, flag, info = daqp.solve(hessian, g, np.ascontiguousarray(a), up, low, sense, primal_tol=_PRIMAL_TOL)
    lam = -np.asarray(info["lam"], dtype=float)[nb:]  # DAQP: H d + g + Aᵀλ = 0
    if flag not in (1, 2):
        return None, np.zeros(m), np.zeros(p), int(flag), int(info["iterations"])
    return np.asarray(d, dtype=float), lam[:m], lam[m:], int(flag), int(info["iterations"])


def solve_elastic_qp(
    hessian: np.ndarray,
    g: np.ndarray,
    jac: np.ndarray,
    c: np.ndarray,
    jac_eq: np.ndarray | None = None,
    eq: np.ndarray | None = None,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    weight: float = 1e3,
) -> tuple[np.ndarray | None, np.ndarray, np.ndarray, int, int]:
    """:func:`solve_qp` in elastic mode, always feasible: the inequalities relaxed by one slack
    t ≥ 0 (J d + t ≥ −c), every equality by two, u⁺, u⁻ ≥ 0 (J_e d − u⁺ + u⁻ = −e), each slack
    costing ``weight``·s + ½s². For an inconsistent linearisation: rows no step satisfies, or
    equalities farther than the step bound reaches (zero end accelerations from a start that
    misses them by more than the bound: the step goes as far towards them as the bound lets).
    Returns the same as :func:`solve_qp`, d without the slacks."""
    n = g.size
    p = 0 if eq is None else eq.size
    k = 1 + 2 * p
    h = np.zeros((n + k, n + k))
    h[:n, :n] = hessian
    h[n:, n:] = np.eye(k)
    ja = np.hstack([jac, np.ones((c.size, 1)), np.zeros((c.size, 2 * p))])
    ja_eq = None
    if p:
        ja_eq = np.hstack([jac_eq, np.zeros((p, 1)), -np.eye(p), np.eye(p)])
    lo = np.concatenate([np.full(n, -_INF) if lower is None else lower, np.zeros(k)])
    up = np.concatenate([np.full(n, _INF) if upper is None else upper, np.full(k, _INF)])
    gg = np.concatenate([g, np.full(k, weight)])
    d, lam, lam_e, flag, iters = solve_qp(h, gg, ja, c, ja_eq, eq, lo, None, up)
    return (None if d is None else d[:n]), lam, lam_e, flag, iters


def damped_bfgs(b: np.ndarray, s: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Powell's damped BFGS update of ``b`` for the step s and gradient change y.

    When sᵀy < 0.2 sᵀBs, y is moved towards Bs until sᵀy = 0.2 sᵀBs: B stays positive definite.
    """
    bs = b @ s
    sbs = float(s @ bs)
    if not sbs > 0:
        return b
    sy = float(s @ y)
    if sy < 0.2 * sbs:
        theta = 0.8 * sbs / (sbs - sy)
        y = theta * y + (1 - theta) * bs
        sy = float(s @ y)
    return b - np.outer(bs, bs) / sbs + np.outer(y, y) / sy


def _is_positive_definite(b: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(b)
    except np.linalg.LinAlgError:
        return False
    return True


def _regularised(cur: np.ndarray) -> np.ndarray:
    """C + δI with δ small against C's diagonal (C may be singular), or I if C vanishes."""
    top = float(np.max(np.abs(np.diag(cur)), initial=0.0))
    if not top > 0:
        return np.eye(cur.shape[0])
    return cur + 1e-8 * top * np.eye(cur.shape[0])


def _violation(c: np.ndarray, e: np.ndarray | None) -> float:
    v = float(np.max(-c, initial=0.0))
    if e is not None and e.size:
        v = max(v, float(np.max(np.abs(e))))
    return v


def _penalty(c: np.ndarray, e: np.ndarray | None, rho: np.ndarray, rho_e: np.ndarray) -> float:
    out = float(rho @ np.maximum(-c, 0.0))
    if e is not None and e.size:
        out += float(rho_e @ np.abs(e))
    return out


def _expand(values: np.ndarray, kept: np.ndarray, size: int) -> np.ndarray:
    out = np.zeros(size)
    out[kept] = values
    return out


def sqp(
    nlp: NLP,
    x0: np.ndarray,
    *,
    lower: np.ndarray | None = None,
    curvature: Curvature | None = None,
    tol: float = 1e-9,
    feas_tol: float = 1e-10,
    max_iter: int = 100,
    max_backtracks: int = 12,
    multiplier_passes: int = 2,
    multipliers0: np.ndarray | None = None,
    max_step: float | None = None,
    warm: WarmStart | None = None,
    hessian0: float = 1.0,
) -> SQPResult:
    """Minimise ``nlp`` from x0 (see the module docstring).

    Stops with OPTIMAL when, at a point violating no constraint by more than ``feas_tol``, the
    QP's predicted decrease |∇fᵀd| and the complementarity Σ λ_i |c_i| are both at most
    ``tol``·max(1, |f|). With ``curvature``, the first B is C(x0, λ) + δI for multipliers λ
    found by ``multiplier_passes`` QPs at x0, the first one with C(x0, ``multipliers0``) + δI
    (or the identity without an estimate). ``max_step`` bounds each step's components in the
    QP (doubled after each full step that reaches it, shrunk to the step taken when the line
    search cuts a step that reaches it, like a trust region): a safeguard against long steps
    that the line search would cut to a tenth, iteration after iteration. ``warm`` (from
    :meth:`SQPResult.warm_start` of a run on a nearby problem ending at x0) replaces the first
    B, the multipliers, the penalties and the step bound: no multiplier passes. Otherwise the
    first B is ``hessian0``·I (the identity by default) unless ``curvature`` gives it.
    """
    x = np.array(x0, dtype=float)
    n = x.size
    f, g = nlp.objective(x)
    c, e = nlp.constraints(x)
    jac, jac_e = nlp.jacobians(x)
    n_eval, n_jac, qp_iters = 1, 1, 0
    low = None if lower is None else lower - x
    b = hessian0 * np.eye(n)
    cur = np.zeros((n, n))
    if warm is not None:
        b = warm.hessian.copy()
        if curvature is not None:
            cur = warm.curvature_part if warm.curvature_part is not None else curvature(x, warm.multipliers)
    elif curvature is not None:
        if multipliers0 is not None:
            cur = curvature(x, multipliers0)
            b = _regularised(cur)
        for _ in range(multiplier_passes):
            d, lam, _, _, qi = solve_qp(b, g, jac, c, jac_e, e, low)
            qp_iters += qi
            if d is None:
                break
            cur = curvature(x, np.maximum(lam, 0.0))
            b = _regularised(cur)
    rho = np.zeros(c.size)
    rho_e = np.zeros(0 if e is None else e.size)
    lam = np.zeros(c.size)
    lam_e = np.zeros(rho_e.size)
    active = None
    if warm is not None:
        rho, lam = warm.penalties.copy(), warm.multipliers.copy()
        active = lam > 0
        max_step = warm.max_step if warm.max_step is not None else max_step
    history: list = []
    status, message = SQPStatus.ITERATION_LIMIT, "iteration limit"
    it = 0
    box = None if max_step is None else np.full(n, max_step)
    for _ in range(max_iter):
        it += 1
        low = None if lower is None else lower - x
        if box is not None:
            low = -box if low is None else np.maximum(low, -box)
        d, lam_qp, lam_e_qp, flag, qi = solve_qp(b, g, jac, c, jac_e, e, low, active, box)
        qp_iters += qi
        elastic = d is None
        if elastic:  # an inconsistent linearisation (or a failure): relax it
            d, lam_qp, lam_e_qp, flag, qi = solve_elastic_qp(b, g, jac, c, jac_e, e, low, box)
            qp_iters += qi
            if d is None:
                status, message = SQPStatus.QP_FAILED, f"QP sub-problem failed (DAQP exit flag {flag})"
                break
            if e is not None and e.size:
                # Equalities the elastic step leaves unmet although the step bound does not hold
                # it back: the linearised equalities themselves are inconsistent (more of them
                # than free directions), and no step of this SQP will meet them.
                miss = float(np.max(np.abs(e + jac_e @ d)))
                on_box = box is not None and float(np.max(np.abs(d))) >= 0.99 * box[0]
                if miss > 1e-9 * max(1.0, float(np.max(np.abs(e)))) and not on_box:
                    status = SQPStatus.QP_FAILED
                    message = f"QP sub-problem failed: inconsistent equalities (missed by {miss:.3g})"
                    break
        lam, lam_e = np.maximum(lam_qp, 0.0), lam_e_qp
        active = lam > 0
        scale = max(1.0, abs(f))
        gd = float(g @ d)
        viol0 = _violation(c, e)
        if viol0 <= feas_tol and abs(gd) <= tol * scale and float(lam @ np.abs(c)) <= tol * scale:
            status, message = SQPStatus.OPTIMAL, "first-order optimality within tolerance"
            break
        # Powell's penalties (SLSQP's rule): at least the multipliers, decreasing slowly.
        rho = np.maximum(lam, 0.5 * (rho + lam))
        if rho_e.size:
            rho_e = np.maximum(np.abs(lam_e), 0.5 * (rho_e + np.abs(lam_e)))
        pen0 = _penalty(c, e, rho, rho_e)
        merit0 = f + pen0
        # The merit's directional derivative along d (< 0): −pen0 for a step meeting the
        # linearised rows; an elastic step meets them only partly, and its slope counts the rest.
        rest = 0.0
        if elastic:
            rest = _penalty(c + jac @ d, None if e is None else e + jac_e @ d, rho, rho_e)
        slope = min(gd + rest - pen0, -1e-300)
        alpha, accepted = 1.0, False
        for _ in range(max_backtracks):
            x_t = x + alpha * d
            f_t, g_t = nlp.objective(x_t)
            c_t, e_t = nlp.constraints(x_t)
            n_eval += 1
            merit = f_t + _penalty(c_t, e_t, rho, rho_e)
            # Rows without a multiplier cost nothing in the merit: a cap on the violation keeps
            # the line search from trading them for the objective wholesale.
            viol_t = _violation(c_t, e_t)
            capped = viol_t <= max(_MAX_VIOLATION, 10 * viol0)
            if capped and merit <= merit0 + _ARMIJO * alpha * slope:
                accepted = True
                break
            # Minimiser of the quadratic through merit0, slope and merit, within [0.1, 0.5]·alpha.
            denom = 2 * (merit - merit0 - alpha * slope)
            step = -slope * alpha * alpha / denom if denom > 0 else 0.1 * alpha
            alpha = min(max(step, 0.1 * alpha), 0.5 * alpha)
        if not accepted:
            status, message = SQPStatus.LINE_SEARCH_FAILED, "line search: no decrease of the merit function"
            break
        if box is not None and float(np.max(np.abs(d))) >= 0.99 * box[0]:
            if alpha == 1.0:
                box *= 2.0  # a full step on the box: the model is good that far
            else:  # a step on the box that the line search cut: the model is good about that far
                box = np.full(n, max(alpha * box[0], _MIN_BOX))
        jac_t, jac_e_t = nlp.jacobians(x_t)
        n_jac += 1
        # Secant pair on ∇L = ∇f − Jᵀλ − J_eᵀλ_e, the new multipliers at both ends.
        y = g_t - g - (jac_t - jac).T @ lam
        if lam_e.size:
            y -= (jac_e_t - jac_e).T @ lam_e
        s = x_t - x
        x, f, g, c, e, jac, jac_e = x_t, f_t, g_t, c_t, e_t, jac_t, jac_e_t
        history.append((f, viol_t, alpha))
        kept = nlp.grow(x)
        if kept is not None:  # new rows: zero multipliers and penalties, their Jacobian rows
            c, e = nlp.constraints(x)
            jac, jac_e = nlp.jacobians(x)
            n_jac += 1
            rho, lam = _expand(rho, kept, c.size), _expand(lam, kept, c.size)
            active = lam > 0
        if curvature is None:
            b = damped_bfgs(b, s, y)
        else:
            correction = b - cur
            cur = curvature(x, lam)
            base = cur + correction
            if not _is_positive_definite(base):
                base = _regularised(cur)
            b = damped_bfgs(base, s, y)
    return SQPResult(
        x,
        status,
        it,
        n_eval,
        n_jac,
        lam,
        b,
        message,
        qp_iters,
        history,
        cur if curvature is not None else None,
        rho,
        None if box is None else float(box[0]),
    )
