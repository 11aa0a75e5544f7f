"""An optimisation with the cell in the loop, stepped one cycle at a time (report §3.3, Table 1).

:class:`CellOptimisation` is the cycle loop: it runs the penalty method of :mod:`.driver`
(through the ask/tell :class:`~.bridge.SolverBridge`) on a :class:`CellProblem` against a
:class:`~thermopt_core.cell.Cell`. Each :meth:`~CellOptimisation.step` executes exactly one
cycle and returns its :class:`CycleReport`, so the caller (a CLI loop, a service worker) owns
the pace and can cancel between cycles. The phases:

1. **nominal** — the task's own settings, repeated: the nominal cycle time and the noise;
2. **start** — the corrected model's optimum, re-solved at each point run, or a warm start's
   back-off (phases 1 and 2 are :mod:`.start_phases`; the reports and the result are
   :mod:`.reporting`, the checkpoints :mod:`.checkpoints`: mixins of this one class);
3. **solver** — NEWUOA (or another) on the merit; a **safety screen** refuses candidates the
   corrected model predicts over a limit (the cell runs the best feasible settings instead).

Every limit (thermal points at the problem's confidence, each motion's peak torque and joint
velocity) is a measured constraint; a cycle over one, or with a limit event of the controller,
is a violation, and never the answer. After a limit event in a motion, that motion's allowance
grows by what the measurement under-read, so the screen does not let it happen again.

**Checkpoints** carry the log of every answer the solver received; :meth:`resume` replays it
into a fresh solver, checks that it asks for the same points bit for bit, and continues live:
a resumed run is bit-identical to one never interrupted.
"""

from __future__ import annotations

import hashlib
import math
from typing import Any

import numpy as np

from ..cell import Cell, CycleCommand, CycleMeasurement, TrueThermalState
from ..errors import InvalidInput
from .bridge import ReplayMismatch, SolverBridge, SolverFinished
from .checkpoints import RunCheckpoints
from .confidence_cost import LEVELS as COST_LEVELS
from .driver import InnerSolverSettings
from .expected import ExpectedWaits, deterministic_time_s
from .factor_search import FactorSearch
from .limit_events import event_joint, event_motion
from .measured import velocity_read_out_sigma
from .modifier import ModifierAdaptation
from .noise import NoiseEstimate
from .payload import PayloadIdentification
from .penalties import ConstraintStrategy, make_strategy
from .problems import CellProblem
from .reporting import RunReporting
from .results import CycleReport, OptimisationConfig, OptimisationResult, OptimisationStatus
from .start_phases import StartPhases

__all__ = ["OptimisationConfig", "CycleReport", "OptimisationResult", "CellOptimisation", "ReplayMismatch"]

# Measured constraints carry noise: stopping tolerances below it and unbounded σ growth chase it.
_CELL_PENALTY_DEFAULTS: dict[str, dict[str, Any]] = {
    "augmented-lagrangian": {"tol": 3e-3, "sigma_max": 1e6},
    "quadratic": {"tol": 3e-3, "sigma_max": 1e6},
    "exact-l1": {"tol": 3e-3},
    "exponential": {"tol": 3e-3},
}


def command_key(command: CycleCommand) -> str:
    """A short stable name of a command (the groups of repeated cycles)."""
    return hashlib.sha1(command.model_dump_json().encode()).hexdigest()[:16]


