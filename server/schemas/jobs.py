"""Job schemas: what starts an identification or an optimisation, and what a job reports."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, model_validator

from thermopt_core.optimize.results import MethodName, OptimisationStatus, PenaltyName, SolverName
from thermopt_core.seeds import SEED_MAX
from thermopt_core.thermal.model import TEMPERATURE_RANGE_C

from .common import NO_CONTROL, RowId

__all__ = [
    "CellCycleRequest",
    "CellMeasurement",
    "EventPublic",
    "HistoryPage",
    "IdentificationCreate",
    "JOB_KINDS",
    "JobCreate",
    "JobOutcome",
    "JobPublic",
    "MonitorCreate",
    "OptimisationCreate",
]

# The names come from the core (one home): thermopt_core.optimize.results.
Penalty = PenaltyName
Solver = SolverName
Temperature = Annotated[
    float, Field(gt=TEMPERATURE_RANGE_C[0], lt=TEMPERATURE_RANGE_C[1], allow_inf_nan=False)
]
# A job's label is shown, logged and exported: printable text like a task name, no control
# characters (NUL, newline, escape).
Label = Annotated[
    str | None,
    Field(None, max_length=120, pattern=NO_CONTROL, description="no control characters"),
]


class OptimisationCreate(BaseModel):
    """Shorten a task's cycle under the thermal constraint, the cell in the loop (report §3.3)."""

    model_config = ConfigDict(extra="forbid", strict=True)  # true is not 1, "4" is not 4

    kind: Literal["optimisation"]
    task_id: RowId = Field(description="a stored task (GET /api/v1/tasks)")
    method: MethodName = Field(
        "bzb",
        description="bzb: accel/vel/decel % per motion; two-level: a thermal budget per motion; uniform: "
        "the integrator's baseline, one factor on every descriptor. bzb and two-level run the uniform "
        "derating first (baseline) and never end slower than it",
    )
    confidence: float = Field(
        0.95,
        ge=0,
        lt=1,
        allow_inf_nan=False,
        description="the thermal limit holds at this confidence under the thermal model's prediction band "
        "(0: the report's point estimate)",
    )
    baseline: bool = Field(True, description="bzb / two-level: run the uniform derating first")

    @model_validator(mode="after")
    def _confidence_is_an_upper_bound(self) -> OptimisationCreate:
        if 0 < self.confidence < 0.5:
            raise ValueError("confidence: 0 (the point estimate) or in [0.5, 1) (an upper bound)")
        return self

    penalty: Penalty = "augmented-lagrangian"
    solver: Solver = "newuoa"
    thermal_model_id: RowId | None = Field(None, description="default: the newest stored model")
    t_max_c: Temperature | list[Temperature] | None = Field(
        None, description="override T_max, one value or one per thermal point (°C)"
    )
    max_cycles: int = Field(150, ge=6, le=5000, description="cycle budget (the nominal repeats included)")
    seed: int = Field(0, ge=0, le=SEED_MAX, description="seed of the simulated cell")
    safety_screen: bool = True
    model_start: bool = True
    start_refinements: int = Field(
        3,
        ge=0,
        le=20,
        description="cycles re-solving the model corrected by the offset measured at the start point"
        " (modifier adaptation); 0: the model-based start alone",
    )
    cell: Literal["simulated", "external"] = Field(
        "simulated", description="external: a supervisory system runs each cycle (…/cell/next-cycle)"
    )
    pace_s: float = Field(0.0, ge=0, le=60, description="least wall time per simulated cycle (demos)")
    external_timeout_s: float = Field(600.0, gt=0, le=86400, description="wait for an external measurement")
    label: Label = None


class IdentificationCreate(BaseModel):
    """Identify the thermal model (report §2.2) from the simulated campaign or a stored dataset."""

    model_config = ConfigDict(extra="forbid", strict=True)  # true is not 1, "4" is not 4

    kind: Literal["identification"]
    name: str = Field("rx90", min_length=1, max_length=80, pattern=r"^[A-Za-z0-9_.\- ]+$")
    source: Literal["simulated", "dataset"] = "simulated"
    dataset_id: RowId | None = Field(None, description="with source = dataset")
    runs: int = Field(100, ge=13, le=2000, description="simulated runs (6 h each)")
    seed: int = Field(2006, ge=0, le=SEED_MAX)
    t_max_c: Temperature = 80.0
    label: Label = None

    @model_validator(mode="after")
    def _dataset_given(self) -> IdentificationCreate:
        if self.source == "dataset" and self.dataset_id is None:
            raise ValueError("dataset_id: required when source is 'dataset'")
        if self.source == "simulated" and self.dataset_id is not None:
            raise ValueError("dataset_id: only used when source is 'dataset'")
        return self


