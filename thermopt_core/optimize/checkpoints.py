"""Checkpoints of a cycle loop: everything a run needs to continue bit-identically.

Split from :mod:`.run` along its seam: the loop decides, this module only writes its state
to JSON-ready data and reads it back. The solver's answers are replayed (:mod:`.bridge`); the
factor search, the modifier, the noise groups, the candidates and the counters are restored.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from ..cell import Cell, CycleCommand, TrueThermalState
from .bridge import ReplayMismatch
from .factor_search import FactorSearch
from .noise import NoiseEstimate
from .problems import CellProblem
from .results import CycleReport, OptimisationConfig, OptimisationStatus

if TYPE_CHECKING:
    from .run import CellOptimisation

__all__ = ["RunCheckpoints"]


class RunCheckpoints:
    """The checkpoint half of :class:`~.run.CellOptimisation` (a mixin: one class, two files)."""

    def checkpoint(self) -> dict[str, Any]:
        """Everything needed to continue bit-identically (JSON-ready); take it between steps."""

        def arr(a):
            return None if a is None else np.asarray(a).tolist()

        def truth(t):
            return None if t is None else {k: np.asarray(v).tolist() for k, v in t.__dict__.items()}

        return {
            "version": 2,
            "config": self.config.to_dict(),
            "x0": self.x0.tolist(),
            "x0_raw": arr(self._x0_raw),
            "warm": self.warm,
            "nominal_left": self._nominal_left,
            "read_out_sigma": self._read_out_sigma,
            "start": arr(self._start_point),
            "backoff": arr(self._backoff),
            "refine": {"x": arr(self._refine_x), "left": self._refine_left, "ran": arr(self._refine_ran)},
            "log": [dict(e) for e in self.log],
            "cell": self.cell.checkpoint() if hasattr(self.cell, "checkpoint") else None,
            "modifier": self.modifier.state(),
            "noise": self.noise.to_dict(),
            "waits": self.waits.state(),
            "hold_rates": self.problem.hold_rates.state(),
            "provisional": self._provisional,
            "nominal_extended": self._nominal_extended,
            "times": self.times,
            "det_times": self._det_times,
            "events_at": self._events_at,
            "joint_groups": self._joint_groups,
            "event_extra": self.event_extra.tolist(),
            "candidates": self._candidates,
            "event_log": self.event_log,
            "nominal_unsafe": self._nominal_unsafe,
            "after_infeasible_at": self._after_infeasible_at,
            "fallback": self._fallback.model_dump(mode="json"),
            "ratcheted": sorted([k, i] for k, i in self._ratcheted),
            "limit_margins": arr(getattr(self.problem, "limit_margins", None)),
            "velocity_caps": arr(getattr(self.problem, "velocity_caps", None)),
            "payloads": self.payloads.state(),
            "part_masses": {str(k): v for k, v in self.problem.part_masses.items()},
            "thermal_offset": arr(getattr(self.problem, "thermal_offset", None)),
            "cooling_reference": None
            if getattr(self.problem, "cooling_reference", None) is None
            else self.problem.cooling_reference.model_dump(mode="json"),
            # The two-level resources' meaning (seconds over each motion's nominal residual).
            "resources": "nominal-relative" if hasattr(self.problem, "nominal_residuals") else None,
            "search": self._bridge.state() if isinstance(self._bridge, FactorSearch) else None,
            # A run that stopped in the cycle it reported (nothing safe to run) stays stopped: its
            # next step would otherwise ask the solver again and run a command past a limit.
            "stopped": None
            if not self._finished
            else {
                "status": self.status.value,
                "reason": self.stop_reason,
                "stop_status": None if self.stop_status is None else self.stop_status.value,
            },
            "best": {
                "x": arr(self.best_x),
                "key": self.best_key,
                "command": None if self.best_command is None else self.best_command.model_dump(mode="json"),
                "det_s": None if math.isinf(self.best_det_s) else self.best_det_s,
                "cycle": self.best_cycle,
                "at_cycle": self.best_at_cycle,
                "f": None if math.isinf(self.best_f) else self.best_f,
                "truth": truth(self.best_truth),
                "band": self.best_band,
            },
            "nominal": {
                "det_s": self.nominal_det_s,
                "f": None if math.isinf(self._nominal_f) else self._nominal_f,
                "truth": truth(self.nominal_truth),
                "band": getattr(self, "_nominal_band", None),
            },
            "last_truth": truth(self.last_truth),
            "counters": {
                "cycle": self.cycle,
                "violations": self.violations,
                "limit_events": self.limit_events,
                "screened": self.screened,
            },
            "reports": [r.to_dict() for r in self.reports],
        }

    @classmethod
    def resume(cls, cell: Cell, problem: CellProblem, checkpoint: dict[str, Any]) -> CellOptimisation:  # type: ignore[misc]
        """A run continuing from ``checkpoint`` on ``cell`` (restored to the checkpoint's state)."""
        if checkpoint.get("version") != 2:
            raise ReplayMismatch("checkpoint: written by an older thermopt (version 1); start the job again")
        if hasattr(problem, "nominal_residuals") and checkpoint.get("resources") != "nominal-relative":
            raise ReplayMismatch(
                "checkpoint: its two-level resources are absolute seconds of budget (an older "
                "thermopt); this one counts them over each motion's nominal: start the job again"
            )
        cfg = OptimisationConfig.from_dict(checkpoint["config"])
        # The identified parts first: the run's construction computes the problem's bounds.
        problem.set_part_masses({int(k): float(v) for k, v in checkpoint.get("part_masses", {}).items()})
        if checkpoint.get("thermal_offset") is not None and hasattr(problem, "set_thermal_offset"):
            problem.set_thermal_offset(checkpoint["thermal_offset"])
        if checkpoint.get("cooling_reference") is not None and hasattr(problem, "set_cooling_reference"):
            problem.set_cooling_reference(CycleCommand.model_validate(checkpoint["cooling_reference"]))
        run = cls(cell, problem, cfg)
        run.warm = bool(checkpoint["warm"])
        run._x0_raw = None if checkpoint["x0_raw"] is None else np.asarray(checkpoint["x0_raw"], dtype=float)
        if checkpoint.get("cell") is not None:
            cell.restore(checkpoint["cell"])
        if checkpoint.get("payloads") is not None:
            run.payloads.restore(checkpoint["payloads"])
        if checkpoint.get("limit_margins") is not None and hasattr(problem, "set_limit_margins"):
            problem.set_limit_margins(checkpoint["limit_margins"])
        if checkpoint.get("velocity_caps") is not None and hasattr(problem, "set_velocity_caps"):
            problem.set_velocity_caps(checkpoint["velocity_caps"])
        run.x0 = np.asarray(checkpoint["x0"], dtype=float)
        run._nominal_left = int(checkpoint["nominal_left"])
        run._read_out_sigma = checkpoint.get("read_out_sigma")
        run.log = [dict(e) for e in checkpoint["log"]]
        run._replay = [
            dict(e) for e in run.log if not (e.get("nominal") or e.get("backoff") or e.get("refine"))
        ]
        refine = checkpoint["refine"]
        run._refine_x = None if refine["x"] is None else np.asarray(refine["x"], dtype=float)
        run._refine_left = int(refine["left"])
        ran = refine.get("ran")  # (absent in checkpoints before it existed)
        run._refine_ran = None if ran is None else np.asarray(ran, dtype=float)
        run._backoff = (
            None if checkpoint["backoff"] is None else np.asarray(checkpoint["backoff"], dtype=float)
        )
        run._start_point = (
            None if checkpoint["start"] is None else np.asarray(checkpoint["start"], dtype=float)
        )
        run.modifier.restore(checkpoint["modifier"])
        run.noise = NoiseEstimate.from_dict(checkpoint["noise"])
        run.waits.restore(checkpoint["waits"])
        # (absent in checkpoints before it existed: nothing learnt of the holds)
        problem.hold_rates.restore(checkpoint.get("hold_rates"))
        run._provisional = [[int(i), dict(p)] for i, p in checkpoint.get("provisional", [])]
        run._nominal_extended = int(checkpoint.get("nominal_extended", 0))
        run.times = {k: list(v) for k, v in checkpoint["times"].items()}
        run._det_times = {k: list(v) for k, v in checkpoint["det_times"].items()}
        run._events_at = {k: list(v) for k, v in checkpoint["events_at"].items()}
        run._joint_groups = {k: list(v) for k, v in checkpoint.get("joint_groups", {}).items()}
        run.event_extra = np.asarray(checkpoint["event_extra"], dtype=float)
        run._candidates = {k: dict(v) for k, v in checkpoint["candidates"].items()}
        run.event_log = list(checkpoint["event_log"])
        # (absent in checkpoints before they existed: a safe nominal, nothing ratcheted)
        run._nominal_unsafe = bool(checkpoint.get("nominal_unsafe", False))
        after = checkpoint.get("after_infeasible_at")
        run._after_infeasible_at = None if after is None else int(after)
        if checkpoint.get("fallback") is not None:
            run._fallback = CycleCommand.model_validate(checkpoint["fallback"])
        run._ratcheted = {(str(k), int(i)) for k, i in checkpoint.get("ratcheted", [])}

        def truth(d):
            return None if d is None else TrueThermalState(**{k: np.asarray(v) for k, v in d.items()})

        best = checkpoint["best"]
        run.best_x = None if best["x"] is None else np.asarray(best["x"], dtype=float)
        run.best_key, run.best_cycle = best["key"], int(best["cycle"])
        run.best_det_s = math.inf if best["det_s"] is None else float(best["det_s"])
        run.best_at_cycle = best["at_cycle"]
        run.best_f = math.inf if best["f"] is None else float(best["f"])
        run.best_truth, run.best_band = truth(best["truth"]), best["band"]
        run.best_command = None if best["command"] is None else CycleCommand.model_validate(best["command"])
        nominal = checkpoint["nominal"]
        run.nominal_det_s, run.nominal_truth = nominal["det_s"], truth(nominal["truth"])
        run._nominal_f = math.inf if nominal.get("f") is None else float(nominal["f"])
        if nominal.get("band") is not None:
            run._nominal_band = nominal["band"]
        run.last_truth = truth(checkpoint.get("last_truth"))
        k = checkpoint["counters"]
        run.cycle, run.violations, run.screened = k["cycle"], k["violations"], k["screened"]
        run.limit_events = k["limit_events"]
        run.reports = [CycleReport.from_dict(r) for r in checkpoint["reports"]]
        run._refresh_allowance()
        if run._nominal_left == 0:
            run.lower, run.upper = problem.bounds()
        if checkpoint.get("search") is not None:
            run._start_bridge(checkpoint["search"])
        stopped = checkpoint.get("stopped")
        if stopped is not None:
            run.status, run.stop_reason = OptimisationStatus(stopped["status"]), stopped["reason"]
            status = stopped["stop_status"]
            run.stop_status = None if status is None else OptimisationStatus(status)
            run._finished = True
            if run._bridge is not None:
                run._bridge.close()
        return run
