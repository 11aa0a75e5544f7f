"""Solve times that survive a loaded machine: each one also as a ratio to a fixed reference
computation timed in the same run, just before and after it (issue 15).

The reference is a fixed mix of what a spline solve spends its time on: one batched Pinocchio
RNEA pass (2000 seeded samples of the Rx90) and 300 rounds of small numpy operations on
arrays of the solver's sizes (Python and numpy call overhead). When another process shares the
core or its caches, both slow down about alike, so ``solve / reference`` stays put where the
milliseconds do not; the reference's own milliseconds say how loaded the machine was.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from thermopt_core.robot import RobotModel

REFERENCE_SAMPLES = 2000
REFERENCE_ROUNDS = 300
REFERENCE_REPEAT = 3  # reference calls on each side of a measurement (their median is used)


def reference_workload(robot: RobotModel) -> Callable[[], float]:
    """The fixed reference computation for ``robot`` (seeded arrays, built once)."""
    rng = np.random.default_rng(15)
    q, qd, qdd = (rng.uniform(-1.0, 1.0, (REFERENCE_SAMPLES, robot.n_joints)) for _ in range(3))
    a, b = rng.normal(size=(6, 300)), rng.normal(size=(300, 30))
    small = rng.normal(size=(30, 30))

    def work() -> float:
        acc = float(robot.rnea(q, qd, qdd)[0, 0])
        x = a
        for _ in range(REFERENCE_ROUNDS):
            y = x * 1.0001 + 0.5
            z = y @ b
            acc += float(np.max(np.abs(z))) + float((small @ z[:, :30].T).sum())
        return acc

    return work


def timed(fn: Callable[[], object]) -> float:
    """Wall time (s) of one call."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def reference_time(work: Callable[[], float], repeat: int = REFERENCE_REPEAT) -> float:
    """Median wall time (s) of ``repeat`` reference calls."""
    return statistics.median(timed(work) for _ in range(repeat))


@dataclass(frozen=True)
class Timing:
    """One motion's cold and warm solve times (s) and the reference time around them (s)."""

    cold: float
    warm: float
    reference: float

    @property
    def cold_ratio(self) -> float:
        return self.cold / self.reference

    @property
    def warm_ratio(self) -> float:
        return self.warm / self.reference


def measure(
    cold: Callable[[], object], warm: Callable[[], object], work, repeat: int
) -> tuple[Timing, object]:
    """Cold call once, then ``repeat`` warm calls (median), the reference timed before and after;
    returns the timing and the cold call's result."""
    ref = [timed(work) for _ in range(REFERENCE_REPEAT)]
    t0 = time.perf_counter()
    out = cold()
    t_cold = time.perf_counter() - t0
    t_warm = statistics.median(timed(warm) for _ in range(repeat))
    ref += [timed(work) for _ in range(REFERENCE_REPEAT)]
    return Timing(t_cold, t_warm, statistics.median(ref)), out


def load() -> str:
    """``uptime``'s load averages (1, 5, 15 min)."""
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):  # pragma: no cover - no uptime binary
        return "load average: " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def summary(name: str, timings: list[Timing]) -> str:
    """Medians of one group: absolute ms and ratios to the reference."""
    med = statistics.median
    warm, cold = med(t.warm for t in timings) * 1e3, med(t.cold for t in timings) * 1e3
    ref = med(t.reference for t in timings) * 1e3
    return (
        f"{name} ({len(timings)}): median warm {warm:.1f} ms (×{med(t.warm_ratio for t in timings):.3f} "
        f"reference), cold {cold:.1f} ms (×{med(t.cold_ratio for t in timings):.3f}); "
        f"reference median {ref:.2f} ms"
    )
