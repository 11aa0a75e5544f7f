"""An optimisation with the cell in the loop, stepped one cycle at a time (report §3.3, Table 1).

:class:`CellOptimisation` runs the penalty method of :mod:`.driver` on a :class:`CellProblem`
against a :class:`~thermopt_core.cell.Cell`. Each :meth:`~CellOptimisation.step` executes
exactly one cycle and returns its :class:`CycleReport`. The derivative-free solver runs in a
helper thread and blocks on every evaluation until the main thread has run the cycle, so the
caller (a CLI loop, a service worker) owns the pace and can cancel between cycles.

**Safety screen** (on by default): the models predict each candidate before it runs, corrected
by the offset between measurement and prediction seen on the cycles run so far (modifier
adaptation). A candidate predicted to overheat is not executed: the optimiser is answered
from the corrected model, and the cell runs the best feasible settings known for that cycle.

**Checkpoints**: the log of every answer the solver received, the strategy state and the
cell's own checkpoint. :meth:`CellOptimisation.resume` replays the log into a fresh solver
(NLopt's algorithms are deterministic), checks that it asks for the same points bit for bit,
and continues live: a resumed run is bit-identical to one never interrupted.
"""

from __future__ import annotations

import math
import queue
import threading
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..cell import Cell, CycleCommand, TrueThermalState
from ..errors import ThermoptError
from .driver import InnerSolverSettings, StopOptimisation, penalty_method
from .penalties import ConstraintStrategy, make_strategy
from .problems import CellProblem

__all__ = ["OptimisationConfig", "CycleReport", "OptimisationResult", "CellOptimisation", "ReplayMismatch"]


class ReplayMismatch(ThermoptError, RuntimeError):
    """A resumed solver asked for a different point than the log says: the run is not the same."""


@dataclass(frozen=True)
class OptimisationConfig:
    """What to optimise with: penalty strategy, inner solver, budgets, screen, start."""

    penalty: Literal["quadratic", "exponential", "exact-l1", "augmented-lagrangian"] = "augmented-lagrangian"
    solver: Literal["newuoa", "newuoa-bound", "bobyqa", "cobyla", "cobyqa"] = "newuoa"
    max_cycles: int = 300
    rho_begin: float = 0.1
    rho_end: float = 1e-3
    safety_screen: bool = True
    screen_margin: float = 0.0  # screen candidates whose corrected prediction exceeds this
    model_start: bool = True  # start from the optimum of the corrected model (no cell cycles)
    # The model-based start aims this far inside every limit (fraction of the thermal budget or
    # of the peak torque): the offset learnt on the slow nominal cycle is not yet the offset at
    # the fast optimum (an undeclared 6 kg part: ~0.065 of a joint's peak torque there).
    model_start_margin: float = 0.1
    # Modifier adaptation of the start: after the model-based start has run, the model is
    # corrected by the offset measured *there* and solved again (COBYLA, no cycle), and the
    # result runs; up to this many cycles, fewer once the re-solved point stops moving.
    start_refinements: int = 3
    # The re-solved starts aim this far inside each limit beyond the problem's noise allowance
    # (the safety screen's): the next candidates can still close the gap.
    refine_margin: float = 0.002
    # Stop when the best feasible t_c has not improved for this many cycles after NEWUOA's
    # initial 2n+1 design points (None: 60).
    stagnation_cycles: int | None = None
    stagnation_tol_s: float = 1e-3
    penalty_options: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class CycleReport:
    """Everything about one executed cycle; ``true_*`` come from the simulator's evaluation channel."""

    cycle: int
    x: list[float]  # the candidate the solver asked about
    executed: Literal["candidate", "incumbent"]  # what ran on the cell this cycle
    cycle_time_s: float
    constraints: list[float]  # measured, normalised eq. (7) (of what ran)
    predicted_temperature_c: list[float]  # identified model on the measured traces
    answer_cycle_time_s: float  # what the solver was told for x
    answer_constraints: list[float]
    screened: bool
    merit: float
    penalty_state: dict[str, Any]
    best_cycle_time_s: float | None
    true_temperature_c: list[float] | None
    true_stabilized_temperature_c: list[float] | None
    t_max_c: list[float]

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class OptimisationResult:
    """The outcome: the best feasible settings, the figures, and how the run went."""

    problem: str
    task: str
    x_best: list[float]
    command: CycleCommand
    nominal_cycle_time_s: float
    optimized_cycle_time_s: float
    cycles: int
    violations: int  # executed cycles whose measured constraint was > 0
    screened: int
    max_true_transient_c: list[float] | None
    true_stabilized_temperature_c: list[float] | None
    t_max_c: list[float]
    stop_reason: str
    labels: list[str]

    @property
    def gain(self) -> float:
        """1 − t_c,opt / t_c,nominal (report Table 7)."""
        return 1.0 - self.optimized_cycle_time_s / self.nominal_cycle_time_s

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if k != "command"}
        d["gain"] = self.gain
        d["command"] = self.command.model_dump()
        return d


