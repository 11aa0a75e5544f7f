"""Expected cycle times: what a week of production at one setting averages.

A cycle's motions, pauses and gripper actions last the same every time; its PLC waits are
random. A setting's expected cycle time is therefore the deterministic part of any cycle
measured at it plus each wait's expected duration *as the controller counts it* (whole ticks
of the controller period, with the wait's floor). The task declares each wait's distribution;
when the waits a cell measured contradict the declaration (a z-test on their mean), their
sample mean replaces it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import stats

from ..cell import CycleMeasurement, Task
from ..cell.task import PlcWait
from ..robot import CONTROLLER_PERIOD_S

__all__ = ["expected_wait_s", "ExpectedWaits", "deterministic_time_s"]


def _survival(wait: PlcWait, x: np.ndarray) -> np.ndarray:
    """P(max(min_s, X) > x) for the wait's X."""
    mu, sd, a = wait.mean_s, wait.std_s, wait.min_s
    if sd == 0:
        return (max(mu, a) > x).astype(float)
    if wait.distribution == "normal":
        sf = stats.norm.sf(x, loc=mu, scale=sd)
    else:
        sf = np.clip((mu + sd - x) / (2 * sd), 0.0, 1.0)
    return np.where(x < a, 1.0, sf)


def expected_wait_s(wait: PlcWait, dt: float = CONTROLLER_PERIOD_S) -> float:
    """E[⌈max(min_s, X)/dt⌉]·dt: the wait's mean duration on the controller's tick grid.

    For Y ≥ 0, E[⌈Y/dt⌉] = Σ_{k≥0} P(Y > k·dt).
    """
    hi = max(wait.mean_s + 10 * wait.std_s, wait.min_s) + dt
    k = np.arange(int(math.ceil(hi / dt)) + 1)
    return float(np.sum(_survival(wait, k * dt)) * dt)


class ExpectedWaits:
    """The expected duration of every PLC wait of a task, in cycle order, updated by measurements."""

    def __init__(self, task: Task, dt: float = CONTROLLER_PERIOD_S) -> None:
        self.waits = [w for w in task.cycle if isinstance(w, PlcWait)]
        self.declared = np.array([expected_wait_s(w, dt) for w in self.waits])
        # Var of the tick-rounded duration: the declared distribution's, plus the rounding's.
        self._sd = np.array([w.std_s for w in self.waits]) + dt / math.sqrt(12)
        self.sum_s = np.zeros(len(self.waits))
        self.n = 0

    def observe(self, m: CycleMeasurement) -> None:
        durations = measured_waits_s(m)
        if durations is not None and durations.size == self.declared.size:
            self.sum_s += durations
            self.n += 1

    @property
    def expected_s(self) -> np.ndarray:
        """(n_waits,) the declared expectation, or the measured mean where it contradicts it (|z| > 4)."""
        if self.n == 0:
            return self.declared.copy()
        mean = self.sum_s / self.n
        z = np.abs(mean - self.declared) / (self._sd / math.sqrt(self.n))
        return np.where(z > 4.0, mean, self.declared)

    @property
    def total_s(self) -> float:
        return float(np.sum(self.expected_s))

    def state(self) -> dict:
        return {"sum_s": self.sum_s.tolist(), "n": self.n}

    def restore(self, state: dict) -> None:
        self.sum_s = np.asarray(state["sum_s"], dtype=float)
        self.n = int(state["n"])


def measured_waits_s(m: CycleMeasurement) -> np.ndarray | None:
    """(n_waits,) the measured duration of every PLC wait, or ``None`` without segment timing."""
    if not m.segments:
        return None
    return np.array([s.end_s - s.start_s for s in m.segments if s.kind == "plc_wait"])


def deterministic_time_s(m: CycleMeasurement, planned_motion_s: Sequence[float] | None = None) -> float:
    """The measured cycle without its PLC waits (s).

    ``planned_motion_s``: the controller's planned duration of every motion. Where each
    measured motion lasts its planned duration rounded up to a tick, the planned (continuous)
    durations replace the rounded ones: the solver then sees a smooth function of its
    parameters instead of 4 ms steps. Otherwise (another controller) the measured ones stand.
    """
    waits = measured_waits_s(m)
    t = m.cycle_time_s - (0.0 if waits is None else float(np.sum(waits)))
    if planned_motion_s is None or not m.segments:
        return t
    measured = [s.end_s - s.start_s for s in m.segments if s.kind == "motion"]
    planned = list(planned_motion_s)
    if len(measured) != len(planned):
        return t
    tick = CONTROLLER_PERIOD_S
    if all(-1e-9 <= mm - pp <= tick + 1e-9 for mm, pp in zip(measured, planned, strict=True)):
        return t - float(np.sum(measured)) + float(np.sum(planned))
    return t
