"""The gain ceiling of two-level over uniform on the thermally bound generated tasks.

    PYTHONPATH=. .venv/bin/python benchmarks/gain_ceiling.py [--task-seeds 1 4 5 7 11 13 16 17 18 19]
        [--confidence 0] [--grid 9] [--catalogue] [--json FILE] [--hot-nominal]
    PYTHONPATH=. .venv/bin/python benchmarks/gain_ceiling.py --task-file TASK.json ... --t-max 80

For each task (``generate_case(seed, max_motions=12)``, its ``t_max_c``) both methods are solved
with *full knowledge* and no noise under one constraint set, "the report's definition" of
``_paper_fk.py``: the true robot's peak torques and joint velocity limits (the cell's hardware,
``simulated_hardware_rx90``, carrying the task's true parts) and the identified thermal model
(``default_thermal_model().with_limits(t_max_c=...)``) on the true torques and velocities, PLC
waits at their mean; at ``--confidence 0`` (default) its point estimate, at 0.95 its upper bound
(discrepancy term included), which is what the benchmark's runs hold.

* **uniform ceiling**: the largest common factor f on every bang-zero-bang descriptor
  (``UniformFactor``'s x = ln f) whose cycle, run on a noiseless ``SimulatedCell`` (no sensor
  noise, no PLC jitter), keeps every constraint: a scan of 25 ln f over its bounds, then bisection
  to 1e-7 in ln f at the last feasible→infeasible change. A joint exactly at its velocity limit (a
  descriptor at the controller's 100 % cap) counts as inside, as the cell's events do; the
  second uniform column asks q̇ ≤ 0.999 q̇_max (the margin the two-level splines keep).
* **two-level ceiling**: ``TwoLevelResources`` with the true robot as planner and the true part
  masses (``set_part_masses``); per-motion tables over the resources (``_paper_fk``'s
  ``CycleModel``, ``--grid`` Chebyshev–Lobatto nodes, PCHIP), SLSQP on them from ``_paper_fk``'s
  three starts and five random ones, then a common shift of the resources bisected on noiseless
  cell cycles until the thermal bound on the measured traces is in [T_max − 2e-3 K, T_max] with no
  limit exceeded. A "ceiling" of the tables' method, not a bound on every allocation: the tables
  are interpolated, and a cell-in-the-loop two-level run can end a little faster (review 20:
  7.304–7.308 s on a hand-written J4/J6 spin task against this figure's 7.324 s, +2.7–2.9 % over
  uniform instead of +2.29 %, inside every limit in 200-cycle re-runs); read the gap between a
  run and it to ~0.5 %.
* ``--catalogue``: the same with the planner's own catalogue robot (``default_rx90``) and the true
  part masses (what the identification converges to); a motion whose true peak torque the
  catalogue under-reads gets its limit margin raised and the tables are rebuilt (≤ 4 rounds).

Cycle times are expected ones, as ``unseen_tasks.py`` measures them: the deterministic part of the
noiseless cycle (motions on whole controller ticks) plus each PLC wait's expectation on the ticks
(``deterministic_time_s`` + ``ExpectedWaits``); the records also carry the same with continuous
motion durations. Ceiling gain = 1 − two-level / uniform. The check columns are the answer's own
cell cycle: thermal · peak torque · velocity margins (≤ 0 inside), the thermal bound − T_max, and
the cell's limit events. ``benchmarks/gain_ceiling_check.py`` re-runs every answer on a fresh cell.

``--hot-nominal``: the tasks are ``generate_case(seed, max_motions=12, bound="thermal",
hot_nominal=True)``, the call of ``unseen_tasks.py --hot-nominal`` (T_max below the task's own
cycle). ``TwoLevelResources.bounds`` then reaches below p = 0 by itself where the cycle at p = 0
is over T_max (``_extend_below_nominal``; no thermal offset — full knowledge predicts what the
noiseless cell measures). Its reach there is 2E without a cooling reference (the widest the
library gives, coarse tables) and twice what the uniform ceiling's answer cools each motion with
it (the runs' reach, narrower, may bind): both are searched and the faster kept
(``two_level_other`` the other); the records carry each motion's range (``lower_bounds``,
``upper_bounds``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import numpy as np  # noqa: E402
from _paper_fk import CycleModel, Integrals, _Robots, optimise  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from thermopt_core.cell import CellSettings, CycleCommand, SimulatedCell  # noqa: E402
from thermopt_core.cell.generate import GeneratedCase, generate_case  # noqa: E402
from thermopt_core.cell.task import PlcWait  # noqa: E402
from thermopt_core.optimize.expected import ExpectedWaits, deterministic_time_s  # noqa: E402
from thermopt_core.optimize.factor_search import UniformFactor  # noqa: E402
from thermopt_core.optimize.measured import (  # noqa: E402
    measured_constraints,
    motion_joint_peaks,
    thermal_upper,
)
from thermopt_core.optimize.two_level import MAX_LIMIT_MARGIN, TwoLevelResources  # noqa: E402
from thermopt_core.robot import default_rx90  # noqa: E402
from thermopt_core.thermal import ThermalModel  # noqa: E402
from thermopt_core.thermal.defaults import default_plant, default_thermal_model  # noqa: E402

THERMAL_SEEDS = (1, 4, 5, 7, 11, 13, 16, 17, 18, 19)
TEMP_TOL_K = 2e-3  # the two-level ceiling's temperature within [T_max − TEMP_TOL_K, T_max]


class NoiselessCell:
    """A noiseless cell of a case and the true constraints of a command run on it."""

    def __init__(
        self, case: GeneratedCase, thermal: ThermalModel, confidence: float = 0.0, planner_robot=None
    ) -> None:
        self.case = case
        self.thermal = thermal
        self.confidence = confidence
        self.cell = SimulatedCell(
            case.task,
            planner_robot=planner_robot,
            thermal_model=thermal,
            settings=CellSettings(noise=False, plc_jitter=False),
            seed=0,
        )
        self.hardware = self.cell.true_robot
        self.n = len(case.task.resolve())
        self.wait_means = [w.expected_s for w in case.task.cycle if isinstance(w, PlcWait)]
        self.waits_s = ExpectedWaits(case.task).total_s
        self.runs = 0

    def run(self, command: CycleCommand) -> dict[str, Any]:
        """One cycle: expected t_c, identified-model °C (point estimate, and the bound the constraint
        holds: the upper one at the confidence), the true limit ratios."""
        m = self.cell.execute(command)
        self.runs += 1
        c, temp = measured_constraints(self.thermal, m, self.wait_means, self.confidence)
        bound = self.thermal.t_max_c + c * self.thermal.budget_rate
        # Noiseless: the measured torques are the true robot's (its parts, its friction).
        motion_torque = np.max(
            motion_joint_peaks(m, m.torque, self.hardware.peak_torque, self.n, window=1), axis=1
        )
        torque = np.max(motion_torque)
        velocity = np.max(motion_joint_peaks(m, m.qd, self.hardware.velocity_limit, self.n, window=1))
        cmds = command.for_task(self.case.task)
        planned = [
            self.cell.planner.prepare(mm, c).duration for mm, c in zip(self.cell.motions, cmds, strict=True)
        ]
        margins = {"thermal": float(np.max(c)), "torque": float(torque - 1), "velocity": float(velocity - 1)}
        return {
            "t_c": deterministic_time_s(m) + self.waits_s,
            # the same with each motion's planned (continuous) duration instead of its ticks
            "t_c_continuous": deterministic_time_s(m, planned) + self.waits_s,
            "temperature_c": temp,
            "bound_c": bound,
            "excess_k": float(np.max(bound - self.thermal.t_max_c)),
            "point_excess_k": float(np.max(temp - self.thermal.t_max_c)),
            "margins": margins,
            "margin": max(margins.values()),
            "binding": max(margins, key=margins.get),
            "events": list(m.events),
            "motion_torque": motion_torque,
        }


def _cycle_fields(r: dict[str, Any]) -> dict[str, Any]:
    """The record's fields of one noiseless cell cycle (times, margins, temperatures, events)."""
    return {
        "t_c": r["t_c"],
        "t_c_continuous": r["t_c_continuous"],
        "margins": r["margins"],
        "binding": r["binding"],
        "temperature_c": r["temperature_c"].tolist(),
        "bound_c": r["bound_c"].tolist(),
        "excess_k": r["excess_k"],
        "point_excess_k": r["point_excess_k"],
        "events": r["events"],
    }


