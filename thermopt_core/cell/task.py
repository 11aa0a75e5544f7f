"""The task format: a cyclic sequence of motions, pauses, PLC waits and gripper events.

A task is a JSON document (``docs/tasks.md``) validated by the pydantic models below. Joint
positions are in radians, times in seconds, masses in kilograms. The robot starts the cycle
at ``start`` and every cycle must end where it started.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .._json import DuplicateKeyError, strict_loads
from ..errors import InvalidInput, ThermoptError
from ..path import JointPath, LinearPath, ViaPointPath, check_path_limits
from ..profiles import MotionDescriptor
from ..robot import JointLimitError, Payload, RobotModel

__all__ = [
    "Task",
    "TaskError",
    "Motion",
    "Pause",
    "PlcWait",
    "Gripper",
    "Segment",
    "Descriptor",
    "load_task",
    "ResolvedMotion",
    "Hold",
]

_PROBLEM_SEP = " | "

# Bounds at submission: every task a cell runs is sampled at the controller period (4 ms), so the
# time a cycle can take, and therefore its sample count, is bounded before anything is computed.
MIN_DESCRIPTOR_PCT = 1.0  # a motion at 1 % of the nominal limits is already ~100x slower
MAX_SEGMENTS = 200
MAX_POSES = 200
# No robot joint turns 16 revolutions: a larger value is a typo (1e200 passed the finite check and
# overflowed the path's polynomials into an internal error).
MAX_JOINT_RAD = 100.0
MAX_VIA_POINTS = 32
_HOLD_SAMPLES = 33  # gravity checked at these path points for a carried part
MAX_SEGMENT_S = 600.0  # one pause, PLC wait (mean, spread, floor) or gripper action
MAX_HOLDS_S = 900.0  # every non-motion segment of one cycle together, at its longest draw (225k samples)
MAX_DESCRIPTION_CHARS = 4000
MAX_NAME_CHARS = 80
# Names are shown, logged and used as file names: printable text, no control characters (NUL).
_NAME_PATTERN = r"^[^\x00-\x1f\x7f]*$"

Name = Annotated[str, Field(min_length=1, max_length=MAX_NAME_CHARS, pattern=_NAME_PATTERN)]
Seconds = Annotated[float, Field(ge=0, le=MAX_SEGMENT_S)]
JointValue = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_JOINT_RAD, le=MAX_JOINT_RAD)]
JointVector = Annotated[list[JointValue], Field(min_length=6, max_length=6)]
PoseRef = Name | JointVector


class TaskError(ThermoptError, ValueError):
    """A task that cannot be used; ``problems`` lists (field, message) pairs."""

    def __init__(self, problems: list[tuple[str, str]]) -> None:
        self.problems = problems
        super().__init__("; ".join(f"{loc}: {msg}" for loc, msg in problems))


class _Strict(BaseModel):
    # No NaN or infinity anywhere in a task: an infinite pause is no cycle, and JSON cannot hold it.
    # strict: a boolean or a string is not a number (``"mass_kg": true`` names the field).
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


class Descriptor(_Strict):
    """A VAL3-style motion descriptor: accel, vel, decel in % of the nominal joint limits."""

    accel: float = Field(100.0, ge=MIN_DESCRIPTOR_PCT, le=300)
    vel: float = Field(100.0, ge=MIN_DESCRIPTOR_PCT, le=100)
    decel: float = Field(100.0, ge=MIN_DESCRIPTOR_PCT, le=300)

    @model_validator(mode="after")
    def _all_or_none(self) -> Descriptor:
        # A partial descriptor ({"accel": 35}) is almost always a typo, and the missing fields
        # would silently be VAL3's 100 %: give all three, or none for VAL3's default.
        missing = [f for f in ("accel", "vel", "decel") if f not in self.model_fields_set]
        if self.model_fields_set and missing:
            raise ValueError(f"give accel, vel and decel (missing {', '.join(missing)}), or no descriptor")
        return self

    def to_motion_descriptor(self) -> MotionDescriptor:
        return MotionDescriptor(self.accel, self.vel, self.decel)


class Motion(_Strict):
    """A point-to-point motion to ``target`` (a pose name or 6 joint values, rad).

    ``path`` is ``joint`` (straight in joint space) or ``via`` (a C² spline through ``via``).
    """

    kind: Literal["motion"] = "motion"
    name: Name | None = None
    target: PoseRef
    path: Literal["joint", "via"] = "joint"
    via: list[PoseRef] = Field(default_factory=list, max_length=MAX_VIA_POINTS)
    descriptor: Descriptor = Field(default_factory=Descriptor)

    @model_validator(mode="after")
    def _via_matches_path(self) -> Motion:
        if self.path == "via" and not self.via:
            raise InvalidInput("path 'via' needs at least one via point")
        if self.path == "joint" and self.via:
            raise InvalidInput("via points are only used with path 'via'")
        return self


class Pause(_Strict):
    """A fixed pause (s) with the robot at rest."""

    kind: Literal["pause"] = "pause"
    name: Name | None = None
    duration_s: Seconds

    @property
    def longest_s(self) -> float:
        return self.duration_s


class PlcWait(_Strict):
    """Waiting for the PLC (a machine tool ready, a conveyor): a random duration (s) per cycle.

    ``normal``: mean ± std, truncated at ``min_s``; ``uniform``: between mean ± std.
    """

    kind: Literal["plc_wait"] = "plc_wait"
    name: Name | None = None
    mean_s: Seconds
    std_s: Seconds = 0.0
    min_s: Seconds = 0.0
    distribution: Literal["normal", "uniform"] = "normal"

    @model_validator(mode="after")
    def _floor_inside_draws(self) -> PlcWait:
        # A floor may cut into the distribution (a wait of "about 0.1 s, at least 0.3 s"), but
        # one above every draw makes each wait min_s exactly: mean_s and min_s swapped, most likely.
        top = self.mean_s + (6.0 * self.std_s if self.distribution == "normal" else self.std_s)
        if self.min_s > self.mean_s and self.min_s >= top:
            raise ValueError(
                f"min_s ({self.min_s:g} s) is above every draw of mean_s {self.mean_s:g} s ± std_s "
                f"{self.std_s:g} s ({self.distribution}): each wait would be min_s exactly; give "
                "mean_s at least min_s (were the two swapped?)"
            )
        return self

    @property
    def longest_s(self) -> float:
        """The longest draw counted at submission: mean + 6σ (normal) or mean + σ (uniform)."""
        spread = 6.0 * self.std_s if self.distribution == "normal" else self.std_s
        return max(self.min_s, self.mean_s + spread)

    @property
    def expected_s(self) -> float:
        """E[max(min_s, X)], the mean duration a cell draws: the floor lifts the mean when it
        cuts into the distribution (normal: a + (μ−a)Φ(z) + σφ(z), z = (μ−a)/σ)."""
        mu, sd, a = self.mean_s, self.std_s, self.min_s
        if sd == 0:
            return max(mu, a)
        if self.distribution == "normal":
            z = (mu - a) / sd
            cdf = 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))
            pdf = math.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)
            return a + (mu - a) * cdf + sd * pdf
        lo, hi = mu - sd, mu + sd
        if a <= lo:
            return mu
        if a >= hi:
            return a
        below = (a - lo) / (hi - lo)
        return below * a + (1.0 - below) * 0.5 * (a + hi)


MAX_PART_KG = 50.0  # the heaviest part a task may declare (and the optimiser may identify)


class Gripper(_Strict):
    """Grip or release a part; changes the payload carried from here on.

    ``mass_kg`` is the part's true mass; ``declared_mass_kg`` is what the planner is told
    (``None``: the truth). ``duration_s`` is the gripper's actuation time.
    """

    kind: Literal["gripper"] = "gripper"
    name: Name | None = None
    action: Literal["grip", "release"]
    mass_kg: float = Field(0.0, ge=0, le=MAX_PART_KG)
    declared_mass_kg: float | None = Field(None, ge=0, le=MAX_PART_KG)
    com_offset_m: float = Field(0.05, ge=0, le=1.0)
    duration_s: Seconds = 0.0

    @property
    def longest_s(self) -> float:
        return self.duration_s

    @property
    def declared_kg(self) -> float:
        """The mass the planner is told (the truth when nothing else is declared)."""
        return self.mass_kg if self.declared_mass_kg is None else self.declared_mass_kg

    @model_validator(mode="after")
    def _release_carries_nothing(self) -> Gripper:
        if self.action == "release" and (self.mass_kg > 0 or self.declared_mass_kg is not None):
            field = "mass_kg" if self.mass_kg > 0 else "declared_mass_kg"
            raise ValueError(
                f"{field} on a release: a release carries no part (remove it, or make it a grip)"
            )
        return self


Segment = Annotated[Motion | Pause | PlcWait | Gripper, Field(discriminator="kind")]


def _coinciding(poses: np.ndarray, via: list[str]) -> str | None:
    """The first two consecutive points of a via path (poses (K, n): start, vias, target) that are
    the same pose, named by the task's entries; None if none."""
    names = ["the start", *[f"via[{k}] ({v!r})" for k, v in enumerate(via)], "the target"]
    same = np.flatnonzero(np.linalg.norm(np.diff(poses, axis=0), axis=1) < 1e-9)
    return None if same.size == 0 else f"{names[same[0]]} and {names[same[0] + 1]}"


