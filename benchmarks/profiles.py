"""Profile generators (issue 4): the 6-DOF spline optimum against finite differences and toppra.

On every motion of the built-in task ``pick_and_place_9`` and the first motion of ``simple``
(planner robot ``default_rx90()``, the shipped identified thermal model):

1. the median solve time of one 30-knot spline optimum (target: under 20 ms), and the same with
   ``SplineOptions(gradient="finite-difference")`` (target: analytic at least 5× faster); the
   calls are repeated on the same motion, so after the first one the motion's set-up comes from
   ``spline_optimum``'s cache (the first call's time is printed too);
2. toppra's time-optimal parametrisation of the same path under the joint velocity limits and the
   peak torques, then *derated*: the torque bounds scaled by one factor k ∈ (0, 1], found by
   bisection, until the thermal constraint of the motion alone holds on 1 ms traces — what an
   integrator would do today. Compared with our optimum: duration and solve-time ratios.

toppra's torque constraint is ``a(s)s̈ + b(s)ṡ² + c(s)`` and cannot hold the viscous friction
F_v·q'(s)·ṡ, which is linear in ṡ (left out, toppra's torques exceed the peaks by 15–27 % on
these motions). :class:`ViscousTorqueConstraint` adds it with a conservative linearisation in
x = ṡ² and a few fixed-point passes; see its docstring.

    .venv/bin/python benchmarks/profiles.py    # with OPENBLAS_NUM_THREADS=1 unless it is set
    .venv/bin/python benchmarks/profiles.py --generated [N [SEED]]   # issue 15, see _generated.py
        [--max-via K --via-fraction F]   # via-point motions through 2…K via points (default 4, 0.4)
    .venv/bin/python benchmarks/profiles.py --generated-timing [N [SEED]]   # our solve times alone
    .venv/bin/python benchmarks/profiles.py --reference   # the reference computation alone
    .venv/bin/python benchmarks/profiles.py --help
"""

from __future__ import annotations

import datetime
import hashlib
import os
import statistics
import sys
import time
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import numpy as np
import toppra
import toppra.algorithm as ta
import toppra.constraint as tc
from _common import machine, median_time
from _profiles_cli import blas_threads_probe, parse_args
from toppra.constraint import DiscretizationType
from toppra.constraint.linear_constraint import canlinear_colloc_to_interpolate

from thermopt_core.cell import builtin_task
from thermopt_core.profiles import SplineOptions, spline_optimum
from thermopt_core.robot import RobotModel, default_rx90
from thermopt_core.thermal import ThermalModel
from thermopt_core.thermal.defaults import default_thermal_model

DT = 1e-3  # trace sampling (s), the same for both generators
# Thermal residual accepted on the 1 ms traces, relative to budget·t_f: the tolerance of the
# spline optimum's own dense re-check (a trapezoid sum at 1 ms is ~1e-5 off). Applied to both.
THERMAL_TOL = 1e-4
TORQUE_TOL = 1e-9  # relative, as the spline optimum's dense check
FACTOR_TOL = 1e-4  # bisection stops when the derating factor is known to this (absolute)
VISCOUS_PASSES = 3  # fixed-point passes of the viscous linearisation (converged to 1e-5 s at 3)
PATH_SAMPLES = 100  # λ samples of our path Q(λ) given to toppra.SplineInterpolator
TIME_BUDGET_S = 1.5  # wall time of one block of repeated calls of a timed measurement
ROUNDS = 3  # blocks per measurement; analytic and finite-difference blocks interleaved
# toppra's more accurate scheme (each interval's constraints at both ends); with collocation
# toppra's torques exceed the peaks by up to 8 % between gridpoints on these motions.
SCHEME = DiscretizationType.Interpolation
# OpenBLAS threads. Unset, OpenBLAS starts one thread per core; when the other core is busy
# (this shared 2-core machine) the spline optimum then runs ~10× slower (the probe at the end
# shows it). The benchmark re-executes itself with 1 unless the variable is set.
BLAS_VAR = "OPENBLAS_NUM_THREADS"


