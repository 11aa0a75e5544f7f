"""Reference optima of the two-level problem for ``paper_tables.py`` (Table 8's third column).

The two-level scheme gives motion i a thermal resource p_i (``TwoLevelResources``); the
controller turns it into the optimal spline profile of sub-problem (6) with *its* models. A
cycle's time is Σ d_i(p_i) + the fixed segments, and its stabilised temperature depends on the
sums over motions of ∫Γ², ∫q̇², ∫|q̇| — so per-motion tables over p_i describe every cycle.

For each motion we solve the spline sub-problem on a grid of resources (the library's own
``MotionPlanner``), store d_i and the integrals, interpolate them (PCHIP) and solve the N-variable
problem min t_c s.t. T(p) ≤ T_max with SLSQP. Four versions:

* **model**: the controller's planner (catalogue robot, identified model) and its own
  prediction of the cycle (what the model-based start aims at);
* **cell**: the same profiles, torques of the *true* robot, identified model (what the complete
  algorithm's measured constraint converges to, without sensor noise);
* **report's definition** (the report's "truly optimal velocity profiles", Table 8): the planner
  *is* the true robot (true friction and payloads), the constraint the identified thermal model
  on its torques — full knowledge of the robot and the cell under the constraint the report
  optimises (it had no truth beyond its models); what the complete algorithm can reach at best;
* **full knowledge**, stricter: the planner *is* the true robot and its thermal model is the true plant
  linearised at the operating point (A = ∂T/∂I, B = ∂T/∂V at fixed mean |q̇|, γ matching the
  plant's stabilised temperature there), re-linearised at the optimum and solved again; the
  constraint is the plant's own stabilised temperature (all non-linearities). ∫|q̇_j| dt is the
  path's joint travel, independent of the time law, so the Coulomb and iron losses do not change
  the optimal shape: the linearisation at fixed mean |q̇| is the right local model.

The interpolated optimum is then evaluated exactly (fresh spline solves), moved by a common
shift of the resources until the binding temperature sits on T_max (secant), and finally run
on a noiseless simulated cell (4 ms ticks) for the cycle time a cell would measure.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.optimize import minimize

from thermopt_core.cell import CellSettings, SimulatedCell, builtin_task
from thermopt_core.optimize.two_level import TwoLevelResources
from thermopt_core.robot import Payload, default_rx90, simulated_hardware_rx90
from thermopt_core.thermal import ThermalModel
from thermopt_core.thermal.defaults import default_plant, default_thermal_model
from thermopt_core.thermal.plant import CycleLoad

T_AMB_C = 25.0
SAMPLES = 1201  # samples per motion for its integrals: a fixed count keeps them smooth in the parameters


def _trapz(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    return 0.5 * ((y[1:] + y[:-1]) * np.diff(t)[:, None]).sum(axis=0)


class _Robots:
    """The true robot with each payload (cached)."""

    def __init__(self) -> None:
        self.base = simulated_hardware_rx90()
        self._cache: dict[tuple[float, float], Any] = {}

    def __call__(self, kg: float, com: float):
        key = (kg, com)
        if key not in self._cache:
            self._cache[key] = self.base.with_payload(Payload.point_mass(kg, com))
        return self._cache[key]


@dataclass
class Integrals:
    """Per motion (or cycle): duration and ∫Γ², ∫q̇², ∫|q̇| per joint, planner's and true torques."""

    d: np.ndarray  # (N,) or scalar
    i2_planner: np.ndarray
    i2_true: np.ndarray
    v2: np.ndarray
    w1: np.ndarray


def motion_integrals(problem: TwoLevelResources, x: np.ndarray, robots: _Robots) -> Integrals:
    """Exact integrals of every motion for resources x (fresh or cached spline solves)."""
    profiles = problem.profiles(np.asarray(x, dtype=float))
    d, i2p, i2t, v2, w1 = [], [], [], [], []
    for motion, prof in zip(problem.motions, profiles, strict=True):
        t = np.linspace(0.0, prof.duration, SAMPLES)
        s = prof.sample(t)
        true = robots(motion.true_payload_kg, motion.payload_com_m).inverse_dynamics(s.q, s.qd, s.qdd)
        d.append(prof.duration)
        i2p.append(_trapz(s.torque**2, t))
        i2t.append(_trapz(true**2, t))
        v2.append(_trapz(s.qd**2, t))
        w1.append(_trapz(np.abs(s.qd), t))
    return Integrals(np.array(d), np.array(i2p), np.array(i2t), np.array(v2), np.array(w1))


