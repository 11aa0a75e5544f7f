"""``thermopt monitor``: hours of simulated production watched by the thermal supervision (alarms, the
stabilised-temperature estimate, re-optimisation with the corrected model)."""

from __future__ import annotations

import argparse
import math
import time

from ..cell import task_from_name_or_file
from ..cell.ambient import AmbientProfile, AmbientRamp
from ..monitor import MonitorConfig, build_monitor, load_settings_export, summarize
from . import UsageError
from ._output import print_json, seed_arg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "monitor", help="simulate hours of production under thermal supervision (alarms, re-optimisation)"
    )
    p.add_argument("--task", required=True, help="built-in task name or a task JSON file")
    p.add_argument("--settings", default=None, help="the JSON `thermopt optimize --export` wrote")
    p.add_argument("--hours", type=float, default=8.0, help="hours of production (default 8)")
    p.add_argument("--ambient-c", type=float, default=25.0, help="ambient at the start (°C, default 25)")
    p.add_argument("--ambient-ramp", type=float, default=0.0, help="ambient change of a ramp (K)")
    p.add_argument("--ramp-start-h", type=float, default=0.0, help="when the ramp starts (h)")
    p.add_argument("--ramp-hours", type=float, default=1.0, help="how long the ramp lasts (h)")
    p.add_argument("--margin-k", type=float, default=0.5, help="alarm when stabilised > T_max − margin (K)")
    p.add_argument(
        "--alarm-confidence",
        type=float,
        default=0.95,
        help="how sure the readings must be that stabilised > T_max − margin (in [0.5, 1), default 0.95)",
    )
    p.add_argument("--reoptimise", action="store_true", help="re-optimise with the corrected model on alarm")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of the simulated cell")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _ambient(args: argparse.Namespace) -> AmbientProfile:
    for name in ("ambient_c", "ambient_ramp", "ramp_start_h", "ramp_hours"):
        if not math.isfinite(getattr(args, name)):
            raise UsageError(f"--{name.replace('_', '-')}: must be a finite number")
    if not -20 <= args.ambient_c <= 60:
        raise UsageError(f"--ambient-c: must lie in [-20, 60] °C, got {args.ambient_c}")
    if abs(args.ambient_ramp) > 40:
        raise UsageError(f"--ambient-ramp: must lie in [-40, 40] K, got {args.ambient_ramp}")
    if not 0 <= args.ramp_start_h <= 1000:
        raise UsageError(f"--ramp-start-h: must lie in [0, 1000] h, got {args.ramp_start_h}")
    if not 0 < args.ramp_hours <= 1000:
        raise UsageError(f"--ramp-hours: must lie in (0, 1000] h, got {args.ramp_hours}")
    ramps = ()
    if args.ambient_ramp:
        ramps = (
            AmbientRamp(delta_k=args.ambient_ramp, start_h=args.ramp_start_h, duration_h=args.ramp_hours),
        )
    return AmbientProfile(base_c=args.ambient_c, ramps=ramps)


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.hours) and 0.01 <= args.hours <= 72):
        raise UsageError(f"--hours: must lie in [0.01, 72], got {args.hours}")
    if not (math.isfinite(args.margin_k) and args.margin_k >= 0):
        raise UsageError(f"--margin-k: must be >= 0 K, got {args.margin_k}")
    task = task_from_name_or_file(args.task)
    settings = None if args.settings is None else load_settings_export(args.settings)
    if settings is not None and settings.task_name not in (None, task.name):
        raise UsageError(
            f"--settings: optimised for the task {settings.task_name!r}, not {task.name!r}; "
            "export the settings of this task (thermopt optimize --task … --export …)"
        )
    if settings is not None:
        from ..thermal.defaults import default_thermal_model

        settings.check_for(task, default_thermal_model())
    if not (math.isfinite(args.alarm_confidence) and 0.5 <= args.alarm_confidence < 1):
        raise UsageError(f"--alarm-confidence: must lie in [0.5, 1), got {args.alarm_confidence}")
    config = MonitorConfig(
        hours=args.hours,
        margin_k=args.margin_k,
        reoptimise=args.reoptimise,
        alarm_confidence=args.alarm_confidence,
    )
    monitor = build_monitor(task, settings, _ambient(args), config, seed=args.seed)
    t0 = time.perf_counter()
    monitor.run()
    out = summarize(monitor) | {"wall_time_s": time.perf_counter() - t0, "seed": args.seed}
    if args.json:
        print_json(out)
        return 0
    print(f"{task.name}: {args.hours:g} h of production, cycle {out['cycle_time_s']:.3f} s")
    for a in out["alarms"]:
        print(f"  {a['t_h']:6.2f} h  {a['kind']:<24} {a['message']}")
    if not out["alarms"]:
        print("  no alarm")
    for r in out["reoptimisations"]:
        print(
            f"  {r['t_h']:6.2f} h  re-optimised at {r['t_amb_c']:.1f} °C ambient: cycle "
            f"{r['cycle_time_before_s']:.3f} s → {r['cycle_time_after_s']:.3f} s ({r['stop_reason']})"
        )
    cross = out["true_cross_t_h"]
    print(f"  true temperature passed T_max: {'never' if cross is None else f'at {cross:.2f} h'}")
    if out["stabilized_estimate_error_k_at_1h"] is not None:
        print(
            f"  stabilised estimate after 1 h: {out['stabilized_estimate_error_k_at_1h']:+.2f} K off (worst)"
        )
    if "true_max_c_after_reoptimise" in out and out["true_max_c_after_reoptimise"] is not None:
        print(f"  true maximum after re-optimisation: {out['true_max_c_after_reoptimise']:.2f} °C")
    print(f"  {out['wall_time_s']:.1f} s wall time")
    return 0
