"""What a cycle loop reports: one :class:`CycleReport` per executed cycle and the run's
:class:`OptimisationResult` (expected figures: the best setting's cycle with every PLC wait at its
expected value, the measured cycles' mean, min and max beside it).

Split from :mod:`.run` along its seam, as a mixin of :class:`~.run.CellOptimisation`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..cell import CycleCommand
from .confidence_cost import confidence_cost
from .results import CycleReport, OptimisationResult

__all__ = ["RunReporting"]


class RunReporting:
    """The reporting half of :class:`~.run.CellOptimisation` (a mixin: its state lives there)."""

    def _report(self, x, executed, run, f_answer, c_answer, screened, phase) -> CycleReport:
        m, c = run["m"], run["c"]
        truth = m.truth
        self.last_truth = truth
        th = self.problem.thermal
        upper = th.t_max_c + c[self.problem.thermal_slice] * th.budget_rate
        report = CycleReport(
            cycle=self.cycle,
            x=np.asarray(x, dtype=float).tolist(),
            executed=executed,
            cycle_time_s=m.cycle_time_s,
            constraints=c.tolist(),
            predicted_temperature_c=run["temperature"].tolist(),
            answer_cycle_time_s=float(f_answer),
            answer_constraints=np.asarray(c_answer).tolist(),
            screened=screened,
            merit=self.strategy.merit(float(f_answer), np.asarray(c_answer)),
            penalty_state=self.strategy.state(),
            best_cycle_time_s=self.expected_best_s,
            true_temperature_c=None if truth is None else truth.current_c.tolist(),
            true_stabilized_temperature_c=None if truth is None else truth.stabilised_c.tolist(),
            t_max_c=th.t_max_c.tolist(),
            expected_cycle_time_s=run["det_s"] + self.waits.total_s,
            predicted_upper_c=upper.tolist(),
            events=run["events"],
            violation=run["violation"],
            phase=phase,
            noise_allowance=self.problem.noise_allowance().tolist(),
            problem=self.problem.name,
            noise_outliers=self._noise_outliers(),
        )
        self.reports.append(report)
        self.cycle += 1
        return report

    def _noise_outliers(self) -> list[dict]:
        """The noise estimate's exclusions (:meth:`~.noise.NoiseEstimate.outliers`), by constraint name."""
        names = self.problem.constraint_names
        return [
            {
                "cycle": o["cycle"],
                "constraint": names[o["constraint"]] if o["constraint"] < len(names) else o["constraint"],
                "nominal": o["command"] == self.nominal_key,
                "value": o["value"],
                "others_mean": o["others_mean"],
                "t": o["t"],
                "critical": o["critical"],
            }
            for o in self.noise.outliers()
        ]

    @property
    def expected_best_s(self) -> float | None:
        """Expected cycle time of the best feasible settings so far."""
        return None if self.best_x is None else self.best_det_s + self.waits.total_s

    @staticmethod
    def _summary(times: list[float]) -> dict[str, float]:
        if not times:
            return {}
        a = np.asarray(times)
        return {"mean": float(a.mean()), "min": float(a.min()), "max": float(a.max()), "n": int(a.size)}

    def result(self) -> OptimisationResult:
        problem = self.problem
        truth = self.last_truth
        waits = self.waits.total_s
        nominal = math.nan if self.nominal_det_s is None else self.nominal_det_s + waits
        band = self.best_band
        best_truth = self.best_truth
        return OptimisationResult(
            problem=problem.name,
            task=problem.task.name,
            x_best=[] if self.best_x is None else np.asarray(self.best_x).tolist(),
            command=self.best_command if self.best_command is not None else CycleCommand.nominal(),
            nominal_cycle_time_s=float(nominal),
            optimized_cycle_time_s=float(self.expected_best_s if self.best_x is not None else math.nan),
            cycles=self.cycle,
            violations=self.violations,
            screened=self.screened,
            max_true_transient_c=None if truth is None else truth.max_transient_c.tolist(),
            true_stabilized_temperature_c=None if best_truth is None else best_truth.stabilised_c.tolist(),
            t_max_c=problem.thermal.t_max_c.tolist(),
            stop_reason=self.stop_reason,
            labels=problem.labels,
            status=self.status,
            confidence=problem.confidence,
            limit_events=self.limit_events,
            events=list(self.event_log),
            measured_at_best=self._summary(self.times.get(self.best_key, [])) if self.best_key else {},
            measured_at_nominal=self._summary(self.times.get(self.nominal_key, [])),
            predicted_temperature_c=None if band is None else band[0],
            predicted_lower_c=None if band is None else band[1],
            predicted_upper_c=None if band is None else band[2],
            true_stabilized_nominal_c=None
            if self.nominal_truth is None
            else self.nominal_truth.stabilised_c.tolist(),
            noise_allowance=problem.noise_allowance().tolist(),
            noise_outliers=self._noise_outliers(),
            constraint_names=problem.constraint_names,
            answer_source=problem.name,
            best_cycle=self.best_at_cycle,
            cycles_to_converge=self._cycles_to_converge(),
            payloads=[p.to_dict() for p in self.payloads.parts()],
            confidence_cost=self._stated_confidence_cost(),
        )

    def _stated_confidence_cost(self) -> dict[str, Any] | None:
        """What the run's confidence costs at its answer (:mod:`.confidence_cost`), once the run
        has stopped with one (computed once: a few hundred model predictions); None before, or
        with no band to cost."""
        if not self._finished or self.best_x is None or self.best_key not in self._candidates:
            return None
        key = (self.best_key, self.cycle)
        cached = self._confidence_cost_cache
        if cached is not None and cached[0] == key:
            return cached[1]
        modifier = self.modifier.copy()
        self._anchor_at_best(modifier)
        rec = self._candidates[self.best_key]
        rows = rec.get("thermal_rows")
        cost = confidence_cost(
            self.problem,
            modifier,
            np.asarray(self.best_x, dtype=float),
            rec.get("thermal_levels"),
            None if rows is None else np.asarray(rows, dtype=float),
        )
        out = None if cost is None else cost.to_dict()
        self._confidence_cost_cache = (key, out)
        return out

    def _cycles_to_converge(self) -> int | None:
        final = self.expected_best_s
        if final is None:
            return None
        for r in self.reports:
            if r.best_cycle_time_s is not None and r.best_cycle_time_s <= 1.005 * final:
                return r.cycle + 1
        return self.cycle
