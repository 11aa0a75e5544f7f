"""Dense re-check of a solved time law by direct RNEA, and the minimal stretch that passes it.

The heat T(M) = ∫(AΓ² + Bq̇²) dt (eq. 4) is integrated exactly up to rounding: Gauss–Legendre
with :data:`HEAT_NODES` nodes on sub-intervals of at most :data:`HEAT_SPAN` seconds, split at
every knot, path breakpoint and joint reversal (where the Coulomb torque jumps), so the
integrand is smooth on each. The limits are checked every ``dt``, at every Gauss node and on
both sides of every split point (the Coulomb torque takes both values at a reversal; at the
two rest ends, the side of the motion).
"""

from __future__ import annotations

import functools

import numpy as np

from ...path import JointPath
from ...robot import RobotModel
from ...thermal import ThermalModel
from ..spline import SplineTimeLaw
from .knots import joint_reversals, path_breaks
from .options import InfeasibleBudgetError

__all__ = [
    "DENSE_LIMIT_TOL",
    "DENSE_THERMAL_TOL",
    "DENSE_MONOTONE_TOL",
    "dense_violation",
    "split_lambdas",
    "split_times",
    "exact_heat",
    "exact_mean_squares",
]

# Tolerances of the dense re-check: relative to the limit; for the heat, in seconds of budget
# ((T(M) − budget·t_f − p) / budget, the normalisation of the solver's thermal rows, whose
# feasibility tolerance is the same 1e-9) — relative to budget·t_f that is 1e-9 / t_f.
DENSE_LIMIT_TOL = 1e-9
DENSE_THERMAL_TOL = 1e-9
# The largest uniform stretch of time the dense re-check applies as a repair (status "repaired").
MAX_VERIFY_STRETCH = 1.5
# −min λ̇·t_f: a law running back along the path by more than this (rounding at the rest ends,
# where λ̇ is 0 to ~1e-16) is not a solution. A dip of −5e-8 s⁻¹ inside a crawl flips the sign of
# q̇, so of the Coulomb torque, for any evaluator that takes F_s·sign(q̇) from the law (review 18p:
# +5.4e-3 of the heat budget on a law Profile.sample's at-rest rule, MONOTONE_TOL, read as inside).
DENSE_MONOTONE_TOL = 1e-12
HEAT_NODES = 8
# s; on the 32 generated motions of issue 15 (0.5–10.7 s, straight and via) the heat of the
# optimum agrees with the same rule on 1 ms sub-intervals to ≤ 2.5e-14 relative at 20, 40 and
# 60 ms alike (8.7e-14 at 100 ms): a spline piece's integrand is smooth, 8 nodes are exact to
# rounding over 40 ms.
HEAT_SPAN = 0.04
_SIDE = 1e-9  # s, the offset of the two sides of a split point


@functools.cache
def _gauss(k: int) -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(k)


def _times_of(law: SplineTimeLaw, lam: np.ndarray) -> np.ndarray:
    """t with λ(t) = lam (non-decreasing law): a knot's time for a knot's λ, else by vectorised
    bisection to rounding."""
    out = np.empty(lam.size)
    k = np.clip(np.searchsorted(law.knots, lam), 0, law.knots.size - 1)
    at_knot = np.abs(law.knots[k] - lam) <= 1e-12
    out[at_knot] = law.times[k[at_knot]]
    rest = np.flatnonzero(~at_knot)
    if rest.size:
        target = lam[rest]
        lo, hi = np.zeros(rest.size), np.full(rest.size, law.duration)
        for _ in range(64):
            mid = (lo + hi) / 2
            below = law.evaluate(mid)[0] < target
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        out[rest] = (lo + hi) / 2
    return out


def split_lambdas(path: JointPath) -> np.ndarray:
    """λ of the path's breakpoints and joint reversals (the split points besides the knots)."""
    return np.concatenate([path_breaks(path), joint_reversals(path)])


def split_times(path: JointPath, law: SplineTimeLaw, split_lam: np.ndarray | None = None) -> np.ndarray:
    """0, the knot times, the times of the path's breakpoints and joint reversals, t_f (sorted);
    ``split_lam``: :func:`split_lambdas` of ``path`` if known."""
    lam = split_lambdas(path) if split_lam is None else split_lam
    return np.unique(np.concatenate([law.times, _times_of(law, lam)]))