class ViscousTorqueConstraint(tc.JointTorqueConstraint):
    """toppra's joint torque constraint plus viscous friction F_v·q'(s)·ṡ, conservatively.

    ``inv_dyn`` is the rigid-body part of ``robot.inverse_dynamics`` (its friction removed),
    Coulomb friction is toppra's ``fs_coef``. The viscous term k√x (k = F_v·q'_j(s), x = ṡ²) is
    concave in x, so on the row where it pushes toward the bound it is replaced by its tangent at
    x0 (an upper bound, exact at x0) and on the row where it relieves the bound by its secant
    from 0 to the velocity-limited x_max (a lower bound on [0, x_max], exact at both ends). Every
    solution of the linearised problem meets the true torque bounds at the gridpoints. Passes with
    x0 = the previous pass's ṡ² never lose feasibility and converge to the exact tangent.
    """

    def __init__(self, inv_dyn, tau_lim, fs_coef, fv_coef, vlim, x0=None, discretization_scheme=SCHEME):
        super().__init__(inv_dyn, tau_lim, fs_coef, DiscretizationType.Collocation)
        self.scheme = discretization_scheme
        self.fv_coef = np.asarray(fv_coef, dtype=float)
        self.vlim = np.asarray(vlim, dtype=float)
        self.x0 = x0

    def compute_constraint_params(self, path, gridpoints):
        a, b, c, _, _, _, _ = super().compute_constraint_params(path, gridpoints)
        ps = path.evald(gridpoints)
        with np.errstate(divide="ignore"):
            x_max = np.minimum(np.min((self.vlim / np.abs(ps)) ** 2, axis=1), 1e12)
        x0 = x_max if self.x0 is None else np.clip(self.x0, 1e-6 * x_max, x_max)
        r0, rm = np.sqrt(x0)[:, None], np.sqrt(x_max)[:, None]
        k = self.fv_coef * ps
        kp, kn = np.maximum(k, 0.0), np.minimum(k, 0.0)
        up_b, up_c = kp / (2 * r0) + kn / rm, kp * r0 / 2  # ≥ k√x on [0, x_max]
        lo_b, lo_c = kp / rm + kn / (2 * r0), kn * r0 / 2  # ≤ k√x on [0, x_max]
        n = self.dof
        f = np.zeros((2 * n, 2 * n))
        f[:n, :n], f[n:, n:] = np.eye(n), -np.eye(n)
        g = np.concatenate([self.tau_lim[:, 1], -self.tau_lim[:, 0]])
        colloc = (np.hstack([a, a]), np.hstack([b + up_b, b + lo_b]), np.hstack([c + up_c, c + lo_c]), f, g)
        if self.scheme == DiscretizationType.Collocation:
            return *colloc, None, None
        return canlinear_colloc_to_interpolate(*colloc, None, None, gridpoints, identical=True)


@dataclass
class Check:
    """A 1 ms trace checked with ``robot.inverse_dynamics`` and ``thermal.constraint``."""

    duration: float
    thermal: float  # max over thermal points of the residual / (budget·t_f); ≤ THERMAL_TOL holds
    torque: float  # max |Γ| / Γ_peak, the two rest samples left out (see check_trace)
    velocity: float  # max |q̇| / v_max

    @property
    def ok(self) -> bool:
        return self.thermal <= THERMAL_TOL and self.torque <= 1 + TORQUE_TOL


def check_trace(robot: RobotModel, thermal: ThermalModel, t, q, qd, qdd) -> Check:
    """The peak check leaves out t = 0 and t_f: there q̇ = 0 and the model's sign(0) = 0 drops the
    Coulomb torque while a bang-bang profile still brakes at full torque (a jump of F_s at the very
    last sample, toppra's only "violation" with the interpolation scheme)."""
    tau = robot.inverse_dynamics(q, qd, qdd)
    residual = thermal.constraint(t, tau, qd) / (thermal.budget_rate * t[-1])
    return Check(
        float(t[-1]),
        float(np.max(residual)),
        float(np.max(np.abs(tau[1:-1]) / robot.peak_torque)),
        float(np.max(np.abs(qd) / robot.velocity_limit)),
    )