class Task(_Strict):
    """A cyclic robot task."""

    name: Name
    description: str = Field("", max_length=MAX_DESCRIPTION_CHARS)
    robot: Literal["rx90"] = "rx90"
    poses: dict[Name, JointVector] = Field(default_factory=dict, max_length=MAX_POSES)
    start: PoseRef
    cycle: list[Segment] = Field(min_length=1, max_length=MAX_SEGMENTS)

    @field_validator("poses")
    @classmethod
    def _finite_poses(cls, poses: dict[str, list[float]]) -> dict[str, list[float]]:
        for name, q in poses.items():
            if not all(math.isfinite(x) for x in q):
                raise InvalidInput(f"pose {name!r} has a non-finite joint value")
        return poses

    @model_validator(mode="after")
    def _references_and_shape(self) -> Task:
        problems: list[tuple[str, str]] = []

        def check(ref: PoseRef, loc: str) -> None:
            if isinstance(ref, str) and ref not in self.poses:
                known = ", ".join(sorted(self.poses)) or "none defined"
                problems.append((loc, f"unknown pose {ref!r} (known poses: {known})"))

        check(self.start, "start")
        held: int | None = None
        for i, seg in enumerate(self.cycle):
            if isinstance(seg, Motion):
                check(seg.target, f"cycle[{i}].target")
                for k, v in enumerate(seg.via):
                    check(v, f"cycle[{i}].via[{k}]")
            elif isinstance(seg, Gripper) and seg.action == "grip":
                if held is not None:
                    problems.append(
                        (
                            f"cycle[{i}]",
                            f"a grip while the part gripped at cycle[{held}] is held; release it first",
                        )
                    )
                held = i
            elif isinstance(seg, Gripper):
                if held is None:
                    problems.append(
                        (
                            f"cycle[{i}]",
                            "a release with no part held (nothing gripped before it in the cycle)",
                        )
                    )
                held = None
        if held is not None:
            # Every cycle starts empty-handed: a part still held at its end would be carried,
            # unmodelled, through the next cycle's first motions.
            problems.append(
                (
                    f"cycle[{held}]",
                    "the part gripped here is still held at the end of the cycle; release it "
                    "before the cycle closes (each cycle starts with nothing gripped)",
                )
            )
        if not any(isinstance(s, Motion) for s in self.cycle):
            problems.append(("cycle", "a cycle needs at least one motion"))
        holds = sum(s.longest_s for s in self.cycle if not isinstance(s, Motion))
        if holds > MAX_HOLDS_S:
            problems.append(
                (
                    "cycle",
                    f"its pauses, PLC waits and gripper actions add up to {holds:.0f} s at their longest;"
                    f" at most {MAX_HOLDS_S:.0f} s per cycle",
                )
            )
        if problems:
            raise InvalidInput(_PROBLEM_SEP.join(f"{loc}: {msg}" for loc, msg in problems))
        return self

    # ----- resolution ---------------------------------------------------------------------
    def pose(self, ref: PoseRef) -> np.ndarray:
        """Joint positions (rad), (6,), of a pose name or literal vector."""
        return np.asarray(self.poses[ref] if isinstance(ref, str) else ref, dtype=float)

    @property
    def motions(self) -> list[tuple[int, Motion]]:
        """(index in the cycle, motion) of every motion, in order."""
        return [(i, s) for i, s in enumerate(self.cycle) if isinstance(s, Motion)]

    def resolve(self, robot: RobotModel | None = None) -> list[ResolvedMotion]:
        """Every motion with its start, path and the payloads (true, declared) it carries.

        With ``robot``, each path is checked against the joint limits and the cycle closure
        is verified; problems raise :class:`TaskError` naming the field.
        """
        problems: list[tuple[str, str]] = []
        q = self.pose(self.start)
        true_kg, declared_kg, com = 0.0, 0.0, 0.05
        grip: int | None = None
        out: list[ResolvedMotion] = []
        if robot is not None:
            try:
                robot.check_configuration(q, "start")
            except JointLimitError as exc:
                problems.append(("start", str(exc).removeprefix("start: ")))
        for i, seg in enumerate(self.cycle):
            if isinstance(seg, Gripper):
                if seg.action == "grip":
                    true_kg = seg.mass_kg
                    declared_kg = seg.declared_kg
                    com = seg.com_offset_m
                    grip = i
                else:
                    true_kg = declared_kg = 0.0
                    grip = None
                continue
            if not isinstance(seg, Motion):
                continue
            target = self.pose(seg.target)
            if seg.path == "joint":
                path: JointPath = LinearPath(q, target)
            else:
                poses = np.vstack([q, *[self.pose(v) for v in seg.via], target])
                same = _coinciding(poses, seg.via)
                if same is not None:  # (ViaPointPath would count path points, not the task's entries)
                    problems.append((f"cycle[{i}].via", f"{same} are the same pose; remove one"))
                    q = target  # the next motion starts there all the same
                    continue
                path = ViaPointPath(poses)
            if np.allclose(q, target) and seg.path == "joint":
                problems.append((f"cycle[{i}].target", "the motion does not move (target equals its start)"))
            elif robot is not None:
                try:
                    check_path_limits(robot, path, f"cycle[{i}]")
                except JointLimitError as exc:
                    problems.append((f"cycle[{i}]", str(exc).removeprefix(f"cycle[{i}]: ")))
            out.append(ResolvedMotion(i, seg, path, true_kg, declared_kg, com, grip))
            q = target
        if not np.allclose(q, self.pose(self.start), atol=1e-9):
            problems.append(("cycle", "the cycle must end where it starts (add a motion back to 'start')"))
        if robot is not None and not problems:
            problems += self._unholdable(robot, out)
        if problems:
            raise TaskError(problems)
        return out

    def _unholdable(
        self, robot: RobotModel, motions: list[ResolvedMotion], true_mass: bool = False
    ) -> list[tuple[str, str]]:
        """Declared parts whose weight alone is over a joint's peak torque somewhere on a path
        carrying them: no speed makes such a motion possible (report eq. 23 at q̇ = q̈ = 0), so the
        task is refused naming the grip's field. Only what the planner is told is checked: an
        under-declared part's true mass is the cell's to reveal (the optimiser identifies it and
        stops with a reason when no speed can carry it). ``true_mass``: the parts' true masses on
        ``robot`` instead (the simulated cell's truth, :meth:`unholdable_true_parts`)."""
        problems: list[tuple[str, str]] = []
        seen: set[int] = set()
        carrying: dict[tuple[float, float], RobotModel] = {}  # (kg, com) → the robot with that part
        lam = np.linspace(0.0, 1.0, _HOLD_SAMPLES)
        # every motion carrying a part (its path sampled), every hold of one (where it stands)
        places = [
            (
                m.grip_index,
                m.true_payload_kg,
                m.declared_payload_kg,
                m.payload_com_m,
                m.path.sample(lam).q,
                f"cycle[{m.index}] ('{m.label}')",
            )
            for m in motions
        ]
        places += [
            (
                h.grip_index,
                h.true_payload_kg,
                h.declared_payload_kg,
                h.payload_com_m,
                h.q[None],
                f"cycle[{h.cycle_index}] (at rest)",
            )
            for h in self.holds()
        ]
        for grip_index, true_kg, declared_kg, com, q, where in places:
            kg = true_kg if true_mass else declared_kg
            if grip_index is None or kg <= 0 or grip_index in seen:
                continue
            grip = self.cycle[grip_index]
            assert isinstance(grip, Gripper)
            field = "mass_kg" if true_mass or grip.declared_mass_kg is None else "declared_mass_kg"
            if (kg, com) not in carrying:
                carrying[kg, com] = robot.with_payload(Payload.point_mass(kg, com))
            over = np.abs(carrying[kg, com].gravity(q)) / robot.peak_torque
            k, j = np.unravel_index(int(np.argmax(over)), over.shape)
            if over[k, j] > 1.0:
                seen.add(grip_index)
                torque = over[k, j] * robot.peak_torque[j]
                problems.append(
                    (
                        f"cycle[{grip_index}].{field}",
                        f"the robot cannot hold {kg:g} kg at {com:g} m beyond the flange on {where}: "
                        f"{robot.joint_names[j]}'s gravity torque {torque:.0f} N·m is over its "
                        f"{robot.peak_torque[j]:.0f} N·m peak at any speed; lower the mass or com_offset_m",
                    )
                )
        return problems

    def unholdable_true_parts(self, true_robot: RobotModel) -> list[tuple[str, str]]:
        """(field, reason) of every part whose *true* weight alone is over a joint's peak torque on
        ``true_robot`` somewhere on a path carrying it or where it is held: a simulated cell with no
        steady state."""
        return self._unholdable(true_robot, self.resolve(), true_mass=True)

    def holds(self) -> list[Hold]:
        """Every non-motion segment of positive duration as the robot at rest: where it stands and
        what it carries. PLC waits take their mean, floor included (their draw is the cell's
        business)."""
        out: list[Hold] = []
        q = self.pose(self.start)
        true_kg, declared_kg, com = 0.0, 0.0, 0.05
        grip: int | None = None
        for i, seg in enumerate(self.cycle):
            if isinstance(seg, Motion):
                q = self.pose(seg.target)
                continue
            if isinstance(seg, Gripper):
                if seg.action == "grip":
                    true_kg = seg.mass_kg
                    declared_kg = seg.declared_kg
                    com = seg.com_offset_m
                    grip = i
                else:
                    true_kg = declared_kg = 0.0
                    grip = None
                duration = seg.duration_s
            elif isinstance(seg, PlcWait):
                duration = seg.expected_s
            else:
                duration = seg.duration_s
            if duration > 0:
                out.append(Hold(q.copy(), duration, true_kg, declared_kg, com, grip, i))
        return out

    @classmethod
    def from_file(cls, path: str | Path) -> Task:
        return load_task(Path(path).read_text(), source=str(path))


