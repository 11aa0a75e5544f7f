"""A real cell in the loop over REST: the optimiser's cycles wait for a supervisory system.

:class:`ExternalCell` is a :class:`~thermopt_core.cell.Cell` whose ``execute`` writes the
command of the next cycle to the store and waits until the cell's supervisory system, which
polls ``GET /api/v1/jobs/{id}/cell/next-cycle``, ran it on the robot and posted the
measurement (``POST /api/v1/jobs/{id}/cell/measurements``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import sqlite_utils

from thermopt_core.cell import CycleCommand, CycleMeasurement, Task
from thermopt_core.cell.protocol import SegmentRecord

from ..store.transactions import utc_now, write_transaction

__all__ = ["ExternalCell", "CellCancelled", "CellTimeout", "measurement_from_json"]


class CellCancelled(Exception):
    """The job was cancelled (or its worker must stop) while waiting for the cell."""


class CellTimeout(Exception):
    """No measurement arrived in time."""


def measurement_from_json(cycle_index: int, d: dict[str, Any]) -> CycleMeasurement:
    """A :class:`CycleMeasurement` from a posted measurement (validated by the API's schema)."""
    t = np.asarray(d["t_s"], dtype=float)
    qd = np.asarray(d["qd_rad_s"], dtype=float)
    torque = np.asarray(d["torque_nm"], dtype=float)
    q = np.asarray(d["q_rad"], dtype=float) if d.get("q_rad") is not None else np.zeros_like(qd)
    return CycleMeasurement(
        cycle_index=cycle_index,
        cycle_time_s=float(d["cycle_time_s"]),
        t=t,
        q=q,
        qd=qd,
        torque=torque,
        segments=tuple(
            SegmentRecord(
                g["kind"], g.get("label", ""), float(g["start_s"]), float(g["end_s"]), g.get("motion_index")
            )
            for g in d.get("segments") or ()
        ),
        motion_durations_s=tuple(float(x) for x in d.get("motion_durations_s") or ()),
        events=tuple(d.get("events") or ()),
        truth=None,
        info={"source": "external"},
    )


class ExternalCell:
    """The cell behind a supervisory system; one row of ``cell_cycles`` per cycle."""

    def __init__(
        self,
        db: sqlite_utils.Database,
        job_id: int,
        task: Task,
        should_stop: Callable[[], bool],
        timeout_s: float = 600.0,
        poll_s: float = 0.05,
    ) -> None:
        self.db = db
        self.job_id = job_id
        self._task = task
        self._should_stop = should_stop
        self.timeout_s = timeout_s
        self.poll_s = poll_s
        self.cycle_index = 0

    @property
    def task(self) -> Task:
        return self._task

    def checkpoint(self) -> dict[str, Any]:
        return {"cycle_index": self.cycle_index}

    def restore(self, checkpoint: dict[str, Any]) -> None:
        self.cycle_index = int(checkpoint["cycle_index"])

    def _request(self, command: CycleCommand) -> None:
        motions = [m.model_dump(mode="json") for m in command.for_task(self._task)]
        with write_transaction(self.db):
            # A resumed job asks again for the cycle it was waiting for: keep the first request.
            self.db.execute(
                "INSERT OR IGNORE INTO cell_cycles (job_id, cycle_index, command, requested_at)"
                " VALUES (?, ?, ?, ?)",
                [self.job_id, self.cycle_index, json.dumps({"motions": motions}), utc_now()],
            )

    def execute(self, command: CycleCommand | None = None) -> CycleMeasurement:
        command = command or CycleCommand.nominal()
        self._request(command)
        deadline = time.monotonic() + self.timeout_s
        while True:
            row = self.db.execute(
                "SELECT measurement FROM cell_cycles WHERE job_id = ? AND cycle_index = ?",
                [self.job_id, self.cycle_index],
            ).fetchone()
            if row is not None and row[0] is not None:
                m = measurement_from_json(self.cycle_index, json.loads(row[0]))
                self.cycle_index += 1
                return m
            if self._should_stop():
                raise CellCancelled(f"stopped while waiting for the measurement of cycle {self.cycle_index}")
            if time.monotonic() > deadline:
                raise CellTimeout(
                    f"no measurement of cycle {self.cycle_index} within {self.timeout_s:g} s "
                    "(external_timeout_s); is the cell's supervisory system polling next-cycle?"
                )
            time.sleep(self.poll_s)