def uniform_ceiling(
    case: GeneratedCase,
    thermal: ThermalModel,
    confidence: float = 0.0,
    velocity_margin: float = 0.0,
    scan: int = 25,
) -> dict[str, Any]:
    """The largest ln f keeping every true constraint on the noiseless cell; every joint velocity
    at most (1 − ``velocity_margin``) of its limit (0: a descriptor at the controller's 100 %
    cap, the limit itself, counts as inside, as the cell's events do)."""
    problem = UniformFactor(case.task, default_rx90(), thermal, confidence=confidence)
    cell = NoiselessCell(case, thermal, confidence)
    lo, hi = (float(v[0]) for v in problem.bounds())

    def ok(r: dict[str, Any]) -> bool:
        g = r["margins"]
        return (
            g["thermal"] <= 0.0
            and g["torque"] <= 0.0
            and g["velocity"] <= -velocity_margin
            and not r["events"]
        )

    us = np.linspace(lo, hi, scan)
    runs = [cell.run(problem.command(np.array([u]))) for u in us]
    feasible = [ok(r) for r in runs]
    if feasible[-1]:
        a, ra = float(us[-1]), runs[-1]
        note = "at the hardware maxima"
    else:
        if not any(feasible):
            raise RuntimeError(f"{case.task.name}: no feasible uniform factor on the scan")
        k = max(i for i, f in enumerate(feasible) if f)
        a, b, ra = float(us[k]), float(us[k + 1]), runs[k]
        # Above the last feasible scan point nothing was feasible on the scan: bisect the change.
        # To 1e-7 in ln f (the largest feasible factor, not just one within BIND_TOL of the bound).
        while b - a > 1e-7:
            mid = 0.5 * (a + b)
            r = cell.run(problem.command(np.array([mid])))
            if ok(r):
                a, ra = mid, r
            else:
                b = mid
        note = f"scan changes sign {sum(f != g for f, g in zip(feasible, feasible[1:], strict=False))}x"
    return {
        "ln_factor": a,
        "factor": math.exp(a),
        **_cycle_fields(ra),
        "cell_runs": cell.runs,
        "note": note,
    }