def _dynamics(robot: RobotModel, path: JointPath, law: SplineTimeLaw, t: np.ndarray, coefficients=None):
    """q̇ (N, n), Γ (N, n) by one RNEA pass (Coulomb friction with the sign of the motion), and
    λ̇ (N,); with ``coefficients`` (an object whose ``values_at(λ)`` gives m, c, g of eq. 37 as
    (3n, N)) Γ = m λ̈ + c λ̇² + g + friction from those instead of RNEA."""
    lam, ld, ldd = law.evaluate(t)
    lam = np.clip(lam, 0, 1)
    s = path.sample(lam)
    qd = s.dq * ld[:, None]
    # λ̇ ≥ 0: q̇ has the sign of Q' (at the rest ends λ̇ is 0 up to rounding, of either sign).
    friction = robot.viscous * qd + robot.coulomb * np.sign(s.dq)
    if coefficients is None:
        return qd, _rigid_by_rnea(robot, s, ld, ldd) + friction, ld
    return qd, _rigid_by_interpolant(robot, coefficients, lam, ld, ldd) + friction, ld


def _rigid_by_rnea(robot: RobotModel, s, ld: np.ndarray, ldd: np.ndarray) -> np.ndarray:
    """M(q)q̈ + N(q, q̇)q̇ + G(q) (N, n) at path samples ``s`` with λ̇, λ̈ (N,), by RNEA."""
    return robot.rnea(s.q, s.dq * ld[:, None], s.ddq * (ld * ld)[:, None] + s.dq * ldd[:, None])


def _rigid_by_interpolant(robot: RobotModel, coefficients, lam, ld, ldd) -> np.ndarray:
    """m λ̈ + c λ̇² + g (eq. 37, N × n) from ``coefficients.values_at(λ)``."""
    v, n = coefficients.values_at(lam), robot.n_joints
    rigid = v[:n] * ldd
    rigid += v[n : 2 * n] * (ld * ld)
    rigid += v[2 * n :]
    return rigid.T


# Samples per RNEA pass of the dense re-check: a motion of hours (a resource far below zero asks
# for one) has millions of 1 ms samples, and one pass over them all held gigabytes (review 18p:
# 2.2 GB at 3271 s, ≥ 18 GB at 9 h); in blocks the memory stays ~100 MB whatever t_f.
_CHUNK = 100_000


def _chunked_dynamics(
    robot: RobotModel, path: JointPath, law: SplineTimeLaw, t: np.ndarray, coefficients=None
):
    """:func:`_dynamics` at ``t`` (N,) in blocks of :data:`_CHUNK`: yields (slice, q̇, Γ, λ̇)."""
    for start in range(0, t.size, _CHUNK):
        block = slice(start, min(start + _CHUNK, t.size))
        yield (block, *_dynamics(robot, path, law, t[block], coefficients))