def check_toppra(robot, thermal, traj) -> Check:
    t = np.linspace(0.0, traj.duration, max(1, int(np.ceil(traj.duration / DT - 1e-9))) + 1)
    return check_trace(robot, thermal, t, traj(t), traj(t, 1), traj(t, 2))


def check_profile(robot, thermal, profile) -> Check:
    s = profile.sample(profile.time_law.grid(DT))
    return check_trace(robot, thermal, s.t, s.q, s.qd, s.qdd)


class Toppra:
    """toppra on one of our paths for ``robot``; counts its TOPPRA calls."""

    def __init__(self, robot: RobotModel, path) -> None:
        self.robot = robot
        lam = np.linspace(0.0, 1.0, PATH_SAMPLES)
        self.path = toppra.SplineInterpolator(lam, path.sample(lam).q)  # s ≡ λ
        self.calls = 0
        self.gridpoints = 0

    def _inv_dyn(self, q, qd, qdd):
        return self.robot.rnea(q, qd, qdd)[0]  # inverse_dynamics without friction

    def call(self, torque_factor=1.0, velocity_factor=1.0, x0=None, gridpoints=None):
        """One TOPPRA call: (algorithm, trajectory or None)."""
        self.calls += 1
        vlim = velocity_factor * self.robot.velocity_limit
        tau = torque_factor * self.robot.peak_torque
        constraints = [
            tc.JointVelocityConstraint(vlim),
            ViscousTorqueConstraint(
                self._inv_dyn, np.column_stack([-tau, tau]), self.robot.coulomb, self.robot.viscous, vlim, x0
            ),
        ]
        alg = ta.TOPPRA(
            constraints,
            self.path,
            gridpoints=gridpoints,
            solver_wrapper="seidel",
            parametrizer="ParametrizeConstAccel",
        )
        return alg, alg.compute_trajectory()

    def solve(self, torque_factor=1.0, velocity_factor=1.0):
        """The parametrisation with viscous friction: VISCOUS_PASSES calls; None if infeasible."""
        x0 = grid = None
        traj = None
        for _ in range(VISCOUS_PASSES):
            alg, traj = self.call(torque_factor, velocity_factor, x0, grid)
            if traj is None:
                return None
            x0, grid = alg.problem_data.sd_vec**2, alg.gridpoints
        self.gridpoints = grid.size
        return traj


@dataclass
class Derating:
    factor: float | None  # torque factor k (None: no k works)
    check: Check | None  # the derated trajectory's trace
    bound: bool  # thermally bound: the thermal constraint fails at full torque bounds
    calls: int
    infeasible_at: tuple[float, float] | None = None  # (smallest k toppra solves, thermal residual there)
    velocity_factor: float | None = None  # fallback: velocity limits scaled, full torque bounds


def _bisect(status) -> tuple[float | None, Check | None, float, Check | None]:
    """Largest f in (0, 1] with status 'ok', status ordered fail < ok < hot along f.

    Returns (f_ok, its check, lowest f found hot, its check)."""
    lo, hi, best, hot = 0.0, 1.0, (None, None), None
    while hi - lo > FACTOR_TOL:
        mid = (lo + hi) / 2
        st, chk = status(mid)
        if st == "hot":
            hi, hot = mid, chk
        else:
            lo = mid
            if st == "ok":
                best = (mid, chk)
    return best[0], best[1], hi, hot