def true_part_masses(case: GeneratedCase) -> dict[int, float]:
    """{grip cycle index: the part's true mass}."""
    return {m.grip_index: m.true_payload_kg for m in case.task.resolve() if m.grip_index is not None}


def settle_on_cell(
    cm: CycleModel, u: np.ndarray, cell: NoiselessCell, iterations: int = 40
) -> tuple[np.ndarray, dict[str, Any], list[float], np.ndarray]:
    """A common shift δ (s of budget) of every resource, bisected on noiseless cycles until the
    identified model's temperature on the measured traces is in [T_max − TEMP_TOL_K, T_max] and
    no limit is exceeded; also every motion's largest true peak-torque ratio over the runs."""
    span = cm.hi - cm.lo

    def at(delta: float) -> tuple[np.ndarray, dict[str, Any]]:
        uu = np.clip(u + delta / span, 0.0, 1.0)
        return uu, cell.run(cm.problem.command(cm.x_of(uu)))

    def good(r: dict[str, Any]) -> bool:
        return r["margin"] <= 0.0 and not r["events"]

    u0, r0 = at(0.0)
    trace = [r0["excess_k"]]
    worst = r0["motion_torque"].copy()
    if -TEMP_TOL_K <= r0["excess_k"] <= 0.0 and good(r0):
        return u0, r0, trace, worst
    step = 0.01 * float(np.max(span))
    a = b = None  # δ feasible (a) and infeasible (b)
    best = (u0, r0) if good(r0) else None
    if good(r0):
        a = 0.0
    else:
        b = 0.0
    for _ in range(iterations):
        if a is None:
            delta = b - step
        elif b is None:
            delta = a + step
        else:
            delta = 0.5 * (a + b)
        step *= 2
        uu, r = at(delta)
        trace.append(r["excess_k"])
        worst = np.maximum(worst, r["motion_torque"])
        if good(r):
            a, best = delta, (uu, r)
            if r["excess_k"] >= -TEMP_TOL_K:
                break
        else:
            b = delta
        if a is not None and b is not None and abs(b - a) < 1e-7:
            break
    if best is None:
        raise RuntimeError("no shift of the resources keeps the cell inside its limits")
    return best[0], best[1], trace, worst


