"""``thermopt profile``: one motion of a task by a chosen profile generator."""

from __future__ import annotations

import argparse
import time

import numpy as np

from ..cell import task_from_name_or_file
from ..profiles import MotionDescriptor, SplineOptions, bang_zero_bang, exact_mean_squares, spline_optimum
from ..profiles.single_axis import single_axis_optimum
from ..robot import Payload, default_rx90
from ..thermal.defaults import default_thermal_model
from . import UsageError
from ._output import print_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "profile", help="the profile of one motion of a task (bzb, analytic or spline optimum)"
    )
    p.add_argument("--task", required=True, help="built-in task name or a task JSON file")
    p.add_argument(
        "--motion", type=int, default=0, help="index of the motion in the task (default 0: the first)"
    )
    p.add_argument("--generator", choices=("bzb", "analytic", "spline"), default="spline")
    p.add_argument("--knots", type=int, default=30, help="spline knots (default 30)")
    p.add_argument(
        "--limit-bound-knots",
        type=int,
        default=120,
        help="spline: re-solve the optimum at this many knots, kept where faster (default 120; 0: off)",
    )
    p.add_argument("--zero-end-acceleration", action="store_true", help="spline: λ̈ = 0 at both ends")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    task = task_from_name_or_file(args.task)
    robot = default_rx90()
    motions = task.resolve(robot)
    if not 0 <= args.motion < len(motions):
        raise UsageError(
            f"--motion: the task {task.name!r} has motions 0..{len(motions) - 1}, got {args.motion}"
        )
    if not 3 <= args.knots <= 400:
        raise UsageError(f"--knots: between 3 and 400, got {args.knots}")
    if not (args.limit_bound_knots == 0 or 3 <= args.limit_bound_knots <= 400):
        raise UsageError(f"--limit-bound-knots: 0 (off) or between 3 and 400, got {args.limit_bound_knots}")
    motion = motions[args.motion]
    planner = robot.with_payload(Payload.point_mass(motion.declared_payload_kg, motion.payload_com_m))
    thermal = default_thermal_model()
    t0 = time.perf_counter()
    extra: dict = {}
    if args.generator == "bzb":
        d = motion.motion.descriptor
        profile = bang_zero_bang(planner, motion.path, MotionDescriptor(d.accel, d.vel, d.decel))
        extra["descriptor"] = d.model_dump()
    elif args.generator == "analytic":
        try:
            result = single_axis_optimum(planner, motion.path, thermal)
        except ValueError as exc:
            raise UsageError(f"--generator analytic: {exc}") from None
        profile = result.profile
        extra |= {"joint": f"joint_{result.joint + 1}", "binding_point": result.binding_point}
    else:
        res = spline_optimum(
            planner,
            motion.path,
            thermal,
            options=SplineOptions(
                knots=args.knots,
                zero_end_acceleration=args.zero_end_acceleration,
                limit_bound_knots=args.limit_bound_knots,
            ),
        )
        profile = res.profile
        extra |= {
            "status": res.status.value,
            "message": res.status.message,
            "stretch": res.stretch,  # > 1 when time was stretched after the solver (status "repaired")
            "iterations": res.iterations,
            "knots": args.knots,
            "knot_chain": res.info.get("knot_chain", [args.knots]),  # > 1 entry: refined (kept where faster)
            # Gauss nodes per piece of the heat integral; > 1 entry: refined where it fell short
            "gauss_chain": res.info.get("gauss_chain"),
            "initial_duration_s": res.initial_duration,
        }
    solve_s = time.perf_counter() - t0
    s = profile.sample_grid(1e-3)
    if args.generator == "spline":
        # the heat exact across reversals and knots, as the solver's budget has it: the 1 ms samples'
        # trapezoid read an optimal law 0.012 K over T_max (review 20p)
        predicted = thermal.predict(*exact_mean_squares(planner, motion.path, profile.time_law))
    else:
        predicted = thermal.predict_cycle(s.t, s.torque, s.qd)
    out = {
        "task": task.name,
        "motion": args.motion,
        "motion_name": motion.label,
        "generator": args.generator,
        "duration_s": profile.duration,
        "predicted_temperature_c": predicted,
        "t_max_c": thermal.t_max_c,
        "peak_velocity_ratio": float(np.max(np.abs(s.qd) / robot.velocity_limit)),
        "peak_torque_ratio": float(np.max(np.abs(s.torque) / robot.peak_torque)),
        "solve_time_s": solve_s,
        # The planner's model carries the declared part; a different true one (the task's gripper
        # says so) is what the cell's torques show, and what `thermopt optimize` identifies.
        "payload_kg": motion.declared_payload_kg,
        "true_payload_kg": motion.true_payload_kg,
        **extra,
    }
    if args.json:
        print_json(out)
        return 0
    print(
        f"{task.name} motion {args.motion} ({motion.label}), generator {args.generator}: "
        f"{profile.duration:.4f} s (solved in {solve_s * 1e3:.1f} ms)"
    )
    print("  point      " + " ".join(f"{n:>9}" for n in thermal.point_names))
    print("  predicted  " + " ".join(f"{x:9.2f}" for x in predicted) + "  °C (the motion repeated alone)")
    print("  T_max      " + " ".join(f"{x:9.2f}" for x in thermal.t_max_c) + "  °C")
    print(f"  peak |q̇|/limit {out['peak_velocity_ratio']:.3f}, peak |Γ|/limit {out['peak_torque_ratio']:.3f}")
    print(f"  planned with the declared payload: {motion.declared_payload_kg:g} kg")
    if abs(motion.true_payload_kg - motion.declared_payload_kg) > 1e-9:
        print(
            f"  note: the task's gripper says the part is {motion.true_payload_kg:g} kg; a cell carrying "
            "it sees other torques and temperatures than these (`thermopt optimize` identifies the "
            "part from the cell's torques and plans with it)"
        )
    for k, v in extra.items():
        print(f"  {k}: {v}")
    return 0
