"""Result export an integrator can load into a controller: descriptors and sampled trajectories."""

from __future__ import annotations

import csv
import io
import json
from typing import Any

import numpy as np

from ..jsonable import jsonable
from ..robot import CONTROLLER_PERIOD_S
from .problems import CellProblem
from .results import has_answer
from .run import OptimisationResult

__all__ = ["export_descriptors", "export_trajectory_csv", "export_result_json"]


def export_descriptors(problem: CellProblem, result: OptimisationResult) -> list[dict[str, Any]]:
    """Per motion: its name, generator and settings (accel/vel/decel % for bang-zero-bang,
    the resource and limit margin for the two-level scheme), the part mass the controller plans
    it with (``payload_kg``, beside the declared one), the duration of the planner's profile
    (s), and the profile generator's status and time stretch."""
    commands = result.command.for_task(problem.task)
    profiles = problem.command_profiles(result.command)
    out = []
    for motion, cmd, prof in zip(problem.motions, commands, profiles, strict=True):
        row: dict[str, Any] = {
            "motion": motion.label,
            "generator": cmd.generator,
            "duration_s": prof.duration,
            # The spline optimum's own status: "repaired" when the solver's answer had to be
            # stretched in time (by ``stretch``) to pass the dense check; None for closed forms.
            "status": prof.status,
            "stretch": prof.stretch,
        }
        if cmd.descriptor is not None:
            row |= {
                "accel_pct": cmd.descriptor.accel,
                "vel_pct": cmd.descriptor.vel,
                "decel_pct": cmd.descriptor.decel,
            }
        if cmd.resource_ks is not None:
            row["resource_ks"] = list(cmd.resource_ks)
            row["limit_margin"] = cmd.limit_margin
        # The part the controller must plan the motion with (identified from the torques when the
        # declaration was wrong): a spline planned for the declared part would pass the limits.
        row["payload_kg"] = problem.planner.robot_for(motion, cmd).payload.mass
        row["declared_payload_kg"] = motion.declared_payload_kg
        out.append(row)
    return out


def export_trajectory_csv(
    problem: CellProblem, result: OptimisationResult, dt: float = CONTROLLER_PERIOD_S
) -> str:
    """The optimised motions sampled every ``dt`` s: motion, t_s, q1..q6 (rad), qd1..qd6 (rad/s),
    tau1..tau6 (N·m, the planner's model) — one CSV a controller or a plotting tool can read."""
    buf = io.StringIO()
    w = csv.writer(buf)
    n = problem.thermal.n_joints
    w.writerow(
        ["motion", "t_s"]
        + [f"q{j + 1}_rad" for j in range(n)]
        + [f"qd{j + 1}_rad_s" for j in range(n)]
        + [f"tau{j + 1}_nm" for j in range(n)]
    )
    for motion, prof in zip(problem.motions, problem.command_profiles(result.command), strict=True):
        s = prof.sample_grid(dt)
        for i in range(s.t.size):
            w.writerow(
                [
                    motion.label,
                    f"{s.t[i]:.6f}",
                    *(f"{v:.9g}" for v in np.concatenate([s.q[i], s.qd[i], s.torque[i]])),
                ]
            )
    return buf.getvalue()


def export_result_json(problem: CellProblem, result: OptimisationResult) -> str:
    """The result with per-motion descriptors, as one JSON document; a run without an answer lists
    no motions (its command is the task's own settings, which it could not keep inside the limits:
    a review's export of an infeasible run listed them, 1.2 K over T_max, as if they were one).
    An answer that is the uniform derating's settings, standing as a method's, lists its motions."""
    summary = result.to_dict()
    motions = export_descriptors(problem, result) if has_answer(summary) else []
    doc = {"result": summary, "motions": motions}
    return json.dumps(jsonable(doc), indent=2, allow_nan=False)  # an infeasible run's times: null
