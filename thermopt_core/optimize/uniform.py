"""The integrator's baseline: one derating factor on every descriptor, found on the cell (issue 14).

An integrator who cannot tune 3N descriptors scales them all by one factor f — accel, vel and decel
of every motion at f × their nominal %, each capped at the hardware maxima (and floored at the
tuning's lower bounds) — and looks for the largest f whose cycle stays inside every limit.
:class:`UniformDerating` does that with the cell in the loop, one cycle per :meth:`step`, on the
**measured** constraints of a :class:`~.problems.BangZeroBangTuning` problem (whatever
``problem.measured`` returns: thermal points, peak torques, and any constraint the problem adds),
each inside the problem's ``noise_allowance()``, and with no torque or velocity event in the cycle.

The search keeps a bracket [u_lo, u_hi] of u = ln f: u_lo the largest factor measured feasible,
u_hi the smallest above it measured infeasible. A torque or velocity event makes its cycle
infeasible whatever its constraints measured, and tightens the motion's constraints to what that
cycle measured minus twice the allowance (:meth:`UniformDerating._event_shift`), so the search does
not walk back to the event. Each new factor is a root of the planner's model corrected by
the offsets measured at the bracket's ends (interpolated in u: modifier adaptation in one dimension),
kept inside the bracket away from its ends, and plain bisection when the model gives no sign change
or the bracket did not halve in two steps. The first step, with only the nominal cycle's offset,
aims ``first_step_margin`` further inside. The answer is u_lo's settings; the run stops once the
bracket is narrower than ``rel_tol`` in f, at the hardware maxima, or at the cycle budget.

Its driving interface is :class:`~.run.CellOptimisation`'s (``step``, ``run``, ``result``,
``checkpoint``, ``resume``, ``cancel``), so the CLI and the service worker run it unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import brentq

from ..cell import Cell, CycleCommand, CycleMeasurement, TrueThermalState
from ..cell.task import PlcWait, Task
from .problems import BangZeroBangTuning, CellProblem
from .run import CycleReport, OptimisationResult

__all__ = ["UniformConfig", "UniformDerating", "expected_cycle_time_s", "factor_point"]


@dataclass(frozen=True)
class UniformConfig:
    """Budget and tolerances of the one-factor search."""

    max_cycles: int = 12  # the nominal cycle included
    rel_tol: float = 0.005  # stop when f_hi / f_lo − 1 is below this
    # The first factor aims this much further inside every (normalised) limit: the offset learnt
    # on the slow nominal cycle is not yet the offset of a fast one (an undeclared part's inertia).
    first_step_margin: float = 0.05

    def __post_init__(self) -> None:
        if self.max_cycles < 2:
            raise ValueError(f"max_cycles: must be >= 2 (the nominal and one factor), got {self.max_cycles}")
        if not 0 < self.rel_tol < 1:
            raise ValueError(f"rel_tol: must be in (0, 1), got {self.rel_tol}")
        if not 0 <= self.first_step_margin < 1:
            raise ValueError(f"first_step_margin: must be in [0, 1), got {self.first_step_margin}")

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def factor_point(nominal: np.ndarray, lower: np.ndarray, upper: np.ndarray, f: float) -> np.ndarray:
    """The descriptors (3N,) of factor f: f × nominal, clipped to [lower, upper] (% of nominal limits)."""
    return np.clip(np.asarray(nominal, dtype=float) * f, lower, upper)


def expected_cycle_time_s(task: Task, m: CycleMeasurement) -> float:
    """The cycle time of m's settings with every PLC wait at its expected value E[max(min_s, X)]
    instead of the duration drawn this cycle (s); the measured t_c if m has no segment timing."""
    waits = [w for w in task.cycle if isinstance(w, PlcWait)]
    drawn = [seg for seg in m.segments if seg.kind == "plc_wait"]
    if not waits or len(drawn) != len(waits):
        return float(m.cycle_time_s)
    return float(
        m.cycle_time_s + sum(w.expected_s - (s.end_s - s.start_s) for w, s in zip(waits, drawn, strict=True))
    )


class UniformDerating:
    """The one-factor derating of ``problem``'s nominal descriptors on ``cell``, one cycle per step."""

    def __init__(self, cell: Cell, problem: CellProblem, config: UniformConfig | None = None) -> None:
        if not isinstance(problem, BangZeroBangTuning):
            raise ValueError(
                f"method uniform: scales bang-zero-bang descriptors, not {problem.name!r} parameters"
            )
        self.cell = cell
        self.problem = problem
        self.config = config or UniformConfig()
        self.lower, self.upper = problem.bounds()
        self.nominal_x = problem.nominal()
        ratio_hi = self.upper / self.nominal_x
        ratio_lo = self.lower / self.nominal_x
        # Past u_max every field sits at its hardware maximum; below u_min at its floor.
        self.u_max = float(math.log(np.max(ratio_hi)))
        self.u_min = float(math.log(np.min(ratio_lo)))
        self.log: list[dict[str, Any]] = []  # one entry per executed cycle
        self.reports: list[CycleReport] = []
        self.cycle = 0
        self.lo: int | None = None  # index in the log of the largest factor measured feasible
        self.hi: int | None = None  # … of the smallest factor measured infeasible
        self.best_x: np.ndarray | None = None
        self.best_t = math.inf  # expected cycle time of the best point (s)
        self.best_truth: TrueThermalState | None = None
        self.last_truth: TrueThermalState | None = None
        self.nominal_cycle_time_s: float | None = None
        self.violations = 0
        self.screened = 0  # never: every factor tried runs (the interface's counter)
        self.widths: list[float | None] = []  # bracket width after each cycle (u; None: no bracket yet)
        self.stop_reason = ""
        self._finished = False

    # ----- the model ------------------------------------------------------------------------
    def x_of(self, u: float) -> np.ndarray:
        return factor_point(self.nominal_x, self.lower, self.upper, math.exp(u))

    def _offset(self, u: float) -> np.ndarray:
        """Measured − predicted constraints at u: interpolated between the bracket's ends."""
        ends = [self.log[i] for i in (self.lo, self.hi) if i is not None]
        if len(ends) == 1:
            return np.asarray(ends[0]["offset"])
        a, b = ends
        w = 0.0 if b["u"] == a["u"] else min(max((u - a["u"]) / (b["u"] - a["u"]), 0.0), 1.0)
        return (1 - w) * np.asarray(a["offset"]) + w * np.asarray(b["offset"])

    def _g(self, u: float, margin: float = 0.0) -> float:
        """max over constraints of the corrected prediction + allowance + margin at u (≤ 0: inside)."""
        pred = self.problem.predict(self.x_of(u)).constraints
        allowance = self.problem.noise_allowance() + self._event_shift()
        return float(np.max(pred + self._offset(u) + allowance + margin))

    # ----- what the cycles measured ----------------------------------------------------------
    def _event_constraints(self, events: list[str]) -> set[int]:
        """The constraints an event names: those of its motion (``label: …``) other than the
        thermal points; every non-thermal one when the label matches none."""
        names = self.problem.constraint_names
        out: set[int] = set()
        for event in events:
            label = str(event).split(":", 1)[0].strip()
            hits = [
                k
                for k, n in enumerate(names)
                if not n.startswith("thermal:") and n.split(":", 1)[-1] == label
            ]
            if not hits:
                hits = [k for k, n in enumerate(names) if not n.startswith("thermal:")] or list(
                    range(len(names))
                )
            out.update(hits)
        return out

    def _event_shift(self) -> np.ndarray:
        """How much further inside its allowance each constraint must now measure: a torque or
        velocity event on a cycle where the motion's constraint measured c_e shows that c_e is
        already over the hardware's limit, so later points need c ≤ c_e − 2·allowance (one
        allowance for the noise of c_e, one for the new point's)."""
        allowance = self.problem.noise_allowance()
        shift = np.zeros(allowance.size)
        for e in self.log:
            if e["events"]:
                for k in self._event_constraints(e["events"]):
                    shift[k] = max(shift[k], allowance[k] - e["c"][k])
        return shift

    def _feasible(self, e: dict[str, Any], shift: np.ndarray) -> bool:
        """Kept as an answer: no event, every constraint inside its allowance (and event shift)."""
        return not e["events"] and bool(
            np.all(np.asarray(e["c"]) + self.problem.noise_allowance() + shift <= 0)
        )

    def _rebracket(self) -> None:
        """lo: the largest factor kept; hi: the smallest factor above it not kept (from the log)."""
        shift = self._event_shift()
        kept = [k for k, e in enumerate(self.log) if self._feasible(e, shift)]
        self.lo = max(kept, key=lambda k: self.log[k]["u"]) if kept else None
        u_lo = -math.inf if self.lo is None else self.log[self.lo]["u"]
        above = [k for k, e in enumerate(self.log) if k not in kept and e["u"] > u_lo]
        self.hi = min(above, key=lambda k: self.log[k]["u"]) if above else None
        if self.lo is None:
            self.best_x, self.best_t, self.best_truth = None, math.inf, None
        else:
            e = self.log[self.lo]
            self.best_x, self.best_t = self.x_of(e["u"]), e["expected_cycle_time_s"]
            self.best_truth = _truth_from(e["truth"])

    def _root(self, a: float, b: float, margin: float) -> float | None:
        """The corrected model's boundary in (a, b); None without a sign change."""
        ga, gb = self._g(a, margin), self._g(b, margin)
        if (ga > 0) == (gb > 0):
            return None
        return float(brentq(lambda u: self._g(u, margin), a, b, xtol=1e-4, rtol=1e-6))

    def _next_u(self) -> float | None:
        """The next factor to run (ln f), or None when the search is over (stop_reason set)."""
        tol = math.log1p(self.config.rel_tol)
        margin = self.config.first_step_margin if len(self.log) == 1 else 0.0
        if self.lo is not None and self.hi is None:
            u_lo = self.log[self.lo]["u"]
            if u_lo >= self.u_max - 1e-12:
                self.stop_reason = "every descriptor at its hardware maximum, inside every limit"
                return None
            if self._g(u_lo, margin) > 0:
                margin = 0.0  # the nominal sits within the first step's margin: aim at the limit itself
            if self._g(self.u_max, margin) <= 0:
                return self.u_max
            u = self._root(u_lo, self.u_max, margin)
            if u is None or u - u_lo < tol:
                self.stop_reason = (
                    f"converged: the corrected model puts the limit within {self.config.rel_tol:g} of f"
                )
                return None
            return u
        if self.lo is None:  # the nominal measured over a limit: derate below 1
            u_hi = self.log[self.hi]["u"]
            if self.u_min >= u_hi - tol or any(e["u"] <= self.u_min + 1e-12 for e in self.log):
                self.stop_reason = (
                    "no feasible cycle found: even the slowest descriptors measure over a limit"
                )
                return None
            if self._g(self.u_min, margin) > 0:
                return self.u_min
            u = self._root(self.u_min, u_hi, margin)
            return 0.5 * (self.u_min + u_hi) if u is None else u
        u_lo, u_hi = self.log[self.lo]["u"], self.log[self.hi]["u"]
        width = u_hi - u_lo
        if width < tol:
            self.stop_reason = f"converged: f in [{math.exp(u_lo):.4f}, {math.exp(u_hi):.4f}]"
            return None
        mid = 0.5 * (u_lo + u_hi)
        # The halving guard: bisect when the bracket kept more than half its width of two cycles ago.
        before = self.widths[-3] if len(self.widths) >= 3 else None
        if before is not None and width > 0.5 * before:
            return mid
        u = self._root(u_lo, u_hi, 0.0)
        if u is None:
            return mid
        return float(min(max(u, u_lo + 0.1 * width), u_hi - 0.1 * width))

    # ----- cycles ---------------------------------------------------------------------------
    def step(self) -> CycleReport | None:
        """Run one cycle; ``None`` once the run has stopped (see :attr:`stop_reason`)."""
        if self._finished:
            return None
        if self.cycle >= self.config.max_cycles:
            self.stop_reason = f"cycle budget of {self.config.max_cycles} used"
            self._finished = True
            return None
        u = 0.0 if not self.log else self._next_u()
        if u is None:
            self._finished = True
            return None
        return self._run(u)

    def _run(self, u: float) -> CycleReport:
        x = self.x_of(u)
        command = self.problem.command(x)
        m = self.cell.execute(command)
        c, temperature = self.problem.measured(m, command)
        predicted = self.problem.predict_command(command).constraints
        t_expected = expected_cycle_time_s(self.problem.task, m)
        if np.max(c) > 0 or m.events:
            self.violations += 1
        if self.nominal_cycle_time_s is None:
            self.nominal_cycle_time_s = t_expected
        entry = {
            "u": u,
            "cycle_time_s": float(m.cycle_time_s),
            "expected_cycle_time_s": t_expected,
            "c": c.tolist(),
            "offset": (c - predicted).tolist(),
            "events": [str(e) for e in m.events],
            "truth": _truth_dict(m.truth),
        }
        self.log.append(entry)
        self._rebracket()
        both = self.lo is not None and self.hi is not None
        self.widths.append(self.log[self.hi]["u"] - self.log[self.lo]["u"] if both else None)
        return self._report(x, m, c, temperature, t_expected, u)

    def _report(self, x, m: CycleMeasurement, c, temperature, t_expected: float, u: float) -> CycleReport:
        truth = m.truth
        self.last_truth = truth
        bracket = [None if i is None else math.exp(self.log[i]["u"]) for i in (self.lo, self.hi)]
        report = CycleReport(
            cycle=self.cycle,
            x=np.asarray(x, dtype=float).tolist(),
            executed="candidate",
            cycle_time_s=float(m.cycle_time_s),
            constraints=np.asarray(c).tolist(),
            predicted_temperature_c=np.asarray(temperature).tolist(),
            answer_cycle_time_s=t_expected,
            answer_constraints=np.asarray(c).tolist(),
            screened=False,
            merit=t_expected,  # no penalty: the factor is feasible or not
            penalty_state={
                "method": "uniform",
                "factor": math.exp(u),
                "bracket": bracket,
                "events": [str(e) for e in m.events],
            },
            best_cycle_time_s=None if math.isinf(self.best_t) else self.best_t,
            true_temperature_c=None if truth is None else truth.current_c.tolist(),
            true_stabilized_temperature_c=None if truth is None else truth.stabilised_c.tolist(),
            t_max_c=self.problem.thermal.t_max_c.tolist(),
        )
        self.reports.append(report)
        self.cycle += 1
        return report

    def cancel(self) -> None:
        """Stop before the next cycle; the best feasible factor so far stands."""
        self.stop_reason = "cancelled"
        self._finished = True

    def run(self, callback=None) -> OptimisationResult:
        """Step until a stop criterion; ``callback(report)`` after every cycle."""
        while (report := self.step()) is not None:
            if callback is not None:
                callback(report)
        return self.result()

    @property
    def best_factor(self) -> float | None:
        """f of the answer (None before any feasible cycle)."""
        return None if self.lo is None else math.exp(self.log[self.lo]["u"])

    def result(self) -> OptimisationResult:
        """The answer: the largest factor measured inside every limit (cycle times expected: PLC
        waits at their expected values)."""
        truth = self.last_truth
        reason = self.stop_reason
        if self.best_factor is not None:
            reason = f"{reason}; f = {self.best_factor:.4f}" if reason else f"f = {self.best_factor:.4f}"
        return OptimisationResult(
            problem="uniform",
            task=self.problem.task.name,
            x_best=[] if self.best_x is None else self.best_x.tolist(),
            command=self.problem.command(self.best_x) if self.best_x is not None else CycleCommand.nominal(),
            nominal_cycle_time_s=float(self.nominal_cycle_time_s or math.nan),
            optimized_cycle_time_s=float(self.best_t if self.best_x is not None else math.nan),
            cycles=self.cycle,
            violations=self.violations,
            screened=0,
            max_true_transient_c=None if truth is None else truth.max_transient_c.tolist(),
            true_stabilized_temperature_c=None
            if self.best_truth is None
            else self.best_truth.stabilised_c.tolist(),
            t_max_c=self.problem.thermal.t_max_c.tolist(),
            stop_reason=reason,
            labels=self.problem.labels,
        )

    # ----- checkpoints ------------------------------------------------------------------------
    def checkpoint(self) -> dict[str, Any]:
        """Everything needed to continue bit-identically (JSON-ready); take it between steps."""
        return {
            "method": "uniform",
            "config": self.config.to_dict(),
            "log": [dict(e) for e in self.log],
            "bracket": {"lo": self.lo, "hi": self.hi, "widths": list(self.widths)},
            "cell": self.cell.checkpoint() if hasattr(self.cell, "checkpoint") else None,
            "best": {"x": None if self.best_x is None else self.best_x.tolist(), "t": self.best_t},
            "last_truth": _truth_dict(self.last_truth),
            "counters": {
                "cycle": self.cycle,
                "violations": self.violations,
                "nominal_cycle_time_s": self.nominal_cycle_time_s,
            },
            "stop": {"reason": self.stop_reason, "finished": self._finished},
            "reports": [r.to_dict() for r in self.reports],
        }

    @classmethod
    def resume(cls, cell: Cell, problem: CellProblem, checkpoint: dict[str, Any]) -> UniformDerating:
        """A run continuing from ``checkpoint`` on ``cell`` (restored to the checkpoint's state)."""
        run = cls(cell, problem, UniformConfig(**checkpoint["config"]))
        if checkpoint.get("cell") is not None:
            cell.restore(checkpoint["cell"])
        run.log = [dict(e) for e in checkpoint["log"]]
        run.widths = [None if w is None else float(w) for w in checkpoint["bracket"]["widths"]]
        run._rebracket()  # lo, hi and the best point follow from the log
        run.last_truth = _truth_from(checkpoint.get("last_truth"))
        k = checkpoint["counters"]
        run.cycle, run.violations = int(k["cycle"]), int(k["violations"])
        run.nominal_cycle_time_s = k["nominal_cycle_time_s"]
        run.stop_reason, run._finished = checkpoint["stop"]["reason"], bool(checkpoint["stop"]["finished"])
        run.reports = [CycleReport(**r) for r in checkpoint.get("reports", [])]
        return run


def _truth_dict(truth: TrueThermalState | None) -> dict[str, list[float]] | None:
    return None if truth is None else {k: np.asarray(v).tolist() for k, v in truth.__dict__.items()}


def _truth_from(d: dict[str, list[float]] | None) -> TrueThermalState | None:
    return None if d is None else TrueThermalState(**{k: np.asarray(v, dtype=float) for k, v in d.items()})
