"""What the motors carry while the robot holds still through a PLC wait, for a wait drawn as zero
controller ticks.

A measured cycle is counted with each PLC wait at its expected duration (:func:`.measured.
measured_mean_squares`): the wait's own samples give the hold's rates of Γ², q̇² and |q̇|, scaled
to the expected duration. A wait drawn as zero ticks has no samples. The sample before it is the
last one of the motion that brought the robot there, still braking: on a review's task it read
J2 at 37 N·m where the hold of an 8 kg part reads 104 N·m, and with a third of the waits drawn
as zero the thermal band of the answer fell 3.7 K below the truth (one answer 0.38 K over T_max).

The hold is the same in every cycle: the same pose, the same part, the robot at rest, whatever
the motions' commands. So its rates are learnt from every cycle in which that wait lasted at
least a tick (:class:`HoldRates`), and stand in for it when it lasted none. Before any such
cycle, the planner's gravity torque at the pose with the part (declared, or identified from the
nominal's torques) stands in (:meth:`.problems.CellProblem.wait_stand_ins`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..cell import CycleMeasurement

__all__ = ["HoldRates", "sample_window"]


def sample_window(t: np.ndarray, start_s: float, end_s: float) -> tuple[int, int]:
    """Indices [i0, i1) of the samples with start_s ≤ t < end_s (1 ns slack for rounding)."""
    return int(np.searchsorted(t, start_s - 1e-9)), int(np.searchsorted(t, end_s - 1e-9))


class HoldRates:
    """Per PLC wait (cycle order), the mean rates over every sample measured during it so far:
    Γ² (n,), q̇² (n,) and |q̇| (n,) per second, stacked (3, n)."""

    def __init__(self, n_waits: int, n_joints: int) -> None:
        self._sums = np.zeros((n_waits, 3, n_joints))
        self._counts = np.zeros(n_waits, dtype=int)

    def observe(self, m: CycleMeasurement) -> None:
        """Add the samples of every wait of ``m`` that lasted at least one tick (call once per
        executed cycle); a measurement without segment timing, or with another number of waits,
        teaches nothing."""
        waits = [s for s in m.segments if s.kind == "plc_wait"]
        if len(waits) != self._counts.size:
            return
        t = np.asarray(m.t, dtype=float)
        torque, qd = np.asarray(m.torque, dtype=float), np.asarray(m.qd, dtype=float)
        for k, seg in enumerate(waits):
            i0, i1 = sample_window(t, seg.start_s, seg.end_s)
            if i1 <= i0:
                continue
            self._sums[k, 0] += (torque[i0:i1] ** 2).sum(axis=0)
            self._sums[k, 1] += (qd[i0:i1] ** 2).sum(axis=0)
            self._sums[k, 2] += np.abs(qd[i0:i1]).sum(axis=0)
            self._counts[k] += i1 - i0

    def rates(self, k: int) -> np.ndarray | None:
        """(3, n) wait k's measured rates (Γ², q̇², |q̇|), or None before any of its samples."""
        if self._counts[k] == 0:
            return None
        return self._sums[k] / self._counts[k]

    def state(self) -> dict[str, Any]:
        return {"sums": self._sums.tolist(), "counts": self._counts.tolist()}

    def restore(self, state: dict[str, Any] | None) -> None:
        """From :meth:`state`; ``None`` (a checkpoint written before it existed): nothing learnt."""
        if state is None:
            self._sums[:] = 0.0
            self._counts[:] = 0
            return
        sums = np.asarray(state["sums"], dtype=float)
        counts = np.asarray(state["counts"], dtype=int)
        if sums.size == 0 and self._sums.size == 0:  # (a task without waits: JSON keeps no shape)
            sums = sums.reshape(self._sums.shape)
        if sums.shape != self._sums.shape or counts.shape != self._counts.shape:
            raise ValueError(f"hold rates: shape {sums.shape} does not fit this task's {self._sums.shape}")
        self._sums, self._counts = sums, counts