def derate(top: Toppra, thermal: ThermalModel) -> Derating:
    """Scale toppra's torque bounds by bisection until the motion's thermal constraint holds."""
    robot = top.robot
    top.calls = 0

    def status(torque_factor=1.0, velocity_factor=1.0):
        traj = top.solve(torque_factor, velocity_factor)
        if traj is None:
            return "fail", None
        chk = check_toppra(robot, thermal, traj)
        return ("ok" if chk.ok else "hot"), chk

    st, chk = status()
    bound = chk is None or chk.thermal > THERMAL_TOL
    if st == "ok":
        return Derating(1.0, chk, False, top.calls)
    k, chk, k_hot, hot = _bisect(lambda f: status(torque_factor=f))
    if k is not None:
        return Derating(k, chk, bound, top.calls)
    # No torque factor works (toppra fails below the gravity load before the motion cools
    # enough): fall back to scaling the velocity limits at full torque bounds.
    kv, chk, _, _ = _bisect(lambda f: status(velocity_factor=f))
    return Derating(None, chk, True, top.calls, (k_hot, hot.thermal if hot else float("nan")), kv)


@dataclass
class Row:
    label: str
    path_kind: str
    ours: Check
    status: str
    iterations: int
    evaluations: int
    t_ours: float  # median wall time (s): median of the ROUNDS block medians
    n_ours: int
    fd_duration: float
    fd_iterations: int
    fd_evaluations: int
    t_fd: float
    n_fd: int
    ours_no_thermal: float
    top_full: Check
    gridpoints: int
    derating: Derating
    t_derate: float
    t_call: float
    t_first: float = 0.0  # wall time (s) of the motion's first solve: set-up not yet cached


