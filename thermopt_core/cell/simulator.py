"""A simulated Stäubli Rx90 cell that behaves like hardware (report §3.1, §6.1).

The controller prepares each motion with the *planner's* models (:class:`MotionPlanner`); the
*true* robot — its own payload and friction, which may differ — produces the joint torques at
the controller period; sensors add noise; PLC waits are drawn from their distributions; the
true thermal plant integrates the temperatures across consecutive cycles. Everything random
comes from one seeded generator, so a seed and a command sequence give bit-identical cycles.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..robot import CONTROLLER_PERIOD_S, Payload, RobotModel, default_rx90, simulated_hardware_rx90
from ..thermal import ThermalModel
from ..thermal.plant import ThermalPlant
from .controller import MotionPlanner
from .protocol import CycleCommand, CycleMeasurement, SegmentRecord, TrueThermalState
from .task import Gripper, Motion, Pause, PlcWait, Task

__all__ = ["CellSettings", "SimulatedCell"]


@dataclass(frozen=True)
class CellSettings:
    """Physical and sensor settings of the simulated cell (defaults and sources in docs/cell.md)."""

    controller_period_s: float = CONTROLLER_PERIOD_S
    t_amb_c: float = 25.0
    torque_noise_fraction: float = 0.005  # σ of the torque sensor, fraction of each joint's peak torque
    velocity_noise_rad_s: float = 0.002  # σ of the velocity estimate
    noise: bool = True
    plc_jitter: bool = True  # False: every PLC wait takes its mean
    initial_temperature_c: float | None = None  # None: the robot starts at ambient


@dataclass
class _State:
    plant_state: np.ndarray
    cycle_index: int
    max_transient: np.ndarray
    rng: np.random.Generator
    extra: dict[str, Any] = field(default_factory=dict)


class SimulatedCell:
    """The :class:`~thermopt_core.cell.protocol.Cell` of a task on a simulated Rx90.

    ``planner_robot`` and ``thermal_model`` are what the controller knows; ``true_robot`` (with
    no payload: parts come from the task's gripper events) and ``plant`` are the truth.
    """

    def __init__(
        self,
        task: Task,
        *,
        planner_robot: RobotModel | None = None,
        thermal_model: ThermalModel | None = None,
        true_robot: RobotModel | None = None,
        plant: ThermalPlant | None = None,
        settings: CellSettings | None = None,
        seed: int = 0,
    ) -> None:
        from ..thermal.defaults import default_plant

        self.settings = s = settings or CellSettings()
        self._task = task
        base = planner_robot or default_rx90()
        self.motions = task.resolve(base)
        self.planner = MotionPlanner(base, thermal_model)
        self.true_robot = true_robot or simulated_hardware_rx90()
        self._true_robots: dict[tuple[float, float], RobotModel] = {}
        # The plant's gear losses come from the true robot's friction.
        self.plant = plant or default_plant(self.true_robot)
        t0 = s.t_amb_c if s.initial_temperature_c is None else s.initial_temperature_c
        state0 = self.plant.initial_state(t0)
        self._state = _State(state0, 0, self.plant.representative(state0).copy(), np.random.default_rng(seed))

    # ----- the Cell protocol ----------------------------------------------------------------
    @property
    def task(self) -> Task:
        return self._task

    def execute(self, command: CycleCommand | None = None) -> CycleMeasurement:
        """Run one cycle, advance the plant, and return what the controller measured."""
        commands = (command or CycleCommand.nominal()).for_task(self._task)
        s, st = self.settings, self._state
        dt = s.controller_period_s
        chunks_q, chunks_qd, chunks_qdd, chunks_tau = [], [], [], []
        segments: list[SegmentRecord] = []
        durations: list[float] = []
        events: list[str] = []
        q = self._task.pose(self._task.start)
        ticks = 0
        k_motion = 0
        true_kg, com = 0.0, 0.05
        motion_iter = iter(self.motions)
        for seg in self._task.cycle:
            start = ticks * dt
            label = seg.name or seg.kind
            if isinstance(seg, Motion):
                resolved = next(motion_iter)
                profile = self.planner.prepare(resolved, commands[k_motion])
                n = max(1, math.ceil(profile.duration / dt - 1e-9))
                t = np.minimum(np.arange(n) * dt, profile.duration)
                sample = profile.sample(t)
                robot = self._true_robot(true_kg, com)
                tau = robot.inverse_dynamics(sample.q, sample.qd, sample.qdd)
                chunks_q.append(sample.q)
                chunks_qd.append(sample.qd)
                chunks_qdd.append(sample.qdd)
                chunks_tau.append(tau)
                if np.any(np.abs(tau) > robot.peak_torque * (1 + 1e-9)):
                    j = int(np.argmax(np.max(np.abs(tau) / robot.peak_torque, axis=0)))
                    events.append(
                        f"{label}: joint_{j + 1} torque above its peak ({np.abs(tau[:, j]).max():.1f} N·m)"
                    )
                if np.any(np.abs(sample.qd) > robot.velocity_limit * (1 + 1e-9)):
                    j = int(np.argmax(np.max(np.abs(sample.qd) / robot.velocity_limit, axis=0)))
                    peak_qd = np.abs(sample.qd[:, j]).max()
                    events.append(f"{label}: joint_{j + 1} velocity above its limit ({peak_qd:.3f} rad/s)")
                durations.append(n * dt)
                q = resolved.path.end
                ticks += n
                segments.append(SegmentRecord("motion", label, start, ticks * dt, k_motion))
                k_motion += 1
                continue
            if isinstance(seg, Pause):
                duration = seg.duration_s
            elif isinstance(seg, PlcWait):
                duration = self._draw_wait(seg, st.rng)
            elif isinstance(seg, Gripper):
                duration = seg.duration_s
                if seg.action == "grip":
                    true_kg, com = seg.mass_kg, seg.com_offset_m
                else:
                    true_kg = 0.0
            else:  # pragma: no cover - the task model admits no other kinds
                raise TypeError(type(seg).__name__)
            n = math.ceil(duration / dt - 1e-9)
            if n > 0:
                hold = self._true_robot(true_kg, com).gravity(q)[0]
                chunks_q.append(np.tile(q, (n, 1)))
                chunks_qd.append(np.zeros((n, q.size)))
                chunks_qdd.append(np.zeros((n, q.size)))
                chunks_tau.append(np.tile(hold, (n, 1)))
                ticks += n
            segments.append(SegmentRecord(seg.kind, label, start, ticks * dt))
        # Close the cycle with the sample at t_c (the robot at rest at the start pose).
        end_hold = self._true_robot(true_kg, com).gravity(q)[0]
        q_all = np.vstack([*chunks_q, q[None]])
        qd_true = np.vstack([*chunks_qd, np.zeros((1, q.size))])
        tau_true = np.vstack([*chunks_tau, end_hold[None]])
        t = np.arange(ticks + 1) * dt
        cycle_time = ticks * dt

        # The plant sees the true losses; the controller's sensors see noisy ones.
        load = self.plant.load(t, tau_true, qd_true)
        st.plant_state = self.plant.advance(st.plant_state, load, t_amb_c=s.t_amb_c)
        current = self.plant.representative(st.plant_state).copy()
        st.max_transient = np.maximum(st.max_transient, current)
        stabilised = self.plant.representative(self.plant.steady_state(load, t_amb_c=s.t_amb_c)).copy()
        tau_meas, qd_meas = tau_true, qd_true
        if s.noise:
            sigma_tau = s.torque_noise_fraction * self.true_robot.peak_torque
            tau_meas = tau_true + st.rng.normal(0.0, 1.0, tau_true.shape) * sigma_tau
            qd_meas = qd_true + st.rng.normal(0.0, s.velocity_noise_rad_s, qd_true.shape)
        st.cycle_index += 1
        return CycleMeasurement(
            cycle_index=st.cycle_index - 1,
            cycle_time_s=cycle_time,
            t=t,
            q=q_all,
            qd=qd_meas,
            torque=tau_meas,
            segments=tuple(segments),
            motion_durations_s=tuple(durations),
            events=tuple(events),
            truth=TrueThermalState(current, stabilised, st.max_transient.copy()),
        )

    # ----- helpers ---------------------------------------------------------------------------
    def _true_robot(self, kg: float, com: float) -> RobotModel:
        key = (kg, com)
        if key not in self._true_robots:
            self._true_robots[key] = self.true_robot.with_payload(Payload.point_mass(kg, com))
        return self._true_robots[key]

    def _draw_wait(self, seg: PlcWait, rng: np.random.Generator) -> float:
        override = getattr(self, "_wait_override", None)
        if override is not None:
            return next(override)
        if not self.settings.plc_jitter or seg.std_s == 0:
            return max(seg.mean_s, seg.min_s)
        if seg.distribution == "normal":
            return max(seg.min_s, float(rng.normal(seg.mean_s, seg.std_s)))
        return max(seg.min_s, float(rng.uniform(seg.mean_s - seg.std_s, seg.mean_s + seg.std_s)))

    def expected_truth(self, command: CycleCommand | None = None, wait_durations_s=None) -> TrueThermalState:
        """The truth channel for a setting's *expected* cycle: every PLC wait at its expected
        duration (``wait_durations_s`` in cycle order; default E[max(min_s, X)]), no sensor noise.
        The plant's stabilised temperature of that cycle, without running it: the cell's state
        (plant, counters, random generator) is left as it was. Simulator only."""
        if wait_durations_s is None:
            wait_durations_s = [w.expected_s for w in self._task.cycle if isinstance(w, PlcWait)]
        saved, settings = self.checkpoint(), self.settings
        self.settings = replace(settings, noise=False)
        self._wait_override = iter([float(w) for w in wait_durations_s])
        try:
            m = self.execute(command)
        finally:
            self._wait_override = None
            self.settings = settings
            self.restore(saved)
        return m.truth

    # ----- checkpoints -----------------------------------------------------------------------
    def checkpoint(self) -> dict[str, Any]:
        """Everything that evolves from cycle to cycle (plant, counters, random generator)."""
        st = self._state
        return {
            "plant_state": st.plant_state.tolist(),
            "cycle_index": st.cycle_index,
            "max_transient": st.max_transient.tolist(),
            "rng": copy.deepcopy(st.rng.bit_generator.state),
        }

    def restore(self, checkpoint: dict[str, Any]) -> None:
        """Continue exactly from a :meth:`checkpoint` (of a cell built with the same arguments)."""
        rng = np.random.default_rng()
        rng.bit_generator.state = copy.deepcopy(checkpoint["rng"])
        self._state = _State(
            np.asarray(checkpoint["plant_state"], dtype=float),
            int(checkpoint["cycle_index"]),
            np.asarray(checkpoint["max_transient"], dtype=float),
            rng,
        )

    @property
    def current_temperature_c(self) -> np.ndarray:
        """True transient temperature of each representative point now (°C) — simulator only."""
        return self.plant.representative(self._state.plant_state).copy()
