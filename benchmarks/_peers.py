"""Peers of the spline optimum on one motion (issue 15): toppra 0.6 and COPP (copp-py 0.2.3).

Both parametrise our path exactly (toppra through a geometric-path adapter, COPP from our
path's samples at its stations) and return ṡ² at grid stations; their time law is the one both
assume between stations, constant path acceleration (:class:`StationLaw`). Neither can hold
viscous friction F_v·q'(s)·ṡ in its torque constraint (toppra: :class:`ViscousTorqueConstraint`
of benchmarks/profiles.py; COPP: the torque bounds per station less F_s sign(q') and
F_v q' ṡ at the previous pass's ṡ: two passes).

Thermal constraint (eq. 6 with the motion's resource p), both by bisection on 1 ms checks with
the exact heat (thermopt's dense check):
- toppra-derated: the torque bounds scaled by k ∈ (0, 1] until it holds;
- COPP: COPP2-SOCP minimising t_f + w ∫Σ(ν_j τ_j / Γ_j)² dt with ν_j² = A_kj / max A_k (at least
  NU_FLOOR²) of the thermal point k that binds at w = 0, w bisected (in log w) until it holds;
  when Clarabel fails on every weight tried (it often does, NumericalError / PrimalInfeasible),
  COPP's time objective with torque bounds derated like toppra's (mode "k").
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import copp_py as copp
import numpy as np
import toppra.algorithm as ta
import toppra.constraint as tc
from toppra.interpolator import AbstractGeometricPath

from thermopt_core.profiles.base import TimeLaw
from thermopt_core.profiles.spline_optimum.verify import dense_violation, exact_heat

STATIONS = 201  # grid stations of both peers
BISECT_STEPS = 14
COPP_PASSES = 2  # viscous friction: without, then at the first pass's ṡ
NU_FLOOR = 0.1  # smallest ν_j relative to the largest (Clarabel fails on badly scaled weights)
THERMAL_TOL = 1e-9  # seconds of budget, as our own dense check


class StationLaw(TimeLaw):
    """λ(t) with ṡ² = a_i at stations s_i and constant λ̈ between them (both peers' law)."""

    def __init__(self, s: np.ndarray, a: np.ndarray) -> None:
        self.knots = np.asarray(s, dtype=float)
        a = np.maximum(np.asarray(a, dtype=float), 0.0)
        sd = np.sqrt(a)
        ds = np.diff(self.knots)
        dt = 2 * ds / np.maximum(sd[:-1] + sd[1:], 1e-300)
        self.times = np.concatenate([[0.0], np.cumsum(dt)])
        self._sd, self._acc = sd, (a[1:] - a[:-1]) / (2 * ds)

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def evaluate(self, t):
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self._acc.size - 1)
        tau = t - self.times[i]
        ld = self._sd[i] + self._acc[i] * tau
        lam = self.knots[i] + self._sd[i] * tau + 0.5 * self._acc[i] * tau * tau
        return np.minimum(lam, 1.0), ld, self._acc[i].copy()


def fast_check(robot, path, thermal, resource, law) -> dict[str, float]:
    """thermopt's dense check (1 ms limits, exact heat); thermal in seconds of budget."""
    v = dense_violation(robot, path, thermal, resource, law, 1e-3)
    v["thermal_s"] = v["thermal"] * law.duration
    return v


class _ExactPath(AbstractGeometricPath):
    """Our path Q(λ) as toppra's geometric path (s ≡ λ)."""

    def __init__(self, path, n: int) -> None:
        self._path, self._n = path, n

    def __call__(self, ss, order: int = 0):
        scalar = np.isscalar(ss)
        s = self._path.sample(np.atleast_1d(np.asarray(ss, dtype=float)))
        out = (s.q, s.dq, s.ddq)[order]
        return out[0] if scalar else out

    @property
    def dof(self) -> int:
        return self._n

    @property
    def path_interval(self):
        return np.array([0.0, 1.0])


