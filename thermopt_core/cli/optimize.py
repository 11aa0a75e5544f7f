"""``thermopt optimize``: optimise a task on the simulated cell, the cell in the loop."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..cell import SimulatedCell, task_from_name_or_file
from ..optimize.export import export_result_json, export_trajectory_csv
from ..optimize.pipeline import make_optimisation, make_problem
from ..optimize.results import METHODS, PENALTIES, SOLVERS, OptimisationConfig, has_answer
from ..robot import default_rx90
from ..thermal.defaults import default_thermal_model
from . import UsageError
from ._output import print_json, seed_arg, thermal_with_t_max


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "optimize", help="shorten a task's cycle under the thermal constraint, cell in the loop"
    )
    p.add_argument("--task", required=True, help="built-in task name or a task JSON file")
    p.add_argument(
        "--method",
        choices=METHODS,
        default="bzb",
        help="bzb: tune accel/vel/decel per motion; two-level: thermal resources per motion; "
        "uniform: the integrator's baseline, one factor on every descriptor (a bracketing search "
        "on the measured constraints; --penalty and --solver do not apply). bzb and two-level "
        "run the uniform derating first and never end slower than it",
    )
    p.add_argument(
        "--penalty", choices=PENALTIES, default=None, help="bzb / two-level (default augmented-lagrangian)"
    )
    p.add_argument("--solver", choices=SOLVERS, default=None, help="bzb / two-level (default newuoa)")
    p.add_argument(
        "--confidence",
        type=float,
        default=0.95,
        help="the thermal limit holds at this confidence under the model's prediction band "
        "(default 0.95; 0: the report's point estimate)",
    )
    p.add_argument(
        "--no-baseline", action="store_true", help="bzb / two-level without the uniform derating first"
    )
    p.add_argument("--max-cycles", type=int, default=200, help="cycle budget (default 200)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of the simulated cell")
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
    if not stem.name or stem.name in (".", "..") or stem.is_dir():
        # (``--export /tmp`` would write /tmp.json beside the directory, not in it)
        raise UsageError(
            f"--export: {str(stem)!r} names a directory, not a file stem (e.g. {str(stem / 'run')!r})"
        )
    parent = stem.parent
    if not parent.is_dir():
        raise UsageError(f"--export: directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"--export: directory {str(parent)!r} is not writable")
    paths = (stem.with_name(stem.name + ".json"), stem.with_name(stem.name + ".csv"))
    for path in paths:
        if path.is_dir():
            raise UsageError(f"--export: {str(path)!r} is a directory")
        # os.access says yes where the file system refuses (/proc): open the file itself now, not
        # after the whole run, and leave nothing behind that was not there.
        existed = path.exists()
        try:
            with open(path, "a"):
                pass
        except OSError as exc:
            raise UsageError(f"--export: cannot write {str(path)!r} ({exc.strerror or exc})") from None
        if not existed:
            path.unlink(missing_ok=True)
    return paths


def _still_over_when_slowest(cell, problem) -> tuple[int, float] | None:
    """(point, °C) of the point most over T_max in truth at the parameterisation's slowest
    settings, if one is (simulator only: its truth channel); None otherwise."""
    truth_of = getattr(cell, "expected_truth", None)
    if truth_of is None:
        return None
    try:
        truth = truth_of(problem.slowest_command())
    except Exception:  # noqa: BLE001 — a diagnostic line only; the run's result stands
        return None
    over = np.asarray(truth.stabilised_c) - problem.thermal.t_max_c
    j = int(np.argmax(over))
    return (j, float(truth.stabilised_c[j])) if over[j] > 0 else None


def _signed_percent(v: float) -> str:
    """+1.6 % / -0.4 %; a figure that rounds to zero reads +0.0 %, never -0.0 %."""
    r = round(100 * v, 1)
    return f"{r + 0.0:+.1f} %"


def confidence_cost_line(cost: dict) -> str:
    """The result's :class:`~thermopt_core.optimize.confidence_cost.ConfidenceCost` in one line."""

    def part(v) -> str:
        return "not stated" if v is None else _signed_percent(v)

    def sec(v) -> str:
        return "no point inside every limit" if v is None else f"{v:.3f} s"

    conf = f"confidence {100 * cost['confidence']:g} %"
    total = cost["cost"]
    if total is None:
        head = f"{conf}: its cost against eq. 1's point estimate is not stated"
    elif round(100 * total, 1) < 0:
        head = f"{conf} saves {-100 * total:.1f} % of cycle time against eq. 1's point estimate"
        head += ", which over-predicts here"
    else:
        head = f"{conf} costs {_signed_percent(total)} of cycle time against eq. 1's point estimate"
    over = cost.get("point_estimate_over_k")
    unsafe = ""
    if over is not None:
        where = "over" if over > 0 else "under"
        unsafe = f"; the point estimate's settings expected {abs(over):.2f} K {where} T_max"
    return (
        f"{head} (the band's width {part(cost['band_cost'])}, "
        f"eq. 1's bias {part(cost['bias_cost'])}{unsafe}; "
        f"the corrected model's optima near the answer: {sec(cost['at_confidence_s'])} at the confidence, "
        f"{sec(cost['at_centre_s'])} at the centre, {sec(cost['at_point_estimate_s'])} at the point estimate)"
    )


