"""What an optimisation with the cell in the loop is configured with and what it returns.

One home for the names the service, the CLI and the dashboard offer (methods, penalties,
solvers) and for the run's status, so none of them keeps a copy.
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Literal

from ..cell import CycleCommand
from ..errors import InvalidInput
from .driver import SolverName
from .penalties import STRATEGIES

__all__ = [
    "METHODS",
    "PENALTIES",
    "SOLVERS",
    "MethodName",
    "PenaltyName",
    "SolverName",
    "OptimisationStatus",
    "OptimisationConfig",
    "CycleReport",
    "OptimisationResult",
    "has_answer",
]

MethodName = Literal["uniform", "bzb", "two-level"]
PenaltyName = Literal["quadratic", "exponential", "exact-l1", "augmented-lagrangian"]
METHODS: tuple[str, ...] = typing.get_args(MethodName)
PENALTIES: tuple[str, ...] = typing.get_args(PenaltyName)
SOLVERS: tuple[str, ...] = typing.get_args(SolverName)
if set(PENALTIES) != set(STRATEGIES):  # pragma: no cover - a strategy added without its name here
    raise ImportError(f"PenaltyName {PENALTIES} and the strategies {tuple(STRATEGIES)} differ")


class OptimisationStatus(StrEnum):
    """How a run ended. ``converged``: the solver's own stopping test or the stagnation window;
    the others say which budget or event ended it, and ``infeasible`` that no cycle run was
    inside every limit (the task's nominal settings stand)."""

    CONVERGED = "converged"
    BUDGET = "budget"
    CANCELLED = "cancelled"
    INFEASIBLE = "infeasible"
    RUNNING = "running"

    @property
    def message(self) -> str:
        return {
            "converged": "the solver converged (or stopped improving) with a feasible answer",
            "budget": "the cycle budget ran out; the best feasible answer so far stands",
            "cancelled": "cancelled; the best feasible answer so far stands",
            "infeasible": "no executed cycle was inside every limit by its noise allowance (the scatter "
            "the repeats measured, a cycle they show to be an outlier left out, plus what limit events "
            "taught; a command whose outlier read over a limit counts as over it): no answer (the "
            "task's own settings stand only if they ran without a limit event)",
            "running": "still running",
        }[self.value]


@dataclass(frozen=True)
class OptimisationConfig:
    """What to optimise with: penalty strategy, inner solver, budgets, screen, start."""

    penalty: PenaltyName = "augmented-lagrangian"
    solver: SolverName = "newuoa"
    max_cycles: int = 300
    rho_begin: float = 0.1
    rho_end: float = 1e-3
    safety_screen: bool = True
    screen_margin: float = 0.0  # screen candidates whose corrected prediction exceeds this
    model_start: bool = True  # start from the optimum of the corrected model (no cell cycles)
    # Cycles of the task's own settings before anything else: the nominal cycle time and the
    # scatter of every measured constraint on a repeated command, from which the noise
    # allowances are estimated (:mod:`.noise`). At least 2.
    noise_repeats: int = 4
    # Modifier adaptation of the start: after the model-based start has run, the model is
    # corrected by the offset measured *there* and solved again (COBYLA, no cycle), and the
    # result runs; up to this many cycles, fewer once the re-solved point stops moving.
    start_refinements: int = 3
    # Stop when the best feasible t_c has not improved for this many cycles after NEWUOA's
    # initial 2n+1 design points (None: 60).
    stagnation_cycles: int | None = None
    stagnation_tol_s: float = 1e-3
    penalty_options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.penalty not in PENALTIES:
            raise InvalidInput(f"penalty: one of {', '.join(PENALTIES)}, got {self.penalty!r}")
        if self.solver not in SOLVERS:
            raise InvalidInput(f"solver: one of {', '.join(SOLVERS)}, got {self.solver!r}")
        if self.noise_repeats < 2:
            raise InvalidInput(f"noise_repeats: at least 2 cycles to see a scatter, got {self.noise_repeats}")
        if self.max_cycles < self.noise_repeats + 1:
            raise InvalidInput(f"max_cycles: at least noise_repeats + 1 = {self.noise_repeats + 1}")

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> OptimisationConfig:
        """The inverse of :meth:`to_dict`; keys of older checkpoints that no longer exist are dropped."""
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class CycleReport:
    """Everything about one executed cycle; ``true_*`` come from the simulator's evaluation channel."""

    cycle: int
    x: list[float]  # the candidate the solver asked about
    executed: Literal["candidate", "incumbent"]  # what ran on the cell this cycle
    cycle_time_s: float  # as measured (its PLC waits as drawn)
    constraints: list[float]  # measured, normalised (of what ran): thermal, torque, velocity
    predicted_temperature_c: list[float]  # identified model on the measured traces (point estimate)
    answer_cycle_time_s: float  # what the solver was told for x
    answer_constraints: list[float]
    screened: bool
    merit: float
    penalty_state: dict[str, Any]
    best_cycle_time_s: float | None  # expected cycle time of the best feasible settings so far
    true_temperature_c: list[float] | None
    true_stabilized_temperature_c: list[float] | None
    t_max_c: list[float]
    # The same cycle with every PLC wait at its expected duration (what production averages).
    expected_cycle_time_s: float | None = None
    predicted_upper_c: list[float] | None = None  # the model's upper bound at the run's confidence
    events: list[str] = field(default_factory=list)  # the controller's limit events this cycle
    violation: bool = False  # a measured constraint over its limit, or a limit event
    phase: str = ""  # nominal, backoff, start, solver
    noise_allowance: list[float] | None = None  # after this cycle, each constraint's (see .noise)
    problem: str = ""  # whose candidate x is: "uniform" in a pipeline's baseline stage, or the method
    # After this cycle, the cycles left out of the noise allowance as outliers of their group
    # (one dict each: cycle, constraint name, value, the others' mean, t, critical; see .noise).
    noise_outliers: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CycleReport:
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})


