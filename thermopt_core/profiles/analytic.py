"""The analytic minimum-time 1-DOF profile under a thermal constraint (report §4.1, eqs. 8–22).

One horizontal axis, Γ = J q̈ + F_v q̇ + F_s sign(q̇) (eq. 8), thermal model
T = c + (1/t_f)∫(aΓ² + b q̇²) dt (eq. 10). Units: J kg·m², F_v N·m·s/rad, F_s N·m,
a K/(N·m)², b K/(rad/s)², c and T_max K (or °C, only T_max − c matters), q rad, t s.

With Δ = q_f − q_0, s = √r, x = s·t_f and f(x) = x − 2 tanh(x/2) > 0 (f' = tanh²(x/2)),
the optimal velocity of eqs. (21)–(22) is, in a form that neither overflows for large x nor
cancels for small x,

    q̇(t) = Δ s · expm1(−s t) · expm1(−s (t_f − t)) / ((1 + e^{−x}) f(x)),

and the minimum mean heat rate at fixed t_f is

    h(t_f) = k Δ² x / (t_f² f(x)) + 2 a F_v F_s |Δ| / t_f + a F_s²,   k = a F_v² + b,

strictly decreasing from +∞ to a F_s² (see docs/profiles-analytic.md), so eq. (10) has a
unique root when T_max − c > a F_s².
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from scipy.optimize import brentq

from ..errors import InvalidInput
from .base import TimeLaw

__all__ = [
    "AnalyticProfile",
    "AnalyticTimeLaw",
    "analytic_min_time",
    "min_heat_profile",
    "minimum_mean_heat_rate",
]

# Below this x = √r·t_f the closed forms cancel badly, so series are used instead; at 1 the
# direct forms lose at most ~3e-15 relative and the series (radius π) have converged.
_SMALL_X = 1.0


def _bernoulli_even(n_max: int) -> list[Fraction]:
    """B_0, B_2, …, B_{2 n_max} exactly (Akiyama–Tanigawa)."""
    out = []
    a: list[Fraction] = []
    for m in range(2 * n_max + 1):
        a.append(Fraction(1, m + 1))
        for j in range(m, 0, -1):
            a[j - 1] = j * (a[j - 1] - a[j])
        if m % 2 == 0:
            out.append(a[0])
    return out


def _f_series_coefficients(n_terms: int = 18) -> np.ndarray:
    """c_n of x − 2 tanh(x/2) = Σ_{n≥2} c_n x^{2n−1}, c_n = −4(4ⁿ−1)B_{2n}/(2n)!, (n_terms,)."""
    bern = _bernoulli_even(n_terms + 1)
    return np.array([float(-4 * (4**n - 1) * bern[n] / math.factorial(2 * n)) for n in range(2, n_terms + 2)])


_F_COEF = _f_series_coefficients()
# 1/(2k+1)! for sinh u − u = Σ_{k≥1} u^{2k+1}/(2k+1)!, and 1/k! for eᵘ − 1 − u = Σ_{k≥2} uᵏ/k!.
_SINH_COEF = np.array([1.0 / math.factorial(2 * k + 1) for k in range(1, 11)])
_EXP_COEF = np.array([1.0 / math.factorial(k) for k in range(2, 21)])


def _horner(coef: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Σ coef[i] zⁱ, elementwise for z of any shape."""
    acc = np.zeros_like(z)
    for c in coef[::-1]:
        acc = acc * z + c
    return acc


def _f(x: np.ndarray) -> np.ndarray:
    """f(x) = x − 2 tanh(x/2) = D/sinh x with D the denominator of eq. (22), x ≥ 0, any shape."""
    x = np.asarray(x, dtype=float)
    out = np.empty_like(x)
    small = x < _SMALL_X
    xs = x[small]
    # x − 2tanh(x/2) ~ x³/12 cancels catastrophically as x → 0.
    out[small] = xs**3 * _horner(_F_COEF, xs * xs)
    out[~small] = x[~small] - 2.0 * np.tanh(0.5 * x[~small])
    return out


