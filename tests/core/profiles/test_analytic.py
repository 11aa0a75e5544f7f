"""Tests of the analytic 1-DOF minimum-time profile (report §4.1, eqs. 8–22).

The references are independent of the closed forms: a discretised convex QP solved through its
KKT system, adaptive quadrature of the evaluated profile, high-precision decimal evaluation of the
report's literal eqs. (21)–(22), and the best bang-zero-bang (trapezoidal) profile.
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.integrate import quad
from scipy.optimize import bisect, brentq, minimize_scalar
from scipy.sparse.linalg import spsolve

from thermopt_core.profiles.analytic import (
    AnalyticProfile,
    _f,
    analytic_min_time,
    min_heat_profile,
    minimum_mean_heat_rate,
)
from thermopt_core.profiles.base import TimeLaw

# Report case (Figure 5): Rx90 axis 1, flat configuration, −2.26 → +2.26 rad. The report does not
# give a, b, c, T_max; we take a = 2e-4 K/(N·m)², b = 1 K/(rad/s)², c = 10 K and T_max = 16.5 K,
# which gives t_f ≈ 1.98 s (r ≈ 68.6 s⁻², √r·t_f ≈ 16.4).
Q0, QF = -2.26, 2.26
A_RX, B_RX, C_RX, TMAX_RX = 2e-4, 1.0, 10.0, 16.5
FLAT = np.array([0.0, 0.0, -np.pi / 2, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def axis1():
    """(J, Fv, Fs) of Rx90 joint 1 in the flat configuration, armature included."""
    from thermopt_core.robot import default_rx90

    robot = default_rx90()
    return float(robot.mass_matrix(FLAT)[0, 0]), float(robot.viscous[0]), float(robot.coulomb[0])


def _regime(x_target: float, delta: float = 1.0, t_target: float = 2.0) -> dict[str, float]:
    """Constants (J, Fv, Fs, a, b, c, T_max) whose optimum over Δ = ``delta`` has r·t_f² = x_target²
    and t_f = t_target."""
    J, a, Fs = 1.5, 0.8, 0.3
    r = (x_target / t_target) ** 2
    Fv = math.sqrt(r / 2.0) * J  # a·Fv² = b = r·a·J²/2
    b = 0.5 * r * a * J * J
    budget = float(minimum_mean_heat_rate(t_target, J, Fv, Fs, a, b, delta))
    return dict(J=J, Fv=Fv, Fs=Fs, a=a, b=b, c=20.0, T_max=20.0 + budget)


# ----- independent references -------------------------------------------------------------------
def _qp_min_rate(T: float, J: float, Fv: float, Fs: float, a: float, b: float, delta: float, n: int) -> float:
    """Least mean heat rate (K) of the discretised problem: q̇ piecewise linear on n intervals,
    q̈ piecewise constant, q̇(0) = q̇(T) = 0, Σ q̇ dt = Δ, heat integrated exactly per interval.

    Minimises ‖A v − y‖² s.t. hΣv = Δ by solving the KKT system; no analytic formula is used.
    """
    h = T / n
    m = n - 1
    left = sp.eye(n, m, k=-1, format="csr")  # interval i starts at v_i (v_0 = 0)
    right = sp.eye(n, m, k=0, format="csr")  # and ends at v_{i+1} (v_n = 0)
    acc = (right - left) / h
    mid, half = 0.5 * (left + right), 0.5 * (left - right)
    # ∫ of a linear g over an interval = h(m² + d²/3), m the mean and d the half-difference.
    A = sp.vstack(
        [
            math.sqrt(a * h) * (J * acc + Fv * mid),
            math.sqrt(a * h / 3) * Fv * half,
            math.sqrt(b * h) * mid,
            math.sqrt(b * h / 3) * half,
        ]
    ).tocsr()
    y = np.concatenate([np.full(n, -math.sqrt(a * h) * Fs), np.zeros(3 * n)])
    e = np.full(m, h)
    kkt = sp.bmat([[2.0 * (A.T @ A), e[:, None]], [e[None, :], None]], format="csc")
    v = spsolve(kkt, np.concatenate([2.0 * (A.T @ y), [delta]]))[:m]
    res = A @ v - y
    return float(res @ res) / T


def _bisect_duration(rate, budget: float, rtol: float) -> float:
    """The T where the decreasing ``rate(T)`` meets ``budget``: geometric bracket from 1 s, then bisection."""
    lo = hi = 1.0
    while rate(lo) < budget:
        lo /= 2.0
    while rate(hi) > budget:
        hi *= 2.0
    return bisect(lambda T: rate(T) - budget, lo, hi, xtol=rtol * lo, maxiter=200)


def _trapezoid_rate(
    T: float, rho: float, J: float, Fv: float, Fs: float, a: float, b: float, delta: float
) -> float:
    """Mean heat rate (K) of the bang-zero-bang profile: accelerate for ρT, cruise, decelerate for ρT."""
    ta, tc = rho * T, (1.0 - 2.0 * rho) * T
    vmax = delta / (T * (1.0 - rho))
    alpha = vmax / ta

    def lin_sq(g0: float, g1: float, dt: float) -> float:
        return dt * (g0 * g0 + g0 * g1 + g1 * g1) / 3.0

    ramp_v = b * lin_sq(0.0, vmax, ta)
    accel = a * lin_sq(J * alpha + Fs, J * alpha + Fv * vmax + Fs, ta) + ramp_v
    cruise = (a * (Fv * vmax + Fs) ** 2 + b * vmax * vmax) * tc
    decel = a * lin_sq(-J * alpha + Fv * vmax + Fs, -J * alpha + Fs, ta) + ramp_v
    return (accel + cruise + decel) / T


def _layers(p: AnalyticProfile) -> list[float]:
    """Break points 0, L, t_f − L, t_f around the boundary layers of width ~1/√r."""
    layer = min(0.5 * p.t_f, 5.0 / p.sqrt_r)
    return [0.0, layer, p.t_f - layer, p.t_f]


def _quad(fun, p: AnalyticProfile) -> float:
    """∫₀^{t_f} fun(t) dt by scipy's adaptive quadrature, split at the boundary layers."""
    pts = _layers(p)
    return sum(
        quad(lambda t: float(fun(np.array([t]))[0]), lo, hi, epsabs=0.0, epsrel=1e-13, limit=400)[0]
        for lo, hi in zip(pts[:-1], pts[1:], strict=True)
        if hi > lo
    )


