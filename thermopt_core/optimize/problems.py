"""The two problems of report §6.3–6.4 as parameter vectors ↔ cycle commands, plus their models.

Both are driven through the :class:`~thermopt_core.cell.Cell` protocol only. A problem maps a
parameter vector x to a :class:`CycleCommand`, gives its bounds and nominal start, and — from
the planner's own robot and thermal models — *predicts* what a cycle with x would measure
(cycle time, constraints). The predictions drive the safety screen and the model-based start;
the measurements decide.

Constraints, for every thermal point k (eq. 7 divided by t_c and the point's budget):

    c_k = (T_pred,k − T_max,k) / (T_max,k − γ_k − T_amb,k) ≤ 0

with T_pred from the identified model applied to the measured torques and velocities.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..cell import CycleCommand, CycleMeasurement, MotionPlanner, Task
from ..cell.protocol import MotionCommand
from ..cell.task import Descriptor, PlcWait
from ..errors import InvalidInput
from ..profiles import HARDWARE_MAX_PERCENT, InfeasibleBudgetError, Profile, SplineOptions, spline_optimum
from ..robot import RobotModel
from ..thermal import ThermalModel
from ..thermal.model import cycle_integrals

__all__ = [
    "CellProblem",
    "BangZeroBangTuning",
    "TwoLevelResources",
    "Prediction",
    "measured_constraints",
    "motion_peak_torques",
]

# Lowest descriptor percentages the tuning may try (a crawl; the nominal is far above).
_MIN_PERCENT = {"accel": 5.0, "vel": 5.0, "decel": 5.0}


@dataclass(frozen=True)
class Prediction:
    """What the models expect a cycle to measure: t_c (s), constraints c (m,), temperatures (°C)."""

    cycle_time_s: float
    constraints: np.ndarray
    temperature_c: np.ndarray


def measured_constraints(
    thermal: ThermalModel, m: CycleMeasurement, wait_means_s: Sequence[float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (7) from measured traces, normalised by t_c and the budgets; and the predicted T (°C).

    ``wait_means_s``: the mean duration of each PLC wait, in cycle order. Each measured wait is
    then counted at its mean (its hold's ∫Γ², ∫q̇² scaled, t_c shifted): the plant's hours-long
    time constants average the waits of hundreds of cycles, so the stabilised temperature the
    limit is about is the mean cycle's, while a single cycle's jitter (a long wait cools, a
    short one heats) is noise of up to 0.02 of the budget on ``load_unload``.
    """
    waits = [seg for seg in m.segments if seg.kind == "plc_wait"]
    if not wait_means_s or not m.segments:
        # No waits, or a measurement without its segments' timing: the cycle as measured.
        temperature = thermal.predict_cycle(m.t, m.torque, m.qd)
    else:
        i2, v2, tc = cycle_integrals(m.t, m.torque, m.qd)
        if len(waits) != len(wait_means_s):
            raise InvalidInput(
                f"segments: the measurement has {len(waits)} PLC waits, the task {len(wait_means_s)}"
            )
        for seg, mean in zip(waits, wait_means_s, strict=True):
            i0, i1 = _window(m.t, seg.start_s, seg.end_s)
            # The robot holds still: the wait's samples give its rates of Γ² and q̇². A wait
            # drawn as zero ticks has none: the sample before it (the pose held) stands in.
            rows = slice(i0, i1) if i1 > i0 else slice(max(i0 - 1, 0), max(i0, 1))
            extra = mean - (seg.end_s - seg.start_s)
            i2 = i2 + np.mean(m.torque[rows] ** 2, axis=0) * extra
            v2 = v2 + np.mean(m.qd[rows] ** 2, axis=0) * extra
            tc += extra
        temperature = thermal.predict(i2 / tc, v2 / tc)
    return (temperature - thermal.t_max_c) / thermal.budget_rate, temperature