class MonitorCreate(BaseModel):
    """Follow hours of a cell's production under thermal supervision (alarms, re-optimisation), issue 17."""

    model_config = ConfigDict(extra="forbid", strict=True)  # true is not 1, "4" is not 4 (as the others)

    kind: Literal["monitor"]
    task_id: RowId = Field(description="a stored task (GET /api/v1/tasks)")
    optimisation_job_id: RowId | None = Field(
        None, description="run the best setting of this finished optimisation job; default: the task's own"
    )
    thermal_model_id: RowId | None = Field(None, description="default: the newest stored model")
    t_max_c: Temperature | list[Temperature] | None = Field(None, description="override T_max (°C)")
    hours: float = Field(8.0, ge=0.01, le=72, description="hours of simulated production")
    ambient_c: float = Field(25.0, ge=-20, le=60, allow_inf_nan=False)
    ambient_ramp_k: float = Field(0.0, ge=-40, le=40, allow_inf_nan=False)
    ramp_start_h: float = Field(0.0, ge=0, le=1000, allow_inf_nan=False)
    ramp_hours: float = Field(1.0, gt=0, le=1000, allow_inf_nan=False)
    margin_k: float = Field(0.5, ge=0, le=50, allow_inf_nan=False)
    alarm_confidence: float = Field(
        0.95,
        ge=0.5,
        lt=1,
        allow_inf_nan=False,
        description="alarm when the stabilised temperature passes T_max − margin at this confidence",
    )
    reoptimise: bool = Field(False, description="re-optimise automatically on alarm")
    seed: int = Field(0, ge=0, le=SEED_MAX)
    pace_s: float = Field(0.0, ge=0, le=60, description="least wall time per minute of production (demos)")
    label: Label = None


JobCreate = Annotated[OptimisationCreate | IdentificationCreate | MonitorCreate, Field(discriminator="kind")]
# The job kinds (JobCreate's discriminator tags): pydantic puts the tag in an error's location
# (body.monitor.hours), where the client wrote no such key; the error handler leaves it out.
JOB_KINDS = frozenset(
    tag
    for m in (OptimisationCreate, IdentificationCreate, MonitorCreate)
    for tag in get_args(m.model_fields["kind"].annotation)
)


class WorkerDeath(BaseModel):
    attempt: int
    cause: str = Field(description="the signal (kill -9, OOM), the store fault (disk full) or the exit code")
    at: str


class JobOutcome(BaseModel):
    """What a finished job came to, beside how it ran (its ``status``): an optimisation that found no
    feasible cycle ran to its end (``succeeded``) with the outcome ``infeasible``, no answer."""

    value: str = Field(
        description="optimisation: the result's status ("
        + ", ".join(s.value for s in OptimisationStatus)
        + "); identification: identified; monitor: monitored; else failed, cancelled or interrupted"
    )
    answer: bool = Field(
        description="there is an answer to use: feasible settings, a stored model, a monitored run"
    )
    message: str = Field(description="the outcome in a few words")


class JobPublic(BaseModel):
    id: int
    kind: str
    status: Literal["queued", "running", "succeeded", "failed", "cancelled", "interrupted"] = Field(
        description="how the job ran; what it came to is its outcome (succeeded can be infeasible)"
    )
    outcome: JobOutcome | None = Field(
        None, description="what the finished job came to (null while queued or running)"
    )
    label: str
    spec: dict[str, Any] = Field(description="the request, without the resolved task and model copies")
    created_at: str
    started_at: str | None
    finished_at: str | None
    updated_at: str | None
    attempt: int
    cancel_requested: bool
    progress: float = Field(description="fraction of the cycle budget used (0–1)")
    cycles: int
    error: str | None
    worker_pid: int | None = Field(None, description="the worker process running it, if any")
    worker_deaths: list[WorkerDeath] = Field(
        default_factory=list, description="every worker that died running it (the job resumed after each)"
    )
    result: dict[str, Any] | None = None
    links: dict[str, str]


