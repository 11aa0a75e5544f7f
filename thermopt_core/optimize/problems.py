"""The two problems of report §6.3–6.4 as parameter vectors ↔ cycle commands, plus their models.

Both are driven through the :class:`~thermopt_core.cell.Cell` protocol only. A problem maps a
parameter vector x to a :class:`CycleCommand`, gives its bounds and nominal start, and — from
the planner's own robot and thermal models — *predicts* what a cycle with x would measure
(cycle time, constraints). The predictions drive the safety screen and the model-based start;
the measurements decide.

Constraints, for every thermal point k (eq. 7 divided by t_c and the point's budget):

    c_k = (T_up,k − T_max,k) / (T_max,k − γ_k − T_amb,k) ≤ 0

with T_up the identified model's upper prediction bound at the problem's ``confidence``
(0: the report's point estimate) applied to the measured torques and velocities; then, for
every motion i, its hard limits from the controller's samples in that motion's window:

    max_t |Γ_j(t)| / Γ_peak,j − 1 ≤ 0   and   max_t |q̇_j(t)| / q̇_max,j − 1 ≤ 0

in both problems: a limit is a constraint, never only a report.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..cell import CycleCommand, CycleMeasurement, MotionPlanner, Task
from ..cell.task import MAX_PART_KG, Descriptor, PlcWait
from ..errors import InvalidInput
from ..profiles import HARDWARE_MAX_PERCENT, InfeasibleBudgetError, Profile, ProfileSample
from ..robot import CONTROLLER_PERIOD_S, RobotModel
from ..thermal import ThermalModel
from ..thermal.model import cycle_integrals
from .measured import (
    measured_constraints,
    measured_mean_abs_velocity,
    measured_mean_squares,
    motion_joint_peaks,
    thermal_upper,
)
from .wait_holds import HoldRates, sample_window

__all__ = ["CellProblem", "BangZeroBangTuning", "Prediction", "MotionTerms"]

# Lowest descriptor percentages the tuning may try (a crawl; the nominal is far above).
_MIN_PERCENT = {"accel": 5.0, "vel": 5.0, "decel": 5.0}


def _ticks(duration_s: float) -> np.ndarray:
    """The controller's ticks within a motion (s): k·period for k < duration / period, at least 0."""
    dt = CONTROLLER_PERIOD_S
    return np.arange(max(1, math.ceil(duration_s / dt - 1e-9))) * dt


@dataclass(frozen=True)
class MotionTerms:
    """One motion's part of a cycle prediction: its duration (s), ∫Γ² dt and ∫q̇² dt ((n,), the
    terms of eq. 1's means), its limits (2,): max |Γ|/Γ_peak − 1, max |q̇|/q̇_max − 1, the same
    per joint before the max, as ratios (2, n): max_t |Γ_j|/Γ_peak,j and max_t |q̇_j|/q̇_max,j
    (the modifier corrects each joint by its own measured factor), and ∫|q̇| dt (n,) for the
    band's discrepancy term (None: not known)."""

    duration_s: float
    sq_torque: np.ndarray
    sq_velocity: np.ndarray
    limits: np.ndarray
    joint_ratios: np.ndarray | None = None
    abs_velocity: np.ndarray | None = None


@dataclass(frozen=True)
class Prediction:
    """What the models expect a cycle to measure: t_c (s), constraints c (m,), temperatures (°C)."""

    cycle_time_s: float
    constraints: np.ndarray
    temperature_c: np.ndarray
    # False: the controller cannot even plan the command (a spline budget no duration meets); the
    # constraints then read +1 and the cycle time is the nominal's, and it must never run.
    plannable: bool = True
    # (2N, n) per joint, the ratios behind the limit constraints (torque rows of the N motions,
    # then velocity rows): limit row r is max_j joint_ratios[r, j] − 1. None when not known.
    joint_ratios: np.ndarray | None = None