def _window(t: np.ndarray, start_s: float, end_s: float) -> tuple[int, int]:
    """Indices [i0, i1) of the samples with start_s ≤ t < end_s (1 ns slack for rounding)."""
    return int(np.searchsorted(t, start_s - 1e-9)), int(np.searchsorted(t, end_s - 1e-9))


def motion_peak_torques(m: CycleMeasurement, peak_torque: np.ndarray, n_motions: int) -> np.ndarray:
    """(n_motions,) max over each motion's window of the 5-sample (20 ms) mean of |Γ_j|/Γ_peak,j."""
    kernel = np.ones(5) / 5
    ratio = np.abs(m.torque) / np.asarray(peak_torque)
    # The cycle repeats with period N − 1 samples (the last one, at t_c, is the next cycle's
    # first): the samples before its start are the end of the previous cycle.
    core = ratio[:-1] if ratio.shape[0] > 1 else ratio
    padded = np.pad(core, ((2, 2), (0, 0)), mode="wrap")
    smooth = np.stack([np.convolve(padded[:, j], kernel, mode="valid") for j in range(ratio.shape[1])], 1)
    if ratio.shape[0] > 1:
        smooth = np.vstack([smooth, smooth[:1]])
    if not any(seg.kind == "motion" for seg in m.segments):
        # A measurement without its segments' timing: every motion answers for the cycle's peak.
        return np.full(n_motions, float(np.max(smooth)))
    out = np.full(n_motions, -np.inf)
    for seg in m.segments:
        if seg.kind != "motion" or seg.motion_index is None:
            continue
        i0, i1 = _window(m.t, seg.start_s, seg.end_s)
        i1 = min(max(i1, i0 + 1), smooth.shape[0])  # a motion shorter than a tick: its first sample
        out[seg.motion_index] = max(out[seg.motion_index], float(np.max(smooth[i0:i1])))
    if np.any(np.isinf(out)):
        raise InvalidInput(
            f"segments: the measurement has {int(np.sum(~np.isinf(out)))} of {n_motions} motions"
        )
    return out


