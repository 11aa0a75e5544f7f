"""Re-run an exported optimiser answer on a fresh SimulatedCell with another seed, with the true
torque / velocity fraction of each joint's limit, worst over the re-run's
cycles, per motion (review of issue 14, second session).

usage: python benchmarks/review_inputs/rerun.py TASK EXPORT.json [--t-max X] [--seed 321] [--cycles 100]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from thermopt_core.cell import SimulatedCell, task_from_name_or_file
from thermopt_core.cell.protocol import CycleCommand
from thermopt_core.cell.task import PlcWait
from thermopt_core.cli._output import thermal_with_t_max
from thermopt_core.thermal.defaults import default_thermal_model


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("task")
    ap.add_argument("export")
    ap.add_argument("--t-max", type=float, default=None)
    ap.add_argument("--seed", type=int, default=321)
    ap.add_argument("--cycles", type=int, default=100)
    a = ap.parse_args()
    task = task_from_name_or_file(a.task)
    thermal = thermal_with_t_max(default_thermal_model(), a.t_max)
    doc = json.loads(open(a.export).read())
    res = doc["result"]
    command = CycleCommand.model_validate(res["command"])
    cell = SimulatedCell(task, thermal_model=thermal, seed=a.seed)
    peak = cell.true_robot.peak_torque
    vlim = cell.true_robot.velocity_limit
    times, events, fixed = [], [], []
    tau_frac: dict[str, np.ndarray] = {}
    qd_frac: dict[str, np.ndarray] = {}
    for _ in range(a.cycles):
        m = cell.execute(command)
        times.append(m.cycle_time_s)
        events.extend(m.events)
        waits = sum(r.end_s - r.start_s for r in m.segments if r.kind == "plc_wait")
        fixed.append(m.cycle_time_s - waits)
        tau, qd = cell._last_true_torque, cell._last_true_velocity
        dt = cell.settings.controller_period_s
        for r in m.segments:
            if r.kind != "motion":
                continue
            i0, i1 = int(round(r.start_s / dt)), int(round(r.end_s / dt))
            key = f"{r.motion_index}:{r.label}"
            ft = np.max(np.abs(tau[i0:i1]), axis=0) / peak
            fv = np.max(np.abs(qd[i0:i1]), axis=0) / vlim
            tau_frac[key] = np.maximum(tau_frac.get(key, ft), ft)
            qd_frac[key] = np.maximum(qd_frac.get(key, fv), fv)
    expected = float(np.mean(fixed)) + sum(w.expected_s for w in task.cycle if isinstance(w, PlcWait))
    truth = cell.expected_truth(command).stabilised_c
    t_max = np.asarray(thermal.t_max_c, dtype=float)
    reported = res.get("optimized_cycle_time_s")
    mean = float(np.mean(times))
    out = {
        "status": res.get("status"),
        "answer_source": res.get("answer_source"),
        "reported_t": reported,
        "uniform_t": res.get("uniform_cycle_time_s"),
        "rerun_mean": mean,
        "rerun_min": float(np.min(times)),
        "rerun_max": float(np.max(times)),
        "rel_err_pct": None if reported is None else 100 * (reported - mean) / mean,
        "exact_expected": expected,
        "rel_err_exact_pct": None if reported is None else 100 * (reported - expected) / expected,
        "n_events": len(events),
        "events": sorted(set(e.split(" (")[0] for e in events)),
        "worst_torque_frac": {k: round(float(v.max()), 3) for k, v in tau_frac.items()},
        "worst_torque_joint": {k: int(np.argmax(v)) + 1 for k, v in tau_frac.items()},
        "worst_vel_frac": {k: round(float(v.max()), 3) for k, v in qd_frac.items()},
        "true_stabilised": np.round(truth, 2).tolist(),
        "t_max": np.round(t_max, 2).tolist(),
        "worst_margin_K": float(np.max(truth - t_max)),
        "reported_true": res.get("true_stabilized_temperature_c"),
        "violations": res.get("violations"),
        "limit_events": res.get("limit_events"),
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