@dataclass(frozen=True)
class Hold:
    """The robot at rest at ``q`` (6,) rad for ``duration_s``, carrying a part (true and declared
    kg; ``grip_index``: the cycle index of the grip that took it, None: nothing carried), the
    segment at ``cycle_index``."""

    q: np.ndarray
    duration_s: float
    true_payload_kg: float
    declared_payload_kg: float
    payload_com_m: float
    grip_index: int | None = None
    cycle_index: int | None = None


class ResolvedMotion:
    """A motion of a task with its geometric path and the payloads it carries (``grip_index``:
    the cycle index of the grip that took the part, None: nothing carried)."""

    def __init__(
        self,
        index: int,
        motion: Motion,
        path: JointPath,
        true_kg: float,
        declared_kg: float,
        com_m: float,
        grip_index: int | None = None,
    ) -> None:
        self.index = index
        self.grip_index = grip_index
        self.motion = motion
        self.path = path
        self.true_payload_kg = true_kg
        self.declared_payload_kg = declared_kg
        self.payload_com_m = com_m

    @property
    def label(self) -> str:
        return self.motion.name or f"cycle[{self.index}]"


def _loc(err: dict[str, Any]) -> str:
    out = ""
    loc = err["loc"]
    for k, part in enumerate(loc):
        if part == "[key]":
            continue  # pydantic's marker after a mapping key that is itself wrong
        if isinstance(part, str) and k + 1 < len(loc) and loc[k + 1] == "[key]":
            out += f"[{json.dumps(part, ensure_ascii=False)}] (the name)"
        elif isinstance(part, int):
            out += f"[{part}]"
        elif part in ("motion", "pause", "plc_wait", "gripper"):
            continue  # the discriminator tag pydantic adds to union members
        elif isinstance(part, str) and (
            part in ("str", "float") or part.startswith(("list[", "constrained-"))
        ):
            continue  # the branch of a union (a pose name or 6 joint values) pydantic tried
        else:
            out += f".{part}" if out else str(part)
    return out or "task"