class CellProblem(ABC):
    """A parameterisation of a task's cycle for the global optimiser.

    Constraints, in this order: one per thermal point (eq. 7 on the upper bound at
    ``confidence``), then one peak-torque and one joint-velocity limit per motion (measured in
    the motion's own window, so the model's offset learnt there is that motion's: its payload,
    its configuration). ``confidence`` in [0, 1): 0 is the report's point estimate.
    """

    name: str = ""
    model_start_evaluations: int = 2000  # model predictions the model-based start may use
    # When set, every model-based start searches with this many predictions of search_model()
    # (a cheap model); otherwise a budget that grows with the dimension.
    search_evaluations: int | None = None

    def __init__(
        self, task: Task, planner_robot: RobotModel, thermal: ThermalModel, confidence: float = 0.95
    ) -> None:
        if not (isinstance(confidence, int | float) and (confidence == 0.0 or 0.5 <= confidence < 1.0)):
            raise InvalidInput(
                f"confidence: 0 (the point estimate) or in [0.5, 1) (an upper bound), got {confidence!r}"
            )
        self.task = task
        self.thermal = thermal
        self.confidence = float(confidence)
        self.planner = MotionPlanner(planner_robot, thermal)
        self.motions = task.resolve(planner_robot)
        # The PLC waits' means (the task's declaration), for the mean cycle's temperature.
        self._wait_means_s = [w.expected_s for w in task.cycle if isinstance(w, PlcWait)]
        # What the motors carry through each wait, learnt from the cycles it lasted a tick or more.
        self.hold_rates = HoldRates(len(self._wait_means_s), planner_robot.n_joints)
        self._wait_gravity: list[np.ndarray] | None = None
        self._allowance = np.zeros(self.n_constraints)
        self._holds: tuple[np.ndarray, float] | None = None
        self._part_masses: dict[int, float] = {}

    @property
    def part_masses(self) -> dict[int, float]:
        """{cycle index of a grip: the part mass (kg) the planner's model uses instead of the
        task's declaration} (identified from the measured torques, :mod:`.payload`)."""
        return dict(self._part_masses)

    def set_part_masses(self, masses: dict[int, float]) -> None:
        """Plan and predict with these part masses (grip cycle index → kg) in place of the
        declared ones: every motion and hold carrying the part, and the commands sent to the
        controller (so it plans with them too). Set before the solver runs (it needs one problem)."""
        new = {int(k): float(v) for k, v in masses.items()}
        bad = [k for k, v in new.items() if not (math.isfinite(v) and 0.0 <= v <= MAX_PART_KG)]
        if bad:
            raise InvalidInput(f"part_masses: each in [0, {MAX_PART_KG:g}] kg, got {[new[k] for k in bad]}")
        if new == self._part_masses:
            return
        self._part_masses = new
        self.planner.set_payloads({m.index: new[m.grip_index] for m in self.motions if m.grip_index in new})
        self._models_changed()

    def _models_changed(self) -> None:
        """Drop what was computed from the planner's models (a subclass's caches)."""
        self._holds = None
        self._wait_gravity = None

    def wait_stand_ins(self) -> list[np.ndarray]:
        """Per PLC wait, the rates (3, n) of Γ², q̇², |q̇| through it for a cycle where it was drawn
        as zero ticks (:mod:`.wait_holds`): measured in the cycles it lasted a tick or more, else
        the planner's gravity torque at the pose with the part (declared, or identified)."""
        if self._wait_gravity is None:
            holds = {h.cycle_index: h for h in self.task.holds()}
            n = self.planner.robot.n_joints
            self._wait_gravity = []
            for i, seg in enumerate(self.task.cycle):
                if not isinstance(seg, PlcWait):
                    continue
                rates = np.zeros((3, n))
                hold = holds.get(i)
                if hold is not None:  # (a wait of no expected duration adds nothing either way)
                    rates[0] = self._hold_gravity(hold) ** 2
                self._wait_gravity.append(rates)
        out = []
        for k, gravity in enumerate(self._wait_gravity):
            measured = self.hold_rates.rates(k)
            out.append(gravity if measured is None else measured)
        return out

    def payload_of(self, k: int) -> float | None:
        """The part mass (kg) the command of motion k tells the controller, None: the declared one."""
        return self._part_masses.get(self.motions[k].grip_index)

    @property
    def n_constraints(self) -> int:
        """Thermal points, then a peak-torque and a velocity limit per motion."""
        return len(self.constraint_names)

    @property
    def constraint_names(self) -> list[str]:
        return (
            [f"thermal:{n}" for n in self.thermal.point_names]
            + [f"peak_torque:{m.label}" for m in self.motions]
            + [f"velocity:{m.label}" for m in self.motions]
        )

    @property
    def thermal_slice(self) -> slice:
        return slice(0, self.thermal.n_points)

    @property
    def torque_slice(self) -> slice:
        m, n = self.thermal.n_points, len(self.motions)
        return slice(m, m + n)

    @property
    def velocity_slice(self) -> slice:
        m, n = self.thermal.n_points, len(self.motions)
        return slice(m + n, m + 2 * n)

    def extra_constraints(self, profiles: list[Profile]) -> np.ndarray:
        """Every motion's max |Γ|/Γ_peak − 1, then max |q̇|/q̇_max − 1, by the planner's model."""
        limits = np.array([self.extra_constraints_of(k, p) for k, p in enumerate(profiles)]).reshape(-1, 2)
        return np.concatenate([limits[:, 0], limits[:, 1]])

    def extra_constraints_of(self, k: int, profile: Profile) -> np.ndarray:
        """(2,) motion k's max |Γ|/Γ_peak − 1 and max |q̇|/q̇_max − 1 by the planner's model on the
        controller's ticks, as the cell runs them: not the end instant, where q̇ = 0 with the
        deceleration still on drops the Coulomb term (a one-sample torque step)."""
        return np.max(self.joint_ratios_of(k, profile), axis=1) - 1.0

    def joint_ratios_of(self, k: int, profile: Profile) -> np.ndarray:
        """(2, n) motion k's per-joint max |Γ_j|/Γ_peak,j and max |q̇_j|/q̇_max,j by the planner's
        model on the controller's ticks (:meth:`extra_constraints_of` before the max)."""
        return self._ratios_of(k, profile.sample(_ticks(profile.duration)))

    def _ratios_of(self, k: int, s: ProfileSample) -> np.ndarray:
        """(2, n) :meth:`joint_ratios_of` from motion k's sample on the controller's ticks."""
        robot = self.planner.robot_for(self.motions[k])
        return np.stack(
            [
                np.max(np.abs(s.torque) / robot.peak_torque, axis=0),
                np.max(np.abs(s.qd) / robot.velocity_limit, axis=0),
            ]
        )

    def measured_extra(self, m: CycleMeasurement) -> np.ndarray:
        """The same from the measured torques and velocities of each motion's window (they see
        an undeclared payload, the true friction), sample by sample like the controller's limit
        check: a smoothed peak under-reads a peak narrower than its window (by 2.9 % of a wrist
        joint's peak in 20 ms on a generated task), while the sensor noise makes the raw max
        read high, the safe side, by a few σ whose scatter is in the noise allowance."""
        return np.max(self.measured_joint_ratios(m), axis=1) - 1.0

    def measured_joint_ratios(self, m: CycleMeasurement) -> np.ndarray:
        """(2N, n) per joint, the measured ratios behind :meth:`measured_extra` (torque rows of
        the N motions, then velocity rows), as :attr:`Prediction.joint_ratios`."""
        robot, n = self.planner.robot, len(self.motions)
        torque = motion_joint_peaks(m, m.torque, robot.peak_torque, n, window=1)
        velocity = motion_joint_peaks(m, m.qd, robot.velocity_limit, n, window=1)
        return np.concatenate([torque, velocity])

    def noise_allowance(self) -> np.ndarray:
        """(n_constraints,) how far inside each limit a cycle must measure (and a candidate be
        predicted) to count as inside: a few σ of the measured constraint's scatter on repeated
        cycles, estimated by the optimisation from the cell's own repeats
        (:mod:`~thermopt_core.optimize.noise`) and set with :meth:`set_noise_allowance`; zeros
        until then."""
        return self._allowance.copy()

    def set_noise_allowance(self, allowance: np.ndarray) -> None:
        a = np.asarray(allowance, dtype=float)
        if a.shape != (self.n_constraints,) or not np.all(np.isfinite(a)) or np.any(a < 0):
            raise InvalidInput(f"allowance: need {self.n_constraints} finite values >= 0, got {a!r}")
        self._allowance = a.copy()

    def provisional_thermal(self, m: CycleMeasurement) -> dict[str, Any] | None:
        """What judging ``m``'s thermal rows again needs, when one of its PLC waits was drawn as zero
        ticks before that wait's hold was ever measured (its stand-in is then the planner's gravity
        with the declared part, which a part carried only there cannot correct: a review's 15 kg
        part declared 1 kg read 23.6 K under the truth): the cycle's mean Γ², q̇², |q̇| without those
        waits' stand-ins, and each one's share of the cycle (its expected duration / t_c). None
        when every wait of ``m`` was measured or its hold is known. :meth:`thermal_from_provisional`."""
        waits = [seg for seg in m.segments if seg.kind == "plc_wait"]
        if not self._wait_means_s or len(waits) != len(self._wait_means_s):
            return None
        unknown = []
        for k, seg in enumerate(waits):
            i0, i1 = sample_window(m.t, seg.start_s, seg.end_s)
            if i1 <= i0 and self.hold_rates.rates(k) is None and self._wait_means_s[k] > 0:
                unknown.append(k)
        if not unknown:
            return None
        stand_ins = self.wait_stand_ins()
        for k in unknown:
            stand_ins[k] = np.zeros_like(stand_ins[k])
        i2, v2 = measured_mean_squares(m, self._wait_means_s, stand_ins)
        w = measured_mean_abs_velocity(m, self._wait_means_s, stand_ins)
        t = np.asarray(m.t, dtype=float)
        tc = float(t[-1] - t[0]) + sum(
            mean - (seg.end_s - seg.start_s) for seg, mean in zip(waits, self._wait_means_s, strict=True)
        )
        share = {str(k): (self._wait_means_s[k] - (waits[k].end_s - waits[k].start_s)) / tc for k in unknown}
        return {"i2": i2.tolist(), "v2": v2.tolist(), "w": w.tolist(), "share": share}

    def thermal_from_provisional(self, parts: dict[str, Any]) -> np.ndarray | None:
        """The thermal rows (m,) of a :meth:`provisional_thermal` cycle with the holds as now known;
        None while one of its waits' holds is still unmeasured."""
        i2, v2, w = (np.asarray(parts[k], dtype=float).copy() for k in ("i2", "v2", "w"))
        for k, share in parts["share"].items():
            rates = self.hold_rates.rates(int(k))
            if rates is None:
                return None
            i2 += rates[0] * share
            v2 += rates[1] * share
            w += rates[2] * share
        upper = thermal_upper(self.thermal, i2, v2, self.confidence, w)
        return (upper - self.thermal.t_max_c) / self.thermal.budget_rate

    def measured_band(self, m: CycleMeasurement) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The identified model's stabilised temperature on a measured cycle (°C, (m,)): the
        expected value, and the one-sided lower and upper bounds at the problem's confidence (the
        upper one is what the thermal constraint holds under T_max; the point twice when the
        model has no uncertainty or the confidence is 0). The expected value is eq. 1 corrected by
        its discrepancy term's bias where the bounds carry it (they are centred there: eq. 1's own
        point read 58.7 °C under a band of [60.8, 61.9] on a review's task, truth 61.4)."""
        i2, v2, w = self._measured_regime(m)
        if self.confidence > 0 and getattr(self.thermal, "has_uncertainty", False):
            # The one-sided bounds at the confidence: the upper one is what the constraint holds.
            point = np.asarray(self.thermal.predict_centre(i2, v2, w), dtype=float)
            upper = np.asarray(self.thermal.predict_upper(i2, v2, self.confidence, w), dtype=float)
            lower = np.asarray(self.thermal.predict_lower(i2, v2, self.confidence, w), dtype=float)
            return point, lower, upper
        point = self.thermal.predict(i2, v2)
        return point, point.copy(), point.copy()

    def _measured_regime(self, m: CycleMeasurement) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """mean Γ², mean q̇², mean |q̇| (each (n,)) of a measured cycle, its waits at their means."""
        stand_ins = self.wait_stand_ins()
        i2, v2 = measured_mean_squares(m, self._wait_means_s, stand_ins)
        return i2, v2, measured_mean_abs_velocity(m, self._wait_means_s, stand_ins)

    def measured_thermal_rows(self, m: CycleMeasurement, levels: Sequence[float]) -> dict[str, list[float]]:
        """{str(level): the thermal constraint rows (m,) of the measured cycle ``m`` with the band
        at that confidence level} (eq. 7 as :meth:`measured`, at other confidences than the
        problem's: what :mod:`.confidence_cost` anchors each level at)."""
        i2, v2, w = self._measured_regime(m)
        th = self.thermal
        return {
            str(level): ((thermal_upper(th, i2, v2, level, w) - th.t_max_c) / th.budget_rate).tolist()
            for level in levels
        }

    def measured(self, m: CycleMeasurement, command: CycleCommand) -> tuple[np.ndarray, np.ndarray]:
        """Constraints of an executed cycle (thermal, then the motions' limits), all measured,
        and the identified model's stabilised temperature on the measured traces (°C, point
        estimate)."""
        c, temperature = measured_constraints(
            self.thermal, m, self._wait_means_s, self.confidence, self.wait_stand_ins()
        )
        return np.concatenate([c, self.measured_extra(m)]), temperature

    @property
    @abstractmethod
    def labels(self) -> list[str]:
        """One name per parameter, e.g. ``transfer.vel``."""

    @abstractmethod
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of x."""

    @abstractmethod
    def nominal(self) -> np.ndarray:
        """The start point: the task's nominal settings."""

    @abstractmethod
    def command(self, x: np.ndarray) -> CycleCommand:
        """The cycle command for parameters x."""

    def safe_command(self) -> CycleCommand:
        """Settings known to be as cool as the task's nominal cycle (for screened cycles)."""
        return CycleCommand.nominal()

    def safe_point(self) -> np.ndarray:
        """The parameters of :meth:`safe_command` (a warm start backs off towards it)."""
        return self.nominal()

    def slowest_command(self) -> CycleCommand:
        """The gentlest settings of the parameterisation (its lower bounds: the least torque
        and speed), run in place of a refused candidate when the task's own settings passed a
        limit and nothing is kept yet."""
        return self.command(self.bounds()[0])

    def profiles(self, x: np.ndarray) -> list[Profile]:
        """The controller's profile of every motion for x (the planner's models)."""
        return self.command_profiles(self.command(x))

    def command_profiles(self, command: CycleCommand) -> list[Profile]:
        cmds = command.for_task(self.task)
        return [self.planner.prepare(m, c) for m, c in zip(self.motions, cmds, strict=True)]

    def predict(self, x: np.ndarray, dt: float = CONTROLLER_PERIOD_S) -> Prediction:
        """The cycle a controller would run for x, evaluated with the planner's models only."""
        return self.predict_command(self.command(x), dt)

    def predict_command(self, command: CycleCommand, dt: float = CONTROLLER_PERIOD_S) -> Prediction:
        """The cycle a controller would run for ``command``, with the planner's models only.

        PLC waits take their mean; pauses and gripper actions hold the gravity torque of the
        planner's robot with the part (declared, or identified: :meth:`set_part_masses`).
        """
        try:
            profiles = self.command_profiles(command)
        except InfeasibleBudgetError:
            return self.unplannable(dt)
        return self.assemble([self.motion_terms(k, p, dt) for k, p in enumerate(profiles)])

    def unplannable(self, dt: float = CONTROLLER_PERIOD_S) -> Prediction:
        """What a command the controller cannot plan predicts: every constraint +1, the nominal's t_c."""
        nominal = self.predict_command(CycleCommand.nominal(), dt)
        return Prediction(
            nominal.cycle_time_s, np.ones(self.n_constraints), nominal.temperature_c, plannable=False
        )

    def motion_terms(self, k: int, profile: Profile, dt: float = CONTROLLER_PERIOD_S) -> MotionTerms:
        """Motion k's share of a cycle's prediction, from its controller profile sampled every dt.

        At the controller's period, one sample serves both: its ticks (the limits, as the cell
        checks them) and the end instant after them (the integrals, trapezoids on that grid); the
        two samples it took before (ticks, and a uniform grid of the same step) were half of a
        bang-zero-bang prediction's time."""
        if dt == CONTROLLER_PERIOD_S:
            ticks = _ticks(profile.duration)
            end = profile.duration - ticks[-1] > 1e-12
            s = profile.sample(np.append(ticks, profile.duration) if end else ticks)
            ratios = self._ratios_of(k, s.head(ticks.size))
        else:
            s = profile.sample_grid(dt)
            ratios = self.joint_ratios_of(k, profile)
        i2, v2, _ = cycle_integrals(s.t, s.torque, s.qd)
        qd = np.abs(s.qd)
        w = 0.5 * ((qd[1:] + qd[:-1]) * np.diff(s.t)[:, None]).sum(axis=0)
        return MotionTerms(float(profile.duration), i2, v2, np.max(ratios, axis=1) - 1.0, ratios, w)

    def _hold_terms(self) -> tuple[np.ndarray, float]:
        """∫Γ² dt (n,) and the duration (s) of the cycle's pauses, gripper actions and PLC waits
        (each held at its mean, with the planner's gravity torque of the part it carries)."""
        if self._holds is None:
            sq = np.zeros(self.thermal.n_joints)
            total = 0.0
            for hold in self.task.holds():
                sq = sq + self._hold_gravity(hold) ** 2 * hold.duration_s
                total += hold.duration_s
            self._holds = (sq, total)
        return self._holds

    def _hold_gravity(self, hold) -> np.ndarray:
        """(n,) the planner's gravity torque of a hold: its pose with the part it carries (declared,
        or identified: :meth:`set_part_masses`)."""
        mass = self._part_masses.get(hold.grip_index, hold.declared_payload_kg)
        return self.planner.robot_for_payload(mass, hold.payload_com_m).gravity(hold.q)[0]

    def assemble(self, terms: Sequence[MotionTerms]) -> Prediction:
        """Eq. (7) and the motions' limits of the cycle made of these motions and the task's holds."""
        thermal = self.thermal
        hold_sq, hold_s = self._hold_terms()
        sq_torque = hold_sq + np.sum([t.sq_torque for t in terms], axis=0)
        sq_velocity = np.sum([t.sq_velocity for t in terms], axis=0)
        total = hold_s + float(sum(t.duration_s for t in terms))
        i2, v2 = sq_torque / total, sq_velocity / total
        w = None
        if all(t.abs_velocity is not None for t in terms):
            w = np.sum([t.abs_velocity for t in terms], axis=0) / total
        temperature = thermal.predict(i2, v2)
        upper = thermal_upper(thermal, i2, v2, self.confidence, w)
        limits = np.array([t.limits for t in terms]).reshape(-1, 2)
        c = np.concatenate([(upper - thermal.t_max_c) / thermal.budget_rate, limits[:, 0], limits[:, 1]])
        joint = None
        if all(t.joint_ratios is not None for t in terms):
            r = np.array([t.joint_ratios for t in terms])  # (N, 2, n)
            joint = np.concatenate([r[:, 0, :], r[:, 1, :]])
        return Prediction(total, c, temperature, joint_ratios=joint)

    def search_model(self) -> Callable[[np.ndarray], Prediction]:
        """The prediction the model-based start searches on (many evaluations): :meth:`predict`
        itself unless a problem has a cheaper exact-enough form."""
        return self.predict