class CellProblem(ABC):
    """A parameterisation of a task's cycle for the global optimiser."""

    name: str = ""
    model_start_evaluations: int = 2000  # model predictions the model-based start may use

    def __init__(self, task: Task, planner_robot: RobotModel, thermal: ThermalModel) -> None:
        self.task = task
        self.thermal = thermal
        self.planner = MotionPlanner(planner_robot, thermal)
        self.motions = task.resolve(planner_robot)
        # The PLC waits' means (the task's declaration), for the mean cycle's temperature.
        self._wait_means_s = [w.expected_s for w in task.cycle if isinstance(w, PlcWait)]

    @property
    def n_constraints(self) -> int:
        """Thermal points, plus the problem's model-side constraints (:meth:`extra_constraints`)."""
        return len(self.constraint_names)

    @property
    def constraint_names(self) -> list[str]:
        return [f"thermal:{n}" for n in self.thermal.point_names]

    def extra_constraints(self, profiles: list[Profile]) -> np.ndarray:
        """The problem's other constraints as the models predict them (none by default)."""
        return np.zeros(0)

    def measured_extra(self, m: CycleMeasurement) -> np.ndarray:
        """The problem's other constraints as an executed cycle measured them."""
        return np.zeros(0)

    def noise_allowance(self) -> np.ndarray:
        """(n_constraints,) how far inside each limit the safety screen wants a candidate, so
        that one predicted at the limit does not measure over it by sensor noise alone. The
        thermal constraints are means over thousands of noisy samples: their spread on a
        repeated command is σ ≈ 1.1–1.3e-3 of the budget at the bound point of the two-level
        ``simple`` and ``pick_and_place_9`` (40 cycles each), 0.004 ≈ 3.3σ; with its PLC waits
        counted at their means (:func:`measured_constraints`), ``load_unload`` σ ≈ 4e-4."""
        allowance = np.zeros(self.n_constraints)
        allowance[: self.thermal.n_points] = 0.004
        return allowance

    def measured(self, m: CycleMeasurement, command: CycleCommand) -> tuple[np.ndarray, np.ndarray]:
        """Constraints of an executed cycle (thermal, then the problem's others), all measured,
        and the identified model's stabilised temperature on the measured traces (°C)."""
        c, temperature = measured_constraints(self.thermal, m, self._wait_means_s)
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

    def profiles(self, x: np.ndarray) -> list[Profile]:
        """The controller's profile of every motion for x (the planner's models)."""
        return self.command_profiles(self.command(x))

    def command_profiles(self, command: CycleCommand) -> list[Profile]:
        cmds = command.for_task(self.task)
        return [self.planner.prepare(m, c) for m, c in zip(self.motions, cmds, strict=True)]

    def predict(self, x: np.ndarray, dt: float = 0.004) -> Prediction:
        """The cycle a controller would run for x, evaluated with the planner's models only."""
        return self.predict_command(self.command(x), dt)

    def predict_command(self, command: CycleCommand, dt: float = 0.004) -> Prediction:
        """The cycle a controller would run for ``command``, with the planner's models only.

        PLC waits take their mean; pauses and gripper actions hold the gravity torque of the
        planner's robot with the declared payload.
        """
        profiles = self.command_profiles(command)
        thermal = self.thermal
        heat = np.zeros(thermal.n_points)
        total = 0.0
        for prof in profiles:
            s = prof.sample_grid(dt)
            heat += thermal.heat(s.t, s.torque, s.qd)
            total += prof.duration
        for hold in self.task.holds():
            robot = self.planner.robot_for_payload(hold.declared_payload_kg, hold.payload_com_m)
            g = robot.gravity(hold.q)[0]
            heat += thermal.A @ g**2 * hold.duration_s
            total += hold.duration_s
        temperature = thermal.t_amb_c + thermal.gamma + heat / total
        c = np.concatenate(
            [(temperature - thermal.t_max_c) / thermal.budget_rate, self.extra_constraints(profiles)]
        )
        return Prediction(total, c, temperature)


class BangZeroBangTuning(CellProblem):
    """Report §6.3: accel, vel, decel (% of nominal) of every motion; 3N parameters."""

    name = "bzb"

    @property
    def constraint_names(self) -> list[str]:
        return super().constraint_names + [f"peak_torque:{m.label}" for m in self.motions]

    def extra_constraints(self, profiles: list[Profile]) -> np.ndarray:
        """max |Γ|/Γ_peak − 1 of every motion by the planner's model. The bang-zero-bang generator
        scales accelerations only, so fast descriptors can ask more than the drives' peak torque."""
        out = np.empty(len(profiles))
        for k, prof in enumerate(profiles):
            # The controller's ticks, as the cell runs them: not the end instant, where q̇ = 0
            # with the deceleration still on drops the Coulomb term (a one-sample torque step).
            s = prof.sample(np.arange(max(1, math.ceil(prof.duration / 0.004 - 1e-9))) * 0.004)
            peak = self.planner.robot_for(self.motions[k]).peak_torque
            out[k] = float(np.max(np.abs(s.torque) / peak)) - 1.0
        return out

    def measured_extra(self, m: CycleMeasurement) -> np.ndarray:
        """The same from the measured torques of each motion's time window (they see an
        undeclared payload), averaged over 5 samples (20 ms) so sensor noise does not read as a
        torque peak. One constraint per motion, not one per cycle: the offset between model and
        measurement is then each motion's own (its payload, its configuration), which is what
        the modifier of the safety screen and the model-based start learns."""
        return motion_peak_torques(m, self.planner.robot.peak_torque, len(self.motions)) - 1.0

    def noise_allowance(self) -> np.ndarray:
        """The thermal points' allowance, and 0.008 for each motion's peak torque: a maximum of
        noisy samples, whose spread on a repeated command is σ ≈ 0.0015–0.0024 (range up to
        0.011 over 60 cycles of pick_and_place), 0.008 ≈ 3.5σ."""
        base = super().noise_allowance()
        base[self.thermal.n_points :] = 0.008
        return base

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