def _gauss(fun, p: AnalyticProfile, panels: int = 64) -> float:
    """∫₀^{t_f} fun(t) dt by composite 16-point Gauss–Legendre (vectorised), 3·``panels`` panels."""
    nodes, weights = np.polynomial.legendre.leggauss(16)
    edges = np.concatenate(
        [np.linspace(lo, hi, panels + 1)[:-1] for lo, hi in zip(_layers(p)[:-1], _layers(p)[1:], strict=True)]
        + [np.array([p.t_f])]
    )
    lo, hi = edges[:-1, None], edges[1:, None]
    t = 0.5 * (lo + hi) + 0.5 * (hi - lo) * nodes
    return float(np.sum(0.5 * (hi - lo) * weights * fun(t.ravel()).reshape(t.shape)))


def _heat_rate_by_quadrature(p: AnalyticProfile, integrate=_quad) -> float:
    return integrate(lambda t: p.a * p.torque(t) ** 2 + p.b * p.velocity(t) ** 2, p) / p.t_f


# ----- the report's case and other regimes: analytic vs brute force -----------------------------
def _rx90_case(axis1):
    J, Fv, Fs = axis1
    return dict(J=J, Fv=Fv, Fs=Fs, a=A_RX, b=B_RX, c=C_RX, T_max=TMAX_RX), 2000


BRUTE_CASES = {
    "small-r": (_regime(0.05), 2000),  # r·t_f² ≈ 2.5e-3: nearly the parabola of pure inertia
    "large-r": (_regime(60.0), 2000),  # r·t_f² ≈ 3.6e3: plateau with boundary layers t_f/60 wide
}


def _brute_force_t_f(k: dict[str, float], delta: float, n: int) -> float:
    def rate(T: float) -> float:
        return _qp_min_rate(T, k["J"], k["Fv"], k["Fs"], k["a"], k["b"], delta, n)

    return _bisect_duration(rate, k["T_max"] - k["c"], rtol=1e-7)


def test_rx90_flat_axis1_matches_brute_force(axis1):
    k, n = _rx90_case(axis1)
    p = analytic_min_time(**k, q0=Q0, qf=QF)
    assert 1.5 < p.t_f < 2.5
    t_bf = _brute_force_t_f(k, QF - Q0, n)
    # measured: t_f = 1.9774559 s analytic, brute force (n = 2000) +2.0e-7 relative (O(h²))
    assert abs(t_bf / p.t_f - 1.0) < 1e-4
    # the profile itself, by scipy's adaptive quadrature
    assert _quad(p.velocity, p) == pytest.approx(QF - Q0, rel=1e-9)
    assert _heat_rate_by_quadrature(p) == pytest.approx(TMAX_RX - C_RX, rel=1e-9)