@dataclass
class PeerResult:
    law: StationLaw | None
    factor: float | None  # toppra's torque factor or COPP's weight w
    check: dict | None
    solves: int
    seconds: float
    mode: str = ""  # COPP: "w" (weight bisected) or "k" (no weight worked: torque bounds derated)


def toppra_derated(robot, path, thermal, resource, viscous_constraint) -> PeerResult:
    """toppra with torque bounds scaled by bisection until the thermal constraint holds."""
    grid = np.linspace(0.0, 1.0, STATIONS)
    geo = _ExactPath(path, robot.n_joints)
    calls = 0

    def inv_dyn(q, qd, qdd):
        return robot.rnea(q, qd, qdd)[0]

    def solve(k: float, kv: float = 1.0):
        nonlocal calls
        x0, law = None, None
        vlim = kv * robot.velocity_limit
        for _ in range(3):
            calls += 1
            tau = k * robot.peak_torque
            cons = [
                tc.JointVelocityConstraint(vlim),
                viscous_constraint(
                    inv_dyn, np.column_stack([-tau, tau]), robot.coulomb, robot.viscous, vlim, x0
                ),
            ]
            alg = ta.TOPPRA(
                cons, geo, gridpoints=grid, solver_wrapper="seidel", parametrizer="ParametrizeConstAccel"
            )
            if alg.compute_trajectory() is None:
                return None
            x0 = alg.problem_data.sd_vec**2
            law = StationLaw(grid, x0)
        return law

    t0 = time.perf_counter()
    out = _bisect_factor(robot, path, thermal, resource, solve, lambda: calls, t0)
    out.mode = "k"
    if out.law is None:  # no torque factor works (infeasible below the gravity load): velocity limits
        out = _bisect_factor(robot, path, thermal, resource, lambda kv: solve(1.0, kv), lambda: calls, t0)
        out.mode = "v"
    return out


def _bisect_factor(robot, path, thermal, resource, solve, count, t0) -> PeerResult:
    law = solve(1.0)
    chk = None if law is None else fast_check(robot, path, thermal, resource, law)
    if chk is not None and chk["thermal_s"] <= THERMAL_TOL:
        return PeerResult(law, 1.0, chk, count(), time.perf_counter() - t0)
    lo, hi, best = 0.0, 1.0, (None, None, None)
    for _ in range(BISECT_STEPS + 6):
        mid = (lo + hi) / 2
        law = solve(mid)
        chk = None if law is None else fast_check(robot, path, thermal, resource, law)
        if chk is None:
            lo = mid
        elif chk["thermal_s"] <= THERMAL_TOL:
            lo, best = mid, (law, mid, chk)
        else:
            hi = mid
    return PeerResult(best[0], best[1], best[2], count(), time.perf_counter() - t0)


def _clarabel_options():
    """Clarabel's imprecise endings accepted too (MaxIterations, InsufficientProgress): every COPP
    profile is checked afterwards, and Clarabel ends so on many of these problems."""
    settings = copp.clarabel.ClarabelSettings(max_iter=500)
    return copp.clarabel.ClarabelOptions(
        allow_max_iterations=True, allow_insufficient_progress=True, clarabel_settings=settings
    )