class TwoLevelResources(CellProblem):
    """Report Table 1: one thermal resource p_i per motion, the controller solving sub-problem (6).

    p_i is in seconds of budget: motion i may heat point k by T_k(M_i) ≤ b_k·(d(M_i) + p_i), with
    b_k = T_max,k − γ_k − T_amb,k; i.e. ``resource_ks = p_i · b``. One scalar per motion keeps the
    dimension at N (the report's resources per motion); each motion binds at one point anyway.
    """

    name = "two-level"
    model_start_evaluations = 120

    def __init__(
        self,
        task: Task,
        planner_robot: RobotModel,
        thermal: ThermalModel,
        knots: int = 30,
        zero_end_acceleration: bool = False,
        limit_margin: float = 0.02,
    ) -> None:
        super().__init__(task, planner_robot, thermal)
        self.knots = knots
        self.zero_end_acceleration = zero_end_acceleration
        # The planner's catalogue friction is a little low for the real arm (+10 % viscous on the
        # simulated hardware): 2 % of torque headroom keeps the true torques under their peaks.
        self.limit_margin = limit_margin
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def labels(self) -> list[str]:
        return [f"{m.label}.p_s" for m in self.motions]

    def _residual_s(self, motion_index: int, profile: Profile) -> float:
        """max_k (T_k(M) − b_k d(M)) / b_k of a profile, in seconds of budget."""
        heat = profile.heat(self.thermal, dt=0.002)
        return float(np.max((heat - self.thermal.budget_rate * profile.duration) / self.thermal.budget_rate))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """From the nominal bang-zero-bang motion (always achievable) to the limit-bound fastest."""
        if self._bounds is None:
            lo, hi = [], []
            for m in self.motions:
                nominal = self.planner.prepare(
                    m, MotionCommand(generator="bzb", descriptor=m.motion.descriptor)
                )
                fastest = spline_optimum(
                    self.planner.robot_for(m),
                    m.path,
                    None,
                    options=SplineOptions(limit_margin=self.limit_margin),
                ).profile
                r_lo, r_hi = self._residual_s(m.index, nominal), self._residual_s(m.index, fastest)
                if r_hi <= r_lo:  # pragma: no cover - a faster motion of the same path heats less per second
                    r_hi = r_lo + 1e-3
                lo.append(r_lo)
                hi.append(r_hi)
            self._bounds = (np.array(lo), np.array(hi))
        return self._bounds

    def safe_command(self) -> CycleCommand:
        """The lower bounds: every motion no hotter per point than its nominal bang-zero-bang, and
        faster (the spline optimum for the nominal's own heat)."""
        return self.command(self.bounds()[0])

    def safe_point(self) -> np.ndarray:
        return self.bounds()[0].copy()

    def nominal(self) -> np.ndarray:
        """Every motion alone at T_max (p = 0), inside the bounds."""
        lo, hi = self.bounds()
        return np.clip(np.zeros(len(self.motions)), lo, hi)

    def command(self, x: np.ndarray) -> CycleCommand:
        lo, hi = self.bounds()
        x = np.clip(np.asarray(x, dtype=float), lo, hi)
        return CycleCommand.resources(
            np.outer(x, self.thermal.budget_rate),
            knots=self.knots,
            zero_end_acceleration=self.zero_end_acceleration,
            limit_margin=self.limit_margin,
        )

    def command_profiles(self, command: CycleCommand) -> list[Profile]:
        try:
            return super().command_profiles(command)
        except InfeasibleBudgetError as exc:  # pragma: no cover - the lower bound is achievable
            raise InvalidInput(f"resources: {exc}") from exc