def hold_integrals(problem: TwoLevelResources, robots: _Robots) -> tuple[float, np.ndarray, np.ndarray]:
    """Fixed segments (pauses, gripper actions, PLC waits at their mean): duration, ∫Γ² planner, true."""
    total, i2p, i2t = 0.0, 0.0, 0.0
    for hold in problem.task.holds():
        gp = problem.planner.robot_for_payload(hold.declared_payload_kg, hold.payload_com_m).gravity(hold.q)[
            0
        ]
        gt = robots(hold.true_payload_kg, hold.payload_com_m).gravity(hold.q)[0]
        i2p = i2p + gp**2 * hold.duration_s
        i2t = i2t + gt**2 * hold.duration_s
        total += hold.duration_s
    return total, np.asarray(i2p), np.asarray(i2t)


class CycleModel:
    """Cycle time and temperatures of resources x from per-motion tables (PCHIP) or exact solves."""

    def __init__(self, problem: TwoLevelResources, fractions: np.ndarray, robots: _Robots, plant) -> None:
        self.problem = problem
        self.robots = robots
        self.plant = plant
        self.lo, self.hi = problem.bounds()
        self.fractions = np.asarray(fractions, dtype=float)
        self.hold_s, self.hold_i2p, self.hold_i2t = hold_integrals(problem, robots)
        t0 = time.perf_counter()
        rows = [motion_integrals(problem, self.lo + f * (self.hi - self.lo), robots) for f in self.fractions]
        self.table_s = time.perf_counter() - t0
        self.solves = len(rows) * len(problem.motions)
        n = len(problem.motions)
        self._interp = []
        for i in range(n):
            cols = {
                "d": np.array([r.d[i] for r in rows]),
                "i2p": np.array([r.i2_planner[i] for r in rows]),
                "i2t": np.array([r.i2_true[i] for r in rows]),
                "v2": np.array([r.v2[i] for r in rows]),
                "w1": np.array([r.w1[i] for r in rows]),
            }
            self._interp.append({k: PchipInterpolator(self.fractions, v, axis=0) for k, v in cols.items()})

    def x_of(self, u: np.ndarray) -> np.ndarray:
        return self.lo + np.clip(u, 0.0, 1.0) * (self.hi - self.lo)

    def interpolated(self, u: np.ndarray) -> Integrals:
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        get = [{k: f(u[i]) for k, f in self._interp[i].items()} for i in range(len(u))]
        return Integrals(
            np.array([g["d"] for g in get]),
            np.array([g["i2p"] for g in get]),
            np.array([g["i2t"] for g in get]),
            np.array([g["v2"] for g in get]),
            np.array([g["w1"] for g in get]),
        )

    def exact(self, u: np.ndarray) -> Integrals:
        return motion_integrals(self.problem, self.x_of(u), self.robots)

    # ----- cycle figures from per-motion integrals -------------------------------------------
    def cycle_time(self, m: Integrals) -> float:
        return float(np.sum(m.d) + self.hold_s)

    def load(self, m: Integrals) -> CycleLoad:
        tc = self.cycle_time(m)
        return CycleLoad(
            (m.i2_true.sum(0) + self.hold_i2t) / tc, m.v2.sum(0) / tc, m.w1.sum(0) / tc, tc, True
        )

    def temperature(self, m: Integrals, kind: str, thermal: ThermalModel) -> np.ndarray:
        """Stabilised °C per point: ``model`` (planner's torques, identified model), ``cell``
        (true torques, identified model), ``truth`` (the plant)."""
        tc = self.cycle_time(m)
        if kind == "truth":
            return self.plant.representative(self.plant.steady_state(self.load(m), t_amb_c=T_AMB_C))
        i2 = m.i2_planner.sum(0) + self.hold_i2p if kind == "model" else m.i2_true.sum(0) + self.hold_i2t
        return thermal.predict(i2 / tc, m.v2.sum(0) / tc)


def optimise(cm: CycleModel, kind: str, thermal: ThermalModel, t_max: np.ndarray) -> np.ndarray:
    """SLSQP on the interpolated tables from a few starts; the best feasible u."""
    n = len(cm.problem.motions)
    scale = thermal.budget_rate

    def fun(u):
        return cm.cycle_time(cm.interpolated(u))

    def cons(u):
        return (t_max - cm.temperature(cm.interpolated(u), kind, thermal)) / scale

    best_u, best_f = None, np.inf
    for start in (0.5, 0.3, 0.8):
        res = minimize(
            fun,
            np.full(n, start),
            method="SLSQP",
            bounds=[(0.0, 1.0)] * n,
            constraints=[{"type": "ineq", "fun": cons}],
            options={"ftol": 1e-10, "maxiter": 300},
        )
        u = np.clip(res.x, 0.0, 1.0)
        if np.min(cons(u)) >= -1e-6 and fun(u) < best_f:
            best_u, best_f = u, fun(u)
    if best_u is None:  # pragma: no cover - the lower bounds are feasible for these tasks
        raise RuntimeError(f"{kind}: no feasible optimum on the tables")
    return best_u