class CellOptimisation(StartPhases, RunReporting, RunCheckpoints):
    """An optimisation of ``problem`` on ``cell``, one cycle per :meth:`step`."""

    def __init__(
        self,
        cell: Cell,
        problem: CellProblem,
        config: OptimisationConfig | None = None,
        x0: np.ndarray | None = None,
    ) -> None:
        self.cell = cell
        self.problem = problem
        self.config = cfg = config or OptimisationConfig()
        self.nominal_x = problem.nominal()
        self.warm = x0 is not None
        self._x0_raw = None if x0 is None else np.asarray(x0, dtype=float).copy()
        self.x0 = np.asarray(self.nominal_x if x0 is None else x0, dtype=float)
        self.strategy: ConstraintStrategy = make_strategy(
            cfg.penalty,
            problem.n_constraints,
            **({**_CELL_PENALTY_DEFAULTS.get(cfg.penalty, {}), **cfg.penalty_options}),
        )
        self.log: list[dict[str, Any]] = []  # one entry per cycle; solver answers are replayed
        self.reports: list[CycleReport] = []
        self.cycle = 0
        self.best_x: np.ndarray | None = None
        self.best_key: str | None = None
        self.best_command: CycleCommand | None = None  # (a two-level x maps to it with the margins then)
        self.best_at_cycle: int | None = None
        self._candidates: dict[str, dict[str, Any]] = {}  # every executed candidate, by command
        self.best_f = math.inf  # the solver's objective at the best point
        self._nominal_f = math.inf
        self.best_det_s: float = math.inf  # deterministic part of the best cycle (no waits)
        self.best_cycle = 0
        self.best_truth: TrueThermalState | None = None
        self.best_band: list[list[float]] | None = None  # point, lower, upper at the best (°C)
        self.violations = 0
        self.limit_events = 0
        self.event_log: list[str] = []
        self.screened = 0
        self.nominal_key = command_key(CycleCommand.nominal())
        self.nominal_det_s: float | None = None
        self.nominal_truth: TrueThermalState | None = None
        self.last_truth: TrueThermalState | None = None
        self.stop_reason = ""
        self.status = OptimisationStatus.RUNNING
        ratio = np.zeros(problem.n_constraints, dtype=bool)
        ratio[problem.torque_slice] = ratio[problem.velocity_slice] = True
        self.modifier = ModifierAdaptation(problem.n_constraints, ratio)
        self.noise = NoiseEstimate()
        # The task's parts, identified from the nominal cycles' torques (a wrong declaration).
        self.payloads = PayloadIdentification(problem.task, problem.planner, problem.motions)
        self.waits = ExpectedWaits(problem.task)
        self.times: dict[str, list[float]] = {}  # measured t_c of each command run
        self._det_times: dict[str, list[float]] = {}  # and the deterministic part (no waits)
        self._events_at: dict[str, list[bool]] = {}  # and whether it had a limit event
        self._joint_groups: dict[str, list[list[list[float]]]] = {}  # and its per-joint limit ratios
        self._nominal_band: list[list[float]] | None = None
        self.event_extra = np.zeros(problem.n_constraints)  # allowance learnt from limit events
        # What a screened cycle runs before any feasible one: the task's own settings, which the
        # nominal phase ran (a model's "safe" point is not safe until measured).
        self._fallback = CycleCommand.nominal()
        self._nominal_left = cfg.noise_repeats
        # (n,) rad/s, the largest velocity read-out noise the nominal repeats measured
        self._read_out_sigma: list[float] | None = None
        self._nominal_unsafe = False  # the task's own settings had a limit event
        # Nominal repeats whose thermal rows wait for a hold to be measured (:mod:`.wait_holds`):
        # [index in the nominal's group, CellProblem.provisional_thermal], and the repeats added
        # for them.
        self._provisional: list[list] = []
        self._nominal_extended = 0
        # The cycle at which this run continued from an earlier stage that found nothing feasible.
        self._after_infeasible_at: int | None = None
        self._ratcheted: set[tuple[str, int]] = set()  # (command, constraint) pairs an event taught
        self.stop_status: OptimisationStatus | None = None  # why it stopped, before "infeasible"
        self._backoff: np.ndarray | None = None
        self._start_point: np.ndarray | None = None
        self._refine_x: np.ndarray | None = None
        self._refine_ran: np.ndarray | None = None  # the last start point run
        self._refine_left = 0
        self._bridge: SolverBridge | FactorSearch | None = None
        self._replay: list[dict[str, Any]] = []
        self._finished = False
        # (best key, cycle) and the confidence cost stated there (:meth:`_stated_confidence_cost`)
        self._confidence_cost_cache: tuple[tuple[str, int], dict[str, Any] | None] | None = None

    # ----- the phases ------------------------------------------------------------------------
    def step(self) -> CycleReport | None:
        """Run one cycle; ``None`` once the run has stopped (see :attr:`stop_reason`)."""
        if self._finished:
            return None
        cfg = self.config
        if self._nominal_left > 0:
            return self._nominal_cycle()
        if self.cycle >= cfg.max_cycles:
            return self._finish(OptimisationStatus.BUDGET, f"cycle budget of {cfg.max_cycles} used")
        if self._backoff is not None:
            return self._backoff_cycle()
        if self._refine_left > 0:
            return self._refinement_cycle()
        return self._solver_cycle()

    def continue_from(self, other: CellOptimisation, x_best: np.ndarray | None = None) -> None:
        """Start where ``other`` (an earlier run on the same cell, task and constraints) ended:
        its cycles count, its noise repeats, waits, modifier, limit events and nominal figures
        stand, so no nominal cycle is repeated. ``x_best``: other's answer in this problem's
        parameters (a warm start, and the best point to beat), when it has one."""
        if other.problem.constraint_names != self.problem.constraint_names:
            raise InvalidInput("continue_from: the runs measure different constraints")
        self.cycle = other.cycle
        self.reports = list(other.reports)
        self.noise = NoiseEstimate.from_dict(other.noise.to_dict())
        self.waits.restore(other.waits.state())
        self.problem.hold_rates.restore(other.problem.hold_rates.state())
        self.times = {k: list(v) for k, v in other.times.items()}
        self._det_times = {k: list(v) for k, v in other._det_times.items()}
        self._events_at = {k: list(v) for k, v in other._events_at.items()}
        self._joint_groups = {k: list(v) for k, v in other._joint_groups.items()}
        self.event_extra = other.event_extra.copy()
        self.event_log = list(other.event_log)
        self.violations, self.limit_events = other.violations, other.limit_events
        self.nominal_det_s, self.nominal_truth = other.nominal_det_s, other.nominal_truth
        self._nominal_f = other._nominal_f
        self._nominal_band = other._nominal_band
        self.modifier.restore(other.modifier.state())
        self.last_truth = other.last_truth
        self._ratcheted = set(other._ratcheted)
        self.payloads.restore(other.payloads.state())
        self.problem.set_part_masses(other.problem.part_masses)
        if other.status is OptimisationStatus.INFEASIBLE:
            self._after_infeasible_at = other.cycle
        if other._nominal_unsafe:
            # A refused candidate runs the other run's kept answer (inside every limit), not the
            # task's own settings, which passed one.
            self._nominal_unsafe = True
            self._fallback = other.best_command if other.best_command is not None else other._fallback
        elif other.best_command is not None:
            # Until this run has a feasible answer of its own, a refused candidate runs the other
            # run's (measured inside every limit, and faster): the cell keeps producing at the
            # best rate known, not the task's own slower settings.
            self._fallback = other.best_command
        if x_best is not None:
            self._x0_raw = np.asarray(x_best, dtype=float).copy()
        self._nominal_left = 0
        self._end_of_nominal()
        if x_best is not None and other.best_key is not None:
            rec = dict(other._candidates[other.best_key])
            self._candidates[other.best_key] = rec | {"x": np.asarray(x_best, dtype=float).tolist()}
            self._rescan()

    def _solver_cycle(self) -> CycleReport | None:
        cfg, problem = self.config, self.problem
        if self._bridge is None:
            self._start_bridge()
        window = 60 if cfg.stagnation_cycles is None else cfg.stagnation_cycles
        design = 2 * self.x0.size + 1
        if (
            self.best_x is not None
            and self.cycle > design
            and self.cycle - max(self.best_cycle, design) >= window
        ):
            return self._finish(
                OptimisationStatus.CONVERGED,
                f"stagnation: no gain above {cfg.stagnation_tol_s} s in {window} cycles",
            )
        if (
            self.best_x is None
            and self.screened >= window
            and self._fallback not in (CycleCommand.nominal(), problem.slowest_command())
        ):
            # A later stage none of whose candidates the screen let run (a two-level range that
            # starts at the nominal's heat on a task whose nominal is too hot): the earlier
            # stage's answer, which every refused cycle ran, stands.
            return self._finish(
                OptimisationStatus.CONVERGED,
                f"{self.screened} candidates refused by the screen and none kept: the earlier "
                "stage's answer stands",
            )
        if (
            self.best_x is None
            and self._after_infeasible_at is not None
            and self.cycle - self._after_infeasible_at >= window
        ):
            # The earlier stage found nothing inside every limit and neither did this one in a
            # stagnation window: a review's two-level stage ran all 200 cycles over T_max after
            # the uniform stage had stopped infeasible at 6.
            return self._finish(
                OptimisationStatus.INFEASIBLE,
                f"no feasible cycle in the {window} cycles after the earlier stage found none",
            )
        if isinstance(self._bridge, FactorSearch):
            # The largest factor still kept can fall back (a repeat raised the allowance): the
            # bracket follows. Not the best point's: on a tie of the (4 ms) cycle times that is
            # a smaller factor, and the bracket re-opened below a factor just kept asked the
            # same midpoint again until the stagnation stop (a hostile review: 58 cycles).
            kept = [float(rec["x"][0]) for key, rec in self._candidates.items() if self._kept(key)]
            self._bridge.sync(max(kept) if kept else None)
        try:
            x = self._bridge.ask()
        except SolverFinished as done:
            self._finished = True  # (set again by _finish)
            status = OptimisationStatus.CONVERGED
            return self._finish(status, str(done))
        except BaseException:
            self._finished = True
            raise
        # A factor measured inside and run again to confirm it: its measurement judges it.
        confirming = isinstance(self._bridge, FactorSearch) and self._bridge.confirming
        screened = False if confirming else self._screened(x)
        if screened:
            # The cell keeps producing with the best feasible settings known (or the safe ones).
            command = self.best_command if self.best_command is not None else self._fallback
            if self.best_command is None and self._nominal_unsafe and self._over_a_hard_limit(command):
                # Holding the part passes a peak at any speed (the identified mass says so): the
                # slowest settings would only repeat the nominal's event.
                return self._finish(
                    OptimisationStatus.INFEASIBLE,
                    "the task's own settings passed a limit and the corrected model puts the slowest "
                    "ones over a hard limit too: nothing was run inside every limit",
                )
        else:
            command = problem.command(x)
        run = self._execute(command, learn=False)
        over = bool(run["events"]) or bool(np.max(run["c"]) > 0)
        if screened and over and self.best_command is None and self._nominal_unsafe:
            # Even the settings run in place of a refused candidate pass (or measure over) a
            # limit: nothing here is safe to run; stop rather than repeat it.
            self.log.append({"x": x.tolist(), "f": run["f"], "c": run["c"].tolist(), "screened": True})
            report = self._report(x, "incumbent", run, run["f"], run["c"], True, "solver")
            self._finish(
                OptimisationStatus.INFEASIBLE,
                "the task's own settings and the slowest ones both passed a limit: nothing was run "
                "inside every limit",
            )
            return report
        kept = False
        # The solver is told each constraint with its noise allowance, the way the screen and
        # the kept test judge it: otherwise it settles on a boundary the screen never lets run.
        allowance = problem.noise_allowance()
        if screened:
            self.screened += 1
            f_answer, c_answer = self.modifier.corrected(problem, x)
            c_answer = c_answer + allowance
        else:
            f_answer, c_answer = run["f"], run["c"] + allowance
            kept = self._offer_best(x, command, run)
            if not kept:
                # Over a limit (or its allowance) where the corrected model said inside: the
                # offset there is at least what this cycle measured, until the next best point.
                pred = problem.predict_command(command)
                _, corrected = self.modifier.correct(pred)
                over = run["c"] + problem.noise_allowance() > 0
                for i in np.flatnonzero(over & (corrected < run["c"])):
                    self.modifier.raise_to(
                        int(i),
                        float(pred.constraints[i]),
                        float(run["c"][i]),
                        pred.joint_ratios,
                        run["joint"],
                    )
        if screened or kept:
            self._anchor_at_best()
            for e in run["events"]:
                # A limit the measurement under-read: the solver is told it was passed.
                k = event_motion(e, run["m"])
                if k is not None:
                    sl = problem.velocity_slice if "velocity" in e else problem.torque_slice
                    i = sl.start + k
                    c_answer[i] = max(c_answer[i], allowance[i])  # (c_answer holds the allowance)
        self.log.append(
            {
                "x": x.tolist(),
                "f": float(f_answer),
                "c": np.asarray(c_answer).tolist(),
                "screened": screened,
                "kept": kept,
            }
        )
        report = self._report(
            x, "incumbent" if screened else "candidate", run, f_answer, c_answer, screened, "solver"
        )
        if isinstance(self._bridge, FactorSearch):
            inside = not screened and not any(self._events_at.get(run["key"], [True]))
            inside = inside and bool(np.all(self.noise.mean(run["key"]) <= 0))
            self._bridge.tell(float(f_answer), np.asarray(c_answer, dtype=float), kept, screened, inside)
        else:
            self._bridge.tell(float(f_answer), np.asarray(c_answer, dtype=float), kept, screened)
        return report

    def _over_a_hard_limit(self, command: CycleCommand) -> bool:
        """Whether the corrected model puts ``command`` over a torque or velocity limit itself (not
        only into its noise allowance): what a limit event there would measure again."""
        problem = self.problem
        pred = problem.predict_command(command)
        if not pred.plannable or self.modifier.n == 0:
            return False
        _, c = self.modifier.correct(pred)
        return bool(max(np.max(c[problem.torque_slice]), np.max(c[problem.velocity_slice])) > 0)

    def _screened(self, x: np.ndarray) -> bool:
        """Whether x must not run: a command the controller cannot plan (screen or not), or
        one the corrected model predicts over a limit by more than the screen's margin."""
        cfg, problem = self.config, self.problem
        pred = problem.predict(x)
        if not pred.plannable:
            return True
        if not (cfg.safety_screen and self.modifier.n > 0):
            return False
        _, c_model = self.modifier.correct(pred)
        return bool(np.max(c_model + self._screen_allowance()) > cfg.screen_margin)

    def _screen_allowance(self) -> np.ndarray:
        """(n_c,) the allowance the screen judges a candidate by: the noise allowance, and for the
        factor search no more than the best kept point has proven per constraint.

        The best point was kept with its repeats (its mean inside by a/√n), so a factor the
        corrected model puts no worse than it in a constraint is as safe there as it is. With one
        cycle's allowance a factor search whose best point sits at a velocity cap (every faster
        factor reads the same velocity) refused every faster factor, and the bracket closed on
        the best (review 18: 9.272 s where 5.39 s is kept on other cell seeds). A factor run so
        is kept only by its own repeats (:data:`~.factor_search.CONFIRM_REPEATS`)."""
        problem = self.problem
        allowance = problem.noise_allowance()
        if getattr(problem, "search", None) != "factor" or self.best_x is None:
            return allowance
        _, c_best = self.modifier.corrected(problem, self.best_x)
        return np.minimum(allowance, np.maximum(self.event_extra, -np.asarray(c_best, dtype=float)))

    def _anchor_at_best(self, modifier: ModifierAdaptation | None = None) -> None:
        """The modifier (the run's own, or ``modifier``) at the best point kept, from the mean of
        every cycle run there."""
        modifier = self.modifier if modifier is None else modifier
        if self.best_command is None or self.best_key not in self.noise.groups:
            return
        pred = self.problem.predict_command(self.best_command)
        # (a cycle the noise estimate leaves out as an outlier is not in the means: :mod:`.noise`)
        c = self.noise.mean(self.best_key)
        joint = self._joint_groups.get(self.best_key)
        measured_joint = None
        if joint:
            joint_a = np.asarray(joint, dtype=float)
            clean = self.noise.clean_rows(self.best_key)
            if clean.size == len(joint_a) and clean.any() and not clean.all():
                joint_a = joint_a[clean]
            measured_joint = np.mean(joint_a, axis=0)
        modifier.anchor(
            pred.cycle_time_s, pred.constraints, self.best_f, c, pred.joint_ratios, measured_joint
        )

    def _start_bridge(self, search_state: dict[str, Any] | None = None) -> None:
        cfg = self.config
        if self._start_point is None:
            self._start_point = self.x0.copy()
        if getattr(self.problem, "search", None) == "factor":
            problem = self.problem

            def margin_of(u: float) -> float:
                _, c = self.modifier.corrected(problem, np.array([u]))
                return float(np.max(c + self._screen_allowance()))

            feasible = None if self.best_x is None else float(self.best_x[0])
            self._bridge = FactorSearch(
                float(self.lower[0]), float(self.upper[0]), feasible, margin_of, state=search_state
            )
            return
        inner = InnerSolverSettings(
            solver=cfg.solver,
            rho_begin=cfg.rho_begin,
            rho_end=cfg.rho_end,
            # Bounded inner runs let the penalty parameters update within a cycle budget.
            max_inner_evals=max(50, 10 * (self.x0.size + 1)),
        )
        self._bridge = SolverBridge(
            self._start_point, self.lower, self.upper, self.strategy, inner, replay=self._replay
        )
        self._replay = []

    # ----- one executed cycle ----------------------------------------------------------------
    def _execute(self, command: CycleCommand, learn: bool = True, local: bool = False) -> dict[str, Any]:
        """Run ``command`` on the cell, measure every constraint, learn the offsets and the noise."""
        problem = self.problem
        m = self.cell.execute(command)
        key = command_key(command)
        if key == self.nominal_key and self._nominal_left > 0:
            # The task's own cycles identify its parts before anything is learnt from them: every
            # prediction (the modifier's, the screen's, the start's) then carries the true mass.
            self.payloads.add(m, problem.command_profiles(command))
            problem.set_part_masses(self.payloads.adopted())
            sigma = velocity_read_out_sigma(m)
            if sigma.size:
                old = sigma if self._read_out_sigma is None else np.asarray(self._read_out_sigma)
                self._read_out_sigma = np.maximum(old, sigma).tolist()
        # (before it is measured: a wait this cycle drew as zero ticks takes the hold's rates from
        # the cycles it lasted, :mod:`.wait_holds`)
        problem.hold_rates.observe(m)
        c, temperature = problem.measured(m, command)
        if key == self.nominal_key and self._nominal_left > 0:
            parts = problem.provisional_thermal(m)
            if parts is not None:
                self._provisional.append([len(self.noise.groups.get(key, [])), parts])
        joint = problem.measured_joint_ratios(m)
        profiles = problem.command_profiles(command)
        det_quantised = deterministic_time_s(m)
        det = deterministic_time_s(m, [p.duration for p in profiles])
        # The solver's objective: the cycle without its random waits, each at its declared mean.
        f = det + float(np.sum(self.waits.declared))
        self.waits.observe(m)
        self.noise.add(key, c, self.cycle)
        self.times.setdefault(key, []).append(m.cycle_time_s)
        self._det_times.setdefault(key, []).append(det_quantised)
        events = list(m.events)
        self._events_at.setdefault(key, []).append(bool(events))
        self._joint_groups.setdefault(key, []).append(joint.tolist())
        if events:
            self.limit_events += 1
            self.event_log.extend(
                f"cycle {self.cycle}: {e}" for e in events[: max(0, 20 - len(self.event_log))]
            )
            self._learn_events(events, m, c, command, joint)
        violation = bool(np.max(c) > 0) or bool(events)
        if violation:
            self.violations += 1
        if learn:
            pred = problem.predict_command(command)
            self.modifier.update(pred.cycle_time_s, pred.constraints, f, c, local, pred.joint_ratios, joint)
        self._refresh_allowance()
        self._rescan()
        if key == self.nominal_key:
            self._nominal_f = f
        if key == self.nominal_key and self.nominal_truth is None:
            self.nominal_truth = self._expected_truth(command, m)
            point, lower, upper = problem.measured_band(m)
            self._nominal_band = [point.tolist(), lower.tolist(), upper.tolist()]
        return {
            "m": m,
            "c": c,
            "temperature": temperature,
            "key": key,
            "f": f,
            "det_s": det_quantised,
            "events": events,
            "violation": violation,
            "joint": joint,
        }

    def _learn_events(
        self,
        events: list[str],
        m: CycleMeasurement,
        c: np.ndarray,
        command: CycleCommand,
        joint: np.ndarray,
    ) -> None:
        """A limit event the measured constraint under-read: that motion's allowance grows by the
        gap, and the modifier's factor there (the motion's, and the joint's the event names) is
        at least the one of a ratio at its limit."""
        problem = self.problem
        pred = problem.predict_command(command)
        key = command_key(command)
        for e in events:
            k = event_motion(e, m)
            if k is None:
                continue
            sl = problem.velocity_slice if "velocity" in e else problem.torque_slice
            i = sl.start + k
            # The measurement said this far inside, and the limit was passed: from now on the
            # motion must measure inside by that much more, and one noise allowance more for
            # each event (a ratchet: a limit-bound motion that keeps touching its limit is
            # pushed off it by the screen instead of repeating).
            gap = max(0.0, -float(c[i]))
            base = max(float(problem.noise_allowance()[i] - self.event_extra[i]), 1e-3)
            if (key, i) not in self._ratcheted:  # a repeat of the same command teaches nothing new
                self._ratcheted.add((key, i))
                self.event_extra[i] = max(self.event_extra[i], gap) + base
            if pred.plannable:
                measured = np.array(joint, dtype=float)
                j = event_joint(e)
                if j is not None and j < measured.shape[1]:
                    row = self.modifier.row_of(i)
                    measured[row, j] = max(measured[row, j], 1.0)
                self.modifier.raise_to(
                    i, float(pred.constraints[i]), max(float(c[i]), 0.0), pred.joint_ratios, measured
                )

    def _refresh_allowance(self) -> None:
        if self.noise.dof >= 1:
            base = self.noise.allowance()
            base = np.where(np.isfinite(base), base, 0.0)
        else:
            base = np.zeros(self.problem.n_constraints)
        self.problem.set_noise_allowance(base + self.event_extra)

    def _expected_truth(self, command: CycleCommand, m: CycleMeasurement | None) -> TrueThermalState | None:
        """The simulator's truth for the setting's expected cycle (waits at their mean), if it has one."""
        fn = getattr(self.cell, "expected_truth", None)
        if fn is None:
            return None if m is None else m.truth
        return fn(command, self.waits.expected_s.tolist())

    def _offer_best(self, x: np.ndarray, command: CycleCommand, run: dict[str, Any]) -> bool:
        """Register an executed candidate and choose the best point again; whether x is kept."""
        if run["key"] not in self._candidates:
            point, lower, upper = self.problem.measured_band(run["m"])
            self._candidates[run["key"]] = {
                "x": np.asarray(x, dtype=float).tolist(),
                "command": command.model_dump(mode="json"),
                "det": run["det_s"],
                "f": run["f"],
                "cycle": self.cycle,
                "band": [point.tolist(), lower.tolist(), upper.tolist()],
                # its thermal rows at the confidence and at the other levels the cost is stated at
                "thermal_rows": np.asarray(run["c"][self.problem.thermal_slice], dtype=float).tolist(),
                "thermal_levels": self.problem.measured_thermal_rows(run["m"], COST_LEVELS),
            }
        self._rescan()
        return self._kept(run["key"])

    def _kept(self, key: str) -> bool:
        """Kept: no limit event in any cycle of that command, and the mean of its n measured
        cycles inside every limit by the noise allowance of a mean, z·σ_up/√n: the true value
        (the plant's stabilised temperature, the arm's true peak torque) is then inside with
        the allowance's confidence, and repeats strengthen the evidence instead of testing
        their luck.

        A cycle the noise estimate left out as an outlier (:mod:`.noise`) is not in the mean, but
        it counts against its command: one that read above the others and not inside the limit
        by the allowance means the command is not kept."""
        if any(self._events_at.get(key, [True])):
            return False
        total = self.problem.noise_allowance()
        if np.any(self.noise.unsafe_outlier(key, total)):
            return False
        c, n = self.noise.mean(key), self.noise.count(key)
        allowance = total - self.event_extra
        return bool(np.all(c + allowance / np.sqrt(np.maximum(n, 1)) + self.event_extra <= 0))

    def _rescan(self) -> None:
        """The best point: the fastest candidate kept under the allowance as it now stands (it
        shrinks as repeats accumulate, and a candidate's repeats refine its mean). A gain above
        ``stagnation_tol_s`` restarts the stagnation count."""
        kept = [(rec["det"], key) for key, rec in self._candidates.items() if self._kept(key)]
        if not kept:
            return
        det, key = min(kept)
        if key == self.best_key:
            return
        rec = self._candidates[key]
        if det < self.best_det_s - self.config.stagnation_tol_s:
            self.best_cycle = self.cycle
        command = CycleCommand.model_validate(rec["command"])
        self.best_x, self.best_det_s, self.best_key = np.asarray(rec["x"], dtype=float), det, key
        self.best_command, self.best_at_cycle, self.best_f = command, rec["cycle"], rec["f"]
        self.best_truth = self._expected_truth(command, None)
        self.best_band = rec["band"]

    def _finish(self, status: OptimisationStatus, reason: str) -> None:
        self.stop_status = status
        if self.best_x is None and status is not OptimisationStatus.CANCELLED:
            status, reason = OptimisationStatus.INFEASIBLE, f"no feasible cycle found ({reason})"
        if status is OptimisationStatus.INFEASIBLE and self._nominal_unsafe:
            reason += "; the task's own settings passed a limit (see events): do not run them as they are"
        self.status, self.stop_reason = status, reason
        self._finished = True
        if self._bridge is not None:
            self._bridge.close()
        return None

    def cancel(self) -> None:
        """Stop before the next cycle; the best feasible settings so far stand."""
        self._finish(OptimisationStatus.CANCELLED, "cancelled")

    # ----- running and results ---------------------------------------------------------------
    def run(self, callback=None) -> OptimisationResult:
        """Step until a stop criterion; ``callback(report)`` after every cycle."""
        while True:
            report = self.step()
            if report is None:
                break
            if callback is not None:
                callback(report)
        return self.result()
