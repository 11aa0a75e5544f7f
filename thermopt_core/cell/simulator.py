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
from typing import Any, Literal

import numpy as np

from ..robot import CONTROLLER_PERIOD_S, Payload, RobotModel, default_rx90, simulated_hardware_rx90
from ..thermal import ThermalModel
from ..thermal.plant import CycleLoad, PlantError, ThermalPlant
from .ambient import AmbientProfile
from .controller import MotionPlanner
from .protocol import CycleCommand, CycleMeasurement, SegmentRecord, TemperatureReadings, TrueThermalState
from .task import Gripper, Motion, Pause, PlcWait, Task, TaskError

__all__ = ["CellSettings", "ProductionSpan", "SimulatedCell"]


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
    # The workshop's temperature over time (None: t_amb_c, constant); the plant follows it.
    ambient: AmbientProfile | None = None
    # Motor temperature readings in each measurement: none, one at the end of each cycle, or one a second.
    temperature_sensor: Literal["off", "cycle", "second"] = "off"
    temperature_noise_k: float = 0.3  # σ of the temperature sensor (K), its own random stream


@dataclass(frozen=True)
class ProductionSpan:
    """Production fast-forwarded by :meth:`SimulatedCell.fast_forward`: ``t_s`` (K,) s since the cell
    started, the sensor's ``readings_c`` (K, m) °C (noisy), ``ambient_c`` (K,), the plant's true
    ``true_c`` (K, m) and stabilised ``true_stabilised_c`` (K, m) °C, the real cycle run first and
    the expected cycle the span repeats."""

    t_s: np.ndarray
    readings_c: np.ndarray
    ambient_c: np.ndarray
    true_c: np.ndarray
    true_stabilised_c: np.ndarray
    cycles: int
    measurement: CycleMeasurement
    # The cycle the span repeats: ``measurement`` with every PLC wait at its expected duration.
    expected: CycleMeasurement | None = None


