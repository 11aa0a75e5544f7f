"""``thermopt optimize``: optimise a task on the simulated cell, the cell in the loop."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..cell import SimulatedCell, task_from_name_or_file
from ..optimize import STRATEGIES
from ..optimize.export import export_result_json, export_trajectory_csv
from ..optimize.problems import BangZeroBangTuning, TwoLevelResources
from ..optimize.run import CellOptimisation, OptimisationConfig
from ..optimize.uniform import UniformConfig, UniformDerating
from ..robot import default_rx90
from ..thermal.defaults import default_thermal_model
from . import UsageError
from ._output import print_json, thermal_with_t_max


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "optimize", help="shorten a task's cycle under the thermal constraint, cell in the loop"
    )
    p.add_argument("--task", required=True, help="built-in task name or a task JSON file")
    p.add_argument(
        "--method",
        choices=("bzb", "two-level", "uniform"),
        default="bzb",
        help="bzb: tune accel/vel/decel per motion; two-level: thermal resources per motion; "
        "uniform: the integrator's baseline, one factor on every descriptor (bisection on the "
        "measured constraints; --penalty, --solver and the screen options do not apply)",
    )
    p.add_argument("--penalty", choices=tuple(STRATEGIES), default="augmented-lagrangian")
    p.add_argument(
        "--solver", choices=("newuoa", "newuoa-bound", "bobyqa", "cobyla", "cobyqa"), default="newuoa"
    )
    p.add_argument("--max-cycles", type=int, default=None, help="cycle budget (default 200; uniform: 12)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated cell")
    p.add_argument("--t-max", type=float, default=None, help="override T_max of every point (°C)")
    p.add_argument("--no-screen", action="store_true", help="run every candidate, even predicted too hot")
    p.add_argument("--pure", action="store_true", help="the report's method: no model-based start, no screen")
    p.add_argument(
        "--start-refinements",
        type=int,
        default=3,
        help="start cycles re-solving the model corrected by what each measured (default 3; 0: none)",
    )
    p.add_argument(
        "--export",
        type=Path,
        default=None,
        help="write <stem>.json and <stem>.csv with the result (the directory must exist; "
        "a trailing .json or .csv is dropped, any other dot belongs to the stem)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def export_paths(stem: Path) -> tuple[Path, Path]:
    """``<stem>.json`` and ``<stem>.csv``, checked writable before the run (UsageError naming
    ``--export``). A dot inside the stem stays (``line3.cell2`` → ``line3.cell2.json``); only a
    trailing ``.json`` / ``.csv`` the user typed is dropped."""
    if stem.suffix.lower() in (".json", ".csv"):
        stem = stem.with_suffix("")
    if not stem.name or stem.name in (".", ".."):
        raise UsageError(f"--export: {str(stem)!r} names a directory, not a file stem")
    parent = stem.parent
    if not parent.is_dir():
        raise UsageError(f"--export: directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"--export: directory {str(parent)!r} is not writable")
    paths = (stem.with_name(stem.name + ".json"), stem.with_name(stem.name + ".csv"))
    for path in paths:
        if path.is_dir():
            raise UsageError(f"--export: {str(path)!r} is a directory")
    return paths


def run(args: argparse.Namespace) -> int:
    if args.max_cycles is None:
        args.max_cycles = UniformConfig().max_cycles if args.method == "uniform" else 200
    if args.max_cycles < 2:
        raise UsageError(f"--max-cycles: must be >= 2, got {args.max_cycles}")
    if args.start_refinements < 0:
        raise UsageError(f"--start-refinements: must be >= 0, got {args.start_refinements}")
    export = export_paths(args.export) if args.export is not None else None
    task = task_from_name_or_file(args.task)
    thermal = thermal_with_t_max(default_thermal_model(), args.t_max)
    robot = default_rx90()
    problem = (TwoLevelResources if args.method == "two-level" else BangZeroBangTuning)(task, robot, thermal)
    cell = SimulatedCell(task, thermal_model=thermal, seed=args.seed)
    opt: CellOptimisation | UniformDerating
    if args.method == "uniform":
        opt = UniformDerating(cell, problem, UniformConfig(max_cycles=args.max_cycles))
    else:
        config = OptimisationConfig(
            penalty=args.penalty,
            solver=args.solver,
            max_cycles=args.max_cycles,
            safety_screen=not (args.no_screen or args.pure),
            model_start=not args.pure,
            start_refinements=args.start_refinements,
        )
        opt = CellOptimisation(cell, problem, config)
    t0 = time.perf_counter()
    show = not args.json and sys.stderr.isatty()

    def progress(rep) -> None:
        if show:
            best = "-" if rep.best_cycle_time_s is None else f"{rep.best_cycle_time_s:.3f}"
            bar = "#" * int(30 * (rep.cycle + 1) / args.max_cycles)
            print(
                f"\r[{bar:<30}] cycle {rep.cycle + 1}/{args.max_cycles} t_c {rep.cycle_time_s:.3f} s "
                f"best {best} s",
                end="",
                file=sys.stderr,
                flush=True,
            )

    result = opt.run(progress)
    if show:
        print(file=sys.stderr)
    wall = time.perf_counter() - t0
    if export is not None:
        export[0].write_text(export_result_json(problem, result))
        export[1].write_text(export_trajectory_csv(problem, result))
    out = {
        "task": task.name,
        "method": args.method,
        "penalty": None if args.method == "uniform" else args.penalty,
        "solver": None if args.method == "uniform" else args.solver,
        "nominal_cycle_time_s": result.nominal_cycle_time_s,
        "optimized_cycle_time_s": result.optimized_cycle_time_s,
        "gain": result.gain,
        "cycles": result.cycles,
        "screened": result.screened,
        "violations": result.violations,
        "true_stabilized_temperature_c": result.true_stabilized_temperature_c,
        "max_true_transient_c": result.max_true_transient_c,
        "t_max_c": result.t_max_c,
        "x_best": result.x_best,
        "labels": result.labels,
        "stop_reason": result.stop_reason,
        "wall_time_s": wall,
    }
    if args.json:
        print_json(out)
        return 0
    how = "one factor on every descriptor" if args.method == "uniform" else f"{args.penalty} + {args.solver}"
    print(f"{task.name} / {args.method} / {how}: {result.stop_reason}")
    print(
        f"  cycle time {result.nominal_cycle_time_s:.3f} s → {result.optimized_cycle_time_s:.3f} s "
        f"(gain {100 * result.gain:.1f} %) in {result.cycles} cycles, {wall:.1f} s wall time"
    )
    print(
        f"  executed cycles over the measured constraint: {result.violations}; screened candidates: "
        f"{result.screened}"
    )
    if result.true_stabilized_temperature_c is not None:
        print(
            "  true stabilised °C "
            + " ".join(f"{x:6.1f}" for x in result.true_stabilized_temperature_c)
            + f"   (T_max {np.round(result.t_max_c, 1).tolist()})"
        )
    return 0