def _sinh_minus_id(u: np.ndarray) -> np.ndarray:
    """sinh u − u for 0 ≤ u < 1 (series; the difference cancels), any shape."""
    return u**3 * _horner(_SINH_COEF, u * u)


def _expm1_minus_id(u: np.ndarray) -> np.ndarray:
    """ψ(u) = eᵘ − 1 − u for |u| < 1 by series, otherwise directly; any shape."""
    u = np.asarray(u, dtype=float)
    out = np.empty_like(u)
    small = np.abs(u) < 1.0
    us = u[small]
    out[small] = us * us * _horner(_EXP_COEF, us)
    out[~small] = np.expm1(u[~small]) - u[~small]
    return out


def _check_positive(name: str, value: float) -> float:
    value = _check_finite(name, value)
    if not value > 0:
        raise InvalidInput(f"{name} must be > 0, got {value:g}")
    return value


def _check_nonnegative(name: str, value: float) -> float:
    value = _check_finite(name, value)
    if value < 0:
        raise InvalidInput(f"{name} must be >= 0, got {value:g}")
    return value


def _check_finite(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be a real number, got {value!r}") from exc
    if not math.isfinite(value):
        raise InvalidInput(f"{name} must be finite, got {value}")
    return value


def _check_axis(
    J: float, Fv: float, Fs: float, a: float, b: float, q0: float, qf: float
) -> tuple[float, ...]:
    """Validated (J, Fv, Fs, a, b, q0, qf) as floats; ValueError names the offending argument."""
    return (
        _check_positive("J", J),
        _check_nonnegative("Fv", Fv),
        _check_nonnegative("Fs", Fs),
        _check_positive("a", a),
        _check_positive("b", b),
        _check_finite("q0", q0),
        _check_finite("qf", qf),
    )


def _rate_r(J: float, Fv: float, a: float, b: float) -> float:
    """r = (a F_v² + b)/(a J²) (1/s²) of eq. (20)."""
    return (a * Fv * Fv + b) / (a * J * J)


def minimum_mean_heat_rate(
    t_f: np.ndarray | float, J: float, Fv: float, Fs: float, a: float, b: float, delta: float
) -> np.ndarray:
    """Smallest (1/t_f)∫(aΓ² + bq̇²)dt (K) of eq. (10) over motions of Δ = ``delta`` rad in t_f s.

    Vectorised over ``t_f`` (any shape, each > 0); returns the same shape. Uses the Euler–Lagrange
    identity ∫(aJ²q̈² + kq̇²)dt = −aJ²CΔ for the optimum of eqs. (20)–(22). Zero if Δ = 0.
    """
    J, Fv, Fs, a, b, _, _ = _check_axis(J, Fv, Fs, a, b, 0.0, 0.0)
    delta = _check_finite("delta", delta)
    t = np.asarray(t_f, dtype=float)
    if not (np.all(np.isfinite(t)) and np.all(t > 0)):
        raise InvalidInput("t_f must be finite and > 0")
    if delta == 0:
        return np.zeros_like(t)
    return _min_rate(t, J, Fv, Fs, a, b, delta)


def _min_rate(t: np.ndarray, J: float, Fv: float, Fs: float, a: float, b: float, delta: float) -> np.ndarray:
    """h(t_f) (K) of eq. (10) at the optimum, for validated constants and t (any shape, > 0)."""
    d = abs(float(delta))
    k = a * Fv * Fv + b
    x = math.sqrt(_rate_r(J, Fv, a, b)) * t
    # kΔ²·x/(t²f(x)) = kΔ²√r/(t f(x)); f ~ x³/12 gives the pure-inertia limit 12aJ²Δ²/t⁴ as x → 0.
    dynamic = k * d * d * x / (t * t * _f(x))
    return dynamic + 2.0 * a * Fv * Fs * d / t + a * Fs * Fs


@dataclass(frozen=True)
class AnalyticProfile:
    """Minimum-heat velocity profile of one axis from q0 to qf in t_f s (report eqs. 20–22).

    All evaluators take times ``t`` (N,) in s (scalars too), clip them to [0, t_f] and return
    arrays of the same shape. Built by :func:`analytic_min_time` (t_f from eq. 10) or
    :func:`min_heat_profile` (any fixed t_f). q0 == qf gives the motionless profile.
    """

    J: float
    Fv: float
    Fs: float
    a: float
    b: float
    q0: float
    qf: float
    t_f: float

    def __post_init__(self) -> None:
        vals = _check_axis(self.J, self.Fv, self.Fs, self.a, self.b, self.q0, self.qf)
        for name, v in zip(("J", "Fv", "Fs", "a", "b", "q0", "qf"), vals, strict=True):
            object.__setattr__(self, name, v)
        t_f = _check_nonnegative("t_f", self.t_f)
        if t_f == 0 and self.qf != self.q0:
            raise InvalidInput(f"t_f must be > 0 for a motion (qf != q0), got {t_f:g}")
        object.__setattr__(self, "t_f", t_f)

    # ----- constants of eqs. (20)–(22) ----------------------------------------------------
    @property
    def delta(self) -> float:
        """Δ = q_f − q_0 (rad)."""
        return self.qf - self.q0

    @property
    def moving(self) -> bool:
        """False for the motionless profile (q0 == qf)."""
        return self.delta != 0.0

    @property
    def r(self) -> float:
        """r = (aF_v² + b)/(aJ²) (1/s²), eq. (20)."""
        return _rate_r(self.J, self.Fv, self.a, self.b)

    @property
    def sqrt_r(self) -> float:
        """√r (1/s), the rate of the sinh/cosh of eq. (21)."""
        return math.sqrt(self.r)

    @property
    def x(self) -> float:
        """x = √r·t_f, the dimensionless duration; small x ⇒ parabolic q̇, large x ⇒ plateau."""
        return self.sqrt_r * self.t_f

    @property
    def _fx(self) -> float:
        return float(_f(np.array(self.x)))

    @property
    def zeta(self) -> float:
        """ζ (rad/s) of eq. (22) = Δ√r tanh(x/2)/f(x)."""
        if not self.moving:
            return 0.0
        return self.delta * self.sqrt_r * math.tanh(0.5 * self.x) / self._fx

    @property
    def nu(self) -> float:
        """ν (rad/s) of eq. (22) = −Δ√r/f(x)."""
        if not self.moving:
            return 0.0
        return -self.delta * self.sqrt_r / self._fx

    @property
    def C(self) -> float:
        """C = rν (rad/s³), right-hand side of the (jerk) Euler–Lagrange eq. (20)."""
        return self.r * self.nu

    # ----- evaluation ---------------------------------------------------------------------
    def _u(self, t: np.ndarray | float) -> np.ndarray:
        """√r·t for t clipped to [0, t_f]; same shape as ``t``."""
        return self.sqrt_r * np.clip(np.asarray(t, dtype=float), 0.0, self.t_f)

    def _scale(self) -> float:
        """Δ/((1 + e^{−x}) f(x)) (rad), the common factor of the stable forms."""
        return self.delta / ((1.0 + math.exp(-self.x)) * self._fx)

    def velocity(self, t: np.ndarray | float) -> np.ndarray:
        """q̇(t) (rad/s), eq. (21) in the overflow-free form Δ s E(st) E(s(t_f−t))/((1+e^{−x})f)."""
        u = self._u(t)
        if not self.moving:
            return np.zeros_like(u)
        x = self.x
        return self._scale() * self.sqrt_r * np.expm1(-u) * np.expm1(u - x)

    def acceleration(self, t: np.ndarray | float) -> np.ndarray:
        """q̈(t) (rad/s²), derivative of eq. (21): Δ s² (e^{−st} − e^{−s(t_f−t)})/((1+e^{−x})f)."""
        u = self._u(t)
        if not self.moving:
            return np.zeros_like(u)
        tau = u - 0.5 * self.x
        a_tau = np.abs(tau)
        # e^{−u} − e^{u−x} = sign(τ) e^{|τ|−x/2} expm1(−2|τ|): no overflow, exact zero at mid-time.
        diff = np.sign(tau) * np.exp(a_tau - 0.5 * self.x) * np.expm1(-2.0 * a_tau)
        return self._scale() * self.r * diff

    def jerk(self, t: np.ndarray | float) -> np.ndarray:
        """q⃛(t) (rad/s³) = r q̇ + C (eq. 20, which is in the jerk: the report's q̈ is a typo)."""
        u = self._u(t)
        if not self.moving:
            return np.zeros_like(u)
        return -self._scale() * self.r * self.sqrt_r * (np.exp(-u) + np.exp(u - self.x))

    def position(self, t: np.ndarray | float) -> np.ndarray:
        """q(t) (rad), q_0 + ∫₀ᵗ q̇; odd about t_f/2, so the far half is mirrored for accuracy."""
        u = self._u(t)
        if not self.moving:
            return np.full_like(u, self.q0)
        x = self.x
        near = np.minimum(u, x - u)
        frac = self._travelled_fraction(near)
        frac = np.where(u <= 0.5 * x, frac, 1.0 - frac)
        return self.q0 + self.delta * frac

    def _travelled_fraction(self, u: np.ndarray) -> np.ndarray:
        """(q − q_0)/Δ at √r·t = u ∈ [0, x/2] (dimensionless), same shape as ``u``."""
        x = self.x
        fx = self._fx
        if x < _SMALL_X:
            # u − sinh u + tanh(x/2)(cosh u − 1): both parts O(u²x), no cancellation worse than 3×.
            p = -_sinh_minus_id(u) + math.tanh(0.5 * x) * 2.0 * np.sinh(0.5 * u) ** 2
            return p / fx
        # ψ(−u) − e^{−x}ψ(u), with e^{−x}ψ(u) expanded so that e^{u} never overflows (u ≤ x/2).
        e_x = math.exp(-x)
        tail = np.empty_like(u)
        big = u >= 1.0
        tail[big] = np.exp(u[big] - x) - (1.0 + u[big]) * e_x
        tail[~big] = e_x * _expm1_minus_id(u[~big])
        return (_expm1_minus_id(-u) - tail) / ((1.0 + e_x) * fx)

    def torque(self, t: np.ndarray | float) -> np.ndarray:
        """Γ(t) = J q̈ + F_v q̇ + F_s sign(Δ) (N·m), eq. (8).

        Coulomb friction is taken in the direction of motion on the closed interval [0, t_f]
        (the endpoints, where q̇ = 0, included) — the convention of eq. (10); zero if q0 == qf.
        """
        u = self._u(t)
        if not self.moving:
            return np.zeros_like(u)
        return (
            self.J * self.acceleration(t)
            + self.Fv * self.velocity(t)
            + self.Fs * math.copysign(1.0, self.delta)
        )

    # ----- heat ---------------------------------------------------------------------------
    def mean_heat_rate(self) -> float:
        """(1/t_f)∫(aΓ² + b q̇²) dt (K), closed form of eq. (10); 0 for the motionless profile."""
        if not self.moving:
            return 0.0
        return float(_min_rate(np.asarray(self.t_f), self.J, self.Fv, self.Fs, self.a, self.b, self.delta))

    def heat(self) -> float:
        """∫(aΓ² + b q̇²) dt (K·s) over [0, t_f] (eq. 4 for one point)."""
        return self.mean_heat_rate() * self.t_f

    def steady_temperature(self, c: float) -> float:
        """c + mean heat rate (K): the stabilised temperature if this motion is repeated (eq. 10)."""
        return float(c) + self.mean_heat_rate()

    def as_time_law(self) -> AnalyticTimeLaw:
        """This profile as a :class:`TimeLaw` λ = (q − q_0)/Δ, for use along a path."""
        if not self.moving:
            raise InvalidInput("a motionless profile (q0 == qf) has no time law λ: [0, t_f] → [0, 1]")
        return AnalyticTimeLaw(self)


class AnalyticTimeLaw(TimeLaw):
    """λ(t) = (q(t) − q_0)/Δ of an :class:`AnalyticProfile`; its shape depends only on √r·t_f."""

    def __init__(self, profile: AnalyticProfile) -> None:
        self.profile = profile

    @property
    def duration(self) -> float:
        return self.profile.t_f

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = self.profile
        return (p.position(t) - p.q0) / p.delta, p.velocity(t) / p.delta, p.acceleration(t) / p.delta


def min_heat_profile(
    J: float, Fv: float, Fs: float, a: float, b: float, q0: float, qf: float, t_f: float
) -> AnalyticProfile:
    """The profile of least ∫(aΓ² + bq̇²)dt from q0 to qf in a fixed t_f s (eqs. 20–22)."""
    return AnalyticProfile(J, Fv, Fs, a, b, q0, qf, t_f)


def _solve_t_f(J: float, Fv: float, Fs: float, a: float, b: float, delta: float, budget: float) -> float:
    """Unique root t_f (s) of h(t_f) = T_max − c (eq. 10), bracketed then solved by Brent."""
    d = abs(delta)
    excess = budget - a * Fs * Fs
    k = a * Fv * Fv + b

    def g(t: float) -> float:
        return float(_min_rate(np.asarray(t), J, Fv, Fs, a, b, d)) - budget

    # Each term of h − aF_s² is below the excess at the root and bounded below by kΔ²/t²,
    # 12aJ²Δ²/t⁴ (as x/f(x) ≥ max(1, 12/x²)) and 2aF_vF_s|Δ|/t: so t_lo ≤ t_f.
    lo = max(
        math.sqrt(k * d * d / excess),
        (12.0 * a * J * J * d * d / excess) ** 0.25,
        2.0 * a * Fv * Fs * d / excess,
    )
    g_lo = g(lo)
    while g_lo < 0:  # only by rounding when t_lo is already the root
        lo *= 0.5
        g_lo = g(lo)
    if g_lo == 0:
        return lo
    hi = 2.0 * lo
    for _ in range(2000):
        if g(hi) < 0:
            break
        lo, hi = hi, 2.0 * hi
    else:  # pragma: no cover - h decreases to aF_s² < budget, so this cannot happen
        raise RuntimeError("analytic_min_time: could not bracket t_f")
    return float(brentq(g, lo, hi, xtol=1e-300, rtol=4.0 * np.finfo(float).eps, maxiter=500))


def analytic_min_time(
    J: float, Fv: float, Fs: float, a: float, b: float, c: float, T_max: float, q0: float, qf: float
) -> AnalyticProfile:
    """Minimum-time motion q0 → qf whose stabilised temperature is T_max (report eqs. 9–11, 20–22).

    Returns the :class:`AnalyticProfile` of least heat at the t_f solving eq. (10); q0 == qf
    gives the motionless, zero-duration profile. Raises ValueError naming the argument for
    invalid constants, and when T_max − c ≤ a F_s² (Coulomb friction alone already exceeds
    the budget however slowly the axis moves).
    """
    J, Fv, Fs, a, b, q0, qf = _check_axis(J, Fv, Fs, a, b, q0, qf)
    c = _check_finite("c", c)
    T_max = _check_finite("T_max", T_max)
    if not T_max > c:
        raise InvalidInput(
            f"T_max must be > c (the budget T_max - c must be positive), got T_max={T_max:g}, c={c:g}"
        )
    if qf == q0:
        return AnalyticProfile(J, Fv, Fs, a, b, q0, qf, 0.0)
    budget = T_max - c
    floor = a * Fs * Fs
    if budget <= floor:
        raise InvalidInput(
            f"infeasible: the smallest achievable mean heat rate is a*Fs**2 = {floor:g} K (as t_f -> inf), "
            f"not below the budget T_max - c = {budget:g} K; T_max must exceed c + a*Fs**2 = {c + floor:g}"
        )
    t_f = _solve_t_f(J, Fv, Fs, a, b, qf - q0, budget)
    return AnalyticProfile(J, Fv, Fs, a, b, q0, qf, t_f)