@pytest.mark.parametrize("name", list(BRUTE_CASES))
def test_other_regimes_match_brute_force(name):
    k, n = BRUTE_CASES[name]
    p = analytic_min_time(**k, q0=0.3, qf=1.3)
    t_bf = _brute_force_t_f(k, 1.0, n)
    assert abs(t_bf / p.t_f - 1.0) < 1e-4


def test_fixed_duration_heat_matches_qp(axis1):
    """At a fixed T the closed-form least heat rate is the QP's, converging as O(h²)."""
    J, Fv, Fs = axis1
    T = 1.7
    exact = float(minimum_mean_heat_rate(T, J, Fv, Fs, A_RX, B_RX, QF - Q0))
    errs = [abs(_qp_min_rate(T, J, Fv, Fs, A_RX, B_RX, QF - Q0, n) / exact - 1.0) for n in (1000, 2000)]
    assert errs[1] < 1e-6
    assert 3.5 < errs[0] / errs[1] < 4.5


# ----- the profile meets its constraints ----------------------------------------------------------
REGIMES = [1e-4, 1e-2, 0.5, 1.0, 3.0, 30.0, 100.0]  # x = √r·t_f; r·t_f² from 1e-8 to 1e4


@pytest.mark.parametrize("x_target", REGIMES)
@pytest.mark.parametrize("q0, qf", [(0.3, 1.3), (1.0, -2.5)])
def test_profile_meets_constraints_by_quadrature(x_target, q0, qf):
    k = _regime(x_target, qf - q0)
    p = analytic_min_time(**k, q0=q0, qf=qf)
    delta, budget = qf - q0, k["T_max"] - k["c"]
    assert p.r * p.t_f**2 == pytest.approx(x_target**2, rel=1e-12)
    # measured: all within a few 1e-16 of Δ and of the budget
    assert _gauss(p.velocity, p) == pytest.approx(delta, rel=1e-12)
    peak = np.max(np.abs(p.velocity(p.t_f * np.linspace(0, 1, 1001))))
    assert np.all(np.abs(p.velocity(np.array([0.0, p.t_f]))) <= 1e-12 * peak)
    assert p.position(np.array([0.0, p.t_f])) == pytest.approx([q0, qf], rel=1e-12, abs=1e-14)
    assert _heat_rate_by_quadrature(p, _gauss) == pytest.approx(budget, rel=1e-12)
    assert p.mean_heat_rate() == pytest.approx(budget, rel=1e-13)
    # active: any shorter duration needs more than the budget, even for the best profile
    assert minimum_mean_heat_rate(p.t_f * (1 - 1e-9), p.J, p.Fv, p.Fs, p.a, p.b, delta) > budget


@pytest.mark.parametrize("x_target", REGIMES)
def test_t_f_solved_to_1e13(x_target):
    k = _regime(x_target)
    p = analytic_min_time(**k, q0=0.0, qf=1.0)
    budget = k["T_max"] - k["c"]
    h = minimum_mean_heat_rate(p.t_f * np.array([1 - 1e-13, 1 + 1e-13]), p.J, p.Fv, p.Fs, p.a, p.b, 1.0)
    assert h[0] > budget > h[1]


@pytest.mark.parametrize("x_target", REGIMES)
def test_derivatives_are_consistent(x_target):
    """q̇ = dq/dt, q̈ = dq̇/dt, q⃛ = dq̈/dt (central differences) and q⃛ − r q̇ = C (eq. 20)."""
    p = analytic_min_time(**_regime(x_target), q0=0.3, qf=1.3)
    t = p.t_f * np.linspace(0.01, 0.99, 97)
    eps = 1e-6 * p.t_f
    pairs = [(p.position, p.velocity), (p.velocity, p.acceleration), (p.acceleration, p.jerk)]
    for fun, der in pairs:
        fd = (fun(t + eps) - fun(t - eps)) / (2 * eps)
        scale = np.max(np.abs(der(p.t_f * np.linspace(0, 1, 2001))))
        np.testing.assert_allclose(fd, der(t), rtol=0, atol=1e-6 * scale)
    scale = np.max(np.abs(p.jerk(t)))
    np.testing.assert_allclose(p.jerk(t) - p.r * p.velocity(t), p.C, rtol=0, atol=1e-10 * scale)


