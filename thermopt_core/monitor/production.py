"""The production monitor: follow a cell running one setting for hours, estimate each point's stabilised
temperature from the measured transient, raise alarms, and re-optimise with the corrected model.

Every ``step_s`` of production the monitor fuses the motor temperature readings into a
:class:`~.estimator.StabilisedEstimator`; the steady-state model (eq. 1) of the cycle now running gives the
prior, the learnt offset δ = estimate − model is the modifier adaptation on temperature. Alarms:

* ``stabilized_above_limit`` — the stabilised temperature predicted at the ambient forecast ``lookahead_h``
  ahead (the current ambient plus its rising trend) passes T_max − ``margin_k`` at ``alarm_confidence``:
  its one-sided lower bound, estimate − z·σ, lies above that line. The optimiser's answers sit at T_max
  by design (their upper bound at the job's confidence), so an alarm on the estimate alone (z = 0,
  ``alarm_confidence`` 0.5) fires on them whenever the estimate errs high by the margin — a review
  met one at 1.2 h on a J6-bound answer 0.9 K inside in truth (estimate error 1.4 K, 2σ); or the filtered
  temperature itself passes T_max (a small overheat the forecast's σ hides);
* ``offset_drift`` — the offset leaves the identification's band, |δ| > ``band_z``·σ_ident, with the
  estimate confident (σ of δ below σ_ident);
* ``limit_event`` — the controller reported a torque or velocity event in the cycle running (a hard
  limit passed every cycle: a review's task over J2's peak ran 8 h with "no alarm").

A re-optimisation (:meth:`ProductionMonitor.reoptimise`, automatic with ``reoptimise``) solves the same
problem on the cell with the model corrected by δ at the forecast ambient and T_max − margin, warm-started
from the setting running (:class:`~thermopt_core.optimize.run.CellOptimisation`, a small cycle budget).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.stats import norm

from ..cell import CycleCommand, SimulatedCell
from ..errors import InvalidInput
from ..thermal.model import ThermalModel, ThermalModelError, cycle_integrals
from ..thermal.transient import TransientModel
from .estimator import StabilisedEstimate, StabilisedEstimator

__all__ = ["Alarm", "MonitorConfig", "MonitorSample", "ProductionMonitor"]

ALARM_KINDS = ("stabilized_above_limit", "offset_drift", "limit_event")


@dataclass(frozen=True)
class MonitorConfig:
    """How the monitor follows production; times in hours unless named ``_s``."""

    hours: float = 8.0
    step_s: float = 60.0  # production between two looks at the estimate
    margin_k: float = 0.5
    band_z: float = 3.0
    lookahead_h: float = 0.5
    trend_window_h: float = 0.5
    sensor_noise_k: float = 0.3
    shape_noise_k_per_sqrt_h: float = 1.0
    reoptimise: bool = False
    reoptimise_cycles: int = 30
    reoptimise_cooldown_h: float = 1.0  # automatic re-optimisations at most this often
    reoptimise_margin_k: float = 1.0  # a re-optimised setting aims this far below T_max − margin
    # With reoptimise: once the ambient forecast is this far below the ambient the running setting was
    # re-optimised for (no over-limit alarm, the cooldown passed), it is re-optimised again, faster:
    # a setting chosen for a ramp's forecast stayed slower than the task's own for the rest of a
    # shift after the ramp ended (review 15). 0: never.
    relax_k: float = 2.0
    hysteresis_k: float = 0.3
    confident_fraction: float = 0.6  # an estimate counts once its σ is below this share of the prior's
    alarm_confidence: float = 0.95  # how sure the readings must make an over-limit forecast (0.5: estimate)

    def __post_init__(self) -> None:
        checks = {
            "hours": self.hours > 0,
            "step_s": self.step_s > 0,
            "margin_k": self.margin_k >= 0,
            "band_z": self.band_z > 0,
            "lookahead_h": self.lookahead_h >= 0,
            "trend_window_h": self.trend_window_h > 0,
            "sensor_noise_k": self.sensor_noise_k > 0,
            "reoptimise_cycles": self.reoptimise_cycles >= 6,
            "relax_k": self.relax_k >= 0,
            "alarm_confidence": 0.5 <= self.alarm_confidence < 1,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not (ok and math.isfinite(value)):
                raise InvalidInput(f"{name}: invalid value {value!r}")
        if self.hours > 72:
            raise InvalidInput(f"hours: at most 72 h of production, got {self.hours}")
        if self.hours < 0.01:
            # Less than one cycle's look at the cell (36 s): nothing to report, not even a cycle time.
            raise InvalidInput(f"hours: at least 0.01 h of production, got {self.hours}")


@dataclass(frozen=True)
class Alarm:
    """One alarm: when (h since the cell started), its kind, the point, the predicted stabilised °C."""

    t_h: float
    kind: str
    point: str  # a thermal point, or the motion of a limit_event
    predicted_stabilized_c: float | None  # None for a limit_event (no temperature involved)
    band_k: float | None
    t_max_c: float | None
    offset_k: float | None
    message: str

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class MonitorSample:
    """The monitor's view after one step, per point (m,): estimate, band (1.96σ), offset, true values."""

    t_h: float
    ambient_c: float
    measured_c: list[float]
    stabilized_c: list[float]
    band_k: list[float]
    offset_k: list[float]
    model_c: list[float]
    true_c: list[float] | None
    true_stabilized_c: list[float] | None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class _Reoptimisation:
    t_h: float
    cycle_time_before_s: float
    cycle_time_after_s: float
    t_amb_c: float
    offset_k: list[float]
    stop_reason: str
    x: list[float] | None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class _History:
    samples: list[MonitorSample] = field(default_factory=list)
    alarms: list[Alarm] = field(default_factory=list)
    reoptimisations: list[_Reoptimisation] = field(default_factory=list)


