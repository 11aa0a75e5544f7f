"""An optional OPC UA server for the cell's SCADA/PLC side (``THERMOPT_OPCUA_ENDPOINT``, off by default).

Nodes under ``Objects/Thermopt`` (namespace ``urn:thermopt``), refreshed every ``poll_s`` from the store:
``CellStatus`` (idle | running | the last job's status), ``RunningJob`` (id, 0 when none), ``RunningJobKind``,
``Progress`` (0–1), ``BestCycleTime`` (s, NaN when none), ``PredictedTemperatures`` (°C per point: the
monitor's stabilised estimate, or the optimisation's prediction of its last cycle), ``Alarms`` (the
latest monitor alarms' messages, newest last). Read-only: the PLC reads, the REST API commands.
"""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path
from typing import Any

from .store import jobs as store
from .store.database import open_database

__all__ = ["OpcUaBridge", "read_snapshot"]

MAX_ALARMS = 20


def _last_event(db, job_id: int, kind: str) -> dict[str, Any] | None:
    row = db.execute(
        "SELECT data FROM events WHERE job_id = ? AND kind = ? ORDER BY seq DESC LIMIT 1", [job_id, kind]
    ).fetchone()
    return None if row is None else json.loads(row[0])


def read_snapshot(database_path: Path | str) -> dict[str, Any]:
    """What the nodes show, read from the store (its own connection: called from a worker thread)."""
    db = open_database(database_path)
    try:
        running, _ = store.list_jobs(db, status="running", limit=1)
        latest, _ = store.list_jobs(db, limit=1)
        job = running[0] if running else (latest[0] if latest else None)
        out: dict[str, Any] = {
            "status": "idle" if job is None else ("running" if running else job["status"]),
            "job_id": 0 if job is None else int(job["id"]),
            "kind": "" if job is None else job["kind"],
            "progress": 0.0 if job is None else float(job.get("progress") or 0.0),
            "best_cycle_time_s": math.nan,
            "temperatures_c": [],
            "alarms": [],
        }
        if job is None:
            return out
        cycle = _last_event(db, job["id"], "cycle")
        if cycle is not None:
            best = cycle.get("best_cycle_time_s")
            out["best_cycle_time_s"] = math.nan if best is None else float(best)
            out["temperatures_c"] = [float(x) for x in cycle.get("predicted_temperature_c") or []]
        sample = _last_event(db, job["id"], "monitor")
        if sample is not None:
            out["temperatures_c"] = [float(x) for x in sample.get("stabilized_c") or []]
            out["progress"] = float(sample.get("progress", out["progress"]))
        rows = db.execute(
            "SELECT data FROM events WHERE job_id = ? AND kind = 'alarm' ORDER BY seq DESC LIMIT ?",
            [job["id"], MAX_ALARMS],
        ).fetchall()
        out["alarms"] = [json.loads(r[0])["message"] for r in reversed(rows)]
        return out
    finally:
        db.close()


class OpcUaBridge:
    """The asyncua server of the module docstring, for the store at ``database_path``."""

    def __init__(self, database_path: Path | str, endpoint: str, poll_s: float = 1.0) -> None:
        self.database_path, self.endpoint, self.poll_s = database_path, endpoint, poll_s
        self._server: Any = None
        self._task: asyncio.Task | None = None
        self.nodes: dict[str, Any] = {}

    async def start(self) -> None:
        from asyncua import Server, ua

        server = Server()
        await server.init()
        server.set_endpoint(self.endpoint)
        server.set_server_name("thermopt")
        ns = await server.register_namespace("urn:thermopt")
        obj = await server.nodes.objects.add_object(ns, "Thermopt")
        initial = {
            "CellStatus": ("idle", ua.VariantType.String),
            "RunningJob": (0, ua.VariantType.Int64),
            "RunningJobKind": ("", ua.VariantType.String),
            "Progress": (0.0, ua.VariantType.Double),
            "BestCycleTime": (math.nan, ua.VariantType.Double),
            "PredictedTemperatures": ([], ua.VariantType.Double),
            "Alarms": ([], ua.VariantType.String),
        }
        for name, (value, vtype) in initial.items():
            self.nodes[name] = await obj.add_variable(ns, name, ua.Variant(value, vtype))
        await server.start()
        self._server = server
        await self.refresh()
        self._task = asyncio.create_task(self._loop())

    async def refresh(self) -> None:
        """Read the store once and write every node."""
        from asyncua import ua

        snap = await asyncio.to_thread(read_snapshot, self.database_path)
        values = {
            "CellStatus": (snap["status"], ua.VariantType.String),
            "RunningJob": (snap["job_id"], ua.VariantType.Int64),
            "RunningJobKind": (snap["kind"], ua.VariantType.String),
            "Progress": (snap["progress"], ua.VariantType.Double),
            "BestCycleTime": (snap["best_cycle_time_s"], ua.VariantType.Double),
            "PredictedTemperatures": (snap["temperatures_c"], ua.VariantType.Double),
            "Alarms": (snap["alarms"], ua.VariantType.String),
        }
        for name, (value, vtype) in values.items():
            await self.nodes[name].write_value(ua.Variant(value, vtype))

    async def _loop(self) -> None:
        while True:
            await asyncio.sleep(self.poll_s)
            try:
                await self.refresh()
            except Exception:  # noqa: BLE001 - a locked or busy store: the next poll tries again
                continue

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
        if self._server is not None:
            await self._server.stop()