class EventPublic(BaseModel):
    id: int = Field(description="position in the log of all jobs")
    job_id: int
    seq: int = Field(description="position in this job's log (the SSE id of the job's stream)")
    kind: Literal["status", "meta", "cycle", "progress", "monitor", "alarm", "reoptimisation", "request"]
    data: dict[str, Any]
    created_at: str


class HistoryPage(BaseModel):
    items: list[EventPublic]
    next_after: int = Field(description="pass back as ``after`` for the next page")
    complete: bool = Field(description="the job has finished and this page reaches the end of its log")
    job_status: str


class CellCycleRequest(BaseModel):
    """The cycle an external cell must run next: one motion command per motion of the task."""

    job_id: int
    cycle_index: int
    task: dict[str, Any]
    motions: list[dict[str, Any]]
    thermal_model: dict[str, Any] = Field(
        description="the job's thermal model with its T_max: a spline command's resource_ks are seconds "
        "of budget over this model's limits, so the cell's controller plans its splines with it"
    )
    requested_at: str


class CellSegment(BaseModel):
    """When one segment of the cycle ran, as the controller timed it (s from the cycle start)."""

    model_config = ConfigDict(extra="forbid", strict=True)  # true is not 1, "4" is not 4

    kind: Literal["motion", "pause", "plc_wait", "gripper"]
    label: str = Field("", max_length=120, pattern=NO_CONTROL, description="no control characters")
    start_s: float = Field(ge=0, lt=3600, allow_inf_nan=False)
    end_s: float = Field(ge=0, lt=3600, allow_inf_nan=False)
    motion_index: int | None = Field(None, ge=0, le=10_000, description="for motions: its index in the task")

    @model_validator(mode="after")
    def _ordered(self) -> CellSegment:
        if self.end_s < self.start_s:
            raise ValueError(f"end_s: {self.end_s} is before start_s {self.start_s}")
        if (self.kind == "motion") != (self.motion_index is not None):
            raise ValueError("motion_index: given for motions, and only for them")
        return self


class CellMeasurement(BaseModel):
    """What the controller recorded of one cycle, sampled at its period (N samples, n = 6 joints)."""

    model_config = ConfigDict(extra="forbid", strict=True)  # true is not 1, "4" is not 4

    cycle_index: int = Field(ge=0, le=10**9)
    cycle_time_s: float = Field(gt=0, lt=3600)
    t_s: list[float] = Field(min_length=2, max_length=2_000_000, description="(N,) s from the cycle start")
    qd_rad_s: list[list[float]] = Field(min_length=2, description="(N, 6) rad/s")
    torque_nm: list[list[float]] = Field(min_length=2, description="(N, 6) N·m")
    q_rad: list[list[float]] | None = Field(None, description="(N, 6) rad, optional")
    motion_durations_s: list[float] | None = None
    segments: list[CellSegment] | None = Field(
        None,
        max_length=10_000,
        description="the cycle's segments in order; without them each motion's peak torque is the"
        " cycle's and PLC waits count as measured, not at their mean",
    )

    @model_validator(mode="after")
    def _shapes(self) -> CellMeasurement:
        n = len(self.t_s)
        for name in ("qd_rad_s", "torque_nm", "q_rad"):
            rows = getattr(self, name)
            if rows is None:
                continue
            if len(rows) != n:
                raise ValueError(f"{name}: {len(rows)} samples, t_s has {n}")
            if any(len(r) != 6 for r in rows):
                raise ValueError(f"{name}: every sample needs 6 joint values")
        if any(b <= a for a, b in zip(self.t_s, self.t_s[1:], strict=False)):
            raise ValueError("t_s: must increase strictly")
        if self.t_s[0] != 0:
            raise ValueError(f"t_s: seconds from the cycle start, so the first is 0, got {self.t_s[0]}")

        for name in ("t_s", "qd_rad_s", "torque_nm", "q_rad", "motion_durations_s"):
            v = getattr(self, name)
            if v is None:
                continue
            flat = v if name in ("t_s", "motion_durations_s") else [x for r in v for x in r]
            if not all(math.isfinite(x) for x in flat):
                raise ValueError(f"{name}: values must be finite")
        return self