# ----- against the report's literal formulas, in high-precision decimals --------------------------------
def _literal_eq21_22(p: AnalyticProfile, t: float) -> tuple[float, float, float, float, float]:
    """ζ, ν, q̇(t), q̈(t), q(t) from the literal eqs. (21)–(22) (q_i = q0) in high-precision decimals."""
    with localcontext() as ctx:
        # sinh/cosh terms of size e^x cancel down to O(1): carry x/ln 10 extra digits
        ctx.prec = 60 + int(p.x / math.log(10))
        s, tf, d, tt = Decimal(p.sqrt_r), Decimal(p.t_f), Decimal(p.delta), Decimal(t)

        def sinh(z: Decimal) -> Decimal:
            return (z.exp() - (-z).exp()) / 2

        def cosh(z: Decimal) -> Decimal:
            return (z.exp() + (-z).exp()) / 2

        x = s * tf
        den = -2 * cosh(x) + 2 + tf * s * sinh(x)
        zeta = d * s * (cosh(x) - 1) / den
        nu = -d * s * sinh(x) / den
        c_over_r = nu  # C = rν
        u = s * tt
        vel = zeta * sinh(u) + nu * cosh(u) - c_over_r
        acc = s * (zeta * cosh(u) + nu * sinh(u))
        pos = Decimal(p.q0) + zeta * (cosh(u) - 1) / s + nu * sinh(u) / s - c_over_r * tt
        return float(zeta), float(nu), float(vel), float(acc), float(pos)


@pytest.mark.parametrize("x_target", REGIMES + [0.999, 400.0])
@pytest.mark.parametrize("q0, qf", [(0.3, 1.3), (1.0, -2.5)])
def test_stable_forms_match_literal_eq22(x_target, q0, qf):
    p = min_heat_profile(1.5, 0.2, 0.3, 0.8, 1.0, q0, qf, 2.0)
    p = min_heat_profile(p.J, p.Fv, p.Fs, p.a, p.b, q0, qf, x_target / p.sqrt_r)
    zeta, nu, *_ = _literal_eq21_22(p, 0.0)
    assert p.zeta == pytest.approx(zeta, rel=1e-13)
    assert p.nu == pytest.approx(nu, rel=1e-13)
    assert p.C == pytest.approx(p.r * nu, rel=1e-13)
    vscale = abs(p.delta) / p.t_f
    for frac in (1e-3, 0.1, 0.37, 0.5, 0.8, 0.999):
        t = frac * p.t_f
        _, _, vel, acc, pos = _literal_eq21_22(p, t)
        assert float(p.velocity(t)) == pytest.approx(vel, rel=1e-12, abs=1e-13 * vscale)
        assert float(p.acceleration(t)) == pytest.approx(acc, rel=1e-11, abs=1e-13 * vscale * p.sqrt_r)
        assert float(p.position(t)) == pytest.approx(pos, rel=1e-12, abs=1e-13 * abs(p.delta))


def test_f_matches_high_precision():
    """f(x) = x − 2tanh(x/2) (= D/sinh x of eq. 22) to 1e-14 relative on both sides of the series switch."""
    xs = np.concatenate([np.logspace(-6, 3, 91), [1 - 1e-12, 1.0, 1 + 1e-12]])
    with localcontext() as ctx:
        ctx.prec = 80
        ref = []
        for x in xs:
            e = Decimal(x).exp()
            ref.append(float(Decimal(x) - 2 * (e - 1) / (e + 1)))
    np.testing.assert_allclose(_f(xs), ref, rtol=1e-14, atol=0)


# ----- heat rate monotone in t_f, so eq. (10) has a unique root ----------------------------------
def test_min_heat_rate_decreases_to_coulomb_floor(axis1):
    J, Fv, Fs = axis1
    s = math.sqrt((A_RX * Fv**2 + B_RX) / (A_RX * J**2))
    t = np.logspace(-6, 4, 4001) / s  # x = √r·t_f from 1e-6 to 1e4, across the series switch at 1
    h = minimum_mean_heat_rate(t, J, Fv, Fs, A_RX, B_RX, QF - Q0)
    assert np.all(np.isfinite(h)) and np.all(np.diff(h) < 0)
    floor = A_RX * Fs**2
    assert h[-1] > floor
    assert minimum_mean_heat_rate(1e9, J, Fv, Fs, A_RX, B_RX, QF - Q0) == pytest.approx(floor, rel=1e-6)
    # short motions: h → 12aJ²Δ²/t⁴ (pure inertia, parabolic velocity)
    assert h[0] == pytest.approx(12 * A_RX * J**2 * (QF - Q0) ** 2 / t[0] ** 4, rel=1e-9)