class ProductionMonitor:
    """Monitor ``cell`` running ``command`` under ``thermal`` (eq. 1) and ``transient``; ``offset_prior_k``
    (m,) the identification's σ of the stabilised rise. ``problem_factory`` (a thermal model → the
    :class:`~thermopt_core.optimize.problems.CellProblem` of the setting) and ``x`` (the setting's
    parameters) make re-optimisation possible."""

    def __init__(
        self,
        cell: SimulatedCell,
        thermal: ThermalModel,
        transient: TransientModel,
        offset_prior_k: np.ndarray,
        command: CycleCommand | None = None,
        config: MonitorConfig | None = None,
        problem_factory: Callable[[ThermalModel], Any] | None = None,
        x: np.ndarray | None = None,
    ) -> None:
        self.cell = cell
        self.thermal = thermal
        self.transient = transient
        self.config = cfg = config or MonitorConfig()
        self.command = command or CycleCommand.nominal()
        self.problem_factory = problem_factory
        self.x = None if x is None else np.asarray(x, dtype=float)
        self.sigma_ident = np.asarray(offset_prior_k, dtype=float) * np.ones(thermal.n_points)
        rise0 = cell.current_temperature_c - cell.ambient_at(cell.clock_s)
        cold = bool(np.all(np.abs(rise0) < 0.5))
        self.estimator = StabilisedEstimator(
            transient,
            self.sigma_ident,
            cfg.sensor_noise_k,
            cfg.shape_noise_k_per_sqrt_h,
            rise0_k=None if cold else rise0,
        )
        self.history = _History()
        self._relax_from: float | None = None  # the ambient a relaxing re-optimisation moves away from
        self._active: set[tuple[str, int | str]] = set()
        self._t_prev = cell.clock_s
        self._amb_prev = cell.ambient_at(cell.clock_s)
        self._amb_log: list[tuple[float, float]] = [(self._t_prev, self._amb_prev)]
        self._end_s = cell.clock_s + cfg.hours * 3600.0
        self.cycle_time_s: float | None = None
        self.last_estimate: StabilisedEstimate | None = None
        self.reoptimise_requested = False

    # ----- one step -------------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.cell.clock_s >= self._end_s - 1e-6

    @property
    def t_h(self) -> float:
        return self.cell.clock_s / 3600.0

    def _model_rise(self, m) -> tuple[np.ndarray, np.ndarray]:
        """The steady-state model's stabilised rise (m,) of a measured cycle (its noisy traces) and the
        transient's mode shares (m, K) for that cycle."""
        i2, v2, tc = cycle_integrals(m.t, m.torque, m.qd)
        return self.thermal.rise(i2 / tc, v2 / tc), self.transient.shares_for(self.thermal, i2 / tc, v2 / tc)

    def ambient_forecast(self) -> tuple[float, float]:
        """(ambient now, forecast ``lookahead_h`` ahead) °C: the trend over ``trend_window_h``, if rising."""
        t_now, a_now = self._amb_log[-1]
        window = self.config.trend_window_h * 3600.0
        old = [p for p in self._amb_log if p[0] >= t_now - window]
        t0, a0 = old[0]
        rate = (a_now - a0) / (t_now - t0) if t_now - t0 > 60.0 else 0.0
        return a_now, a_now + max(0.0, rate) * self.config.lookahead_h * 3600.0

    def step(self) -> list[Alarm]:
        """Run ``step_s`` of production, fuse the readings, and return the alarms raised."""
        cfg = self.config
        span = self.cell.fast_forward(
            min(cfg.step_s, max(self._end_s - self.cell.clock_s, 1e-3)), self.command
        )
        repeated = span.expected or span.measurement  # the cycle production averages to
        self.cycle_time_s = repeated.cycle_time_s
        model_rise, shares = self._model_rise(repeated)
        if not self.estimator._started or not np.allclose(model_rise, self.estimator.model_rise, atol=0.2):
            self.estimator.set_model(model_rise, shares)
        for k in range(span.t_s.size):
            t, amb = float(span.t_s[k]), float(span.ambient_c[k])
            self.estimator.predict(t - self._t_prev, amb - self._amb_prev)
            self.estimator.update(span.readings_c[k] - amb)
            self._t_prev, self._amb_prev = t, amb
        if span.t_s.size:
            self._amb_log.append((self._t_prev, self._amb_prev))
            window = 2 * cfg.trend_window_h * 3600.0
            self._amb_log = [p for p in self._amb_log if p[0] >= self._t_prev - window]
        amb_now, amb_ahead = self.ambient_forecast()
        est = self.estimator.estimate(amb_now)
        self.last_estimate = est
        last = span.t_s.size - 1
        self.history.samples.append(
            MonitorSample(
                t_h=self.t_h,
                ambient_c=amb_now,
                measured_c=span.readings_c[last].tolist() if last >= 0 else [],
                stabilized_c=est.stabilised_c.tolist(),
                band_k=(1.96 * est.stabilised_std_k).tolist(),
                offset_k=est.offset_k.tolist(),
                model_c=est.model_c.tolist(),
                true_c=span.true_c[last].tolist() if last >= 0 else None,
                true_stabilized_c=span.true_stabilised_c[last].tolist() if last >= 0 else None,
            )
        )
        raised = self._alarms(est, amb_ahead - amb_now)
        raised += self._limit_alarms(span.measurement.events)
        over = any(kind == "stabilized_above_limit" for kind, _ in self._active)
        last = self.history.reoptimisations[-1].t_h if self.history.reoptimisations else -math.inf
        if cfg.reoptimise and over and self.t_h - last >= cfg.reoptimise_cooldown_h:
            self.reoptimise_requested = True
        elif cfg.reoptimise and cfg.relax_k > 0 and self.history.reoptimisations and not over:
            rec = self.history.reoptimisations[-1]
            if self.t_h - last >= cfg.reoptimise_cooldown_h and rec.t_amb_c - amb_ahead >= cfg.relax_k:
                self._relax_from = rec.t_amb_c
                self.reoptimise_requested = True
        if self.reoptimise_requested and self.problem_factory is not None and not self.done:
            self.reoptimise()
        return raised

    def _alarms(self, est: StabilisedEstimate, ambient_rise_ahead_k: float) -> list[Alarm]:
        cfg = self.config
        t_max = self.thermal.t_max_c
        predicted = est.stabilised_c + ambient_rise_ahead_k
        model_ahead = est.model_c + ambient_rise_ahead_k
        band = 1.96 * est.stabilised_std_k
        # The one-sided lower bound at alarm_confidence: the readings' own σ decides, not a constant.
        lower = predicted - float(norm.ppf(cfg.alarm_confidence)) * est.stabilised_std_k
        # The filtered temperature itself past T_max: the limit is passed whatever the forecast says.
        # The forecast's σ stays ≈ 0.35 K for hours, so at 0.95 its lower bound clears T_max − 0.5 K
        # only once the estimate is over T_max: a review's cells 0.1–0.4 K over in truth ran 8 h
        # without the forecast alarm; this one comes when the temperature gets there.
        passed = est.current_c > t_max
        raised = []
        for i, name in enumerate(self.thermal.point_names):
            conditions = {
                "stabilized_above_limit": (
                    bool(passed[i])
                    or lower[i] > t_max[i] - cfg.margin_k
                    # The model's own prediction, or an estimate the readings have made confident: the
                    # first minutes' readings alone do not decide (their σ is still the prior's).
                    and (
                        model_ahead[i] > t_max[i] - cfg.margin_k
                        or est.stabilised_std_k[i] < cfg.confident_fraction * self.sigma_ident[i]
                    ),
                    lower[i] < t_max[i] - cfg.margin_k - cfg.hysteresis_k
                    and est.current_c[i] < t_max[i] - cfg.hysteresis_k,
                    f"{name}: temperature {est.current_c[i]:.1f} °C already above T_max {t_max[i]:.1f} °C "
                    f"(predicted stabilised {predicted[i]:.1f} °C ±{band[i]:.1f} K)"
                    if passed[i]
                    else f"{name}: predicted stabilised {predicted[i]:.1f} °C (±{band[i]:.1f} K) passes "
                    f"T_max − margin = {t_max[i] - cfg.margin_k:.1f} °C at {cfg.alarm_confidence:.0%} "
                    f"confidence (lower bound {lower[i]:.1f} °C)",
                ),
                "offset_drift": (
                    abs(est.offset_k[i]) > cfg.band_z * self.sigma_ident[i]
                    and est.stabilised_std_k[i] < self.sigma_ident[i],
                    abs(est.offset_k[i]) < cfg.band_z * self.sigma_ident[i] - cfg.hysteresis_k,
                    f"{name}: offset from the model {est.offset_k[i]:+.1f} K beyond the identification's "
                    f"band ±{cfg.band_z * self.sigma_ident[i]:.1f} K",
                ),
            }
            for kind, (on, off, message) in conditions.items():
                key = (kind, i)
                if on and key not in self._active:
                    self._active.add(key)
                    alarm = Alarm(
                        self.t_h,
                        kind,
                        name,
                        float(predicted[i]),
                        float(band[i]),
                        float(t_max[i]),
                        float(est.offset_k[i]),
                        message,
                    )
                    self.history.alarms.append(alarm)
                    raised.append(alarm)
                elif off and key in self._active:
                    self._active.discard(key)
        return raised

    def _limit_alarms(self, events: tuple[str, ...] | list[str]) -> list[Alarm]:
        """One ``limit_event`` alarm per motion whose running cycle passed a hard limit (raised again
        only after a cycle without)."""
        raised = []
        hit = {e.split(":", 1)[0]: e for e in events}
        for label, event in hit.items():
            key = ("limit_event", label)
            if key not in self._active:
                self._active.add(key)
                alarm = Alarm(
                    self.t_h,
                    "limit_event",
                    label,
                    None,
                    None,
                    None,
                    None,
                    f"{label}: the controller reported {event.split(':', 1)[-1].strip()} in the running "
                    "cycle — a hard limit is passed; do not keep these settings",
                )
                self.history.alarms.append(alarm)
                raised.append(alarm)
        for key in [k for k in self._active if k[0] == "limit_event" and k[1] not in hit]:
            self._active.discard(key)
        return raised

    # ----- re-optimisation ------------------------------------------------------------------------
    def corrected_model(self, horizon_h: float | None = None) -> ThermalModel:
        """The steady-state model corrected by the learnt offset (γ + δ), at the ambient forecast
        ``horizon_h`` ahead (default lookahead + cooldown: the new setting must hold until the next
        automatic re-optimisation may come) and T_max − margin: what a re-optimisation must respect.
        Raises :class:`ThermalModelError` when T_max − margin is not above that ambient + γ."""
        cfg = self.config
        est = self.last_estimate
        offset = np.zeros(self.thermal.n_points) if est is None else est.offset_k
        amb_now, amb_ahead = self.ambient_forecast()
        rate = (amb_ahead - amb_now) / max(cfg.lookahead_h, 1e-9) if cfg.lookahead_h > 0 else 0.0
        horizon = cfg.lookahead_h + cfg.reoptimise_cooldown_h if horizon_h is None else horizon_h
        amb_target = amb_now + rate * horizon
        return replace(
            self.thermal,
            gamma=self.thermal.gamma + offset,
            t_amb_c=np.full(self.thermal.n_points, amb_target),
            t_max_c=self.thermal.t_max_c - cfg.margin_k - cfg.reoptimise_margin_k,
        )

    def reoptimise(self) -> _Reoptimisation:
        """Re-optimise on the cell with :meth:`corrected_model`, warm-started from the running setting; the
        new setting then runs. Its cycles are production too (the plant and clock go on)."""
        from ..optimize.run import CellOptimisation, OptimisationConfig

        self.reoptimise_requested = False
        relaxed, self._relax_from = self._relax_from, None
        if self.problem_factory is None:
            raise InvalidInput("reoptimise: the monitor was built without a problem (no parameters to tune)")
        cfg = self.config
        # A trend carried forward past the end of a ramp can put the target ambient where no cycle
        # holds T_max (a review: 69 °C forecast, the ramp stopping at 45 °C): the shorter horizons
        # then, and if even the ambient now leaves no budget, no re-optimisation at all.
        corrected, why = None, ""
        for horizon in (None, cfg.lookahead_h, 0.0):
            try:
                corrected = self.corrected_model(horizon)
                break
            except ThermalModelError as exc:
                why = str(exc)
        if corrected is None:
            return self._gentlest(
                f"no re-optimisation: T_max − margin leaves no budget at the ambient now ({why})"
            )
        problem = self.problem_factory(corrected)
        before = self.cycle_time_s or math.nan
        opt = CellOptimisation(
            self.cell,
            problem,
            # One modifier-adapted re-solve of the start: the offset is already learnt.
            OptimisationConfig(max_cycles=self.config.reoptimise_cycles, start_refinements=1),
            x0=self.x,
        )
        result = opt.run()
        stop_reason = result.stop_reason
        after = result.optimized_cycle_time_s
        if result.x_best:
            self.command = result.command
            self.x = np.asarray(result.x_best, dtype=float)
        else:
            # Nothing feasible in the budget. The task's own settings (the result's command then) are
            # no fallback: on a task whose own cycle is over T_max they are the hottest setting of all
            # (a review's cell reached 125 °C on them). The gentlest bang-zero-bang settings run.
            from ..optimize.problems import BangZeroBangTuning

            gentlest = BangZeroBangTuning(problem.task, problem.planner.robot, corrected)
            self.command = gentlest.slowest_command()
            self.x = None
            after = math.nan
            stop_reason = (
                f"{stop_reason}; no feasible setting: the gentlest settings (every descriptor at its "
                "floor) run until the operator re-optimises"
            )
        if relaxed is not None:
            stop_reason = (
                f"relaxed: the ambient forecast fell from the {relaxed:.1f} °C it ran for; {stop_reason}"
            )
        offset = corrected.gamma - self.thermal.gamma
        return self._record(
            before, after, float(corrected.t_amb_c[0]), offset, stop_reason, list(result.x_best)
        )

    def _gentlest(self, reason: str) -> _Reoptimisation:
        """The gentlest bang-zero-bang settings run (every descriptor at its floor), recorded."""
        from ..optimize.problems import BangZeroBangTuning

        problem = self.problem_factory(self.thermal)  # the task and the planner's robot
        before = self.cycle_time_s or math.nan
        self.command = BangZeroBangTuning(problem.task, problem.planner.robot, self.thermal).slowest_command()
        self.x = None
        # (recorded at the ambient now: a later fall of the ambient relaxes from there)
        amb_now = self.ambient_forecast()[0]
        return self._record(
            before,
            math.nan,
            amb_now,
            np.zeros(self.thermal.n_points),
            f"{reason}; the gentlest settings run",
            [],
        )

    def _record(self, before, after, t_amb_c: float, offset_k, stop_reason: str, x: list) -> _Reoptimisation:
        rec = _Reoptimisation(
            t_h=self.t_h,
            cycle_time_before_s=before,
            cycle_time_after_s=after,
            t_amb_c=float(t_amb_c),
            offset_k=np.asarray(offset_k, dtype=float).tolist(),
            stop_reason=stop_reason,
            x=x,
        )
        self.history.reoptimisations.append(rec)
        # The optimisation's cycles carried no temperature readings: the filter is carried over their time.
        t_now, amb_now = self.cell.clock_s, self.cell.ambient_at(self.cell.clock_s)
        self.estimator.predict(t_now - self._t_prev, amb_now - self._amb_prev)
        self._t_prev, self._amb_prev = t_now, amb_now
        return rec

    def run(self, callback: Callable[[ProductionMonitor, list[Alarm]], None] | None = None) -> _History:
        """Step until ``hours`` of production have run; ``callback(monitor, raised)`` after every step."""
        while not self.done:
            raised = self.step()
            if callback is not None:
                callback(self, raised)
        return self.history