def run(args: argparse.Namespace) -> int:
    if args.max_cycles < 6:
        raise UsageError(
            f"--max-cycles: must be >= 6 (the nominal repeats and a start), got {args.max_cycles}"
        )
    if args.start_refinements < 0:
        raise UsageError(f"--start-refinements: must be >= 0, got {args.start_refinements}")
    if not (args.confidence == 0.0 or 0.5 <= args.confidence < 1.0):
        raise UsageError(f"--confidence: 0 (the point estimate) or in [0.5, 1), got {args.confidence}")
    if args.method == "uniform":
        # (a flag that changes nothing must not read as if it did: review 20, L3)
        for flag, given in (
            ("--penalty", args.penalty),
            ("--solver", args.solver),
            ("--no-baseline", args.no_baseline),
        ):
            if given:
                raise UsageError(
                    f"{flag}: does not apply to --method uniform (one factor, a bracketing search)"
                )
    args.penalty = args.penalty or "augmented-lagrangian"
    args.solver = args.solver or "newuoa"
    export = export_paths(args.export) if args.export is not None else None
    task = task_from_name_or_file(args.task)
    thermal = thermal_with_t_max(default_thermal_model(), args.t_max)
    problem = make_problem(args.method, task, default_rx90(), thermal, confidence=args.confidence)
    cell = SimulatedCell(task, thermal_model=thermal, seed=args.seed)
    config = OptimisationConfig(
        penalty=args.penalty,
        solver=args.solver,
        max_cycles=args.max_cycles,
        safety_screen=not (args.no_screen or args.pure),
        model_start=not args.pure,
        start_refinements=args.start_refinements,
    )
    opt = make_optimisation(args.method, cell, problem, config, baseline=not (args.no_baseline or args.pure))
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
        if has_answer(result.to_dict()):
            export[1].write_text(export_trajectory_csv(problem, result))
        else:
            # A trajectory file of no answer reads as one (review 20 L1: the task's own motions);
            # one left by an earlier run of the same stem would too.
            export[1].unlink(missing_ok=True)
            print(
                f"no answer to export: {export[0]} holds the result (no motions); {export[1]} not written",
                file=sys.stderr,
            )
    out = {
        "task": task.name,
        "method": args.method,
        "penalty": None if args.method == "uniform" else args.penalty,
        "solver": None if args.method == "uniform" else args.solver,
        "wall_time_s": wall,
    } | result.to_dict()
    out.pop("command", None)
    if args.json:
        print_json(out)
        return 0
    how = "one factor on every descriptor" if args.method == "uniform" else f"{args.penalty} + {args.solver}"
    print(f"{task.name} / {args.method} / {how}: {result.status.value} — {result.stop_reason}")
    if math.isfinite(result.optimized_cycle_time_s):
        to = f"{result.optimized_cycle_time_s:.3f} s (gain {100 * result.gain:.1f} %)"
    else:
        to = "no answer"
    print(
        f"  expected cycle time {result.nominal_cycle_time_s:.3f} s → {to} in {result.cycles} cycles, "
        f"{wall:.1f} s wall time"
    )
    m = result.measured_at_best
    if m:
        print(
            f"  measured at the answer: mean {m['mean']:.3f} s, min {m['min']:.3f}, max {m['max']:.3f} "
            f"({m['n']} cycles)"
        )
    if result.uniform_cycle_time_s is not None and args.method != "uniform":
        g = result.gain_over_uniform
        print(
            f"  uniform derating: {result.uniform_cycle_time_s:.3f} s; gain over it {100 * g:.1f} %"
            + ("" if result.answer_source != "uniform" else " (its settings are the answer)")
        )
    elif args.method != "uniform" and not (args.no_baseline or args.pure):
        print(
            "  uniform derating: no answer (no common factor kept T_max and every limit); "
            "no gain over it to state"
        )
    print(
        f"  executed cycles over a limit: {result.violations} ({result.limit_events} with a torque or "
        f"velocity event); screened candidates: {result.screened}"
    )
    for part in result.payloads:
        if part["identified_kg"] is None:
            print(
                f"  part {part['label']}: declared {part['declared_kg']:.3f} kg, not identified (no torque "
                "sample carries it, or the cell reports no segment timing): the declaration is used"
            )
            continue
        print(
            f"  part {part['label']}: declared {part['declared_kg']:.3f} kg, identified from the torques "
            f"{part['identified_kg']:.3f} ± {part['sigma_kg']:.3f} kg"
            + (" (planned with the identified mass)" if part["adopted"] else " (declaration kept)")
        )
    if result.predicted_upper_c is not None:
        print(
            f"  predicted stabilised °C (band at {100 * result.confidence:.0f} %) "
            + " ".join(
                f"{p:5.1f} [{lo:5.1f}, {hi:5.1f}]"
                for p, lo, hi in zip(
                    result.predicted_temperature_c,
                    result.predicted_lower_c,
                    result.predicted_upper_c,
                    strict=True,
                )
            )
        )
    cost = result.confidence_cost
    if cost is not None:
        print("  " + confidence_cost_line(cost))
    if result.true_stabilized_temperature_c is not None:
        print(
            "  true stabilised °C "
            + " ".join(f"{x:6.1f}" for x in result.true_stabilized_temperature_c)
            + f"   (T_max {np.round(result.t_max_c, 1).tolist()})"
        )
    own = result.true_stabilized_nominal_c
    if own is not None:
        over = np.asarray(own) - np.asarray(result.t_max_c)
        if np.max(over) > 0:
            # A gain far below 0 reads as a defect; it is the price of a task whose own cycle overheats.
            i = int(np.argmax(over))
            slowest = _still_over_when_slowest(cell, problem) if not has_answer(result.to_dict()) else None
            if slowest is not None:
                # The point that stays over at the gentlest settings is the cause, not the hottest
                # at the task's own (review 20 L1: a J5 held against gravity, where J1 cools).
                j, temp = slowest
                why = (
                    f"no answer stays inside; even the slowest settings stabilise at {temp:.2f} °C at "
                    f"point {j + 1}, {temp - result.t_max_c[j]:.2f} K over T_max: slowing down does "
                    "not fix it"
                )
            elif not math.isfinite(result.optimized_cycle_time_s):
                why = "no answer stays inside"
            elif result.optimized_cycle_time_s > result.nominal_cycle_time_s:
                why = "the answer is slower than them to stay inside"
            else:
                why = "the answer is faster than them and stays inside"
            print(
                f"  the task's own settings stabilise at {own[i]:.1f} °C at point {i + 1}, "
                f"{over[i]:.1f} K over T_max: {why}"
            )
    return 0
