"""The issue-17 scenario: a cycle optimised to T_max's edge, the ambient rising 8 K over 4 h from hour 2.

One function for the benchmark (benchmarks/monitor_scenario.py) and the slow test: optimise the task
(the cell in the loop), then follow 8 h of its production twice — monitoring only (when does the alarm
come, when does the truth pass T_max) and with automatic re-optimisation (the true maximum after it).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..cell import SimulatedCell, Task
from ..cell.ambient import AmbientProfile
from ..robot import default_rx90
from ..thermal.defaults import default_thermal_model
from .production import MonitorConfig
from .session import SettingsExport, build_monitor, summarize

__all__ = ["edge_scenario"]


def edge_scenario(
    task: Task,
    t_max_c: float,
    hours: float = 8.0,
    ramp_k: float = 8.0,
    ramp_start_h: float = 2.0,
    ramp_hours: float = 4.0,
    optimise_cycles: int = 80,
    seed: int = 0,
) -> dict[str, Any]:
    """Optimise ``task`` (bang-zero-bang) under ``t_max_c``, then monitor its production; the figures."""
    from ..optimize.problems import BangZeroBangTuning
    from ..optimize.run import CellOptimisation, OptimisationConfig

    thermal = default_thermal_model().with_limits(t_max_c=t_max_c)
    problem = BangZeroBangTuning(task, default_rx90(), thermal)
    t0 = time.perf_counter()
    result = CellOptimisation(
        SimulatedCell(task, thermal_model=thermal, seed=seed),
        problem,
        OptimisationConfig(max_cycles=optimise_cycles),
    ).run()
    optimise_s = time.perf_counter() - t0
    if not result.x_best:
        raise RuntimeError(f"{task.name}: the optimisation found no feasible setting ({result.stop_reason})")
    settings = SettingsExport(result.command, result.x_best, "bzb", thermal.t_max_c.tolist())
    ambient = AmbientProfile.ramp(25.0, ramp_k, ramp_start_h, ramp_hours)
    out: dict[str, Any] = {
        "task": task.name,
        "t_max_c": t_max_c,
        "optimized_cycle_time_s": result.optimized_cycle_time_s,
        "optimize_wall_s": optimise_s,
        "true_stabilized_at_25c": result.true_stabilized_temperature_c,
    }
    for reopt in (False, True):
        mon = build_monitor(
            task, settings, ambient, MonitorConfig(hours=hours, reoptimise=reopt), seed=seed + 1
        )
        t0 = time.perf_counter()
        mon.run()
        summary = summarize(mon) | {"wall_time_s": time.perf_counter() - t0}
        key = "reoptimise" if reopt else "monitor"
        alarms = [a["t_h"] for a in summary["alarms"] if a["kind"] == "stabilized_above_limit"]
        summary["first_alarm_t_h"] = min(alarms) if alarms else None
        cross = summary["true_cross_t_h"]
        summary["alarm_lead_h"] = None if (cross is None or not alarms) else cross - min(alarms)
        out[key] = {k: v for k, v in summary.items() if k not in ("final", "time_constants_h")}
    out["true_max_after_reoptimise_over_t_max_k"] = (
        None
        if out["reoptimise"].get("true_max_c_after_reoptimise") is None
        else float(out["reoptimise"]["true_max_c_after_reoptimise"] - np.max(thermal.t_max_c))
    )
    return out