class BoundCycleModel(CycleModel):
    """``CycleModel`` whose ``cell`` temperature is the identified model's upper bound at
    ``confidence`` on the true torques (the cycle's mean |q̇| for the discrepancy term); the
    point estimate at confidence 0."""

    confidence = 0.0

    def temperature(self, m: Integrals, kind: str, thermal: ThermalModel) -> np.ndarray:
        if kind != "cell" or self.confidence == 0.0:
            return super().temperature(m, kind, thermal)
        tc = self.cycle_time(m)
        i2 = (m.i2_true.sum(0) + self.hold_i2t) / tc
        return thermal_upper(thermal, i2, m.v2.sum(0) / tc, self.confidence, m.w1.sum(0) / tc)


def optimise_starts(cm: CycleModel, thermal: ThermalModel, starts: int) -> np.ndarray:
    """``_paper_fk.optimise`` (SLSQP on the tables from u = 0.5, 0.3, 0.8 on every motion), then
    from ``starts`` random u (seeded); the best feasible."""
    best = optimise(cm, "cell", thermal, thermal.t_max_c)
    best_t = cm.cycle_time(cm.interpolated(best))
    n = len(cm.problem.motions)
    scale = thermal.budget_rate

    def cons(u):
        return (thermal.t_max_c - cm.temperature(cm.interpolated(u), "cell", thermal)) / scale

    rng = np.random.default_rng(0)
    for _ in range(starts):
        res = minimize(
            lambda u: cm.cycle_time(cm.interpolated(u)),
            rng.uniform(0.1, 0.9, n),
            method="SLSQP",
            bounds=[(0.0, 1.0)] * n,
            constraints=[{"type": "ineq", "fun": cons}],
            options={"ftol": 1e-10, "maxiter": 300},
        )
        u = np.clip(res.x, 0.0, 1.0)
        t = cm.cycle_time(cm.interpolated(u))
        if np.min(cons(u)) >= -1e-6 and t < best_t:
            best, best_t = u, t
    return best


def two_level_ceiling(
    case: GeneratedCase,
    thermal: ThermalModel,
    grid: int,
    confidence: float = 0.0,
    planner_robot=None,
    starts: int = 5,
    rounds: int = 4,
    cooling_reference: CycleCommand | None = None,
) -> dict[str, Any]:
    """The two-level optimum under the report's definition (true robot plans unless given);
    ``cooling_reference``: the command bounding the range's reach below p = 0, as the runs'
    uniform answer does (``TwoLevelResources.set_cooling_reference``; None: the 2E reach)."""
    wall0 = time.perf_counter()
    robots = _Robots()
    planner = robots.base if planner_robot is None else planner_robot
    problem = TwoLevelResources(case.task, planner, thermal, confidence=confidence)
    problem.set_part_masses(true_part_masses(case))
    problem.set_cooling_reference(cooling_reference)
    fractions = 0.5 - 0.5 * np.cos(np.pi * np.arange(grid) / (grid - 1))
    BoundCycleModel.confidence = confidence
    cell = NoiselessCell(case, thermal, confidence, planner_robot=planner)
    solves = 0
    for k in range(rounds):
        cm = BoundCycleModel(problem, fractions, robots, default_plant(robots.base))
        solves += cm.solves
        u = optimise_starts(cm, thermal, starts)
        interpolated = cm.cycle_time(cm.interpolated(u))
        u, r, trace, worst = settle_on_cell(cm, u, cell)
        # A planner whose robot is not the truth (the catalogue) under-reads some peak torques:
        # the settle then stops on a true torque limit short of T_max. Those motions' limit
        # margins are raised (what the runs learn from the measured offsets), the tables rebuilt.
        over = worst > 1.0
        if r["excess_k"] >= -TEMP_TOL_K or not np.any(over) or k == rounds - 1:
            break
        old = problem.limit_margins
        new = np.where(over, np.maximum(old + 1e-3, 1 - (1 - 2e-3) * (1 - old) / worst), old)
        problem.set_limit_margins(np.minimum(new, MAX_LIMIT_MARGIN))
    at_lo = int(np.sum(u <= 1e-6))
    at_hi = int(np.sum(u >= 1 - 1e-6))
    return {
        "x": cm.x_of(u).tolist(),
        "u": u.tolist(),
        "at_lower_bound": at_lo,
        "lower_bounds": cm.lo.tolist(),
        "upper_bounds": cm.hi.tolist(),
        "at_upper_bound": at_hi,
        "t_c_interpolated_continuous": interpolated,
        **_cycle_fields(r),
        "settle_excess_k": trace,
        "limit_margins": problem.limit_margins.tolist(),
        "solves": solves,
        "cell_runs": cell.runs,
        "wall_s": time.perf_counter() - wall0,
    }