def _repeat(first_s: float, lo: int, hi: int) -> int:
    return int(min(hi, max(lo, TIME_BUDGET_S // max(first_s, 1e-9))))


def _timed(fn) -> tuple[object, float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def measure(label, path, robot, thermal) -> Row:
    # one 30-knot optimum, as the table's targets say (no limit-bound refinement)
    fd_opt = SplineOptions(gradient="finite-difference", limit_bound_knots=0)
    opt = SplineOptions(limit_bound_knots=0)

    def ours():
        return spline_optimum(robot, path, thermal, options=opt)

    def ours_fd():
        return spline_optimum(robot, path, thermal, options=fd_opt)

    res, first = _timed(ours)
    fd, first_fd = _timed(ours_fd)
    n_ours, n_fd = _repeat(first, 2, 20), _repeat(first_fd, 1, 10)
    blocks, blocks_fd = [], []
    for _ in range(ROUNDS):  # interleaved, so a load change on the shared machine hits both
        blocks.append(median_time(ours, repeat=n_ours, warmup=0))
        blocks_fd.append(median_time(ours_fd, repeat=n_fd, warmup=0))
    t_ours, t_fd = statistics.median(blocks), statistics.median(blocks_fd)
    n_ours, n_fd = n_ours * ROUNDS, n_fd * ROUNDS
    no_thermal = spline_optimum(robot, path, None, options=opt)

    top = Toppra(robot, path)
    full = top.solve()
    top_full = check_toppra(robot, thermal, full)
    der = derate(top, thermal)
    t_derate = median_time(lambda: derate(top, thermal), repeat=3, warmup=0)
    der.calls = top.calls
    t_call = median_time(lambda: top.call(), repeat=30, warmup=2)
    return Row(
        label,
        type(path).__name__,
        check_profile(robot, thermal, res.profile),
        res.status.value,
        res.iterations,
        res.evaluations,
        t_ours,
        n_ours,
        fd.duration,
        fd.iterations,
        fd.evaluations,
        t_fd,
        n_fd,
        no_thermal.duration,
        top_full,
        top.gridpoints,
        der,
        t_derate,
        t_call,
        first,
    )


def _derating_cell(d: Derating) -> str:
    if not d.bound:
        return f"{d.factor:.4f} (not thermally bound{'' if d.factor == 1 else '; peak torque check'})"
    if d.factor is not None:
        return f"{d.factor:.4f}"
    k, c = d.infeasible_at
    return (
        f"none: toppra infeasible below k = {k:.3f}, thermal residual {c:+.2f}·budget·t_f there; "
        f"velocity limits ×{d.velocity_factor:.4f} instead"
    )


def print_tables(rows: list[Row]) -> None:
    print("\n### Spline optimum: solve time, analytic vs finite-difference gradients\n")
    print(
        "| motion | t_f ours (s) | status | iterations / evaluations | solve, analytic (ms) "
        "| finite-difference: t_f (s), iterations / evaluations | solve, FD (ms) | FD / analytic |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r.label} | {r.ours.duration:.4f} | {r.status} | {r.iterations} / {r.evaluations} "
            f"| {r.t_ours * 1e3:.1f} (×{r.n_ours}) "
            f"| {r.fd_duration:.4f}, {r.fd_iterations} / {r.fd_evaluations} "
            f"| {r.t_fd * 1e3:.1f} (×{r.n_fd}) | {r.t_fd / r.t_ours:.1f}× |"
        )
    med_a = statistics.median(r.t_ours for r in rows)
    med_f = statistics.median(r.t_fd for r in rows)
    med_ratio = statistics.median(r.t_fd / r.t_ours for r in rows)
    print(
        f"| **median** | | | {statistics.median(r.iterations for r in rows):.0f} / "
        f"{statistics.median(r.evaluations for r in rows):.0f} | **{med_a * 1e3:.1f}** | "
        f"| **{med_f * 1e3:.1f}** | **{med_ratio:.1f}×** (ratio of medians {med_f / med_a:.1f}×) |"
    )

    print("\n### Side by side with toppra (derated for the thermal constraint)\n")
    print(
        "| motion | toppra full bounds: t_f (s), thermal residual / (budget·t_f) | derating factor k "
        "| toppra derated t_f (s) "
        "| ours t_f (s) | **t_f toppra-derated / ours** | toppra full / ours without thermal "
        "| derating time (ms), TOPPRA calls | derating / ours | 1 TOPPRA call (ms) | 1 call / ours "
        "| max Γ/Γ_peak, q̇/v_max: toppra-derated; ours "
        "| thermal residual / (budget·t_f): toppra-derated; ours |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        d = r.derating
        print(
            f"| {r.label} | {r.top_full.duration:.4f}, {r.top_full.thermal:+.3f} | {_derating_cell(d)} "
            f"| {d.check.duration:.4f} | {r.ours.duration:.4f} "
            f"| **{d.check.duration / r.ours.duration:.3f}** "
            f"| {r.top_full.duration / r.ours_no_thermal:.3f} "
            f"| {r.t_derate * 1e3:.0f}, {d.calls} | {r.t_derate / r.t_ours:.2f}× | {r.t_call * 1e3:.1f} "
            f"| {r.t_call / r.t_ours:.3f}× | {d.check.torque:.4f}, {d.check.velocity:.4f}; "
            f"{r.ours.torque:.4f}, {r.ours.velocity:.4f} | {d.check.thermal:+.1e}; {r.ours.thermal:+.1e} |"
        )
    ratios = [r.derating.check.duration / r.ours.duration for r in rows]
    print(
        f"| **median** | | | | | **{statistics.median(ratios):.3f}** "
        f"| {statistics.median(r.top_full.duration / r.ours_no_thermal for r in rows):.3f} "
        f"| {statistics.median(r.t_derate for r in rows) * 1e3:.0f} "
        f"| {statistics.median(r.t_derate / r.t_ours for r in rows):.2f}× "
        f"| {statistics.median(r.t_call for r in rows) * 1e3:.1f} "
        f"| {statistics.median(r.t_call / r.t_ours for r in rows):.3f}× | | |"
    )
    grids = sorted({r.gridpoints for r in rows})
    kinds = sorted({r.path_kind for r in rows})
    print(
        f"\ntoppra {version('toppra')}: seidel solver, {SCHEME.name} scheme, ParametrizeConstAccel, "
        f"gridpoints {grids} "
        f"(propose_gridpoints), path {PATH_SAMPLES} λ samples; our paths: {kinds}."
    )
    print(
        f"targets: one 30-knot optimum under 20 ms: {'met' if med_a < 20e-3 else 'NOT met'} "
        f"(median {med_a * 1e3:.1f} ms); analytic ≥ 5× faster than finite differences: "
        f"{'met' if med_ratio >= 5 else 'NOT met'} (median ratio {med_ratio:.1f}×)."
    )
    print(
        "first solve of each motion (its set-up — knots, path coefficients, index arrays — not yet "
        f"cached): median {statistics.median(r.t_first for r in rows) * 1e3:.1f} ms, "
        f"range {min(r.t_first for r in rows) * 1e3:.1f}–{max(r.t_first for r in rows) * 1e3:.1f} ms."
    )


def _probe() -> None:
    """``--blas-probe``: median wall time (ms) of the first motion's optimum, printed alone."""
    robot = default_rx90()
    path = builtin_task("pick_and_place_9").resolve(robot)[0].path
    thermal = default_thermal_model()
    opt = SplineOptions(limit_bound_knots=0)
    print(median_time(lambda: spline_optimum(robot, path, thermal, options=opt), repeat=10, warmup=1) * 1e3)


def main() -> None:
    args = parse_args(sys.argv[1:])
    if BLAS_VAR not in os.environ:  # see BLAS_VAR; must be set before numpy loads OpenBLAS
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, BLAS_VAR: "1"})
    if args.blas_probe:
        _probe()
        return
    if args.reference:
        from _timing import load, reference_time, reference_workload

        work = reference_workload(default_rx90())
        print(f"{load()}\nreference: {reference_time(work, 20) * 1e3:.2f} ms (median of 20)")
        return
    if args.generated_timing is not None:  # issue 15: our solve times alone
        from _generated import time_ours
        from _timing import load

        count, seed = args.generated_timing
        print(f"machine: {machine()} ({datetime.date.today().isoformat()}); {load()}")
        time_ours(
            default_rx90(),
            default_thermal_model(),
            count,
            seed,
            via_fraction=args.via_fraction,
            max_via=args.max_via,
        )
        print(f"at the end: {load()}")
        return
    if args.generated is not None:  # issue 15: generated motions, toppra-derated and COPP
        from _generated import run_generated
        from _timing import load

        count, seed = args.generated
        print(f"machine: {machine()} ({datetime.date.today().isoformat()}); {load()}")
        print(
            f"{count} motions, seed {seed} (via share {args.via_fraction:g}, 2…{args.max_via} via points); "
            f"toppra {version('toppra')}, copp-py {version('copp-py')}"
        )
        run_generated(
            default_rx90(),
            default_thermal_model(),
            ViscousTorqueConstraint,
            count,
            seed,
            via_fraction=args.via_fraction,
            max_via=args.max_via,
        )
        print(f"at the end: {load()}")
        return
    run_builtin()


def run_builtin() -> None:
    """Issue 4: the built-in motions (see the module docstring)."""
    robot = default_rx90()
    thermal = default_thermal_model()
    motions = [(m.label, m.path) for m in builtin_task("pick_and_place_9").resolve(robot)]
    first = builtin_task("simple").resolve(robot)[0]
    motions.append((f"simple: {first.label}", first.path))
    source = Path(sys.modules[spline_optimum.__module__].__file__).read_bytes()
    print(f"machine: {machine()} ({datetime.date.today().isoformat()})")
    print(f"spline_optimum.py sha1 {hashlib.sha1(source).hexdigest()[:12]} (the version measured)")
    print(f"{BLAS_VAR}={os.environ[BLAS_VAR]}")
    rows = []
    t0 = time.perf_counter()
    for label, path in motions:
        rows.append(measure(label, path, robot, thermal))
        r = rows[-1]
        print(
            f"{label:>20}: ours {r.ours.duration:.4f} s in {r.t_ours * 1e3:.1f} ms "
            f"(FD {r.t_fd * 1e3:.1f} ms); "
            f"toppra derated {r.derating.check.duration:.4f} s in {r.t_derate * 1e3:.0f} ms",
            flush=True,
        )
    print_tables(rows)
    print(blas_threads_probe(__file__, BLAS_VAR))
    print(f"\ntotal benchmark time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