# ----- better than any bang-zero-bang profile ------------------------------------------------------
def _best_trapezoid(k: dict[str, float], delta: float) -> tuple[float, float]:
    """(duration, acceleration fraction ρ) of the fastest trapezoid meeting the budget."""
    budget = k["T_max"] - k["c"]
    args = (k["J"], k["Fv"], k["Fs"], k["a"], k["b"], delta)

    def duration(rho: float) -> float:
        def g(T: float) -> float:
            return _trapezoid_rate(T, rho, *args) - budget

        lo = hi = 1.0
        while g(lo) < 0:
            lo /= 2.0
        while g(hi) > 0:
            hi *= 2.0
        return brentq(g, lo, hi, rtol=1e-14)

    res = minimize_scalar(duration, bounds=(1e-3, 0.5), method="bounded", options={"xatol": 1e-8})
    return float(res.fun), float(res.x)


@pytest.mark.parametrize("case", ["rx90", "small-r", "large-r"])
def test_beats_best_bang_zero_bang(case, axis1):
    k = _rx90_case(axis1)[0] if case == "rx90" else BRUTE_CASES[case][0]
    delta = QF - Q0 if case == "rx90" else 1.0
    p = analytic_min_time(**k, q0=0.0, qf=delta)
    t_trap, rho = _best_trapezoid(k, delta)
    # measured: rx90 best trapezoid 1.9955 s (ρ ≈ 0.098) vs 1.9775 s; small-r +3.0 %, large-r +0.26 %
    assert 0 < rho <= 0.5 and t_trap > p.t_f * (1 + 1e-3)


# ----- symmetry, degenerate and invalid inputs -----------------------------------------------------
def test_reverse_motion_is_mirror(axis1):
    J, Fv, Fs = axis1
    k = dict(J=J, Fv=Fv, Fs=Fs, a=A_RX, b=B_RX, c=C_RX, T_max=TMAX_RX)
    fwd, rev = analytic_min_time(**k, q0=Q0, qf=QF), analytic_min_time(**k, q0=QF, qf=Q0)
    assert rev.t_f == fwd.t_f
    t = fwd.t_f * np.linspace(0, 1, 11)
    np.testing.assert_allclose(rev.velocity(t), -fwd.velocity(t), atol=1e-14)
    np.testing.assert_allclose(rev.position(t), -fwd.position(t), atol=1e-14)
    np.testing.assert_allclose(rev.torque(t), -fwd.torque(t), atol=1e-12)
    assert np.all(rev.velocity(t[1:-1]) < 0) and rev.torque(0.5 * fwd.t_f) < 0
    assert rev.mean_heat_rate() == pytest.approx(fwd.mean_heat_rate(), rel=1e-15)


def test_clipping_shapes_and_time_law(axis1):
    J, Fv, Fs = axis1
    p = analytic_min_time(J, Fv, Fs, A_RX, B_RX, C_RX, TMAX_RX, Q0, QF)
    t = np.array([-1.0, 0.0, p.t_f, p.t_f + 3.0])
    np.testing.assert_array_equal(p.position(t), [Q0, Q0, QF, QF])
    np.testing.assert_array_equal(p.velocity(t)[[0, 3]], p.velocity(np.array([0.0, p.t_f])))
    assert p.velocity(0.5).shape == () and p.torque(np.zeros(7)).shape == (7,)
    law = p.as_time_law()
    assert isinstance(law, TimeLaw) and law.duration == p.t_f
    lam, ld, ldd = law.evaluate(law.grid(1e-2))
    assert lam[0] == 0.0 and lam[-1] == pytest.approx(1.0, abs=1e-15) and np.all(np.diff(lam) > 0)
    assert p.steady_temperature(C_RX) == pytest.approx(TMAX_RX, rel=1e-14)
    assert p.heat() == pytest.approx((TMAX_RX - C_RX) * p.t_f, rel=1e-14)