def _file_case(path: Path, t_max_c: float) -> GeneratedCase:
    """A hand-written task file as a case (its figures other than the task and T_max unused)."""
    from thermopt_core.cell import task_from_name_or_file

    return GeneratedCase(
        seed=-1, task=task_from_name_or_file(str(path)), t_max_c=t_max_c, bound="file", nominal=None, draws=0
    )


def generated(seed: int, hot_nominal: bool = False) -> GeneratedCase:
    """The generated task of a seed; ``hot_nominal``: as ``unseen_tasks.py --hot-nominal`` draws it."""
    if hot_nominal:
        return generate_case(seed, max_motions=12, bound="thermal", hot_nominal=True)
    return generate_case(seed, max_motions=12)


def ceiling(
    seed: int,
    grid: int,
    catalogue: bool,
    confidence: float = 0.0,
    case: GeneratedCase | None = None,
    hot_nominal: bool = False,
) -> dict[str, Any]:
    wall0 = time.perf_counter()
    case = case or generated(seed, hot_nominal)
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    out: dict[str, Any] = {
        "task": case.task.name,
        "motions": len(case.task.resolve()),
        "bound": case.bound,
        "t_max_c": case.t_max_c,
        "confidence": confidence,
        "hot_nominal": hot_nominal,
    }
    out["uniform"] = uniform_ceiling(case, thermal, confidence)
    # The same with the velocity margin the two-level splines keep (limit_margin 1e-3): a factor
    # whose capped descriptors put a joint at its limit is then out (as the runs' noisy velocity
    # readings make it).
    out["uniform_strict"] = uniform_ceiling(case, thermal, confidence, velocity_margin=1e-3)
    out["two_level"] = two_level_ceiling(case, thermal, grid, confidence)
    if hot_nominal and min(out["two_level"]["lower_bounds"]) < 0:
        # Below p = 0 the range is the 2E reach: wide, so the tables are coarse there. The runs'
        # reach (twice what the uniform answer cools each motion) is narrower and may bind: both
        # searched, the faster kept (the other as "two_level_other").
        u_cmd = UniformFactor(case.task, default_rx90(), thermal, confidence=confidence).command(
            np.array([out["uniform"]["ln_factor"]])
        )
        wide = out["two_level"]
        narrow = two_level_ceiling(case, thermal, grid, confidence, cooling_reference=u_cmd)
        wide["reach"], narrow["reach"] = "2E", "uniform"
        best, other = (narrow, wide) if narrow["t_c"] < wide["t_c"] else (wide, narrow)
        out["two_level"], out["two_level_other"] = best, other
    out["gain"] = 1 - out["two_level"]["t_c"] / out["uniform"]["t_c"]
    out["gain_strict"] = 1 - out["two_level"]["t_c"] / out["uniform_strict"]["t_c"]
    if catalogue:
        out["two_level_catalogue"] = two_level_ceiling(
            case, thermal, grid, confidence, planner_robot=default_rx90()
        )
        out["gain_catalogue"] = 1 - out["two_level_catalogue"]["t_c"] / out["uniform"]["t_c"]
    out["wall_s"] = time.perf_counter() - wall0
    return out


def _check(r: dict[str, Any]) -> str:
    """thermal · peak torque · velocity margins (≤ 0 inside), the bound's excess over T_max, events."""
    g = r["margins"]
    return (
        f"{g['thermal']:+.1e} · {g['torque']:+.1e} · {g['velocity']:+.1e}; {r['excess_k']:+.4f} K; "
        f"{len(r['events'])} ev"
    )


