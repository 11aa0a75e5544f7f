"""``thermopt simulate``: run cycles of a task on the simulated Rx90 cell."""

from __future__ import annotations

import argparse

import numpy as np

from ..cell import SimulatedCell, task_from_name_or_file
from ..thermal.defaults import default_thermal_model
from . import UsageError
from ._output import print_json, seed_arg, thermal_with_t_max


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="run cycles of a task on the simulated cell (cycle times, predicted vs true temperatures)",
    )
    p.add_argument("--task", required=True, help="built-in task name or a task JSON file")
    p.add_argument("--cycles", type=int, default=3, help="number of cycles (default 3)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of the cell's noise and PLC waits")
    p.add_argument(
        "--t-max", type=float, default=None, help="T_max of every thermal point (°C; default the model's)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.cycles < 1:
        raise UsageError(f"--cycles: must be >= 1, got {args.cycles}")
    task = task_from_name_or_file(args.task)
    model = thermal_with_t_max(default_thermal_model(), args.t_max)
    cell = SimulatedCell(task, thermal_model=model, seed=args.seed)
    rows = []
    for _ in range(args.cycles):
        m = cell.execute()
        predicted = model.predict_cycle(m.t, m.torque, m.qd)
        rows.append(
            {
                "cycle": m.cycle_index,
                "cycle_time_s": m.cycle_time_s,
                "motion_durations_s": list(m.motion_durations_s),
                "predicted_stabilized_temperature_c": predicted,
                "true_stabilized_temperature_c": m.truth.stabilised_c,
                "true_current_temperature_c": m.truth.current_c,
                "true_margin_k": model.t_max_c - m.truth.stabilised_c,
                "events": list(m.events),
            }
        )
    if args.json:
        print_json({"task": task.name, "seed": args.seed, "t_max_c": model.t_max_c, "cycles": rows})
        return 0
    names = model.point_names
    print(f"task {task.name}: {len(task.motions)} motions, T_max {np.round(model.t_max_c, 1).tolist()} °C")
    for r in rows:
        print(f"cycle {r['cycle']:>3}: t_c = {r['cycle_time_s']:.3f} s")
        print("   " + " ".join(f"{n:>9}" for n in names))
        print(
            "   " + " ".join(f"{x:9.2f}" for x in r["predicted_stabilized_temperature_c"]) + "  predicted °C"
        )
        print("   " + " ".join(f"{x:9.2f}" for x in r["true_stabilized_temperature_c"]) + "  true °C")
        over = [n for n, k in zip(names, r["true_margin_k"], strict=True) if k < 0]
        if over:
            print(f"   ! true stabilised temperature above T_max at {', '.join(over)}")
        for e in r["events"]:
            print(f"   ! {e}")
    return 0