def test_no_motion_is_zero_duration(axis1):
    J, Fv, Fs = axis1
    p = analytic_min_time(J, Fv, Fs, A_RX, B_RX, C_RX, TMAX_RX, 1.0, 1.0)
    assert p.t_f == 0.0 and not p.moving and p.mean_heat_rate() == 0.0
    assert p.zeta == p.nu == p.C == 0.0
    np.testing.assert_array_equal(p.position(np.array([0.0, 1.0])), [1.0, 1.0])
    np.testing.assert_array_equal(p.torque(np.array([0.0, 1.0])), [0.0, 0.0])
    with pytest.raises(ValueError, match="motionless"):
        p.as_time_law()


GOOD = dict(J=8.75, Fv=16.0, Fs=14.0, a=2e-4, b=1.0, c=10.0, T_max=16.5, q0=-2.26, qf=2.26)


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("J", -1.0, "J must be > 0, got -1"),
        ("J", 0.0, "J must be > 0, got 0"),
        ("a", 0.0, "a must be > 0"),
        ("b", -2.0, "b must be > 0, got -2"),
        ("Fv", -0.5, "Fv must be >= 0, got -0.5"),
        ("Fs", -1.0, "Fs must be >= 0, got -1"),
        ("J", math.nan, "J must be finite"),
        ("b", math.inf, "b must be finite"),
        ("q0", math.nan, "q0 must be finite"),
        ("qf", -math.inf, "qf must be finite"),
        ("c", math.nan, "c must be finite"),
        ("T_max", 10.0, "T_max must be > c"),
        ("T_max", 5.0, "T_max must be > c"),
        ("Fv", "fast", "Fv must be a real number"),
    ],
)
def test_invalid_constants_name_the_argument(name, value, message):
    with pytest.raises(ValueError, match=message):
        analytic_min_time(**{**GOOD, name: value})


def test_infeasible_budget_states_the_floor():
    # a·Fs² = 2e-4·14² = 0.0392 K ≥ budget 0.03 K
    with pytest.raises(ValueError, match=r"infeasible.*0\.0392 K.*10\.0392"):
        analytic_min_time(**{**GOOD, "T_max": 10.03})
    with pytest.raises(ValueError, match="infeasible"):
        analytic_min_time(**{**GOOD, "T_max": 10.0 + 2e-4 * 14.0**2})
    # just above the floor: feasible, and slow
    assert analytic_min_time(**{**GOOD, "T_max": 10.04}).t_f > 100.0


def test_min_heat_rate_is_validated():
    assert minimum_mean_heat_rate(np.array([1.0, 2.0]), 1.0, 0.5, 0.3, 1.0, 1.0, 0.0).tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match="t_f must be finite and > 0"):
        minimum_mean_heat_rate(np.array([1.0, 0.0]), 1.0, 0.5, 0.3, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="delta must be finite"):
        minimum_mean_heat_rate(1.0, 1.0, 0.5, 0.3, 1.0, 1.0, math.nan)
    with pytest.raises(ValueError, match="a must be > 0"):
        minimum_mean_heat_rate(1.0, 1.0, 0.5, 0.3, -1.0, 1.0, 1.0)


def test_direct_construction_is_validated():
    with pytest.raises(ValueError, match="t_f must be > 0"):
        AnalyticProfile(1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="t_f must be finite"):
        min_heat_profile(1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, math.inf)


@pytest.mark.slow
@pytest.mark.parametrize("case", ["rx90", "small-r", "large-r"])
def test_richardson_brute_force_converges(case, axis1):
    """Brute force at n and 2n intervals, Richardson-extrapolated (error O(h²)): agrees to 1e-9."""
    k, n = _rx90_case(axis1) if case == "rx90" else BRUTE_CASES[case]
    delta = QF - Q0 if case == "rx90" else 1.0
    p = analytic_min_time(**k, q0=0.0, qf=delta)

    def rate(T: float, m: int) -> float:
        return _qp_min_rate(T, k["J"], k["Fv"], k["Fs"], k["a"], k["b"], delta, m)

    budget = k["T_max"] - k["c"]
    t1, t2 = (_bisect_duration(lambda T, m=m: rate(T, m), budget, rtol=1e-11) for m in (n, 2 * n))
    # measured: rx90 −1.1e-12, small-r +2.7e-12, large-r +6.4e-12 relative
    assert abs((4 * t2 - t1) / 3 / p.t_f - 1.0) < 1e-9
