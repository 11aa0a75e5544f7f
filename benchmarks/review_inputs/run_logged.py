"""`thermopt optimize` built the CLI's way, plus the per-cycle run log (review of issue 14).

usage: python benchmarks/review_inputs/run_logged.py TASK METHOD OUT_STEM [--t-max X] [--confidence C]
       [--max-cycles 60] [--seed 0]
Writes OUT_STEM.json (the CLI's --export document) and OUT_STEM.log.json (one row per executed cycle:
phase, what ran, measured / expected cycle time, worst measured constraint, events, violation flag).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from thermopt_core.cell import SimulatedCell, task_from_name_or_file
from thermopt_core.cli._output import thermal_with_t_max
from thermopt_core.optimize.export import export_result_json
from thermopt_core.optimize.pipeline import make_optimisation, make_problem
from thermopt_core.optimize.results import OptimisationConfig
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("task")
    ap.add_argument("method")
    ap.add_argument("out")
    ap.add_argument("--t-max", type=float, default=None)
    ap.add_argument("--confidence", type=float, default=0.95)
    ap.add_argument("--max-cycles", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    task = task_from_name_or_file(a.task)
    thermal = thermal_with_t_max(default_thermal_model(), a.t_max)
    problem = make_problem(a.method, task, default_rx90(), thermal, confidence=a.confidence)
    cell = SimulatedCell(task, thermal_model=thermal, seed=a.seed)
    config = OptimisationConfig(max_cycles=a.max_cycles)
    opt = make_optimisation(a.method, cell, problem, config)
    log = []

    def progress(rep) -> None:
        log.append(
            {
                "cycle": rep.cycle,
                "problem": rep.problem,
                "phase": rep.phase,
                "executed": rep.executed,
                "screened": rep.screened,
                "t_c": rep.cycle_time_s,
                "expected_t_c": rep.expected_cycle_time_s,
                "best": rep.best_cycle_time_s,
                "max_constraint": max(rep.constraints) if rep.constraints else None,
                "events": rep.events,
                "violation": rep.violation,
                "true_stab_max": None
                if rep.true_stabilized_temperature_c is None
                else max(rep.true_stabilized_temperature_c),
            }
        )

    result = opt.run(progress)
    Path(a.out + ".json").write_text(export_result_json(problem, result))
    Path(a.out + ".log.json").write_text(json.dumps(log, indent=0))
    d = result.to_dict()
    d.pop("command", None)
    print(json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


if __name__ == "__main__":
    main()