def settle(
    cm: CycleModel, u: np.ndarray, kind: str, thermal: ThermalModel, t_max: np.ndarray, tol_k: float = 0.02
) -> tuple[np.ndarray, Integrals, list[float]]:
    """Shift every resource by a common δ (s of budget) until the exact binding temperature is T_max.

    Chord iterations with the slope of the interpolated tables (exact solves are not smooth enough
    in p for secants); the step is capped, and the iterate closest to T_max from below is kept.
    """
    span = cm.hi - cm.lo

    def shifted(delta: float) -> np.ndarray:
        return np.clip(u + delta / span, 0.0, 1.0)

    def excess(m: Integrals) -> float:
        return float(np.max(cm.temperature(m, kind, thermal) - t_max))

    h = 1e-3
    ti = [excess(cm.interpolated(shifted(s))) for s in (-h, h)]
    slope = (ti[1] - ti[0]) / (2 * h)
    cap = 0.05 * float(np.max(span))
    delta = 0.0
    m = cm.exact(shifted(delta))
    tried = [(delta, excess(m), m)]
    for _ in range(4):
        err = tried[-1][1]
        if abs(err) < tol_k or slope <= 0:
            break
        delta = delta - float(np.clip(err / slope, -cap, cap))
        m = cm.exact(shifted(delta))
        tried.append((delta, excess(m), m))
    ok = [t for t in tried if t[1] <= tol_k]
    delta, _, m = min(ok, key=lambda t: abs(t[1])) if ok else min(tried, key=lambda t: t[1])
    return shifted(delta), m, [t[1] for t in tried]


def linearise(plant, load: CycleLoad, t_max: np.ndarray, names: tuple[str, ...]) -> ThermalModel:
    """The plant's stabilised temperature linearised in I and V at ``load`` (mean |q̇| held)."""

    def temps(i2, v2):
        cl = CycleLoad(i2, v2, load.mean_abs_velocity, load.duration, True)
        return plant.representative(plant.steady_state(cl, t_amb_c=T_AMB_C))

    i0, v0 = load.mean_sq_torque, load.mean_sq_velocity
    t0 = temps(i0, v0)
    n = i0.size
    a = np.zeros((t0.size, n))
    b = np.zeros((t0.size, n))
    for j in range(n):
        for mat, base, which in ((a, i0, 0), (b, v0, 1)):
            h = 1e-3 * max(base[j], 1e-3 if which else 1.0)
            up = base.copy()
            up[j] += h
            if base[j] > h:
                dn = base.copy()
                dn[j] -= h
                args_up = (up, v0) if which == 0 else (i0, up)
                args_dn = (dn, v0) if which == 0 else (i0, dn)
                mat[:, j] = (temps(*args_up) - temps(*args_dn)) / (2 * h)
            else:
                args_up = (up, v0) if which == 0 else (i0, up)
                mat[:, j] = (temps(*args_up) - t0) / h
    gamma = t0 - T_AMB_C - a @ i0 - b @ v0
    return ThermalModel(
        A=a,
        B=b,
        gamma=gamma,
        t_amb_c=T_AMB_C,
        t_max_c=t_max,
        point_names=names,
        provenance={"source": "true plant linearised in I, V at an operating point (benchmark)"},
    )


def run_on_cell(task, problem: TwoLevelResources, x: np.ndarray, planner_robot) -> dict[str, Any]:
    """One noiseless cycle (PLC waits at their mean) of ``x`` on a cell whose planner is ``problem``'s."""
    cell = SimulatedCell(
        task,
        planner_robot=planner_robot,
        thermal_model=problem.thermal,
        settings=CellSettings(noise=False, plc_jitter=False),
        seed=0,
    )
    cmd = problem.command(x)
    m = cell.execute(cmd)
    return {
        "cycle_time_s": m.cycle_time_s,
        "true_stab_c": m.truth.stabilised_c.tolist(),
        "events": list(m.events),
        "measurement": m,
        "command": cmd,
    }