class BangZeroBangTuning(CellProblem):
    """Report §6.3: accel, vel, decel (% of nominal) of every motion; 3N parameters."""

    name = "bzb"
    nominal_is_task_settings = True  # x = nominal() runs the task file's own descriptors

    @property
    def labels(self) -> list[str]:
        return [f"{m.label}.{p}" for m in self.motions for p in ("accel", "vel", "decel")]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.motions)
        lo = np.tile([_MIN_PERCENT["accel"], _MIN_PERCENT["vel"], _MIN_PERCENT["decel"]], n)
        hi = np.tile(
            [HARDWARE_MAX_PERCENT["accel"], HARDWARE_MAX_PERCENT["vel"], HARDWARE_MAX_PERCENT["decel"]], n
        )
        return lo.astype(float), hi.astype(float)

    def nominal(self) -> np.ndarray:
        return np.concatenate(
            [
                [m.motion.descriptor.accel, m.motion.descriptor.vel, m.motion.descriptor.decel]
                for m in self.motions
            ]
        ).astype(float)

    def command(self, x: np.ndarray) -> CycleCommand:
        lo, hi = self.bounds()
        x = np.clip(np.asarray(x, dtype=float), lo, hi)
        return CycleCommand.bang_zero_bang(
            [Descriptor(accel=a, vel=v, decel=d) for a, v, d in x.reshape(-1, 3)]
        )

    def slowed(self, x: np.ndarray, k: float) -> np.ndarray:
        """The same motions k times slower in time (vel / k, accel and decel / k²)."""
        lo, _ = self.bounds()
        y = np.asarray(x, dtype=float).reshape(-1, 3) / np.array([k**2, k, k**2])
        return np.maximum(y.ravel(), lo)
