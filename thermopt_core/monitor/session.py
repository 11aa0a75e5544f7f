"""A monitored production run from a task and (optionally) an optimiser's export: the cell, the models, the
monitor, and the figures the CLI and the service report."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from ..cell import CellSettings, CycleCommand, SimulatedCell, Task
from ..cell.ambient import AmbientProfile
from ..errors import InvalidInput
from ..optimize.results import has_answer
from ..robot import default_rx90
from ..thermal.defaults import default_identification_report, default_thermal_model
from ..thermal.model import ThermalModel
from ..thermal.transient import transient_of
from ..thermal.transient_defaults import default_transient_model
from .production import MonitorConfig, ProductionMonitor

__all__ = ["SettingsExport", "build_monitor", "load_settings_export", "summarize"]


class SettingsExport:
    """What ``thermopt optimize --export`` wrote: the command, the parameters, the problem kind, T_max."""

    def __init__(
        self,
        command: CycleCommand,
        x: list[float] | None,
        problem: str,
        t_max_c: list[float],
        task_name: str | None = None,
    ):
        self.command, self.x, self.problem, self.t_max_c = command, x, problem, t_max_c
        self.task_name = task_name  # the task it was optimised for (None: not recorded)

    @classmethod
    def from_dict(cls, d: Any) -> SettingsExport:
        if not isinstance(d, dict) or not isinstance(d.get("result"), dict):
            raise InvalidInput(
                "settings: expected the JSON written by `thermopt optimize --export` (a 'result')"
            )
        r = d["result"]
        for key in ("command", "x_best", "problem", "t_max_c"):
            if key not in r:
                raise InvalidInput(f"settings: result.{key} missing")
        if r["problem"] not in ("uniform", "bzb", "two-level"):
            raise InvalidInput(
                f"settings: result.problem must be 'uniform', 'bzb' or 'two-level', got {r['problem']!r}"
            )
        try:
            command = CycleCommand.model_validate(r["command"])
        except ValidationError as exc:  # one line per field, without pydantic's documentation URLs
            where = "; ".join(
                "result.command." + ".".join(str(p) for p in e["loc"]) + f": {e['msg']}"
                for e in exc.errors(include_url=False)[:5]
            )
            raise InvalidInput(f"settings: {where}") from None
        problem = r["problem"]
        x = _finite_list(r["x_best"], "x_best")
        t_max = _finite_list(r["t_max_c"], "t_max_c")
        if not t_max:
            raise InvalidInput("settings: result.t_max_c is empty")
        # An answer is a cycle measured inside every limit (``best_cycle``). Without one (an
        # infeasible run) the export lists the task's own settings, which it could not keep; with
        # one they can be the answer itself (a uniform derating that kept factor 1, standing as a
        # method's answer: review 17's export was refused by the monitor).
        if not x and not command.motions and not has_answer(r):
            raise InvalidInput(
                f"settings: the export holds no answer (result.status {r.get('status')!r}, result.x_best "
                "and result.command empty); nothing to run — re-optimise, or monitor the task's own "
                "settings without --settings"
            )
        if problem == "uniform" or r.get("answer_source") == "uniform" or not x:
            # The uniform derating's settings (alone, or standing as a method's answer): the
            # re-optimisation tunes them as bang-zero-bang descriptors, from the task's own.
            problem, x = "bzb", None
        task = r.get("task") if isinstance(r.get("task"), str) else None
        return cls(command, x, problem, t_max, task)

    def check_for(self, task: Task, thermal: ThermalModel) -> None:
        """Refuse (naming ``--settings``) an export that is not a setting of ``task``'s problem: its
        parameters' count, its commands' generator, and its T_max inside the model's identification
        (the same bound as ``optimize --t-max``)."""
        n = len(task.motions)
        motions = self.command.motions
        if motions and len(motions) != n:
            raise InvalidInput(f"--settings: {len(motions)} motions for the task's {n}")
        if self.x is not None:
            want = 3 * n if self.problem == "bzb" else n
            if len(self.x) != want:
                raise InvalidInput(
                    f"--settings: result.x_best has {len(self.x)} values; a {self.problem} setting of "
                    f"this {n}-motion task has {want}"
                )
            generator = "bzb" if self.problem == "bzb" else "spline"
            other = [m.generator for m in motions if m is not None and m.generator != generator]
            if other:
                raise InvalidInput(
                    f"--settings: result.problem is {self.problem!r} but its command runs "
                    f"{other[0]!r} motions"
                )
        if len(self.t_max_c) not in (1, thermal.n_points):
            raise InvalidInput(
                f"--settings: result.t_max_c has {len(self.t_max_c)} values for {thermal.n_points} points"
            )
        try:
            limited = thermal.with_limits(t_max_c=self.t_max_c)
        except ValueError as exc:
            raise InvalidInput(f"--settings: result.t_max_c: {exc}") from None
        why = limited.extrapolation()
        if why is not None:
            raise InvalidInput(f"--settings: result.t_max_c: {why}")


def _finite_list(value: Any, name: str) -> list[float]:
    """``value`` as a list of finite floats, or InvalidInput naming ``result.<name>``."""
    if not isinstance(value, list) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    ):
        raise InvalidInput(f"settings: result.{name} must be a list of numbers, got {value!r:.80}")
    out = [float(v) for v in value]
    if not all(math.isfinite(v) for v in out):
        raise InvalidInput(f"settings: result.{name} must be finite, got {out!r:.80}")
    return out


def load_settings_export(path: str | Path) -> SettingsExport:
    p = Path(path)
    if not p.is_file():
        raise InvalidInput(f"--settings: {str(p)!r} is not a readable file")
    try:
        return SettingsExport.from_dict(json.loads(p.read_text()))
    except json.JSONDecodeError as exc:
        raise InvalidInput(f"--settings: not valid JSON ({exc})") from None


def build_monitor(
    task: Task,
    settings: SettingsExport | None = None,
    ambient: AmbientProfile | None = None,
    config: MonitorConfig | None = None,
    seed: int = 0,
    thermal: ThermalModel | None = None,
) -> ProductionMonitor:
    """The simulated cell (following ``ambient``, from cold) running the task's own descriptors or the
    exported setting, watched by a :class:`ProductionMonitor` (default models, the export's T_max)."""
    from ..optimize.problems import BangZeroBangTuning
    from ..optimize.two_level import TwoLevelResources

    ambient = ambient or AmbientProfile()
    thermal = thermal or default_thermal_model()
    if settings is not None:
        thermal = thermal.with_limits(t_max_c=settings.t_max_c)
    transient = transient_of(thermal) or default_transient_model()
    sigma = np.asarray(default_identification_report()["sigma_k"], dtype=float)
    cell = SimulatedCell(
        task,
        thermal_model=thermal,
        settings=CellSettings(t_amb_c=ambient.base_c, ambient=ambient, temperature_sensor="cycle"),
        seed=seed,
    )
    robot = default_rx90()
    kind = "bzb" if settings is None else settings.problem
    problem_cls = BangZeroBangTuning if kind == "bzb" else TwoLevelResources
    x = None if settings is None or settings.x is None else np.asarray(settings.x, dtype=float)
    return ProductionMonitor(
        cell,
        thermal,
        transient,
        sigma,
        command=None if settings is None else settings.command,
        config=config,
        problem_factory=lambda model: problem_cls(task, robot, model),
        x=x,
    )


def summarize(monitor: ProductionMonitor) -> dict[str, Any]:
    """The figures of a finished run (the CLI's ``--json``): alarms, when the truth first passed T_max,
    the stabilised estimate's error after 1 h, the true maximum after the first re-optimisation."""
    h = monitor.history
    t_max = monitor.thermal.t_max_c
    cross = next(
        (s.t_h for s in h.samples if s.true_c is not None and np.any(np.asarray(s.true_c) > t_max)), None
    )
    at_1h = next((s for s in h.samples if s.t_h >= 1.0 - 1e-9), None)
    err = None
    if at_1h is not None and at_1h.true_stabilized_c is not None:
        diff = np.asarray(at_1h.stabilized_c) - np.asarray(at_1h.true_stabilized_c)
        err = float(diff[int(np.argmax(np.abs(diff)))])
    out: dict[str, Any] = {
        "task": monitor.cell.task.name,
        "hours": monitor.config.hours,
        "t_max_c": t_max.tolist(),
        "margin_k": monitor.config.margin_k,
        "alarm_confidence": monitor.config.alarm_confidence,
        "cycle_time_s": monitor.cycle_time_s,
        "alarms": [a.to_dict() for a in h.alarms],
        "true_cross_t_h": cross,
        "stabilized_estimate_error_k_at_1h": err,
        "true_max_c": max((max(s.true_c) for s in h.samples if s.true_c), default=None),
        "reoptimisations": [r.to_dict() for r in h.reoptimisations],
        "time_constants_h": (monitor.transient.tau_s / 3600).tolist(),
    }
    if monitor.config.reoptimise:
        after = None
        if h.reoptimisations:
            t0 = h.reoptimisations[0].t_h
            vals = [max(s.true_c) for s in h.samples if s.true_c and s.t_h > t0]
            after = max(vals) if vals else None
        out["true_max_c_after_reoptimise"] = after
    final = h.samples[-1] if h.samples else None
    if final is not None:
        out["final"] = final.to_dict()
    out["finite"] = all(math.isfinite(v) for s in h.samples for v in s.stabilized_c)
    return out