_DONE = object()

# Measured constraints carry noise (σ_c ≈ 2e-3 of the budget on a repeated pick-and-place
# command): stopping tolerances below it and unbounded σ growth chase the noise.
_CELL_PENALTY_DEFAULTS: dict[str, dict[str, Any]] = {
    "augmented-lagrangian": {"tol": 3e-3, "sigma_max": 1e6},
    "quadratic": {"tol": 3e-3, "sigma_max": 1e6},
    "exact-l1": {"tol": 3e-3},
    "exponential": {"tol": 3e-3},
}


class CellOptimisation:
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
        self.lower, self.upper = problem.bounds()
        self.nominal_x = problem.nominal()
        # A warm start (x0 from an earlier run, the task since changed): with the model-based
        # start, the corrected model is solved from x0 instead of the nominal; without it, x0 is
        # checked on the cell and backed off towards the problem's safe point until a cycle
        # measures feasible.
        self._backoff: np.ndarray | None = (
            None if (x0 is None or cfg.model_start) else np.asarray(x0, dtype=float).copy()
        )
        self.x0 = np.clip(
            np.asarray(self.nominal_x if x0 is None else x0, dtype=float), self.lower, self.upper
        )
        self.strategy: ConstraintStrategy = make_strategy(
            cfg.penalty,
            problem.n_constraints,
            **({**_CELL_PENALTY_DEFAULTS.get(cfg.penalty, {}), **cfg.penalty_options}),
        )
        self.log: list[dict[str, Any]] = []  # one entry per solver evaluation (= per cycle)
        self.reports: list[CycleReport] = []
        self.cycle = 0
        self.best_x: np.ndarray | None = None
        self.best_t: float = math.inf
        self.best_cycle = 0
        self.violations = 0
        self.screened = 0
        self.nominal_cycle_time_s: float | None = None
        self.last_truth = None
        self.best_truth = None  # the simulator's truth on the cycle that set the best point
        self._fallback = CycleCommand.nominal()  # what a screened cycle runs before any feasible cycle
        self.stop_reason = ""
        self._bias_t = 0.0  # measured − predicted cycle time (s)
        self._bias_c = np.zeros(problem.n_constraints)  # measured − predicted constraints
        self._n_bias = 0
        self._replay: list[dict[str, Any]] = []
        self._requests: queue.Queue = queue.Queue()
        self._answers: queue.Queue = queue.Queue()
        self._start_point: np.ndarray | None = None
        # The start's modifier adaptation: the next point to run and the cycles it may still use.
        self._refine_x: np.ndarray | None = None
        self._refine_left = cfg.start_refinements + 1 if cfg.model_start else 0
        self._thread: threading.Thread | None = None
        self._cancelled = False
        self._finished = False

    # ----- the solver side (helper thread) ---------------------------------------------------
    def _evaluate(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        if self._replay:
            entry = self._replay.pop(0)
            if not np.array_equal(np.asarray(entry["x"]), x):
                raise ReplayMismatch(f"resume: the solver asked for {x.tolist()}, the log has {entry['x']}")
            return entry["f"], np.asarray(entry["c"], dtype=float)
        self._requests.put(x.copy())
        answer = self._answers.get()
        if answer is _DONE:
            raise StopOptimisation("cancelled")
        return answer

    def _solver_main(self, start: np.ndarray) -> None:
        cfg = self.config
        inner = InnerSolverSettings(
            solver=cfg.solver,
            rho_begin=cfg.rho_begin,
            rho_end=cfg.rho_end,
            # Bounded inner runs let the penalty parameters update within a cycle budget.
            max_inner_evals=max(50, 10 * (self.x0.size + 1)),
        )
        try:
            res = penalty_method(
                self._evaluate, start, self.lower, self.upper, self.strategy, inner, max_evaluations=10**9
            )
            self._solver_stop = res.stop_reason
        except StopOptimisation as stop:
            self._solver_stop = str(stop)
        except BaseException as exc:  # surfaced to the caller by step()
            self._solver_error = exc
        finally:
            self._requests.put(_DONE)

    def _start_solver(self) -> None:
        self._solver_stop = ""
        self._solver_error: BaseException | None = None
        if self._start_point is None:
            self._start_point = self.x0.copy()
        start = self._start_point
        self._thread = threading.Thread(target=self._solver_main, args=(start,), daemon=True)
        self._thread.start()

    # ----- models ----------------------------------------------------------------------------
    def _corrected_prediction(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        pred = self.problem.predict(x)
        return pred.cycle_time_s + self._bias_t, pred.constraints + self._bias_c

    def _refined_start(
        self, x: np.ndarray, margin: float | np.ndarray | None = None, evaluations: int | None = None
    ) -> np.ndarray:
        """The corrected model's optimum near x (modifier adaptation: the offset is x's own).

        COBYLA sees the constraints itself, so from a point the offset says is infeasible it
        returns to the boundary instead of trading a small violation against time, as a
        penalty merit would.
        """
        if margin is None:
            margin = self.problem.noise_allowance() + self.config.refine_margin
        evaluations = 10 * self.x0.size + 20 if evaluations is None else evaluations
        inner = InnerSolverSettings(solver="cobyla", rho_begin=0.05, rho_end=1e-4)

        def predicted(y: np.ndarray) -> tuple[float, np.ndarray]:
            f, c = self._corrected_prediction(y)
            return f, c + margin

        res = penalty_method(
            predicted,
            x,
            self.lower,
            self.upper,
            make_strategy("augmented-lagrangian", self.problem.n_constraints),  # unused by COBYLA
            inner,
            max_evaluations=min(self.problem.model_start_evaluations, evaluations),
        )
        return res.x_best if res.x_best is not None else x

    def _refinement_cycle(self) -> CycleReport:
        """Run the current start candidate, learn the offset there, re-solve the corrected model."""
        cfg = self.config
        if self._refine_x is None:
            # The first start: the offset is still the nominal cycle's, far from here.
            margin = np.maximum(cfg.model_start_margin, self.problem.noise_allowance())
            self._refine_x = self._refined_start(self.x0, margin=margin, evaluations=30 * self.x0.size + 60)
        x = self._refine_x
        command = self.problem.command(x)
        m = self.cell.execute(command)
        c, temperature = self.problem.measured(m, command)
        self._update_bias(None, m.cycle_time_s, c, command=command, local=True)
        self._offer_best(x, m, c)
        if np.max(c) > 0:
            self.violations += 1
        self._refine_left -= 1
        nxt = self._refined_start(x) if self._refine_left > 0 else x
        span = self.upper - self.lower
        if self._refine_left <= 0 or np.max(np.abs(nxt - x) / span) < 1e-3:
            # Settled (or out of cycles): the solver starts from the best feasible point run.
            self._refine_left = 0
            self._start_point = (self.best_x if self.best_x is not None else nxt).copy()
        self._refine_x = nxt
        self.log.append({"refine": True, "x": x.tolist(), "f": m.cycle_time_s, "c": c.tolist()})
        return self._report(x, "candidate", m, c, temperature, m.cycle_time_s, c, False)

    # ----- the cell side (caller's thread) ---------------------------------------------------
    def step(self) -> CycleReport | None:
        """Run one cycle; ``None`` once the run has stopped (see :attr:`stop_reason`)."""
        if self._finished:
            return None
        cfg = self.config
        if self.nominal_cycle_time_s is None:
            return self._nominal_cycle()
        if self.cycle >= cfg.max_cycles:
            return self._finish(f"cycle budget of {cfg.max_cycles} used")
        if self._backoff is not None:
            return self._backoff_cycle()
        if self._refine_left > 0:
            return self._refinement_cycle()
        if self._thread is None:
            self._start_solver()
        window = 60 if cfg.stagnation_cycles is None else cfg.stagnation_cycles
        design = 2 * self.x0.size + 1
        if (
            self.best_x is not None
            and self.cycle > design
            and self.cycle - max(self.best_cycle, design) >= window
        ):
            return self._finish(f"stagnation: no gain above {cfg.stagnation_tol_s} s in {window} cycles")
        x = self._requests.get()
        if x is _DONE:
            if self._solver_error is not None:
                self._finished = True
                raise self._solver_error
            reason = self._solver_stop or "solver finished"
            if self.best_x is None:
                reason = f"no feasible cycle found ({reason})"
            return self._finish(reason)
        screened = False
        if cfg.safety_screen and self._n_bias > 0:
            _, c_model = self._corrected_prediction(x)
            screened = bool(np.max(c_model + self.problem.noise_allowance()) > cfg.screen_margin)
        if screened:
            # The cell keeps producing with the best feasible settings known (or the task's own).
            command = self.problem.command(self.best_x) if self.best_x is not None else self._fallback
        else:
            command = self.problem.command(x)
        m = self.cell.execute(command)
        c, temperature = self.problem.measured(m, command)
        if not screened:
            # The offset is learnt where the candidates are, not at the fallback settings.
            self._update_bias(None, m.cycle_time_s, c, command=command)
        if screened:
            self.screened += 1
            f_answer, c_answer = self._corrected_prediction(x)
        else:
            f_answer, c_answer = m.cycle_time_s, c
            self._offer_best(x, m, c)
        if np.max(c) > 0:
            self.violations += 1
        self.log.append(
            {"x": x.tolist(), "f": float(f_answer), "c": np.asarray(c_answer).tolist(), "screened": screened}
        )
        report = self._report(
            x, "incumbent" if screened else "candidate", m, c, temperature, f_answer, c_answer, screened
        )
        self._answers.put((float(f_answer), np.asarray(c_answer, dtype=float)))
        return report

    def _offer_best(self, x: np.ndarray, m, c: np.ndarray) -> bool:
        """Make x the best feasible point if its measured cycle is kept and faster; whether kept.

        Kept: inside every limit by the noise allowance, so that running it again (screened
        cycles do) stays inside. A gain above ``stagnation_tol_s`` restarts the stagnation count.
        """
        if not np.all(np.asarray(c) + self.problem.noise_allowance() <= 0):
            return False
        if m.cycle_time_s < self.best_t - self.config.stagnation_tol_s:
            self.best_cycle = self.cycle
        if m.cycle_time_s < self.best_t:
            self.best_x, self.best_t, self.best_truth = x.copy(), m.cycle_time_s, m.truth
        return True

    def _backoff_cycle(self) -> CycleReport:
        """Run the warm-start candidate; if it measures infeasible, move it 30 % towards safety."""
        x = np.clip(self._backoff, self.lower, self.upper)
        command = self.problem.command(x)
        m = self.cell.execute(command)
        c, temperature = self.problem.measured(m, command)
        self._update_bias(None, m.cycle_time_s, c, command=command)
        if self._offer_best(x, m, c):
            self._start_point = x.copy()
            self._backoff = None
        else:
            safe = self.problem.safe_point()
            self._backoff = safe + 0.7 * (x - safe)
        if np.max(c) > 0:  # a point merely inside the noise allowance backs off, but was no violation
            self.violations += 1
        self.log.append({"backoff": True, "x": x.tolist(), "f": m.cycle_time_s, "c": c.tolist()})
        return self._report(x, "candidate", m, c, temperature, m.cycle_time_s, c, False)

    def _nominal_cycle(self) -> CycleReport:
        """Cycle 0: the task as its file says (the maker's descriptors), for the nominal t_c."""
        nominal = CycleCommand.nominal()
        m = self.cell.execute(nominal)
        c, temperature = self.problem.measured(m, nominal)
        self.nominal_cycle_time_s = m.cycle_time_s
        self._update_bias(None, m.cycle_time_s, c, command=nominal)
        if np.all(c <= 0) and self.problem.name == "bzb":
            self.best_x, self.best_t = self.nominal_x.copy(), m.cycle_time_s
            self.best_truth = m.truth
        self._fallback = self.problem.safe_command()
        if np.max(c) > 0:
            self.violations += 1
        self.log.append({"nominal": True, "f": m.cycle_time_s, "c": c.tolist()})
        return self._report(self.nominal_x, "candidate", m, c, temperature, m.cycle_time_s, c, False)

    def _update_bias(
        self, x, t_measured: float, c_measured: np.ndarray, command=None, local: bool = False
    ) -> None:
        pred = self.problem.predict_command(command) if command is not None else self.problem.predict(x)
        # A running mean: the cell's offset from the model is what the measurements teach.
        if local:
            # The offset at this point replaces what was learnt farther away, cautiously: in
            # full where it shows less room than believed, halfway where it shows more (the
            # offset varies with x, and the next point is closer to the limit).
            offset = c_measured - pred.constraints
            self._bias_c = np.where(offset > self._bias_c, offset, 0.5 * (self._bias_c + offset))
            self._bias_t = t_measured - pred.cycle_time_s
            self._n_bias = 1
            return
        self._n_bias += 1
        w = 1.0 / min(self._n_bias, 10)
        self._bias_t += w * ((t_measured - pred.cycle_time_s) - self._bias_t)
        self._bias_c += w * ((c_measured - pred.constraints) - self._bias_c)

    def _report(self, x, executed, m, c, temperature, f_answer, c_answer, screened) -> CycleReport:
        truth = m.truth
        self.last_truth = truth
        report = CycleReport(
            cycle=self.cycle,
            x=np.asarray(x, dtype=float).tolist(),
            executed=executed,
            cycle_time_s=m.cycle_time_s,
            constraints=c.tolist(),
            predicted_temperature_c=temperature.tolist(),
            answer_cycle_time_s=float(f_answer),
            answer_constraints=np.asarray(c_answer).tolist(),
            screened=screened,
            merit=self.strategy.merit(float(f_answer), np.asarray(c_answer)),
            penalty_state=self.strategy.state(),
            best_cycle_time_s=None if math.isinf(self.best_t) else self.best_t,
            true_temperature_c=None if truth is None else truth.current_c.tolist(),
            true_stabilized_temperature_c=None if truth is None else truth.stabilised_c.tolist(),
            t_max_c=self.problem.thermal.t_max_c.tolist(),
        )
        self.reports.append(report)
        self.cycle += 1
        return report

    def _finish(self, reason: str) -> None:
        self.stop_reason = reason
        self._finished = True
        self._stop_thread()
        return None

    def _stop_thread(self) -> None:
        if self._thread is not None and self._thread.is_alive():
            self._answers.put(_DONE)
            self._thread.join(timeout=10)

    def cancel(self) -> None:
        """Stop before the next cycle; the best feasible settings so far stand."""
        self._cancelled = True
        self._finish("cancelled")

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

    def result(self) -> OptimisationResult:
        truth = self.last_truth
        return OptimisationResult(
            problem=self.problem.name,
            task=self.problem.task.name,
            x_best=[] if self.best_x is None else np.asarray(self.best_x).tolist(),
            command=self.problem.command(self.best_x) if self.best_x is not None else CycleCommand.nominal(),
            nominal_cycle_time_s=float(self.nominal_cycle_time_s or math.nan),
            optimized_cycle_time_s=float(self.best_t if self.best_x is not None else math.nan),
            cycles=self.cycle,
            violations=self.violations,
            screened=self.screened,
            max_true_transient_c=None if truth is None else truth.max_transient_c.tolist(),
            true_stabilized_temperature_c=None
            if self.best_truth is None
            else self.best_truth.stabilised_c.tolist(),
            t_max_c=self.problem.thermal.t_max_c.tolist(),
            stop_reason=self.stop_reason,
            labels=self.problem.labels,
        )

    # ----- checkpoints -----------------------------------------------------------------------
    def checkpoint(self) -> dict[str, Any]:
        """Everything needed to continue bit-identically (JSON-ready); take it between steps."""
        cell_cp = self.cell.checkpoint() if hasattr(self.cell, "checkpoint") else None
        return {
            "config": self.config.to_dict(),
            "x0": self.x0.tolist(),
            "start": None if self._start_point is None else self._start_point.tolist(),
            "backoff": None if self._backoff is None else self._backoff.tolist(),
            "refine": {
                "x": None if self._refine_x is None else self._refine_x.tolist(),
                "left": self._refine_left,
            },
            "log": [dict(e) for e in self.log],
            "cell": cell_cp,
            "bias": {"t": self._bias_t, "c": self._bias_c.tolist(), "n": self._n_bias},
            "best": {
                "x": None if self.best_x is None else self.best_x.tolist(),
                "t": self.best_t,
                "cycle": self.best_cycle,
                "truth": None
                if self.best_truth is None
                else {k: np.asarray(v).tolist() for k, v in self.best_truth.__dict__.items()},
            },
            # the last cycle's truth: a run resumed after its last cycle reports it (result())
            "last_truth": None
            if self.last_truth is None
            else {k: np.asarray(v).tolist() for k, v in self.last_truth.__dict__.items()},
            "counters": {
                "cycle": self.cycle,
                "violations": self.violations,
                "screened": self.screened,
                "nominal_cycle_time_s": self.nominal_cycle_time_s,
            },
            "reports": [r.to_dict() for r in self.reports],
        }

    @classmethod
    def resume(cls, cell: Cell, problem: CellProblem, checkpoint: dict[str, Any]) -> CellOptimisation:
        """A run continuing from ``checkpoint`` on ``cell`` (restored to the checkpoint's state)."""
        cfg = OptimisationConfig(**checkpoint["config"])
        run = cls(cell, problem, cfg, x0=np.asarray(checkpoint["x0"], dtype=float))
        if checkpoint.get("cell") is not None:
            cell.restore(checkpoint["cell"])
        log = checkpoint["log"]
        run.log = [dict(e) for e in log]
        run._replay = [dict(e) for e in log if not (e.get("nominal") or e.get("backoff") or e.get("refine"))]
        refine = checkpoint.get("refine") or {"x": None, "left": 0}
        run._refine_x = None if refine["x"] is None else np.asarray(refine["x"], dtype=float)
        run._refine_left = int(refine["left"])
        run._backoff = (
            None if checkpoint.get("backoff") is None else np.asarray(checkpoint["backoff"], dtype=float)
        )
        b = checkpoint["bias"]
        run._bias_t, run._bias_c, run._n_bias = b["t"], np.asarray(b["c"], dtype=float), b["n"]
        best = checkpoint["best"]
        run.best_x = None if best["x"] is None else np.asarray(best["x"], dtype=float)
        run.best_t, run.best_cycle = best["t"], best["cycle"]
        if best.get("truth") is not None:
            run.best_truth = TrueThermalState(**{k: np.asarray(v) for k, v in best["truth"].items()})
        if checkpoint.get("last_truth") is not None:
            run.last_truth = TrueThermalState(
                **{k: np.asarray(v) for k, v in checkpoint["last_truth"].items()}
            )
        k = checkpoint["counters"]
        run.cycle, run.violations, run.screened = k["cycle"], k["violations"], k["screened"]
        run.nominal_cycle_time_s = k["nominal_cycle_time_s"]
        run.reports = [CycleReport(**r) for r in checkpoint["reports"]]
        if checkpoint.get("start") is not None:
            run._start_point = np.asarray(checkpoint["start"], dtype=float)
        if run.nominal_cycle_time_s is not None:
            run._fallback = problem.safe_command()
        return run
