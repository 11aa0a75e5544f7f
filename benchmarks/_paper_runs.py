"""Cell-in-the-loop optimisation runs for ``paper_tables.py``: one seeded run, timed per cycle.

A run is described by a :class:`RunSpec` (task, problem, :class:`OptimisationConfig` fields,
optional T_max override, seed) and executed by :func:`execute_run` in a worker process. It
steps :class:`CellOptimisation` one cycle at a time and records, per executed cycle, what the
optimiser saw and the simulator's truth, plus wall and CPU time. :func:`summarise` turns the
record into the figures of the tables (convergence defined in :func:`convergence_index`).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from thermopt_core.cell import CycleCommand, CycleMeasurement, SimulatedCell, builtin_task
from thermopt_core.optimize.problems import BangZeroBangTuning
from thermopt_core.optimize.run import CellOptimisation, OptimisationConfig
from thermopt_core.optimize.two_level import TwoLevelResources
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

# "Converged" once the best feasible cycle time is within this fraction of the run's final best.
CONVERGENCE_TOL = 1e-3


@dataclass(frozen=True)
class RunSpec:
    """One optimisation run: what to optimise, with what, on which seeded cell."""

    name: str
    task: str
    method: str = "bzb"  # "bzb" (BangZeroBangTuning) or "two-level" (TwoLevelResources)
    config: dict[str, Any] = field(default_factory=dict)  # OptimisationConfig fields
    t_max_c: float | None = None  # override T_max of every point (benchmark variant only)
    seed: int = 0
    problem_attrs: dict[str, Any] = field(default_factory=dict)  # e.g. model_start_evaluations

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class RecordingCell:
    """A :class:`SimulatedCell` that also keeps, per cycle, the controller's events (peak torques)."""

    def __init__(self, cell: SimulatedCell) -> None:
        self._cell = cell
        self.events: list[tuple[str, ...]] = []

    @property
    def task(self):
        return self._cell.task

    def execute(self, command: CycleCommand | None = None) -> CycleMeasurement:
        m = self._cell.execute(command)
        self.events.append(m.events)
        return m

    def checkpoint(self) -> dict[str, Any]:
        return self._cell.checkpoint()

    def restore(self, checkpoint: dict[str, Any]) -> None:
        self._cell.restore(checkpoint)

    def expected_truth(self, *args: Any, **kwargs: Any):
        """The simulator's truth channel for a setting's expected cycle (not a cycle run)."""
        return self._cell.expected_truth(*args, **kwargs)


def build(spec: RunSpec):
    """Task, thermal model, problem and recording cell of a spec."""
    task = builtin_task(spec.task)
    thermal = default_thermal_model()
    if spec.t_max_c is not None:
        thermal = thermal.with_limits(t_max_c=spec.t_max_c)
    robot = default_rx90()
    cls = BangZeroBangTuning if spec.method == "bzb" else TwoLevelResources
    problem = cls(task, robot, thermal)
    for key, value in spec.problem_attrs.items():
        setattr(problem, key, value)  # a diagnostic variant's instance attribute (class default otherwise)
    cell = RecordingCell(SimulatedCell(task, thermal_model=thermal, seed=spec.seed))
    return task, thermal, problem, cell


def execute_run(spec: RunSpec, out_dir: str | None = None) -> dict[str, Any]:
    """Run ``spec`` to its stop; return (and optionally save) the per-cycle record and summary."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    _, thermal, problem, cell = build(spec)
    config = OptimisationConfig(**spec.config)
    opt = CellOptimisation(cell, problem, config)
    setup_s = time.perf_counter() - wall0
    cycles: list[dict[str, Any]] = []
    t_max = thermal.t_max_c
    while True:
        report = opt.step()
        if report is None:
            break
        c = np.asarray(report.constraints)
        stab = np.asarray(report.true_stabilized_temperature_c)
        cycles.append(
            {
                "cycle": report.cycle,
                "executed": report.executed,
                "phase": report.phase,
                "screened": report.screened,
                "cycle_time_s": report.cycle_time_s,
                "max_c": float(c.max()),
                "argmax_c": int(c.argmax()),
                "best_s": report.best_cycle_time_s,
                "true_stab_excess_k": float(np.max(stab - t_max)),
                "peak_torque_event": bool(cell.events[-1]),
                "penalty_state": report.penalty_state,
                "wall_s": time.perf_counter() - wall0,
                "cpu_s": time.process_time() - cpu0,
            }
        )
    result = opt.result()
    record = {
        "spec": spec.to_dict(),
        "config": config.to_dict(),
        "n_parameters": len(problem.labels),
        "constraint_names": problem.constraint_names,
        "setup_s": setup_s,
        "wall_s": time.perf_counter() - wall0,
        "cpu_s": time.process_time() - cpu0,
        "result": result.to_dict(),
        "cycles": cycles,
    }
    record["summary"] = summarise(record)
    if out_dir is not None:
        write_record(out_dir, spec.name, record)
    return record


def write_record(out_dir: str, name: str, record: dict[str, Any]) -> None:
    """One run's record as ``<out_dir>/<name>.json`` (numpy values as lists)."""
    path = Path(out_dir) / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1, default=_json_default))


