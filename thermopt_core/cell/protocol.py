"""What an optimiser sends to a cell and what it gets back (report §3.3, Table 1).

The optimisers only ever talk to a :class:`Cell`: they send a :class:`CycleCommand` — one
:class:`MotionCommand` per motion of the task — and receive a :class:`CycleMeasurement`, what
a real controller records: the cycle time and the joint positions, velocities and torques
sampled at the controller period. The simulator adds a separate :class:`TrueThermalState`
for evaluation only; an adapter to a real cell leaves it ``None``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..errors import InvalidInput
from .task import MAX_PART_KG, Descriptor, Task

# The largest share of a motion's limits a spline command may keep free (what the planner's
# model misses there can be most of the torque: an undeclared part on a lightly loaded joint).
MAX_LIMIT_MARGIN = 0.85

__all__ = [
    "Cell",
    "CycleCommand",
    "CycleMeasurement",
    "MotionCommand",
    "SegmentRecord",
    "TemperatureReadings",
    "TrueThermalState",
]


class MotionCommand(BaseModel):
    """How the controller generates one motion.

    ``bzb``: a bang-zero-bang profile with ``descriptor``. ``spline``: the optimal profile of
    sub-problem (6) for the thermal resource ``resource_ks`` (K·s per thermal point; ``None``:
    the motion alone respects T_max), solved by the controller with its own models.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    generator: Literal["bzb", "spline"] = "bzb"
    descriptor: Descriptor | None = None
    resource_ks: tuple[float, ...] | None = None
    knots: int = Field(30, ge=3, le=400)
    zero_end_acceleration: bool = False
    # Fraction of each joint's velocity and peak torque the spline keeps free: a margin for what
    # the planner's model gets wrong (friction, an undeclared part).
    limit_margin: float = Field(1e-3, ge=0, le=MAX_LIMIT_MARGIN)
    # The part's mass (kg) the controller plans this motion with, when the optimiser identified
    # it from the measured torques (the task's declaration may be wrong); None: the declaration.
    payload_kg: float | None = Field(None, ge=0, le=MAX_PART_KG)

    @model_validator(mode="after")
    def _fields_match_generator(self) -> MotionCommand:
        if self.generator == "spline" and self.descriptor is not None:
            raise InvalidInput("descriptor: only used by the 'bzb' generator")
        if self.generator == "bzb" and self.resource_ks is not None:
            raise InvalidInput("resource_ks: only used by the 'spline' generator")
        return self


class CycleCommand(BaseModel):
    """One command per motion of the task, in cycle order; ``None`` entries keep the task's own."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    motions: tuple[MotionCommand | None, ...] = ()

    @classmethod
    def nominal(cls) -> CycleCommand:
        """Every motion as the task file describes it (its bang-zero-bang descriptor)."""
        return cls()

    @classmethod
    def bang_zero_bang(cls, descriptors: list[Descriptor]) -> CycleCommand:
        return cls(motions=tuple(MotionCommand(generator="bzb", descriptor=d) for d in descriptors))

    @classmethod
    def resources(cls, resources_ks: np.ndarray, **kwargs: Any) -> CycleCommand:
        """Spline motions with resources (K·s), one row per motion, one column per thermal point."""
        return cls(
            motions=tuple(
                MotionCommand(generator="spline", resource_ks=tuple(float(x) for x in row), **kwargs)
                for row in np.atleast_2d(resources_ks)
            )
        )

    def for_task(self, task: Task) -> tuple[MotionCommand, ...]:
        """The command of every motion, defaults filled from the task."""
        motions = task.motions
        if self.motions and len(self.motions) != len(motions):
            raise InvalidInput(
                f"motions: the task {task.name!r} has {len(motions)} motions, "
                f"the command gives {len(self.motions)}"
            )
        out = []
        for k, (_, m) in enumerate(motions):
            cmd = self.motions[k] if self.motions else None
            out.append(cmd if cmd is not None else MotionCommand(generator="bzb", descriptor=m.descriptor))
        return tuple(out)


@dataclass(frozen=True)
class SegmentRecord:
    """When a segment of the cycle ran: ``kind``, ``label``, [start_s, end_s) from cycle start."""

    kind: str
    label: str
    start_s: float
    end_s: float
    motion_index: int | None = None  # index among the task's motions, for motions


@dataclass(frozen=True)
class TrueThermalState:
    """Simulator-only truth after a cycle (°C, per representative point): never seen by optimisers."""

    current_c: np.ndarray  # transient temperature at the end of the cycle
    stabilised_c: np.ndarray  # the plant's fixed point if this cycle repeated forever
    max_transient_c: np.ndarray  # highest current temperature since the cell started


@dataclass(frozen=True)
class TemperatureReadings:
    """Motor temperature readings of a cycle: ``t_s`` (K,) time stamps (s since the cell started),
    ``values_c`` (K, m) °C per representative point (NaN: no reading), ``ambient_c`` (K,) °C."""

    t_s: np.ndarray
    values_c: np.ndarray
    ambient_c: np.ndarray

    def __post_init__(self) -> None:
        t = np.atleast_1d(np.asarray(self.t_s, dtype=float))
        v = np.asarray(self.values_c, dtype=float)
        a = np.atleast_1d(np.asarray(self.ambient_c, dtype=float))
        if v.ndim == 1:
            v = v[None, :]
        if v.ndim != 2 or v.shape[0] != t.size or a.shape != t.shape:
            raise ValueError(
                f"temperatures: t_s {t.shape}, values_c {v.shape} and ambient_c {a.shape} "
                "must be (K,), (K, m), (K,)"
            )
        if t.size and (np.any(~np.isfinite(t)) or np.any(np.diff(t) < 0)):
            raise ValueError("temperatures.t_s: time stamps must be finite and non-decreasing")
        if np.any(~np.isfinite(a)):
            raise ValueError("temperatures.ambient_c: values must be finite")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "values_c", v)
        object.__setattr__(self, "ambient_c", a)


@dataclass(frozen=True)
class CycleMeasurement:
    """One executed cycle as the controller records it.

    ``t`` (N,) s from the cycle start; ``q``, ``qd``, ``torque`` (N, n) in rad, rad/s, N·m,
    sampled at the controller period (torques and velocities with sensor noise). ``temperatures``: the
    motor temperature readings taken during the cycle and ``ambient_c`` the workshop's temperature, when the
    cell reports them (optional: None otherwise).
    """

    cycle_index: int
    cycle_time_s: float
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    torque: np.ndarray
    segments: tuple[SegmentRecord, ...]
    motion_durations_s: tuple[float, ...]
    events: tuple[str, ...] = ()
    truth: TrueThermalState | None = None
    info: dict[str, Any] = field(default_factory=dict)
    temperatures: TemperatureReadings | None = None
    ambient_c: float | None = None


@runtime_checkable
class Cell(Protocol):
    """A robot cell that runs one cycle per call: the simulator, or an adapter to real hardware."""

    @property
    def task(self) -> Task: ...

    def execute(self, command: CycleCommand | None = None) -> CycleMeasurement:
        """Run one cycle with ``command`` (``None``: the task's nominal motions) and measure it."""
        ...
