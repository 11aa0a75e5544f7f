"""A task's optimisation as an operator runs it: the integrator's baseline first, then the method.

:class:`TaskOptimisation` runs the one-factor derating (:class:`~.factor_search.UniformFactor`)
on the cell, then the chosen method (bang-zero-bang tuning or the two-level scheme) continuing
from it on the same cell: the nominal repeats, noise allowances, waits and modifier carry over,
the cycle count goes on, and the bang-zero-bang tuning starts from the uniform answer. The
result states the gain over the uniform answer, and the method never ends slower than it: if it
does not beat the baseline, the baseline's settings are the answer (``answer_source``).

:func:`make_problem` and :func:`make_optimisation` are the one place the method names of the
CLI, the service and the benchmarks become objects.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from ..cell import Cell, CycleCommand, Task
from ..errors import InvalidInput
from ..profiles import InfeasibleBudgetError
from ..robot import RobotModel
from ..thermal import ThermalModel
from .factor_search import UniformFactor
from .problems import BangZeroBangTuning, CellProblem
from .results import METHODS, CycleReport, OptimisationConfig, OptimisationResult, OptimisationStatus
from .run import CellOptimisation
from .two_level import TwoLevelResources

__all__ = ["TaskOptimisation", "make_problem", "make_optimisation", "uniform_budget"]


def make_problem(
    method: str, task: Task, robot: RobotModel, thermal: ThermalModel, confidence: float = 0.95
) -> CellProblem:
    """The problem of ``method`` (one of :data:`~.results.METHODS`) for ``task``."""
    classes = {"uniform": UniformFactor, "bzb": BangZeroBangTuning, "two-level": TwoLevelResources}
    if method not in classes:
        raise InvalidInput(f"method: one of {', '.join(METHODS)}, got {method!r}")
    return classes[method](task, robot, thermal, confidence=confidence)


def uniform_budget(config: OptimisationConfig) -> int:
    """Cycles the baseline may use inside a job's budget: half of it. Its bracketing search stops
    by itself after ~10 factors (its nominal repeats and start before them); a task whose search
    meets the screen needs more, and the method's gain is stated over this baseline. (With the
    repeats + start + 11 it had before, a review's heavy task stopped its baseline at 18 cycles and
    20.035 s where `--method uniform` reaches 19.275 s: the gains read 11.4 / 24.3 % for 7.9 / 21.3 %.)"""
    return max(config.noise_repeats + 1, config.max_cycles // 2)


class TaskOptimisation:
    """The uniform derating, then ``problem``'s method from there, one cycle per :meth:`step`."""

    def __init__(
        self, cell: Cell, problem: CellProblem, config: OptimisationConfig | None = None, x0=None
    ) -> None:
        self.cell = cell
        self.problem = problem
        self.config = cfg = config or OptimisationConfig()
        self.uniform_problem = UniformFactor(
            problem.task, problem.planner.robot, problem.thermal, confidence=problem.confidence
        )
        self.uniform = CellOptimisation(
            cell, self.uniform_problem, replace(cfg, max_cycles=uniform_budget(cfg))
        )
        self.main: CellOptimisation | None = None
        self._x0 = None if x0 is None else np.asarray(x0, dtype=float)
        self._cancelled = False
        self.refused: str | None = None  # why the method's stage could not start, if it could not

    # The driving interface of CellOptimisation.
    @property
    def cycle(self) -> int:
        return (self.main or self.uniform).cycle

    @property
    def reports(self) -> list[CycleReport]:
        return (self.main or self.uniform).reports

    @property
    def stop_reason(self) -> str:
        return (self.main or self.uniform).stop_reason

    @property
    def expected_best_s(self) -> float | None:
        values = [r.expected_best_s for r in (self.uniform, self.main) if r is not None]
        values = [v for v in values if v is not None]
        return min(values) if values else None

    @property
    def active(self) -> CellOptimisation:
        return self.main or self.uniform

    def _at_hardware_maxima(self) -> bool:
        """The uniform answer has every descriptor at its hardware maximum: bang-zero-bang
        tuning cannot go faster (the two-level splines can: they are not bang-zero-bang)."""
        u = self.uniform
        return (
            isinstance(self.problem, BangZeroBangTuning)
            and u.best_x is not None
            and float(u.best_x[0]) >= float(self.uniform_problem.bounds()[1][0]) - 1e-12
        )

    def _nothing_safe(self) -> bool:
        """The uniform stage stopped with nothing run inside every limit: the task's own
        settings passed one, and so did the slowest settings run in place of a refused candidate."""
        u = self.uniform
        return u.status is OptimisationStatus.INFEASIBLE and u._nominal_unsafe and u.best_command is None

    def _start_main(self) -> bool:
        """The method's stage, from the uniform stage's state (its identified parts first: the
        stage's bounds are computed with them). False, with :attr:`refused` saying why, when the
        method cannot plan the task with the parts the cell showed (a part too heavy to hold)."""
        u = self.uniform
        self.problem.set_part_masses(self.uniform_problem.part_masses)
        if isinstance(self.problem, TwoLevelResources):
            # What the nominal repeats measured over the model's thermal rows: the resources'
            # range reaches below the nominal's heat when that cycle measured over T_max.
            self.problem.set_thermal_offset(u.modifier.bias_c[: self.problem.thermal.n_points])
            self.problem.set_cooling_reference(u.best_command)
        try:
            main = CellOptimisation(self.cell, self.problem, self.config, x0=self._x0)
            x_best = None
            if isinstance(self.problem, BangZeroBangTuning) and u.best_x is not None and self._x0 is None:
                # The descriptors the cell measured (the kept command), not the factor's map of
                # best_x: the caps it was measured under may have moved before they froze.
                x_best = _bzb_descriptors(u.best_command, self.problem)
            main.continue_from(u, x_best=x_best)
        except InfeasibleBudgetError as exc:
            self.refused = str(exc)
            return False
        self.main = main
        return True

    def step(self) -> CycleReport | None:
        if self._cancelled:
            return None
        if self.main is None:
            report = self.uniform.step()
            if report is not None:
                return report
            if self.uniform.stop_reason == "cancelled" or self._at_hardware_maxima():
                self._cancelled = True  # nothing left to run
                return None
            if not self._start_main():
                self._cancelled = True  # the method cannot plan the task: the uniform answer stands
                return None
            if self._nothing_safe():
                # The method's stage would run the same slowest settings in place of every
                # refused candidate, and pass the same limit again: it does not run a cycle.
                self.main = None
                self.refused = "the task's own settings and the slowest ones both passed a limit"
                self._cancelled = True
                return None
        return self.main.step()

    run = CellOptimisation.run  # step until a stop criterion; callback(report) after every cycle

    def cancel(self) -> None:
        self._cancelled = True
        self.active.cancel()

    def result(self) -> OptimisationResult:
        u = self.uniform.result()
        if self.main is None:
            r = replace(u, problem=self.problem.name, labels=self.problem.labels, x_best=[])
            if self.refused is not None and not u.x_best:
                r.stop_reason = f"{r.stop_reason}; {self.problem.name} could not start: {self.refused}"
        else:
            r = self.main.result()
        r.uniform_cycle_time_s = u.optimized_cycle_time_s if u.x_best else None
        # A tie is the baseline's: the method is credited only with what it adds.
        slower = not r.x_best or not (r.optimized_cycle_time_s < u.optimized_cycle_time_s)
        if u.x_best and slower and math.isfinite(u.optimized_cycle_time_s):
            # The method did not beat the baseline: the baseline's settings stand.
            for name in (
                "command",
                "optimized_cycle_time_s",
                "true_stabilized_temperature_c",
                "measured_at_best",
                "predicted_temperature_c",
                "predicted_lower_c",
                "predicted_upper_c",
                "best_cycle",
                "confidence_cost",
            ):
                setattr(r, name, getattr(u, name))
            key = self.uniform.best_key
            if self.main is not None and key is not None and self.main.times.get(key):
                # The method's stage ran the same settings too (its incumbent in place of a refused
                # candidate): its times list carries the baseline's and its own runs of them.
                r.measured_at_best = self.main._summary(self.main.times[key])
            r.x_best = []
            r.answer_source = "uniform"
            r.method_ran = self.main is not None
            if r.status is OptimisationStatus.INFEASIBLE:
                # The method kept nothing of its own, but the baseline's answer is feasible: the
                # status is how the method's own stage ended (its budget, its solver, a cancel).
                own = self.main.stop_status if self.main is not None else None
                r.status = own if own is not None else u.status
            if self.main is None and self.refused is not None:
                r.stop_reason = (
                    f"{r.stop_reason}; {self.problem.name} could not start ({self.refused}): "
                    "the uniform answer stands"
                )
            elif self.main is None and self._at_hardware_maxima():
                r.stop_reason = (
                    f"{r.stop_reason}; {self.problem.name} did not run: the uniform answer has every "
                    "descriptor at its hardware maximum, and no bang-zero-bang setting is faster"
                )
            elif self.main is None:
                r.stop_reason = (
                    f"{r.stop_reason}; {self.problem.name} had not started: the uniform answer stands"
                )
            else:
                r.stop_reason = f"{r.stop_reason}; the uniform derating's answer is not slower and stands"
        r.cycles = self.cycle
        return r

    def checkpoint(self) -> dict[str, Any]:
        u = self.uniform.checkpoint()
        reports = u.pop("reports")
        cp: dict[str, Any] = {
            "pipeline": 1,
            "config": self.config.to_dict(),
            "uniform": u,
            "main": None,
            "x0": None if self._x0 is None else self._x0.tolist(),
        }
        if self.main is not None:
            cp["main"] = self.main.checkpoint()
            reports = cp["main"].pop("reports")
        cp["reports"] = reports
        return cp

    @classmethod
    def resume(cls, cell: Cell, problem: CellProblem, checkpoint: dict[str, Any]) -> TaskOptimisation:
        cfg = OptimisationConfig.from_dict(checkpoint["config"])
        main_cp = checkpoint.get("main")
        run = cls(cell, problem, cfg, x0=checkpoint.get("x0"))
        reports = checkpoint.get("reports", [])
        n_uniform = checkpoint["uniform"]["counters"]["cycle"]
        run.uniform = CellOptimisation.resume(
            cell, run.uniform_problem, {**checkpoint["uniform"], "reports": reports[:n_uniform]}
        )
        if main_cp is not None:
            run.main = CellOptimisation.resume(cell, problem, {**main_cp, "reports": reports})
        return run


def make_optimisation(
    method: str,
    cell: Cell,
    problem: CellProblem,
    config: OptimisationConfig | None = None,
    x0=None,
    baseline: bool = True,
) -> CellOptimisation | TaskOptimisation:
    """The run of ``method``: the uniform derating alone, or (``baseline``) after it."""
    if method == "uniform" or not baseline:
        return CellOptimisation(cell, problem, config, x0=x0)
    return TaskOptimisation(cell, problem, config, x0=x0)


def _bzb_descriptors(command: CycleCommand | None, problem: BangZeroBangTuning) -> np.ndarray | None:
    """(3N,) the accel, vel, decel (%) a bang-zero-bang ``command`` runs, each motion the task
    keeps (``None``, or the nominal command's empty list) at its own; ``None`` if some motion is
    not bang-zero-bang."""
    if command is None:
        return None
    own = problem.nominal().reshape(-1, 3)
    out = own.copy()
    for k, m in enumerate(command.motions):
        if m is not None and m.generator != "bzb":
            return None
        if m is None or m.descriptor is None:
            continue
        out[k] = [m.descriptor.accel, m.descriptor.vel, m.descriptor.decel]
    return out.ravel()