def has_answer(result: dict[str, Any]) -> bool:
    """Whether a result (:meth:`OptimisationResult.to_dict`, an export's ``result``, a stored job's)
    holds an answer to run: a cycle measured inside every limit (``best_cycle``) of a run that is
    not infeasible. Not ``x_best``, which a method leaves empty where the uniform derating's
    settings stand as its answer (review 18: such exports listed no motions, and the service
    refused to monitor them)."""
    infeasible = result.get("status") == OptimisationStatus.INFEASIBLE.value
    return result.get("best_cycle") is not None and not infeasible


@dataclass
class OptimisationResult:
    """The outcome: the best feasible settings, their expected figures, and how the run went.

    Cycle times are *expected* values: the deterministic part of the measured cycle with each
    PLC wait at its expected duration; the cycles actually measured at those settings are
    summarised beside (mean, min, max, count). ``gain`` compares the two expected figures.
    """

    problem: str
    task: str
    x_best: list[float]
    command: CycleCommand
    nominal_cycle_time_s: float  # expected, the task's own settings
    optimized_cycle_time_s: float  # expected, the answer
    cycles: int
    violations: int  # executed cycles with a measured constraint > 0 or a limit event
    screened: int
    max_true_transient_c: list[float] | None
    true_stabilized_temperature_c: list[float] | None  # of the answer's expected cycle (simulator)
    t_max_c: list[float]
    stop_reason: str
    labels: list[str]
    status: OptimisationStatus = OptimisationStatus.RUNNING
    confidence: float = 0.0
    limit_events: int = 0  # executed cycles with a torque or velocity event
    events: list[str] = field(default_factory=list)  # the first of them, as the controller said
    measured_at_best: dict[str, float] = field(default_factory=dict)  # mean, min, max, n of t_c
    measured_at_nominal: dict[str, float] = field(default_factory=dict)
    predicted_temperature_c: list[float] | None = None  # at the answer (measured traces)
    predicted_lower_c: list[float] | None = None  # one-sided bounds at ``confidence`` (the upper
    # one is the constrained one: ≤ T_max at a feasible answer)
    predicted_upper_c: list[float] | None = None
    true_stabilized_nominal_c: list[float] | None = None
    noise_allowance: list[float] = field(default_factory=list)
    # Cycles left out of the allowances (and of their command's mean) as outliers (:mod:`.noise`).
    noise_outliers: list[dict[str, Any]] = field(default_factory=list)
    constraint_names: list[str] = field(default_factory=list)
    uniform_cycle_time_s: float | None = None  # the one-factor derating of the same task
    best_cycle: int | None = None  # the cycle that measured the answer
    # The first cycle after which the best expected cycle time was within 0.5 % of the answer's.
    cycles_to_converge: int | None = None
    answer_source: str = ""  # which method's settings the answer is (the uniform fallback)
    # False: the method's own stage never ran a cycle (the uniform answer left it nothing to do, or
    # it could not plan the task); the stop reason says why.
    method_ran: bool = True
    # The task's parts: declared and identified mass (kg), its standard error, whether the planner
    # used the identified one (:class:`~.payload.PartPayload`).
    payloads: list[dict[str, Any]] = field(default_factory=list)
    # What the confidence costs at the answer: the corrected model's expected cycle at the
    # confidence, at the band's centre and at eq. 1's point estimate, and their ratios
    # (:class:`~.confidence_cost.ConfidenceCost`); None before the run stops, or at confidence 0.
    confidence_cost: dict[str, Any] | None = None

    @property
    def gain(self) -> float:
        """1 − t_c,opt / t_c,nominal on expected cycle times (report Table 7)."""
        return 1.0 - self.optimized_cycle_time_s / self.nominal_cycle_time_s

    @property
    def gain_over_uniform(self) -> float | None:
        """1 − t_c,opt / t_c,uniform: what the method adds to the integrator's baseline."""
        if self.uniform_cycle_time_s is None or not math.isfinite(self.uniform_cycle_time_s):
            return None
        return 1.0 - self.optimized_cycle_time_s / self.uniform_cycle_time_s

    @property
    def true_margin_k(self) -> list[float] | None:
        """T_max − true stabilised temperature of the answer's expected cycle (K), per point."""
        if self.true_stabilized_temperature_c is None:
            return None
        return [t - s for t, s in zip(self.t_max_c, self.true_stabilized_temperature_c, strict=True)]

    @property
    def status_message(self) -> str:
        """The status in words, saying whose settings are the answer when the method's own
        stage kept nothing faster than the uniform derating (its status is how that stage ended)."""
        if self.answer_source != "uniform" or self.problem == "uniform":
            return self.status.message
        if not self.method_ran:
            return (
                f"the {self.problem} stage did not run (the stop reason says why): the uniform "
                "derating's settings are the answer"
            )
        stage = {
            "converged": "the method's search converged (or stopped improving)",
            "budget": "the cycle budget ran out",
            "cancelled": "cancelled",
        }.get(self.status.value, self.status.message)
        return (
            f"{stage} without a feasible answer faster than the uniform derating: the uniform "
            "derating's settings are the answer"
        )

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if k != "command"}
        d["status"] = self.status.value
        d["status_message"] = self.status_message
        d["gain"] = self.gain
        d["gain_over_uniform"] = self.gain_over_uniform
        d["true_margin_k"] = self.true_margin_k
        d["command"] = self.command.model_dump()
        return d