@dataclass
class _State:
    plant_state: np.ndarray
    cycle_index: int
    max_transient: np.ndarray
    rng: np.random.Generator
    extra: dict[str, Any] = field(default_factory=dict)
    clock_s: float = 0.0  # time since the cell started (s)
    temperature_rng: np.random.Generator | None = None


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
        self._seed = seed
        self._state = _State(
            state0,
            0,
            self.plant.representative(state0).copy(),
            np.random.default_rng(seed),
            temperature_rng=self._new_temperature_rng(),
        )

    def _new_temperature_rng(self) -> np.random.Generator:
        # Its own stream: switching the sensor on leaves the torque noise and PLC waits bit for bit.
        return np.random.default_rng([int(self._seed), 0x7E5])

    def ambient_at(self, t_s: float) -> float:
        """The workshop's temperature (°C) at ``t_s`` s since the cell started."""
        a = self.settings.ambient
        return self.settings.t_amb_c if a is None else float(a.at(t_s))

    @property
    def clock_s(self) -> float:
        """Time since the cell started (s): the sum of the cycles run and fast-forwarded."""
        return self._state.clock_s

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
                robot = self._true_robot(true_kg, com)
                hold = robot.gravity(q)[0]
                if np.any(np.abs(hold) > robot.peak_torque * (1 + 1e-9)):
                    # holding still is a hard limit too: a part whose weight alone passes a peak
                    j = int(np.argmax(np.abs(hold) / robot.peak_torque))
                    events.append(
                        f"{label}: joint_{j + 1} torque above its peak holding still ({abs(hold[j]):.1f} N·m)"
                    )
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

        self._last_true_torque, self._last_true_velocity = tau_true, qd_true
        # The plant sees the true losses; the controller's sensors see noisy ones.
        load = self.plant.load(t, tau_true, qd_true)
        t_amb = s.t_amb_c if s.ambient is None else self.ambient_at(st.clock_s + 0.5 * cycle_time)
        readings = None
        if s.temperature_sensor == "second":
            readings = self._advance_reading_seconds(load, cycle_time, t_amb)
        else:
            st.plant_state = self.plant.advance(st.plant_state, load, t_amb_c=t_amb)
            if s.temperature_sensor == "cycle":
                readings = self._read(np.array([st.clock_s + cycle_time]), st.plant_state[None], t_amb)
        st.clock_s += cycle_time
        current = self.plant.representative(st.plant_state).copy()
        st.max_transient = np.maximum(st.max_transient, current)
        try:
            steady = self.plant.steady_state(load, t_amb_c=t_amb)
        except PlantError:
            # The truth has no steady state: a motor whose losses outgrow its cooling. When a part
            # the planner was told less of is the cause, the task's field says so.
            problems = self._task.unholdable_true_parts(self.true_robot)
            if problems:
                raise TaskError(problems) from None
            raise
        stabilised = self.plant.representative(steady).copy()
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
            temperatures=readings,
            ambient_c=None if (s.ambient is None and readings is None) else float(t_amb),
        )

    # ----- temperatures --------------------------------------------------------------------------
    def _read(self, t_s: np.ndarray, states: np.ndarray, t_amb: float | np.ndarray) -> TemperatureReadings:
        """The sensor's readings of the representative points of ``states`` (K, 3n) at times ``t_s`` (K,)."""
        st = self._state
        assert st.temperature_rng is not None
        true = self.plant.representative(states)
        noisy = true + st.temperature_rng.normal(0.0, self.settings.temperature_noise_k, true.shape)
        return TemperatureReadings(
            t_s, noisy, np.broadcast_to(np.asarray(t_amb, dtype=float), t_s.shape).copy()
        )

    def _advance_reading_seconds(self, load, cycle_time: float, t_amb: float) -> TemperatureReadings:
        """Advance the plant over the cycle in 1 s steps (the rest last), reading after each full second."""
        st = self._state
        whole = int(math.floor(cycle_time + 1e-9))
        states, stamps = [], []
        for k in range(whole):
            st.plant_state = self.plant.advance(st.plant_state, load, 1.0, t_amb_c=t_amb)
            states.append(st.plant_state)
            stamps.append(st.clock_s + k + 1.0)
        rest = cycle_time - whole
        if rest > 1e-9:
            st.plant_state = self.plant.advance(st.plant_state, load, rest, t_amb_c=t_amb)
        if not states:
            return TemperatureReadings(np.zeros(0), np.zeros((0, self.plant.n)), np.zeros(0))
        return self._read(np.array(stamps), np.array(states), t_amb)

    def fast_forward(
        self, duration_s: float, command: CycleCommand | None = None, group_s: float = 0.0
    ) -> ProductionSpan:
        """Production of ``command`` for ``duration_s`` s: one cycle run in full (:meth:`execute`; not again
        while the same command follows), then its loss means repeated cycle after cycle on the plant (exact
        exponential steps), the ambient following its profile; a sensor reading per step. Steps hold whole
        cycles, as many as fit in ``group_s`` s (0: one cycle a step). The repeated cycles are the
        setting's expected one: every PLC wait at its expected duration, the long-run mean power
        (a wait's losses are linear in its duration), not the first cycle's draw repeated for hours."""
        if not (np.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"duration_s: must be > 0 s, got {duration_s}")
        st = self._state
        start = st.clock_s
        key = command or CycleCommand.nominal()
        cached = getattr(self, "_ff_cache", None)
        if cached is not None and cached[0] == key:
            # The same setting: its cycle's losses are known, production goes on without re-running it.
            _, load, m, expected = cached
        else:
            m = self.execute(command)
            load, expected = self._expected_load(command, m)
            self._ff_cache = (key, load, m, expected)
        tc = load.duration
        per_step = max(1, int(group_s // tc)) if group_s > 0 else 1
        h = per_step * tc
        # At least one step: production always moves on (the last may end up to a step past the span).
        n_steps = max(1, int(math.floor((start + duration_s - st.clock_s) / h + 1e-9)))
        ts = st.clock_s + h * np.arange(1, n_steps + 1)
        amb = np.asarray(
            self.ambient_at(0.0) if self.settings.ambient is None else self.settings.ambient.at(ts - 0.5 * h)
        )
        amb = np.broadcast_to(amb, ts.shape).astype(float)
        states = np.empty((n_steps, 3 * self.plant.n))
        stab = np.empty((n_steps, self.plant.n))
        state = st.plant_state
        stab_cache: dict[float, np.ndarray] = {}
        for k in range(n_steps):
            state = self.plant.advance(state, load, h, t_amb_c=amb[k], max_step_s=max(60.0, tc))
            states[k] = state
            key = round(float(amb[k]), 3)
            if key not in stab_cache:
                stab_cache[key] = self.plant.representative(self.plant.steady_state(load, t_amb_c=amb[k]))
            stab[k] = stab_cache[key]
        st.plant_state = state
        st.clock_s = float(ts[-1]) if n_steps else st.clock_s
        st.cycle_index += n_steps * per_step
        true = self.plant.representative(states)
        if n_steps:
            st.max_transient = np.maximum(st.max_transient, true.max(axis=0))
        assert st.temperature_rng is not None
        noisy = true + st.temperature_rng.normal(0.0, self.settings.temperature_noise_k, true.shape)
        ran = 0 if cached is not None and cached[0] == key else 1
        return ProductionSpan(ts, noisy, amb, true, stab, ran + n_steps * per_step, m, expected)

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

    def _expected_load(
        self, command: CycleCommand | None, measured: CycleMeasurement
    ) -> tuple[CycleLoad, CycleMeasurement]:
        """The plant's load of ``command``'s expected cycle (PLC waits at their expected durations)
        and that cycle, the cell's state left as it was; ``measured`` and its own load if the task
        has no PLC wait."""
        waits = [w.expected_s for w in self._task.cycle if isinstance(w, PlcWait)]
        if not waits:
            return self.plant.load(measured.t, self._last_true_torque, self._last_true_velocity), measured
        saved = self.checkpoint()
        self._wait_override = iter([float(w) for w in waits])
        try:
            m = self.execute(command)
            return self.plant.load(m.t, self._last_true_torque, self._last_true_velocity), m
        finally:
            self._wait_override = None
            self.restore(saved)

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
            "clock_s": st.clock_s,
            "temperature_rng": copy.deepcopy(st.temperature_rng.bit_generator.state)
            if st.temperature_rng is not None
            else None,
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
            clock_s=float(checkpoint.get("clock_s", 0.0)),
            temperature_rng=self._new_temperature_rng(),
        )
        if checkpoint.get("temperature_rng") is not None:
            self._state.temperature_rng.bit_generator.state = copy.deepcopy(checkpoint["temperature_rng"])

    @property
    def current_temperature_c(self) -> np.ndarray:
        """True transient temperature of each representative point now (°C) — simulator only."""
        return self.plant.representative(self._state.plant_state).copy()