def _json_default(x: Any) -> Any:
    if isinstance(x, np.ndarray | np.generic):
        return x.tolist()
    raise TypeError(type(x).__name__)


def convergence_index(best: list[float | None], tol: float = CONVERGENCE_TOL) -> int | None:
    """First cycle index after which the best feasible t_c stays within ``tol`` of the final best.

    The best so far never increases, so this is the first cycle whose best is ≤ (1 + tol)·final.
    ``None`` when no cycle was feasible.
    """
    final = next((b for b in reversed(best) if b is not None), None)
    if final is None:
        return None
    for k, b in enumerate(best):
        if b is not None and b <= final * (1 + tol):
            return k
    return None  # pragma: no cover - the final best is in the list


def summarise(record: dict[str, Any]) -> dict[str, Any]:
    """The figures the tables show, from one run's record."""
    cyc = record["cycles"]
    res = record["result"]
    t_max = np.asarray(res["t_max_c"])
    k = convergence_index([c["best_s"] for c in cyc])
    upto = cyc if k is None else cyc[: k + 1]
    stab = res["true_stabilized_temperature_c"]
    excess = None if stab is None else float(np.max(np.asarray(stab) - t_max))
    hot = None if stab is None else int(np.argmax(np.asarray(stab) - t_max))
    best_cycle = None
    if res.get("best_cycle") is not None:
        # The executed cycle that set the best: its binding constraint, for the "bound by" column.
        best_cycle = next((c for c in cyc if c["cycle"] == res["best_cycle"]), None)
    states = [json.dumps(c["penalty_state"], sort_keys=True) for c in cyc]
    # The first cycle after the nominal repeats: what the start ran.
    n_nominal = sum(c.get("phase") == "nominal" for c in cyc) or 1
    first = cyc[n_nominal] if len(cyc) > n_nominal else None
    return {
        "penalty_updates": int(sum(a != b for a, b in zip(states, states[1:], strict=False))),
        "first_candidate": None
        if first is None
        else {
            "executed": first["executed"],
            "cycle_time_s": first["cycle_time_s"],
            "max_c": first["max_c"],
            "true_excess_k": first["true_stab_excess_k"],
        },
        "screened_before_feasible": int(sum(c["screened"] and c["best_s"] is None for c in cyc)),
        "nominal_s": res["nominal_cycle_time_s"],
        "optimised_s": res["optimized_cycle_time_s"],
        "gain": res["gain"],
        "cycles": res["cycles"],
        "stop_reason": res["stop_reason"],
        "violations": res["violations"],
        "screened": res["screened"],
        "conv_cycles": None if k is None else k + 1,  # cycles run up to and including it (cycle 0 counts)
        "conv_robot_s": float(sum(c["cycle_time_s"] for c in upto)),
        "conv_wall_s": None if k is None else cyc[k]["wall_s"],
        "conv_violations": int(sum(c["max_c"] > 0 for c in upto)),
        "robot_s": float(sum(c["cycle_time_s"] for c in cyc)),
        "wall_s": record["wall_s"],
        "cpu_s": record["cpu_s"],
        "first_step_wall_s": cyc[1]["wall_s"] - cyc[0]["wall_s"] if len(cyc) > 1 else math.nan,
        "true_stab_c": stab,
        "true_excess_k": excess,
        "true_hot_point": hot,
        "max_true_excess_any_cycle_k": float(max(c["true_stab_excess_k"] for c in cyc)),
        "peak_torque_event_cycles": int(sum(c["peak_torque_event"] for c in cyc)),
        "bound_by": None
        if best_cycle is None
        else record["constraint_names"][best_cycle["argmax_c"]] + f" ({best_cycle['max_c']:+.3f})",
        "n_parameters": record["n_parameters"],
    }