def copp_weighted(robot, path, thermal, resource) -> PeerResult:
    """COPP2-SOCP minimising t_f + w∫Σ(ν_j τ_j)², w bisected until the thermal constraint holds."""
    s = np.linspace(0.0, 1.0, STATIONS)
    ps = path.sample(s)
    n = robot.n_joints
    solves = 0

    def inv_dyn(q, dq, ddq):
        return robot.rnea(q[None], dq[None], ddq[None])[0]  # rigid body; friction in the bounds

    def solve(w: float, nu: np.ndarray, k: float = 1.0, kv: float = 1.0):
        nonlocal solves
        sd_prev = np.zeros(s.size)
        law = None
        for _ in range(COPP_PASSES):
            solves += 1
            r = copp.Robot(n, capacity=s.size, inverse_dynamics=inv_dyn)
            r.append_s(s)
            r.set_q(ps.q, ps.dq, ps.ddq, 0)
            vlim = kv * robot.velocity_limit
            r.add_velocity_limits(vlim, -vlim, start_idx_s=0, length=s.size)
            fric = robot.coulomb * np.sign(ps.dq) + robot.viscous * ps.dq * sd_prev[:, None]
            up = np.maximum(k * robot.peak_torque - fric, 1e-6)  # COPP wants upper > 0 > lower
            lo = np.minimum(-k * robot.peak_torque - fric, -1e-6)
            r.add_torque_limits(
                np.ascontiguousarray(up), np.ascontiguousarray(lo), start_idx_s=0, length=s.size
            )
            objectives = [copp.objective.Time(1.0)]
            if w > 0:
                objectives.append(copp.objective.ThermalEnergy(w, robot.peak_torque / nu))  # τ_j ν_j / Γ_j
            problem = copp.solver.copp2_socp.Problem(r, objectives, (0, s.size - 1), (0.0, 0.0))
            try:
                a = np.asarray(copp.solver.copp2_socp.solve(problem, _clarabel_options()))
            except copp.CoppError as exc:
                print(f"    COPP failed at w={w:.3g}: {exc}", flush=True)
                return None
            if not np.all(np.isfinite(a)) or np.min(a[1:-1]) <= 1e-10:  # an imprecise end stalling
                return None
            sd_prev = np.sqrt(np.maximum(a, 0.0))
            law = StationLaw(s, a)
        return law

    t0 = time.perf_counter()
    law = solve(0.0, np.ones(n))
    chk = None if law is None else fast_check(robot, path, thermal, resource, law)
    if law is None:
        return PeerResult(None, None, None, solves, time.perf_counter() - t0)
    if chk["thermal_s"] <= THERMAL_TOL:
        return PeerResult(law, 0.0, chk, solves, time.perf_counter() - t0)
    # ν from the thermal point that binds at w = 0, normalised (its largest entry 1)
    heat = exact_heat(robot, path, thermal, law)
    k = int(np.argmax((heat - thermal.budget_rate * law.duration - resource) / thermal.budget_rate))
    nu = np.sqrt(np.maximum(thermal.A[k] / thermal.A[k].max(), NU_FLOOR**2))
    # bracket w: grow by 10 until the constraint holds
    lo, hi, best = 0.0, None, (None, None, None)
    w = 1e-2
    for _ in range(10):
        law = solve(w, nu)
        chk = None if law is None else fast_check(robot, path, thermal, resource, law)
        if chk is not None and chk["thermal_s"] <= THERMAL_TOL:
            hi, best = w, (law, w, chk)
            break
        lo, w = w, w * 10
    if hi is None:  # Clarabel failed on every weight: COPP's time objective, torque bounds derated
        out = _bisect_factor(robot, path, thermal, resource, lambda k: solve(0.0, nu, k), lambda: solves, t0)
        out.mode = "k"
        if out.law is None:
            out = _bisect_factor(
                robot, path, thermal, resource, lambda kv: solve(0.0, nu, 1.0, kv), lambda: solves, t0
            )
            out.mode = "v"
        return out
    for _ in range(BISECT_STEPS):
        mid = np.sqrt(max(lo, hi * 1e-3) * hi) if lo > 0 else hi / 10
        law = solve(mid, nu)
        chk = None if law is None else fast_check(robot, path, thermal, resource, law)
        if chk is not None and chk["thermal_s"] <= THERMAL_TOL:
            hi, best = mid, (law, mid, chk)
        else:
            lo = mid
        if lo > 0 and hi / lo < 1.001:
            break
    return PeerResult(best[0], best[1], best[2], solves, time.perf_counter() - t0, "w")