def load_task(data: str | dict[str, Any], source: str = "task") -> Task:
    """Parse and validate a task from JSON text or a dict; :class:`TaskError` names each bad field."""
    if isinstance(data, str):
        try:
            data = strict_loads(data)
        except DuplicateKeyError as exc:
            raise TaskError([(source, str(exc))]) from None
        except json.JSONDecodeError as exc:
            raise TaskError([(source, f"not valid JSON: {exc.msg} at line {exc.lineno}")]) from None
        except RecursionError:
            raise TaskError([(source, "JSON nested too deeply to be a task")]) from None
    try:
        return Task.model_validate(data)
    except ValidationError as exc:
        problems = []
        for err in exc.errors(include_url=False):
            msg = err["msg"].removeprefix("Value error, ")
            loc = _loc(err)
            if err["type"] == "value_error" and loc == "task" and ": " in msg:
                # Task-level checks report several "field: message" problems in one error.
                problems += [tuple(p.split(": ", 1)) for p in msg.split(_PROBLEM_SEP)]
            else:
                problems.append((loc, msg))
        raise TaskError(_union_problems(problems)) from None


_POSE_LOC = re.compile(r"^(start|cycle\[\d+\]\.(target|via\[\d+\]))$")


def _union_problems(problems: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """A pose is a name or 6 joint values: report the branch the input was meant for, once."""
    out: list[tuple[str, str]] = []
    for loc, msg in problems:
        if not _POSE_LOC.match(loc):
            if (loc, msg) not in out:
                out.append((loc, msg))
            continue
        if msg.startswith("Input should be a valid string") and any(
            other.startswith(loc + "[") for other, _ in problems
        ):
            continue  # joint values with a bad element: the element's problem stands
        if msg.startswith(("Input should be a valid string", "Input should be a valid list")):
            msg = "expected a pose name or 6 joint values (rad)"
        if (loc, msg) not in out:
            out.append((loc, msg))
    return out
