"""GET /api/v1/health: is the service up, can it reach its store, what is it running.

It answers from memory (the runner's state) plus a store probe that may take at most
``PROBE_WAIT_S``: the probe runs on its own thread with its own connection, one at a time, so a
frozen or locked store makes ``database`` say so instead of stalling the answer.
"""

from __future__ import annotations

import asyncio
import functools
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Request

from ...store.database import open_database
from ..deps import RunnerDep
from ..strict_json import StrictJsonRoute

router = APIRouter(tags=["health"], route_class=StrictJsonRoute)

PROBE_WAIT_S = 0.05  # the longest /health waits for its probe
PROBE_FRESH_S = 0.5  # a probe answered this recently stands in for a new one


@functools.cache
def _version() -> str:
    try:
        return version("thermopt")
    except PackageNotFoundError:  # pragma: no cover - running from a checkout without install
        return "unknown"


class HealthProbe:
    """One store probe at a time (``SELECT`` of the queued jobs) on a dedicated thread."""

    def __init__(self, db_path: Path, clock=time.monotonic) -> None:
        self.db_path, self.clock = db_path, clock
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="thermopt-health")
        self._local = threading.local()
        self._pending: Future | None = None
        self._pending_since = 0.0
        self._last: tuple[float, int] | None = None  # (when, queued jobs) of the last answer
        self._error: str | None = None

    def _query(self) -> int:
        db = getattr(self._local, "db", None)
        if db is None:
            db = self._local.db = open_database(self.db_path, busy_timeout_s=1.0)
        (queued,) = db.execute("SELECT COUNT(*) FROM jobs WHERE status = 'queued'").fetchone()
        return int(queued)

    def _done(self, future: Future) -> None:
        try:
            self._last, self._error = (self.clock(), future.result()), None
        except Exception as exc:  # any failure of the probe is what /health reports
            self._error = f"{type(exc).__name__}: {exc}"

    async def check(self) -> dict[str, Any]:
        now = self.clock()
        if self._last is not None and now - self._last[0] < PROBE_FRESH_S and self._pending is None:
            return {"database": "ok", "jobs_queued": self._last[1]}
        if self._pending is None or self._pending.done():
            self._pending, self._pending_since = self._executor.submit(self._query), now
            self._pending.add_done_callback(self._done)
        pending = self._pending
        # A probe already stuck is not waited for again: the answer says how long it has been stuck.
        wait = max(0.0, PROBE_WAIT_S - (now - self._pending_since))
        try:
            await asyncio.wait_for(asyncio.shield(asyncio.wrap_future(pending)), wait)
        except TimeoutError:
            waited = self.clock() - self._pending_since
            return {
                "database": f"unresponsive: no answer for {waited:.1f} s (locked or its disk frozen)",
                "jobs_queued": None if self._last is None else self._last[1],
            }
        except Exception:  # reported from _error below
            pass
        self._pending = None
        if self._error is not None:
            return {"database": f"error: {self._error}", "jobs_queued": None}
        assert self._last is not None
        return {"database": "ok", "jobs_queued": self._last[1]}

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)


@router.get("/health")
async def get_health(request: Request, runner: RunnerDep) -> dict[str, Any]:
    """Liveness and readiness: always answers (< 100 ms); ``status`` is ``degraded`` while the
    store does not answer its probe."""
    store = await request.app.state.health.check()
    viewer = getattr(request.app.state, "viewer", None)
    return {
        "status": "ok" if store["database"] == "ok" else "degraded",
        "version": _version(),
        "database": store["database"],
        "jobs_running": len(runner.running),
        "jobs_queued": store["jobs_queued"],
        "max_workers": runner.max_workers,
        "viewer": None if viewer is None else viewer.url,
    }