def _heat_nodes(cuts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times (N,) and weights (N,) of the Gauss–Legendre rule of :func:`exact_heat` between
    the sorted split times ``cuts``: :data:`HEAT_NODES` nodes on each of the equal sub-intervals
    (at most :data:`HEAT_SPAN` long) of every span between two cuts."""
    xg, wg = _gauss(HEAT_NODES)
    a, span = cuts[:-1], np.diff(cuts)
    k = np.maximum(1, np.ceil(span / HEAT_SPAN).astype(int))
    # np.linspace(a, b, k + 1)[:-1] of every span at once (the same arithmetic: i·((b − a)/k) + a)
    span_of = np.repeat(np.arange(k.size), k)
    i = np.arange(span_of.size) - np.repeat(np.cumsum(k) - k, k)
    edges = np.append(i * (span / k)[span_of] + a[span_of], cuts[-1])
    half, mid = np.diff(edges) / 2, (edges[:-1] + edges[1:]) / 2
    return (mid[:, None] + half[:, None] * xg).ravel(), (half[:, None] * wg).ravel()


def exact_heat(
    robot: RobotModel,
    path: JointPath,
    thermal: ThermalModel,
    law: SplineTimeLaw,
    cuts: np.ndarray | None = None,
) -> np.ndarray:
    """T(M) (K·s) per thermal point, (m,), exact up to rounding (see the module)."""
    sq_torque, sq_velocity = _square_integrals(robot, path, law, cuts)
    return thermal.A @ sq_torque + thermal.B @ sq_velocity


def exact_mean_squares(
    robot: RobotModel, path: JointPath, law: SplineTimeLaw, cuts: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The motion's mean squares (1/t_f)∫Γ² dt and (1/t_f)∫q̇² dt, each (n,), by the rule of
    :func:`exact_heat` (eq. 1's I and V for the motion repeated alone)."""
    sq_torque, sq_velocity = _square_integrals(robot, path, law, cuts)
    return sq_torque / law.duration, sq_velocity / law.duration


def _square_integrals(robot, path, law, cuts=None) -> tuple[np.ndarray, np.ndarray]:
    """∫Γ² dt and ∫q̇² dt (n,) each, by RNEA on :func:`_heat_nodes` between ``cuts``
    (:func:`split_times` if None)."""
    cuts = split_times(path, law) if cuts is None else cuts
    t, w = _heat_nodes(cuts)
    sq_torque, sq_velocity = np.zeros(robot.n_joints), np.zeros(robot.n_joints)
    for block, qd, tau, _ in _chunked_dynamics(robot, path, law, t):
        sq_torque += w[block] @ (tau * tau)
        sq_velocity += w[block] @ (qd * qd)
    return sq_torque, sq_velocity


def _heat_sum(thermal: ThermalModel, w: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Σ_p w_p (AΓ_p² + Bq̇_p²) (m,) for samples q̇, Γ (N, n) with weights w (N,)."""
    return thermal.A @ (w @ (tau * tau)) + thermal.B @ (w @ (qd * qd))


def dense_violation(
    robot: RobotModel,
    path: JointPath,
    thermal: ThermalModel | None,
    resource: np.ndarray,
    law: SplineTimeLaw,
    dt: float,
    velocity_limits: bool = True,
    torque_limits: bool = True,
    split_lam: np.ndarray | None = None,
    coefficients=None,
) -> dict[str, float]:
    """Largest relative violation per constraint family (≤ 0: none), by direct RNEA: limits every
    ``dt``, at every Gauss node and on both sides of every split point, the heat by the rule of
    :func:`exact_heat`. ``split_lam``: :func:`split_lambdas` if known.

    ``coefficients``: the problem's piece interpolant of m, c, g (``values_at``) for the torques at
    those samples — 1 µs each by RNEA, the solve's largest single cost, against ~0.1 µs; m, c, g
    are accurate to ~3e-14 of each family's scale on generated motions. It is checked against RNEA
    at each knot span's middle first, and not used if any torque differs by more than
    :data:`_INTERPOLANT_TOL` of the peak torque; the near-limit peaks found on the grid are
    evaluated by RNEA either way."""
    cuts = split_times(path, law, split_lam)
    t_f = law.duration
    if coefficients is not None and not _interpolant_agrees(robot, path, law, coefficients):
        coefficients = None
    sides = np.concatenate([cuts[1:] - _SIDE, cuts[:-1] + _SIDE])
    # (neither sorted nor deduplicated: only the largest violation over these times is taken)
    t_lim = np.clip(np.concatenate([law.grid(dt), sides]), 0.0, t_f)
    t_heat, w = _heat_nodes(cuts) if thermal is not None else (np.zeros(0), np.zeros(0))
    nl, n_grid = t_lim.size, t_lim.size - sides.size
    least, vel, torque = law.least_interior_rate(), -np.inf, -np.inf
    heat = np.zeros(thermal.n_points) if thermal is not None else None
    peaks = []  # the grid's local maxima near a limit, refined below
    samples = np.concatenate([t_lim, t_heat])
    seam = None  # the previous block's last two grid samples (t, r_v, r_t): a peak at a seam
    for block, qd, tau, ld in _chunked_dynamics(robot, path, law, samples, coefficients):
        least = min(least, float(np.min(ld)))
        r_v, r_t = np.abs(qd) / robot.velocity_limit - 1, np.abs(tau) / robot.peak_torque - 1
        vel, torque = max(vel, float(np.max(r_v))), max(torque, float(np.max(r_t)))
        g = slice(0, max(0, min(block.stop, n_grid) - block.start))  # the block's grid samples
        grid = (t_lim[block][g], r_v[g], r_t[g])
        if seam is not None:
            grid = tuple(np.concatenate([a, b]) for a, b in zip(seam, grid, strict=True))
        seam = tuple(x[-2:] for x in grid)
        for family, (r, on) in enumerate(((grid[1], velocity_limits), (grid[2], torque_limits))):
            if on:
                lo, hi = _grid_peaks(grid[0], r)
                peaks.append((lo, hi, np.full(lo.size, family)))
        if heat is not None and block.stop > nl:
            k = max(block.start, nl) - block.start  # the block's first heat node
            heat += _heat_sum(thermal, w[block.start + k - nl : block.stop - nl], qd[k:], tau[k:])
    # A limit's peak narrower than a few dt falls between the samples (review 19p: J1 +1.1e-4 of its
    # peak torque 0.5 ms from the nearest sample, the samples −1.2e-6), and a knot among the samples
    # puts a kink beside it (review 20p: a parabola's vertex 0.27 ms off the peak, the repaired law
    # +3.0e-5 over): each near-limit local maximum of the grid is searched for on nested grids
    # between its two neighbours, then evaluated by RNEA.
    if peaks:
        lo, hi, family = (np.concatenate(x) for x in zip(*peaks, strict=True))
        if lo.size:
            t_best = _nested_grid_maxima(robot, path, law, lo, hi, family, coefficients)
            qd, tau, ld = _dynamics(robot, path, law, t_best)
            least = min(least, float(np.min(ld)))
            if velocity_limits:
                vel = max(vel, float(np.max(np.abs(qd) / robot.velocity_limit - 1)))
            if torque_limits:
                torque = max(torque, float(np.max(np.abs(tau) / robot.peak_torque - 1)))
    out = {}
    # λ̇ ≥ 0 (the law never runs back along the path), as −min λ̇·t_f: on the limit times, at
    # the heat nodes and at each piece's exact interior minimum (a dip at a rest end can be
    # shorter than dt)
    out["monotone"] = -least * t_f
    if velocity_limits:
        out["velocity"] = vel
    if torque_limits:
        out["torque"] = torque
    if thermal is not None:
        scale = thermal.budget_rate * t_f
        out["thermal"] = float(np.max((heat - thermal.budget_rate * t_f - resource) / scale))
    return out


# Largest |Γ_interpolant − Γ_RNEA| / peak torque at which the dense re-check uses the interpolant.
_INTERPOLANT_TOL = 1e-10


def _interpolant_agrees(robot: RobotModel, path: JointPath, law: SplineTimeLaw, coefficients) -> bool:
    """Whether the torques from ``coefficients`` match RNEA's, to :data:`_INTERPOLANT_TOL` of the
    peak torque, at the middle of every knot span of ``law``."""
    times = np.asarray(law.times)
    lam, ld, ldd = law.evaluate((times[:-1] + times[1:]) / 2)
    lam = np.clip(lam, 0, 1)
    by_rnea = _rigid_by_rnea(robot, path.sample(lam), ld, ldd)
    by_interpolant = _rigid_by_interpolant(robot, coefficients, lam, ld, ldd)
    return bool(np.max(np.abs(by_interpolant - by_rnea) / robot.peak_torque) <= _INTERPOLANT_TOL)


# A grid maximum this far below its limit (relative) is not refined: between samples dt apart a
# smooth peak exceeds its samples by about κ·dt²/8, ~1e-4 for the narrowest seen.
_PEAK_WINDOW = 0.02
# Below this curvature (relative, per sample spacing²) three samples are a plateau, not a peak: a
# ratio riding its limit is flat to ~1e-16, the narrowest peaks seen curve by 1e-4 … 1e-2.
_FLAT = 1e-12
# The nested grids of :func:`_nested_grid_maxima`.
_PEAK_POINTS = 17
_PEAK_LEVELS = 5


def _grid_peaks(t: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Brackets (lo, hi), each (K,), of the interior local maxima of ``r`` (N, n) sampled at ``t``
    (N,) within :data:`_PEAK_WINDOW` of its limit (r ≥ −window): each sample's two neighbours,
    one bracket per sample whichever its columns; and the first and last intervals when a sample
    of theirs is within the window (a peak there has no sample beyond it)."""
    if t.size < 2:
        return np.zeros(0), np.zeros(0)
    mid, left, right = r[1:-1], r[:-2], r[2:]
    # (a plateau — a cruise at the velocity limit — has its maximum at its samples: nothing to refine)
    curved = left - 2 * mid + right < -_FLAT
    peak = ((mid >= left) & (mid >= right) & (mid > -_PEAK_WINDOW) & curved).any(axis=1)
    i = np.flatnonzero(peak)
    lo, hi = [t[i]], [t[i + 2]]
    for a in {0, t.size - 2}:
        if max(r[a].max(), r[a + 1].max()) > -_PEAK_WINDOW:
            lo.append(t[a : a + 1])
            hi.append(t[a + 1 : a + 2])
    return np.concatenate(lo), np.concatenate(hi)


def _nested_grid_maxima(
    robot: RobotModel, path: JointPath, law: SplineTimeLaw, lo, hi, family, coefficients=None
) -> np.ndarray:
    """The time (K,) of the largest velocity (family 0) or torque (family 1) ratio over the joints in
    each bracket [lo, hi] (K,): :data:`_PEAK_LEVELS` nested grids of :data:`_PEAK_POINTS` points,
    each around the best point of the one before, ± its spacing (so each bracket is 1/8 of the one
    before). A grid search assumes nothing of the ratio's shape between knots (a kink at a knot,
    two joints' peaks in one bracket): the last spacing, dt / 8⁵ (31 ns at 1 ms), leaves a smooth
    peak ~1e-11 above its best point (at the ratio curvature 0.1 ms⁻² of the narrowest peaks seen;
    4 levels, 244 ns, left 7.5e-10, review 20q). Evaluated with ``coefficients`` when given
    (see :func:`dense_violation`)."""
    frac = np.linspace(0.0, 1.0, _PEAK_POINTS)
    rows = np.arange(lo.size)
    t_f = law.duration
    best = lo
    for _ in range(_PEAK_LEVELS):
        t = np.clip(lo[:, None] + (hi - lo)[:, None] * frac, 0.0, t_f)  # (K, P)
        qd, tau, _ = _dynamics(robot, path, law, t.ravel(), coefficients)
        r_v = np.max(np.abs(qd) / robot.velocity_limit, axis=1).reshape(t.shape)
        r_t = np.max(np.abs(tau) / robot.peak_torque, axis=1).reshape(t.shape)
        best = t[rows, np.argmax(np.where(family[:, None] == 0, r_v, r_t), axis=1)]
        step = (hi - lo) / (_PEAK_POINTS - 1)
        lo, hi = np.maximum(best - step, 0.0), np.minimum(best + step, t_f)
    return best


def _dense_ok(violation: dict[str, float], t_f: float) -> bool:
    """Whether a :func:`dense_violation` result (of a motion of duration t_f) passes its limits and
    heat (what a stretch repairs; λ̇ ≥ 0 it cannot: :data:`DENSE_MONOTONE_TOL`, for the status)."""
    return all(
        (v * t_f <= DENSE_THERMAL_TOL) if k == "thermal" else (v <= DENSE_LIMIT_TOL)
        for k, v in violation.items()
        if k != "monotone"
    )


def _verify_and_stretch(
    robot, path, thermal, resource, knots, h, opt, split_lam=None, coefficients=None
) -> tuple[np.ndarray, float, dict]:
    """Re-check the result densely; if it fails, the smallest uniform stretch k ≥ 1 (to 1e-6
    relative, by bisection after doubling steps from 1e-6) that passes, up to
    :data:`MAX_VERIFY_STRETCH` (beyond it :class:`InfeasibleBudgetError`). Returns k·h, k and the
    violation of the unstretched result. ``split_lam``: :func:`split_lambdas` of ``path``;
    ``coefficients``: see :func:`dense_violation`."""
    split_lam = split_lambdas(path) if split_lam is None else split_lam

    def check(law: SplineTimeLaw) -> dict[str, float]:
        return dense_violation(
            robot,
            path,
            thermal,
            resource,
            law,
            opt.verify_dt,
            opt.velocity_limits,
            opt.torque_limits,
            split_lam,
            coefficients,
        )

    first = None
    stretch, step = 1.0, 1e-6
    lo = 1.0
    while True:
        law = SplineTimeLaw(knots, h * stretch)
        violation = check(law)
        first = violation if first is None else first
        if _dense_ok(violation, law.duration):
            break
        lo = stretch
        need = 1.0 + max(violation.get("velocity", 0.0), 0.0)  # q̇ ∝ 1/k
        stretch = max(stretch * need, 1.0 + step)
        step *= 2
        if stretch > MAX_VERIFY_STRETCH:
            # Not a repair any more: a heat that grows as the motion slows (a load held against
            # gravity) fails at every stretch, and the doubling steps once ran a motion to 10⁴ s of
            # 1 ms samples (24 GB, a review's two-level bounds search).
            raise InfeasibleBudgetError(
                "the optimised profile fails its dense re-check and no stretch up to "
                f"×{MAX_VERIFY_STRETCH:g} repairs it: {first}"
            )
    hi = stretch
    while hi > 1.0 and hi / lo - 1 > 1e-6 and lo > 1.0 - 1e-15:
        mid = (lo + hi) / 2
        law = SplineTimeLaw(knots, h * mid)
        violation = check(law)
        if _dense_ok(violation, law.duration):
            hi = mid
        else:
            lo = mid
    return h * hi, hi, first