def render(rows: list[dict[str, Any]], catalogue: bool) -> str:
    """The table: checks are thermal · peak torque · velocity margins (≤ 0 inside; velocity 0 is
    a descriptor at its 100 % cap), the thermal bound's excess over T_max and the cell's events."""
    head = (
        "| task | N | T_max (°C) | uniform ceiling t_c (s) | f | check "
        "| uniform, q̇ ≤ 0.999 q̇_max: t_c (s) | f "
        "| two-level ceiling t_c (s) | check | res. at lo/hi | **ceiling gain** | gain over q̇ ≤ 0.999 |"
    )
    sep = "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    if catalogue:
        head += " catalogue planner t_c (s) | check | gain |"
        sep += "---|---|---|"
    lines = [head, sep]
    for r in rows:
        u, s, t = r["uniform"], r["uniform_strict"], r["two_level"]
        line = (
            f"| {r['task']} | {r['motions']} | {r['t_max_c']:g} | {u['t_c']:.4f} | {u['factor']:.3f} "
            f"| {_check(u)} | {s['t_c']:.4f} | {s['factor']:.3f} | {t['t_c']:.4f} | {_check(t)} "
            f"| {t['at_lower_bound']}/{t['at_upper_bound']} | **{100 * r['gain']:+.2f} %** "
            f"| {100 * r['gain_strict']:+.2f} % |"
        )
        if catalogue:
            c = r["two_level_catalogue"]
            line += f" {c['t_c']:.4f} | {_check(c)} | {100 * r['gain_catalogue']:+.2f} % |"
        lines.append(line)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task-seeds", type=int, nargs="+", default=list(THERMAL_SEEDS))
    p.add_argument("--grid", type=int, default=9, help="table nodes per motion (default 9)")
    p.add_argument("--catalogue", action="store_true", help="also the catalogue robot's two-level optimum")
    p.add_argument(
        "--confidence",
        type=float,
        default=0.0,
        help="the thermal constraint on the identified model's upper bound at this confidence "
        "(default 0: the point estimate, the report's definition; 0.95: what the runs hold)",
    )
    p.add_argument("--json", type=Path, help="write the records here")
    p.add_argument(
        "--task-file",
        type=Path,
        nargs="+",
        help="hand-written task files instead of generated seeds (with --t-max)",
    )
    p.add_argument("--t-max", type=float, default=80.0, help="T_max (°C) of --task-file tasks")
    p.add_argument(
        "--hot-nominal",
        action="store_true",
        help="--task-seeds as unseen_tasks.py --hot-nominal draws them: T_max below the task's own cycle "
        "(generate_case(seed, max_motions=12, bound='thermal', hot_nominal=True))",
    )
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    rows = []
    jobs = (
        [(0, _file_case(f, args.t_max)) for f in args.task_file]
        if args.task_file
        else [(seed, None) for seed in args.task_seeds]
    )
    failed: list[str] = []
    for seed, case in jobs:
        try:
            r = ceiling(seed, args.grid, args.catalogue, args.confidence, case, args.hot_nominal)
        except RuntimeError as exc:
            # (a task with no feasible uniform factor or no feasible two-level point: recorded and
            # skipped, so that one such task does not end a batch)
            name = case.task.name if case is not None else f"generated_{seed}"
            failed.append(f"{name}: no ceiling ({exc})")
            print(failed[-1], flush=True)
            continue
        rows.append(r)
        t = r["two_level"]
        other = r.get("two_level_other")
        also = f"; reach {other['reach']}: {other['t_c']:.4f} s" if other else ""
        print(
            f"{r['task']}: uniform {r['uniform']['t_c']:.4f} s, two-level {t['t_c']:.4f} s, "
            f"gain {100 * r['gain']:+.2f} % ({r['wall_s']:.0f} s; two-level range from "
            f"{min(t['lower_bounds']):+.3f} s{', reach ' + t['reach'] if other else ''}{also})",
            flush=True,
        )
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1, default=float))
    print()
    print(render(rows, args.catalogue))
    for line in failed:
        print(line)
    print(
        f"\n{len(rows)} tasks, grid {args.grid}, confidence {args.confidence:g}, "
        f"{time.perf_counter() - t0:.0f} s wall"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
