"""Issue 17 scenario: a cycle optimised at T_max's edge, ambient +8 K over 4 h from hour 2; 8 h of production.

    PYTHONPATH=. .venv/bin/python benchmarks/monitor_scenario.py [--task NAME] [--t-max-above-nominal 11]

T_max is the model's nominal stabilised maximum of the task plus ``--t-max-above-nominal`` K (or
``--t-max``), so that the optimised cycle is thermally bound. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from benchmarks._common import machine
from thermopt_core.cell import task_from_name_or_file
from thermopt_core.monitor import MonitorConfig, build_monitor
from thermopt_core.monitor.scenario import edge_scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="pick_and_place")
    ap.add_argument("--t-max", type=float, default=None)
    ap.add_argument("--t-max-above-nominal", type=float, default=11.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    task = task_from_name_or_file(args.task)
    t_max = args.t_max
    if t_max is None:
        probe = build_monitor(task, config=MonitorConfig(hours=0.01))
        probe.step()
        t_max = float(np.max(probe.last_estimate.model_c)) + args.t_max_above_nominal
    out = edge_scenario(task, t_max, seed=args.seed) | {"machine": machine()}
    print(json.dumps(out, indent=2, default=float))


if __name__ == "__main__":
    main()
