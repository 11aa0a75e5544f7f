"""The phases before the solver runs: the task's own settings, the model-based start, a warm
start's back-off (report §3.3's start, with modifier adaptation).

Split from :mod:`.run` along its seam, as a mixin of :class:`~.run.CellOptimisation` (one class,
three files: the loop in :mod:`.run`, its checkpoints in :mod:`.checkpoints`):

1. **nominal** — the task's own settings, ``noise_repeats`` times: the nominal cycle time and
   the scatter of every measured constraint, hence the noise allowances (:mod:`.noise`); for
   the two-level scheme, each motion's spline keeps free the torque its nominal cycle showed
   the planner's model to miss.
2. **start** — the corrected model's optimum, re-solved at each point run with that point's
   offset (:mod:`.modifier`); or, for a warm start without the model, a back-off towards safety.
"""

from __future__ import annotations

import numpy as np

from ..cell import CycleCommand
from ..cell.protocol import MAX_LIMIT_MARGIN
from .modifier import ModifierAdaptation
from .results import CycleReport

__all__ = ["StartPhases"]


class StartPhases:
    """The start half of :class:`~.run.CellOptimisation` (a mixin: its state lives there)."""

    def _nominal_cycle(self) -> CycleReport:
        """The task as its file says (the maker's descriptors): nominal t_c and the noise."""
        nominal = CycleCommand.nominal()
        run = self._execute(nominal)
        self._nominal_left -= 1
        if run["events"]:
            # The task's own settings pass a limit: never again (no more repeats, and a screened
            # cycle runs the slowest settings instead, until a point is kept).
            self._nominal_left = 0
            self._nominal_unsafe = True
            self._fallback = self.problem.slowest_command()
        self.log.append({"nominal": True, "f": run["f"], "c": run["c"].tolist()})
        report = self._report(self.nominal_x, "candidate", run, run["f"], run["c"], False, "nominal")
        if self._nominal_left == 0 and self._still_provisional() and not self._nominal_unsafe:
            if self._nominal_extended < self.config.noise_repeats:
                # A PLC wait drew zero ticks in every repeat so far: its hold (and a part carried
                # only there) is unmeasured; one more repeat, until it lasts a tick.
                self._nominal_left, self._nominal_extended = 1, self._nominal_extended + 1
        if self._nominal_left == 0:
            rejudged = self._rejudge_provisional()
            self._relearn_without_outliers(force=rejudged)
            self._end_of_nominal()
        return report

    def _still_provisional(self) -> bool:
        """Some nominal repeat waits for a hold no cycle has measured yet."""
        return any(self.problem.thermal_from_provisional(p) is None for _, p in self._provisional)

    def _rejudge_provisional(self) -> bool:
        """The nominal repeats that drew a PLC wait as zero ticks before its hold was measured,
        their thermal rows judged again with the hold as the later repeats measured it
        (:mod:`.wait_holds`); True if any was. Those still unmeasured keep the planner's gravity."""
        key, n_th, done = self.nominal_key, self.problem.thermal.n_points, False
        for index, parts in self._provisional:
            thermal = self.problem.thermal_from_provisional(parts)
            if thermal is None:
                continue
            row = np.asarray(self.noise.groups[key][index], dtype=float)
            row[:n_th] = thermal
            self.noise.replace(key, index, row)
            done = True
        self._provisional = []
        if done:
            self._refresh_allowance()
            self._rescan()
        return done

    def _relearn_without_outliers(self, force: bool = False) -> None:
        """The modifier learnt during the nominal repeats (a running mean of every cycle), again
        from the repeats the noise estimate did not leave out (:mod:`.noise`): one cycle that read
        ×4.5 its torques would otherwise put a factor of ~2 on every prediction. Not after a limit
        event there (the event's floors stand; the task's own settings are then never run again)."""
        key = self.nominal_key
        clean = self.noise.clean_rows(key)
        if (clean.all() and not force) or not clean.any() or any(self._events_at.get(key, [])):
            return
        problem = self.problem
        pred = problem.predict_command(CycleCommand.nominal())
        group = np.asarray(self.noise.groups[key], dtype=float)
        joint = self._joint_groups.get(key) or []
        self.modifier = ModifierAdaptation(problem.n_constraints, self.modifier.ratio)
        for row in np.flatnonzero(clean):
            measured_joint = np.asarray(joint[row], dtype=float) if row < len(joint) else None
            self.modifier.update(
                pred.cycle_time_s,
                pred.constraints,
                self._nominal_f,
                group[row],
                False,
                pred.joint_ratios if measured_joint is not None else None,
                measured_joint,
            )

    def _end_of_nominal(self) -> None:
        """Allowances from the repeats; the two-level splines' margins; the start."""
        problem, cfg = self.problem, self.config
        self._refresh_allowance()
        self.nominal_det_s = float(np.mean(self._det_times[self.nominal_key]))
        self._adapt_limit_margins()
        if getattr(problem, "nominal_is_task_settings", False) and self.nominal_key not in self._candidates:
            point, lower, upper = self._nominal_band
            self._candidates[self.nominal_key] = {
                "x": self.nominal_x.tolist(),
                "command": CycleCommand.nominal().model_dump(mode="json"),
                "det": float(np.min(self._det_times[self.nominal_key])),
                "f": self._nominal_f,
                "cycle": 0,
                "band": [point, lower, upper],
            }
            self._rescan()
        if self._x0_raw is not None and not cfg.model_start:
            self._backoff = self._x0_raw.copy()
        elif cfg.model_start:
            self._refine_left = cfg.start_refinements + 1
        else:
            self._start_point = self.x0.copy()
            self._anchor_at_best()

    def _adapt_limit_margins(self, extra: np.ndarray | None = None) -> None:
        """Before the solver starts: each motion's spline keeps free the share of its limits
        the planner's model misses there (the learnt factor k: (1 − margin)·k ≤ 1 − 2·allowance:
        the allowance is re-estimated as repeats accumulate, and a limit-bound spline must stay
        inside the screen's judgement of it), and the bounds, start and safe point follow.
        ``extra`` (n_constraints,): more room to keep (the first start's caution). The uniform
        factor's vel caps are set here once, at the end of the nominal repeats
        (:meth:`~.factor_search.UniformFactor.velocity_room`).
        Frozen once the solver runs (it needs one problem)."""
        problem = self.problem
        if hasattr(problem, "set_limit_margins"):
            a, k = 2.0 * problem.noise_allowance(), self.modifier.effective_scale()
            if extra is not None:
                a = a + extra
            tq, vl = problem.torque_slice, problem.velocity_slice
            need = np.maximum(1.0 - (1.0 - a[tq]) / k[tq], 1.0 - (1.0 - a[vl]) / k[vl])
            problem.set_limit_margins(np.clip(need, 1e-3, MAX_LIMIT_MARGIN))
            self.nominal_x = problem.nominal()
        if hasattr(problem, "set_velocity_caps") and problem.velocity_caps is None:
            # The uniform factor's vel caps, once, from the nominal repeats (before any other
            # command runs): the allowance and the velocity read-out's bias measured there.
            problem.set_velocity_caps(
                problem.velocity_room(self._velocity_read_out_bias(), self._velocity_read_out_floor())
            )
        self.lower, self.upper = problem.bounds()
        self.x0 = np.clip(self.nominal_x if self._x0_raw is None else self._x0_raw, self.lower, self.upper)
        if self._refine_x is not None:
            self._refine_x = np.clip(self._refine_x, self.lower, self.upper)

    def _velocity_read_out_bias(self) -> np.ndarray:
        """(N,) how far each motion's measured velocity constraint read over the model's at the
        nominal repeats (mean, ≥ 0; shares of the limit): the noise on the largest sample, which
        the velocity model (the commanded profile, exact) does not have."""
        problem = self.problem
        vl = problem.velocity_slice
        group = self.noise.groups.get(self.nominal_key)
        pred = problem.predict_command(CycleCommand.nominal())
        if not group or not pred.plannable:
            return np.zeros(vl.stop - vl.start)
        measured = self.noise.mean(self.nominal_key)[vl]  # (without an outlier repeat: .noise)
        return np.maximum(measured - pred.constraints[vl], 0.0)

    def _velocity_read_out_floor(self) -> np.ndarray | None:
        """(N,) z·σ/v_max of each motion's fastest joint at the nominal (shares of its limit): the
        allowance a velocity reading needs at least, σ the read-out noise the nominal's own
        samples measured (:func:`~.measured.velocity_read_out_sigma`)."""
        problem = self.problem
        pred = problem.predict_command(CycleCommand.nominal())
        if self._read_out_sigma is None or not pred.plannable or pred.joint_ratios is None:
            return None
        n = len(problem.motions)  # (joint_ratios: the N torque rows, then the N velocity rows)
        fastest = np.argmax(np.asarray(pred.joint_ratios, dtype=float)[n : 2 * n], axis=1)
        share = np.asarray(self._read_out_sigma, dtype=float) / problem.planner.robot.velocity_limit
        return self.noise.z * share[fastest]

    def _refinement_cycle(self) -> CycleReport:
        """Run the current start candidate, learn the offset there, re-solve the corrected model."""
        problem = self.problem
        allowance = problem.noise_allowance()
        if self._refine_x is None:
            # The first start: the modifier is still the nominal cycle's, measured far from
            # here; it may change by half as much again, so the start keeps that much more
            # room (for the two-level splines, in their limit margins too).
            mod = self.modifier
            extra = np.where(mod.ratio, 0.5 * np.abs(mod.effective_scale() - 1.0), np.abs(mod.bias_c))
            self._adapt_limit_margins(extra)
            margin = allowance + extra
            self._refine_x = self.modifier.solve(problem, self.x0, margin, 30 * self.x0.size + 60)
            if self._screened(self._refine_x):
                # No model point that far inside (a warm start far from this task's optimum):
                # the allowance alone, from the best point kept (the task's own settings for bzb).
                x_from = self.best_x if self.best_x is not None else self.x0
                self._refine_x = self.modifier.solve(problem, x_from, allowance, 30 * self.x0.size + 60)
        x = self._refine_x
        if self._screened(x):
            # The corrected model's start is a command the controller cannot plan, or one it
            # predicts over a limit (no point inside them all): the solver starts from the best
            # point kept instead (or the last start that ran, the nearest to the optimum
            # measured), and its own candidates are screened the same way.
            self._refine_left, self._refine_x = 0, None
            fallback = self._refine_ran if self._refine_ran is not None else self.x0
            self._start_point = (self.best_x if self.best_x is not None else fallback).copy()
            self._anchor_at_best()
            return self.step()
        command = problem.command(x)
        run = self._execute(command, local=True)
        kept = self._offer_best(x, command, run)
        self._refine_ran = x.copy()
        self._refine_left -= 1
        self._adapt_limit_margins()
        nxt = (
            self.modifier.solve(problem, x, problem.noise_allowance(), 10 * self.x0.size + 20)
            if self._refine_left > 0
            else x
        )
        span = self.upper - self.lower
        if self._refine_left <= 0 or (kept and np.max(np.abs(nxt - x) / span) < 1e-3):
            # Settled (or out of cycles): the solver starts from the best feasible point run.
            self._refine_left = 0
            self._start_point = (self.best_x if self.best_x is not None else nxt).copy()
            self._anchor_at_best()
        self._refine_x = nxt
        self.log.append({"refine": True, "x": x.tolist(), "f": run["f"], "c": run["c"].tolist()})
        return self._report(x, "candidate", run, run["f"], run["c"], False, "start")

    def _backoff_cycle(self) -> CycleReport:
        """Run the warm-start candidate; if it measures infeasible, move it 30 % towards safety."""
        x = np.clip(self._backoff, self.lower, self.upper)
        command = self.problem.command(x)
        run = self._execute(command)
        if self._offer_best(x, command, run):
            self._start_point = x.copy()
            self._backoff = None
            self._anchor_at_best()
        else:
            safe = self.problem.safe_point()
            self._backoff = safe + 0.7 * (x - safe)
        self.log.append({"backoff": True, "x": x.tolist(), "f": run["f"], "c": run["c"].tolist()})
        return self._report(x, "candidate", run, run["f"], run["c"], False, "backoff")