def _identified_optimum(task, cm: CycleModel, kind: str, identified: ThermalModel, t_max, planner_robot):
    """The optimum of ``cm``'s tables under the identified model (``kind``: whose torques), settled
    on T_max, then one noiseless cell cycle; the record and the exact integrals at the optimum."""
    u = optimise(cm, kind, identified, t_max)
    u, m, errors = settle(cm, u, kind, identified, t_max)
    x = cm.x_of(u)
    ran = run_on_cell(task, cm.problem, x, planner_robot)
    c, temp = cm.problem.measured(ran["measurement"], ran["command"])
    record = {
        "x": x.tolist(),
        "cycle_time_continuous_s": cm.cycle_time(m),
        "predicted_c": cm.temperature(m, kind, identified).tolist(),
        "true_stab_continuous_c": cm.temperature(m, "truth", identified).tolist(),
        "settle_errors_k": errors,
        "cell_cycle_time_s": ran["cycle_time_s"],
        "cell_measured_max_c": float(np.max(c)),
        "cell_measured_temperature_c": temp.tolist(),
        "cell_true_stab_c": ran["true_stab_c"],
        "cell_events": ran["events"],
    }
    return record, m


def reference_optima(
    task_name: str, t_max_c: float | None = None, grid: int = 9, iterations: int = 2
) -> dict[str, Any]:
    """The model, cell and full-knowledge optima of the two-level problem for a built-in task."""
    wall0 = time.perf_counter()
    task = builtin_task(task_name)
    identified = default_thermal_model()
    if t_max_c is not None:
        identified = identified.with_limits(t_max_c=t_max_c)
    t_max = identified.t_max_c
    robots = _Robots()
    plant = default_plant(robots.base)
    # Chebyshev–Lobatto fractions: dense near the bounds where the spline switches to limit-bound.
    fractions = 0.5 - 0.5 * np.cos(np.pi * np.arange(grid) / (grid - 1))
    out: dict[str, Any] = {"task": task_name, "grid": grid, "iterations": iterations, "solves": 0}

    # The controller's own models: catalogue robot, identified thermal model.
    default_problem = TwoLevelResources(task, default_rx90(), identified)
    cm = CycleModel(default_problem, fractions, robots, plant)
    out["solves"] += cm.solves
    for kind in ("model", "cell"):
        out[kind], m = _identified_optimum(task, cm, kind, identified, t_max, default_rx90())
        if kind == "cell":
            operating = cm.load(m)

    # The report's "truly optimal profiles": computed with full knowledge of the robot and the
    # cell (the true robot plans, true payloads, PLC waits at their mean) under the constraint
    # the report optimises, the identified thermal model on those torques.
    rd_problem = TwoLevelResources(task, robots.base, identified)
    rd = CycleModel(rd_problem, fractions, robots, plant)
    out["solves"] += rd.solves
    out["report_definition"], _ = _identified_optimum(task, rd, "cell", identified, t_max, robots.base)

    # Full knowledge: the true robot plans, with the plant linearised where the cycle runs.
    history = []
    fk_problem = None
    for it in range(iterations):
        lin = linearise(plant, operating, t_max, identified.point_names)
        fk_problem = TwoLevelResources(task, robots.base, lin)
        fk = CycleModel(fk_problem, fractions, robots, plant)
        out["solves"] += fk.solves
        u = optimise(fk, "truth", lin, t_max)
        m = fk.exact(u)
        out["solves"] += len(task.motions)
        operating = fk.load(m)
        history.append(
            {
                "iteration": it,
                "cycle_time_interpolated_s": fk.cycle_time(fk.interpolated(u)),
                "cycle_time_exact_s": fk.cycle_time(m),
                "true_stab_exact_c": fk.temperature(m, "truth", lin).tolist(),
                "A11": float(lin.A[0, 0]),
                "B11": float(lin.B[0, 0]),
                "gamma1": float(lin.gamma[0]),
            }
        )
    u, m, errors = settle(fk, u, "truth", lin, t_max)
    x = fk.x_of(u)
    ran = run_on_cell(task, fk_problem, x, robots.base)
    out["full_knowledge"] = {
        "x": x.tolist(),
        "cycle_time_continuous_s": fk.cycle_time(m),
        "true_stab_continuous_c": fk.temperature(m, "truth", lin).tolist(),
        "settle_errors_k": errors,
        "cell_cycle_time_s": ran["cycle_time_s"],
        "cell_true_stab_c": ran["true_stab_c"],
        "cell_events": ran["events"],
        "history": history,
        "linearised_model": lin.to_dict(),
    }
    out["hold_s"] = cm.hold_s
    out["t_max_c"] = t_max.tolist()
    out["wall_s"] = time.perf_counter() - wall0
    return out
